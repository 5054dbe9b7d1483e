"""Plant stepping shared by the plant process and the in-process closed loop.

``PlantRunner`` is the plant side of one step (measure, then integrate with the received
rudder) for any vehicle (``auvlog.sim.vehicles.Vehicle``, as the run record names it);
``run_in_process`` closes the loop with the run's controller (through the
controller interface, ``auvlog.sim.control``) in the same process, passing the float32 wire
quantisation at the same boundary as the SIL link, so its trajectory equals the lockstep
SIL run's. Both read the run record only.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from auvlog.health import Health
from auvlog.plugins import controller_of, launched, resolve_vehicle
from auvlog.record import RunRecord
from auvlog.sim.angles import wrap_angle
from auvlog.sim.control import Autopilot, ControlStep, Task, make_autopilot
from auvlog.sim.control.guidance import HEADING as HEADING_MODE
from auvlog.sim.vehicles import Vehicle
from auvlog.sim.vehicles.model import PlantState
from auvlog.sim.vehicles.sensors import Sensors
from auvlog.sim.wire import SensorPacket, mission_roundtrip, rudder_from_wire, rudder_to_wire
from auvlog.steptiming import StepTiming

if TYPE_CHECKING:
    import pandas as pd


def vehicle_for(rec: RunRecord) -> Vehicle:
    """The run's vehicle: its type (a built-in or a plugin) with the record's parameters,
    servo and current."""
    p = rec.plant
    cls = resolve_vehicle(p.vehicle)
    return cls(cls.params_from_data(p.params), rec.actuator, p.current_ne_mps)


class PlantRunner:
    """The plant of a scenario with its sensors and step counter (explicit state)."""

    def __init__(self, rec: RunRecord) -> None:
        self.rec = rec
        p = rec.plant
        self.plant = vehicle_for(rec)
        self.state = self.plant.initial(p.initial)
        self.sensors = Sensors(rec.controller.sensors, p.noise, self.plant.surge_mps(self.state),
                               p.current_ne_mps)
        self.step = 0
        self.steps = rec.steps
        """The run's steps (``rec.steps``, a property computed on each call)."""
        self.dt_ms = rec.dt_ms
        self._norm, self._dt_s = rec.rudder_norm_rad, rec.dt_s  # read once, not per step
        self.rudder_cmd = 0.0
        """Last commanded rudder (rad) as received."""

    @property
    def t_ms(self) -> int:
        return self.step * self.dt_ms

    @property
    def finished(self) -> bool:
        return self.step >= self.steps

    def measure(self) -> SensorPacket:
        s = self.state
        return self.sensors.measure(s, self.step, self.step * self.dt_ms,
                                    self.plant.surge_mps(s))

    def advance(self, control: float) -> None:
        """Integrate one step holding the rudder decoded from controls[0] = ``control``."""
        self.rudder_cmd = rudder_from_wire(control, self._norm)
        self.state = self.plant.step(self.state, self.rudder_cmd, self._dt_s)
        self.step += 1


@dataclass
class Result:
    """An in-process run: one row per step (state at t before the step's rudder)."""

    record: RunRecord
    frame: pd.DataFrame
    completed: bool
    """The waypoint mission finished (always False for heading scenarios)."""
    design: dict
    health: Health = field(default_factory=Health)
    """Valid / invalid commands and fail-safe steps (``auvlog.health``)."""
    timing: dict = field(default_factory=dict)
    """The controller's step wall times (``auvlog.steptiming.StepTiming.summary``)."""


class ControllerRaisedError(RuntimeError):
    """The controller's ``step`` raised during an in-process run (one line: which
    controller, what it raised, when)."""


#: The in-process log's columns before the controller's internal values, in the order of
#: :func:`row_values`; the same names as the MCAP channels' fields (``u_mps``: the surge
#: speed, ``/plant/state`` ``u0_mps``).
ROW_COLUMNS = (
    "t_s", "v_mps", "r_radps", "psi_rad", "x_m", "y_m", "rudder_prev_rad", "nominal_rad",
    "switching_rad", "total_rad", "applied_rad", "sigma", "psi_ref_rad", "mode", "wp_index",
    "xte_m", "along_track_m", "wp_dist_m", "v_hat_mps", "r_hat_radps", "psi_hat_rad",
    "psi_err_rad", "u_mps")
_NO_ESTIMATE = (math.nan, math.nan, math.nan)


def row_values(t_s: float, s: PlantState, c: ControlStep, u_mps: float = math.nan) -> tuple:
    """One row of the in-process log as a tuple in the order of :data:`ROW_COLUMNS` (the
    loop keeps these and makes the columns once, at the end)."""
    cmd = c.command
    est = cmd.estimate or _NO_ESTIMATE
    g = cmd.guidance
    if g is None:
        mode, wp, xte, along, dist = HEADING_MODE, -1, math.nan, math.nan, math.nan
    else:
        mode, wp, xte, along, dist = g.mode, g.wp_index, g.xte_m, g.along_track_m, g.wp_dist_m
    return (t_s, s.v, s.r, wrap_angle(s.psi), s.x, s.y, s.rudder, cmd.nominal_rad,
            cmd.switching_rad, cmd.rudder_rad, c.applied_rad, cmd.sigma, cmd.psi_ref_rad, mode,
            wp, xte, along, dist, est[0], est[1], est[2], cmd.psi_err_rad, u_mps)


