"""Integral line-of-sight (ILOS) path following for ARIES, a plugin example
(``controller.type = "ilos.py:IlosTracker"`` from a scenario in this folder).

Guidance: Fossen, Handbook of Marine Craft Hydrodynamics and Motion Control, 2nd ed.,
eq. 12.108-12.110, on the leg waypoints[i-1] -> waypoints[i]:

    psi_d     = pi_p - atan(Kp (y_e + sigma y_int)),      Kp = 1 / Delta
    y_int_dot = Delta y_e / (Delta^2 + (y_e + sigma y_int)^2)

pi_p the leg's direction, y_e the cross-track error (``auvlog.sim.guidance.track_geometry``:
+ to starboard), Delta the lookahead distance (m) and sigma (Fossen's kappa) the
integral gain. The integral term builds up the crab angle a current (or the sway drift)
needs, so a straight leg is held without the steady offset a plain LOS has. The
integrator is reset to 0 at each new leg (its crab angle belongs to the leg direction).

Leg switching as ``auvlog.sim.guidance.WaypointGuidance``: a waypoint counts as reached inside
its watch radius or once the along-track distance to go is <= 0; after the last one the
mode is "DONE", ``done`` is set, and the last leg's direction is held.

Inner loop: PD heading autopilot with yaw-rate feedback, delta = kp e - kd r
(e = wrap(psi_d - psi)), gains by pole placement of the yaw loop r_dot = a22 r + b2 delta:
s^2 + (b2 kd - a22) s + b2 kp = s^2 + 2 zeta wn s + wn^2, i.e. kp = wn^2 / b2 and
kd = (2 zeta wn + a22) / b2; wn = 0.4 rad/s, zeta = 0.9 give kp = -2.797 rad/rad,
kd = -10.718 rad/(rad/s) on the nominal model (b2 < 0: both negative).

Defaults: Delta = 6 m (2 ARIES lengths; the guidance time constant Delta / u0 = 3.9 s
is 1.4x the inner loop's 1/(zeta wn) = 2.8 s), sigma = 0.2. Tuned on
examples/ilos-rectangle.toml (0.1 m/s current to the east) by a sweep of Delta 6..15 m,
sigma 0..2, wn 0.3/0.4: RMS cross-track error on the five straight legs, the first 30 s
of each leg left out, 0.31 m against the thesis LOS/CTE controller's 0.71 m on the same
current (sigma = 1 or more makes the integral overshoot: 3.3 m and worse).

Internals: ``y_int`` (m), ``psi_d`` (rad), ``y_e`` (m).

``step_batch``: the same law over many runs at once for the batch engine of campaigns and
``auvlog compare`` (``Controller.step_batch``): the leg switch of every run by
``auvlog.sim.control.batch.BatchLegs``, the integrator one value per run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from auvlog.sim.angles import wrap_angle
from auvlog.sim.control import (
    WAYPOINT_TASK,
    Command,
    Controller,
    DesignContext,
    GuidanceStatus,
    Measurement,
    Task,
)
from auvlog.sim.control.batch import BatchLegs, wrap
from auvlog.sim.guidance import TrackGeometry, advance_leg, track_geometry
from auvlog.sim.waypoints import Waypoint


@dataclass(frozen=True)
class IlosParams:
    """ILOS guidance (m, -) and the inner PD heading loop's poles (rad/s, -)."""

    lookahead_m: float = 6.0
    """Delta (m); Kp = 1 / Delta."""
    sigma: float = 0.2
    """integral gain sigma (Fossen's kappa), > 0; 0 gives plain LOS."""
    wn_radps: float = 0.40
    """inner heading loop natural frequency (rad/s)."""
    zeta: float = 0.90
    """inner heading loop damping ratio."""
    reset_integral_on_leg: bool = True

    def validate(self) -> None:
        if not self.lookahead_m > 0:
            raise ValueError(f"lookahead_m: must be > 0 (got {self.lookahead_m})")
        if not self.sigma >= 0:
            raise ValueError(f"sigma: must be >= 0 (got {self.sigma})")
        if not self.wn_radps > 0:
            raise ValueError(f"wn_radps: must be > 0 (got {self.wn_radps})")
        if not self.zeta > 0:
            raise ValueError(f"zeta: must be > 0 (got {self.zeta})")


