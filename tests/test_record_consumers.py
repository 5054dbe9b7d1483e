"""Every consumer of a run reads the same run record: the processes, metrics, replay,
the report and inspect. Real SIL pairs (plant and controller processes over UDP)."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import tomllib
from pathlib import Path

import pytest
import tomli_w

import auvlog.replay.metrics as rm
from auvlog.mcaplog import read_file
from auvlog.record import read_record, write_record
from auvlog.scenario import builtin_scenarios
from auvlog.replay.rerun_export import replay
from auvlog.replay.runs import load_run
from tests.conftest import auvlog_cmd

pytestmark = pytest.mark.e2e


def _scenario(tmp_path: Path, actuator: dict) -> Path:
    """The saturated 25 deg step, 20 s, with the given [actuator] table."""
    data = tomllib.loads(builtin_scenarios()["fig4-01-constant-heading-saturated"].read_text())
    data["duration_s"] = 20.0
    data["actuator"] = actuator
    p = tmp_path / "step.toml"
    p.write_text(tomli_w.dumps(data))
    return p


@pytest.fixture(scope="module")
def unlimited_run(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("unlimited")
    out = tmp / "run"
    p = auvlog_cmd("sil", str(_scenario(tmp, {"rudder_limit_deg": False})), "--out", str(out),
                   "--quiet")
    assert p.returncode == 0, p.stderr
    return out


def test_rudder_limit_false_means_no_limit_everywhere(unlimited_run, tmp_path):
    """docs/scenarios.md: ``rudder_limit_deg = false`` is "no limit". Before the run record
    the plant flew unlimited while metrics reported a 0 deg limit and saturation 1.0, and
    replay drew a limit line at 0."""
    rec = read_record(unlimited_run)
    assert rec.actuator.limit_rad is None
    # the plant read it: the rudder went past the default 0.4 rad limit
    st = read_file(unlimited_run / "plant.mcap").topics["/plant/state"]
    assert st.rudder_rad.abs().max() > 0.5
    m = rm.compute(unlimited_run).values
    assert math.isnan(m["rudder_limit_deg"]) and m["rudder_sat_frac"] == 0.0
    res = replay([unlimited_run], rrd=tmp_path / "r.rrd")
    assert res.rrd is not None and res.rrd.stat().st_size > 0
    assert not [p for p in res.counts if "limit" in p]
    assert any(p.endswith("actual_deg") for p in res.counts)


def test_every_reader_takes_the_record_file(unlimited_run, tmp_path):
    """One rule: ``run.json`` is the record (the MCAP copies only stand in when it is
    missing). Change the file's rudder limit to 0.3 rad and every reader says 0.3."""
    run = tmp_path / "copy"
    shutil.copytree(unlimited_run, run)
    rec = read_record(run)
    write_record(run, dataclasses.replace(
        rec, actuator=dataclasses.replace(rec.actuator, limit_rad=0.3)))
    # metrics: the limit and a saturation share measured against 0.3 rad
    m = rm.compute(run).values
    assert m["rudder_limit_deg"] == pytest.approx(math.degrees(0.3))
    st = read_file(run / "plant.mcap").topics["/plant/state"]
    share = float((st.rudder_rad.abs() * 180 / math.pi >= math.degrees(0.3) - 0.05).mean())
    assert 0.0 < m["rudder_sat_frac"] == pytest.approx(share, abs=0.02)
    # replay: the limit lines at +/-0.3 rad
    assert load_run(run).rudder_limit_rad() == 0.3
    res = replay([run], rrd=tmp_path / "r.rrd")
    assert [p for p in res.counts if p.endswith("limit_pos_deg")]
    # inspect: the record's summary
    p = auvlog_cmd("inspect", str(run))
    assert p.returncode == 0 and "rudder limit 17.2 deg" in p.stdout
    # without run.json the MCAP copy is the record, and it says what the run used
    (run / "run.json").unlink()
    assert read_record(run) == rec and load_run(run).rudder_limit_rad() is None


def test_a_run_folder_of_an_older_auvlog_is_one_line(unlimited_run, tmp_path):
    run = tmp_path / "old"
    shutil.copytree(unlimited_run, run)
    data = read_record(run).to_data()
    data["schema_version"] = 0
    (run / "run.json").write_text(json.dumps(data))
    for cmd in (("metrics", str(run)), ("replay", str(run), "--rrd", str(tmp_path / "x.rrd")),
                ("inspect", str(run))):
        p = auvlog_cmd(*cmd)
        assert p.returncode == 2, (cmd, p.stderr)
        err = p.stderr.strip()
        assert "\n" not in err and "schema_version 0" in err and "run.json" in err, err
