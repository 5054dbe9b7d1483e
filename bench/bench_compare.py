"""``auvlog compare`` over a suite: a plugin with ``step_batch`` against the same plugin
without it, all in this invocation (issue 31 item 6).

Four comparisons on the same paired draws (``--suite``, default ``thesis``), each a
whole ``auvlog compare`` (``run_compare``: the campaigns of every suite scenario, the
SIL re-run of the kept runs unless ``--no-sil-rerun``, the scorecard):

* ``smc`` + the PID example (``examples/pid_heading.py``, with ``step_batch``) and
  ``smc`` + the same PID without it (``bench/compare_plugins.py:PidScalar``): the
  heading scenarios, ``--runs`` draws;
* ``waypoint`` + the ILOS example (``examples/ilos.py``, with ``step_batch``) and
  ``waypoint`` + ILOS without it: the mission scenarios, ``--waypoint-runs`` draws
  (0: skipped).

Each compare is timed in two parts: the draws (``run_compare`` without the SIL re-run:
every campaign's runs and the scorecard), then the SIL re-runs of the kept runs the suite
asks for (each campaign resumed with every row done: the re-run alone; a fixed cost, the
same few runs at any number of draws). Printed per comparison: wall time and CPU time of
each (this process and its children: the pool's workers and the SIL pairs they start; the
steadier figure on a shared machine), CPU per draw, and the **projection** to 1,000 draws
on 2 idle cores, (CPU of the draws x 1,000 / draws + CPU of the re-runs) / 2 (linear in
the draws: the draws' own fixed costs, imports and designs, are scaled with them, which
over-states; both cores busy all along, which under-states a pool's tail), against issue
31's targets: within 10 min without ``step_batch``, 2 min with it (heading; the mission
rows are for information). Then the ratio without / with
of the same run, and whether the plugin's rows agree run by run between the two (pass /
fail and every batch metric within 1e-9 relative: whole missions, where
tests/test_step_batch.py checks 300 s of them).

Exit code: 0, 1 when the tables disagree, 3 when a projected target is missed.
Usage: ``nice -n 10 python bench/bench_compare.py [--runs 200] [--waypoint-runs 40]
[--workers 2] [--duration S] [--no-sil-rerun]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import resource
import tempfile
import time
from pathlib import Path

import pandas as pd

from auvlog.campaign import run_campaign
from auvlog.campaign.compare import run_compare
from auvlog.campaign.suite import contender, load_suite, suite_campaigns
from auvlog.replay.metrics.batch import BATCH_METRICS

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
#: issue 31's targets for 1,000 draws on 2 cores (s): without / with step_batch.
TARGET_S = {"scalar": 600.0, "batch": 120.0}
TARGET_MISSED = 3

#: name -> (thesis controller, plugin with step_batch, the same without)
PAIRS = {
    "heading": ("smc", f"pid={ROOT / 'examples' / 'pid_heading.py'}:PidHeading",
                f"pid={HERE / 'compare_plugins.py'}:PidScalar"),
    "waypoint": ("waypoint", f"ilos={ROOT / 'examples' / 'ilos.py'}:IlosTracker",
                 f"ilos={HERE / 'compare_plugins.py'}:IlosScalar"),
}


def _cpu_s() -> float:
    """User + system CPU seconds of this process and its reaped children."""
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def _suite(name: str, task: str, duration: float | None):
    """The suite's scenarios of ``task`` (``duration``: each cut to that many s)."""
    suite = load_suite(name)
    kinds = {"heading": "heading", "waypoint": "waypoints"}
    keep = [s for s in suite.scenarios if s.task == kinds[task]]
    if duration is not None:
        keep = [dataclasses.replace(s, overrides={**s.overrides, "duration_s": duration})
                for s in keep]
    return dataclasses.replace(suite, scenarios=tuple(keep))


def _plugin_rows(out: Path, case: str) -> pd.DataFrame:
    """The plugin's rows of every campaign of a compare folder, by (scenario, index)."""
    parts = []
    for f in sorted((out / "campaigns").glob("*/results.parquet")):
        t = pd.read_parquet(f)
        t = t[t["case"] == case].assign(where=f.parent.name)
        parts.append(t)
    return pd.concat(parts).set_index(["where", "index"]).sort_index()


def _agree(a: pd.DataFrame, b: pd.DataFrame) -> bool:
    metrics = [m for m in BATCH_METRICS if m in a.columns and m in b.columns]
    if not metrics or list(a.index) != list(b.index):
        return False
    same = bool((a["passed"] == b["passed"]).all())
    return same and all(abs(x - y) <= 1e-9 * max(1.0, abs(y)) or (math.isnan(x) and
                                                                   math.isnan(y))
                        for m in metrics for x, y in zip(a[m], b[m], strict=True))


