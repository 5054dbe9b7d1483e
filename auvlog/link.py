"""MAVLink 2 over UDP: one socket, one datagram per step, optional signing, link stats.

The plant and the controller each own one :class:`Link`. A step's messages go out as ONE
UDP datagram of concatenated MAVLink 2 packets (:meth:`Link.send`), and :meth:`Link.recv`
returns one received datagram with the packets that passed every check (framing, CRC,
signature, replay). Nothing a peer sends can make :meth:`Link.recv` raise; every
rejection is counted in :class:`LinkStats`.

The dialect is ``pymavlink.dialects.v20.common`` imported explicitly (MAVLink 2 wire
format whatever ``MAVLINK20`` says); build messages with :data:`mavlink2` classes or the
``*_encode`` methods of :attr:`Link.mav`.

Signing (MAVLink 2 message signing, https://mavlink.io/en/guide/message_signing.html) is
checked here, not by pymavlink: the receive-side ``MAVLink`` object has no key, and
:class:`Link` verifies the SHA-256 signature and the per-stream timestamp itself, so that
(a) unsigned, badly signed and replayed packets are told apart in the counters and
(b) a forged packet cannot advance a stream's timestamp (pymavlink's ``check_signature``
stores the timestamp before it compares the signature). See docs/link.md.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import ipaddress
import math
import os
import socket
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

from pymavlink.dialects.v20 import common as mavlink2

from auvlog.codec import decode, pack
from auvlog.faults import FaultSpec

__all__ = [
    "DEFAULT_MAX_DATAGRAM",
    "RX",
    "SIGNING_EPOCH_UNIX_S",
    "TX",
    "Datagram",
    "DatagramHook",
    "Heartbeat",
    "Link",
    "LinkError",
    "LinkStats",
    "MAVLinkMessage",
    "finite_fields",
    "mavlink2",
    "signing_timestamp_now",
]

MAVLinkMessage = mavlink2.MAVLink_message

#: Direction codes passed to :data:`DatagramHook`.
TX = 1
RX = 2

#: Largest UDP payload over IPv4 (bytes).
UDP_MAX_PAYLOAD = 65507
#: Default largest datagram a :class:`Link` accepts or sends (bytes). A lockstep step is
#: about 100 bytes; anything far larger is not ours.
DEFAULT_MAX_DATAGRAM = 4096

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

#: ``on_datagram(direction, data, wall_time_ns, peer, accepted)``: direction is :data:`TX`
#: or :data:`RX`, peer is ``"host:port"``, accepted is True for every sent datagram and, for
#: a received one, whether at least one packet in it was accepted.
DatagramHook = Callable[[int, bytes, int, str, bool], None]


class LinkError(RuntimeError):
    """A local misuse of a :class:`Link` (no peer, datagram too large, closed socket)."""


def signing_timestamp_now() -> int:
    """The current wall time as a MAVLink signing timestamp (10 µs units since 2015-01-01)."""
    return (time.time_ns() // 10_000) - SIGNING_EPOCH_UNIX_S * 100_000


@dataclass
class LinkStats:
    """Counters of one :class:`Link` (all counts; bytes are UDP payload bytes).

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
    upload retries) through this link.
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

    def as_dict(self) -> dict[str, int]:
        """All counters as a plain dict (field name -> count)."""
        return asdict(self)


@dataclass(slots=True)
class Datagram:
    """One received UDP datagram.

    ``messages`` are the accepted, decoded packets in wire order; ``data`` the raw bytes;
    ``peer`` the sender (host, port); ``wall_time_ns`` ``time.time_ns()`` at receipt;
    ``accepted`` whether at least one packet was accepted.
    """

    messages: list[MAVLinkMessage]
    data: bytes
    peer: tuple[str, int]
    wall_time_ns: int
    accepted: bool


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


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


