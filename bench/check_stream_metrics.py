"""Check: ``auvlog metrics`` read chunk by chunk
(:func:`auvlog.replay.metrics.stream.compute_stream`) gives the same JSON, byte for byte, as
the whole-frame reading (:func:`auvlog.replay.metrics.compute`) on the given run folders
(e.g. one SIL run of every built-in scenario, the 1 h run).

Usage: ``python bench/check_stream_metrics.py RUN [RUN ...]``; prints one line per run and
exits 1 when any differs (naming the metrics that do).
"""

from __future__ import annotations

import sys
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from auvlog.replay.metrics import compute, format_metrics  # noqa: E402
from auvlog.replay.metrics.stream import compute_stream  # noqa: E402


def check(run: str) -> bool:
    t0 = time.perf_counter()
    a = compute(run)
    t1 = time.perf_counter()
    b = compute_stream(run)
    t2 = time.perf_counter()
    same = (format_metrics([a], "json", per_leg=True) == format_metrics([b], "json",
                                                                         per_leg=True)
            and a.warnings == b.warnings and a.info == b.info)
    print(f"{run}: {'identical' if same else 'DIFFERENT'} ({len(a.flat(True))} values; "
          f"whole {t1 - t0:.2f} s, streamed {t2 - t1:.2f} s)", flush=True)
    if not same:
        fa, fb = a.flat(True), b.flat(True)
        for k in sorted(set(fa) | set(fb)):
            if repr(fa.get(k)) != repr(fb.get(k)):
                print(f"  {k}: {fa.get(k)!r} != {fb.get(k)!r}")
    return same


def main(argv: list[str]) -> int:
    warnings.simplefilter("ignore")
    if not argv:
        print(__doc__.splitlines()[-2], file=sys.stderr)
        return 2
    return 0 if all([check(r) for r in argv]) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
