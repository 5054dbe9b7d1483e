"""The ground-station link: its address, one bound ground station, a rate limit, counts.

``--gcs`` takes ``udp:HOST:PORT`` (or ``udpout:``): the ground station listens there
(MAVProxy ``--master udpin:HOST:PORT``); the vehicle sends to it and accepts packets from
that address only. ``udpin:HOST:PORT``: the vehicle listens there and binds to the first
ground station whose packet it accepts. HOST is a numeric IPv4 address or ``localhost``
(never resolved: no name service is asked). A bad value is refused before a run starts.

Everything another sender sends is read, counted (``foreign``) and dropped; the bound
station gets at most ``rate_hz`` datagrams per wall second (burst ``burst``), the rest are
counted (``rate_limited``) and dropped, and each poll reads at most ``per_poll``
of its datagrams and ``FOREIGN_PER_POLL`` of the others', so a flood on this port
cannot starve the control loop (the kernel drops what does not fit its buffer). The
counts are logged on ``/controller/gcs_link``.
"""

from __future__ import annotations

import ipaddress
import time
from dataclasses import dataclass, fields

from auvlog.gcs_stats import GCS_LINK_TOPIC, GcsLinkStats, GcsLinkStatsMessage
from auvlog.link import Datagram, Link

__all__ = ["GCS_LINK_TOPIC", "GcsAddress", "GcsLink", "GcsLinkStats", "parse_gcs", "read_gcs_key"]

#: At most this many datagrams of other senders are read (and dropped) per poll.
FOREIGN_PER_POLL = 256


@dataclass(frozen=True)
class GcsAddress:
    """``listen`` False: the ground station is at host:port; True: the vehicle listens
    there and binds to the first ground station that speaks."""

    host: str
    port: int
    listen: bool = False

    def __str__(self) -> str:
        return f"{'udpin' if self.listen else 'udp'}:{self.host}:{self.port}"


def parse_gcs(text: str) -> GcsAddress:
    """A ``--gcs`` value; ``ValueError`` (one line) when malformed. No name resolution."""
    scheme, sep, rest = text.partition(":")
    if not sep or scheme not in ("udp", "udpout", "udpin"):
        raise ValueError(f"expected udp:HOST:PORT or udpin:HOST:PORT, got {text!r}")
    host, sep, port = rest.rpartition(":")
    if not sep or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"expected a port 1..65535 in {text!r}")
    if host == "localhost":
        host = "127.0.0.1"
    try:
        ip = ipaddress.IPv4Address(host)
    except ValueError:
        raise ValueError(f"{host!r} in {text!r} is not a numeric IPv4 address (host names "
                         "are not resolved)") from None
    if ip.is_multicast or (ip.is_unspecified and scheme != "udpin"):
        raise ValueError(f"{host} in {text!r} cannot be a ground station's address")
    return GcsAddress(str(ip), int(port), scheme == "udpin")


def read_gcs_key(path: str) -> bytes:
    """The signing key of ``--gcs-key FILE``: 32 raw bytes, 64 hex digits, or a passphrase
    (key = SHA-256 of it, as MAVProxy's ``signing setup`` makes it). ``ValueError``
    naming the file when it cannot be read or is empty."""
    import hashlib

    try:
        data = open(path, "rb").read(4096)  # noqa: SIM115 (bounded read of a small file)
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if len(data) == 32:
        return data
    text = data.decode("utf-8", "replace").strip()
    if not text:
        raise ValueError(f"{path}: empty (32 bytes, 64 hex digits or a passphrase)")
    try:
        if len(text) == 64:
            return bytes.fromhex(text)
    except ValueError:
        pass
    return hashlib.sha256(text.encode()).digest()


class GcsLink:
    """The controller's socket towards one ground station (see the module docstring)."""

    def __init__(self, address: GcsAddress, *, system_id: int, component_id: int,
                 key: bytes | None = None, rate_hz: float = 200.0, burst: int = 50,
                 per_poll: int = 8) -> None:
        if address.listen:
            self.link = Link(address.host, address.port, system_id=system_id,
                             component_id=component_id, signing_key=key)
        else:
            self.link = Link(peer=(address.host, address.port), system_id=system_id,
                             component_id=component_id, signing_key=key)
        self.address = address
        self.bound: tuple[str, int] | None = None if address.listen else \
            (address.host, address.port)
        self.stats = GcsLinkStats()
        self.rate_hz, self.burst, self.per_poll = rate_hz, float(burst), per_poll
        self._tokens = float(burst)
        self._t = time.monotonic()
        self._senders: set[tuple[str, int]] = set()
        #: Events to log (bound, first datagram of each foreign sender), taken by the caller.
        self.events: list[str] = []

    def poll(self) -> list[Datagram]:
        """The bound station's accepted datagrams waiting now (at most ``per_poll`` read)."""
        out: list[Datagram] = []
        now = time.monotonic()
        self._tokens = min(self.burst, self._tokens + (now - self._t) * self.rate_hz)
        self._t = now
        st = self.stats
        # the bound station's datagrams are bounded by per_poll, other senders' (checked and
        # dropped) by FOREIGN_PER_POLL: a flood drains fast, so the buffer it fills (where
        # the kernel drops the station's packets too) frees soon
        own = foreign = 0
        while own < self.per_poll and foreign < FOREIGN_PER_POLL:
            dg = self.link.recv(0)
            if dg is None:
                break
            st.rx_datagrams += 1
            if self.bound is None and dg.accepted:
                self.bound = dg.peer
                self.link.peer = dg.peer
            if dg.peer != self.bound:
                foreign += 1
                st.foreign += 1
                if dg.peer not in self._senders and len(self._senders) < 64:
                    self._senders.add(dg.peer)
                    st.foreign_senders += 1
                    self.events.append(f"ground-station port: ignoring {dg.peer[0]}:"
                                       f"{dg.peer[1]} (not the bound ground station)")
                continue
            own += 1
            if self._tokens < 1.0:
                st.rate_limited += 1
                continue
            self._tokens -= 1.0
            if not dg.accepted:
                st.rejected += 1
                continue
            if not st.accepted:
                self.events.append(f"ground station bound: {dg.peer[0]}:{dg.peer[1]}")
            st.accepted += 1
            out.append(dg)
        return out

    def send(self, msgs: list) -> None:
        """Send to the bound station (nothing before one is bound)."""
        if msgs and self.link.peer is not None:
            self.link.send(msgs)
            self.stats.tx_datagrams += 1

    def message(self, t_sim_s: float):
        """The counts as a /controller/gcs_link message."""
        m = GcsLinkStatsMessage(t_sim_s=t_sim_s, wall_time_ns=time.time_ns())
        for f in fields(GcsLinkStats):
            setattr(m, f.name, getattr(self.stats, f.name))
        return m

    def close(self) -> None:
        self.link.close()
