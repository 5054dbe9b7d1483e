"""MAVLink 2 over UDP: one socket, one datagram per step, optional signing, link stats.

The plant and the controller each own one :class:`Link`. A step's messages go out as ONE
UDP datagram of concatenated MAVLink 2 packets (:meth:`Link.send`), and :meth:`Link.recv`
returns one received datagram with the packets that passed every check (framing, CRC,
signature, replay). Nothing a peer sends can make :meth:`Link.recv` raise; every
rejection is counted in :class:`LinkStats`. A lockstep side passes :meth:`Link.recv` the
lean path of the datagram its step expects (:meth:`Link.step_rx`,
:class:`auvlog.rxcheck.StepRx`): that datagram is checked and unpacked in one pass with
no per-datagram object, anything else takes the general path.

The dialect is ``pymavlink.dialects.v20.common`` imported explicitly (MAVLink 2 wire
format whatever ``MAVLINK20`` says); build messages with :data:`mavlink2` classes or the
``*_encode`` methods of :attr:`Link.mav`.

Signing: outgoing packets are signed here (:meth:`Link.encode`); what received packets
must pass (framing, CRC, signature, replay) and the sequence accounting are in
:mod:`auvlog.rxcheck`. HEARTBEAT: :mod:`auvlog.heartbeat`. Both are re-exported here.
"""

from __future__ import annotations

import contextlib
import math
import select
import socket
import time
import warnings
from collections.abc import Callable, Sequence

from pymavlink.dialects.v20 import common as mavlink2

from auvlog.addresses import LOOPBACK, is_loopback
from auvlog.codec import Outgoing, Packet, Spec, pack, pack_values

# Datagram, Rejected, the hooks and finite_fields were defined here: still importable
from auvlog.datagram import (
    REJECTED_HEAD_BYTES,
    RX,
    SCREENED,
    TX,
    Datagram,
    DatagramHook,
    MAVLinkMessage,
    Rejected,
    RejectHook,
    finite_fields,
)
from auvlog.faults import FaultSpec
from auvlog.heartbeat import Heartbeat

# NEW_STREAM_MAX_AGE and RESYNC_AFTER were module-level names here before the split (not
# in __all__): still importable from here, still not exported by `import *`.
from auvlog.rxcheck import NEW_STREAM_MAX_AGE as NEW_STREAM_MAX_AGE
from auvlog.rxcheck import RESYNC_AFTER as RESYNC_AFTER
from auvlog.rxcheck import (
    SIGNING_EPOCH_UNIX_S,
    LinkStats,
    RxChecker,
    StepRx,
    signing_timestamp_now,
)
from auvlog.spin import AUTO, AUTO_BUDGET_S, AdaptiveSpin, poll

__all__ = [
    "DEFAULT_MAX_DATAGRAM",
    "REJECTED_HEAD_BYTES",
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
    "RejectHook",
    "Rejected",
    "StepRx",
    "finite_fields",
    "mavlink2",
    "signing_timestamp_now",
]


#: Largest UDP payload over IPv4 (bytes).
UDP_MAX_PAYLOAD = 65507
#: Default largest datagram a :class:`Link` accepts or sends (bytes). A lockstep step is
#: about 100 bytes; anything far larger is not ours.
DEFAULT_MAX_DATAGRAM = 4096




def _check_args(signing_key: bytes | None, link_id: int, system_id: int, component_id: int,
                max_datagram: int) -> None:
    """ValueError on a Link argument out of its MAVLink range."""
    if signing_key is not None and len(signing_key) != 32:
        raise ValueError(f"signing_key must be 32 bytes, got {len(signing_key)}")
    if not 0 <= link_id <= 255:
        raise ValueError(f"link_id must be 0..255, got {link_id}")
    if not 1 <= system_id <= 255 or not 0 <= component_id <= 255:
        raise ValueError(f"bad system_id/component_id {system_id}/{component_id}")
    if not 0 < max_datagram <= UDP_MAX_PAYLOAD:
        raise ValueError(f"max_datagram must be 1..{UDP_MAX_PAYLOAD}, got {max_datagram}")


