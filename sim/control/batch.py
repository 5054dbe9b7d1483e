"""Batch screening engine: many perturbed runs of one scenario stepped at once as arrays.

The same computation as the scalar in-process loop
(``auvlog.sim.processes.inprocess.run_in_process``), run by run, with every quantity an array over
the runs: the plant RK4 of eq. 2.40-2.42
(``auvlog.sim.vehicles.model``), the float32 wire rounding of the sensors and the rudder
(``auvlog.sim.wire``), the servo, and the thesis' three controllers: state-feedback SMC (eq. 3.17,
``auvlog.sim.control.smc``), observer-based SMC (eq. 3.24/3.28, ``auvlog.sim.control.observer``)
and LOS/CTE waypoint tracking (eq. 3.38-3.50, ``auvlog.sim.control.guidance``) with per-run masks
for its mode and waypoint index (the leg switch: ``auvlog.sim.control.batchlegs.BatchLegs``,
re-exported here for plugins); and any heading or waypoint plugin with a vectorised
``step_batch`` (``Controller.step_batch``: the plugin's own arithmetic on arrays). Gains
are never computed here: a batch
controller is built from the designed scalar controller object
(``BatchController.from_scalar``), so K, S, L and the guidance gains come from the same
design code.

What differs from the scalar loop is only the floating-point last bit of the numpy
transcendental functions (SIMD sin/cos/tanh/atan2 may round differently from ``math``);
``tests/test_batch.py`` holds the heading within 1e-9 rad of the scalar loop run by run.

Per run the plant may differ (coefficients, current, initial state); the controller,
its task, the step and the servo are shared. Runs that finish (a completed mission with
``stop_on_complete``) keep being stepped, masked out (``StepView.active``); the loop
ends when every run has finished or at ``steps``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from auvlog.sim.angles import wrap_angle
from auvlog.sim.control import HEADING_TASK, WAYPOINT_TASK, Controller, Task
from auvlog.sim.control.batchlegs import BatchLegs, LegsGeometry
from auvlog.sim.control.guidance import WaypointGuidance
from auvlog.sim.control.observer import LuenbergerObserver
from auvlog.sim.control.thesis import ObserverSmc, StateFeedbackSmc, WaypointTracker
from auvlog.sim.vehicles.model import Actuator, PlantState
from auvlog.sim.vehicles.params import LinearModel
from auvlog.sim.wire import SENSOR_SETS

__all__ = ["BatchController", "BatchLegs", "BatchPlant", "BatchResult", "LegsGeometry",
           "StepView", "f32", "run_batch", "unsupported", "wrap"]

#: Guidance modes as array codes (``auvlog.sim.control.guidance`` names: LOS, CTE, DONE).
LOS, CTE, DONE = 0, 1, 2

_TWO_PI = 2.0 * math.pi


def wrap(a: np.ndarray) -> np.ndarray:
    """``auvlog.sim.angles.wrap_angle`` element by element (the same fmod arithmetic; fmod is
    the identity below one turn, so only the angles beyond it pay for it)."""
    w = a + math.pi
    big = np.abs(w) >= _TWO_PI
    if big.any():
        w[big] = np.fmod(w[big], _TWO_PI)
    w[w <= 0.0] += _TWO_PI
    return w - math.pi


def f32(a: np.ndarray) -> np.ndarray:
    """``auvlog.sim.wire.f32`` element by element: round to float32 (a MAVLink float field;
    beyond its range +/-inf; ``run_batch`` silences numpy's overflow warning)."""
    return a.astype(np.float32).astype(np.float64)


# ---------------------------------------------------------------- the plant


@dataclass(frozen=True)
class BatchPlant:
    """The per-run plants: SI coefficients of ``auvlog.sim.vehicles.model.Plant`` as arrays (N,)."""

    coef: tuple[np.ndarray, ...]
    """a00, a01, a10, a11, b0, b1, u0."""
    current_ne_mps: tuple[np.ndarray, np.ndarray]
    initial: tuple[np.ndarray, ...]
    """v, r, psi, x, y, rudder (SI)."""

    @classmethod
    def from_models(cls, models: Sequence[LinearModel],
                    currents: Sequence[tuple[float, float]],
                    initials: Sequence[PlantState]) -> BatchPlant:
        """One SI model, current and initial state per run."""
        coef = tuple(np.array([float(c) for c in col]) for col in zip(
            *((m.A[0, 0], m.A[0, 1], m.A[1, 0], m.A[1, 1], m.B[0], m.B[1], m.u0)
              for m in models), strict=True))
        cur = tuple(np.array(c, float) for c in zip(*currents, strict=True))
        ini = tuple(np.array([getattr(s, k) for s in initials], float)
                    for k in ("v", "r", "psi", "x", "y", "rudder"))
        return cls(coef, cur, ini)  # type: ignore[arg-type]

    @property
    def n(self) -> int:
        return len(self.coef[0])

    @cached_property
    def still(self) -> bool:
        """No run has a current."""
        return not (self.current_ne_mps[0].any() or self.current_ne_mps[1].any())

    def derivative(self, v, r, psi, delta, kinematics: bool = True):
        """eq. 2.40-2.42 and 2.29-2.30, the operations of ``Plant.derivative``; without
        ``kinematics`` x_dot and y_dot are None (they never feed back into v, r, psi)."""
        a00, a01, a10, a11, b0, b1, u0 = self.coef
        dv, dr = a00 * v + a01 * r + b0 * delta, a10 * v + a11 * r + b1 * delta
        if not kinematics:
            return dv, dr, r, None, None
        c, s = np.cos(psi), np.sin(psi)
        if self.still:  # + 0.0 changes nothing (a -0.0 only, which the sums absorb)
            return dv, dr, r, u0 * c - v * s, u0 * s + v * c
        return (dv, dr, r, u0 * c - v * s + self.current_ne_mps[0],
                u0 * s + v * c + self.current_ne_mps[1])

    def step(self, st: tuple[np.ndarray, ...], d: np.ndarray, h: float,
             kinematics: bool = True) -> tuple[np.ndarray, ...]:
        """RK4 over ``h`` with the applied rudder ``d`` held (``Plant.step`` after its
        actuator: ``d`` is already the servo's output). Without ``kinematics`` x and y
        stay where they are: a heading run that neither measures nor judges them skips
        all 8 sines and cosines of the step."""
        v, r, psi, x, y, _ = st
        h2 = 0.5 * h

        def f(v, r, psi):
            return self.derivative(v, r, psi, d, kinematics)

        k1 = f(v, r, psi)
        k2 = f(v + h2 * k1[0], r + h2 * k1[1], psi + h2 * k1[2])
        k3 = f(v + h2 * k2[0], r + h2 * k2[1], psi + h2 * k2[2])
        k4 = f(v + h * k3[0], r + h * k3[1], psi + h * k3[2])
        w = h / 6.0
        n = 5 if kinematics else 3
        new = [s + w * (a + 2 * b + 2 * c + e) for s, a, b, c, e in zip(
            (v, r, psi, x, y)[:n], k1[:n], k2[:n], k3[:n], k4[:n], strict=True)]
        return (*new, *((x, y)[n - 3:]), d)

    def measure(self, st: tuple[np.ndarray, ...], fields: tuple[str, ...]) -> dict:
        """``auvlog.sim.vehicles.sensors.Sensors.measure`` without noise: the float32 packet
           fields."""
        v, r, psi, x, y, _ = st
        out: dict[str, np.ndarray] = {}
        if "heading" in fields:
            out["yaw"] = f32(wrap(psi))
        if "yaw_rate" in fields:
            out["yawspeed"] = f32(r)
        if "position" in fields:
            out["x"], out["y"] = f32(x), f32(y)
        if "velocity" in fields:
            u0 = self.coef[6]
            c, sn = np.cos(psi), np.sin(psi)
            out["vx"] = f32(u0 * c - v * sn + self.current_ne_mps[0])
            out["vy"] = f32(u0 * sn + v * c + self.current_ne_mps[1])
        return out


# ---------------------------------------------------------------- the controllers


@dataclass
class Out:
    """One step of a batch controller (arrays (N,); ``auvlog.sim.control.Command`` fields)."""

    total: np.ndarray
    nominal: np.ndarray
    switching: np.ndarray
    psi_ref: np.ndarray | float
    done: np.ndarray | None = None
    wp_index: np.ndarray | None = None
    xte: np.ndarray | None = None
    estimate: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


class _Observer:
    """``auvlog.sim.control.thesis._ObserverFeed`` over the runs: Phi and Gamma of the designed
    scalar observer (ZOH of eq. 3.24), started on the first heading measured."""

    def __init__(self, feed) -> None:
        self.initial = feed.p.initial
        obs = LuenbergerObserver(feed.ctx.model, feed.L, feed.ctx.dt_s, (0.0, 0.0, 0.0))
        self.rows = obs._rows  # the scalar observer's own Phi | Gamma rows (floats)
        self.x: list[np.ndarray] | None = None
        self.y = np.zeros(0)

    def estimate(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.x is None:
            x0 = self.initial or (0.0, 0.0, None)
            self.x = [np.full_like(y, x0[0]), np.full_like(y, x0[1]),
                      y.copy() if x0[2] is None else np.full_like(y, x0[2])]
        self.y = y
        return self.x[0], self.x[1], self.x[2]

    def update(self, u: np.ndarray) -> None:
        """``LuenbergerObserver.update``: innovation the short way, psi_hat wrapped; the
        scalar's sums in its order, elementwise over the runs: bit for bit."""
        assert self.x is not None
        v, r, p = self.x
        y = p + wrap(self.y - p)
        (a0, a1, a2, a3, a4), (b0, b1, b2, b3, b4), (c0, c1, c2, c3, c4) = self.rows
        self.x = [a0 * v + a1 * r + a2 * p + a3 * u + a4 * y,
                  b0 * v + b1 * r + b2 * p + b3 * u + b4 * y,
                  wrap(c0 * v + c1 * r + c2 * p + c3 * u + c4 * y)]


class BatchController:
    """A thesis controller over the runs, built from its designed scalar object."""

    def __init__(self, scalar: Controller, task: Task, params: Any = None) -> None:
        """``params``: those ``scalar`` was designed with (default its ``params``, as the
        thesis' controllers keep them)."""
        params = scalar.params if params is None else params  # type: ignore[attr-defined]
        self.sensors = SENSOR_SETS[type(scalar).sensors(params)]
        scalar.reset(task)
        self.plugin: Controller | None = None
        feed = getattr(scalar, "feed", None)
        self.observer = _Observer(feed) if feed is not None else None
        self.mission = bool(task.waypoints)
        if type(scalar).step_batch is not None:  # a plugin's own vectorised step
            self.plugin, self.guidance, self.law = scalar, None, None
            self.reference = task.reference
        elif isinstance(scalar, WaypointTracker):
            assert scalar.guidance is not None
            self.guidance: _Guidance | None = _Guidance(scalar.guidance)
            self.law = None
        else:
            self.guidance = None
            d = scalar.law.design  # the scalar HeadingSmc's SI design (eq. 3.9/3.16)
            self.law = (tuple(float(k) for k in d.K), tuple(float(s) for s in d.S),
                        1.0 / d.StB, d.gains.eta**2, d.gains.eps)
            self.reference = scalar.reference

    @property
    def kinematics(self) -> bool:
        """The runs need x and y (``run_batch(kinematics=...)``): a mission, or a plugin
        that measures its position (the thesis' heading laws never read it)."""
        return self.mission or (self.plugin is not None and "position" in self.sensors)

    def step(self, m: dict[str, np.ndarray], t_s: float) -> Out:
        if self.plugin is not None:
            return self._plugin(m, t_s)
        est = self.observer.estimate(m["yaw"]) if self.observer is not None else None
        if self.guidance is not None:
            r = est[1] if est is not None else m["yawspeed"]
            out = self.guidance.step(m["x"], m["y"], m["yaw"], r)
        elif est is not None:
            out = self._smc(t_s, *est)
        else:
            yaw = m["yaw"]
            sway = -m["vx"] * np.sin(yaw) + m["vy"] * np.cos(yaw)  # SensorPacket.sway_mps
            out = self._smc(t_s, sway, m["yawspeed"], yaw)
        out.estimate = est
        return out

    def applied(self, rudder: np.ndarray) -> None:
        if self.observer is not None:
            self.observer.update(rudder)
        if self.plugin is not None and type(self.plugin).applied_batch is not None:
            self.plugin.applied_batch(rudder)

    def _plugin(self, m: dict[str, np.ndarray], t_s: float) -> Out:
        """A plugin's ``step_batch`` (``Controller.step_batch``): (rudder, psi_ref) of a
        heading controller, (rudder, psi_ref, wp_index, done) of a waypoint one; a
        reference it leaves unset is the task's, as the scalar loop's fallback."""
        assert self.plugin is not None and self.plugin.step_batch is not None
        got = self.plugin.step_batch(m, t_s)
        name = f"{type(self.plugin).__name__}.step_batch"
        want = 4 if self.mission else 2
        if not isinstance(got, tuple) or len(got) != want:
            raise ValueError(f"{name} returned {type(got).__name__} "
                             f"{len(got) if isinstance(got, tuple) else ''}, not a tuple of "
                             + ("(rudder_rad, psi_ref_rad, wp_index, done)" if self.mission
                                else "(rudder_rad, psi_ref_rad)"))
        n = len(next(iter(m.values())))
        total = _per_run(name, "rudder", got[0], n, float)
        psi_ref = got[1]
        if psi_ref is None and self.reference is not None:
            psi_ref = wrap_angle(self.reference(t_s)[0])
        nan = np.full_like(total, np.nan)
        out = Out(total, nan, nan, psi_ref if psi_ref is not None else math.nan)
        if self.mission:
            out.wp_index = _per_run(name, "wp_index", got[2], n, np.int64)
            out.done = _per_run(name, "done", got[3], n, bool)
        return out

    def _smc(self, t_s: float, v, r, psi) -> Out:
        """``HeadingSmc.__call__`` (eq. 3.17) on the reference of ``t_s``."""
        (k1, k2, k3), (s1, s2, s3), inv_stb, eta2, eps = self.law
        psi_d, psi_d_dot = self.reference(t_s)
        e_psi = wrap(psi - psi_d)
        sigma = s1 * v + s2 * (r - psi_d_dot) + s3 * e_psi
        nominal = -(k1 * v + k2 * r + k3 * e_psi)
        switching = inv_stb * (s3 * psi_d_dot - eta2 * np.tanh(sigma / eps))
        return Out(nominal + switching, nominal, switching, wrap_angle(psi_d))


def _per_run(name: str, what: str, value: Any, n: int, dtype: type) -> np.ndarray:
    """``value`` as a fresh array of ``n`` (one per run): a scalar or a wrong length would
    broadcast into a plausible campaign, so it is refused in one line."""
    a = np.array(value, dtype, copy=True)
    if a.shape != (n,):
        raise ValueError(f"{name} returned {what} of shape {a.shape} for {n} runs "
                         f"(want ({n},))")
    return a


def unsupported(cls: type[Controller]) -> str | None:
    """Why the batch engine cannot run this controller class (None: it can)."""
    if cls.step_batch is not None:
        if cls.task_kind not in (HEADING_TASK, WAYPOINT_TASK):
            return (f"controller {cls.__module__}.{cls.__name__} has step_batch, but a task "
                    f"kind {cls.task_kind!r} the batch engine does not know")
        return None
    if cls not in (StateFeedbackSmc, ObserverSmc, WaypointTracker):
        return (f"controller {cls.__module__}.{cls.__name__} is not one of the thesis' "
                "three (smc, observer_smc, waypoint) and has no step_batch")
    return None



class _Guidance:
    """``auvlog.sim.control.guidance.WaypointGuidance`` over the runs: index and mode per run
    (the leg switch: ``BatchLegs``)."""

    def __init__(self, g: WaypointGuidance) -> None:
        self.g = g
        self.legs = BatchLegs(g.waypoints)
        self.index: np.ndarray | None = None
        self.mode: np.ndarray | None = None

    def step(self, x, y, psi, r) -> Out:
        """``WaypointGuidance.step``: the mode switch on |psi - psi_trk| and the LOS
        (eq. 3.45-3.46) or CTE (eq. 3.50) rudder."""
        if self.index is None:
            self.index = np.full(len(x), self.g.index, dtype=np.int64)
            self.mode = np.full(len(x), LOS if self.g.mode == "LOS" else CTE, np.int64)
        idx, mode = self.index, self.mode
        assert mode is not None
        done = mode == DONE
        geom = self.legs.advance(idx, done, x, y)
        mode[done] = DONE
        xte, psi_los, psi_t = geom.xte_m, geom.psi_los_rad, geom.psi_track_rad
        err = np.abs(wrap(psi - psi_t))
        sw = self.g.switch
        to_los = (mode == CTE) & (err > sw.to_los_rad)
        to_cte = (mode == LOS) & (err < sw.to_cte_rad)
        if to_los.any() or to_cte.any():
            mode[to_los], mode[to_cte] = LOS, CTE
        cte = mode == CTE
        if cte.all():  # every run on its track: the CTE law only
            psi_cmd = psi_t
            nominal, switching = self._cte(r, psi, psi_t, xte)
        else:
            psi_cmd = np.where(mode == LOS, psi_los, psi_t)
            lg = self.g.los
            sigma = lg.a1 * r + lg.a2 * wrap(psi_cmd - psi)
            los_nom, los_sw = lg.a3 * r, -lg.a4 * lg.eta * np.tanh(sigma / lg.phi)
            cte_nom, cte_sw = self._cte(r, psi, psi_t, xte)
            nominal = np.where(cte, cte_nom, los_nom)
            switching = np.where(cte, cte_sw, los_sw)
        return Out(nominal + switching, nominal, switching, psi_cmd, mode == DONE,
                   idx.copy(), xte)

    def _cte(self, r, psi, psi_t, xte):
        """``auvlog.sim.control.guidance.cte_rudder`` (eq. 3.50): (nominal, switching)."""
        g, u0, gamma1, gamma2 = self.g.cte, self.g.u0, self.g.gamma1, self.g.gamma2
        e = wrap(psi - psi_t)
        c, s = np.cos(e), np.sin(e)
        c = np.copysign(np.maximum(np.abs(c), g.cos_guard), c)
        eps_dot = u0 * s
        eps_ddot = u0 * r * c
        sigma = eps_ddot + g.lambda1 * eps_dot + g.lambda2 * xte
        k = 1.0 / (u0 * gamma2 * c)
        nominal = k * (-u0 * gamma1 * r * c + u0 * r * r * s - g.lambda1 * u0 * r * c
                       - g.lambda2 * u0 * s)
        return nominal, -k * g.eta * np.tanh(sigma / g.phi)


# ---------------------------------------------------------------- the loop


@dataclass
class StepView:
    """What one step of the batch shows its observer (``run_batch(on_step=...)``): the
    state at ``t_s`` before the step's rudder, and the controller's output."""

    k: int
    t_s: float
    active: np.ndarray
    """Runs still running (a finished mission is masked out after its last step)."""
    state: tuple[np.ndarray, ...]
    """v, r, psi (unwrapped), x, y, rudder held over the last step."""
    out: Out
    applied: np.ndarray


@dataclass
class BatchResult:
    steps: np.ndarray
    """Steps each run took (``len`` of its scalar frame)."""
    completed: np.ndarray
    """The waypoint mission finished (with ``stop_on_complete``)."""
    final: tuple[np.ndarray, ...]
    """State after the loop's last step. A run that finished earlier was stepped on
    past its end (masked out), so its scalar final state is not this."""


def run_batch(plant: BatchPlant, ctl: BatchController, actuator: Actuator, dt_ms: int,
              steps: int, rudder_norm_rad: float, stop_on_complete: bool,
              on_step: Callable[[StepView], None] | None = None,
              kinematics: bool = True) -> BatchResult:
    """``auvlog.sim.processes.inprocess.run_in_process`` for every run at once (see the module).
    ``kinematics=False`` leaves x, y at their initial values (``BatchPlant.step``)."""
    with np.errstate(over="ignore"):  # float32 overflow is +/-inf, as ``auvlog.sim.wire.f32``
        return _loop(plant, ctl, actuator, dt_ms, steps, rudder_norm_rad,
                     stop_on_complete, on_step, kinematics)


def _loop(plant: BatchPlant, ctl: BatchController, actuator: Actuator, dt_ms: int,
          steps: int, rudder_norm_rad: float, stop_on_complete: bool,
          on_step: Callable[[StepView], None] | None, kinematics: bool) -> BatchResult:
    st = plant.initial
    dt_s = dt_ms / 1000.0
    n = plant.n
    active = np.ones(n, bool)
    taken = np.full(n, steps, np.int64)
    completed = np.zeros(n, bool)
    prev = np.zeros(n)
    lim, rate = actuator.limit_rad, actuator.rate_radps
    for k in range(steps):
        t_s = (k * dt_ms) / 1000.0
        out = ctl.step(plant.measure(st, ctl.sensors), t_s)
        bad = ~np.isfinite(out.total)
        if bad.any():  # Autopilot.step: a non-finite command centres the rudder
            out.total = np.where(bad, 0.0, out.total)
        # DesignContext.applied: the wire's float32, then the servo (Actuator.apply)
        d = f32(out.total / rudder_norm_rad) * rudder_norm_rad
        if lim is not None:
            d = np.minimum(np.maximum(d, -lim), lim)
        if rate is not None:
            step = rate * dt_s
            d = np.minimum(np.maximum(d, prev - step), prev + step)
        prev = d
        ctl.applied(d)
        if on_step is not None:
            on_step(StepView(k, t_s, active, st, out, d))
        st = plant.step(st, d, dt_s, kinematics)
        if stop_on_complete and out.done is not None:
            ending = active & out.done
            if ending.any():
                taken[ending] = k + 1
                completed |= ending
                active = active & ~out.done
                if not active.any():
                    break
    return BatchResult(taken, completed, st)
