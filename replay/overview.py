"""A picture overview of a run for the Rerun viewer (issue 30 item 7): the report's own
figures (:mod:`auvlog.replay.report`: heading, thesis figs 4-1/4-4/4-14; LOS/CTE mode,
active waypoint and cross-track error, figs 4-15/4-18) logged as static
``rr.Image`` (RGB pixels: an ``rr.EncodedImage`` PNG showed the web viewer's decoding
spinner long after the series were drawn), each shown by a 2D spatial view.

Why pictures: under software rendering (headless Chromium, SwiftShader) the web viewer
draws its time series views only after its renderer has compiled all of its GL
programs (about a minute), while a 2D view (the map) is drawn earlier; pictures logged
before the run's rows are drawn with the map (docs/replay.md, "How soon the web viewer
draws them"). The interactive series stay as they are, beside.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import rerun as rr

from auvlog.replay.metrics import RunMetrics, compute

__all__ = ["PICTURES", "log_pictures"]

#: Entity leaf under ``/runs/<label>/pictures/`` -> the report's figure that draws it.
PICTURES: dict[str, str] = {"heading": "plot_heading", "modes": "plot_modes"}


def _figures(r: RunMetrics) -> dict[str, np.ndarray]:
    """RGB pixels of the report's figures for ``r`` (those the run has data for)."""
    from PIL import Image

    from auvlog.replay import report

    out: dict[str, np.ndarray] = {}
    with tempfile.TemporaryDirectory(prefix="auvlog-pictures-") as tmp:
        for leaf, name in PICTURES.items():
            plot: Callable[[RunMetrics, Path], Path | None] = getattr(report, name)
            png = plot(r, Path(tmp) / f"{leaf}.png")
            if png is not None:
                out[leaf] = np.asarray(Image.open(png).convert("RGB"))
    return out


def log_pictures(rec: rr.RecordingStream, run_dir: Path, root: str) -> list[str]:
    """Log the run's overview pictures under ``root/pictures/`` (static); returns their
    entity paths (empty when the metrics cannot be computed: the replay goes on)."""
    try:
        figs = _figures(compute(run_dir))
    except (KeyError, ValueError, OSError):  # a run the metrics cannot read still replays
        return []
    paths = []
    for leaf, png in figs.items():
        path = f"{root}/pictures/{leaf}"
        rr.log(path, rr.Image(png), static=True, recording=rec)
        paths.append(path)
    return paths
