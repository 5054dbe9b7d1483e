"""Mission items: frames, item <-> MAVLink message, waypoints <-> items, the checks.

Conventions (see docs/link.md):

- A waypoint is ``MAV_CMD_NAV_WAYPOINT`` with param2 = acceptance radius = watch radius
  (m). Local waypoints use ``MAV_FRAME_LOCAL_NED``; in MISSION_ITEM_INT x, y are
  metres * 1e4 (MAVLink spec for local frames), in MISSION_ITEM plain metres.
  Global frames (GLOBAL, GLOBAL_RELATIVE_ALT and their _INT variants) carry lat/lon,
  degE7 in MISSION_ITEM_INT and degrees in MISSION_ITEM; they are converted to local NED
  around a geodetic origin (:mod:`auvlog.mission.geodesy`).
- Seq 0 is home (ArduPilot, QGC WPL files, MAVProxy): it is stored and echoed on
  download, but it is not a waypoint to track. If no origin is given and home is in a
  global frame, home's lat/lon become the origin of the local frame.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from auvlog.link import MAVLinkMessage, mavlink2
from auvlog.mission.geodesy import GeoOrigin, global_to_local, local_to_global
from auvlog.sim.waypoints import Waypoint

__all__ = [
    "GLOBAL_FRAMES",
    "GLOBAL_INT_SCALE",
    "LOCAL_FRAMES",
    "LOCAL_INT_SCALE",
    "MISSION",
    "NAV_WAYPOINT",
    "SUPPORTED_FRAMES",
    "MissionError",
    "MissionItem",
    "WaypointFileError",
    "item_from_msg",
    "item_to_msg",
    "items_to_waypoints",
    "waypoints_to_items",
]

M = mavlink2

MISSION = M.MAV_MISSION_TYPE_MISSION
NAV_WAYPOINT = M.MAV_CMD_NAV_WAYPOINT

#: Frames whose x/y are latitude/longitude.
GLOBAL_FRAMES = frozenset(
    {
        M.MAV_FRAME_GLOBAL,
        M.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        M.MAV_FRAME_GLOBAL_INT,
        M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    }
)
#: Frames whose x/y are local north/east metres.
LOCAL_FRAMES = frozenset({M.MAV_FRAME_LOCAL_NED})
SUPPORTED_FRAMES = GLOBAL_FRAMES | LOCAL_FRAMES

#: MISSION_ITEM_INT scale of local-frame x/y (units per metre), per the MAVLink spec.
LOCAL_INT_SCALE = 1e4
#: MISSION_ITEM_INT scale of lat/lon (units per degree).
GLOBAL_INT_SCALE = 1e7


class WaypointFileError(ValueError):
    """A malformed waypoint file; the message names the file and line."""


class MissionError(RuntimeError):
    """A mission transfer failed: ``ack`` is the MAV_MISSION_RESULT (None = timeout)."""

    def __init__(self, message: str, ack: int | None = None) -> None:
        super().__init__(message)
        self.ack = ack



@dataclass(frozen=True)
class MissionItem:
    """One mission item in natural units: x/y are degrees (global frames), metres (local
    frames) or the raw param5/param6 (other frames); z metres (param7)."""

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0


def _int_scale(frame: int, local_scale: float) -> float:
    if frame in GLOBAL_FRAMES:
        return GLOBAL_INT_SCALE
    if frame in LOCAL_FRAMES:
        return local_scale
    return 1.0


def item_from_msg(msg: MAVLinkMessage, local_int_scale: float = LOCAL_INT_SCALE) -> MissionItem:
    """MissionItem of a MISSION_ITEM_INT (x/y scaled back) or MISSION_ITEM (as is)."""
    if msg.get_type() == "MISSION_ITEM_INT":
        s = _int_scale(msg.frame, local_int_scale)
        x, y = msg.x / s, msg.y / s
    else:
        x, y = float(msg.x), float(msg.y)
    return MissionItem(
        msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
        msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z,
    )


def _clamp_i32(v: float) -> int:
    if not math.isfinite(v):
        return 0
    return max(-(2**31), min(2**31 - 1, round(v)))


def item_to_msg(
    item: MissionItem,
    target_system: int,
    target_component: int,
    *,
    use_int: bool = True,
    local_int_scale: float = LOCAL_INT_SCALE,
) -> MAVLinkMessage:
    """MISSION_ITEM_INT (use_int) or MISSION_ITEM for item, addressed to the target."""
    if use_int:
        s = _int_scale(item.frame, local_int_scale)
        return M.MAVLink_mission_item_int_message(
            target_system, target_component, item.seq, item.frame, item.command,
            item.current, item.autocontinue, item.param1, item.param2, item.param3,
            item.param4, _clamp_i32(item.x * s), _clamp_i32(item.y * s), item.z, MISSION,
        )
    return M.MAVLink_mission_item_message(
        target_system, target_component, item.seq, item.frame, item.command,
        item.current, item.autocontinue, item.param1, item.param2, item.param3,
        item.param4, item.x, item.y, item.z, MISSION,
    )


def waypoints_to_items(
    waypoints: Sequence[Waypoint],
    *,
    origin: GeoOrigin | None = None,
    frame: int = M.MAV_FRAME_LOCAL_NED,
    depth_m: float = 0.0,
) -> list[MissionItem]:
    """Mission items for waypoints: home at seq 0, then one NAV_WAYPOINT per waypoint.

    frame LOCAL_NED: x/y metres, home (0, 0). A global frame needs origin: lat/lon from
    :func:`local_to_global`, home = origin. z is depth_m (m, NED down) in the local frame
    and -depth_m (altitude) in global frames.
    """
    if frame in GLOBAL_FRAMES:
        if origin is None:
            raise ValueError("a global frame needs an origin")
        home = MissionItem(0, M.MAV_FRAME_GLOBAL, NAV_WAYPOINT, 0, 1, 0, 0, 0, 0,
                           origin.lat_deg, origin.lon_deg, origin.alt_m)
    elif frame in LOCAL_FRAMES:
        home = MissionItem(0, frame, NAV_WAYPOINT, 0, 1, 0, 0, 0, 0, 0.0, 0.0, 0.0)
    else:
        raise ValueError(f"unsupported frame {frame}")
    items = [home]
    for k, wp in enumerate(waypoints, start=1):
        if frame in GLOBAL_FRAMES:
            assert origin is not None
            x, y = local_to_global(wp.x_m, wp.y_m, origin)
            z = -depth_m
        else:
            x, y, z = wp.x_m, wp.y_m, depth_m
        items.append(MissionItem(k, frame, NAV_WAYPOINT, 1 if k == 1 else 0, 1,
                                 0.0, wp.watch_radius_m, 0.0, math.nan, x, y, z))
    return items


def _check_item(item: MissionItem, is_home: bool, default_radius_m: float | None) -> int:
    """MAV_MISSION_RESULT for one received item (MAV_MISSION_ACCEPTED if fine)."""
    if item.frame not in SUPPORTED_FRAMES:
        return M.MAV_MISSION_UNSUPPORTED_FRAME
    if not is_home and item.command != NAV_WAYPOINT:
        return M.MAV_MISSION_UNSUPPORTED
    if not math.isfinite(item.x):
        return M.MAV_MISSION_INVALID_PARAM5_X
    if not math.isfinite(item.y):
        return M.MAV_MISSION_INVALID_PARAM6_Y
    if item.frame in GLOBAL_FRAMES:
        if not -90.0 <= item.x <= 90.0:
            return M.MAV_MISSION_INVALID_PARAM5_X
        if not -180.0 <= item.y <= 180.0:
            return M.MAV_MISSION_INVALID_PARAM6_Y
    if not is_home:
        r = item.param2
        if not (math.isfinite(r) and (r > 0.0 or (r == 0.0 and default_radius_m))):
            return M.MAV_MISSION_INVALID_PARAM2
    return M.MAV_MISSION_ACCEPTED


def items_to_waypoints(
    items: Sequence[MissionItem],
    origin: GeoOrigin | None = None,
    *,
    home_seq0: bool = True,
    default_radius_m: float | None = None,
) -> tuple[list[Waypoint], GeoOrigin | None]:
    """(waypoints, origin used) of a mission; raises MissionError(ack) if invalid.

    With home_seq0, item 0 is home and skipped; if origin is None and home is global,
    home's lat/lon is the origin. param2 == 0 uses default_radius_m if given.
    """
    if home_seq0 and items and origin is None and items[0].frame in GLOBAL_FRAMES:
        h = items[0]
        if math.isfinite(h.x) and math.isfinite(h.y) and (h.x, h.y) != (0.0, 0.0):
            origin = GeoOrigin(h.x, h.y, h.z)
    out: list[Waypoint] = []
    for k, it in enumerate(items):
        is_home = home_seq0 and k == 0
        res = _check_item(it, is_home, default_radius_m)
        if res != M.MAV_MISSION_ACCEPTED:
            raise MissionError(f"item {it.seq}: {_result_name(res)}", res)
        if is_home:
            continue
        if it.frame in GLOBAL_FRAMES:
            if origin is None:
                raise MissionError(
                    f"item {it.seq}: global frame but no origin (no global home at seq 0)",
                    M.MAV_MISSION_UNSUPPORTED_FRAME,
                )
            x, y = global_to_local(it.x, it.y, origin)
        else:
            x, y = it.x, it.y
        r = it.param2 if it.param2 > 0.0 else float(default_radius_m or 0.0)
        out.append(Waypoint(x, y, r))
    return out, origin


def _result_name(code: int | None) -> str:
    if code is None:
        return "timeout"
    e = M.enums["MAV_MISSION_RESULT"].get(code)
    return e.name if e is not None else f"MAV_MISSION_RESULT({code})"

