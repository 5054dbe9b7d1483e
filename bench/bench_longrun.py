"""Long runs: metrics and replay reading of the 1 h 50 Hz run against a bare iteration
with the ``mcap`` package over the same channels, time and peak memory, same run.

Each measurement runs in a fresh interpreter (so its peak RSS is its own), interleaved
over ``--repeat`` rounds; the best time and the largest peak are kept:

- ``bare``: ``mcap.reader.make_reader(f).iter_messages(topics=...)`` over both files, the
  metric topics (:data:`replay.metrics.inputs.TOPICS`), messages counted, not decoded;
- ``bare_all``: the same over every channel;
- ``metrics_read``: :func:`auvlog.mcaplog.read_run` of the metric topics (what
  ``auvlog metrics`` reads);
- ``metrics``: :func:`auvlog.replay.metrics.compute` (read + every metric);
- ``replay_read``: :func:`auvlog.replay.runs.load_run` (what ``auvlog replay`` reads: every
  channel but the raw MAVLink datagrams);
- ``imports``: the imports alone (the RSS baseline).

Prints a table: seconds, ratio to ``bare``, peak RSS (MB) and RSS above the imports per
hour of run. Usage: ``python bench/bench_longrun.py [--run RUN] [--repeat R]``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.longrun import DEFAULT_CACHE, ensure_run  # noqa: E402

CHILD = r"""
import json, resource, sys, time, warnings
warnings.simplefilter("ignore")
what, run = sys.argv[1], sys.argv[2]
from auvlog.replay.metrics.inputs import TOPICS
import auvlog.mcaplog, auvlog.replay.metrics, auvlog.replay.runs, mcap.reader  # the imports, all cases
t0 = time.perf_counter()
n = 0
if what in ("bare", "bare_all"):
    for f in ("plant.mcap", "controller.mcap"):
        with open(f"{run}/{f}", "rb") as fh:
            r = mcap.reader.make_reader(fh)
            topics = list(TOPICS) if what == "bare" else None
            for _ in r.iter_messages(topics=topics):
                n += 1
elif what == "metrics_read":
    d = auvlog.mcaplog.read_run(run, topics=TOPICS)
    n = sum(len(df) for df in d.topics.values())
elif what == "metrics":
    m = replay.metrics.compute(run)
    n = len(m.values)
elif what == "replay_read":
    d = replay.runs.load_run(run)
    n = sum(len(df) for df in d.data.topics.values())
dt = time.perf_counter() - t0
print(json.dumps({"s": dt, "n": n,
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

CASES = ("imports", "bare", "bare_all", "metrics_read", "metrics", "replay_read")


def measure(what: str, run: Path) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, what, str(run)], cwd=ROOT,
                         capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, help="use this run folder instead of the cached one")
    ap.add_argument("--cache", type=Path, default=DEFAULT_CACHE)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    run = args.run or ensure_run(args.cache)
    hours = json.loads((run / "run.json").read_text())["duration_s"] / 3600.0
    best: dict[str, dict] = {}
    for _ in range(args.repeat):
        for what in CASES:
            r = measure(what, run)
            b = best.setdefault(what, r)
            b["s"] = min(b["s"], r["s"])
            b["rss_mb"] = max(b["rss_mb"], r["rss_mb"])
    size = sum((run / f).stat().st_size for f in ("plant.mcap", "controller.mcap")) / 1e6
    print(f"run: {run} ({size:.0f} MB of MCAP, {hours:g} h)")
    base, rss0 = best["bare"]["s"], best["imports"]["rss_mb"]
    print(f"{'case':14s} {'s':>7s} {'/bare':>6s} {'peak MB':>8s} {'MB/h above imports':>19s}"
          f" {'items':>9s}")
    for what in CASES:
        b = best[what]
        print(f"{what:14s} {b['s']:7.2f} {b['s'] / base:6.2f} {b['rss_mb']:8.0f} "
              f"{(b['rss_mb'] - rss0) / hours:19.0f} {b['n']:9d}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