class IlosTracker(Controller):
    """Fossen's ILOS path following with an inner PD heading loop (waypoint task)."""

    task_kind = WAYPOINT_TASK
    Params = IlosParams

    @classmethod
    def sensors(cls, params: IlosParams) -> str:
        return "heading_rate_position"

    def __init__(self, ctx: DesignContext, params: IlosParams) -> None:
        self.ctx, self.p = ctx, params
        a22, b2 = float(ctx.model.A[1, 1]), float(ctx.model.B[1])
        wn, z = params.wn_radps, params.zeta
        self.kp = wn * wn / b2
        self.kd = (2.0 * z * wn + a22) / b2
        self.waypoints: list[Waypoint] = []
        self.index, self.done, self.y_int = 1, False, 0.0

    def reset(self, task: Task) -> None:
        if len(task.waypoints) < 2:
            raise ValueError("ILOS needs a mission of at least two waypoints")
        self.waypoints = list(task.waypoints)
        self.index, self.done, self.y_int = 1, False, 0.0
        self.batch: tuple[BatchLegs, np.ndarray, np.ndarray, np.ndarray] | None = None

    def _advance(self, x: float, y: float, events: list[str]) -> TrackGeometry:
        """The active leg's geometry, switching legs as the thesis controller does."""
        if self.done:
            return track_geometry(self.waypoints[self.index - 1], self.waypoints[self.index],
                                  x, y)
        leg = advance_leg(self.waypoints, self.index, x, y, events)
        if leg.index != self.index and self.p.reset_integral_on_leg:
            self.y_int = 0.0  # the crab angle belongs to the old leg's direction
        self.index, self.done = leg.index, leg.done
        return leg.geom

    def step(self, m: Measurement) -> Command:
        if not self.waypoints:
            raise RuntimeError("ILOS stepped before it was given a mission")
        events: list[str] = []
        g = self._advance(m.x, m.y, events)
        p, D = self.p, self.p.lookahead_m
        y_e = g.xte_m
        if self.done:
            psi_d = g.psi_track_rad
        else:
            ye_i = y_e + p.sigma * self.y_int
            psi_d = wrap_angle(g.psi_track_rad - math.atan(ye_i / D))
            self.y_int += self.ctx.dt_s * D * y_e / (D * D + ye_i * ye_i)
        e = wrap_angle(psi_d - m.yaw)
        rudder = self.kp * e - self.kd * m.yawspeed
        return Command(
            rudder_rad=rudder, nominal_rad=rudder, psi_ref_rad=psi_d,
            guidance=GuidanceStatus("DONE" if self.done else "LOS", self.index, y_e,
                                    g.along_to_go_m, g.wp_dist_m, g.psi_track_rad),
            done=self.done, events=events,
            internals={"y_int": self.y_int, "psi_d": psi_d, "y_e": y_e})

    def step_batch(self, m: dict[str, np.ndarray], t_s: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`step` for many runs at once (``Controller.step_batch``): target index,
        done flag and integrator one value per run, the leg switch by ``BatchLegs``."""
        x, y = m["x"], m["y"]
        if self.batch is None:
            n = len(x)
            self.batch = (BatchLegs(self.waypoints), np.full(n, self.index, np.int64),
                          np.full(n, self.done), np.full(n, self.y_int))
        legs, index, done, y_int = self.batch
        was = index.copy()
        g = legs.advance(index, done, x, y)
        p, D = self.p, self.p.lookahead_m
        if p.reset_integral_on_leg:
            y_int = np.where(index != was, 0.0, y_int)  # the crab angle of the old leg
        y_e = g.xte_m
        ye_i = y_e + p.sigma * y_int
        psi_d = np.where(done, g.psi_track_rad, wrap(g.psi_track_rad - np.arctan(ye_i / D)))
        y_int = np.where(done, y_int, y_int + self.ctx.dt_s * D * y_e / (D * D + ye_i * ye_i))
        self.batch = (legs, index, done, y_int)
        e = wrap(psi_d - m["yaw"])
        return self.kp * e - self.kd * m["yawspeed"], psi_d, index.copy(), done.copy()

    def design_summary(self) -> dict[str, Any]:
        p = self.p
        return {"lookahead_m": p.lookahead_m, "Kp_per_m": 1.0 / p.lookahead_m,
                "sigma": p.sigma, "kp": self.kp, "kd": self.kd,
                "inner_poles": {"wn_radps": p.wn_radps, "zeta": p.zeta}}