class Link:
    """One UDP socket carrying MAVLink 2, one datagram per :meth:`send`.

    host, port: local address to bind (port 0 = ephemeral; see :attr:`address`).
    peer: (host, port) to send to; if None it is learned from the first datagram with an
    accepted packet. system_id/component_id: source ids of outgoing packets.
    signing_key: 32-byte secret; when set, outgoing packets are signed with ``link_id``
    and a timestamp that is ``max(previous + 1, wall clock)`` (10 µs units since
    2015-01-01), and only correctly signed, fresh packets are accepted.
    max_datagram: largest datagram accepted or sent (bytes); larger ones received are
    counted ``oversize`` and dropped. on_datagram: raw datagram hook (see
    :data:`DatagramHook`), called for every datagram sent and received. spin_s: how long
    (wall s) :meth:`recv` polls before it sleeps (see :attr:`spin_s`).
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        peer: tuple[str, int] | None = None,
        system_id: int = 1,
        component_id: int = 1,
        signing_key: bytes | None = None,
        link_id: int = 0,
        max_datagram: int = DEFAULT_MAX_DATAGRAM,
        on_datagram: DatagramHook | None = None,
        rcvbuf_bytes: int = 1 << 20,
        faults: FaultSpec | None = None,
        spin_s: float = 0.0,
    ) -> None:
        if signing_key is not None and len(signing_key) != 32:
            raise ValueError(f"signing_key must be 32 bytes, got {len(signing_key)}")
        if not 0 <= link_id <= 255:
            raise ValueError(f"link_id must be 0..255, got {link_id}")
        if not 1 <= system_id <= 255 or not 0 <= component_id <= 255:
            raise ValueError(f"bad system_id/component_id {system_id}/{component_id}")
        if not 0 < max_datagram <= UDP_MAX_PAYLOAD:
            raise ValueError(f"max_datagram must be 1..{UDP_MAX_PAYLOAD}, got {max_datagram}")
        self.stats = LinkStats()
        #: Wall seconds :meth:`recv` polls the socket (yielding the CPU between polls)
        #: before it sleeps; 0 = sleep at once. See docs/link.md ("Waiting").
        self.spin_s = float(spin_s)
        self.on_datagram: DatagramHook | None = on_datagram
        #: Outgoing fault injection (auvlog.faults.FaultInjector), or None.
        self.faults = None
        if faults is not None and faults.active:
            from auvlog.faults import FaultInjector

            self.faults = FaultInjector(faults, self._sendto, time.monotonic())
        self.max_datagram = max_datagram
        self.peer: tuple[str, int] | None = peer
        #: ``time.monotonic()`` (s) of the last datagram with an accepted packet, or None.
        self.last_accepted_monotonic: float | None = None

        self._key = signing_key
        self._link_id = link_id
        # TX side: pymavlink packs, sequences and (if keyed) signs.
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.link_id = link_id
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = signing_timestamp_now()
        # RX side: a key-less decoder (decode() is stateless without a key); signature and
        # replay checks are done in _parse.
        self._rx = mavlink2.MAVLink(None)
        self._streams: dict[tuple[int, int, int], int] = {}  # (link_id, sys, comp) -> ts
        self._last_seq: dict[tuple[int, int], int] = {}  # (sys, comp) -> seq
        self._missing: dict[tuple[int, int], set[int]] = {}  # seqs in gaps, < 128 old
        self._behind_run: dict[tuple[int, int], int] = {}  # consecutive "duplicates"

        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if rcvbuf_bytes > 0:
                with contextlib.suppress(OSError):
                    self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf_bytes)
            self._sock.bind((host, port))
        except BaseException:
            self._sock.close()
            raise
        self.address: tuple[str, int] = self._sock.getsockname()[:2]
        self._timeout: float | None = None
        self._sock.settimeout(None)
        self._buf = bytearray(65536)  # larger than any UDP payload: never truncates
        self._view = memoryview(self._buf)
        if signing_key is None and not _is_loopback(self.address[0]):
            warnings.warn(
                f"auvlog.link: bound {self.address[0]}:{self.address[1]} (not loopback) with "
                "signing off: anyone on the network can command this process",
                RuntimeWarning,
                stacklevel=2,
            )

    # -- properties -------------------------------------------------------------------
    @property
    def signing(self) -> bool:
        """True if a signing key is set (sign outgoing, require signed incoming)."""
        return self._key is not None

    @property
    def system_id(self) -> int:
        """Source system id of outgoing packets."""
        return int(self.mav.srcSystem)

    @property
    def component_id(self) -> int:
        """Source component id of outgoing packets."""
        return int(self.mav.srcComponent)

    @property
    def closed(self) -> bool:
        """True once :meth:`close` was called."""
        return self._sock.fileno() < 0

    # -- lifecycle ----------------------------------------------------------------------
    def _sendto(self, data: bytes, dest: tuple[str, int]) -> None:
        with contextlib.suppress(OSError):  # a delayed datagram to a peer that is gone
            self._sock.sendto(data, dest)

    def close(self) -> None:
        """Close the socket (idempotent); delayed datagrams still held go out first."""
        if self.faults is not None and not self.closed:
            self.faults.flush()
        self._sock.close()

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def fileno(self) -> int:
        """The socket's file descriptor (for select/selectors)."""
        return self._sock.fileno()

    # -- send -----------------------------------------------------------------------------
    def encode(self, msgs: Sequence[MAVLinkMessage]) -> bytes:
        """Pack msgs into one datagram's bytes (consumes sequence numbers and, when signing,
        timestamps) without sending it. Raises TypeError for messages that are not
        MAVLink 2 (``pymavlink.dialects.v20``) classes."""
        mav = self.mav
        if self._key is not None:
            now = signing_timestamp_now()
            if now > mav.signing.timestamp:
                mav.signing.timestamp = now
        parts = []
        for m in msgs:
            if not isinstance(m, MAVLinkMessage):
                raise TypeError(
                    f"{type(m).__module__}.{type(m).__name__} is not a pymavlink.dialects."
                    "v20.common message (mavutil.mavlink is MAVLink 1 unless MAVLINK20=1)"
                )
            parts.append(pack(m, mav))
            mav.seq = (mav.seq + 1) & 0xFF
        return b"".join(parts)

    def send(self, msgs: Sequence[MAVLinkMessage], peer: tuple[str, int] | None = None) -> bytes:
        """Send msgs as ONE datagram to peer (default :attr:`peer`); return its bytes."""
        dest = peer if peer is not None else self.peer
        if dest is None:
            raise LinkError("Link.send: no peer address yet (set .peer or receive first)")
        data = self.encode(msgs)
        if len(data) > self.max_datagram:
            raise LinkError(f"datagram of {len(data)} bytes exceeds max {self.max_datagram}")
        self.send_raw(data, dest)
        self.stats.tx_packets += len(msgs)
        return data

    def send_raw(self, data: bytes, peer: tuple[str, int] | None = None) -> None:
        """Send raw bytes as one datagram (tests, fault injection, re-driving a log).
        Counts tx_datagrams/tx_bytes (not tx_packets) and calls the hook."""
        dest = peer if peer is not None else self.peer
        if dest is None:
            raise LinkError("Link.send_raw: no peer address")
        if self.faults is not None:
            self.faults.submit(data, dest, time.monotonic())
        else:
            self._sock.sendto(data, dest)
        st = self.stats
        st.tx_datagrams += 1
        st.tx_bytes += len(data)
        hook = self.on_datagram
        if hook is not None:
            hook(TX, data, time.time_ns(), f"{dest[0]}:{dest[1]}", True)

    # -- receive -------------------------------------------------------------------------
    def recv(self, timeout_s: float | None) -> Datagram | None:
        """Wait up to timeout_s seconds (None = forever, 0 = poll) for one datagram.

        Returns the datagram (check ``.accepted``: it may hold no accepted packet) or None
        on timeout. Never raises because of what was received.
        """
        if self.faults is not None:
            # Delayed outgoing datagrams leave while we wait for incoming ones.
            end = None if timeout_s is None else time.monotonic() + timeout_s
            while True:
                now = time.monotonic()
                due = self.faults.release(now)
                wait = None if end is None else max(end - now, 0.0)
                if due != math.inf:
                    wait = max(due - now, 0.0) if wait is None else min(wait, max(due - now, 0.0))
                got = self._recv_once(wait)
                if got is not None or (end is not None and time.monotonic() >= end):
                    return got
        return self._recv_once(timeout_s)

    def _recvfrom(self, timeout_s: float | None) -> tuple[int, tuple[str, int]] | None:
        """One ``recvfrom_into`` with timeout_s (None = block, 0 = poll); None if nothing."""
        if timeout_s != self._timeout:
            self._sock.settimeout(timeout_s)
            self._timeout = timeout_s
        try:
            return self._sock.recvfrom_into(self._buf)
        except (TimeoutError, BlockingIOError, InterruptedError):
            return None
        except ConnectionError:  # ICMP error reported on the socket: not a datagram
            return None

    def _recv_once(self, timeout_s: float | None) -> Datagram | None:
        got = None
        if self.spin_s > 0.0 and timeout_s != 0.0:
            # Poll before sleeping: a process that blocks pays the wake-up of an idle CPU
            # (tens of us here, more than a lockstep step's work), one that polls does not.
            spin = self.spin_s if timeout_s is None else min(self.spin_s, timeout_s)
            t0 = time.perf_counter()
            end = t0 + spin
            recvfrom, yield_cpu, clock = self._recvfrom, os.sched_yield, time.perf_counter
            while (got := recvfrom(0.0)) is None and clock() < end:
                yield_cpu()  # a runnable peer on this CPU gets it
            if got is None and timeout_s is not None:
                timeout_s = max(timeout_s - (clock() - t0), 0.0)
        if got is None:
            got = self._recvfrom(timeout_s)
            if got is None:
                return None
        n, addr = got
        wall_ns = time.time_ns()
        data = bytes(self._view[:n])
        st = self.stats
        st.rx_datagrams += 1
        st.rx_bytes += n
        peer = (addr[0], addr[1])
        if n > self.max_datagram:
            st.oversize += 1
            msgs: list[MAVLinkMessage] = []
        else:
            msgs = self._parse(data)
        accepted = bool(msgs)
        if accepted:
            self.last_accepted_monotonic = time.monotonic()
            if self.peer is None:
                self.peer = peer
        hook = self.on_datagram
        if hook is not None:
            hook(RX, data, wall_ns, f"{peer[0]}:{peer[1]}", accepted)
        return Datagram(msgs, data, peer, wall_ns, accepted)

    def _parse(self, data: bytes) -> list[MAVLinkMessage]:
        """Split a datagram into packets, check and decode them; count every rejection."""
        st = self.stats
        out: list[MAVLinkMessage] = []
        n = len(data)
        i = 0
        key = self._key
        rx = self._rx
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
                    i = self._resync(data, i + 1)
                    continue
                plen = data[i + 1] + _V2_OVERHEAD + (_SIG_LEN if iflags & _IFLAG_SIGNED else 0)
                v2 = True
            elif b == _MARKER_V1:
                if n - i < 2:
                    st.parse_errors += 1
                    break
                plen = data[i + 1] + _V1_OVERHEAD
                iflags = 0
                v2 = False
            else:
                st.parse_errors += 1
                i = self._resync(data, i)
                continue
            if i + plen > n:
                st.parse_errors += 1  # truncated packet
                break
            pkt = data[i : i + plen]
            i += plen
            try:
                m = decode(pkt, rx)
            except mavlink2.MAVError as e:
                if "CRC" in e.message:
                    st.bad_crc += 1
                else:
                    st.parse_errors += 1
                continue
            except Exception:  # pymavlink internals on hostile input: never propagate
                st.parse_errors += 1
                continue
            if isinstance(m, mavlink2.MAVLink_unknown):
                st.unknown_msgid += 1
                continue
            hdr = m._header
            if key is not None:
                if not v2 or not (iflags & _IFLAG_SIGNED):
                    st.unsigned_rejected += 1
                    continue
                digest = hashlib.sha256(key + pkt[:-6]).digest()[:6]
                if not hmac.compare_digest(digest, pkt[-6:]):
                    st.bad_signature += 1
                    continue
                link_id = pkt[-13]
                ts = int.from_bytes(pkt[-12:-6], "little")
                skey = (link_id, hdr.srcSystem, hdr.srcComponent)
                last = self._streams.get(skey)
                if last is None:
                    local = max(self.mav.signing.timestamp, signing_timestamp_now())
                    if ts + NEW_STREAM_MAX_AGE < local:
                        st.replayed += 1
                        continue
                elif ts <= last:
                    st.replayed += 1
                    continue
                self._streams[skey] = ts
                if ts > self.mav.signing.timestamp:
                    self.mav.signing.timestamp = ts  # spec: local ts follows accepted ones
                m._signed = True
                m._link_id = link_id
            # sequence accounting per sender
            sk = (hdr.srcSystem, hdr.srcComponent)
            seq = hdr.seq
            last_seq = self._last_seq.get(sk)
            if last_seq is None:
                self._last_seq[sk] = seq
            else:
                gap = (seq - last_seq - 1) & 0xFF
                if gap == 0:
                    self._last_seq[sk] = seq
                    if sk in self._missing:
                        self._prune_missing(sk, seq)
                elif gap < 128:  # forward jump: gap packets missing (for now)
                    st.lost_by_sequence += gap
                    self._last_seq[sk] = seq
                    miss = self._missing.setdefault(sk, set())
                    miss.update((last_seq + k) & 0xFF for k in range(1, gap + 1))
                    self._prune_missing(sk, seq)
                else:  # at or behind the last seq: a late (reordered) one or a duplicate
                    miss = self._missing.get(sk)
                    if miss is not None and seq in miss:
                        miss.discard(seq)
                        st.lost_by_sequence -= 1
                    else:
                        st.duplicates += 1
                        run = self._behind_run.get(sk, 0) + 1
                        if run >= RESYNC_AFTER:
                            # the sender restarted or jumped >= 128: not duplicates after all
                            st.duplicates -= run
                            self._last_seq[sk] = seq
                            self._missing.pop(sk, None)
                            run = 0
                        self._behind_run[sk] = run
                        st.rx_packets += 1
                        out.append(m)
                        continue
                if self._behind_run.get(sk):
                    self._behind_run[sk] = 0
            st.rx_packets += 1
            out.append(m)
        return out

    def _prune_missing(self, sk: tuple[int, int], seq: int) -> None:
        """Forget gap seqs of sender sk that are 128 or more behind seq (lost for good)."""
        miss = self._missing[sk]
        for k in [k for k in miss if (seq - k) & 0xFF >= 128 or k == seq]:
            miss.discard(k)
        if not miss:
            del self._missing[sk]

    def _resync(self, data: bytes, start: int) -> int:
        """Index of the next packet marker at or after start (len(data) if none)."""
        n = len(data)
        best = n
        for mk in _MARKERS:
            j = data.find(mk, start)
            if 0 <= j < best:
                best = j
        return best


class Heartbeat:
    """HEARTBEAT at a fixed wall-clock period, plus peer-silence tracking.

    ``now`` arguments are ``time.monotonic()`` seconds. :meth:`poll` returns
    ``[HEARTBEAT]`` when due (bundle it into the step's datagram) or ``[]``.
    :meth:`peer_silent_for` is the time since the link last accepted a packet (or since
    construction if nothing was ever accepted, or if there is no link).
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

    def poll(self, now: float) -> list[MAVLinkMessage]:
        """[HEARTBEAT] if due at now (and schedule the next), else []."""
        if now < self._next:
            return []
        # catch up without bursts after a stall
        self._next = max(self._next + self.period_s, now + 0.5 * self.period_s)
        return [self.message()]

    def peer_silent_for(self, now: float) -> float:
        """Seconds since the last accepted packet from the peer (or since start)."""
        last = self.link.last_accepted_monotonic if self.link is not None else None
        return now - (self._created if last is None else last)

