"""The benchmarks' long run: one hour at 50 Hz (180k plant steps), made once and cached.

``ensure_run(cache)`` returns ``cache/run``, running the built-in scenario
``rectangle-endurance-1h-50hz`` with ``auvlog sil`` (lockstep, about 1-2 min) when the
folder is missing or incomplete.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = "rectangle-endurance-1h-50hz"
DEFAULT_CACHE = Path("/tmp/auvlog-bench-1h-50hz")


def ensure_run(cache: Path = DEFAULT_CACHE) -> Path:
    run = cache / "run"
    if all((run / f).is_file() for f in ("plant.mcap", "controller.mcap", "manifest.json")):
        return run
    cache.mkdir(parents=True, exist_ok=True)
    if run.exists():
        shutil.rmtree(run)
    print(f"making the 1-hour run in {run} (auvlog sil, 1-2 min) ...", flush=True)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "auvlog.cli", "sil", SCENARIO, "--out", str(run),
                    "--quiet"], check=True, cwd=ROOT)
    print(f"  done in {time.perf_counter() - t0:.0f} s", flush=True)
    return run