def step_row(t_s: float, s: PlantState, c: ControlStep, u_mps: float = math.nan) -> dict:
    """One row of the in-process log as a dict (:data:`ROW_COLUMNS`, then the controller's
    own values as /controller/internals, prefixed :data:`INTERNAL_COLUMN`)."""
    row = dict(zip(ROW_COLUMNS, row_values(t_s, s, c, u_mps), strict=True))
    for k, v in c.command.internals.items():
        row[INTERNAL_COLUMN + k] = v
    return row


def step_frame(rows: list[tuple], internals: list[dict[str, float]]) -> pd.DataFrame:
    """The in-process table (indexed by ``t_s``) from the loop's :func:`row_values` and each
    step's ``Command.internals``: the frame ``pd.DataFrame([step_row(...), ...])`` makes
    (``tests/test_inprocess_fast.py``), built from the tuples at once: a table of dicts
    costs pandas several us a row. An internal value a step does not give is NaN there, as
    in that frame; its columns follow :data:`ROW_COLUMNS` in the order the keys first
    appear."""
    import pandas as pd  # here: the plant process imports this module, and needs no pandas

    frame = pd.DataFrame(rows, columns=list(ROW_COLUMNS))  # per column: pandas' inference
    keys: dict[str, None] = {}
    for d in internals:
        if d:
            keys.update(dict.fromkeys(d))
    for k in keys:
        frame[INTERNAL_COLUMN + k] = [d.get(k, math.nan) for d in internals]
    return frame.set_index("t_s")


#: Prefix of the in-process columns of a controller's internal values.
INTERNAL_COLUMN = "internal."


def wire_task(task: Task) -> Task:
    """The task as the controller process receives it: the mission crosses the wire too
    (MISSION_ITEM_INT), with its rounding."""
    if not task.waypoints:
        return task
    return Task(task.reference, mission_roundtrip(task.waypoints))


def autopilot_for(rec: RunRecord) -> Autopilot:
    """The run's controller, designed on the nominal model (not yet given its task)."""
    cls, params = controller_of(rec)
    return make_autopilot(cls, params, rec.design_context())


def run_in_process(rec: RunRecord) -> Result:
    """Plant and controller in one process, lockstep, quantised like the wire."""
    rec = launched(rec)
    veh = PlantRunner(rec)
    ap = autopilot_for(rec).reset(wire_task(rec.task))
    rows: list[tuple] = []
    internals: list[dict[str, float]] = []
    completed = False
    norm = rec.rudder_norm_rad
    from auvlog.mission.params import ParamScript

    script = ParamScript(rec.param_changes, rec.controller.params)
    timing = StepTiming()
    clock = time.perf_counter
    # bound once: this loop is the scalar campaigns' and plugins' engine (issue 31)
    measure, advance, step, add_time = veh.measure, veh.advance, ap.step, timing.add
    surge, keep, keep_internals = veh.plant.surge_mps, rows.append, internals.append
    stop_on_complete = rec.stop_on_complete
    while not veh.finished:
        m = measure()
        for _, params in script.due(m.t_s) if script.pending else ():
            ap.set_params(params)  # a scripted change: before this step, as in the SIL
        t0 = clock()
        try:
            c = step(m)
        except Exception as exc:
            raise ControllerRaisedError(f"controller {rec.controller.type} raised "
                                        f"{type(exc).__name__}: {exc} at t = {m.t_s:.2f} s; "
                                        "stopped") from None
        add_time(clock() - t0)
        state, cmd = veh.state, c.command
        keep(row_values(veh.t_ms / 1000.0, state, c, surge(state)))
        keep_internals(cmd.internals)
        advance(rudder_to_wire(cmd.rudder_rad, norm))
        if cmd.done and stop_on_complete:
            completed = True
            break
    frame = step_frame(rows, internals)
    # The state after the last step, so the final position is in the table too.
    frame.attrs["final_state"] = veh.state
    frame.attrs["final_u_mps"] = veh.plant.surge_mps(veh.state)
    try:
        summary = ap.controller.design_summary()
    except Exception as exc:  # checked at load already; a plugin may still change its mind
        summary = {"error": f"design_summary raised {type(exc).__name__}: {exc}"}
    h = Health(steps=len(rows), valid_commands=ap.valid, invalid_commands=ap.invalid,
               failsafe_steps=ap.invalid, dt_s=rec.dt_s)
    return Result(rec, frame, completed, summary, h, timing.summary(rec.dt_s))
