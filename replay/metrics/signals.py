"""Small vectorised helpers the metric groups share: angle wrap, pairing samples of two
topics on ``t_sim_s`` and the settling time (heading segments and observer convergence).

Every helper works on whole arrays (no Python loop per sample); the reductions fed in
chunks are in :mod:`auvlog.replay.metrics.accumulate`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from auvlog.channels import wrap_angles
from auvlog.replay.metrics.accumulate import Settle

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


def settling_time(
    t: np.ndarray, abs_err: np.ndarray, band: float, t0: float | None = None
) -> float:
    """Time after ``t0`` (s) from which ``abs_err`` stays within ``band``.

    The crossing after the last sample outside the band is interpolated linearly between
    that sample and the next. 0 when never outside, NaN when the last sample is outside.
    Used for the heading settling time and the observer convergence time (fed in chunks:
    :class:`~auvlog.replay.metrics.accumulate.Settle`).
    """
    s = Settle(band, t0)
    s.add(np.asarray(t, dtype=float), np.asarray(abs_err, dtype=float))
    return s.value
