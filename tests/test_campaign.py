"""Campaigns (issue 8): spec validation, local SIL campaigns with keep/prune, the Dask path
on a LocalCluster, --resume after a killed campaign, and the campaign report.

Real processes throughout (SIL pairs over UDP, a process pool, a Dask cluster, a killed
``auvlog campaign`` subprocess); the campaigns are small heading scenarios with short
``duration_s`` so the whole file stays within about a minute and a half.
"""

from __future__ import annotations

import base64
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from auvlog.campaign import SpecError, load_spec, parse_spec, run_campaign
from auvlog.cli import main as auvlog_main
from auvlog.cli.campaign import default_workers
from auvlog.replay.campaign_report import failure_correlation, write_campaign_report
from auvlog.sim.vehicles.params import PERTURBABLE

HEADING_SPEC = """
name = "{name}"
runs = {runs}
seed = 3
limits = [{limits}]

[defaults]
duration_s = {duration}

[[case]]
name = "smc"
scenario = "fig4-01-constant-heading"

[vary.perturb]
percent = 20

[vary]
heading_noise_deg = {{ uniform = [0.0, 0.1] }}

[keep]
worst = {worst}
by = "heading_settle_s"
failed = {failed}
"""


def write_spec(tmp: Path, name: str = "t", runs: int = 4, limits: str = '"heading_settle_s<14"',
               duration: float = 20.0, worst: int = 1, failed: str = "false") -> Path:
    p = tmp / f"{name}.toml"
    p.write_text(HEADING_SPEC.format(name=name, runs=runs, limits=limits, duration=duration,
                                     worst=worst, failed=failed))
    return p


def cli(*args: str) -> int:
    return auvlog_main(list(args))


# ------------------------------------------------------------------ spec validation


@pytest.mark.parametrize(("body", "field", "why"), [
    ('runs = 0\n[[case]]\nscenario = "fig4-01-constant-heading"', "runs", "must be >= 1"),
    ('[[case]]\nscenario = "nope"', "case[0].scenario", "no such scenario"),
    ('[[case]]\nscenario = "fig4-01-constant-heading"\noverrides = { dt_s = -1 }',
     "case[0].scenario", "dt_s: must be >= 0.001 (got -1)"),
    ('limits = ["bogus_metric<1"]\n[[case]]\nscenario = "fig4-01-constant-heading"',
     "limits[0]", "unknown metric"),
    ('[[case]]\nscenario = "fig4-01-constant-heading"\n[vary.perturb]\npercent = 120',
     "vary.perturb.percent", "must be < 100"),
    ('[[case]]\nscenario = "fig4-01-constant-heading"\n[vary.perturb]\ncoefficients = ["Zw"]',
     "vary.perturb.coefficients", "unknown coefficient"),
    ('[[case]]\nscenario = "fig4-01-constant-heading"\n[vary]\nheading_noise_deg = '
     '{ normal = [0, 1] }', "vary.heading_noise_deg", "must not be normal"),
    ('[[case]]\nscenario = "fig4-01-constant-heading"\n[vary.link.to_plant]\nloss = '
     '{ uniform = [0, 2] }', "vary.link.to_plant.loss", "probability"),
    ('[[case]]\nscenario = "fig4-01-constant-heading"\n[vary]\ncurrent = 1',
     "vary.current", "unknown key"),
    ('[[case]]\nscenario = "fig4-01-constant-heading"\n[keep]\nby = "xte"',
     "keep.by", "unknown metric"),
    ('[[case]]\nscenario = "fig4-01-constant-heading"\nname = 3', "case[0].name",
     "must be a string"),
    ("name = 'x'", "case", "at least one [[case]]"),
    ("runs = [", "", "not valid TOML"),
])
def test_spec_errors_are_one_line_naming_file_and_field(tmp_path, body, field, why):
    p = tmp_path / "bad.toml"
    p.write_text(body)
    with pytest.raises(SpecError) as ei:
        load_spec(p)
    msg = str(ei.value)
    assert "\n" not in msg
    assert msg.startswith(f"{p}: {field}") and why in msg, msg


