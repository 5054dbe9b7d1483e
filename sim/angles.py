"""Angle wrapping, the one definition: every angle difference is taken the short way round.

The thesis wraps heading errors to +/-180 deg (section 3.2); here every wrapped angle is
in (-pi, pi] (rad), scalar (``wrap_angle``, plain floats for the per-step loops) or
vectorised (``wrap_angles``, numpy, for logs and metrics).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def wrap_angle(a: float) -> float:
    """Wrap an angle (rad) to (-pi, pi]."""
    w = math.fmod(a + math.pi, 2.0 * math.pi)
    if w <= 0.0:
        w += 2.0 * math.pi
    return w - math.pi


def wrap_angles(a: Any) -> np.ndarray:
    """Angles (rad) wrapped to (-pi, pi], vectorised."""
    a = np.asarray(a, dtype=float)
    return math.pi - np.remainder(math.pi - a, 2 * math.pi)
