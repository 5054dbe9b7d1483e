"""Plant stepping shared by the plant process and the in-process closed loop.

``Vehicle`` is the plant side of one step (measure, then integrate with the received
rudder); ``run_in_process`` closes the loop with an ``Autopilot`` in the same process,
passing the float32 wire quantisation at the same boundary as the SIL link, so its
trajectory equals the lockstep SIL run's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

from sim.angles import wrap_angle
from sim.autopilot import Autopilot, ControlStep
from sim.model import Plant, PlantState
from sim.scenario import Scenario
from sim.sensors import Sensors
from sim.wire import SensorPacket, mission_roundtrip, rudder_from_wire, rudder_to_wire

if TYPE_CHECKING:
    import pandas as pd


class Vehicle:
    """The plant of a scenario with its sensors and step counter (explicit state)."""

    def __init__(self, sc: Scenario) -> None:
        self.sc = sc
        model = sc.params.linear_model().to_si()
        self.plant = Plant(model, sc.actuator, *sc.current_ne_mps)
        self.sensors = Sensors(sc.controller.sensor_set, sc.noise, model.u0, sc.current_ne_mps)
        self.state: PlantState = sc.initial
        self.step = 0
        self.dt_ms = round(sc.dt_s * 1000)
        self.rudder_cmd = 0.0
        """Last commanded rudder (rad) as received."""

    @property
    def t_ms(self) -> int:
        return self.step * self.dt_ms

    @property
    def finished(self) -> bool:
        return self.step >= self.sc.steps

    def measure(self) -> SensorPacket:
        return self.sensors.measure(self.state, self.step, self.t_ms)

    def advance(self, control: float) -> None:
        """Integrate one step holding the rudder decoded from controls[0] = ``control``."""
        self.rudder_cmd = rudder_from_wire(control, self.sc.controller.rudder_norm_rad)
        self.state = self.plant.step(self.state, self.rudder_cmd, self.sc.dt_s)
        self.step += 1


@dataclass
class Result:
    """An in-process run: one row per step (state at t before the step's rudder)."""

    scenario: Scenario
    frame: pd.DataFrame
    completed: bool
    """The waypoint mission finished (always False for heading scenarios)."""
    design: dict


def step_row(t_s: float, s: PlantState, c: ControlStep) -> dict:
    """One row of the in-process log; the same names as the MCAP channels' fields."""
    est = c.estimate or (math.nan, math.nan, math.nan)
    return {
        "t_s": t_s, "v_mps": s.v, "r_radps": s.r, "psi_rad": wrap_angle(s.psi), "x_m": s.x,
        "y_m": s.y, "rudder_prev_rad": s.rudder, "nominal_rad": c.nominal_rad,
        "switching_rad": c.switching_rad, "total_rad": c.total_rad,
        "applied_rad": c.applied_rad, "sigma": c.sigma, "psi_ref_rad": c.psi_ref_rad,
        "mode": c.mode, "wp_index": c.wp_index, "xte_m": c.xte_m,
        "along_track_m": c.along_track_m, "wp_dist_m": c.wp_dist_m, "v_hat_mps": est[0],
        "r_hat_radps": est[1], "psi_hat_rad": est[2], "psi_err_rad": c.psi_err_rad,
    }


def run_in_process(sc: Scenario) -> Result:
    """Plant and controller in one process, lockstep, quantised like the wire."""
    veh = Vehicle(sc)
    cfg = sc.controller
    if cfg.kind == "waypoint":
        # the mission crosses the wire too (MISSION_ITEM_INT), with its rounding
        cfg = replace(cfg, waypoints=mission_roundtrip(cfg.waypoints))
    ap = Autopilot(cfg)
    rows: list[dict] = []
    completed = False
    norm = sc.controller.rudder_norm_rad
    while not veh.finished:
        m = veh.measure()
        c = ap.step(m)
        rows.append(step_row(veh.t_ms / 1000.0, veh.state, c))
        veh.advance(rudder_to_wire(c.total_rad, norm))
        if c.done and sc.stop_on_complete:
            completed = True
            break
    import pandas as pd  # here: the plant process imports this module, and needs no pandas

    frame = pd.DataFrame(rows).set_index("t_s")
    # The state after the last step, so the final position is in the table too.
    last = veh.state
    frame.attrs["final_state"] = last
    return Result(sc, frame, completed, ap.design_summary())
