"""How soon the Rerun web viewer fills a replay's panels (issue 30 item 7), in a real
browser: headless Chromium, software rendering, on this machine.

    .venv/bin/python bench/bench_viewer.py [--run RUN] [--window 120] [--repeat 2] [--check]

For one run (default: a new SIL run of ``fig4-17-waypoints-rectangle``, 533 s) it writes
two recordings in the same invocation, the same data and blueprint layout but for what
the time series panels show:

* ``overview``: what ``auvlog replay`` writes: each panel shows the series' decimated
  overview (min/max of ``OVERVIEW_BUCKETS`` buckets, at most 2,000 rows a series); the
  full-rate series are in the recording, hidden in the same views;
* ``full-rate``: as before (each panel draws the full-rate series; the overview
  switched off), in ``send_columns`` calls of ``CHUNK_ROWS`` rows;
* ``no-full-rate`` (``--floor``): the overview layout without the full-rate series' rows
  (map, vehicle, events as before): what the viewer's ingestion of those rows costs;
* ``tiny`` (``--floor``): the same views of the same run with an overview of
  ``TINY_BUCKETS`` buckets and no full-rate rows (2.8 MB for the rectangle, most of it the
  map and the vehicle arrows): the floor, what the web viewer needs to draw these views
  at all. The other layouts are reported against it (seconds more, ratio), measured in
  the same invocation, alternated.

Each is served with ``rerun --serve-web`` on loopback and opened in Chromium (recipe
and flags: ``docs/img/make_screenshot.py``, notes/rerun-in-a-browser.md); a screenshot
every ``--poll`` s counts the pixels of the time series' trace colours in the right-hand
pane, and of the map's track on the left. Reported per recording: seconds from page
load to the map drawn, to the time series drawn (90 % of the most trace pixels seen), the
difference (time series after the map), and the ratio of the two layouts' differences.
A time is when the screenshot showing it came back (a screenshot waits for the page's
next frame, seconds on a loaded host). From the page's console: when the app started and
how many GL programs the viewer linked (its renderer's pipelines, compiled on first use:
WGSL to GLSL in the wasm, then ANGLE and SwiftShader) and when the last one was linked.
``--repeat`` alternates the layouts (A B A B ...) so both see the same spells of load.

Variants of the page, for every layout of the invocation (to find where the time goes):
``--views series`` (the time series tabs alone, no map, no event log) or ``one`` (the
heading panel alone); ``--webgpu`` (Chromium's WebGPU on SwiftShader and the viewer's
``?renderer=webgpu``); ``--quiet-console`` (the page's console.debug/log made no-ops: the
viewer logs at debug level, about 11,000 messages while it starts, each sent to
Playwright; the GL programs are then not counted).

Target (chosen before measuring the overview, from what a user waits for): the time
series drawn at most ``LIMIT_S`` = 10 s after the map. The map says the viewer is up
(its wasm start-up is the browser's, not the recording's: 7 s at load 3); a
reader then looks at the plots beside it, and about 10 s is how long a wait without
feedback holds attention before a panel looks broken. ``--check`` exits 1 when the
overview layout misses it (median over the repeats). Needs Debian's chromium and
Playwright's Python package (``make viewer-deps``; the ``test`` extra). Ends a
recording's window early once its series have been drawn and unchanged for 3 shots.
"""

from __future__ import annotations

import argparse
import io
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "docs" / "img"))

#: Time series drawn at most this long after the map (s).
LIMIT_S = 10.0
#: Fewer trace pixels than this on the right-hand pane: no time series drawn.
MIN_TRACE_PX = 1000
#: Trace colours of the Steering tab (heading psi / command, rudder parts, sigma).
TRACE_RGB = ((31, 119, 255), (255, 127, 14), (23, 190, 207))
#: Buckets of the ``tiny`` floor's overview (the default is ``OVERVIEW_BUCKETS``).
TINY_BUCKETS = 50
#: The map pane's track colour (the planned path is grey; the trajectory by mode).
MAP_RGB = ((255, 140, 20), (31, 119, 255))


def count_pixels(img: np.ndarray, colours: tuple[tuple[int, int, int], ...]) -> int:
    """Pixels of ``img`` within 40 (sum of |R|, |G|, |B| differences) of any of ``colours``."""
    n = 0
    for c in colours:
        n += int((np.abs(img.astype(int) - np.array(c)).sum(axis=2) < 40).sum())
    return n


#: ``--webgpu``: the flag that gives Chromium 156 a WebGPU adapter (SwiftShader) here.
WEBGPU_ARGS = ("--enable-unsafe-webgpu",)
#: ``--quiet-console``: console.debug/log dropped but the page's own "App started."
QUIET_CONSOLE = ("(() => { const keep = console.debug.bind(console); console.log = () => {};"
                 " console.debug = (...a) => { if (String(a[0]).includes('App started'))"
                 " keep(...a); }; })();")