@dataclasses.dataclass
class Measured:
    """One compare: the draws (every campaign's runs and the scorecard) and then the SIL
    re-runs of the kept runs the suite asks for (a fixed cost: the same few runs at any
    number of draws), each wall and CPU (s)."""

    wall_s: float
    cpu_s: float
    rerun_wall_s: float
    rerun_cpu_s: float
    rows: pd.DataFrame
    """The plugin's rows."""

    def projected_s(self, runs: int) -> float:
        """Wall time (s) at 1,000 draws on 2 idle cores: the draws' CPU scaled, the
        re-runs' as they are, both cores busy."""
        return (self.cpu_s / runs * 1000 + self.rerun_cpu_s) / 2


def _one(task: str, way: str, runs: int, a: argparse.Namespace, tmp: Path) -> Measured:
    """``auvlog compare`` of the thesis controller and the plugin (``way``: with or
    without ``step_batch``), in two timed parts: ``run_compare`` without the SIL re-run,
    then each campaign resumed (every row done) for its re-run alone."""
    thesis, batched, scalar = PAIRS[task]
    cons = [contender(thesis, ROOT), contender(batched if way == "batch" else scalar, ROOT)]
    out = tmp / f"{task}-{way}"
    suite = _suite(a.suite, task, a.duration)
    c0, t0 = _cpu_s(), time.perf_counter()
    res = run_compare(cons, suite, out, runs=runs, workers=a.workers, sil_rerun=False,
                      progress=False)
    c1, t1 = _cpu_s(), time.perf_counter()
    if not a.no_sil_rerun:
        for c, e in zip(suite_campaigns(suite, cons, runs), res.entries, strict=True):
            if c.spec is not None:
                run_campaign(c.spec, Path(e["dir"]), workers=a.workers, resume=True,
                             batch=e["engine"] == "batch",
                             in_process=e["engine"] == "in-process", progress=False)
    c2, t2 = _cpu_s(), time.perf_counter()
    return Measured(t1 - t0, c1 - c0, t2 - t1, c2 - c1, _plugin_rows(res.out, cons[1].name))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="thesis")
    ap.add_argument("--runs", type=int, default=200, help="draws, heading (default 200)")
    ap.add_argument("--waypoint-runs", type=int, default=40,
                    help="draws, missions (default 40; 0: skip them)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--duration", type=float, default=None,
                    help="cut every scenario to this many s (default: as the suite)")
    ap.add_argument("--no-sil-rerun", action="store_true")
    a = ap.parse_args(argv)
    load0 = os.getloadavg()[0]
    rc = 0
    with tempfile.TemporaryDirectory() as d:
        for task, runs in (("heading", a.runs), ("waypoint", a.waypoint_runs)):
            if runs <= 0:
                continue
            got = {way: _one(task, way, runs, a, Path(d)) for way in ("batch", "scalar")}
            thesis = PAIRS[task][0]
            print(f"auvlog compare {thesis} + plugin, suite {a.suite} ({task} scenarios), "
                  f"{runs} draws, {a.workers} workers, SIL re-run "
                  f"{'off' if a.no_sil_rerun else 'as the suite says'}:")
            for way, m in got.items():
                proj = m.projected_s(runs)
                ok = proj <= TARGET_S[way]
                if task == "heading" and not ok:
                    rc = max(rc, TARGET_MISSED)
                label = "with step_batch" if way == "batch" else "without step_batch"
                print(f"  {label}: draws wall {m.wall_s:.1f} s, CPU {m.cpu_s:.1f} s "
                      f"({m.cpu_s / runs:.3f} CPU-s/draw, plugin on "
                      f"{'+'.join(sorted(set(m.rows['mode'])))}); SIL re-runs wall "
                      f"{m.rerun_wall_s:.1f} s, CPU {m.rerun_cpu_s:.1f} s; end to end "
                      f"{m.wall_s + m.rerun_wall_s:.1f} s")
                print(f"    PROJECTED to 1,000 draws on 2 idle cores: {proj:.0f} s (target "
                      f"{TARGET_S[way]:.0f} s: {'met' if ok else 'MISSED'})")
            b, sc = got["batch"], got["scalar"]
            same = _agree(b.rows, sc.rows)
            rc = rc if same else 1
            print(f"  without / with, the draws: wall {sc.wall_s / b.wall_s:.1f} x, CPU "
                  f"{sc.cpu_s / b.cpu_s:.1f} x; the plugin's rows agree run by run: {same} "
                  f"({int(b.rows['passed'].sum())} / {len(b.rows)} pass)")
    print(f"load {load0:.1f} -> {os.getloadavg()[0]:.1f}, {os.cpu_count()} CPUs")
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
