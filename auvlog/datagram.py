"""What a :class:`~auvlog.link.Link` hands over: a received datagram, the summary of a
rejected one, and the hooks that see them (re-exported by :mod:`auvlog.link`)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink2

from auvlog.codec import Packet

__all__ = ["REJECTED_HEAD_BYTES", "RX", "SCREENED", "TX", "Datagram", "DatagramHook",
           "MAVLinkMessage", "RejectHook", "Rejected", "finite_fields"]

MAVLinkMessage = mavlink2.MAVLink_message

#: Direction codes passed to :data:`DatagramHook`.
TX = 1
RX = 2

#: ``on_datagram(direction, data, wall_time_ns, peer, accepted)``: direction is :data:`TX`
#: or :data:`RX`, peer is ``"host:port"``, accepted is True for every sent datagram and, for
#: a received one, whether at least one packet in it was accepted.
DatagramHook = Callable[[int, bytes, int, str, bool], None]

#: How many leading bytes of a rejected datagram its :class:`Rejected` summary keeps.
REJECTED_HEAD_BYTES = 16
SCREENED = "screened"  #: reason of a datagram ``Link.recv_screened`` dropped unparsed


@dataclass(slots=True)
class Datagram:
    """One received UDP datagram.

    ``packets`` are the accepted packets in wire order (:class:`auvlog.codec.Packet`:
    fields unpacked, no pymavlink object: the hot path reads them); ``messages`` the same
    as pymavlink message objects (built on first use); ``data`` the raw bytes; ``peer``
    the sender (host, port); ``wall_time_ns`` ``time.time_ns()`` at receipt; ``accepted``
    whether at least one packet was accepted.
    """

    packets: list[Packet]
    data: bytes
    peer: tuple[str, int]
    wall_time_ns: int
    accepted: bool
    #: Why nothing in it was accepted (a :class:`Rejected` reason), "" when accepted.
    reason: str = ""
    _messages: list[MAVLinkMessage] | None = field(default=None, repr=False, compare=False)

    @property
    def messages(self) -> list[MAVLinkMessage]:
        """The accepted packets as pymavlink message objects, in wire order."""
        if self._messages is None:
            self._messages = [p.message() for p in self.packets]
        return self._messages


@dataclass(frozen=True, slots=True)
class Rejected:
    """A bounded summary of one received datagram with no accepted packet.

    ``size``: its length (bytes); ``peer``: the sender, ``"host:port"``; ``reason``: the
    :class:`LinkStats` counter that rejected it (``oversize``, ``parse_errors``,
    ``bad_crc``, ``unknown_msgid``, ``unsigned_rejected``, ``bad_signature``,
    ``replayed``; ``empty`` for a 0-byte datagram); ``wall_time_ns``: ``time.time_ns()`` at
    receipt; ``head``: its first :data:`REJECTED_HEAD_BYTES` bytes (enough to tell garbage
    from MAVLink and read a header, never a whole packet to replay).
    """

    size: int
    peer: str
    reason: str
    wall_time_ns: int
    head: bytes


#: ``on_rejected(summary)``: called instead of :data:`DatagramHook` for a received datagram
#: with no accepted packet, when set (see :class:`Link`).
RejectHook = Callable[[Rejected], None]


def finite_fields(msg: MAVLinkMessage) -> bool:
    """True if every float field (and every float in an array field) of msg is finite."""
    for name in msg.get_fieldnames():
        v = getattr(msg, name, None)
        if isinstance(v, float):
            if not math.isfinite(v):
                return False
        elif isinstance(v, list):
            for e in v:
                if isinstance(e, float) and not math.isfinite(e):
                    return False
    return True
