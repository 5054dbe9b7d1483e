"""``make bench``: every benchmark of bench/, one after the other, each printing the ratios
it measures in its own run (never against numbers from another run or machine).

``--quick`` runs each with small sizes (a check that every bench still works), ``--smoke``
with the smallest that still run every code path (opt-in in tests/test_bench_smoke.py:
minutes), ``--tiny`` one tiny iteration of each: its argument parsing and its whole main
at the least work it accepts (tests/test_bench_smoke.py, in CI); without any, each runs
with its defaults, as the README's measured table was made.
Exit code: the number of benches that failed (at --tiny a bench that ran but missed its own
target, exit 3, has not failed: the sizes are too small to judge).
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: bench script -> its arguments per size: ``quick`` (``--quick``: small sizes), ``smoke``
#: (``--smoke``: the smallest sizes that still run every code path; the ratios are noise)
#: and ``tiny`` (``--tiny``: one iteration of every stage of its main on the least work, a
#: few dozen steps, one run, one kill, runs of seconds cached in $AUVLOG_BENCH_CACHE, so
#: that a rename or a dropped attribute anywhere in a bench fails in CI; what it leaves
#: out against smoke is said per bench).
BENCHES: dict[str, dict[str, list[str]]] = {
    # tiny: one wait mode (sleep: the hog ratios divide by it) of three, 5 calls per piece
    "bench_sil.py": {
        "quick": ["--steps", "3000", "--repeat", "1"],
        "smoke": ["--steps", "300", "--repeat", "1"],
        "tiny": ["--steps", "30", "--repeat", "1", "--waits", "sleep", "--cost-steps", "5"]},
    "bench_step.py": {
        "quick": ["--steps", "1000", "--repeat", "1"],
        "smoke": ["--steps", "200", "--repeat", "1"],
        "tiny": ["--steps", "30", "--repeat", "1"]},
    # tiny: one scenario of three
    "bench_inprocess.py": {
        "quick": ["--steps", "3000", "--repeat", "1"],
        "smoke": ["--steps", "300", "--repeat", "1"],
        "tiny": ["--steps", "30", "--repeat", "1", "--scenarios", "fig4-01-constant-heading"]},
    "bench_link.py": {
        "quick": ["--steps", "3000", "--repeat", "1"],
        "smoke": ["--steps", "300", "--repeat", "1"],
        "tiny": ["--steps", "30", "--repeat", "1"]},
    "bench_logging.py": {
        "quick": ["--steps", "3000", "--repeat", "1"],
        "smoke": ["--steps", "300", "--repeat", "1"],
        "tiny": ["--steps", "30", "--repeat", "1"]},
    "bench_live.py": {
        "quick": ["--steps", "3000", "--repeat", "1"],
        "smoke": ["--steps", "300", "--repeat", "1"],
        "tiny": ["--steps", "50", "--repeat", "1"]},
    # tiny: in-process only (warm and cold are SIL campaigns: --smoke)
    "bench_campaign.py": {
        "quick": ["--runs", "4", "--duration", "5"],
        "smoke": ["--runs", "2", "--duration", "2"],
        "tiny": ["--runs", "1", "--duration", "1", "--kinds", "in-process"]},
    "bench_batch.py": {
        "quick": ["--runs", "8", "--sample", "2"],
        "smoke": ["--runs", "4", "--sample", "1"],
        "tiny": ["--runs", "1", "--sample", "1", "--workers", "1"]},
    "bench_metrics.py": {
        "quick": ["--repeat", "1"],
        "smoke": ["--repeat", "1"],
        "tiny": ["--repeat", "1", "--hours", "0.002"]},
    "bench_replay.py": {
        "quick": ["--repeat", "1"],
        "smoke": ["--repeat", "1"],
        "tiny": ["--repeat", "1", "--hours", "0.002"]},
    "bench_kill.py": {
        "quick": ["--kills", "1"],
        "smoke": ["--kills", "1"],
        "tiny": ["--kills", "1", "--after-s", "0.2", "0.3"]},
    "bench_gcs_flood.py": {
        "quick": ["--flood-s", "2"],
        "smoke": ["--flood-s", "0.5"],
        "tiny": ["--flood-s", "0.2", "--pause-s", "0.2"]},
    # tiny: two of the five cases (imports, bare_all and replay: --smoke)
    "bench_longrun.py": {
        "quick": ["--repeat", "1"],
        "smoke": ["--hours", "0.01", "0.02", "--repeat", "1"],
        "tiny": ["--hours", "0.002", "0.004", "--repeat", "1", "--cases", "bare", "metrics"]},
    "bench_launch.py": {
        "quick": ["--repeat", "2"],
        "smoke": ["--repeat", "1"],
        "tiny": ["--repeat", "1"]},
    "bench_step_batch.py": {
        "quick": ["--runs", "40"],
        "smoke": ["--runs", "4", "--workers", "1"],
        "tiny": ["--runs", "2", "--workers", "1"]},
    # tiny: scenarios cut to 5 s, no SIL re-run of the kept runs (smoke has it)
    "bench_compare.py": {
        "quick": ["--runs", "20", "--waypoint-runs", "4"],
        "smoke": ["--runs", "2", "--waypoint-runs", "1", "--duration", "5", "--workers", "1"],
        "tiny": ["--runs", "2", "--waypoint-runs", "1", "--duration", "5", "--no-sil-rerun",
                 "--workers", "1"]},
}

#: The exit code of a bench that ran and missed its own target (bench_kill, bench_gcs_flood):
#: a finding at full size, noise at --tiny, where only a crash (any other code) fails.
TARGET_MISSED = 3


def _children_cpu_s() -> float:
    """User + system CPU seconds of the finished children (and theirs) so far: on a shared
    machine the steadier figure than the wall time."""
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return c.ru_utime + c.ru_stime


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    size = ap.add_mutually_exclusive_group()
    size.add_argument("--quick", action="store_true", help="small sizes: check every bench runs")
    size.add_argument("--smoke", action="store_true",
                      help="the smallest sizes that run every code path (minutes)")
    size.add_argument("--tiny", action="store_true",
                      help="one tiny iteration of each (tests/test_bench_smoke.py, CI)")
    ap.add_argument("only", nargs="*", help="bench names to run (default: all)")
    a = ap.parse_args(argv)
    failed = []
    size = "tiny" if a.tiny else "smoke" if a.smoke else "quick" if a.quick else ""
    for name, sizes in BENCHES.items():
        if a.only and not any(o in name for o in a.only):
            continue
        args = sizes[size] if size else []
        cmd = [sys.executable, str(HERE / name), *args]
        print(f"\n=== {name} {' '.join(cmd[2:])}", flush=True)
        t0, c0 = time.monotonic(), _children_cpu_s()
        rc = subprocess.run(cmd).returncode
        print(f"=== {name}: exit {rc} after {time.monotonic() - t0:.0f} s (CPU "
              f"{_children_cpu_s() - c0:.1f} s)", flush=True)
        if rc != 0 and not (a.tiny and rc == TARGET_MISSED):
            failed.append(name)
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
    return len(failed)


if __name__ == "__main__":
    sys.exit(main())
