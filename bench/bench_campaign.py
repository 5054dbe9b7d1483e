"""Campaign throughput with 1 and 2 local workers, and the time spent outside the runs.

Runs the same small campaign (``--runs`` SIL pairs of the fig 4-1 25 deg step, shortened
to ``--duration`` s of sim time, +/-20 % perturbation) with 1 worker and then with 2, both
in this invocation, and prints for each

* throughput (runs/min) = runs / campaign wall time,
* overhead = 1 - sum(run wall times) / (workers x campaign wall time): scheduling, worker
  start-up, result collection, row writing, pruning and the idle tail (target < 10 %),

and the speed-up 2 vs 1 worker. ``--in-process`` measures the screening path instead.
Usage: ``python bench/bench_campaign.py [--runs 12] [--duration 20] [--in-process]``.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from auvlog.campaign import parse_spec, run_campaign

SPEC = """
name = "bench"
runs = {runs}
seed = 1
limits = ["heading_settle_s<30"]

[defaults]
duration_s = {duration}

[[case]]
name = "smc"
scenario = "fig4-01-constant-heading"

[vary.perturb]
percent = 20

[keep]
worst = 1
by = "heading_settle_s"
failed = false
sil_rerun = false
"""


def measure(runs: int, duration: float, workers: int, in_process: bool) -> dict[str, float]:
    """One campaign; returns runs/min, overhead and the mean run wall time (s)."""
    spec = parse_spec(SPEC.format(runs=runs, duration=duration), "bench.toml")
    with tempfile.TemporaryDirectory() as tmp:
        res = run_campaign(spec, Path(tmp) / "c", workers=workers, in_process=in_process,
                           progress=False)
    assert len(res.table) == runs and (res.table["status"] == "ok").all()
    return {"workers": workers, "runs_per_min": 60.0 * runs / res.wall_s,
            "wall_s": res.wall_s, "run_mean_s": res.run_wall_s / runs,
            "overhead": res.overhead}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=12, help="runs per campaign (default 12)")
    ap.add_argument("--duration", type=float, default=20.0,
                    help="sim seconds per run (default 20)")
    ap.add_argument("--in-process", action="store_true", help="in-process runs, not SIL")
    a = ap.parse_args()
    kind = "in-process runs" if a.in_process else "SIL pairs (lockstep)"
    print(f"campaign of {a.runs} {kind}, {a.duration:g} s of sim each")
    res = [measure(a.runs, a.duration, w, a.in_process) for w in (1, 2)]
    for r in res:
        print(f"  workers {r['workers']}: {r['runs_per_min']:7.1f} runs/min  "
              f"(wall {r['wall_s']:6.1f} s, mean run {r['run_mean_s']:5.2f} s)  "
              f"overhead {100 * r['overhead']:4.1f} % (target < 10 %)")
    print(f"  speed-up 2 vs 1 worker: {res[1]['runs_per_min'] / res[0]['runs_per_min']:.2f}x")


if __name__ == "__main__":
    main()
