"""MAVLink 2 packing and unpacking without pymavlink's per-packet Python, same bytes.

pymavlink builds every packet through several layers of generic Python (header objects,
CRC objects, list juggling of fields): about 4.5 us to pack one signed packet and 5 us to
decode one here, which is most of a lockstep step's own work (docs/link.md). This module
does the same with one precomputed ``struct.Struct`` per message type, ``fastcrc`` (the C
CRC that pymavlink itself uses) and ``hashlib``: the bytes it packs and the message
objects it decodes are those of pymavlink (``tests/test_codec.py`` checks every message of
the common dialect against pymavlink, signed and unsigned).

What it does not handle it hands to pymavlink: message types with a ``char[]`` (string)
field, MAVLink 1 packets and unknown message ids.

The hot path of a lockstep step needs no message objects at all: :class:`Outgoing` is a
message as (message id, wire values), packed by :func:`pack_values`, and :class:`Packet`
is a received packet whose fields are read from its unpacked wire tuple
(:meth:`Packet.get`); its pymavlink object is built only when asked for
(:meth:`Packet.message`).
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass
from operator import attrgetter, itemgetter
from typing import Any, NamedTuple

from fastcrc import crc16
from pymavlink.dialects.v20 import common as mavlink2

__all__ = ["SPECS", "Outgoing", "Packet", "Spec", "decode", "pack", "pack_values", "spec_of",
           "unpack_values"]

_HEADER = struct.Struct("<BBBBBBBHB")  # marker, len, incompat, compat, seq, sys, comp, id
_CRC = struct.Struct("<H")
_SIGN_HEAD = struct.Struct("<BQ")  # link id, timestamp (the first 6 bytes of it are sent)
_SIGNED = mavlink2.MAVLINK_IFLAG_SIGNED
_mcrf4xx = crc16.mcrf4xx
_sha256 = hashlib.sha256
_Header = mavlink2.MAVLink_header


@dataclass(frozen=True, slots=True)
class Spec:
    """Everything needed to pack or unpack one message type, computed once.

    ``wire`` packs the payload in wire order (fields sorted by size, arrays flattened);
    ``args`` turns an unpacked wire tuple into constructor arguments; ``values`` turns a
    message object into the wire tuple; ``index`` maps a field name to (first position in
    the wire tuple, array length or 0 for a scalar); ``name`` is the message type name.
    """

    cls: type
    msgid: int
    crc_extra: bytes
    wire: struct.Struct
    args: Any
    values: Any
    index: dict[str, tuple[int, int]]
    name: str


def _spec(cls: type) -> Spec | None:
    if any(t.startswith("char") for t in cls.fieldtypes):
        return None
    # Wire layout: ordered_fieldnames, each repeated array_length times (0 = scalar).
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    start: dict[str, int] = {}
    pos = 0
    for name in cls.ordered_fieldnames:
        start[name] = pos
        pos += lengths[name] or 1
    if pos != len(cls.unpacker.unpack(bytes(cls.unpacker.size))):
        return None  # a layout this module does not understand: leave it to pymavlink
    arrays = {n for n, k in lengths.items() if k}
    if not arrays and len(lengths) > 1:  # C getters both ways
        args = itemgetter(*[start[n] for n in cls.fieldnames])
        get = attrgetter(*cls.ordered_fieldnames)
    elif not arrays:
        name = cls.fieldnames[0]

        def args(t: tuple) -> tuple:
            return t

        def get(m: Any, name: str = name) -> tuple:
            return (getattr(m, name),)
    else:
        slots = [(start[n], lengths[n]) for n in cls.fieldnames]

        def args(t: tuple, slots: list[tuple[int, int]] = slots) -> list:
            return [t[s] if k == 0 else list(t[s:s + k]) for s, k in slots]

        order = [(n, lengths[n]) for n in cls.ordered_fieldnames]

        def get(m: Any, order: list[tuple[str, int]] = order) -> list:
            out: list = []
            for n, k in order:
                v = getattr(m, n)
                if k:
                    out.extend(v[:k])
                else:
                    out.append(v)
            return out

    index = {n: (start[n], lengths[n]) for n in cls.ordered_fieldnames}
    return Spec(cls, cls.id, bytes([cls.crc_extra]), cls.unpacker, args, get, index,
                cls.msgname)


#: Message id -> Spec for every common-dialect message this module packs itself.
SPECS: dict[int, Spec] = {
    mid: s for mid, cls in mavlink2.mavlink_map.items() if (s := _spec(cls)) is not None
}
# By class for packing: a message with a field called "id" (RAW_IMU) hides the class's.
_BY_CLASS: dict[type, Spec] = {s.cls: s for s in SPECS.values()}


def spec_of(cls: type) -> Spec:
    """The Spec of a pymavlink message class (KeyError for one this module leaves to
    pymavlink: string fields)."""
    return _BY_CLASS[cls]


class Outgoing(NamedTuple):
    """A message to send, as its Spec and its values in wire order (``spec.wire``'s
    format: arrays flattened): what :func:`pack_values` packs, no message object."""

    spec: Spec
    values: tuple


def pack(msg: Any, mav: mavlink2.MAVLink) -> bytes:
    """``msg.pack(mav)``, faster: the same bytes, the same use of ``mav``'s sequence number,
    ids and signing state (the signing timestamp advances by one per signed packet).
    ``msg`` may also be an :class:`Outgoing`."""
    if type(msg) is Outgoing:
        return pack_values(msg.spec, msg.values, mav)
    spec = _BY_CLASS.get(type(msg))
    if spec is None:
        return msg.pack(mav)
    return pack_values(spec, spec.values(msg), mav)


def pack_values(spec: Spec, values: Any, mav: mavlink2.MAVLink) -> bytes:
    """One packet of ``spec``'s type from its wire-order values (see :func:`pack`)."""
    payload = spec.wire.pack(*values)
    if payload[-1] == 0:  # MAVLink 2 drops trailing zeros, keeping at least one byte
        payload = payload.rstrip(b"\x00") or b"\x00"
    signing = mav.signing
    sign = signing.sign_outgoing
    mid = spec.msgid
    head = _HEADER.pack(0xFD, len(payload), _SIGNED if sign else 0, 0, mav.seq, mav.srcSystem,
                        mav.srcComponent, mid & 0xFFFF, mid >> 16)
    body = head + payload
    crc = _mcrf4xx(spec.crc_extra, _mcrf4xx(body[1:], 0xFFFF))
    body += _CRC.pack(crc)
    if not sign:
        return body
    body += _SIGN_HEAD.pack(signing.link_id, signing.timestamp)[:7]
    signing.timestamp += 1
    return body + _sha256(signing.secret_key + body).digest()[:6]


