"""Replay finished (or crashed) SIL runs to Rerun: an ``.rrd`` file and/or a live viewer.

Both MCAP files of a run are read with :func:`auvlog.mcaplog.read_run` and lined up on sim
time (the ``t_sim_s`` index; both files share ``run_epoch_ns``). Every series goes to Rerun
through one ``send_columns`` call per entity (never a loop of ``rr.log`` per sample); the
static map furniture (track lines, waypoints, watch circles, trajectory, current) is logged
once as static data. A default blueprint (see :mod:`auvlog.replay.blueprint`) comes with the data.

Timelines: ``sim_time`` (duration, s since the run's start; all runs of a comparison share
it) and ``wall_time`` (timestamp, from each message's ``wall_time_ns``; the wall clock of
the events for the event log).

Entity tree: every run lives under ``/runs/<label>/`` (label: the run folder's name, made
unique), so several runs go side by side in one recording. See ``docs/replay.md``.

The work is split by concept: :mod:`auvlog.replay.runs` (run folders, labels, checks),
:mod:`auvlog.replay.batches` (frames to column batches), :mod:`auvlog.replay.map_panel` and
:mod:`auvlog.replay.panels` (what each panel shows; ``_RunBuilder``), :mod:`auvlog.replay.sinks`
(where the recording goes). This module keeps the drivers and re-exports the names other code
imports from it.

Map frame and angle units: see :mod:`auvlog.replay.map_panel` and :mod:`auvlog.replay.panels`.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import rerun as rr

from auvlog.addresses import LOOPBACK
from auvlog.progress import Progress
from auvlog.replay.batches import (  # noqa: F401  (re-exported)
    RGB,
    SIM_TIME,
    WALL_TIME,
    Batch,
    BatchWriter,
    Topics,
    _cat,
    _Pending,
    _rows,
    _shade,
    _t,
    _wall,
)
from auvlog.replay.blueprint import RunPanels, build_blueprint
from auvlog.replay.map_panel import HEADING_TRAJ_COLOR, MODE_COLORS  # noqa: F401  (re-exported)
from auvlog.replay.overview import log_pictures
from auvlog.replay.panels import LOG_LEVELS, _RunBuilder  # noqa: F401  (re-exported)
from auvlog.replay.runs import (  # noqa: F401  (re-exported)
    ReplayRun,
    _manifest,
    _safe_part,
    check_run_folder,
    load_run,
    load_runs,
    run_labels,
)
from auvlog.replay.sinks import (  # noqa: F401  (re-exported)
    APP_ID,
    WebServer,
    _rerun_executable,
    check_display,
    new_recording,
    open_sinks,
    send_header,
)
from auvlog.replay.streaming import prepare_run, stream_run

_load_runs = load_runs  # the name before the split

__all__ = [
    "APP_ID",
    "SIM_TIME",
    "WALL_TIME",
    "ReplayResult",
    "ReplayRun",
    "load_run",
    "replay",
    "run_labels",
    "write_rrd",
]

DEFAULT_RRD_NAME = "replay.rrd"
COMPARE_RRD_NAME = "replay-compare.rrd"

LONG_REPLAY_BYTES = 48 * 2**20
"""Total MCAP size from which :func:`replay` shows progress by default (``progress=None``)."""


@dataclass
class ReplayResult:
    """What :func:`replay` did: the .rrd written (if any), the viewer URL (if served),
    per-run entity sample counts, the reader's warnings, and the recording (keep it
    alive while serving)."""

    rrd: Path | None
    runs: list[RunPanels]
    counts: dict[str, int]
    warnings: list[str]
    recording: rr.RecordingStream | None = None
    viewer_url: str | None = None
    seconds: float = 0.0
    server: WebServer | None = None
    """The web viewer's server (``serve_web``): ``server.stop()`` when done serving."""


def default_rrd_path(run_dirs: Sequence[str | os.PathLike[str]]) -> Path:
    """RUN/replay.rrd for one run; FIRST_RUN/replay-compare.rrd for several."""
    first = Path(run_dirs[0])
    return first / (DEFAULT_RRD_NAME if len(run_dirs) == 1 else COMPARE_RRD_NAME)



def _build(runs: list[ReplayRun]) -> list[_RunBuilder]:
    """One builder per run, each fed the whole run (shaded by its place when several)."""
    builders = []
    for k, r in enumerate(runs):
        b = _RunBuilder(r, f"/runs/{r.label}", k, len(runs) > 1)
        b.build()
        builders.append(b)
    return builders


def _send(rec: rr.RecordingStream, builders: list[_RunBuilder],
          prog: Callable[[str], None]) -> dict[str, int]:
    """Send every builder's batches; returns the rows per entity of all runs."""
    counts: dict[str, int] = {}
    for k, b in enumerate(builders, 1):
        total = sum(x.rows for x in b.batches)
        prog(f"sending run {k}/{len(builders)} ({b.run.label}): {len(b.batches)} entities, "
             f"{total} rows")
        for batch in b.batches:
            batch.send(rec)
        counts.update(b.counts)
    return counts


