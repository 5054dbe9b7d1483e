"""Waypoints and the mission geometry built from them (plain data, SI).

A waypoint is a point of the local NED frame (x north, y east, metres) with the watch
radius of the thesis' waypoint switching (section 3.2): the one waypoint type of the
control maths, the wire and the scenario files alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Waypoint:
    """A waypoint in local NED: x_m north (m), y_m east (m), watch_radius_m (m, > 0)."""

    x_m: float
    y_m: float
    watch_radius_m: float


#: Shortest leg (m) with a track line: a shorter one is refused by ``mission_problem``.
MIN_LEG_M = 1e-6
#: Largest |x|, |y| (m) of a waypoint: what MISSION_ITEM_INT carries (int32 at 1e4 per m).
MAX_ABS_M = (2**31 - 1) / 1e4


def mission_problem(wps: list[Waypoint]) -> tuple[int, str] | None:
    """(index, what is wrong) of the first bad waypoint of a mission, or None if it can be
    flown: finite and within the wire's range, watch radius > 0, no zero-length leg, each
    watch radius smaller than its leg (else the waypoint counts as reached at its start).
    The one check of scenario files and of missions uploaded by a ground station."""
    if len(wps) < 2:
        return len(wps), f"needs at least two waypoints (got {len(wps)})"
    for i, w in enumerate(wps):
        if not (abs(w.x_m) <= MAX_ABS_M and abs(w.y_m) <= MAX_ABS_M):
            return i, f"({w.x_m}, {w.y_m}) m is beyond the wire's +/-{MAX_ABS_M:.0f} m"
        if not w.watch_radius_m > 0:
            return i, f"watch radius must be > 0 (got {w.watch_radius_m})"
    for i in range(1, len(wps)):
        leg = math.hypot(wps[i].x_m - wps[i - 1].x_m, wps[i].y_m - wps[i - 1].y_m)
        if leg < MIN_LEG_M:
            return i, "zero-length leg (same point as the one before)"
        if wps[i].watch_radius_m >= leg:
            return i, (f"watch radius {wps[i].watch_radius_m} m is not smaller than its leg "
                       f"{leg:.3f} m")
    return None


def rounded_polyline(
    corners: list[tuple[float, float]], fillet_radius_m: float, arc_step_deg: float
) -> list[tuple[float, float]]:
    """Waypoints along a polyline whose inner corners are rounded by circular arcs.

    Each inner corner is replaced by a fillet of the given radius tangent to both legs,
    sampled every ``arc_step_deg`` of turn (tangent points included); end points are kept.
    This is how the figure 4-17 rectangle is built from its four corners.
    """
    pts = [np.asarray(c, dtype=float) for c in corners]
    out: list[tuple[float, float]] = [tuple(pts[0])]
    for i in range(1, len(pts) - 1):
        p0, p1, p2 = pts[i - 1], pts[i], pts[i + 1]
        d_in = (p1 - p0) / np.linalg.norm(p1 - p0)
        d_out = (p2 - p1) / np.linalg.norm(p2 - p1)
        turn = math.atan2(d_in[0] * d_out[1] - d_in[1] * d_out[0], float(d_in @ d_out))
        if abs(turn) < 1e-9:
            out.append(tuple(p1))
            continue
        t = fillet_radius_m * math.tan(abs(turn) / 2.0)  # corner to tangent point
        start = p1 - d_in * t
        # Centre to starboard (turn > 0, clockwise seen from above in NED) or port.
        side = 1.0 if turn > 0 else -1.0
        normal = np.array([-d_in[1], d_in[0]]) * side
        centre = start + normal * fillet_radius_m
        n = max(1, math.ceil(math.degrees(abs(turn)) / arc_step_deg))
        a0 = math.atan2(start[1] - centre[1], start[0] - centre[0])
        for k in range(n + 1):
            a = a0 + turn * k / n
            out.append(
                (
                    centre[0] + fillet_radius_m * math.cos(a),
                    centre[1] + fillet_radius_m * math.sin(a),
                )
            )
    out.append(tuple(pts[-1]))
    return [(float(x), float(y)) for x, y in out]