def test_cli_spec_error_exit_2_one_line(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text('[[case]]\nscenario = "fig4-01-constant-heading"\n[vary]\npsi0_deg = "x"\n')
    assert cli("campaign", str(p), "--out", str(tmp_path / "c")) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and f"{p}: vary.psi0_deg:" in err, err
    assert not (tmp_path / "c").exists()


def test_draws_are_seeded_per_run_and_in_range(tmp_path):
    spec = parse_spec(write_spec(tmp_path).read_text(), tmp_path / "s.toml")
    from auvlog.campaign import generate

    a, b = generate(spec), generate(spec)
    assert [t.inputs for t in a] == [t.inputs for t in b]
    assert len({t.inputs["in.Yv"] for t in a}) == len(a)
    for t in a:
        assert all(0.8 <= t.inputs[f"in.{k}"] <= 1.2 for k in PERTURBABLE)
        assert 0.0 <= t.inputs["in.heading_noise_deg"] <= 0.1


PAIRED_SPEC = """
name = "paired"
runs = 6
seed = 5
{draws}
[defaults]
duration_s = 2.0

[[case]]
name = "smc"
scenario = "fig4-01-constant-heading"

[[case]]
name = "observer"
scenario = "fig4-01-constant-heading"
controller = "observer_smc"

[vary.perturb]
percent = 20

[vary]
heading_noise_deg = {{ uniform = [0.0, 0.5] }}
current_speed_mps = {{ uniform = [0.0, 0.2] }}
current_dir_deg = {{ uniform = [0.0, 360.0] }}
psi0_deg = {{ uniform = [-5.0, 5.0] }}

[vary.link.both]
loss = {{ uniform = [0.0, 0.05] }}
"""


def _inputs_by_case(draws: str) -> dict[str, pd.DataFrame]:
    from auvlog.campaign import generate

    spec = parse_spec(PAIRED_SPEC.format(draws=draws), "paired.toml")
    frame = pd.DataFrame([{"case": t.case, "index": t.index, **t.inputs}
                          for t in generate(spec)])
    # in.lin_margin is the run's plant with the case's own design: not a draw
    cols = [c for c in frame.columns if c.startswith("in.") and c != "in.lin_margin"]
    return {c: g.set_index("index")[cols] for c, g in frame.groupby("case")}


def test_cases_fly_the_same_draws_run_by_run_unless_per_case():
    paired = _inputs_by_case("")  # the default
    a, b = paired["smc"], paired["observer"]
    # every drawn input: perturbation, noise, current, initial heading, link faults, seed
    assert {"in.Yv", "in.heading_noise_deg", "in.current_speed_mps", "in.psi0_deg",
            "in.to_plant.loss", "in.seed"} <= set(a.columns)
    pd.testing.assert_frame_equal(a, b)
    assert a["in.Yv"].nunique() == len(a)  # and they do vary run to run
    per_case = _inputs_by_case('draws = "per-case"')
    a, b = per_case["smc"], per_case["observer"]
    for c in a.columns:  # independent draws: no run shares any drawn input
        assert (a[c] != b[c]).all() or a[c].nunique() == 1, c


GAIN_OFFSET = """
name = "gain-offset"
runs = 8
limits = ["heading_settle_s<17"]

[defaults]
duration_s = 20.0

[[case]]
name = "smc"
scenario = "fig4-01-constant-heading"

[[case]]
name = "smc_again"
scenario = "fig4-01-constant-heading"

[[case]]
name = "smc_fast"
scenario = "fig4-01-constant-heading"
overrides = { controller = { poles = [0.0, -0.4, -0.6] } }

[vary.perturb]
percent = 20

[keep]
worst = 0
failed = false
sil_rerun = false
"""


def test_report_compares_paired_cases(tmp_path):
    """The same controller twice: every paired difference is 0, the interval [0, 0]; the
    same SMC with faster sliding-surface poles (a gain offset whose direction is known
    before running it: a faster closed loop settles sooner): significantly faster, with
    McNemar's test over the 17 s limit the nominal design straddles."""
    p = tmp_path / "g.toml"
    p.write_text(GAIN_OFFSET)
    out = tmp_path / "c"
    t = run_campaign(load_spec(p), out, workers=1, batch=True, progress=False).table
    from auvlog.replay.comparison import compare_cases, paired_case_pairs

    meta = json.loads((out / "campaign.json").read_text())
    pairs, _ = paired_case_pairs(t, meta)
    assert pairs == [("smc", "smc_again"), ("smc", "smc_fast"), ("smc_again", "smc_fast")]
    same = compare_cases(t, "smc", "smc_again", ["heading_settle_s"]).metrics[0]
    assert (same.median_diff, same.lo, same.hi, same.significant) == (0.0, 0.0, 0.0, False)
    c = compare_cases(t, "smc", "smc_fast", ["heading_settle_s"])
    fast = c.metrics[0]
    d = (t[t.case == "smc"]["heading_settle_s"].to_numpy()
         - t[t.case == "smc_fast"]["heading_settle_s"].to_numpy())
    assert (d > 0).all()  # every run, by its own numbers
    assert fast.winner == "smc_fast" and fast.lo > 0 and fast.lo <= float(np.median(d)) <= fast.hi
    assert c.passed_a + c.only_b - c.only_a == c.passed_b
    write_campaign_report(out)
    md = (out / "report" / "campaign.md").read_text()
    assert "## Paired comparisons" in md and "### smc against smc_fast: 8 paired runs" in md
    assert "no significant difference between smc and smc_again on heading_settle_s" in md
    assert "smc_fast is better than smc on heading_settle_s by" in md
    # 8 runs is below the correlation rule (10 failed and 10 passed): said, not ranked
    assert "the rule is at least 10 of each" in md


# ------------------------------------------------------------------ local SIL campaign


@pytest.mark.e2e  # SIL pairs
def test_local_sil_campaign_table_limits_and_prune(tmp_path, capsys):
    spec = write_spec(tmp_path, "sil4", runs=4, duration=20.0, worst=1, failed="false")
    out = tmp_path / "c"
    code = cli("campaign", str(spec), "--workers", "2", "--out", str(out), "--csv", "--quiet")
    t = pd.read_parquet(out / "results.parquet")
    assert len(t) == 4 and list(t["run_id"]) == [f"smc-{i:04d}" for i in range(4)]
    for c in ("run_id", "case", "controller", "mode", "status", "exit_code", "passed",
              "failed_limits", "run_dir", "wall_s", "heading_settle_s", "rudder_max_deg",
              "in.heading_noise_deg", "in.psi0_deg", *(f"in.{k}" for k in PERTURBABLE)):
        assert c in t.columns, c
    assert (t["mode"] == "sil").all() and (t["exit_code"] == 0).all()
    assert (t["status"] == "ok").all()
    settle = t["heading_settle_s"].to_numpy(float)
    assert (t["passed"].to_numpy(bool) == (settle < 14)).all()
    assert all(("heading_settle_s<14" in f) != p for f, p in zip(t["failed_limits"],
                                                                 t["passed"], strict=True))
    # keep the worst 1 by heading_settle_s, prune the rest
    worst = t.loc[t["heading_settle_s"].fillna(math.inf).idxmax(), "run_id"]
    kept = t[t["run_dir"] != "pruned"]
    assert list(kept["run_id"]) == [worst]
    assert sorted(p.name for p in (out / "runs").iterdir()) == [worst]
    assert (Path(kept["run_dir"].iloc[0]) / "plant.mcap").is_file()
    assert (out / "results.csv").is_file() and len(pd.read_csv(out / "results.csv")) == 4
    printed = capsys.readouterr().out
    assert "runs: 4/4 done" in printed
    assert code == (0 if t["passed"].all() else 1)
    # the same folder again without --resume is refused; the banner says the default
    # workers: one SIL pair per two CPUs (a pair keeps two processes busy)
    assert cli("campaign", str(spec), "--out", str(out)) == 2
    pairs = max(1, (os.cpu_count() or 1) // 2)
    assert f"4 runs (SIL pairs (lockstep)) on {pairs} local workers" in capsys.readouterr().err
    assert [default_workers(sil, cpus) for sil in (True, False) for cpus in (1, 2, 8)] == [
        1, 1, 4, 1, 2, 8]


@pytest.mark.e2e  # SIL pairs
def test_dask_local_cluster_same_code_path(tmp_path):
    distributed = pytest.importorskip("distributed")
    spec = load_spec(write_spec(tmp_path, "dask", runs=2, duration=8.0, worst=2))
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        res = run_campaign(spec, tmp_path / "c", dask_address=cluster.scheduler_address,
                           progress=False)
        with distributed.Client(cluster) as client:
            workers = set(client.run(os.getpid).values())
    t = res.table
    assert len(t) == 2 and (t["status"] == "ok").all() and (t["mode"] == "sil").all()
    # a SIL run in a Dask worker thread goes through its own child process
    # (campaign.worker.execute): two runs, two pids, neither ours nor a worker's
    pids = set(t["pid"])
    assert len(workers) == 2 and res.workers == 2
    assert len(pids) == 2 and not pids & (workers | {os.getpid()}), (pids, workers)
    for d in t["run_dir"]:
        assert (Path(d) / "controller.mcap").is_file()


# ------------------------------------------------------------------ resume


def test_resume_after_killed_campaign(tmp_path):
    runs = 30  # killed after 6 rows: the campaign must still be going then
    spec = write_spec(tmp_path, "resume", runs=runs, duration=15.0)
    out = tmp_path / "c"
    argv = [sys.executable, "-m", "auvlog.cli", "campaign", str(spec), "--out",
            str(out), "--workers", "2", "--in-process", "--no-sil-rerun", "--quiet"]
    p = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         start_new_session=True)
    rows = out / "rows"
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and p.poll() is None:
        if rows.is_dir() and len(list(rows.glob("*.json"))) >= 6:
            break
        time.sleep(0.05)
    assert p.poll() is None, "campaign finished before it could be killed"
    os.killpg(p.pid, signal.SIGKILL)  # the campaign and its pool workers, no clean-up
    p.wait(10)
    before = {f.name: f.read_text() for f in rows.glob("*.json")}
    assert 6 <= len(before) < runs
    assert not (out / "results.parquet").exists()
    done = subprocess.run([*argv, "--resume"], capture_output=True, text=True, timeout=120)
    assert done.returncode in (0, 1), done.stderr
    assert f"({runs - len(before)} now, {len(before)} skipped as done)" in done.stdout
    t = pd.read_parquet(out / "results.parquet")
    assert len(t) == runs and t["run_id"].is_unique
    after = {f.name: f.read_text() for f in rows.glob("*.json")}
    assert all(after[k] == v for k, v in before.items())  # finished runs were not redone
    meta = json.loads((out / "campaign.json").read_text())
    assert meta["sessions"][-1]["skipped"] == len(before)


# ------------------------------------------------------------------ report


DECISIVE = """
name = "decisive"
runs = 40
seed = 11

[[case]]
name = "smc"
scenario = "fig4-01-constant-heading"
overrides = { duration_s = 20.0 }   # the overshoot peaks at about 10 s
limits = ["heading_overshoot_deg<6.5"]

[vary.perturb]
percent = 1
[vary.perturb.percent_by]
Iz_minus_Nrdot = 50

[vary]
heading_noise_deg = { uniform = [0.0, 0.05] }
psi0_deg = { uniform = [-0.5, 0.5] }

[keep]
worst = 1
by = "heading_overshoot_deg"
max_failed = 0
"""


@pytest.mark.e2e  # the kept run is re-run as a SIL pair
def test_report_ranks_the_decisive_input_first(tmp_path, capsys):
    spec_p = tmp_path / "decisive.toml"
    spec_p.write_text(DECISIVE)
    out = tmp_path / "c"
    res = run_campaign(load_spec(spec_p), out, workers=2, in_process=True, progress=False)
    t = res.table
    assert len(t) == 40 and 0 < t["passed"].sum() < 40
    # the kept run was re-run as a SIL pair: same metrics as in-process, replayable folder
    assert len(res.sil_checks) == 1 and res.sil_checks[0]["max_rel_diff"] < 1e-9
    kept = t[t["run_dir"] != ""]
    assert len(kept) == 1 and (Path(kept["run_dir"].iloc[0]) / "plant.mcap").is_file()

    corr = failure_correlation(t)
    assert corr["input"].iloc[0] == "in.Iz_minus_Nrdot"
    assert corr["r_pb"].iloc[0] > 0.5 and corr["diff_sd"].iloc[0] > 0

    assert cli("campaign-report", str(out)) == 0
    printed = capsys.readouterr().out
    assert "failure most correlated with in.Iz_minus_Nrdot" in printed
    md = (out / "report" / "campaign.md").read_text()
    assert "## Success rate per case" in md and "| 1 | `in.Iz_minus_Nrdot` |" in md
    assert f"`auvlog replay {kept['run_dir'].iloc[0]}`" in md
    pngs = list((out / "report" / "figures").glob("*.png"))
    assert pngs and all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in pngs)
    assert "![smc heading_overshoot_deg](figures/smc-heading_overshoot_deg.png)" in md
    page = (out / "report" / "campaign.html").read_text()  # the same, as HTML
    assert page.count("<img ") == md.count("![") == len(pngs)
    # one self-contained file: the figure embedded, byte for byte, not linked
    png = (out / "report" / "figures" / "smc-heading_overshoot_deg.png").read_bytes()
    assert f'<img src="data:image/png;base64,{base64.b64encode(png).decode()}"' in page
    rep = write_campaign_report(out, tmp_path / "r2", worst=2)
    assert rep.path.is_file() and rep.rates["runs"].tolist() == [40]


def test_a_shipped_spec_is_named_like_a_scenario(tmp_path, monkeypatch):
    """``auvlog campaign sil-smoke``: the specs of sim/campaigns/ (package data) by name;
    an unknown name is one line listing the built-in ones."""
    from auvlog.campaign.spec import builtin_campaigns

    monkeypatch.chdir(tmp_path)  # no file of that name here
    assert set(builtin_campaigns()) >= {"sil-smoke", "thesis-robustness", "observer-noise"}
    spec = load_spec("sil-smoke")
    assert (spec.name, spec.total_runs) == ("sil-smoke", 8 + 6 + 6)
    with pytest.raises(SpecError, match=r"^nope: no such campaign spec file or built-in name "
                                        r"\(built-in: .*sil-smoke"):
        load_spec("nope")
