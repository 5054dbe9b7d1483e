"""Small vectorised helpers the metric groups share: angle wrap, pairing samples of two
topics on ``t_sim_s``, RMS / max / trapezoid integral, zero-order-hold durations and the
settling time (heading segments and observer convergence).

Every helper works on whole arrays (no Python loop per sample). RMS and max skip
non-finite samples, so one missing value does not make a whole metric NaN.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from auvlog.channels import wrap_angles

#: Angles (rad) wrapped to (-pi, pi], vectorised: the one wrap (``auvlog.sim.angles``).
wrap_rad = wrap_angles


def match_times(
    t_left: Any, t_right: Any, tol_s: float = 1e-6
) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j) with ``|t_left[i] - t_right[j]| <= tol_s`` (nearest j).

    ``t_right`` must be sorted ascending. Rows of ``t_left`` without a partner are dropped.
    """
    tl = np.asarray(t_left, dtype=float)
    tr = np.asarray(t_right, dtype=float)
    if len(tl) == 0 or len(tr) == 0:
        e = np.zeros(0, dtype=np.intp)
        return e, e
    j = np.searchsorted(tr, tl)
    j0 = np.clip(j - 1, 0, len(tr) - 1)
    j1 = np.clip(j, 0, len(tr) - 1)
    pick = np.where(np.abs(tr[j1] - tl) < np.abs(tr[j0] - tl), j1, j0)
    ok = np.abs(tr[pick] - tl) <= tol_s
    return np.nonzero(ok)[0], pick[ok]


def _rms(x: np.ndarray) -> float:
    """RMS of the finite samples (NaN when there are none)."""
    x = x[np.isfinite(x)]
    return float(np.sqrt(np.mean(x * x))) if len(x) else math.nan


def _absmax(x: np.ndarray) -> float:
    """Largest |x| of the finite samples (NaN when there are none)."""
    x = x[np.isfinite(x)]
    return float(np.max(np.abs(x))) if len(x) else math.nan


def _trapz(t: np.ndarray, f: np.ndarray) -> float:
    """Trapezoid integral of ``f`` over ``t`` (0 for one sample, NaN for none)."""
    if len(t) < 2:
        return 0.0 if len(t) else math.nan
    return float(np.sum(0.5 * (f[1:] + f[:-1]) * np.diff(t)))


def _hold_dt(t: np.ndarray) -> np.ndarray:
    """Per-sample durations for a zero-order hold: t[k+1] - t[k], the last one the median."""
    if len(t) == 0:
        return np.zeros(0)
    if len(t) == 1:
        return np.zeros(1)
    d = np.diff(t)
    return np.append(d, np.median(d))


def settling_time(
    t: np.ndarray, abs_err: np.ndarray, band: float, t0: float | None = None
) -> float:
    """Time after ``t0`` (s) from which ``abs_err`` stays within ``band``.

    The crossing after the last sample outside the band is interpolated linearly between
    that sample and the next. 0 when never outside, NaN when the last sample is outside.
    Used for the heading settling time and the observer convergence time.
    """
    t = np.asarray(t, dtype=float)
    a = np.asarray(abs_err, dtype=float)
    if len(t) == 0:
        return math.nan
    t0 = float(t[0]) if t0 is None else t0
    out = np.nonzero(a > band)[0]
    if len(out) == 0:
        return 0.0
    k = int(out[-1])
    if k == len(t) - 1:
        return math.nan
    frac = (a[k] - band) / (a[k] - a[k + 1]) if a[k] != a[k + 1] else 1.0
    return float(t[k] + frac * (t[k + 1] - t[k]) - t0)
