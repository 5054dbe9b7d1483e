"""The thesis robustness campaign on the batch engine against the scalar in-process loop,
both in this invocation.

Runs ``sim/campaigns/thesis-robustness.toml`` (3 cases x ``--runs``, default the spec's
1,000) with ``--batch`` on ``--workers`` local workers, then the first ``--sample`` runs
of each case (the same draws: a run's draw depends only on (seed, case, run)) on the
scalar in-process loop with the same workers, and prints

* the batch campaign's wall time (s) and its pass counts per case,
* the scalar loop's wall time on the sample, extrapolated to the full campaign
  (x runs / sample: **an extrapolation**, said so in the output),
* the ratio scalar / batch, and whether the sample's pass/fail equals the batch rows'.

Both without the SIL re-run of the kept runs (``--no-sil-rerun``), which costs the same
in either mode. Usage: ``python bench/bench_batch.py [--runs 1000] [--sample 40]
[--workers 2]``.
"""

from __future__ import annotations

import argparse
import re
import tempfile
import time
from pathlib import Path

from auvlog.campaign import parse_spec, run_campaign

SPEC = Path(__file__).resolve().parent.parent / "sim" / "campaigns" / "thesis-robustness.toml"


def _spec(runs: int):
    text = re.sub(r"(?m)^runs = \d+", f"runs = {runs}", SPEC.read_text())
    return parse_spec(text, SPEC)


def _campaign(runs: int, workers: int, out: Path, **mode) -> tuple[float, object]:
    t0 = time.perf_counter()
    res = run_campaign(_spec(runs), out, workers=workers, progress=False, sil_rerun=False,
                       **mode)
    return time.perf_counter() - t0, res.table


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000, help="runs per case (default 1000)")
    ap.add_argument("--sample", type=int, default=40,
                    help="runs per case on the scalar loop (default 40)")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        wall_b, tb = _campaign(a.runs, a.workers, Path(tmp) / "batch", batch=True)
        wall_s, ts = _campaign(a.sample, a.workers, Path(tmp) / "scalar", in_process=True)
    total = len(tb)
    print(f"batch engine, {total} runs, {a.workers} workers: wall {wall_b:.1f} s "
          f"({60.0 * total / wall_b:.0f} runs/min)")
    for case, g in tb.groupby("case", sort=False):
        print(f"  {case}: {int(g['passed'].sum())}/{len(g)} passed")
    est = wall_s * a.runs / a.sample
    print(f"scalar in-process loop, {len(ts)} runs ({a.sample} per case): wall "
          f"{wall_s:.1f} s; extrapolated to {total} runs: {est:.0f} s (an extrapolation "
          f"x {a.runs / a.sample:g}, not a run)")
    print(f"ratio scalar / batch (same invocation): {est / wall_b:.1f} x")
    same = tb.set_index("run_id").loc[ts["run_id"], "passed"].to_numpy()
    agree = int((same == ts["passed"].to_numpy()).sum())
    print(f"sample pass/fail equal to the batch rows: {agree}/{len(ts)}")


if __name__ == "__main__":
    main()
