"""HEARTBEAT at a fixed wall-clock period, and how long the peer has been silent.

Each process bundles its HEARTBEAT into a step's datagram (:meth:`Heartbeat.poll`), and
watches its :class:`~auvlog.link.Link` for a peer that went quiet
(:meth:`Heartbeat.peer_silent_for`).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink2

if TYPE_CHECKING:
    # only for annotations: auvlog.link re-exports Heartbeat, so a runtime import would
    # be circular
    from auvlog.link import Link

__all__ = ["Heartbeat"]


class Heartbeat:
    """HEARTBEAT at a fixed wall-clock period, plus peer-silence tracking.

    ``now`` arguments are ``time.monotonic()`` seconds. :meth:`poll` returns
    ``[HEARTBEAT]`` when due (bundle it into the step's datagram) or ``[]``.
    :meth:`peer_silent_for` is the time since the link last accepted a packet that proves
    the peer lives (``Link.last_peer_monotonic``: from the peer's ids, of the types it
    must send; or since construction if none came, or if there is no link).
    """

    def __init__(
        self,
        link: Link | None = None,
        *,
        mav_type: int = mavlink2.MAV_TYPE_SUBMARINE,
        autopilot: int = mavlink2.MAV_AUTOPILOT_GENERIC,
        base_mode: int = 0,
        custom_mode: int = 0,
        system_status: int = mavlink2.MAV_STATE_ACTIVE,
        period_s: float = 1.0,
        now: float | None = None,
    ) -> None:
        self.link = link
        self.period_s = period_s
        self.mav_type = mav_type
        self.autopilot = autopilot
        self.base_mode = base_mode
        self.custom_mode = custom_mode
        self.system_status = system_status
        t0 = time.monotonic() if now is None else now
        self._next = t0  # first one is due immediately
        self._created = t0

    def message(self) -> mavlink2.MAVLink_heartbeat_message:
        """A HEARTBEAT with the current type/mode/status fields."""
        return mavlink2.MAVLink_heartbeat_message(
            self.mav_type, self.autopilot, self.base_mode, self.custom_mode,
            self.system_status, 3,
        )

    def due(self, now: float) -> bool:
        """True if a HEARTBEAT should go out at now (s, monotonic)."""
        return now >= self._next

    def poll(self, now: float) -> list[mavlink2.MAVLink_message]:
        """[HEARTBEAT] if due at now (and schedule the next), else []."""
        if now < self._next:
            return []
        # catch up without bursts after a stall
        self._next = max(self._next + self.period_s, now + 0.5 * self.period_s)
        return [self.message()]

    def peer_silent_for(self, now: float) -> float:
        """Seconds since the last proof of life from the peer (or since start)."""
        last = self.link.last_peer_monotonic if self.link is not None else None
        return now - (self._created if last is None else last)

