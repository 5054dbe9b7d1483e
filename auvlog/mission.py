"""The MAVLink mission protocol (mission type MISSION) and the QGC WPL 110 file format.

Vehicle side: :class:`MissionServer`, a small explicit state machine. Feed it every
received message (:meth:`MissionServer.handle`) and call :meth:`MissionServer.poll`
regularly; send what they return. Ground side: :class:`MissionUploader` (same shape) and
the blocking drivers :func:`upload_mission` / :func:`download_mission` over a
:class:`~auvlog.link.Link` or a pair of callables.

Conventions (see docs/link.md):

- A waypoint is ``MAV_CMD_NAV_WAYPOINT`` with param2 = acceptance radius = watch radius
  (m). Local waypoints use ``MAV_FRAME_LOCAL_NED``; in MISSION_ITEM_INT x, y are
  metres * 1e4 (MAVLink spec for local frames), in MISSION_ITEM plain metres.
  Global frames (GLOBAL, GLOBAL_RELATIVE_ALT and their _INT variants) carry lat/lon,
  degE7 in MISSION_ITEM_INT and degrees in MISSION_ITEM; they are converted to local NED
  around a geodetic origin with a flat-earth (equirectangular, WGS84 radii) approximation.
- Seq 0 is home (ArduPilot, QGC WPL files, MAVProxy): it is stored and echoed on
  download, but it is not a waypoint to track. If the server has no origin and home is
  in a global frame, home's lat/lon become the origin of the local frame.
  :func:`upload_mission` always sends a home item at seq 0 (local (0, 0), or the origin).
- A new mission replaces the stored one only when the whole upload succeeded.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from os import PathLike

from auvlog.link import Datagram, Link, LinkStats, MAVLinkMessage, mavlink2
from sim.waypoints import Waypoint

__all__ = [
    "GLOBAL_FRAMES",
    "LOCAL_FRAMES",
    "GeoOrigin",
    "MissionError",
    "MissionItem",
    "MissionServer",
    "MissionUploader",
    "UploadResult",
    "Waypoint",
    "WaypointFileError",
    "download_mission",
    "global_to_local",
    "item_from_msg",
    "item_to_msg",
    "items_to_waypoints",
    "local_to_global",
    "read_qgc_wpl",
    "upload_mission",
    "waypoints_to_items",
    "write_qgc_wpl",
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

# WGS84
_WGS84_A = 6378137.0
_WGS84_F = 1.0 / 298.257223563
_WGS84_E2 = _WGS84_F * (2.0 - _WGS84_F)


class WaypointFileError(ValueError):
    """A malformed waypoint file; the message names the file and line."""


class MissionError(RuntimeError):
    """A mission transfer failed: ``ack`` is the MAV_MISSION_RESULT (None = timeout)."""

    def __init__(self, message: str, ack: int | None = None) -> None:
        super().__init__(message)
        self.ack = ack


@dataclass(frozen=True)
class GeoOrigin:
    """Geodetic origin of the local NED frame: lat_deg, lon_deg (degrees), alt_m (m)."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0


def _radii(lat0_deg: float) -> tuple[float, float]:
    """(meridian radius, prime-vertical radius) in metres at latitude lat0_deg."""
    s = math.sin(math.radians(lat0_deg))
    w = 1.0 - _WGS84_E2 * s * s
    r_n = _WGS84_A / math.sqrt(w)
    r_m = _WGS84_A * (1.0 - _WGS84_E2) / (w * math.sqrt(w))
    return r_m, r_n


def global_to_local(lat_deg: float, lon_deg: float, origin: GeoOrigin) -> tuple[float, float]:
    """(north m, east m) of lat/lon (degrees) from origin, flat-earth (equirectangular).

    Uses the WGS84 meridian and prime-vertical radii at the origin latitude; the error
    grows with the square of the distance (well under 1 m within a few km).
    """
    r_m, r_n = _radii(origin.lat_deg)
    dlat = math.radians(lat_deg - origin.lat_deg)
    dlon_deg = (lon_deg - origin.lon_deg + 180.0) % 360.0 - 180.0
    dlon = math.radians(dlon_deg)
    return dlat * r_m, dlon * r_n * math.cos(math.radians(origin.lat_deg))


