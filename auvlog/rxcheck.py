"""What a received datagram's packets must pass before a :class:`~auvlog.link.Link`
delivers them: framing, CRC and message id, signature and replay, sequence accounting.

:class:`RxChecker` holds the per-sender state of one link's receive side and counts every
rejection in the link's :class:`LinkStats`. :meth:`RxChecker.parse` runs once per
datagram, all checks of a packet in one pass (the hot path of a lockstep loop), and hands
on :class:`auvlog.codec.Packet` s: fields unpacked, no pymavlink object built unless one
is asked for.

Signing (MAVLink 2 message signing, https://mavlink.io/en/guide/message_signing.html) is
checked here, not by pymavlink: the receive-side ``MAVLink`` object has no key, and
:class:`RxChecker` verifies the SHA-256 signature and the per-stream timestamp itself, so
that (a) unsigned, badly signed and replayed packets are told apart in the counters and
(b) a forged packet cannot advance a stream's timestamp (pymavlink's ``check_signature``
stores the timestamp before it compares the signature). See docs/link.md.
"""

from __future__ import annotations

import hashlib
import hmac
import struct
import time
from dataclasses import asdict, dataclass

from fastcrc import crc16
from pymavlink.dialects.v20 import common as mavlink2

from auvlog.codec import SPECS, Packet, Spec, decode, unpack_values

__all__ = [
    "NEW_STREAM_MAX_AGE",
    "RESYNC_AFTER",
    "SIGNING_EPOCH_UNIX_S",
    "LinkStats",
    "RxChecker",
    "StepRx",
    "signing_timestamp_now",
]

#: The signing timestamp epoch, 2015-01-01T00:00:00Z, in Unix seconds.
SIGNING_EPOCH_UNIX_S = 1420070400
#: A new signed stream is refused if its timestamp is more than this far behind the local
#: signing timestamp (10 µs units: 6,000,000 = one minute; the spec's and pymavlink's value).
NEW_STREAM_MAX_AGE = 6_000_000
#: After this many consecutive packets at/behind a sender's last sequence number that fill
#: no gap, the sender is taken to have restarted (or jumped >= 128) and is re-synchronised;
#: those packets are then not counted as duplicates.
RESYNC_AFTER = 8

_MARKER_V1 = mavlink2.PROTOCOL_MARKER_V1  # 0xFE
_MARKER_V2 = mavlink2.PROTOCOL_MARKER_V2  # 0xFD
_IFLAG_SIGNED = mavlink2.MAVLINK_IFLAG_SIGNED
_SIG_LEN = mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN  # 13
_V2_OVERHEAD = mavlink2.HEADER_LEN_V2 + 2  # header + CRC = 12
_V1_OVERHEAD = mavlink2.HEADER_LEN_V1 + 2  # 8
_MARKERS = (bytes([_MARKER_V2]), bytes([_MARKER_V1]))
_sha256 = hashlib.sha256
_compare = hmac.compare_digest
_mcrf4xx = crc16.mcrf4xx
# a signature's timestamp: 6 bytes read as 8 (the 2 after it are signature bytes), masked
_TS = struct.Struct("<Q")
_TS_MASK = (1 << 48) - 1


