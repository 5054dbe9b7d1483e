"""Heading references for path tracking (figures 4-1, 4-4, 4-6, 4-8).

A profile is a list of (t_s, psi_rad) breakpoints joined by straight lines: a repeated
time is a step, a sloped segment a ramp, one point a constant heading. Held after the last
point. Stated as data so scenarios stay TOML.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass


@dataclass(frozen=True)
class HeadingProfile:
    """Piecewise-linear heading reference psi_d(t) (rad) with its slope (rad/s)."""

    times_s: tuple[float, ...]
    headings_rad: tuple[float, ...]

    def __post_init__(self) -> None:
        if not self.times_s or len(self.times_s) != len(self.headings_rad):
            raise ValueError("a heading profile needs matching, non-empty times and headings")
        if any(b < a for a, b in zip(self.times_s, self.times_s[1:], strict=False)):
            raise ValueError("heading profile times must not decrease")

    def __call__(self, t: float) -> tuple[float, float]:
        """(psi_d, psi_d_dot) at time t (s)."""
        ts, ps = self.times_s, self.headings_rad
        i = bisect.bisect_right(ts, t)
        if i == 0:
            return ps[0], 0.0
        if i == len(ts):
            return ps[-1], 0.0
        t0, t1, p0, p1 = ts[i - 1], ts[i], ps[i - 1], ps[i]
        rate = (p1 - p0) / (t1 - t0)
        return p0 + rate * (t - t0), rate
