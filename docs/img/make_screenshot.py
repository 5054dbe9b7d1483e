"""Regenerate docs/img/replay-rectangle.png: the replay of the rounded-rectangle mission
in the Rerun web viewer, rendered by headless Chromium.

    .venv/bin/python docs/img/make_screenshot.py [--run RUN] [--out PNG]

Needs Debian's ``chromium`` (``make viewer-deps``, or ``apt-get install -y chromium``)
and Playwright's Python package in the venv (the ``test`` extra, or ``pip install
playwright``; no ``playwright install``: the system Chromium is used). Steps, as in
/work/shared/notes/rerun-in-a-browser.md:

1. a real SIL run of ``fig4-17-waypoints-rectangle`` (``auvlog sil``), unless ``--run``;
2. ``auvlog.replay.rerun_export.write_rrd`` -> ``auvlog.replay.rrd`` with the default blueprint;
3. ``rerun --serve-web`` serves it on loopback (HOME = a scratch folder, analytics off);
4. Chromium (software rendering, swiftshader) opens the viewer URL, waits until the
   wasm viewer is up (polls for its canvas, then waits a fixed settle time), and saves
   a 1600x1000 screenshot.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from urllib.parse import quote

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-background-networking", "--disable-component-update",
    "--disable-sync", "--no-first-run", "--disable-quic", "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist",
]


TIME_BAR_X = (0.184, 0.871)
TIME_BAR_Y = 0.985


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait_port(port: int, timeout: float = 30.0) -> None:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.2)
    raise RuntimeError(f"nothing listens on 127.0.0.1:{port}")


def make_run(out: Path) -> Path:
    """A real SIL run of the rounded-rectangle mission (about 20-40 s)."""
    subprocess.run([sys.executable, "-m", "auvlog.cli", "sil", "fig4-17-waypoints-rectangle",
                    "--out", str(out), "--quiet"], check=True, cwd=ROOT)
    return out


@contextlib.contextmanager
def web_viewer_page(rrd: Path, *, width: int = 1600, height: int = 1000,
                    extra_args: tuple[str, ...] = ()) -> Iterator[tuple[Any, str]]:
    """``rrd`` served by ``rerun --serve-web`` on loopback (a scratch HOME, analytics off)
    and a headless Chromium page: yields the Playwright page and the viewer's URL (the
    caller opens it, and times from there); the server and the browser end with the
    block (bench/bench_viewer.py too). ``extra_args``: more Chromium flags."""
    from playwright.sync_api import sync_playwright

    from auvlog.sim.processes.launcher import end_process

    rerun = str(Path(sys.executable).parent / "rerun")
    web_port, grpc_port = _free_port(), _free_port()
    with tempfile.TemporaryDirectory(prefix="rerun-home-") as home:
        env = {**os.environ, "HOME": home, "XDG_CONFIG_HOME": f"{home}/.config",
               "XDG_DATA_HOME": f"{home}/.local/share", "XDG_CACHE_HOME": f"{home}/.cache"}
        subprocess.run([rerun, "analytics", "disable"], env=env, check=False,
                       capture_output=True, timeout=60)
        # its own process group: the `rerun` entry point is a wrapper whose child is the
        # server binary, and both must end with the block
        server = subprocess.Popen(
            [rerun, "--serve-web", "--bind", "127.0.0.1", "--web-viewer-port", str(web_port),
             "--port", str(grpc_port), str(rrd)],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
            start_new_session=True)
        try:
            _wait_port(web_port)
            _wait_port(grpc_port)
            proxy = f"rerun+http://127.0.0.1:{grpc_port}/proxy"
            url = f"http://127.0.0.1:{web_port}/?url={quote(proxy, safe='')}"
            with sync_playwright() as pw:
                browser = pw.chromium.launch(executable_path=CHROMIUM, headless=True,
                                             args=[*CHROMIUM_ARGS, *extra_args])
                page = browser.new_page(viewport={"width": width, "height": height})
                try:
                    yield page, url
                finally:
                    browser.close()
        finally:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(server.pid, signal.SIGTERM)
            end_process(server)


def screenshot(rrd: Path, png: Path, *, width: int = 1600, height: int = 1000,
               settle_s: float = 25.0, timeout_s: float = 180.0,
               cursor: float | None = None) -> None:
    """Serve ``rrd`` with the Rerun web viewer and screenshot it in headless Chromium."""
    with web_viewer_page(rrd, width=width, height=height) as (page, url):
        page.goto(url, wait_until="load", timeout=timeout_s * 1000)
        page.wait_for_selector("canvas", timeout=timeout_s * 1000)
        t_end = time.monotonic() + timeout_s
        # the wasm viewer first shows a loading text; wait until it is gone
        while time.monotonic() < t_end:
            text = page.inner_text("body") if page.query_selector("body") else ""
            if "Loading" not in text:
                break
            time.sleep(1.0)
        time.sleep(settle_s)
        if cursor is not None:
            # click on the time bar of the collapsed time panel (Rerun 0.41 at this
            # window size: it spans x = 18.4 % .. 87.1 %, y = 98.5 %)
            x = width * (TIME_BAR_X[0] + cursor * (TIME_BAR_X[1] - TIME_BAR_X[0]))
            page.mouse.click(x, height * TIME_BAR_Y)
            time.sleep(5.0)
        png.parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(png))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, help="an existing rectangle run folder (default: new)")
    ap.add_argument("--out", type=Path, default=ROOT / "docs/img/replay-rectangle.png")
    ap.add_argument("--settle", type=float, default=25.0,
                    help="seconds to wait after the viewer is up (default 25)")
    ap.add_argument("--cursor", type=float, default=0.56,
                    help="where to put the time cursor, as a fraction of the run (default "
                         "0.56: the vehicle on the south leg); negative: leave it at 0")
    args = ap.parse_args(argv)
    from auvlog.replay.rerun_export import write_rrd

    with tempfile.TemporaryDirectory(prefix="auvlog-shot-") as tmp:
        run = args.run or make_run(Path(tmp) / "rect")
        rrd = write_rrd([run], Path(tmp) / "replay.rrd")
        t0 = time.monotonic()
        cursor = args.cursor if args.cursor >= 0 else None
        screenshot(rrd, args.out, settle_s=args.settle, cursor=cursor)
        print(f"wrote {args.out} ({time.monotonic() - t0:.0f} s in the browser)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