def local_to_global(x_m: float, y_m: float, origin: GeoOrigin) -> tuple[float, float]:
    """(lat deg, lon deg) of local north x_m / east y_m (m): inverse of global_to_local."""
    r_m, r_n = _radii(origin.lat_deg)
    lat = origin.lat_deg + math.degrees(x_m / r_m)
    lon = origin.lon_deg + math.degrees(y_m / (r_n * math.cos(math.radians(origin.lat_deg))))
    lon = (lon + 180.0) % 360.0 - 180.0
    return lat, lon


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


# ---------------------------------------------------------------------------------------
# Vehicle side
# ---------------------------------------------------------------------------------------

IDLE = "idle"
RECEIVING = "receiving"


class MissionServer:
    """Vehicle side of the mission protocol (upload, download, clear, set current).

    system_id/component_id: this vehicle's ids (messages targeted elsewhere are ignored;
    target 0 = broadcast). origin: geodetic origin for global items (else taken from a
    global home at seq 0). home_seq0: treat seq 0 as home (ArduPilot convention).
    timeout_s/retries: re-send MISSION_REQUEST_INT after timeout_s (s) of silence, up to
    retries times, then cancel. default_radius_m: radius (m) used for param2 == 0 (None:
    param2 == 0 is an error). local_int_scale: MISSION_ITEM_INT units per metre in local
    frames (1e4 per spec; MAVProxy sends local items scaled 1e7, see docs/link.md).
    stats: a LinkStats whose ``resent`` / ``duplicates`` also count this server's
    retransmissions and duplicate items.

    ``now`` arguments are ``time.monotonic()`` seconds.
    """

    def __init__(
        self,
        *,
        system_id: int = 1,
        component_id: int = 1,
        origin: GeoOrigin | None = None,
        home_seq0: bool = True,
        timeout_s: float = 1.5,
        retries: int = 5,
        max_items: int = 1000,
        default_radius_m: float | None = None,
        local_int_scale: float = LOCAL_INT_SCALE,
        stats: LinkStats | None = None,
    ) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self.origin = origin
        self.home_seq0 = home_seq0
        self.timeout_s = timeout_s
        self.retries = retries
        self.max_items = max_items
        self.default_radius_m = default_radius_m
        self.local_int_scale = local_int_scale
        self.stats = stats
        #: Stored (last completed) mission, home included.
        self.items: list[MissionItem] = []
        #: Waypoints of the stored mission (home excluded), local NED.
        self.waypoints: list[Waypoint] = []
        #: Origin used for the stored mission's global items (or None).
        self.mission_origin: GeoOrigin | None = origin
        #: Current mission seq (MISSION_SET_CURRENT / set_current).
        self.current_seq = 0
        #: Incremented whenever the stored mission changes (upload accepted, clear).
        self.version = 0
        #: Result of the last finished upload (MAV_MISSION_RESULT) and a reason text.
        self.last_result: int | None = None
        self.last_error: str | None = None
        self.resent = 0
        self.duplicates = 0
        self.state = IDLE
        self._partner: tuple[int, int] = (0, 0)
        self._count = 0
        self._expected = 0
        self._rx: list[MissionItem] = []
        self._last_tx = 0.0
        self._tries = 0
        self._done_ack: int | None = None  # result of the last finished upload

    # -- helpers ---------------------------------------------------------------------------
    def _for_me(self, msg: MAVLinkMessage) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.system_id) and tc in (0, self.component_id)

    def _ack(self, partner: tuple[int, int], result: int) -> MAVLinkMessage:
        return M.MAVLink_mission_ack_message(partner[0], partner[1], result, MISSION)

    def _request(self) -> MAVLinkMessage:
        ps, pc = self._partner
        return M.MAVLink_mission_request_int_message(ps, pc, self._expected, MISSION)

    def _fail(self, result: int, reason: str) -> list[MAVLinkMessage]:
        self._done_ack = result
        self.last_result = result
        self.last_error = reason
        partner = self._partner
        self.state = IDLE
        self._rx = []
        return [self._ack(partner, result)]

    @property
    def current_waypoint_index(self) -> int:
        """Index into :attr:`waypoints` of the current item (seq minus home)."""
        return max(self.current_seq - (1 if self.home_seq0 else 0), 0)

    def set_current(self, seq: int) -> MAVLinkMessage:
        """Set the current mission seq (the vehicle advanced); returns MISSION_CURRENT."""
        if 0 <= seq < max(len(self.items), 1):
            self.current_seq = seq
        return self.mission_current()

    def mission_current(self) -> MAVLinkMessage:
        """MISSION_CURRENT for the current seq and mission size."""
        return M.MAVLink_mission_current_message(self.current_seq, len(self.items))

    # -- protocol ----------------------------------------------------------------------
    def handle(self, msg: MAVLinkMessage, now: float | None = None) -> list[MAVLinkMessage]:
        """Process one received message; return the messages to send (maybe [])."""
        t = msg.get_type()
        if not t.startswith("MISSION_") or not self._for_me(msg):
            return []
        if now is None:
            now = time.monotonic()
        mtype = getattr(msg, "mission_type", MISSION)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if t == "MISSION_COUNT":
            return self._on_count(msg, src, mtype, now)
        if t in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return self._on_item(msg, src, mtype, now)
        if t in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            return self._on_request(msg, src, mtype, t == "MISSION_REQUEST_INT")
        if t == "MISSION_REQUEST_LIST":
            if mtype != MISSION:
                return [M.MAVLink_mission_count_message(src[0], src[1], 0, mtype)]
            return [M.MAVLink_mission_count_message(src[0], src[1], len(self.items), MISSION)]
        if t == "MISSION_CLEAR_ALL":
            if mtype != MISSION:
                return [self._ack(src, M.MAV_MISSION_UNSUPPORTED)]
            if self.state == RECEIVING:
                self.state = IDLE
                self._rx = []
            self._store([], None)
            return [self._ack(src, M.MAV_MISSION_ACCEPTED)]
        if t == "MISSION_SET_CURRENT":
            return [self.set_current(int(msg.seq))]
        return []  # MISSION_ACK (end of a download) and others: nothing to do

    def _on_count(
        self, msg: MAVLinkMessage, src: tuple[int, int], mtype: int, now: float
    ) -> list[MAVLinkMessage]:
        if mtype != MISSION:
            return [self._ack(src, M.MAV_MISSION_UNSUPPORTED)]
        count = int(msg.count)
        if self.state == RECEIVING:
            if src != self._partner:
                return [self._ack(src, M.MAV_MISSION_DENIED)]
            if count == self._count and self._expected == 0:
                # the COUNT was resent (our first request was lost): ask again
                self._bump_dup()
                self._last_tx = now
                return [self._request()]
        if count == 0:
            self.state = IDLE
            self._store([], None)
            self.last_result = M.MAV_MISSION_ACCEPTED
            self.last_error = None
            return [self._ack(src, M.MAV_MISSION_ACCEPTED)]
        self._partner = src
        if count > self.max_items:
            return self._fail(M.MAV_MISSION_NO_SPACE, f"count {count} > {self.max_items}")
        self.state = RECEIVING
        self._done_ack = None
        self._count = count
        self._expected = 0
        self._rx = []
        self._tries = 0
        self._last_tx = now
        return [self._request()]

    def _on_item(
        self, msg: MAVLinkMessage, src: tuple[int, int], mtype: int, now: float
    ) -> list[MAVLinkMessage]:
        if mtype != MISSION or src != self._partner:
            return []
        if self.state != RECEIVING:
            # the GCS re-sends the last item when our final ACK was lost: ack again
            if self._done_ack is not None and int(msg.seq) == self._count - 1:
                self._bump_dup()
                return [self._ack(src, self._done_ack)]
            return []
        seq = int(msg.seq)
        if seq < self._expected:  # duplicate: the GCS did not see our next request
            self._bump_dup()
            self._last_tx = now
            return [self._request()]
        if seq != self._expected:
            return self._fail(
                M.MAV_MISSION_INVALID_SEQUENCE, f"got item {seq}, expected {self._expected}"
            )
        item = item_from_msg(msg, self.local_int_scale)
        is_home = self.home_seq0 and seq == 0
        res = _check_item(item, is_home, self.default_radius_m)
        if res != M.MAV_MISSION_ACCEPTED:
            return self._fail(res, f"item {seq}: {_result_name(res)}")
        self._rx.append(item)
        self._expected += 1
        self._tries = 0
        self._last_tx = now
        if self._expected < self._count:
            return [self._request()]
        try:
            wps, origin = items_to_waypoints(
                self._rx, self.origin, home_seq0=self.home_seq0,
                default_radius_m=self.default_radius_m,
            )
        except MissionError as e:
            return self._fail(e.ack or M.MAV_MISSION_ERROR, str(e))
        partner = self._partner
        self._store(self._rx, origin, wps)
        self.state = IDLE
        self._done_ack = M.MAV_MISSION_ACCEPTED
        self.last_result = M.MAV_MISSION_ACCEPTED
        self.last_error = None
        return [self._ack(partner, M.MAV_MISSION_ACCEPTED)]

    def _on_request(
        self, msg: MAVLinkMessage, src: tuple[int, int], mtype: int, as_int: bool
    ) -> list[MAVLinkMessage]:
        if mtype != MISSION:
            return []
        seq = int(msg.seq)
        if not 0 <= seq < len(self.items):
            return [self._ack(src, M.MAV_MISSION_INVALID_SEQUENCE)]
        item = replace(self.items[seq], current=1 if seq == self.current_seq else 0)
        return [item_to_msg(item, src[0], src[1], use_int=as_int,
                            local_int_scale=self.local_int_scale)]

    def _store(
        self,
        items: list[MissionItem],
        origin: GeoOrigin | None,
        wps: list[Waypoint] | None = None,
    ) -> None:
        self.items = list(items)
        self.waypoints = list(wps or [])
        self.mission_origin = origin
        self.current_seq = 1 if (self.home_seq0 and len(items) > 1) else 0
        self.version += 1
        self._rx = []

    def _bump_dup(self) -> None:
        self.duplicates += 1
        if self.stats is not None:
            self.stats.duplicates += 1

    def poll(self, now: float) -> list[MAVLinkMessage]:
        """Retries and timeouts at now (s, monotonic); returns messages to send."""
        if self.state != RECEIVING or now - self._last_tx < self.timeout_s:
            return []
        if self._tries >= self.retries:
            return self._fail(
                M.MAV_MISSION_OPERATION_CANCELLED,
                f"timeout waiting for item {self._expected} of {self._count}",
            )
        self._tries += 1
        self.resent += 1
        if self.stats is not None:
            self.stats.resent += 1
        self._last_tx = now
        return [self._request()]


