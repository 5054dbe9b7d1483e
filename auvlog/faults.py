"""Link fault injection at the sending side: real datagrams are dropped, delayed, ...

A ``FaultInjector`` sits between a :class:`auvlog.link.Link` and its socket: every
outgoing datagram goes through :meth:`FaultInjector.submit`, which decides (from one
seeded generator, so a run is reproducible) whether it is lost, held in a burst outage,
delayed, duplicated, reordered or bit-flipped. Delayed datagrams leave when
:meth:`FaultInjector.release` is called with a later time (``Link.recv`` does that while
it waits). Times are wall-clock seconds (``time.monotonic()``).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np

Address = tuple[str, int]


#: Upper bounds of the wall-time fields: beyond them a run only waits (peer timeouts fire).
_MAX = {"delay_s": 10.0, "jitter_s": 10.0, "burst_s": 60.0, "burst_rate_hz": 1000.0}


@dataclass(frozen=True)
class FaultSpec:
    """What one direction of a link suffers. Probabilities are per datagram."""

    loss: float = 0.0
    """Probability a datagram is dropped."""
    burst_rate_hz: float = 0.0
    """Rate of burst outages (Poisson, per wall second); during one every datagram is lost."""
    burst_s: float = 0.0
    """Length of a burst outage (wall s)."""
    delay_s: float = 0.0
    """Fixed extra delay (wall s)."""
    jitter_s: float = 0.0
    """Extra random delay, uniform in [0, jitter_s] (wall s)."""
    duplicate: float = 0.0
    """Probability a datagram is sent twice."""
    reorder: float = 0.0
    """Probability a datagram is held back and sent after the next one."""
    corrupt: float = 0.0
    """Probability one random bit of the datagram is flipped."""
    seed: int = 0

    @property
    def active(self) -> bool:
        return any(v for k, v in asdict(self).items() if k != "seed")

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], where: str) -> FaultSpec:
        """Validated spec; errors name ``where.key`` (a ValueError with one line)."""
        known = {f.name for f in fields(cls)}
        out: dict[str, Any] = {}
        for k, v in data.items():
            name = f"{where}.{k}"
            if k not in known:
                raise ValueError(f"{name}: unknown key (known: {', '.join(sorted(known))})")
            if k == "seed":
                if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 2**63:
                    raise ValueError(f"{name}: must be an integer in [0, 2**63) (got {v!r})")
                out[k] = v
                continue
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"{name}: must be a finite number (got {v!r})")
            if v < 0:
                raise ValueError(f"{name}: must be >= 0 (got {v!r})")
            if k in ("loss", "duplicate", "reorder", "corrupt") and v > 1:
                raise ValueError(f"{name}: is a probability, must be <= 1 (got {v!r})")
            if v > _MAX.get(k, math.inf):
                raise ValueError(f"{name}: must be <= {_MAX[k]:g} (got {v!r})")
            out[k] = float(v)
        return cls(**out)


def parse_cli(text: str) -> dict[str, dict[str, float]]:
    """``"both:loss=0.1,duplicate=0.1"`` -> {"to_controller": {...}, "to_plant": {...}}.

    The direction is ``to_controller``, ``to_plant`` or ``both`` (default ``both``).
    """
    direction, sep, rest = text.partition(":")
    if not sep:
        direction, rest = "both", text
    if direction not in ("both", "to_controller", "to_plant"):
        raise ValueError(f"--fault: direction must be both, to_controller or to_plant "
                         f"(got {direction!r})")
    spec: dict[str, float] = {}
    for item in filter(None, rest.split(",")):
        k, eq, v = item.partition("=")
        try:
            spec[k.strip()] = int(v) if k.strip() == "seed" else float(v)
        except ValueError:
            raise ValueError(f"--fault: {item!r}: expected KEY=NUMBER") from None
        if not eq:
            raise ValueError(f"--fault: {item!r}: expected KEY=NUMBER")
    dirs = ("to_controller", "to_plant") if direction == "both" else (direction,)
    return {d: dict(spec) for d in dirs}


@dataclass
class FaultCounts:
    """What the injector did (for the link statistics and the reliability report)."""

    submitted: int = 0
    lost: int = 0
    burst_lost: int = 0
    delayed: int = 0
    duplicated: int = 0
    reordered: int = 0
    corrupted: int = 0


class FaultInjector:
    """Applies a ``FaultSpec`` to datagrams handed to ``send(data, addr)``."""

    def __init__(self, spec: FaultSpec, send: Callable[[bytes, Address], None],
                 now: float = 0.0) -> None:
        self.spec = spec
        self._send = send
        self._rng = np.random.default_rng(spec.seed)
        self._queue: list[tuple[float, int, bytes, Address]] = []
        self._n = 0
        self._held: tuple[bytes, Address] | None = None
        self._burst_until = -math.inf
        self._next_burst = self._draw_burst(now)
        self.counts = FaultCounts()

    def _draw_burst(self, now: float) -> float:
        r = self.spec.burst_rate_hz
        return now + float(self._rng.exponential(1.0 / r)) if r > 0 else math.inf

    def _emit(self, data: bytes, addr: Address, now: float) -> None:
        s = self.spec
        delay = s.delay_s + (float(self._rng.uniform(0.0, s.jitter_s)) if s.jitter_s else 0.0)
        if delay > 0:
            self.counts.delayed += 1
            self._n += 1
            heapq.heappush(self._queue, (now + delay, self._n, data, addr))
        else:
            self._send(data, addr)

    def submit(self, data: bytes, addr: Address, now: float) -> None:
        """Decide the fate of one outgoing datagram sent at ``now`` (wall s)."""
        s, c, rng = self.spec, self.counts, self._rng
        c.submitted += 1
        if now >= self._next_burst:
            self._burst_until = now + s.burst_s
            self._next_burst = self._draw_burst(self._burst_until)
        if now < self._burst_until:
            c.burst_lost += 1
            return
        if s.loss and rng.random() < s.loss:
            c.lost += 1
            return
        if s.corrupt and rng.random() < s.corrupt and data:
            bit = int(rng.integers(0, 8 * len(data)))
            b = bytearray(data)
            b[bit // 8] ^= 1 << (bit % 8)
            data = bytes(b)
            c.corrupted += 1
        copies = 2 if (s.duplicate and rng.random() < s.duplicate) else 1
        c.duplicated += copies - 1
        if s.reorder and self._held is None and rng.random() < s.reorder:
            self._held = (data, addr)  # goes out after the next datagram
            c.reordered += 1
            return
        for _ in range(copies):
            self._emit(data, addr, now)
        if self._held is not None:
            held, self._held = self._held, None
            self._emit(*held, now)

    def release(self, now: float) -> float:
        """Send the delayed datagrams due by ``now``; return when the next one is due."""
        q = self._queue
        while q and q[0][0] <= now:
            _, _, data, addr = heapq.heappop(q)
            self._send(data, addr)
        return q[0][0] if q else math.inf

    def flush(self) -> None:
        """Send everything still held (at close: nothing is silently kept)."""
        if self._held is not None:
            self._send(*self._held)
            self._held = None
        while self._queue:
            _, _, data, addr = heapq.heappop(self._queue)
            self._send(data, addr)
