"""Reductions fed chunk by chunk that give the same bits whatever the chunks: the sums,
order statistics and settling times the metric groups are made of.

A metric of a long run is computed as its MCAP files are read, a chunk at a time, so
what a reduction keeps must not grow with the run, and its result must not depend on
where the chunks were cut (the whole-frame path, :func:`~auvlog.replay.metrics.compute`,
feeds the same reductions one chunk: both give the same value, bit for bit):

* :class:`ExactSum`: the exact sum of every value added, rounded once at the end (a
  float64 is an integer times 2**-1074; the integers are summed exactly per binary
  exponent). numpy's pairwise sum would change with the cut points; this does not, and it
  is never less accurate than it;
* :class:`OrderStats`: exact order statistics (percentiles with numpy's linear method,
  the median as numpy's): values are kept in memory up to :data:`SPILL_VALUES`, then
  written to a temporary file, from which the wanted ranks are selected by the leading
  bits of their order-preserving keys (a histogram pass per 16 bits, then the few values
  of one bucket);
* :class:`Settle`: :func:`~auvlog.replay.metrics.signals.settling_time` from the last
  sample outside the band and the one after it;
* :class:`Moments` (RMS and max |x|) and :class:`Trapezoid` (the trapezoid integral, the
  last sample carried over) on :class:`ExactSum`.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Iterator
from typing import IO

import numpy as np

__all__ = ["SPILL_VALUES", "ExactSum", "Moments", "OrderStats", "Settle", "Trapezoid",
           "exact_sum"]

#: Values an :class:`OrderStats` holds in memory before it writes them to a file (2 MB).
SPILL_VALUES = 1 << 18
#: Mantissas (53-bit integers) are summed in two halves of 26 and 27 bits, so that a
#: float64 bincount of up to 2**26 halves per exponent is exact.
_HALF = 26
_CHUNK = 1 << 24  # values per exact bincount (< 2**26, see _HALF)
_FEW = 64  # fewer values than this are summed in a Python loop


class ExactSum:
    """The exact sum of the finite float64 values added (:meth:`add`), as a float rounded
    once (:attr:`value`); 0.0 when nothing was added. Independent of the order and the
    grouping of the values."""

    def __init__(self) -> None:
        self._acc = 0  # the sum in units of 2**-1074 (an exact Python int)
        self._special = 0.0  # the sum of the NaN and infinite values: they rule, as in np.sum

    def add(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float64).ravel()
        fin = np.isfinite(x)
        if not fin.all():
            with np.errstate(invalid="ignore"):  # inf - inf: NaN, as np.sum gives it
                self._special += float(np.sum(x[~fin]))
            x = x[fin]
        for s in range(0, len(x), _CHUNK):
            self._add(x[s:s + _CHUNK])

    def _add(self, x: np.ndarray) -> None:
        if len(x) < _FEW:  # a Python loop is cheaper than the array machinery
            acc = self._acc
            for v in x.tolist():
                num, den = v.as_integer_ratio()  # den: a power of 2, at most 2**1074
                acc += num << (1075 - den.bit_length())
            self._acc = acc
            return
        m, e = np.frexp(x)  # x = m 2**e, 0.5 <= |m| < 1 (0 for 0)
        mi = (m * 2.0**53).astype(np.int64)  # exact: 53 bits
        e0 = int(e.min())
        idx = e - e0
        n = int(idx.max()) + 1
        # mi = hi 2**26 + lo: float64 sums of up to 2**26 halves per exponent are exact
        h = np.bincount(idx, weights=(mi >> _HALF).astype(np.float64), minlength=n)
        lw = np.bincount(idx, weights=(mi & ((1 << _HALF) - 1)).astype(np.float64),
                         minlength=n)
        acc = self._acc
        # value = mi 2**(e - 53) = mi 2**(e - 53 + 1074) units of 2**-1074
        for k, (hk, lk) in enumerate(zip(h.tolist(), lw.tolist(), strict=True)):
            if hk or lk:
                part = (int(hk) << _HALF) + int(lk)
                shift = e0 + k - 53 + 1074
                # a subnormal's mantissa ends in zeros: the right shift drops no bit
                acc += part << shift if shift >= 0 else part >> -shift
        self._acc = acc

    def copy(self) -> ExactSum:
        c = ExactSum()
        c._acc, c._special = self._acc, self._special
        return c

    @property
    def value(self) -> float:
        # int / int is correctly rounded; a NaN or infinity among the values rules
        try:
            total = self._acc / (1 << 1074)
        except OverflowError:  # beyond the float range: inf, as np.sum gives it
            total = math.inf if self._acc > 0 else -math.inf
        with np.errstate(invalid="ignore"):
            return float(np.float64(total) + self._special)


class Moments:
    """RMS and max |x| of the finite samples fed (NaN without any); the sum exact."""

    def __init__(self) -> None:
        self.n = 0
        self.x2 = ExactSum()
        self.amax = -math.inf

    def add(self, x: np.ndarray) -> np.ndarray:
        """Add ``x``; returns its finite samples."""
        x = x[np.isfinite(x)]
        if len(x):
            self.n += len(x)
            self.x2.add(x * x)
            self.amax = max(self.amax, float(np.abs(x).max()))
        return x

    @property
    def rms(self) -> float:
        return math.sqrt(self.x2.value / self.n) if self.n else math.nan

    @property
    def absmax(self) -> float:
        return self.amax if self.n else math.nan


class Trapezoid:
    """The trapezoid integral of f over t, fed (t, f) in time order: the last sample is
    carried to the next chunk. NaN without samples, 0.0 with one; the sum exact."""

    def __init__(self) -> None:
        self.sum = ExactSum()
        self.last: tuple[float, float] | None = None

    def add(self, t: np.ndarray, f: np.ndarray) -> None:
        if not len(t):
            return
        if self.last is not None:
            t, f = np.append(self.last[0], t), np.append(self.last[1], f)
        self.sum.add(0.5 * (f[1:] + f[:-1]) * np.diff(t))
        self.last = (float(t[-1]), float(f[-1]))

    @property
    def value(self) -> float:
        return self.sum.value if self.last is not None else math.nan


def exact_sum(x: np.ndarray) -> float:
    """The exact sum of ``x`` rounded once (:class:`ExactSum`)."""
    s = ExactSum()
    s.add(x)
    return s.value


def _keys(x: np.ndarray) -> np.ndarray:
    """Order-preserving uint64 keys of float64 values (no NaN)."""
    b = np.ascontiguousarray(x, dtype=np.float64).view(np.uint64)
    neg = (b >> np.uint64(63)).astype(bool)
    return np.where(neg, ~b, b | np.uint64(1 << 63))


def _from_key(k: np.ndarray) -> np.ndarray:
    """The float64 values of :func:`_keys`."""
    pos = (k >> np.uint64(63)).astype(bool)
    return np.where(pos, k & np.uint64((1 << 63) - 1), ~k).view(np.float64)


class OrderStats:
    """Exact order statistics of the values added (NaN values are dropped), with bounded
    memory: beyond :data:`SPILL_VALUES` values they go to a temporary file (deleted when
    this is closed or collected). :meth:`percentile` is numpy's ``percentile`` (linear
    method) and :meth:`median` numpy's ``median``, bit for bit."""

    def __init__(self, spill_values: int | None = None) -> None:
        self.n = 0
        self._mem: list[np.ndarray] = []
        self._held = 0
        self._spill_at = SPILL_VALUES if spill_values is None else spill_values
        self._file: IO[bytes] | None = None

    def add(self, x: np.ndarray) -> None:
        x = np.asarray(x, dtype=np.float64).ravel()
        x = x[~np.isnan(x)]
        if not len(x):
            return
        self.n += len(x)
        if self._file is not None:
            x.tofile(self._file)
            return
        self._mem.append(x.copy())
        self._held += len(x)
        if self._held > self._spill_at:
            # kept open while values come; closed by close() or with this object
            self._file = tempfile.TemporaryFile(prefix="auvlog-metrics-")  # noqa: SIM115
            for a in self._mem:
                a.tofile(self._file)
            self._mem, self._held = [], 0

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def _read(self) -> Iterator[np.ndarray]:
        """The spilled values, a block of at least 65,536 at a time."""
        f = self._file
        assert f is not None
        f.flush()
        f.seek(0)
        while len(a := np.fromfile(f, dtype=np.float64, count=max(self._spill_at, 1 << 16))):
            yield a

    def kth(self, ks: list[int]) -> list[float]:
        """The values of 0-based ranks ``ks`` in ascending order."""
        if self._file is None:
            mem = self._mem
            a = np.concatenate(mem) if len(mem) != 1 else mem[0].copy()
            a.partition(sorted(set(ks)))
            return [float(a[k]) for k in ks]
        return [self._select(k) for k in ks]

    def _select(self, k: int) -> float:
        """Rank ``k`` of the spilled values: the bucket of its leading key bits, 16 at a
        time, until a bucket is small enough to hold."""
        prefix, bits = np.uint64(0), 0
        while True:
            shift = np.uint64(64 - bits - 16)
            counts = np.zeros(1 << 16, np.int64)
            for a in self._read():
                key = _keys(a)
                if bits:
                    key = key[(key >> np.uint64(64 - bits)) == prefix]
                counts += np.bincount(((key >> shift) & np.uint64(0xFFFF)).astype(np.intp),
                                      minlength=1 << 16)
            c = np.cumsum(counts)
            b = int(np.searchsorted(c, k, side="right"))
            k -= int(c[b - 1]) if b else 0
            prefix, bits = (prefix << np.uint64(16)) | np.uint64(b), bits + 16
            if bits == 64:  # one key: one value
                return float(_from_key(np.array([prefix], np.uint64))[0])
            if counts[b] <= self._spill_at:
                break
        got = [a[(_keys(a) >> np.uint64(64 - bits)) == prefix] for a in self._read()]
        sel = np.concatenate(got)
        sel.partition(k)
        return float(sel[k])

    def percentile(self, q_pct: float) -> float:
        """``np.percentile(values, q_pct)`` (linear method); NaN without values."""
        n = self.n
        if n == 0:
            return math.nan
        q = np.true_divide(q_pct, 100)
        v = (n - 1) * q
        if v >= n - 1:
            lo = hi = n - 1
            gamma = 0.0
        else:
            lo = math.floor(v)
            hi, gamma = lo + 1, float(v - lo)
        a, b = (np.float64(x) for x in self.kth([lo, hi]))
        d = b - a
        return float(b - d * (1 - gamma) if gamma >= 0.5 else a + d * gamma)

    def median(self) -> float:
        """``np.median(values)`` (the mean of the two middle values for an even count);
        NaN without values."""
        n = self.n
        if n == 0:
            return math.nan
        if n % 2:
            return self.kth([n // 2])[0]
        return float(np.mean(np.array(self.kth([n // 2 - 1, n // 2]))))


class Settle:
    """:func:`~auvlog.replay.metrics.signals.settling_time` fed in chunks: the time after
    ``t0`` (s) from which ``|e|`` stays within ``band``, interpolated after the last
    sample outside it; 0.0 never outside, NaN outside at the end or without samples."""

    def __init__(self, band: float, t0: float | None = None) -> None:
        self.band, self.t0 = band, t0
        self.n = 0
        self._out: tuple[float, float] | None = None  # the last sample outside
        self._after: tuple[float, float] | None = None  # the sample after it

    def add(self, t: np.ndarray, a: np.ndarray) -> None:
        if not len(t):
            return
        if self.t0 is None:
            self.t0 = float(t[0])
        self.n += len(t)
        out = np.nonzero(a > self.band)[0]
        if len(out):
            k = int(out[-1])
            self._out = (float(t[k]), float(a[k]))
            self._after = (float(t[k + 1]), float(a[k + 1])) if k + 1 < len(t) else None
        elif self._out is not None and self._after is None:
            self._after = (float(t[0]), float(a[0]))

    @property
    def value(self) -> float:
        if self.n == 0 or self.t0 is None:
            return math.nan
        if self._out is None:
            return 0.0
        if self._after is None:
            return math.nan
        (tk, ak), (tn, an) = self._out, self._after
        band = self.band
        frac = (ak - band) / (ak - an) if ak != an else 1.0
        return float(tk + frac * (tn - tk) - self.t0)