# ---------------------------------------------------------------------------------------
# Ground side
# ---------------------------------------------------------------------------------------


@dataclass
class UploadResult:
    """Outcome of an upload: ack (MAV_MISSION_RESULT, None = timeout), items sent,
    resent (retransmissions), duration_s (s)."""

    ack: int | None
    items: int
    resent: int = 0
    duration_s: float = 0.0
    requested: set[int] = field(default_factory=set)

    @property
    def ok(self) -> bool:
        """True if the vehicle acknowledged MAV_MISSION_ACCEPTED."""
        return self.ack == M.MAV_MISSION_ACCEPTED


class MissionUploader:
    """Ground side of an upload, as a state machine like :class:`MissionServer`.

    :meth:`start` returns MISSION_COUNT; feed received messages to :meth:`handle` and
    call :meth:`poll`; when :attr:`done`, :attr:`result` holds the outcome. If nothing
    is heard for timeout_s (s), the last message (COUNT or the last item) is re-sent, at
    most retries times in a row. system_id/component_id: our ids, to ignore requests
    addressed to someone else (None: accept any target).
    """

    def __init__(
        self,
        items: Sequence[MissionItem],
        *,
        target_system: int = 1,
        target_component: int = 1,
        system_id: int | None = None,
        component_id: int | None = None,
        timeout_s: float = 1.0,
        retries: int = 5,
        stats: LinkStats | None = None,
    ) -> None:
        self.items = list(items)
        self.target = (target_system, target_component)
        self.ids = (system_id, component_id)
        self.timeout_s = timeout_s
        self.retries = retries
        self.stats = stats
        self.done = False
        self.result = UploadResult(None, len(self.items))
        self._last: list[MAVLinkMessage] = []
        self._last_tx = 0.0
        self._t0 = 0.0
        self._tries = 0

    def _from_target(self, msg: MAVLinkMessage) -> bool:
        ts, tc = self.target
        if ts and msg.get_srcSystem() != ts:
            return False
        if tc and msg.get_srcComponent() != tc:
            return False
        sid, cid = self.ids
        mts = getattr(msg, "target_system", 0)
        mtc = getattr(msg, "target_component", 0)
        return (sid is None or mts in (0, sid)) and (cid is None or mtc in (0, cid))

    def start(self, now: float) -> list[MAVLinkMessage]:
        """Begin: the MISSION_COUNT to send."""
        self._t0 = now
        self._last_tx = now
        self._last = [
            M.MAVLink_mission_count_message(*self.target, len(self.items), MISSION)
        ]
        return list(self._last)

    def handle(self, msg: MAVLinkMessage, now: float) -> list[MAVLinkMessage]:
        """Process one received message; return the messages to send."""
        if self.done:
            return []
        t = msg.get_type()
        if t not in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"):
            return []
        if not self._from_target(msg) or getattr(msg, "mission_type", MISSION) != MISSION:
            return []
        if t == "MISSION_ACK":
            self.done = True
            self.result.ack = int(msg.type)
            self.result.duration_s = now - self._t0
            return []
        seq = int(msg.seq)
        if not 0 <= seq < len(self.items):
            return []
        if seq in self.result.requested:
            self.result.resent += 1
            if self.stats is not None:
                self.stats.resent += 1
        self.result.requested.add(seq)
        self._tries = 0
        self._last_tx = now
        self._last = [item_to_msg(self.items[seq], *self.target,
                                  use_int=t == "MISSION_REQUEST_INT")]
        return list(self._last)

    def poll(self, now: float) -> list[MAVLinkMessage]:
        """Timeout handling at now (s): re-send the last message, or give up."""
        if self.done or now - self._last_tx < self.timeout_s:
            return []
        if self._tries >= self.retries:
            self.done = True
            self.result.ack = None
            self.result.duration_s = now - self._t0
            return []
        self._tries += 1
        self.result.resent += 1
        if self.stats is not None:
            self.stats.resent += 1
        self._last_tx = now
        return list(self._last)


