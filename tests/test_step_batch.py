"""A plugin's vectorised step (``Controller.step_batch``, issue 31 item 6) on the batch
engine against its scalar ``step`` in the in-process loop, run by run: the example PID and
LQR heading autopilots over +/-20 % draws (seed 20), heading within 1e-9 rad at every step
and the batch metrics equal to the per-run metric functions; a plugin without it falls
back to the scalar loop, saying why."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from auvlog.campaign import generate, parse_spec
from auvlog.campaign.batch import case_fallback, run_group
from auvlog.campaign.worker import frame_inputs
from auvlog.replay.metrics import compute_inputs
from auvlog.scenario import load_scenario
from auvlog.sim.angles import wrap_angles
from auvlog.sim.control.batch import wrap
from auvlog.sim.processes.inprocess import run_in_process

ROOT = Path(__file__).resolve().parent.parent
SPEC = """
name = "step-batch"
runs = 4
seed = 20
[[case]]
name = "plugin"
scenario = "{scenario}"
overrides = {{ duration_s = 30.0 }}
limits = ["heading_settle_s<30", "heading_overshoot_deg<20"]
[vary.perturb]
percent = 20
"""


def _tasks(scenario: Path):
    spec = parse_spec(SPEC.format(scenario=scenario), "step-batch.toml")
    tasks = list(generate(spec, mode="batch"))
    return spec, tasks, [load_scenario(t.scenario, t.overrides) for t in tasks]


@pytest.mark.parametrize("example", ["pid-step.toml", "lqr-step.toml"])
def test_step_batch_equals_the_scalar_step_run_by_run(example):
    spec, _, recs = _tasks(ROOT / "examples" / example)
    assert case_fallback(spec.cases[0], recs[0]) is None  # the batch engine takes it
    models = {tuple(r.plant.plant_linear().si().A.ravel()) for r in recs}
    assert len(models) == len(recs)  # four different plants
    psi: list[np.ndarray] = []
    vals = run_group(recs, lambda v: psi.append(wrap(v.state[2])))
    hist = np.array(psi)
    for j, rec in enumerate(recs):
        ref = run_in_process(rec)
        f = ref.frame
        diff = np.abs(wrap_angles(hist[: len(f), j] - f["psi_rad"].to_numpy()))
        assert diff.max() <= 1e-9, (j, diff.max())
        assert abs(f["psi_rad"].iloc[-1]) > math.radians(20)  # it turned: a real check
        m = compute_inputs(frame_inputs(ref)).values
        for k, v in vals.items():
            a, b = float(v[j]), m[k]
            assert (math.isnan(a) and math.isnan(b)) or abs(a - b) <= 1e-9 * max(1, abs(b)), k


MISSIONS = """
name = "ilos-batch"
runs = 2
seed = 20
[[case]]
name = "ilos"
scenario = "{scenario}"
controller = "{ilos}"
overrides = {{ dt_s = {dt}, duration_s = {duration} }}
limits = ["wp_all_reached>0.5", "mission_complete>0.5", "orbit_legs<0.5"]
[vary.perturb]
percent = 20
"""


#: The thesis' missions at the thesis suite's step: fig 4-13 to its end (mission complete,
#: the run stopped), the rectangles' first 300 s (two corners, with fillet arcs or
#: sharp: a CI budget; bench/bench_compare.py checks whole missions table by table).
THESIS_MISSIONS = [("fig4-13-waypoints-offset", 0.01, 200.0),
                   ("fig4-17-waypoints-rectangle", 0.02, 300.0),
                   ("fig4-18-waypoints-rectangle-corners", 0.02, 300.0)]


@pytest.mark.parametrize("mission,dt,duration", THESIS_MISSIONS)
def test_the_ilos_step_batch_equals_its_step_on_the_thesis_missions(mission, dt, duration,
                                                                    monkeypatch):
    """The example waypoint plugin on the batch engine against its scalar ``step``, run by
    run over +/-20 % draws: the heading within 1e-9 rad and the target waypoint equal at
    every step, the same step of completion, and the batch metrics equal to the per-run
    ones."""
    from auvlog.plugins import ALLOW_PATH_ENV

    monkeypatch.setenv(ALLOW_PATH_ENV, "1")  # the example beside no built-in scenario
    spec = parse_spec(MISSIONS.format(scenario=mission, dt=dt, duration=duration,
                                      ilos=ROOT / "examples" / "ilos.py:IlosTracker"),
                      "ilos-batch.toml")
    recs = [load_scenario(t.scenario, t.overrides) for t in generate(spec, mode="batch")]
    assert case_fallback(spec.cases[0], recs[0]) is None  # the batch engine takes it
    psi: list[np.ndarray] = []
    wpi: list[np.ndarray] = []

    def watch(v):
        psi.append(wrap(v.state[2]))
        wpi.append(v.out.wp_index)

    vals = run_group(recs, watch)
    hist, idx = np.array(psi), np.array(wpi)
    for j, rec in enumerate(recs):
        ref = run_in_process(rec)
        f = ref.frame
        last = len(rec.task.waypoints) - 1
        if mission.startswith("fig4-13"):
            assert ref.completed and f["wp_index"].iloc[-1] == last
            assert len(f) < rec.steps and vals["mission_complete"][j] == 1.0
        else:
            assert 3 <= f["wp_index"].iloc[-1] < last  # corners passed, mission not over
        diff = np.abs(wrap_angles(hist[: len(f), j] - f["psi_rad"].to_numpy()))
        assert diff.max() <= 1e-9, (j, diff.max())
        assert (idx[: len(f), j] == f["wp_index"].to_numpy()).all(), j
        m = compute_inputs(frame_inputs(ref)).values
        for k, v in vals.items():
            a, b = float(v[j]), m[k]
            assert (math.isnan(a) and math.isnan(b)) or abs(a - b) <= 1e-9 * max(1, abs(b)), k


def test_a_plugin_without_step_batch_runs_on_the_scalar_loop():
    from auvlog.sim.control.batch import unsupported
    from tests.plugins.heading_plugins import PdPlugin
    from tests.plugins.waypoint_plugin import Los

    why = unsupported(PdPlugin)
    assert why is not None and "has no step_batch" in why
    assert "has no step_batch" in unsupported(Los)  # a waypoint plugin alike
def test_a_step_batch_of_the_wrong_shape_is_refused_not_broadcast(monkeypatch):
    """One rudder for every run (or a wrong count) would broadcast into a plausible
    campaign: refused in one line naming the plugin."""
    _, _, recs = _tasks(ROOT / "examples" / "pid-step.toml")
    from auvlog.plugins import controller_of

    cls, _ = controller_of(recs[0])
    monkeypatch.setattr(cls, "step_batch", lambda self, m, t_s: (0.1, 0.0))
    with pytest.raises(ValueError, match=r"PidHeading.step_batch returned rudder of shape "
                                         r"\(\) for 4 runs"):
        run_group(recs)


def test_a_campaign_whose_step_batch_fails_runs_it_on_the_scalar_loop_saying_why(tmp_path,
                                                                                 monkeypatch):
    from auvlog.campaign import run_campaign
    from auvlog.plugins import controller_of

    spec, _, recs = _tasks(ROOT / "examples" / "pid-step.toml")
    cls, _ = controller_of(recs[0])
    monkeypatch.setattr(cls, "step_batch", lambda self, m, t_s: (0.1, 0.0))
    t = run_campaign(spec, tmp_path / "c", workers=1, batch=True, progress=False,
                     sil_rerun=False).table
    assert len(t) == 4 and (t["status"] == "ok").all() and (t["mode"] == "in-process").all()
    assert t["warnings"].str.contains("batch engine refused").all()
    assert t["heading_settle_s"].notna().all()  # the scalar loop's metrics


def test_a_case_of_another_controller_than_its_scenarios_runs_on_the_batch_engine():
    """``auvlog compare`` flies each controller on every suite scenario of its task: the
    SMC on the observer scenario (whose [controller] has observer_design, unknown to the
    SMC) must load in the batch worker as ``load_scenario`` loads it (the controller table
    replaced, not merged into), not fall back silently to the scalar loop."""
    from auvlog.campaign.batch import execute_batch

    spec = parse_spec("""
name = "other-controller"
runs = 2
seed = 20
[[case]]
name = "smc"
scenario = "fig4-12-observer-estimation-error"
controller = "smc"
overrides = { duration_s = 5.0 }
limits = ["heading_overshoot_deg<20"]
[vary.perturb]
percent = 20
""", "other.toml")
    tasks = list(generate(spec, mode="batch"))
    rows = execute_batch(tasks)
    assert [r["mode"] for r in rows] == ["batch", "batch"], [r.get("warnings") for r in rows]
    for task, row in zip(tasks, rows, strict=True):
        ref = compute_inputs(frame_inputs(run_in_process(load_scenario(
            task.scenario, task.overrides)))).values
        assert abs(row["heading_overshoot_deg"] - ref["heading_overshoot_deg"]) <= 1e-9