def decode(pkt: bytes | bytearray, rx: mavlink2.MAVLink) -> Any:
    """``rx.decode(pkt)`` for one whole MAVLink 2 packet, faster, for a key-less ``rx``.

    Raises ``mavlink2.MAVError`` on a bad CRC, like pymavlink; MAVLink 1, unknown ids and
    message types with string fields go to ``rx.decode``.
    """
    if pkt[0] != 0xFD or len(pkt) < 12:
        return rx.decode(bytearray(pkt))
    mid = pkt[7] | (pkt[8] << 8) | (pkt[9] << 16)
    spec = SPECS.get(mid)
    if spec is None:
        return rx.decode(bytearray(pkt))
    mlen = pkt[1]
    end = 10 + mlen
    if len(pkt) != end + 2 + (13 if pkt[2] & _SIGNED else 0):
        return rx.decode(bytearray(pkt))  # pymavlink says what is wrong with it
    crc = pkt[end] | (pkt[end + 1] << 8)
    if crc != _mcrf4xx(spec.crc_extra, _mcrf4xx(bytes(pkt[1:end]), 0xFFFF)):
        raise mavlink2.MAVError(f"invalid MAVLink CRC in msgID {mid} 0x{crc:04x}")
    return _message(spec, unpack_values(spec, pkt), pkt)


def unpack_values(spec: Spec, pkt: bytes | bytearray) -> tuple:
    """The wire tuple of a whole MAVLink 2 packet of spec's type (length checked)."""
    size, mlen = spec.wire.size, pkt[1]
    if mlen == size:
        return spec.wire.unpack_from(pkt, 10)
    payload = bytes(pkt[10:10 + mlen])
    if mlen < size:
        payload += bytes(size - mlen)  # trailing zeros dropped by the sender
    else:
        payload = payload[:size]
    return spec.wire.unpack(payload)


def _message(spec: Spec, values: tuple, pkt: bytes | bytearray) -> Any:
    """The pymavlink object of a MAVLink 2 packet whose wire tuple is values."""
    m = spec.cls(*spec.args(values))
    m._signed = False
    m._msgbuf = bytearray(pkt)
    mlen = pkt[1]
    m._crc = pkt[10 + mlen] | (pkt[11 + mlen] << 8)
    m._header = _Header(spec.msgid, pkt[2], pkt[3], mlen, pkt[4], pkt[5], pkt[6])
    return m


class Packet:
    """One received packet that passed its checks (:mod:`auvlog.rxcheck`).

    ``name``: message type ("ATTITUDE"); ``sysid``/``compid``/``seq``: its header;
    ``raw``: its bytes; ``signed``/``link_id``: its signature (once checked). The fields
    are read with :meth:`get` from the wire tuple, without a pymavlink object; types
    this module leaves to pymavlink carry that object from the start.
    """

    __slots__ = (
        "_msg",
        "compid",
        "link_id",
        "name",
        "raw",
        "seq",
        "signed",
        "spec",
        "sysid",
        "values",
    )

    def __init__(self, spec: Spec | None, raw: bytes, values: tuple | None,
                 msg: Any = None) -> None:
        self.spec, self.raw, self.values, self._msg = spec, raw, values, msg
        self.signed, self.link_id = False, 0
        if msg is not None:
            h = msg._header
            self.name, self.sysid, self.compid, self.seq = (msg.get_type(), h.srcSystem,
                                                           h.srcComponent, h.seq)
        else:
            self.name, self.seq, self.sysid, self.compid = spec.name, raw[4], raw[5], raw[6]

    def get(self, field: str) -> Any:
        """A field's value (a list for an array field), as the pymavlink object has it."""
        if self.values is None:
            return getattr(self._msg, field)
        at, k = self.spec.index[field]
        return self.values[at] if k == 0 else list(self.values[at:at + k])

    def message(self) -> Any:
        """The pymavlink message object (built on first use, then kept)."""
        m = self._msg
        if m is None:
            m = self._msg = _message(self.spec, self.values, self.raw)
            if self.signed:
                m._signed, m._link_id = True, self.link_id
        return m
