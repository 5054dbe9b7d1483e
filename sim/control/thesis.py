"""The three controllers of the thesis on the controller interface (``auvlog.sim.control``).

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

from auvlog.sim.angles import wrap_angle
from auvlog.sim.control import (
    NAN,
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
from auvlog.sim.control.design import (
    design_observer,
    design_poles,
    equivalent_gain,
    worst_case_margin,
)
from auvlog.sim.control.guidance import (
    CTE_EFFORT,
    DONE,
    HEADING,
    LOS_EFFORT,
    CteGains,
    LosGains,
    SwitchGains,
    WaypointGuidance,
    los_rudder,
)
from auvlog.sim.control.loopcheck import cte_problem, los_problem, smc_problem
from auvlog.sim.control.observer import (
    OBSERVER_DESIGNS,
    KalmanNoise,
    LuenbergerObserver,
    ObserverGains,
)
from auvlog.sim.control.smc import HeadingSmc, SmcGains, design_smc
from auvlog.sim.reference import HeadingProfile
from auvlog.sim.vehicles.params import FT_TO_M

# ---------------------------------------------------------------- parameters

#: Pole bounds (rad/s): poles faster than this are not a steering design (and the step
#: bound of docs/scenarios.md would refuse them); closer than POLE_GAP they count as
#: repeated, which the design refuses: a repeated pole of the single rudder input leaves
#: A - B K without a full set of eigenvectors, and the sliding surface is one (eq. 3.16).
MAX_POLE_RADPS = 100.0
POLE_GAP_RADPS = 1e-3
#: |gain| bound of the LOS law (eq. 3.45-3.46): finite products in every step.
MAX_LOS_GAIN = 1000.0


@dataclass(frozen=True)
class ObserverParams:
    """Luenberger observer of eq. 3.24: how L is designed and the initial estimate."""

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
    """``observer_design`` (robust / poles / kalman; ``observer_poles`` alone means
    "poles"), its own keys, and ``observer_initial``: docs/scenarios.md."""
    poles = _poles(t, "observer_poles", strict=True)
    design = t.string("observer_design", "poles" if poles else "robust", OBSERVER_DESIGNS)
    d = ObserverGains()
    for key, owner in (("observer_poles", "poles"), ("observer_box_percent", "robust"),
                       ("observer_noise", "kalman")):
        if t.has(key) and design != owner:
            t.fail_key(key, f'applies only to observer_design = "{owner}" (got "{design}")')
    box = t.number("observer_box_percent", d.box_percent, positive=True)
    if box >= 100:
        t.fail_key("observer_box_percent", f"must be < 100 (got {box})")
    nt, dk = t.table("observer_noise"), d.kalman
    kalman = KalmanNoise(
        nt.number("sway_accel_mps2", dk.sway_accel_mps2, positive=True),
        math.radians(nt.number("yaw_accel_deg_s2", math.degrees(dk.yaw_accel_radps2),
                               positive=True)),
        math.radians(nt.number("heading_deg", math.degrees(dk.heading_rad), positive=True)))
    nt.done()
    initial = None
    if t.has("observer_initial"):
        oi = t.table("observer_initial")
        initial = (oi.number("v_mps", 0.0, minimum=-10.0, maximum=10.0),
                   math.radians(oi.number("r_deg_s", 0.0, minimum=-360.0, maximum=360.0)),
                   math.radians(oi.number("psi_deg", 0.0, minimum=-360.0, maximum=360.0)))
        oi.done()
    return ObserverParams(ObserverGains(design, poles or d.poles, box, kalman), initial)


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


def _limit(ctx: DesignContext) -> float:
    """The rudder limit a loop check judges against (rad): the servo's, else the wire's
    full scale (the plant refuses beyond it)."""
    return ctx.actuator.limit_rad or ctx.rudder_norm_rad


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
    updated with the rudder the plant applies and the heading measured (eq. 3.24).
    L from ``auvlog.sim.control.design.design_observer`` (robust / poles / Kalman) for the SMC
    ``smc``."""

    def __init__(self, ctx: DesignContext, p: ObserverParams, smc: SmcGains = SmcGains()
                 ) -> None:
        self.ctx, self.p, self.smc = ctx, p, smc
        self.L = design_observer(ctx.params, p.gains, smc, ctx.dt_s)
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
        g = self.p.gains
        placed = design_poles(g, self.smc, self.ctx.params)
        eig = np.linalg.eigvals(self.ctx.model.A - np.outer(self.L, [0.0, 0.0, 1.0]))
        return {"L_si": self.L.tolist(),
                "L_thesis": (self.L / np.array([FT_TO_M, 1.0, 1.0])).tolist(),
                "observer_design": g.design,
                "observer_poles": list(placed) if placed is not None
                else sorted(float(z.real) for z in eig),
                "observer_worst_margin": worst_case_margin(
                    self.L, g.box_percent if g.design == "robust" else 20.0, self.smc,
                    nominal=self.ctx.params)}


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

    def set_params(self, params: Any) -> None:
        """New eta / eps (eq. 3.17) from the next step; the poles stay (a new K and S
        mid-run would jump the sliding variable). Refused (``ValueError`` saying why) when
        the loop would not fly at them (``loopcheck.smc_problem``: unstable, or saturating
        the rudder on every step; with the observer in the loop when there is one)."""
        if params.smc.poles != self.params.smc.poles:
            raise ValueError("the SMC poles are fixed for the run")
        if getattr(params, "observer", None) != getattr(self.params, "observer", None):
            raise ValueError("the observer is fixed for the run")
        design = design_smc(self.ctx.thesis_model, params.smc)
        why = smc_problem(design, self.ctx.dt_s, _limit(self.ctx), self._observer_gain())
        if why is not None:
            raise ValueError(f"refused: with these SMC gains {why}")
        self._design = design
        self.law = HeadingSmc(design)
        self.params = params

    def _observer_gain(self) -> np.ndarray | None:
        """L of the observer the law acts through (None: the state is measured)."""
        return None

    def _command(self, m: Measurement, v: float, r: float, psi: float) -> Command:
        psi_d, psi_d_dot = self.reference(m.t_s)
        nominal, switching, sigma = self.law.parts(v, r, psi, psi_d, psi_d_dot)
        # positional: rudder, nominal, switching, sigma, psi_ref, psi_ref_rate
        return Command(nominal + switching, nominal, switching, sigma, wrap_angle(psi_d),
                       psi_d_dot)

    def design_summary(self) -> dict[str, Any]:
        return {**_smc_summary(self.law, self._design),
                "K_eq_si": equivalent_gain(self.ctx.params, self.params.smc).tolist()}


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
        self.feed = _ObserverFeed(ctx, params.observer, params.smc)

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

    def _observer_gain(self) -> np.ndarray | None:
        return self.feed.L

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
        self.hold: HeadingProfile | None = None

    def reset(self, task: Task) -> None:
        """A waypoint mission, or a heading reference: then it holds that heading with
        its LOS heading SMC (eq. 3.45-3.46; a ground station's STABILIZE mode, heading hold)."""
        m, p = self.ctx.model, self.params
        self.hold = task.reference if not task.waypoints else None
        if self.hold is None:
            # gamma1 = a22 and gamma2 = b2 of the nominal SI model (eq. 3.50)
            self.guidance = WaypointGuidance(list(task.waypoints), m.u0, float(m.A[1, 1]),
                                             float(m.B[1]), p.los, p.cte, p.switch)
        if self.feed is not None:
            self.feed.reset()

    def set_params(self, params: Any) -> None:
        """New LOS / CTE gains and switch angles from the next step, on the same mission;
        refused (``ValueError`` saying why) when either loop would not fly at them
        (``loopcheck``: unstable, or saturating the rudder on every step)."""
        if params.estimator != self.params.estimator or params.observer != self.params.observer:
            raise ValueError("the estimator and the observer are fixed for the run")
        ctx = self.ctx
        for law, check, gains in (("LOS", los_problem, params.los),
                                  ("CTE", cte_problem, params.cte)):
            why = check(gains, ctx.model, ctx.dt_s, _limit(ctx))
            if why is not None:
                raise ValueError(f"refused: with these {law} gains {why}")
        self.params = params
        if self.guidance is not None:
            g = self.guidance
            g.los, g.cte, g.switch = params.los, params.cte, params.switch

    def _hold(self, m: Measurement, r: float, hold: HeadingProfile) -> Command:
        psi_d = hold(m.t_s)[0]
        parts = los_rudder(r, m.yaw, psi_d, self.params.los)
        return Command(rudder_rad=parts.total, nominal_rad=parts.nominal,
                       switching_rad=parts.switching, sigma=parts.sigma,
                       psi_ref_rad=wrap_angle(psi_d),
                       guidance=GuidanceStatus(HEADING, -1, math.nan, math.nan, math.nan,
                                               math.nan))

    def step(self, m: Measurement) -> Command:
        est = self.feed.estimate(m.yaw) if self.feed is not None else None
        r = est[1] if est is not None else m.yawspeed
        if self.hold is not None:
            cmd = self._hold(m, r, self.hold)
            if self.feed is not None:
                cmd.estimate, cmd.psi_err_rad = est, self.feed.error()
            return cmd
        if self.guidance is None:
            raise RuntimeError("waypoint controller stepped before it was given a mission")
        # WaypointGuidance.step on plain floats (the same bits, no per-step objects)
        g, events = self.guidance, []
        nom, sw, sigma, psi_cmd, los, cte, xte, along, dist, psi_trk = g.step_values(
            m.x, m.y, m.yaw, r, events)
        mode = g.mode
        cmd = Command(nom + sw, nom, sw, sigma, psi_cmd, NAN, None, NAN,
                      GuidanceStatus(mode, g.index, xte, along, dist, psi_trk), mode == DONE,
                      events, {LOS_EFFORT: los, CTE_EFFORT: cte})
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