def measure(rrd: Path, window_s: float, poll_s: float, png: Path | None = None,
            width: int = 1600, height: int = 1000, webgpu: bool = False,
            quiet_console: bool = False) -> dict[str, float]:
    """Serve ``rrd``, open it, screenshot every ``poll_s``: seconds to map / series (the
    last screenshot saved as ``png``); ``webgpu``, ``quiet_console``: the variants."""
    from make_screenshot import web_viewer_page
    from PIL import Image

    shots: list[tuple[float, int, int]] = []
    console: list[tuple[float, str]] = []
    with web_viewer_page(rrd, width=width, height=height,
                         extra_args=WEBGPU_ARGS if webgpu else ()) as (page, url):
        t0 = time.monotonic()
        page.on("console", lambda m: console.append((time.monotonic() - t0, m.text[:80])))
        if quiet_console:
            page.add_init_script(QUIET_CONSOLE)
        page.goto(url + ("&renderer=webgpu" if webgpu else ""), wait_until="load",
                  timeout=window_s * 1000)
        while time.monotonic() - t0 < window_s:
            shot = page.screenshot(timeout=180_000)  # a loaded host: seconds each
            now = time.monotonic() - t0  # the frame it shows is about this late
            img = np.asarray(Image.open(io.BytesIO(shot)).convert("RGB"))
            split = int(0.42 * img.shape[1])
            shots.append((now, count_pixels(img[:, :split], MAP_RGB),
                          count_pixels(img[60:, split:], TRACE_RGB)))
            last = [s[2] for s in shots[-3:]]
            if len(last) == 3 and min(last) >= MIN_TRACE_PX and max(last) <= 1.02 * min(last):
                break  # drawn, and unchanged for 3 shots
            time.sleep(poll_s)
        if png is not None:
            png.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(png), timeout=180_000)
    t = np.array([s[0] for s in shots])
    mp, ts = np.array([s[1] for s in shots]), np.array([s[2] for s in shots])
    t_map = float(t[np.argmax(mp >= 0.9 * mp.max())]) if mp.max() else float("nan")
    drawn = ts.max() >= MIN_TRACE_PX
    t_series = float(t[np.argmax(ts >= 0.9 * ts.max())]) if drawn else float("nan")
    links = [c[0] for c in console if "Linked program" in c[1]]
    app = next((c[0] for c in console if "App started" in c[1]), float("nan"))
    return {"map_s": t_map, "series_s": t_series, "after_map_s": t_series - t_map,
            "series_px": float(ts.max()), "map_px": float(mp.max()), "shots": len(shots),
            "app_s": app, "programs": float(len(links)),
            "last_program_s": links[-1] if links else float("nan")}


def views_blueprint(views: str) -> Any:
    """``build_blueprint`` for ``--views``: ``all`` (the default blueprint), ``series``
    (its time series tabs alone) or ``one`` (its first panel alone)."""
    import rerun.blueprint as rrb

    from auvlog.replay import blueprint as bp
    from auvlog.replay.batches import SIM_TIME

    def build(runs: Any) -> Any:
        tabs = bp._tabs(runs)
        view = tabs if views == "series" else tabs.contents[0].contents[0]
        return rrb.Blueprint(view, rrb.BlueprintPanel(state="collapsed"),
                             rrb.SelectionPanel(state="collapsed"),
                             rrb.TimePanel(state="collapsed", timeline=SIM_TIME,
                                           play_state="paused"),
                             auto_layout=False, auto_views=False)

    return bp.build_blueprint if views == "all" else build


