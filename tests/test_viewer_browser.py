"""The replay in a real browser (issue 30 item 7): the Rerun web viewer in headless
Chromium (software rendering, as on a machine without a GPU) opens a short recording and
its Steering tab is checked on the screenshot's pixels: the heading panel draws its
trace from the decimated overview (the recording is written without the full-rate
series' rows, ``bench_viewer.write(..., full_rate=False)``, so a panel that showed the
full-rate entity instead would stay empty), and the sigma panel, whose data span
[-0.6, 0.2] rad/s, labels at least 3 y ticks (the viewer alone labelled only "0" there,
and no line on the plot's edge: replay/blueprint.py ``nice_range``).

No SIL processes: a run folder written with the MCAP writer (tests/test_rerun_values.py),
replayed in process. Needs Debian's ``chromium`` and Playwright's Python package (``make
test`` installs both: the ``viewer-deps`` target and the ``test`` extra); skips, saying
so, without them. About 15-30 s, most of it the wasm viewer's start-up.
"""

from __future__ import annotations

import importlib.util
import io
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "docs" / "img"))
sys.path.insert(0, str(ROOT / "bench"))

from bench_viewer import TRACE_RGB, count_pixels, write  # noqa: E402
from make_screenshot import CHROMIUM, web_viewer_page  # noqa: E402

from tests.test_rerun_values import write_turning_run  # noqa: E402

pytestmark = pytest.mark.skipif(
    not Path(CHROMIUM).exists() or importlib.util.find_spec("playwright") is None,
    reason="needs Debian's chromium and Playwright's Python package (make test installs them)")

W, H = 1600, 1000
#: The Steering tab's 4 plots at W x H (Rerun 0.41, the default blueprint): plot k's
#: title bar starts at y = PLOT_Y0 + k * PLOT_DY; its y tick labels lie in the strip
#: x = LABEL_X of the right-hand pane (with the time cursor's line at the plot's left
#: edge), y = title + 8 .. title + 198 (measured on this test's screenshots: the title
#: text ends at + 6, the time axis labels start at + 200).
PLOT_Y0, PLOT_DY = 78, 227
LABEL_X = (643, 700)
#: Fewer trace pixels than this in a plot: its trace is not drawn.
MIN_TRACE_PX = 200
#: The heading picture's view (replay/overview.py), below the map in the left-hand
#: column (the run has no events): x, y ranges at W x H (Rerun 0.41, measured on this
#: test's screenshot: title bar at y = 752, the pane's right edge at x = 640).
PICTURE_X, PICTURE_Y = (0, 636), (770, 965)


def picture_px(img: np.ndarray) -> int:
    """Pixels of the heading picture's psi line: matplotlib's blue (31, 119, 180), blended
    with the white figure where the picture is scaled down (blue > 150, blue - red > 60)
    but at most half white (blue < 215: not the map's trajectory, (40, 170, 255), which
    runs through this box when the map fills the column)."""
    box = img[PICTURE_Y[0]:PICTURE_Y[1], PICTURE_X[0]:PICTURE_X[1]].astype(int)
    r, g, b = box[..., 0], box[..., 1], box[..., 2]
    return int(((b - r > 60) & (b > 150) & (b < 215) & (g < b)).sum())


def _band(img: np.ndarray, k: int) -> np.ndarray:
    y0 = PLOT_Y0 + k * PLOT_DY
    return img[y0 + 8:y0 + 198]


def y_labels(img: np.ndarray, k: int) -> int:
    """Text lines in plot k's y tick label strip: runs of rows holding dark grey pixels
    (the labels; the grid lines are light grey, the traces coloured) left of the time
    cursor's vertical line (dark in more than half the rows of its columns) and of the
    triangle on its top (6 px each side)."""
    strip = _band(img, k)[:, LABEL_X[0]:LABEL_X[1]].astype(int)
    dark = (strip.max(axis=2) < 150) & (np.ptp(strip, axis=2) < 40)
    line = np.flatnonzero(dark.mean(axis=0) > 0.5)
    if len(line):
        dark = dark[:, :max(int(line[0]) - 6, 1)]
    ys = np.flatnonzero(dark.any(axis=1))
    return int(len(ys) > 0) + int((np.diff(ys) > 4).sum())  # a label's rows: gaps < 4


def trace_px(img: np.ndarray, k: int) -> int:
    return count_pixels(_band(img, k)[:, LABEL_X[1]:], TRACE_RGB)


def test_steering_tab_draws_the_overview_and_labels_the_sigma_ticks(tmp_path, monkeypatch):
    from PIL import Image

    import auvlog.replay.batches as batches
    from auvlog.replay.rerun_export import replay

    # 2000 rows: an overview of 100 buckets (the default 1000 needs >= 8000 rows)
    monkeypatch.setattr(batches, "OVERVIEW_BUCKETS", 100)
    run = write_turning_run(tmp_path / "turning", n=2000)
    res = replay([run], rrd=tmp_path / "full.rrd")
    assert "/runs/turning/heading/psi_deg" in res.runs[0].overviews
    rrd, _calls = write(run, tmp_path / "replay.rrd", overview=True, full_rate=False)
    img = np.zeros((H, W, 3), np.uint8)
    with web_viewer_page(rrd, width=W, height=H) as (page, url):
        page.goto(url, wait_until="load", timeout=180_000)
        end = time.monotonic() + 150.0  # a bound, not a speed check: drawn in seconds
        while time.monotonic() < end:
            shot = page.screenshot(timeout=180_000)
            img = np.asarray(Image.open(io.BytesIO(shot)).convert("RGB"))
            if (trace_px(img, 0) >= MIN_TRACE_PX and y_labels(img, 3) >= 3
                    and picture_px(img) >= MIN_TRACE_PX):
                break
            time.sleep(2.0)
    Image.fromarray(img).save(tmp_path / "steering.png")  # kept by pytest for a look
    assert trace_px(img, 0) >= MIN_TRACE_PX, tmp_path / "steering.png"
    assert y_labels(img, 3) >= 3, tmp_path / "steering.png"
    # the overview picture beside the series (replay/overview.py) shows the heading
    assert picture_px(img) >= MIN_TRACE_PX, (picture_px(img), tmp_path / "steering.png")