def _bound_socket(host: str, port: int, rcvbuf_bytes: int) -> socket.socket:
    """A UDP socket bound to (host, port), non-blocking: :class:`Link` waits by poll(), so
    a datagram already there costs one recvfrom and a send one sendto (a socket timeout
    would poll() before each of them, a syscall a step more on each side, and settimeout
    is a syscall too)."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        if rcvbuf_bytes > 0:
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf_bytes)
        sock.bind((host, port))
        sock.setblocking(False)
    except BaseException:
        sock.close()
        raise
    return sock


class LinkError(RuntimeError):
    """A local misuse of a :class:`Link` (no peer, datagram too large, closed socket)."""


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
    :data:`DatagramHook`), called for every datagram sent and received, except that a
    received datagram with no accepted packet goes to on_rejected instead when that is set
    (a :class:`Rejected` summary: a logger then never sees an outsider's bytes whole).
    spin_s: how long (wall s) :meth:`recv` polls before it sleeps (see :attr:`spin_s`), or
    "auto": up to 1 ms, polling or sleeping as :class:`auvlog.spin.AdaptiveSpin` chooses.
    reject_own_ids: refuse received packets that carry this link's own ids (an echo).
    peer_ids, peer_types: what counts as life of the peer (:attr:`last_peer_monotonic`):
    accepted packets from these (sysid, compid) senders of these message types (None: any).
    """

    def __init__(
        self,
        host: str = LOOPBACK,
        port: int = 0,
        *,
        peer: tuple[str, int] | None = None,
        system_id: int = 1,
        component_id: int = 1,
        signing_key: bytes | None = None,
        link_id: int = 0,
        max_datagram: int = DEFAULT_MAX_DATAGRAM,
        on_datagram: DatagramHook | None = None,
        on_rejected: RejectHook | None = None,
        rcvbuf_bytes: int = 1 << 20,
        faults: FaultSpec | None = None,
        spin_s: float | str = 0.0,
        reject_own_ids: bool = True,
        peer_ids: frozenset[tuple[int, int]] | None = None,
        peer_types: frozenset[str] | None = None,
    ) -> None:
        _check_args(signing_key, link_id, system_id, component_id, max_datagram)
        self.stats = LinkStats()
        #: Chooses, wait by wait, whether to poll (``spin_s`` = "auto"), or None.
        self.adaptive: AdaptiveSpin | None = None
        if spin_s == AUTO:
            self.adaptive = AdaptiveSpin(AUTO_BUDGET_S)
            spin_s = AUTO_BUDGET_S
        #: Wall seconds :meth:`recv` polls the socket (yielding the CPU between polls)
        #: before it sleeps; 0 = sleep at once. See docs/link.md ("Waiting").
        self.spin_s = float(spin_s)
        self.on_datagram: DatagramHook | None = on_datagram
        self.on_rejected: RejectHook | None = on_rejected
        #: Outgoing fault injection (auvlog.faults.FaultInjector), or None.
        self.faults = None
        if faults is not None and faults.active:
            from auvlog.faults import FaultInjector

            self.faults = FaultInjector(faults, self._sendto, time.monotonic())
        self.max_datagram = max_datagram
        self.peer: tuple[str, int] | None = peer
        #: ``time.monotonic()`` (s) of the last datagram with an accepted packet, or None.
        self.last_accepted_monotonic: float | None = None
        #: ``time.monotonic()`` (s) of the last datagram with a packet that proves the peer
        #: lives (from ``peer_ids``, of ``peer_types``), or None: what a peer timeout reads.
        self.last_peer_monotonic: float | None = None
        self.peer_ids, self.peer_types = peer_ids, peer_types

        self._key = signing_key
        self._link_id = link_id
        # TX side: pymavlink packs, sequences and (if keyed) signs.
        self.mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        if signing_key is not None:
            self.mav.signing.secret_key = signing_key
            self.mav.signing.link_id = link_id
            self.mav.signing.sign_outgoing = True
            self.mav.signing.timestamp = signing_timestamp_now()
        # RX side: framing, CRC, signature, replay and sequence checks.
        self._check = RxChecker(signing_key, self.mav, self.stats, reject_own_ids)

        self._sock = _bound_socket(host, port, rcvbuf_bytes)
        self.address: tuple[str, int] = self._sock.getsockname()[:2]
        self._readable = select.poll()
        self._readable.register(self._sock, select.POLLIN)
        self._peer_names: dict[tuple[str, int], str] = {}
        self._buf = bytearray(65536)  # larger than any UDP payload: never truncates
        self._view = memoryview(self._buf)
        if signing_key is None and not is_loopback(self.address[0]):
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
    def system_id(self) -> int:  # of outgoing packets
        return int(self.mav.srcSystem)

    @property
    def component_id(self) -> int:  # of outgoing packets
        return int(self.mav.srcComponent)

    @property
    def closed(self) -> bool:
        """True once :meth:`close` was called."""
        return self._sock.fileno() < 0

    # -- lifecycle ----------------------------------------------------------------------
    def _sendto(self, data: bytes, dest: tuple[str, int]) -> None:
        with contextlib.suppress(OSError):  # a delayed datagram to a peer that is gone
            self._send_now(data, dest)

    def _send_now(self, data: bytes, dest: tuple[str, int]) -> None:
        """sendto, waiting for room in the send buffer as a blocking socket would."""
        try:
            self._sock.sendto(data, dest)
        except BlockingIOError:  # the buffer is full (a burst): rare, so the wait is here
            select.select([], [self._sock], [])
            self._sock.sendto(data, dest)

    def _peer_name(self, addr: tuple[str, int]) -> str:
        """"host:port" of an address (made once per address: the log has it per datagram)."""
        name = self._peer_names.get(addr)
        if name is None:
            if len(self._peer_names) >= 1024:  # a flood from many ports: keep it bounded
                self._peer_names.clear()
            name = self._peer_names[addr] = f"{addr[0]}:{addr[1]}"
        return name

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
    def encode(self, msgs: Sequence[MAVLinkMessage | Outgoing]) -> bytes:
        """Pack msgs into one datagram's bytes (consumes sequence numbers and, when signing,
        timestamps) without sending it. A message is a MAVLink 2
        (``pymavlink.dialects.v20``) object or an :class:`auvlog.codec.Outgoing` (its
        values, no object: the hot path); anything else raises TypeError."""
        mav = self.mav
        if self._key is not None:
            now = signing_timestamp_now()
            if now > mav.signing.timestamp:
                mav.signing.timestamp = now
        parts = []
        for m in msgs:
            if type(m) is Outgoing:  # the hot path: no message object, no type test
                parts.append(pack_values(m.spec, m.values, mav))
            elif isinstance(m, MAVLinkMessage):
                parts.append(pack(m, mav))
            else:
                raise TypeError(
                    f"{type(m).__module__}.{type(m).__name__} is not a pymavlink.dialects."
                    "v20.common message (mavutil.mavlink is MAVLink 1 unless MAVLINK20=1)"
                )
            mav.seq = (mav.seq + 1) & 0xFF
        return b"".join(parts)

    def send(self, msgs: Sequence[MAVLinkMessage | Outgoing],
             peer: tuple[str, int] | None = None) -> bytes:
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
            self._send_now(data, dest)
        st = self.stats
        st.tx_datagrams += 1
        st.tx_bytes += len(data)
        hook = self.on_datagram
        if hook is not None:
            hook(TX, data, time.time_ns(), self._peer_name(dest), True)

    # -- receive -------------------------------------------------------------------------
    def step_rx(self, specs: tuple[Spec, ...], sender: tuple[int, int]) -> StepRx:
        """The lean receive path of this link for the datagram a lockstep step expects
        (:class:`auvlog.rxcheck.StepRx`: these message types in this order from sender),
        to pass to :meth:`recv`."""
        step = StepRx(self._check, specs, sender)
        ids, types = self.peer_ids, self.peer_types
        step.alive = ((ids is None or sender in ids)
                      and (types is None or any(s.name in types for s in specs)))
        return step

    def recv(self, timeout_s: float | None, step: StepRx | None = None
             ) -> Datagram | StepRx | None:
        """Wait up to timeout_s seconds (None = forever, 0 = poll) for one datagram.

        Returns the datagram (check ``.accepted``: it may hold no accepted packet) or None
        on timeout. With ``step`` (from :meth:`step_rx`), a datagram that is the one it
        expects and passes every check returns ``step`` itself, its fields in
        ``step.values`` and its sender in ``step.peer``: no object is made for it (the
        counters, the hook, the peer's life and learning are as for any datagram);
        any other datagram comes as a :class:`Datagram`. Never raises because of what was
        received.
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
                got = self._recv_once(wait, step)
                if got is not None or (end is not None and time.monotonic() >= end):
                    return got
        return self._recv_once(timeout_s, step)

    def _recvfrom(self, timeout_s: float | None) -> tuple[int, tuple[str, int]] | None:
        """One ``recvfrom_into`` within timeout_s (None = block, 0 = poll); None if nothing.
        The datagram waiting already (the usual case in lockstep) is read at once."""
        got = self._try_recvfrom()
        if got is not None or (timeout_s is not None and timeout_s <= 0.0):
            return got
        # poll() takes ms: rounded up, as a socket timeout rounds it
        if not self._readable.poll(None if timeout_s is None else math.ceil(timeout_s * 1e3)):
            return None
        return self._try_recvfrom()

    def _try_recvfrom(self) -> tuple[int, tuple[str, int]] | None:
        try:
            return self._sock.recvfrom_into(self._buf)
        except (BlockingIOError, InterruptedError, ConnectionError):  # ConnectionError: an
            return None  # ICMP error reported on the socket, not a datagram

    def _recv_once(self, timeout_s: float | None, step: StepRx | None = None
                   ) -> Datagram | StepRx | None:
        got = None
        adaptive = self.adaptive
        spin = self.spin_s if adaptive is None or timeout_s == 0.0 else adaptive.budget()
        if spin > 0.0 and timeout_s != 0.0:
            t0 = time.perf_counter()
            got = poll(self._try_recvfrom, spin if timeout_s is None else min(spin, timeout_s),
                       adaptive)
            if got is None and timeout_s is not None:
                timeout_s = max(timeout_s - (time.perf_counter() - t0), 0.0)
        if got is None:
            got = self._recvfrom(timeout_s)
            if got is None:
                return None
        if step is not None:
            return self._step(*got, step)
        return self._datagram(*got)

    def _step(self, n: int, addr: tuple[str, int], step: StepRx) -> Datagram | StepRx:
        """What :meth:`_datagram` does, without a Datagram, for the datagram step expects;
        any other datagram goes to :meth:`_datagram`."""
        hook = self.on_datagram
        wall_ns = time.time_ns() if hook is not None else 0
        data = bytes(self._view[:n])
        if n > self.max_datagram or not step.check(data):
            return self._datagram(n, addr, wall_ns, data)
        st = self.stats
        st.rx_datagrams += 1
        st.rx_bytes += n
        self.last_accepted_monotonic = now = time.monotonic()
        if step.alive:
            self.last_peer_monotonic = now
        if self.peer is None:
            self.peer = addr
        step.peer = addr
        if hook is not None:
            hook(RX, data, wall_ns, self._peer_name(addr), True)
        return step

    def recv_screened(self, screen: Callable[[tuple[str, int]], bool]) -> Datagram | None:
        """One waiting datagram (None: none; never waits); if ``screen(sender)`` refuses
        it, dropped unparsed (reason ``SCREENED``): one recvfrom, no parse (a flood)."""
        got = self._try_recvfrom()
        if got is None or screen(peer := (got[1][0], got[1][1])):
            return None if got is None else self._datagram(*got)
        self.stats.rx_datagrams += 1
        self.stats.rx_bytes += got[0]
        return Datagram([], b"", peer, 0, False, SCREENED)

    def _datagram(self, n: int, addr: tuple[str, int], wall_ns: int = 0,
                  data: bytes | None = None) -> Datagram:
        wall_ns = wall_ns or time.time_ns()
        if data is None:
            data = bytes(self._view[:n])
        st = self.stats
        st.rx_datagrams += 1
        st.rx_bytes += n
        peer = (addr[0], addr[1])
        if n > self.max_datagram:
            st.oversize += 1
            msgs: list[Packet] = []
            reason = "oversize"
        else:
            msgs = self._parse(data)
            reason = "" if msgs else self._check.reason
        accepted = bool(msgs)
        if accepted:
            self.last_accepted_monotonic = now = time.monotonic()
            if self._alive(msgs):
                self.last_peer_monotonic = now
            if self.peer is None:
                self.peer = peer
        elif self.on_rejected is not None:
            self.on_rejected(Rejected(n, self._peer_name(peer), reason, wall_ns,
                                      data[:REJECTED_HEAD_BYTES]))
            return Datagram(msgs, data, peer, wall_ns, False, reason)
        hook = self.on_datagram
        if hook is not None:
            hook(RX, data, wall_ns, self._peer_name(peer), accepted)
        return Datagram(msgs, data, peer, wall_ns, accepted, reason)

    def _alive(self, msgs: list[Packet]) -> bool:
        """Whether msgs prove the peer lives: one from its ids, of a type it must send."""
        ids, types = self.peer_ids, self.peer_types
        if ids is None and types is None:
            return True
        return any((ids is None or (m.sysid, m.compid) in ids)
                   and (types is None or m.name in types) for m in msgs)

    def _parse(self, data: bytes) -> list[Packet]:
        """Split a datagram into packets, check and unpack them; count every rejection."""
        return self._check.parse(data)
