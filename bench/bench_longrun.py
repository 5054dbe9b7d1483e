"""Long runs: metrics and replay of the 50 Hz rectangle run for 1 h and 3 h (or other
lengths), against a bare iteration with the ``mcap`` package over the same channels: time
and peak memory, and the memory per hour of run as the slope between the two lengths,
all in one invocation.

Each measurement runs in a fresh interpreter (so its peak RSS is its own), interleaved over
``--repeat`` rounds; the best time and the largest peak are kept:

- ``bare``: ``mcap.reader.make_reader(f).iter_messages(topics=...)`` over both files, the
  metric topics (:data:`auvlog.replay.metrics.inputs.TOPICS`), messages counted, not decoded;
- ``bare_all``: the same over every channel but the raw MAVLink datagrams (what the
  replay reads);
- ``metrics``: :func:`auvlog.replay.metrics.stream.compute_stream`, what ``auvlog metrics``
  runs: every metric, computed window by window as the files are read;
- ``replay``: :func:`auvlog.replay.rerun_export.replay` to an ``.rrd`` (streamed, what ``auvlog
  replay RUN`` runs), the file written included;
- ``metrics_whole`` (with ``--whole``): :func:`auvlog.replay.metrics.compute`, the whole-frame
  DataFrame reading (``auvlog.read_run``) the public API keeps;
- ``imports``: the imports alone (the RSS baseline).

Prints per run length: seconds, ratio to ``bare`` (``replay``: to ``bare_all``), peak RSS
(MB); then MB per hour = (peak at the longer run - peak at the shorter) / (hours between),
and the load average. Usage: ``python bench/bench_longrun.py [--hours 1 3] [--repeat R]
[--cases imports bare_all replay]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.longrun import cache_for, ensure_run  # noqa: E402

CHILD = r"""
import json, os, resource, sys, time, warnings
warnings.simplefilter("ignore")
what, run, tmp = sys.argv[1], sys.argv[2], sys.argv[3]
from auvlog.mcaplog import RAW_TOPICS
from auvlog.replay.metrics.inputs import TOPICS
import auvlog.mcaplog, auvlog.replay.metrics, auvlog.replay.metrics.stream, mcap.reader
import auvlog.replay.rerun_export
t0 = time.perf_counter()
n = 0
if what in ("bare", "bare_all"):
    for f in ("plant.mcap", "controller.mcap"):
        with open(f"{run}/{f}", "rb") as fh:
            r = mcap.reader.make_reader(fh)
            if what == "bare":
                topics = list(TOPICS)
            else:
                topics = [c.topic for c in r.get_summary().channels.values()
                          if c.topic not in RAW_TOPICS]
            for _ in r.iter_messages(topics=topics):
                n += 1
elif what == "metrics":
    n = len(auvlog.replay.metrics.stream.compute_stream(run).values)
elif what == "metrics_whole":
    n = len(auvlog.replay.metrics.compute(run).values)
elif what == "replay":
    res = auvlog.replay.rerun_export.replay([run], rrd=f"{tmp}/replay.rrd")
    n = sum(res.counts.values())
dt = time.perf_counter() - t0
print(json.dumps({"s": dt, "n": n,
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

CASES = ("imports", "bare", "bare_all", "metrics", "replay")
BASE = {"metrics": "bare", "metrics_whole": "bare", "replay": "bare_all"}


def measure(what: str, run: Path) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = subprocess.run([sys.executable, "-c", CHILD, what, str(run), tmp], cwd=ROOT,
                             capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hours", type=float, nargs=2, default=[1.0, 3.0],
                    help="the two run lengths (h; default 1 3)")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--whole", action="store_true",
                    help="also the whole-frame metrics (auvlog.replay.metrics.compute)")
    ap.add_argument("--cases", nargs="+", choices=(*CASES, "metrics_whole"),
                    help="only these cases (a ratio needs its base case: bare, bare_all)")
    args = ap.parse_args(argv)
    cases = tuple(args.cases) if args.cases else (
        (*CASES, "metrics_whole") if args.whole else CASES)
    runs = {h: ensure_run(cache_for(h), h) for h in args.hours}
    best: dict[tuple[float, str], dict] = {}
    loads = []
    for _ in range(args.repeat):
        for what in cases:  # both lengths of a case one after the other: same load
            for h, run in runs.items():
                r = measure(what, run)
                b = best.setdefault((h, what), r)
                b["s"] = min(b["s"], r["s"])
                b["rss_mb"] = max(b["rss_mb"], r["rss_mb"])
                loads.append(os.getloadavg()[0])
    for h, run in runs.items():
        size = sum((run / f).stat().st_size for f in ("plant.mcap", "controller.mcap")) / 1e6
        print(f"\n{h:g} h run: {run} ({size:.0f} MB of MCAP)")
        print(f"{'case':14s} {'s':>8s} {'/base':>6s} {'base':>9s} {'peak MB':>8s} {'items':>9s}")
        for what in cases:
            b = best[(h, what)]
            base = BASE.get(what) if BASE.get(what) in cases else None
            ratio = f"{b['s'] / best[(h, base)]['s']:6.2f}" if base else f"{'':6s}"
            print(f"{what:14s} {b['s']:8.2f} {ratio} {base or '':>9s} {b['rss_mb']:8.0f} "
                  f"{b['n']:9d}")
    lo, hi = sorted(args.hours)
    print(f"\nmemory per hour of run (peak RSS at {hi:g} h - at {lo:g} h) / {hi - lo:g} h:")
    for what in cases:
        slope = (best[(hi, what)]["rss_mb"] - best[(lo, what)]["rss_mb"]) / (hi - lo)
        print(f"  {what:14s} {slope:7.1f} MB/h")
    print(f"load average (1 min) during the rounds: {min(loads):.1f}-{max(loads):.1f} "
          f"on {os.cpu_count()} CPUs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