SendFn = Callable[[Sequence[MAVLinkMessage]], object]
RecvFn = Callable[[float], "Iterable[MAVLinkMessage] | Datagram | None"]


def _io(link_or_callables: Link | tuple[SendFn, RecvFn]) -> tuple[SendFn, RecvFn, Link | None]:
    if isinstance(link_or_callables, Link):
        lk = link_or_callables
        return lk.send, lk.recv, lk
    send, recv = link_or_callables
    return send, recv, None


def _messages(got: Iterable[MAVLinkMessage] | Datagram | None) -> list[MAVLinkMessage]:
    if got is None:
        return []
    if isinstance(got, Datagram):
        return got.messages
    return list(got)


def upload_mission(
    link_or_callables: Link | tuple[SendFn, RecvFn],
    waypoints: Sequence[Waypoint] | Sequence[MissionItem],
    *,
    timeout_s: float = 1.0,
    retries: int = 5,
    target_system: int = 1,
    target_component: int = 1,
    origin: GeoOrigin | None = None,
    frame: int = M.MAV_FRAME_LOCAL_NED,
    on_message: Callable[[MAVLinkMessage], None] | None = None,
) -> UploadResult:
    """Upload a mission and wait for the vehicle's MISSION_ACK; return the result.

    waypoints: Waypoint objects (converted by :func:`waypoints_to_items`: home at seq 0)
    or ready MissionItem objects (sent as given). link_or_callables: a Link, or
    ``(send, recv)`` where ``send(list_of_msgs)`` sends one datagram and
    ``recv(timeout_s)`` returns received messages (or a Datagram, or None).
    timeout_s (s) per message, retries per message. Messages not part of the transfer
    go to on_message. Raises MissionError if the vehicle rejects it or times out.
    """
    if waypoints and isinstance(waypoints[0], MissionItem):
        items = list(waypoints)  # type: ignore[arg-type]
    else:
        items = waypoints_to_items(waypoints, origin=origin, frame=frame)  # type: ignore[arg-type]
    send, recv, link = _io(link_or_callables)
    up = MissionUploader(
        items,
        target_system=target_system,
        target_component=target_component,
        system_id=link.system_id if link else None,
        component_id=link.component_id if link else None,
        timeout_s=timeout_s,
        retries=retries,
        stats=link.stats if link else None,
    )
    send(up.start(time.monotonic()))
    while not up.done:
        now = time.monotonic()
        wait = max(up._last_tx + up.timeout_s - now, 0.0)
        got = _messages(recv(min(wait, 0.5)))
        out: list[MAVLinkMessage] = []
        now = time.monotonic()
        for m in got:
            r = up.handle(m, now)
            if r:
                out.extend(r)
            elif on_message is not None and not m.get_type().startswith("MISSION_"):
                on_message(m)
        out.extend(up.poll(now))
        if out:
            send(out)
    res = up.result
    if not res.ok:
        raise MissionError(f"mission upload failed: {_result_name(res.ack)}", res.ack)
    return res


