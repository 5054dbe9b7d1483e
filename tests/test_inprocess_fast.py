"""The in-process loop's fast paths equal their reference forms (issue 31 item 3).

Tolerances, chosen before the fast paths were written: EXACT (==, bit for bit) wherever
the fast path does the same floating-point operations in the same order as the reference
(the table by columns, the plant's inlined RK4, the sensors, the servo); the SIL must
stay bit-equal to the in-process loop and earlier runs should stay the same trajectories,
so nothing looser is needed there.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from auvlog.scenario import load_scenario
from auvlog.sim.control import Command, ControlStep, GuidanceStatus
from auvlog.sim.processes.inprocess import step_frame, step_row
from auvlog.sim.vehicles.model import PlantState


def _random_steps(n: int, seed: int) -> list[tuple[float, PlantState, ControlStep, float]]:
    """Rows of every kind: heading (no guidance, no estimate), guidance and estimate, and
    internal values that come, go and change type between steps."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        v = rng.normal(size=12)
        s = PlantState(*v[:6])
        g = GuidanceStatus("LOS" if i % 3 else "CTE", int(i % 4), *v[6:10]) if i % 2 else None
        internals = {"a": float(v[10])} if i % 5 else {"b": int(i), "a": float(v[11])}
        cmd = Command(rudder_rad=float(v[0]), nominal_rad=float(v[1]), sigma=float(v[2]),
                      psi_ref_rad=float(v[3]), guidance=g, internals=internals,
                      estimate=(float(v[4]), float(v[5]), float(v[6])) if i % 3 else None,
                      psi_err_rad=float(v[7]) if i % 3 else math.nan)
        out.append((0.01 * i, s, ControlStep(i, 0.01 * i, cmd, float(v[8])), float(v[9])))
    return out


@pytest.mark.parametrize("seed", [0, 1])
def test_the_table_by_columns_is_the_table_of_row_dicts(seed):
    """EXACT: the same values, columns, order and dtypes as the frame of row dicts the loop
    built before (pandas' inference from lists and from dicts agrees)."""
    from auvlog.sim.processes.inprocess import row_values

    steps = _random_steps(40, seed)
    reference = pd.DataFrame([step_row(*a) for a in steps]).set_index("t_s")
    fast = step_frame([row_values(*a) for a in steps], [a[2].command.internals for a in steps])
    pd.testing.assert_frame_equal(fast, reference, check_exact=True)
    assert list(fast.columns)[-2:] == ["internal.b", "internal.a"]  # as they first appear


def test_a_run_in_process_has_the_columns_of_its_rows():
    """A real run: the waypoint controller's internal values are columns, every step."""
    from auvlog.sim.processes.inprocess import run_in_process

    r = run_in_process(load_scenario("fig4-17-waypoints-rectangle", {"duration_s": 2.0}))
    f = r.frame
    assert len(f) == 200 and f.index[1] == 0.01
    assert f["internal.los_rudder_rad"].notna().all() and f["mode"].iloc[0] in ("LOS", "CTE")
    assert f["wp_index"].dtype == np.int64 and f["x_m"].dtype == np.float64
