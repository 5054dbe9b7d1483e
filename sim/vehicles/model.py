"""The plant: ARIES steering dynamics and kinematics, rudder actuator, ocean current.

State (SI): v sway velocity (m/s), r yaw rate (rad/s), psi heading (rad, from north
towards east, kept unwrapped inside the integrator), x north (m), y east (m).

Dynamics eq. 2.40-2.42; kinematics eq. 2.29-2.30 with the sign typo of eq. 2.30 fixed
(y_dot = u0 sin psi + v cos psi, as eq. 2.23/2.24 give with theta = phi = 0), plus a
constant ocean current in the NED frame. Fixed-step RK4 with the rudder held over the
step. The arithmetic is plain Python floats: five states do not pay numpy's per-call cost,
and the SIL plant runs this once per lockstep step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from auvlog.sim.frozen import frozen_dataclass
from auvlog.sim.vehicles.params import LinearModel

#: Typical AUV rudder limits (REMUS-class vehicles): 0.4 rad (~23 deg) and 0.35 rad/s.
DEFAULT_RUDDER_LIMIT_RAD = 0.4
DEFAULT_RUDDER_RATE_RADPS = 0.35


@dataclass(frozen=True)
class Actuator:
    """Rudder servo: magnitude saturation and rate limit; ``None`` switches either off."""

    limit_rad: float | None = DEFAULT_RUDDER_LIMIT_RAD
    rate_radps: float | None = DEFAULT_RUDDER_RATE_RADPS

    def apply(self, command_rad: float, previous_rad: float, dt_s: float) -> float:
        """The rudder angle (rad) held over the next step, given the commanded angle."""
        d = command_rad
        if self.limit_rad is not None:
            d = min(max(d, -self.limit_rad), self.limit_rad)
        if self.rate_radps is not None:
            step = self.rate_radps * dt_s
            d = min(max(d, previous_rad - step), previous_rad + step)
        return d


@frozen_dataclass
class PlantState:
    """True plant state (SI, rad)."""

    v: float = 0.0
    r: float = 0.0
    psi: float = 0.0
    x: float = 0.0
    y: float = 0.0
    rudder: float = 0.0
    """Actual rudder angle (rad) held over the last step."""
    u: float | None = None
    """Surge speed (m/s) where a vehicle's model has it as a state; None: its own (the
    ARIES model's is the constant u0)."""


@dataclass(frozen=True, eq=False)
class Plant:
    """ARIES steering plane in SI units, integrated with RK4 at a fixed step."""

    model: LinearModel
    actuator: Actuator = Actuator()
    current_north_mps: float = 0.0
    current_east_mps: float = 0.0

    def __post_init__(self) -> None:
        if self.model.units != "si":
            raise ValueError("the plant runs in SI: pass model.to_si()")
        A, B = self.model.A, self.model.B
        # Python floats: indexing numpy arrays four times a step costs more than the sums.
        object.__setattr__(self, "_coef", tuple(float(c) for c in (
            A[0, 0], A[0, 1], A[1, 0], A[1, 1], B[0], B[1], self.model.u0)))

    def derivative(
        self, v: float, r: float, psi: float, delta: float
    ) -> tuple[float, float, float, float, float]:
        """(v_dot, r_dot, psi_dot, x_dot, y_dot) of eq. 2.40-2.42 and 2.29-2.30."""
        a00, a01, a10, a11, b0, b1, u0 = self._coef
        c, s = math.cos(psi), math.sin(psi)
        return (
            a00 * v + a01 * r + b0 * delta,
            a10 * v + a11 * r + b1 * delta,
            r,
            u0 * c - v * s + self.current_north_mps,
            u0 * s + v * c + self.current_east_mps,
        )

    def step(self, s: PlantState, command_rad: float, dt_s: float) -> PlantState:
        """Advance by ``dt_s`` with the rudder command held (after the actuator).

        Classical RK4 of :meth:`derivative` (``auvlog.sim.vehicles.rk4``), written out on
        local floats: the four calls and their tuples were a third of the step's cost. The
        same operations in the same order, so the same bits as ``rk4`` over
        ``derivative`` (``tests/test_inprocess_fast.py``)."""
        d = self.actuator.apply(command_rad, s.rudder, dt_s)
        a00, a01, a10, a11, b0, b1, u0 = self._coef
        cn, ce = self.current_north_mps, self.current_east_mps
        cos, sin = math.cos, math.sin
        h = dt_s
        hh = 0.5 * h
        v, r, psi = s.v, s.r, s.psi
        bv, br = b0 * d, b1 * d
        # k1 .. k4: (v_dot, r_dot, psi_dot = r, x_dot, y_dot) of eq. 2.40-2.42, 2.29-2.30
        c, sn = cos(psi), sin(psi)
        k1v, k1r, k1p = a00 * v + a01 * r + bv, a10 * v + a11 * r + br, r
        k1x, k1y = u0 * c - v * sn + cn, u0 * sn + v * c + ce
        v2, r2, p2 = v + hh * k1v, r + hh * k1r, psi + hh * k1p
        c, sn = cos(p2), sin(p2)
        k2v, k2r, k2p = a00 * v2 + a01 * r2 + bv, a10 * v2 + a11 * r2 + br, r2
        k2x, k2y = u0 * c - v2 * sn + cn, u0 * sn + v2 * c + ce
        v3, r3, p3 = v + hh * k2v, r + hh * k2r, psi + hh * k2p
        c, sn = cos(p3), sin(p3)
        k3v, k3r, k3p = a00 * v3 + a01 * r3 + bv, a10 * v3 + a11 * r3 + br, r3
        k3x, k3y = u0 * c - v3 * sn + cn, u0 * sn + v3 * c + ce
        v4, r4, p4 = v + h * k3v, r + h * k3r, psi + h * k3p
        c, sn = cos(p4), sin(p4)
        k4v, k4r, k4p = a00 * v4 + a01 * r4 + bv, a10 * v4 + a11 * r4 + br, r4
        k4x, k4y = u0 * c - v4 * sn + cn, u0 * sn + v4 * c + ce
        w = h / 6.0
        return PlantState(v + w * (k1v + 2 * k2v + 2 * k3v + k4v),
                          r + w * (k1r + 2 * k2r + 2 * k3r + k4r),
                          psi + w * (k1p + 2 * k2p + 2 * k3p + k4p),
                          s.x + w * (k1x + 2 * k2x + 2 * k3x + k4x),
                          s.y + w * (k1y + 2 * k2y + 2 * k3y + k4y), d)
