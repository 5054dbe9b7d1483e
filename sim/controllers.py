"""The three controllers of the thesis on the controller interface (``sim.control``).

* ``smc``: state-feedback heading SMC (section 3.1.1, eq. 3.17), measures v, r, psi;
* ``observer_smc``: the same law on Luenberger estimates (section 3.1.2, eq. 3.24/3.28),
  measures psi only;
* ``waypoint``: LOS + cross-track SMC waypoint tracking (section 3.2, eq. 3.38-3.50),
  measures psi, r, x, y (r from the observer when ``estimator = "observer"``).

Each designs on the nominal model it is given, whatever the plant has. Their scenario
keys (``[controller]``, docs/scenarios.md) are read here: degrees at this edge only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from sim.angles import wrap_angle
from sim.control import (
    WAYPOINT_TASK,
    Command,
    Controller,
    DesignContext,
    GuidanceStatus,
    Measurement,
    ParamTable,
    Task,
    register,
)
from sim.guidance import DONE, CteGains, LosGains, SwitchGains, WaypointGuidance
from sim.observer import LuenbergerObserver, ObserverGains, observer_gain
from sim.params import FT_TO_M
from sim.reference import HeadingProfile
from sim.smc import HeadingSmc, SmcGains, design_smc

# ---------------------------------------------------------------- parameters

#: Pole bounds (rad/s): poles faster than this are not a steering design (and the step
#: bound of docs/scenarios.md would refuse them); closer than POLE_GAP place_poles
#: cannot separate them for the single rudder input (eq. 3.9, Ackermann).
MAX_POLE_RADPS = 100.0
POLE_GAP_RADPS = 1e-3
#: |gain| bound of the LOS law (eq. 3.45-3.46): finite products in every step.
MAX_LOS_GAIN = 1000.0


@dataclass(frozen=True)
class ObserverParams:
    """Luenberger observer of eq. 3.24: poles of A - L C (rad/s) and the initial estimate."""

    gains: ObserverGains = ObserverGains()
    initial: tuple[float, float, float] | None = None
    """[v (m/s), r (rad/s), psi (rad)]; None: [0, 0, first measured heading]."""


@dataclass(frozen=True)
class SmcParams:
    """State-feedback SMC: its gains (poles rad/s, eta, eps rad)."""

    smc: SmcGains = SmcGains()


@dataclass(frozen=True)
class ObserverSmcParams:
    """Observer-based SMC: the SMC gains and the observer."""

    smc: SmcGains = SmcGains()
    observer: ObserverParams = ObserverParams()


@dataclass(frozen=True)
class WaypointParams:
    """LOS/CTE tracking gains, their switching, and where the yaw rate comes from."""

    los: LosGains = LosGains()
    cte: CteGains = CteGains()
    switch: SwitchGains = SwitchGains()
    estimator: str = "measured"
    """Yaw rate "measured", or from the "observer" (heading and position only)."""
    observer: ObserverParams = ObserverParams()


def _poles(t: ParamTable, key: str, strict: bool) -> tuple[float, ...] | None:
    """Three real poles (rad/s), <= 0 (< 0 when ``strict``), distinct; None if absent."""
    if not t.has(key):
        return None
    poles = tuple(t.numbers(key, 3))
    bad = [p for p in poles if (p >= 0 if strict else p > 0) or p < -MAX_POLE_RADPS]
    if bad:
        bound = "< 0" if strict else "<= 0"
        t.fail_key(key, f"must all be {bound} and >= -{MAX_POLE_RADPS:g} rad/s "
                   f"(got {list(poles)})")
    gaps = [abs(a - b) for i, a in enumerate(poles) for b in poles[i + 1:]]
    if min(gaps) < POLE_GAP_RADPS:
        t.fail_key(key, f"must be distinct (at least {POLE_GAP_RADPS:g} rad/s apart; a single "
                   f"rudder cannot place a repeated pole) (got {list(poles)})")
    return poles


def _smc_gains(t: ParamTable) -> SmcGains:
    d = SmcGains()
    return SmcGains(
        poles=_poles(t, "poles", strict=False) or d.poles,
        eta=t.number("eta", d.eta, positive=True),
        eps=t.number("eps", d.eps, positive=True),
    )


def _observer(t: ParamTable) -> ObserverParams:
    poles = _poles(t, "observer_poles", strict=True)
    initial = None
    if t.has("observer_initial"):
        oi = t.table("observer_initial")
        initial = (oi.number("v_mps", 0.0, minimum=-10.0, maximum=10.0),
                   math.radians(oi.number("r_deg_s", 0.0, minimum=-360.0, maximum=360.0)),
                   math.radians(oi.number("psi_deg", 0.0, minimum=-360.0, maximum=360.0)))
        oi.done()
    return ObserverParams(ObserverGains(poles) if poles else ObserverGains(), initial)


def _guidance_gains(t: ParamTable) -> tuple[LosGains, CteGains, SwitchGains]:
    lt, d_los = t.table("los"), LosGains()
    # eta and phi (the boundary layer, a divisor) > 0; a1..a4 carry their signs
    los = LosGains(**{k: lt.number(k, getattr(d_los, k), positive=k in ("eta", "phi"),
                                   minimum=-MAX_LOS_GAIN, maximum=MAX_LOS_GAIN)
                      for k in ("a1", "a2", "a3", "a4", "eta", "phi")})
    lt.done()
    ct, d_cte = t.table("cte"), CteGains()
    cte = CteGains(**{k: ct.number(k, getattr(d_cte, k), positive=True,
                                   maximum=1.0 if k == "cos_guard" else MAX_LOS_GAIN)
                      for k in ("lambda1", "lambda2", "eta", "phi", "cos_guard")})
    ct.done()
    d_sw = SwitchGains()
    above = t.number("los_above_deg", math.degrees(d_sw.to_los_rad), positive=True,
                     maximum=180.0)
    # below > above would switch back and forth every step
    below = t.number("cte_below_deg", above, positive=True, maximum=above)
    return los, cte, SwitchGains(math.radians(above), math.radians(below))


# ---------------------------------------------------------------- shared parts


def _smc_summary(law: HeadingSmc, thesis_design: Any) -> dict[str, Any]:
    d = thesis_design
    return {
        "K_thesis": d.K.tolist(), "S_thesis": d.S.tolist(), "StB_thesis": d.StB,
        "K_si": law.design.K.tolist(), "S_si": law.design.S.tolist(),
        "closed_loop_poles": sorted(float(p.real) for p in d.closed_loop_poles()),
        "eta": d.gains.eta, "eps": d.gains.eps,
    }


class _ObserverFeed:
    """The Luenberger observer of a controller: started on the first heading it sees,
    updated with the rudder the plant applies and the heading measured (eq. 3.24)."""

    def __init__(self, ctx: DesignContext, p: ObserverParams) -> None:
        self.ctx, self.p = ctx, p
        self.L = observer_gain(ctx.model, p.gains.poles)
        self.obs: LuenbergerObserver | None = None
        self._psi = math.nan

    def reset(self) -> None:
        self.obs = None

    def estimate(self, psi: float) -> tuple[float, float, float]:
        if self.obs is None:
            x0 = self.p.initial or (0.0, 0.0, psi)
            self.obs = LuenbergerObserver(self.ctx.model, self.L, self.ctx.dt_s, x0)
        self._psi = psi
        return self.obs.estimate

    def error(self) -> float:
        assert self.obs is not None
        return self.obs.error(self._psi)

    def update(self, applied_rad: float) -> None:
        if self.obs is not None:
            self.obs.update(applied_rad, self._psi)

    def summary(self) -> dict[str, Any]:
        return {"L_si": self.L.tolist(),
                "L_thesis": (self.L / np.array([FT_TO_M, 1.0, 1.0])).tolist(),
                "observer_poles": list(self.p.gains.poles)}


class _HeadingSmcBase(Controller):
    """Heading SMC (eq. 3.17) on a reference psi_d(t): the shared part of both laws."""

    def __init__(self, ctx: DesignContext, params: Any) -> None:
        self.ctx, self.params = ctx, params
        # the thesis designs in its own units; HeadingSmc acts on SI states
        self._design = design_smc(ctx.thesis_model, params.smc)
        self.law = HeadingSmc(self._design)
        self.reference = HeadingProfile((0.0,), (0.0,))

    def reset(self, task: Task) -> None:
        if task.reference is not None:
            self.reference = task.reference

    def _command(self, m: Measurement, v: float, r: float, psi: float) -> Command:
        psi_d, psi_d_dot = self.reference(m.t_s)
        split = self.law(v, r, psi, psi_d, psi_d_dot)
        return Command(rudder_rad=split.total, nominal_rad=split.nominal,
                       switching_rad=split.switching, sigma=split.sigma,
                       psi_ref_rad=wrap_angle(psi_d), psi_ref_rate_radps=psi_d_dot)

    def design_summary(self) -> dict[str, Any]:
        return _smc_summary(self.law, self._design)


# ---------------------------------------------------------------- the controllers


@register("smc")
class StateFeedbackSmc(_HeadingSmcBase):
    """State-feedback heading SMC (section 3.1.1): v, r and psi measured."""

    Params = SmcParams

    @classmethod
    def parse_params(cls, t: ParamTable) -> SmcParams:
        return SmcParams(_smc_gains(t))

    @classmethod
    def sensors(cls, params: Any) -> str:
        return "full"

    def step(self, m: Measurement) -> Command:
        return self._command(m, m.sway_mps, m.yawspeed, m.yaw)


@register("observer_smc")
class ObserverSmc(_HeadingSmcBase):
    """Observer-based heading SMC (section 3.1.2): the SMC law on [v, r, psi]_hat."""

    Params = ObserverSmcParams

    @classmethod
    def parse_params(cls, t: ParamTable) -> ObserverSmcParams:
        return ObserverSmcParams(_smc_gains(t), _observer(t))

    @classmethod
    def sensors(cls, params: Any) -> str:
        return "heading"

    def __init__(self, ctx: DesignContext, params: ObserverSmcParams) -> None:
        super().__init__(ctx, params)
        self.feed = _ObserverFeed(ctx, params.observer)

    def reset(self, task: Task) -> None:
        super().reset(task)
        self.feed.reset()

    def step(self, m: Measurement) -> Command:
        est = self.feed.estimate(m.yaw)
        cmd = self._command(m, *est)
        cmd.estimate, cmd.psi_err_rad = est, self.feed.error()
        return cmd

    def applied(self, rudder_rad: float) -> None:
        self.feed.update(rudder_rad)

    def design_summary(self) -> dict[str, Any]:
        return {**super().design_summary(), **self.feed.summary()}


@register("waypoint")
class WaypointTracker(Controller):
    """LOS + CTE waypoint tracking with watch-radius and along-track switching (3.2)."""

    task_kind = WAYPOINT_TASK
    Params = WaypointParams

    @classmethod
    def parse_params(cls, t: ParamTable) -> WaypointParams:
        los, cte, switch = _guidance_gains(t)
        estimator = t.string("estimator", "measured", ("measured", "observer"))
        return WaypointParams(los, cte, switch, estimator, _observer(t))

    @classmethod
    def sensors(cls, params: Any) -> str:
        return "heading_position" if params.estimator == "observer" else "heading_rate_position"

    def __init__(self, ctx: DesignContext, params: WaypointParams) -> None:
        self.ctx, self.params = ctx, params
        self.feed = _ObserverFeed(ctx, params.observer) if params.estimator == "observer" \
            else None
        self.guidance: WaypointGuidance | None = None

    def reset(self, task: Task) -> None:
        m, p = self.ctx.model, self.params
        # gamma1 = a22 and gamma2 = b2 of the nominal SI model (eq. 3.50)
        self.guidance = WaypointGuidance(list(task.waypoints), m.u0, float(m.A[1, 1]),
                                         float(m.B[1]), p.los, p.cte, p.switch)
        if self.feed is not None:
            self.feed.reset()

    def step(self, m: Measurement) -> Command:
        if self.guidance is None:
            raise RuntimeError("waypoint controller stepped before it was given a mission")
        est = self.feed.estimate(m.yaw) if self.feed is not None else None
        r = est[1] if est is not None else m.yawspeed
        g = self.guidance.step(m.x, m.y, m.yaw, r)
        parts = g.rudder
        cmd = Command(
            rudder_rad=parts.total, nominal_rad=parts.nominal, switching_rad=parts.switching,
            sigma=parts.sigma, psi_ref_rad=g.psi_cmd_rad,
            guidance=GuidanceStatus(g.mode, g.wp_index, g.geom.xte_m, g.geom.along_to_go_m,
                                    g.geom.wp_dist_m, g.geom.psi_track_rad),
            done=g.mode == DONE, events=g.events)
        if self.feed is not None:
            cmd.estimate, cmd.psi_err_rad = est, self.feed.error()
        return cmd

    def applied(self, rudder_rad: float) -> None:
        if self.feed is not None:
            self.feed.update(rudder_rad)

    def design_summary(self) -> dict[str, Any]:
        p = self.params
        out: dict[str, Any] = {"los": vars(p.los), "cte": vars(p.cte),
                               "switch_deg": [math.degrees(p.switch.to_los_rad),
                                              math.degrees(p.switch.to_cte_rad)]}
        if self.feed is not None:
            out.update(self.feed.summary())
        return out