def signing_timestamp_now() -> int:
    """The current wall time as a MAVLink signing timestamp (10 µs units since 2015-01-01)."""
    return (time.time_ns() // 10_000) - SIGNING_EPOCH_UNIX_S * 100_000


@dataclass
class LinkStats:
    """Counters of one :class:`~auvlog.link.Link` (all counts; bytes are UDP payload bytes).

    Every received datagram counts in ``rx_datagrams``/``rx_bytes``. An ``oversize``
    datagram is dropped whole. Otherwise each packet in it is either accepted
    (``rx_packets``) or counted once in exactly one of ``bad_crc``, ``bad_signature``,
    ``unsigned_rejected``, ``replayed``, ``unknown_msgid``; bytes that do not frame as a
    packet (a run of garbage, a truncated packet, bad header flags) count one
    ``parse_errors`` per run. ``lost_by_sequence`` is inferred from gaps in the 8-bit
    sequence number per (sysid, compid) sender, modulo 256: a forward jump of the sequence
    by g + 1 counts g lost, a late (reordered) packet that fills such a gap within 128
    sequence numbers takes its loss back, and an accepted packet at or behind the last
    sequence number that fills no gap counts in ``duplicates`` (until RESYNC_AFTER such
    packets in a row re-synchronise the sender: a restart). ``rejected_values`` is
    for the caller (domain checks), ``resent`` for protocol retransmissions (mission
    upload retries) through this link. ``reflected`` counts packets that carry the
    receiver's own (sysid, compid): its own datagrams sent back (an echo), rejected
    before any other check, so that they can never pass as a peer's.
    """

    tx_packets: int = 0
    rx_packets: int = 0
    tx_bytes: int = 0
    rx_bytes: int = 0
    tx_datagrams: int = 0
    rx_datagrams: int = 0
    bad_crc: int = 0
    bad_signature: int = 0
    unsigned_rejected: int = 0
    replayed: int = 0
    lost_by_sequence: int = 0
    unknown_msgid: int = 0
    parse_errors: int = 0
    oversize: int = 0
    rejected_values: int = 0
    resent: int = 0
    duplicates: int = 0
    reflected: int = 0

    def as_dict(self) -> dict[str, int]:
        """All counters as a plain dict (field name -> count)."""
        return asdict(self)


class RxChecker:
    """The receive-side checks of one link and the per-sender state they keep.

    signing_key: 32-byte secret, or None to accept unsigned packets. mav: the link's
    sending ``MAVLink`` object; its ``signing.timestamp`` is the local signing time that
    a new stream is compared with, and it follows the timestamps of accepted packets
    (spec). stats: the link's counters. reject_own_ids: refuse packets from the ids of
    ``mav`` (the receiver's own: an echo of what it sent), counted ``reflected``.
    """

    def __init__(
        self, signing_key: bytes | None, mav: mavlink2.MAVLink, stats: LinkStats,
        reject_own_ids: bool = True,
    ) -> None:
        self.stats = stats
        #: The receiver's own (sysid, compid), refused on receipt; None: not checked.
        self.own_ids = (mav.srcSystem, mav.srcComponent) if reject_own_ids else None
        self._key = signing_key
        #: sha256 of the key, copied per packet (the key is hashed once: StepRx)
        self._hasher = _sha256(signing_key) if signing_key is not None else None
        self._mav = mav
        # A key-less decoder: decode() is stateless without a key, so the signature and
        # replay checks can be ours (see the module docstring).
        self._rx = mavlink2.MAVLink(None)
        self._streams: dict[tuple[int, int, int], int] = {}  # (link_id, sys, comp) -> ts
        self._last_seq: dict[tuple[int, int], int] = {}  # (sys, comp) -> seq
        self._missing: dict[tuple[int, int], set[int]] = {}  # seqs in gaps, < 128 old
        self._behind_run: dict[tuple[int, int], int] = {}  # consecutive "duplicates"
        #: Why the last datagram :meth:`parse` accepted nothing from was rejected: the
        #: :class:`LinkStats` counter of its last rejected packet ("parse_errors" for bytes
        #: that frame as no packet, "empty" for a 0-byte datagram). Set on rejection only.
        self.reason = ""

    def parse(self, data: bytes) -> list[Packet]:
        """Split a datagram into packets, check them and unpack their fields; count every
        rejection. One pass over the packets: framing, CRC, own ids, then signature and
        replay, with no pymavlink object for a message type :mod:`auvlog.codec` unpacks
        itself (the others are decoded by pymavlink, as before).

        The counters and :attr:`reason` are those of running each stage over all packets
        in turn: when packets reach the signature check and none passes, the reason is
        that of the last one the signature check refused."""
        st = self.stats
        own = self.own_ids
        key = self._key
        out: list[Packet] = []
        why = "parse_errors" if data else "empty"
        sig_why = ""  # the last signature-stage rejection of this datagram
        reached = False  # a packet passed framing, CRC and ids (so met the signature check)
        specs, crc16 = SPECS, _mcrf4xx
        for pkt in self._frames(data):
            spec = specs.get(pkt[7] | (pkt[8] << 8) | (pkt[9] << 16)) \
                if pkt[0] == _MARKER_V2 else None
            if spec is not None:  # the hot path: whole (framed), known, ours to unpack
                end = 10 + pkt[1]
                if (pkt[end] | (pkt[end + 1] << 8)) != crc16(spec.crc_extra,
                                                             crc16(pkt[1:end], 0xFFFF)):
                    st.bad_crc += 1
                    why = "bad_crc"
                    continue
                p = Packet(spec, pkt, unpack_values(spec, pkt))
            else:
                p = self._slow(pkt)
                if type(p) is str:
                    why = p
                    continue
            if own is not None and (p.sysid, p.compid) == own:
                # our own packet sent back: signed with our key and fresh as a new stream,
                # it would pass every check below (docs/reliability.md, echo attack)
                st.reflected += 1
                continue
            reached = True
            if key is not None:
                bad = self._signature(pkt, p, key)
                if bad:
                    sig_why = bad
                    continue
            out.append(p)
        if out:
            self._count_sequence(out)
        else:
            self.reason = sig_why if (key is not None and reached) else why
        return out

    def _slow(self, pkt: bytes) -> Packet | str:
        """A packet auvlog.codec leaves to pymavlink (MAVLink 1, string fields, unknown
        ids), decoded by it; or the counter that rejects it."""
        st = self.stats
        try:
            m = decode(pkt, self._rx)
        except mavlink2.MAVError as e:
            if "CRC" in e.message:
                st.bad_crc += 1
                return "bad_crc"
            st.parse_errors += 1
            return "parse_errors"
        except Exception:  # pymavlink internals on hostile input: never propagate
            st.parse_errors += 1
            return "parse_errors"
        if isinstance(m, mavlink2.MAVLink_unknown):
            st.unknown_msgid += 1
            return "unknown_msgid"
        return Packet(None, pkt, None, m)

    def _frames(self, data: bytes) -> list[bytes]:
        """The byte strings of data that frame as packets (marker, length, header flags);
        one ``parse_errors`` per run of bytes that does not, which is skipped."""
        st = self.stats
        out: list[bytes] = []
        n = len(data)
        i = 0
        while i < n:
            b = data[i]
            if b == _MARKER_V2:
                if n - i < 3:
                    st.parse_errors += 1
                    break
                iflags = data[i + 2]
                if iflags & ~_IFLAG_SIGNED:
                    # unknown incompat flag: not a packet we may parse; resync after marker
                    st.parse_errors += 1
                    i = _resync(data, i + 1)
                    continue
                plen = data[i + 1] + _V2_OVERHEAD + (_SIG_LEN if iflags & _IFLAG_SIGNED else 0)
            elif b == _MARKER_V1:
                if n - i < 2:
                    st.parse_errors += 1
                    break
                plen = data[i + 1] + _V1_OVERHEAD
            else:
                st.parse_errors += 1
                i = _resync(data, i)
                continue
            if i + plen > n:
                st.parse_errors += 1  # truncated packet
                break
            out.append(data[i : i + plen])
            i += plen
        return out

    def _signature(self, pkt: bytes, p: Packet, key: bytes) -> str:
        """"" if p (of bytes pkt) is signed with key and fresh (its stream's timestamp then
        advances), else the counter that rejects it (counted)."""
        st = self.stats
        # MAVLink 1 has no signature: only a MAVLink 2 packet with the flag may pass
        if pkt[0] != _MARKER_V2 or not (pkt[2] & _IFLAG_SIGNED):
            st.unsigned_rejected += 1
            return "unsigned_rejected"
        if not _compare(_sha256(key + pkt[:-6]).digest()[:6], pkt[-6:]):
            st.bad_signature += 1
            return "bad_signature"
        link_id = pkt[-13]
        ts = int.from_bytes(pkt[-12:-6], "little")
        skey = (link_id, p.sysid, p.compid)
        streams = self._streams
        signing = self._mav.signing
        last = streams.get(skey)
        if last is None:
            local = max(signing.timestamp, signing_timestamp_now())
            if ts + NEW_STREAM_MAX_AGE < local:
                st.replayed += 1
                return "replayed"
        elif ts <= last:
            st.replayed += 1
            return "replayed"
        # only now, after the signature matched: a forged packet cannot move it
        streams[skey] = ts
        if ts > signing.timestamp:
            signing.timestamp = ts  # spec: local ts follows accepted ones
        p.signed, p.link_id = True, link_id
        if p._msg is not None:
            p._msg._signed, p._msg._link_id = True, link_id
        return ""

    def _count_sequence(self, msgs: list[Packet]) -> None:
        """Loss and duplicate accounting of accepted packets by sender sequence number."""
        last_seqs = self._last_seq
        behind_run = self._behind_run
        for m in msgs:
            sk = (m.sysid, m.compid)
            seq = m.seq
            last_seq = last_seqs.get(sk)
            if last_seq is None:
                last_seqs[sk] = seq
            else:
                gap = (seq - last_seq - 1) & 0xFF
                if gap == 0:  # the common case: in order, nothing lost
                    last_seqs[sk] = seq
                    if sk in self._missing:
                        self._prune_missing(sk, seq)
                elif gap < 128:
                    self._jumped(sk, last_seq, seq, gap)
                elif self._behind(sk, seq):
                    continue  # a duplicate: the run of them goes on
            if behind_run.get(sk):
                behind_run[sk] = 0
        self.stats.rx_packets += len(msgs)

    def _jumped(self, sk: tuple[int, int], last_seq: int, seq: int, gap: int) -> None:
        """Sender sk jumped forward from last_seq to seq: the gap packets are missing (for
        now: a late one takes its loss back)."""
        self.stats.lost_by_sequence += gap
        self._last_seq[sk] = seq
        miss = self._missing.setdefault(sk, set())
        miss.update((last_seq + k) & 0xFF for k in range(1, gap + 1))
        self._prune_missing(sk, seq)

    def _behind(self, sk: tuple[int, int], seq: int) -> bool:
        """Sender sk sent seq at or behind its last one: True if that is a duplicate, False
        if it is a late (reordered) packet that fills a gap."""
        st = self.stats
        miss = self._missing.get(sk)
        if miss is not None and seq in miss:
            miss.discard(seq)
            st.lost_by_sequence -= 1
            return False
        st.duplicates += 1
        run = self._behind_run.get(sk, 0) + 1
        if run >= RESYNC_AFTER:
            # the sender restarted or jumped >= 128: not duplicates after all
            st.duplicates -= run
            self._last_seq[sk] = seq
            self._missing.pop(sk, None)
            run = 0
        self._behind_run[sk] = run
        return True

    def _prune_missing(self, sk: tuple[int, int], seq: int) -> None:
        """Forget gap seqs of sender sk that are 128 or more behind seq (lost for good)."""
        miss = self._missing[sk]
        for k in [k for k in miss if (seq - k) & 0xFF >= 128 or k == seq]:
            miss.discard(k)
        if not miss:
            del self._missing[sk]


class StepRx:
    """:meth:`RxChecker.parse` for the one datagram a lockstep step expects, in one pass
    over the receive buffer with no per-datagram object: the lean path of a step.

    The datagram expected is exactly one MAVLink 2 packet of each of ``specs``, in that
    order, from ``sender`` (sysid, compid), signed when the checker has a key (unsigned
    when it has none). :meth:`check` accepts it only if every check of
    :meth:`RxChecker.parse` passes: framing and length, message id, sender ids (never the
    receiver's own), CRC with the message's CRC_EXTRA, signature, replay (a known stream,
    its timestamp advancing, packet by packet), and the sequence in order (no gap, no
    duplicate; gaps already on record are pruned as parse prunes them); it then updates
    the checker's state and counters as parse would and the fields are in
    :attr:`values` (one wire tuple per spec, see :mod:`auvlog.codec`).

    Anything else (a rejection, a heartbeat riding along, a new stream, a gap in the
    sequence, trailing bytes) returns False having changed nothing: the caller hands the
    datagram to :meth:`RxChecker.parse`, which decides and counts. So the counters of a
    run are those of parse alone, datagram for datagram (tests/test_steprx.py).
    """

    __slots__ = ("_check", "_flags", "_plan", "_sender", "alive", "peer", "values")

    def __init__(self, checker: RxChecker, specs: tuple[Spec, ...],
                 sender: tuple[int, int]) -> None:
        if not specs:
            raise ValueError("StepRx: no message to expect")
        if checker.own_ids == sender:
            raise ValueError(f"StepRx: sender {sender} is the receiver's own ids")
        self._check = checker
        self._sender = sender
        self._flags = _IFLAG_SIGNED if checker._key is not None else 0
        # per packet: header bytes 5-9 (sender ids, message id), CRC_EXTRA, payload struct,
        # its size, zeros to restore a payload's trailing zeros that the sender dropped
        self._plan = tuple((bytes([*sender, s.msgid & 0xFF, (s.msgid >> 8) & 0xFF,
                                   s.msgid >> 16]),
                            s.crc_extra, s.wire, s.wire.size, bytes(s.wire.size))
                           for s in specs)
        #: The wire tuple of each spec's packet of the last datagram :meth:`check` took.
        self.values: list[tuple] = [()] * len(specs)
        #: Whether this datagram proves the peer lives (set by the link that made it).
        self.alive = True
        #: The sender's address of the last datagram taken (set by the link).
        self.peer: tuple[str, int] | None = None

    def check(self, data: bytes) -> bool:
        """True if ``data`` (one datagram) is the expected one and passes every check
        (state and counters then updated, :attr:`values` filled); False if not, with
        nothing changed (:meth:`RxChecker.parse` must decide it)."""
        chk = self._check
        sender = self._sender
        last_seq = chk._last_seq.get(sender)
        if last_seq is None or chk._behind_run.get(sender):
            return False  # a new sender, or one in a run of duplicates
        flags = self._flags
        keyed = flags != 0
        tail = 15 if keyed else 2  # CRC (+ signature) after the payload
        n = len(data)
        values = self.values
        last_ts = skey = None
        link_id = -1
        off = 0
        crc16 = _mcrf4xx
        i = 0
        for ids, extra, wire, size, pad in self._plan:
            # marker, incompat flags, then sysid, compid, message id: one comparison
            if (n - off < 12 or data[off] != _MARKER_V2 or data[off + 2] != flags
                    or data[off + 5:off + 10] != ids):
                return False
            mlen = data[off + 1]
            end = off + 10 + mlen
            nxt = end + tail
            if mlen == 0 or mlen > size or nxt > n or (data[off + 4] - last_seq - 1) & 0xFF:
                return False  # too long for the type, truncated, or out of sequence
            if (data[end] | (data[end + 1] << 8)) != crc16(extra,
                                                          crc16(data[off + 1:end], 0xFFFF)):
                return False
            if keyed:
                h = chk._hasher.copy()
                h.update(data[off:nxt - 6])
                if not _compare(h.digest()[:6], data[nxt - 6:nxt]):
                    return False
                if skey is None:
                    link_id = data[end + 2]
                    skey = (link_id, sender[0], sender[1])
                    last_ts = chk._streams.get(skey)
                    if last_ts is None:
                        return False  # a new stream: parse compares it with the clock
                elif data[end + 2] != link_id:
                    return False
                ts = _TS.unpack_from(data, end + 3)[0] & _TS_MASK
                if ts <= last_ts:
                    return False
                last_ts = ts
            last_seq = data[off + 4]
            if mlen == size:
                values[i] = wire.unpack_from(data, off + 10)
            else:  # trailing zeros dropped by the sender
                values[i] = wire.unpack(data[off + 10:end] + pad[mlen:])
            off = nxt
            i += 1
        if off != n:
            return False
        # every check passed: the state parse would have left
        if keyed:
            chk._streams[skey] = last_ts
            signing = chk._mav.signing
            if last_ts > signing.timestamp:
                signing.timestamp = last_ts
        chk._last_seq[sender] = last_seq
        if sender in chk._missing:  # gaps on record: those now 128 behind are lost for
            chk._prune_missing(sender, last_seq)  # good (pruned at the last seq: the same)
        chk.stats.rx_packets += i
        return True


def _resync(data: bytes, start: int) -> int:
    """Index of the next packet marker at or after start (len(data) if none)."""
    n = len(data)
    best = n
    for mk in _MARKERS:
        j = data.find(mk, start)
        if 0 <= j < best:
            best = j
    return best