def download_mission(
    link_or_callables: Link | tuple[SendFn, RecvFn],
    *,
    timeout_s: float = 1.0,
    retries: int = 5,
    target_system: int = 1,
    target_component: int = 1,
) -> list[MissionItem]:
    """Download the vehicle's mission (MISSION_REQUEST_LIST, then MISSION_REQUEST_INT per
    item, then MISSION_ACK); return its items. Raises MissionError on timeout."""
    send, recv, _ = _io(link_or_callables)
    tgt = (target_system, target_component)
    ask: MAVLinkMessage = M.MAVLink_mission_request_list_message(*tgt, MISSION)
    count: int | None = None
    items: dict[int, MissionItem] = {}
    tries = 0
    send([ask])
    deadline = time.monotonic() + timeout_s
    while True:
        got = _messages(recv(max(deadline - time.monotonic(), 0.0)))
        progressed = False
        for m in got:
            if m.get_srcSystem() != target_system:
                continue
            t = m.get_type()
            if t == "MISSION_COUNT" and count is None and m.mission_type == MISSION:
                count = int(m.count)
                progressed = True
            elif t in ("MISSION_ITEM_INT", "MISSION_ITEM") and count is not None:
                if m.mission_type == MISSION and m.seq == len(items):
                    items[m.seq] = item_from_msg(m)
                    progressed = True
            elif t == "MISSION_ACK" and m.type != M.MAV_MISSION_ACCEPTED:
                raise MissionError(f"download refused: {_result_name(m.type)}", m.type)
        if count is not None and len(items) == count:
            send([M.MAVLink_mission_ack_message(*tgt, M.MAV_MISSION_ACCEPTED, MISSION)])
            return [items[k] for k in range(count)]
        if progressed:
            tries = 0
        elif time.monotonic() < deadline:
            continue
        else:
            tries += 1
            if tries > retries:
                raise MissionError("mission download timed out", None)
        if count is not None:
            ask = M.MAVLink_mission_request_int_message(*tgt, len(items), MISSION)
        send([ask])
        deadline = time.monotonic() + timeout_s


