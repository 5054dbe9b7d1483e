"""The leg geometry and leg switch of a waypoint mission over many runs at once.

``auvlog.sim.control.guidance.track_geometry`` (eq. 3.38-3.44) and ``advance_leg`` (the
watch-radius and along-track switch of section 3.2) with one target index and one done
flag per run, in arrays: what the batch engine's LOS/CTE guidance
(``auvlog.sim.control.batch``) and a waypoint plugin's ``Controller.step_batch``
(``examples/ilos.py``) step their runs with. The same float operations as the scalar
functions, run by run (``np.hypot`` is C's ``hypot``; only ``np.arctan2`` may round its
last bit differently from ``math.atan2``).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from auvlog.sim.waypoints import MIN_LEG_M, Waypoint

__all__ = ["BatchLegs", "LegsGeometry"]


@dataclass
class LegsGeometry:
    """``TrackGeometry`` of each run's active leg (arrays (N,), m and rad)."""

    along_to_go_m: np.ndarray
    xte_m: np.ndarray
    """+ to starboard of the track."""
    wp_dist_m: np.ndarray
    psi_track_rad: np.ndarray
    psi_los_rad: np.ndarray


class BatchLegs:
    """The legs of one mission (``waypoints``, item 0 the start of the first leg), their
    constant parts computed once; a run's leg is the index of its target (1 .. M-1)."""

    def __init__(self, waypoints: Sequence[Waypoint]) -> None:
        if len(waypoints) < 2:
            raise ValueError("a mission needs at least two waypoints")
        legs = list(itertools.pairwise(waypoints))
        # index 0 is no leg (its target is the start): a harmless placeholder
        self.px = np.array([0.0] + [p.x_m for p, _ in legs])
        self.py = np.array([0.0] + [p.y_m for p, _ in legs])
        self.tx = np.array([0.0] + [q.x_m for _, q in legs])
        self.ty = np.array([0.0] + [q.y_m for _, q in legs])
        self.radius = np.array([0.0] + [q.watch_radius_m for _, q in legs])
        self.dx = np.array([1.0] + [q.x_m - p.x_m for p, q in legs])
        self.dy = np.array([0.0] + [q.y_m - p.y_m for p, q in legs])
        length = [math.hypot(q.x_m - p.x_m, q.y_m - p.y_m) for p, q in legs]
        self.short = np.array([False] + [v < MIN_LEG_M for v in length])
        # a short leg divides by 1 (its along and xte are replaced by 0 below)
        self.length = np.array([1.0] + [1.0 if v < MIN_LEG_M else v for v in length])
        self.psi_track = np.array([0.0] + [math.atan2(q.y_m - p.y_m, q.x_m - p.x_m)
                                           for p, q in legs])
        self.last = len(waypoints) - 1

    def geometry(self, i: np.ndarray, x: np.ndarray, y: np.ndarray) -> LegsGeometry:
        """``track_geometry`` of leg ``i`` (target index per run) at x, y (m): a
        zero-length leg has along and xte 0 and steers by line of sight, as there."""
        dx, dy, L = self.dx[i], self.dy[i], self.length[i]
        xt, yt = self.tx[i] - x, self.ty[i] - y
        g = LegsGeometry((xt * dx + yt * dy) / L, ((y - self.py[i]) * dx - (x - self.px[i]) * dy)
                         / L, np.hypot(xt, yt), self.psi_track[i], np.arctan2(yt, xt))
        short = self.short[i]
        if short.any():
            g.along_to_go_m = np.where(short, 0.0, g.along_to_go_m)
            g.xte_m = np.where(short, 0.0, g.xte_m)
            g.psi_track_rad = np.where(short, g.psi_los_rad, g.psi_track_rad)
        return g

    def advance(self, index: np.ndarray, done: np.ndarray, x: np.ndarray,
                y: np.ndarray) -> LegsGeometry:
        """``advance_leg`` of every run not ``done``: its target counts as reached inside
        the watch radius or passed once the along-track distance to go is <= 0, then the
        next leg is taken, as many as the position warrants; the last one reached sets
        ``done`` (the leg stays the last). ``index`` (int) and ``done`` (bool) are
        updated in place; returns the geometry of each run's leg after the switch."""
        g = self.geometry(index, x, y)
        hit = (g.wp_dist_m <= self.radius[index]) | (g.along_to_go_m <= 0.0)
        todo = np.nonzero(hit & ~done)[0]
        while len(todo):
            end = index[todo] == self.last
            done[todo[end]] = True
            todo = todo[~end]
            index[todo] += 1
            h = self.geometry(index[todo], x[todo], y[todo])
            for name in ("along_to_go_m", "xte_m", "wp_dist_m", "psi_track_rad",
                         "psi_los_rad"):
                getattr(g, name)[todo] = getattr(h, name)
            hit = (h.wp_dist_m <= self.radius[index[todo]]) | (h.along_to_go_m <= 0.0)
            todo = todo[hit]
        return g