def _stream(rec: rr.RecordingStream, runs: list[ReplayRun], prog: Callable[[str], None]
            ) -> tuple[list[RunPanels], dict[str, int]]:
    """Stream each run to ``rec`` (:mod:`auvlog.replay.streaming`), the header before the first
    rows and the blueprint after the last; returns the panels and rows per entity."""
    labels = [r.label for r in runs]
    name = labels[0] if len(labels) == 1 else " vs ".join(labels)

    def header(epoch: int | None) -> None:
        send_header(rec, name, epoch)

    counts: dict[str, int] = {}
    panels = []
    for k, r in enumerate(runs):
        prog(f"streaming run {k + 1}/{len(runs)}: {r.path}")
        # before the run's rows: the viewer ingests in file order (docs/replay.md)
        pictures = log_pictures(rec, r.path, f"/runs/{r.label}")
        b = stream_run(rec, r, k, len(runs) > 1, prog, header if k == 0 else None)
        counts.update(b.counts)
        panels.append(b.run_panels())
        panels[-1].pictures = pictures
    rec.send_blueprint(build_blueprint(panels), make_active=True, make_default=True)
    return panels, counts


def replay(run_dirs: Sequence[str | os.PathLike[str]], *, rrd: str | os.PathLike[str] | None = None,
           spawn: bool = False, serve_web: bool = False, connect: str | None = None,
           progress: bool | None = False, web_port: int = 9090, grpc_port: int = 9876,
           bind: str = LOOPBACK, progress_out: TextIO | None = None,
           on_loaded: Callable[[list[ReplayRun]], None] | None = None,
           stream: bool = True) -> ReplayResult:
    """Replay runs to an .rrd file and/or viewers; see the module docstring.

    ``stream`` (default): each run is read, converted and sent batch by batch
    (:mod:`auvlog.replay.streaming`; memory does not grow with the run, the blueprint goes last
    and ``on_loaded`` is told once everything is sent, with the reader's notes);
    ``stream=False``: each run read whole first (:func:`load_runs`), then sent.

    ``rrd``: file to write (written to a temporary name, renamed when complete).
    ``spawn``: start a native viewer and stream to it; ``connect``: stream to a running
    viewer at this gRPC URL (``rerun+http://host:port/proxy``); ``serve_web``: host a gRPC
    server on ``bind:grpc_port`` and the web viewer on ``web_port`` (the caller keeps the
    process, and ``result.recording``, alive). Raises the reader's errors for bad runs
    before anything is written. ``progress``: lines on stderr (None: only for long
    replays, at least ``LONG_REPLAY_BYTES`` of MCAP).
    """
    if not run_dirs:
        raise ValueError("no run folders given")
    if spawn:
        check_display()  # before reading anything
    t_start = time.perf_counter()
    size = sum(check_run_folder(p) for p in run_dirs)
    prog = Progress(size >= LONG_REPLAY_BYTES if progress is None else progress,
                    out=progress_out, stamp="replay").line
    if stream:
        runs = [prepare_run(p) for p in run_dirs]  # bad run records fail before any output
        for r, lab in zip(runs, run_labels([r.path for r in runs],
                                           [r.record.name for r in runs]), strict=True):
            r.label = lab
    else:
        runs = load_runs(run_dirs, prog)
        if on_loaded is not None:
            on_loaded(runs)
        builders = _build(runs)
        panels = [b.run_panels() for b in builders]
    labels = [r.label for r in runs]

    rec = new_recording()
    sinks = open_sinks(rec, rrd=rrd, spawn=spawn, connect=connect, grpc_port=grpc_port,
                       serve_web=serve_web, bind=bind, web_port=web_port)
    url = None if sinks.server is None else sinks.server.url
    if stream:
        panels, counts = _stream(rec, runs, prog)
        if on_loaded is not None:
            on_loaded(runs)
    else:
        rec.send_blueprint(build_blueprint(panels), make_active=True, make_default=True)
        send_header(rec, labels[0] if len(labels) == 1 else " vs ".join(labels),
                    runs[0].data.run_epoch_ns)
        counts = _send(rec, builders, prog)
    prog("flushing")
    rec.flush()
    if sinks.server is None:
        rec.disconnect()
    if sinks.out is not None:
        sinks.commit()
        prog(f"wrote {sinks.out} ({sinks.out.stat().st_size / 2**20:.1f} MiB)")
    all_warn = [w for r in runs for w in r.warnings]
    return ReplayResult(sinks.out, panels, counts, all_warn,
                        rec if sinks.server is not None else None, url,
                        time.perf_counter() - t_start, sinks.server)


def write_rrd(run_dirs: list[Path], out: Path, progress: bool = False) -> Path:
    """Replay ``run_dirs`` (one or several run folders, side by side) into the .rrd ``out``
    with the default blueprint; returns ``out``."""
    res = replay(run_dirs, rrd=out, progress=progress)
    assert res.rrd is not None
    return res.rrd
