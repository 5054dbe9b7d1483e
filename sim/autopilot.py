"""The controller side of one step: measurements in, rudder command out.

One class for the three controllers of the thesis, so the same object runs in the
in-process closed loop and in the controller process:

* ``smc``: state-feedback heading SMC (section 3.1.1), needs v, r, psi;
* ``observer_smc``: the same law on Luenberger estimates (section 3.1.2), psi only;
* ``waypoint``: LOS + CTE waypoint tracking (section 3.2), needs psi, r, x, y
  (r from the observer when ``estimator = "observer"``).

Pure computation: no sockets, no files, no clocks.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace

import numpy as np

from sim.angles import wrap_angle
from sim.guidance import DONE, CteGains, LosGains, SwitchGains, WaypointGuidance
from sim.model import Actuator
from sim.observer import LuenbergerObserver, ObserverGains, observer_gain
from sim.params import AriesParams
from sim.reference import HeadingProfile
from sim.smc import HeadingSmc, SmcGains, design_smc
from sim.waypoints import Waypoint
from sim.wire import NAN, SensorPacket, rudder_roundtrip

#: Sensor set each controller subscribes to (the plant sends nothing else).
SENSOR_SET = {
    "smc": "full",
    "observer_smc": "heading",
    "waypoint": "heading_rate_position",
    "waypoint_observer": "heading_position",
}


@dataclass(frozen=True)
class ControllerConfig:
    """Everything the controller process needs (a part of the scenario)."""

    kind: str = "smc"
    """"smc", "observer_smc" or "waypoint"."""
    dt_s: float = 0.01
    smc: SmcGains = SmcGains()
    observer: ObserverGains = ObserverGains()
    observer_initial: tuple[float, float, float] | None = None
    """Initial estimate [v (m/s), r (rad/s), psi (rad)]; None: [0, 0, first heading]."""
    estimator: str = "measured"
    """For waypoint missions: yaw rate "measured" or from the "observer"."""
    reference: HeadingProfile = HeadingProfile((0.0,), (0.0,))
    waypoints: tuple[Waypoint, ...] = ()
    los: LosGains = LosGains()
    cte: CteGains = CteGains()
    switch: SwitchGains = SwitchGains()
    actuator: Actuator = Actuator()
    """The controller's model of the rudder servo (to feed the observer what is applied)."""
    rudder_norm_rad: float = 0.4
    """Normalisation of HIL_ACTUATOR_CONTROLS.controls[0] (rad per unit)."""

    @property
    def sensor_set(self) -> str:
        if self.kind == "waypoint" and self.estimator == "observer":
            return SENSOR_SET["waypoint_observer"]
        return SENSOR_SET[self.kind]

    @property
    def uses_observer(self) -> bool:
        return self.kind == "observer_smc" or (
            self.kind == "waypoint" and self.estimator == "observer"
        )


@dataclass
class ControlStep:
    """The controller's output and internals for one step (what the MCAP log records)."""

    step: int
    t_s: float
    nominal_rad: float
    switching_rad: float
    total_rad: float
    applied_rad: float
    """What the plant will apply: the command after wire quantisation and servo model."""
    sigma: float
    psi_ref_rad: float = NAN
    psi_ref_rate_radps: float = NAN
    estimate: tuple[float, float, float] | None = None
    psi_err_rad: float = NAN
    mode: str = "HEADING"
    wp_index: int = -1
    xte_m: float = NAN
    along_track_m: float = NAN
    wp_dist_m: float = NAN
    psi_track_rad: float = NAN
    done: bool = False
    events: list[str] = field(default_factory=list)


