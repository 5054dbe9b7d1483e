"""``make bench``: every benchmark of bench/, one after the other, each printing the ratios
it measures in its own run (never against numbers from another run or machine).

``--quick`` runs each with small sizes (a smoke test that every bench still works);
without it each runs with its defaults, as the README's measured table was made.
Exit code: the number of benches that failed.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

#: bench script -> its arguments in --quick mode.
BENCHES: dict[str, list[str]] = {
    "bench_sil.py": ["--steps", "3000", "--repeat", "1"],
    "bench_step.py": ["--steps", "1000", "--repeat", "1"],
    "bench_link.py": ["--steps", "3000", "--repeat", "1"],
    "bench_logging.py": ["--steps", "3000", "--repeat", "1"],
    "bench_live.py": ["--steps", "3000", "--repeat", "1"],
    "bench_campaign.py": ["--runs", "4", "--duration", "5"],
    "bench_batch.py": ["--runs", "8", "--sample", "2"],
    "bench_metrics.py": ["--repeat", "1"],
    "bench_replay.py": ["--repeat", "1"],
    "bench_kill.py": ["--kills", "1"],
    "bench_gcs_flood.py": ["--flood-s", "2"],
    "bench_longrun.py": ["--repeat", "1"],
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="small sizes: check every bench runs")
    ap.add_argument("only", nargs="*", help="bench names to run (default: all)")
    a = ap.parse_args(argv)
    failed = []
    for name, quick in BENCHES.items():
        if a.only and not any(o in name for o in a.only):
            continue
        cmd = [sys.executable, str(HERE / name), *(quick if a.quick else [])]
        print(f"\n=== {name} {' '.join(cmd[2:])}", flush=True)
        t0 = time.monotonic()
        rc = subprocess.run(cmd).returncode
        print(f"=== {name}: exit {rc} after {time.monotonic() - t0:.0f} s", flush=True)
        if rc != 0:
            failed.append(name)
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
    return len(failed)


if __name__ == "__main__":
    sys.exit(main())