# ---------------------------------------------------------------------------------------
# QGC WPL 110
# ---------------------------------------------------------------------------------------

_WPL_HEADER = "QGC WPL 110"


def read_qgc_wpl(path: str | PathLike[str]) -> list[MissionItem]:
    """Items of a QGC WPL 110 file (12 whitespace-separated columns per line; '#' comments
    and blank lines skipped). Raises WaypointFileError naming file and line."""
    p = str(path)
    try:
        with open(p, encoding="utf-8") as f:
            lines = f.read().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise WaypointFileError(f"{p}: cannot read: {e}") from e
    if not lines or lines[0].strip() != _WPL_HEADER:
        first = lines[0].strip()[:40] if lines else "(empty file)"
        raise WaypointFileError(f"{p}:1: expected header {_WPL_HEADER!r}, got {first!r}")
    items: list[MissionItem] = []
    for lineno, raw in enumerate(lines[1:], start=2):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        a = line.split()
        if len(a) != 12:
            raise WaypointFileError(f"{p}:{lineno}: expected 12 columns, got {len(a)}")
        try:
            ints = [int(a[k]) for k in (0, 1, 2, 3, 11)]
        except ValueError:
            raise WaypointFileError(
                f"{p}:{lineno}: index/current/frame/command/autocontinue must be integers"
            ) from None
        try:
            fl = [float(a[k]) for k in range(4, 11)]
        except ValueError as e:
            raise WaypointFileError(f"{p}:{lineno}: bad number: {e}") from None
        seq, current, frame, command, autocontinue = ints
        if seq != len(items):
            raise WaypointFileError(f"{p}:{lineno}: index {seq}, expected {len(items)}")
        if not 0 <= frame <= 255 or not 0 <= command <= 65535:
            raise WaypointFileError(f"{p}:{lineno}: frame/command out of range")
        items.append(MissionItem(seq, frame, command, current, autocontinue, *fl))
    return items


def _fmt(v: float) -> str:
    return repr(float(v))


def write_qgc_wpl(path: str | PathLike[str], items: Sequence[MissionItem]) -> None:
    """Write items as a QGC WPL 110 file (tab separated; floats written exactly)."""
    rows = [_WPL_HEADER]
    for k, it in enumerate(items):
        rows.append("\t".join([
            str(k), str(int(it.current)), str(int(it.frame)), str(int(it.command)),
            _fmt(it.param1), _fmt(it.param2), _fmt(it.param3), _fmt(it.param4),
            _fmt(it.x), _fmt(it.y), _fmt(it.z), str(int(it.autocontinue)),
        ]))
    with open(str(path), "w", encoding="utf-8") as f:
        f.write("\n".join(rows) + "\n")
