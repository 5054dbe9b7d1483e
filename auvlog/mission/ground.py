"""Ground side of the MAVLink mission protocol (mission type MISSION).

:class:`MissionUploader` is the upload as a state machine shaped like
:class:`~auvlog.mission.vehicle.MissionServer`; :func:`upload_mission` and
:func:`download_mission` are blocking drivers over a :class:`~auvlog.link.Link` or a
pair of callables. :func:`upload_mission` always sends a home item at seq 0 (local
(0, 0), or the origin).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field

from auvlog.link import Datagram, Link, LinkStats, MAVLinkMessage, mavlink2
from auvlog.mission.geodesy import GeoOrigin
from auvlog.mission.items import (
    MISSION,
    MissionError,
    MissionItem,
    _result_name,
    item_from_msg,
    item_to_msg,
    waypoints_to_items,
)
from auvlog.sim.waypoints import Waypoint

__all__ = ["MissionUploader", "UploadResult", "download_mission", "upload_mission"]

M = mavlink2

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