class Autopilot:
    """Controller state machine: design once from the nominal model, then ``step``."""

    def __init__(self, cfg: ControllerConfig, params: AriesParams = AriesParams()) -> None:
        self.cfg = cfg
        # The controller always designs on the nominal model, whatever the plant has.
        model_thesis = params.linear_model()
        self.model = model_thesis.to_si()
        self.smc_design = design_smc(model_thesis, cfg.smc)
        self.smc = HeadingSmc(self.smc_design)
        self.L = observer_gain(self.model, cfg.observer.poles)
        if cfg.kind not in ("waypoint", "smc", "observer_smc"):
            raise ValueError(f"unknown controller kind {cfg.kind!r}")
        self._start()

    def _start(self) -> None:
        """The state of a fresh run: no observer yet, guidance at the first leg."""
        cfg = self.cfg
        self.observer: LuenbergerObserver | None = None
        self.guidance: WaypointGuidance | None = None
        if cfg.kind == "waypoint":
            self.guidance = WaypointGuidance(
                list(cfg.waypoints), self.model.u0, float(self.model.A[1, 1]),
                float(self.model.B[1]), cfg.los, cfg.cte, cfg.switch,
            )
        self._prev_applied = 0.0

    def with_waypoints(self, waypoints: tuple[Waypoint, ...]) -> Autopilot:
        """A fresh autopilot flying ``waypoints`` on this one's design (not designed again:
        the design depends on the model and the gains only)."""
        ap = copy.copy(self)
        ap.cfg = replace(self.cfg, waypoints=tuple(waypoints))
        ap._start()
        return ap

    def _observer_for(self, psi: float) -> LuenbergerObserver:
        if self.observer is None:
            x0 = self.cfg.observer_initial or (0.0, 0.0, psi)
            self.observer = LuenbergerObserver(self.model, self.L, self.cfg.dt_s, x0)
        return self.observer

    def step(self, m: SensorPacket) -> ControlStep:
        """One control step for the measurements ``m`` (the wire's SensorPacket)."""
        cfg = self.cfg
        psi = m.yaw
        obs = self._observer_for(psi) if cfg.uses_observer else None
        estimate = obs.estimate if obs else None
        if cfg.kind == "waypoint":
            assert self.guidance is not None
            r = estimate[1] if estimate else m.yawspeed
            g = self.guidance.step(m.x, m.y, psi, r)
            parts = g.rudder
            out = ControlStep(
                step=m.step, t_s=m.t_s, nominal_rad=parts.nominal,
                switching_rad=parts.switching, total_rad=parts.total, applied_rad=0.0,
                sigma=parts.sigma, psi_ref_rad=g.psi_cmd_rad, mode=g.mode,
                wp_index=g.wp_index, xte_m=g.geom.xte_m, along_track_m=g.geom.along_to_go_m,
                wp_dist_m=g.geom.wp_dist_m, psi_track_rad=g.geom.psi_track_rad,
                done=g.mode == DONE, events=g.events,
            )
        else:
            psi_d, psi_d_dot = cfg.reference(m.t_s)
            if estimate:
                v, r, psi_used = estimate
            else:
                v, r, psi_used = m.sway_mps, m.yawspeed, psi
            split = self.smc(v, r, psi_used, psi_d, psi_d_dot)
            out = ControlStep(
                step=m.step, t_s=m.t_s, nominal_rad=split.nominal,
                switching_rad=split.switching, total_rad=split.total, applied_rad=0.0,
                sigma=split.sigma, psi_ref_rad=wrap_angle(psi_d), psi_ref_rate_radps=psi_d_dot,
            )
        sent = rudder_roundtrip(out.total_rad, cfg.rudder_norm_rad)
        applied = cfg.actuator.apply(sent, self._prev_applied, cfg.dt_s)
        self._prev_applied = applied
        out.applied_rad = applied
        if obs is not None:
            out.estimate = estimate
            out.psi_err_rad = obs.error(psi)
            obs.update(applied, psi)
        return out

    def design_summary(self) -> dict:
        """Gains as an engineer checks them (thesis units and SI), for manifests and reports."""
        d = self.smc_design
        L_thesis = self.L / np.array([0.3048, 1.0, 1.0])
        return {
            "K_thesis": d.K.tolist(),
            "S_thesis": d.S.tolist(),
            "StB_thesis": d.StB,
            "K_si": self.smc.design.K.tolist(),
            "S_si": self.smc.design.S.tolist(),
            "L_si": self.L.tolist(),
            "L_thesis": L_thesis.tolist(),
            "closed_loop_poles": sorted(float(p.real) for p in d.closed_loop_poles()),
            "observer_poles": list(self.cfg.observer.poles),
            "eta": d.gains.eta,
            "eps": d.gains.eps,
        }
