"""Vehicle side of the MAVLink mission protocol (mission type MISSION).

:class:`MissionServer` is a small explicit state machine: feed it every received message
(:meth:`MissionServer.handle`) and call :meth:`MissionServer.poll` regularly; send what
they return. A new mission replaces the stored one only when the whole upload succeeded.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace

from auvlog.link import LinkStats, MAVLinkMessage, mavlink2
from auvlog.mission.geodesy import GeoOrigin, local_to_global
from auvlog.mission.items import (
    GLOBAL_FRAMES,
    LOCAL_FRAMES,
    LOCAL_INT_SCALE,
    MISSION,
    MissionError,
    MissionItem,
    _check_item,
    _result_name,
    item_from_msg,
    item_to_msg,
    items_to_waypoints,
)
from auvlog.sim.waypoints import Waypoint

__all__ = ["MissionServer"]

M = mavlink2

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
        download_global: bool = False,
        check: Callable[[list[Waypoint]], tuple[int, str] | None] | None = None,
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
        #: Download every item in MAV_FRAME_GLOBAL_INT (local ones converted with origin).
        self.download_global = download_global and origin is not None
        #: A whole mission's check: its waypoints (home excluded) -> (index, reason) or None.
        self.check = check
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
        if self.check is not None and wps:
            bad = self.check(wps)
            if bad is not None:
                return self._fail(M.MAV_MISSION_INVALID, f"item {bad[0] + 1}: {bad[1]}")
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
        if self.download_global and item.frame in LOCAL_FRAMES and self.origin is not None:
            lat, lon = local_to_global(item.x, item.y, self.origin)
            item = replace(item, frame=M.MAV_FRAME_GLOBAL_INT, x=lat, y=lon, z=-item.z)
        elif self.download_global and item.frame in GLOBAL_FRAMES:
            item = replace(item, frame=M.MAV_FRAME_GLOBAL_INT)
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

