"""The scalar in-process loop (``run_in_process``) against an older version of itself, in
one run: issue 31's target "the scalar in-process loop >= 2.5x today's run_in_process
steps/s in the same bench".

The base version (``--base REV``, default the commit before issue 31 item 3) is exported
with ``git archive`` into a temporary folder and imported from there by a child process;
the current tree is imported, the same way, by another child. Rounds alternate the two
(and their order), so both see the same machine load; per scenario the medians and the
[min-max] of the rounds are printed, and the ratio of the medians.

Each child times, after a warm-up run (pandas imported, the design made), in steps per
second of its own CPU time (``time.process_time``: on a shared machine far steadier than
the wall clock, and the loop never waits, so on an idle core the two agree):

  inproc   ``run_in_process`` of the scenario, table included;
  maths    the loop's maths alone, the calls a lockstep step makes in turn (the plant's
           measurement, the autopilot, the plant's RK4 with the wire-rounded rudder): no
           table, no timing, no parameter script; the bound of the loop without its table.

Scenarios default to one per thesis controller (SMC, observer SMC, waypoint LOS/CTE),
``--steps`` steps each (the mission does not stop when complete).

Usage: ``python bench/bench_inprocess.py [--steps N] [--repeat R] [--base REV]
[--scenarios A,B]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
#: The commit before issue 31 item 3 (the per-step maths without needless objects).
BASE = "9cff929"
SCENARIOS = ("fig4-01-constant-heading", "fig4-08-observer-varying-heading",
             "fig4-17-waypoints-rectangle")
TARGET = 2.5


def child(scenario: str, steps: int) -> dict[str, float]:
    """Steps/s of ``run_in_process`` and of the bare maths loop (in this interpreter)."""
    import time

    import pandas  # noqa: F401 (imported by the first run otherwise: not the loop's cost)

    from auvlog.scenario import load_scenario
    from auvlog.sim.processes.inprocess import (
        PlantRunner,
        autopilot_for,
        run_in_process,
        wire_task,
    )
    from auvlog.sim.wire import rudder_to_wire

    def rec(n: int) -> Any:
        r0 = load_scenario(scenario)
        over: dict = {"duration_s": n * r0.dt_s}
        if r0.task.waypoints:
            over["mission"] = {"stop_on_complete": False}
        return load_scenario(scenario, over)

    clock = time.process_time
    run_in_process(rec(50))
    sc = rec(steps)
    t0 = clock()
    r = run_in_process(sc)
    inproc = len(r.frame) / (clock() - t0)
    veh, ap = PlantRunner(sc), autopilot_for(sc).reset(wire_task(sc.task))
    norm, n = sc.rudder_norm_rad, 0
    t0 = clock()
    while not veh.finished:
        veh.advance(rudder_to_wire(ap.step(veh.measure()).command.rudder_rad, norm))
        n += 1
    return {"inproc": inproc, "maths": n / (clock() - t0)}


def _package_tree(rev: str, into: Path) -> Path:
    """``rev`` of this repository laid out as the installed package (auvlog/, with sim/
    and replay/ as auvlog.sim and auvlog.replay, as pyproject's package-dir maps them)."""
    tar = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "auvlog", "sim", "replay"],
                         check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=tar, check=True)
    for sub in ("sim", "replay"):
        (into / sub).rename(into / "auvlog" / sub)
    return into


def _current_tree(into: Path) -> Path:
    """This work tree in the same layout, by symbolic links."""
    (into / "auvlog").mkdir()
    for p in (ROOT / "auvlog").iterdir():
        (into / "auvlog" / p.name).symlink_to(p)
    for sub in ("sim", "replay"):
        (into / "auvlog" / sub).symlink_to(ROOT / sub)
    return into


def _run_child(tree: Path, scenario: str, steps: int) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": str(tree)}  # before the editable install's finder
    code = ("import json, sys; sys.path.insert(0, sys.argv[1]); import bench_inprocess as b; "
            "import auvlog; assert auvlog.__file__.startswith(sys.argv[2]), auvlog.__file__; "
            "print(json.dumps(b.child(sys.argv[3], int(sys.argv[4]))))")
    # cwd: the tree (``-c`` puts the working folder first on sys.path)
    p = subprocess.run([sys.executable, "-c", code, str(ROOT / "bench"), str(tree), scenario,
                        str(steps)], env=env, cwd=tree, capture_output=True, text=True)
    if p.returncode:
        raise SystemExit(f"bench_inprocess: the {tree.name} child failed:\n{p.stderr[-2000:]}")
    return json.loads(p.stdout.splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=5, help="rounds (medians are reported)")
    ap.add_argument("--base", default=BASE, help=f"the version to compare with (default "
                    f"{BASE}, before issue 31 item 3)")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    a = ap.parse_args()
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as d:
        for side in ("base", "now"):
            (Path(d) / side).mkdir()
        trees = {"base": _package_tree(a.base, Path(d) / "base"),
                 "now": _current_tree(Path(d) / "now")}
        got: dict[tuple[str, str, str], list[float]] = {}
        for i in range(a.repeat):
            for sc in a.scenarios.split(","):
                for side in (("base", "now") if i % 2 == 0 else ("now", "base")):
                    for k, v in _run_child(trees[side], sc, a.steps).items():
                        got.setdefault((sc, side, k), []).append(v)
    print(f"bench_inprocess: {a.steps} steps x {a.repeat} rounds, base {a.base}, load average "
          f"{load0:.1f}-{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; steps/s, median "
          "[min-max], per CPU second")
    ratios = []
    for sc in a.scenarios.split(","):
        for k in ("inproc", "maths"):
            b, n = got[(sc, "base", k)], got[(sc, "now", k)]
            ratio = statistics.median(n) / statistics.median(b)
            paired = [y / x for x, y in zip(b, n, strict=True)]
            if k == "inproc":
                ratios.append(ratio)
            print(f"  {sc:36s} {k:6s} base {statistics.median(b):8.0f} [{min(b):.0f}-{max(b):.0f}]"
                  f"  now {statistics.median(n):8.0f} [{min(n):.0f}-{max(n):.0f}]  now/base "
                  f"{ratio:.2f} (rounds {min(paired):.2f}-{max(paired):.2f})")
    worst = min(ratios)
    print(f"target: run_in_process >= {TARGET}x the base's steps/s in every scenario: "
          f"{'met' if worst >= TARGET else 'NOT met'} (worst {worst:.2f}x)")


if __name__ == "__main__":
    main()