def write(run: Path, out: Path, overview: bool, full_rate: bool = True,
          buckets: int | None = None, views: str = "all") -> tuple[Path, int]:
    """The recording of ``run`` (with the ``overview`` or full-rate only; without the
    full-rate series' rows unless ``full_rate``; an overview of ``buckets`` buckets if
    given; the blueprint of ``views``) and its number of send_columns calls."""
    import auvlog.replay.batches as batches
    import auvlog.replay.rerun_export as rerun_export
    import auvlog.replay.streaming as streaming
    from auvlog.replay.batches import Batch, overview_bucket_s
    from auvlog.replay.blueprint import TIME_SERIES
    from auvlog.replay.rerun_export import write_rrd

    calls = 0
    real_send = Batch.send

    series = {s.key for s in TIME_SERIES}

    def counting(self: Batch, rec: object) -> None:
        nonlocal calls
        if not full_rate and self.path.split("/")[3] in series:
            return  # a full-rate series (the overview is under /runs/<label>/overview/)
        calls += int(self.columns is not None and self.rows > 0)
        real_send(self, rec)  # type: ignore[arg-type]

    if not overview:
        streaming.overview_bucket_s = lambda *_a: 0.0  # type: ignore[assignment]
    Batch.send = counting  # type: ignore[method-assign]
    default_buckets, default_build = batches.OVERVIEW_BUCKETS, rerun_export.build_blueprint
    batches.OVERVIEW_BUCKETS = buckets or default_buckets
    rerun_export.build_blueprint = views_blueprint(views)
    try:
        return write_rrd([run], out), calls
    finally:
        Batch.send = real_send  # type: ignore[method-assign]
        streaming.overview_bucket_s = overview_bucket_s
        batches.OVERVIEW_BUCKETS = default_buckets
        rerun_export.build_blueprint = default_build


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, help="a rectangle run folder (default: a new one)")
    ap.add_argument("--window", type=float, default=120.0, help="seconds per recording")
    ap.add_argument("--poll", type=float, default=3.0, help="seconds between screenshots")
    ap.add_argument("--repeat", type=int, default=1, help="rounds of the layouts")
    ap.add_argument("--floor", action="store_true", help="also the layout without the "
                    "full-rate series' rows, and the tiny floor")
    ap.add_argument("--views", choices=("all", "series", "one"), default="all",
                    help="the page's views: the default blueprint, its time series tabs "
                    "alone, or its heading panel alone")
    ap.add_argument("--webgpu", action="store_true", help="WebGPU instead of WebGL")
    ap.add_argument("--quiet-console", action="store_true",
                    help="the page's console.debug/log made no-ops")
    ap.add_argument("--shots", type=Path, help="folder for the last screenshot of each")
    ap.add_argument("--check", action="store_true", help=f"exit 1 unless the overview "
                    f"layout's series are drawn within {LIMIT_S:g} s of the map")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="auvlog-viewer-") as tmp:
        run = args.run
        if run is None:
            run = Path(tmp) / "rect"
            subprocess.run([sys.executable, "-m", "auvlog.cli", "sil",
                            "fig4-17-waypoints-rectangle", "--out", str(run), "--quiet"],
                           check=True)
        layouts = {"overview": (True, True, None), "full-rate": (False, True, None)}
        if args.floor:
            layouts["no-full-rate"] = (True, False, None)
            layouts["tiny"] = (True, False, TINY_BUCKETS)
        res: dict[str, list[dict[str, float]]] = {name: [] for name in layouts}
        for k in range(args.repeat):
            for name, (overview, full_rate, buckets) in layouts.items():
                rrd, calls = write(run, Path(tmp) / f"{name}.rrd", overview, full_rate, buckets,
                                   args.views)
                png = args.shots / f"{name}-{k}.png" if args.shots else None
                r = measure(rrd, args.window, args.poll, png, webgpu=args.webgpu,
                            quiet_console=args.quiet_console)
                r["send_columns"] = calls
                res[name].append(r)
                print(f"{name:12s} #{k}: {calls} send_columns, {rrd.stat().st_size / 1e6:.1f} "
                      f"MB; map drawn {r['map_s']:.0f} s, time series drawn "
                      f"{r['series_s']:.0f} s ({r['after_map_s']:+.0f} s after the map; "
                      f"{r['series_px']:.0f} trace px); app started {r['app_s']:.0f} s, "
                      f"{r['programs']:.0f} GL programs, the last {r['last_program_s']:.0f} s; "
                      f"load {os.getloadavg()[0]:.1f}", flush=True)
        med = {n: float(np.median([r["after_map_s"] for r in rs])) for n, rs in res.items()}
        a, b = med["overview"], med["full-rate"]
        print(f"time series after the map (median of {args.repeat}): overview / full-rate = "
              f"{a:.0f} / {b:.0f} s (ratio {a / b if b else float('nan'):.2f}); limit "
              f"{LIMIT_S:g} s; {time.strftime('%Y-%m-%d %H:%M')}, load "
              f"{os.getloadavg()[0]:.1f}")
        if "tiny" in res:
            fl = float(np.median([r["series_s"] for r in res["tiny"]]))
            for n, rs in res.items():
                m = float(np.median([r["series_s"] for r in rs]))
                print(f"  {n:12s} time series drawn {m:.0f} s after the page opened: "
                      f"{m - fl:+.0f} s, x{m / fl:.2f} the tiny floor's {fl:.0f} s")
    if args.check and not a <= LIMIT_S:
        print(f"FAIL: the time series are drawn {a:.0f} s after the map (limit {LIMIT_S:g} s)")
        return 1
    return 0

if __name__ == "__main__":
    sys.exit(main())
