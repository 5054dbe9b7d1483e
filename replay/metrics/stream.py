"""The metrics of a run computed as its MCAP files are read, chunk by chunk: memory that
does not grow with the length of the run.

:func:`compute_stream` (what ``auvlog metrics`` runs) reads the two files of a run folder
together (:class:`auvlog.mcaplog.stream.McapStream`, merged by time), cuts what it has read
into windows of t_sim_s that both files have passed (a window's rows of every topic meet
their partners of the same time: the plant's state and the controller's command, guidance
and estimate), and feeds each window to :class:`~auvlog.replay.metrics.run.RunStats`, whose
reductions are exact whatever the cut points (:mod:`auvlog.replay.metrics.accumulate`): the
values are those of :func:`~auvlog.replay.metrics.compute` (all frames at once), bit for bit.
What it holds is a window or two of rows, the few rows of the rare topics (events, mission,
link counters) and what the reductions keep: order statistics go to a temporary file past
:data:`~auvlog.replay.metrics.accumulate.SPILL_VALUES` values.

Three things are known only at the end of the files, and the first pass assumes them: the
mission flown (the last ``/controller/mission`` row: the first pass uses the latest one it
has read when the guidance starts), the parameter changes (each splits a heading segment;
the first pass applies one as it is read, before the samples of its time), and the common
span of the two files (a file cut short: the first pass reads all rows). When the end says
otherwise (a mission uploaded during the run, a file cut short), the files are read again
knowing it (:class:`Knowns`); rows out of time order make it compute from whole frames.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from auvlog.mcaplog import RUN_FILES, external_controller
from auvlog.mcaplog.stream import merge_run, open_run
from auvlog.record import RunRecord, read_record
from auvlog.replay.metrics.catalogue import MetricOptions
from auvlog.replay.metrics.inputs import TOPICS, RunInputs, mission_waypoints
from auvlog.replay.metrics.run import (
    LAST_ROWS,
    SPAN_TOPICS,
    RunMetrics,
    RunStats,
    common_end,
    compute,
    note_end,
    step_guess,
)

__all__ = ["MARGIN_S", "Knowns", "compute_stream"]

#: Sim time (s) held back behind what both files have reached before a window is cut: rows
#: of one time are written by the two processes at slightly different log times.
MARGIN_S = 1.0
#: Topics read in windows (the others: the last row, or every row of a rare topic).
WINDOWED = ("/plant/state", "/plant/latency", "/controller/command", "/controller/guidance",
            "/controller/estimate", "/controller/internals")


@dataclass
class Knowns:
    """What the end of the files told a pass (see the module docstring)."""

    waypoints: np.ndarray | None = None
    events: pd.DataFrame | None = None
    t_end: float = math.inf


class _UnorderedError(Exception):
    """Rows came out of time order: the windows cannot be cut."""


@dataclass
class _Pass:
    """One reading of the files: what it fed, and what the end of the files said."""

    stats: RunStats
    inputs: RunInputs  # its warnings: the reader's notes and the span's
    knowns: Knowns
    last_rows: dict[str, pd.DataFrame | None] = field(default_factory=dict)
    consistent: bool = True


def compute_stream(run_dir: str | os.PathLike[str], opts: MetricOptions = MetricOptions()
                   ) -> RunMetrics:
    """:func:`auvlog.replay.metrics.compute` of a run read chunk by chunk (module
    docstring): the same values, memory that does not grow with the run. Raises what
    :func:`~auvlog.replay.metrics.load_run` raises."""
    path = Path(run_dir)
    files = RUN_FILES[:1] if external_controller(path) else RUN_FILES
    open_run(path, TOPICS, files=files)  # a missing file is named before anything is read
    rec = read_record(path)
    knowns: Knowns | None = None
    for _ in range(2):
        try:
            p = _read(path, files, rec, opts, knowns)
        except _UnorderedError:
            break
        if p.consistent:
            return p.stats.result(p.inputs, p.inputs.warnings, p.last_rows)
        knowns = p.knowns
    return compute(path, opts)


def _read(path: Path, files: Sequence[str], rec: RunRecord, opts: MetricOptions,
          known: Knowns | None) -> _Pass:
    """One pass over the files (``known``: what an earlier pass found at the end)."""
    streams = open_run(path, TOPICS, files=files)
    external = len(files) == 1
    stats = RunStats(rec, opts, external=external)
    if known is not None:
        stats.set_waypoints(known.waypoints)
        if known.events is not None:
            stats.add_events(known.events)
    t_end = known.t_end if known is not None else math.inf
    cut = _Cutter(stats, t_end)
    mission = None
    events: list[pd.DataFrame] = []
    last_rows: dict[str, pd.DataFrame | None] = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # they are returned, and reported once by the caller
        for frames, frontier in merge_run(streams):
            for topic, df in frames.items():
                if topic in LAST_ROWS:
                    last_rows[topic] = df.iloc[-1:]
                elif topic == "/controller/mission":
                    mission = df.iloc[-1:]
                elif topic == "/controller/events":
                    events.append(df)
                    if known is None:
                        stats.add_events(df)
                elif topic in WINDOWED:
                    cut.keep(topic, df)
            if known is None and not stats.waypoints_set and "/controller/guidance" in frames:
                stats.set_waypoints(mission_waypoints(rec, mission))
            cut.window(frontier - MARGIN_S)
        cut.window(math.inf)
    ev = pd.concat(events) if events else None
    wp = mission_waypoints(rec, mission)
    t_end2, note = common_end(cut.ends, step_guess(np.concatenate(cut.first_states)
                                                   if cut.first_states else []))
    knowns = Knowns(wp, ev, t_end2)
    same_wp = (wp is None and stats.wp is None) or (
        wp is not None and stats.wp is not None and np.array_equal(wp, stats.wp))
    consistent = known is not None or (
        same_wp and not stats.late_change and not math.isfinite(t_end2))
    notes = [w for s in streams for w in s.warnings] + stats.notes_before()
    if note:
        notes.append(note)
    complete = {s.path.name: s.complete for s in streams}
    damaged = [s.path.name for s in streams if s.damaged]
    inputs = RunInputs(path, {}, rec, rec.mode, notes, complete, damaged)
    return _Pass(stats, inputs, knowns, last_rows, consistent)


def _cut_between(ts: np.ndarray, upto: float) -> float | None:
    """A cut at or before ``upto`` (s) that no pair of rows of one step straddles: midway
    between two plant states, or ``upto`` itself when no plant state is within 1 ms of it;
    None when there is none yet."""
    j = int(np.searchsorted(ts, upto))
    if 0 < j < len(ts):
        return 0.5 * (ts[j - 1] + ts[j])
    if j == 0:
        return upto if not len(ts) or ts[0] - upto > 1e-3 else None
    if upto - ts[-1] > 1e-3:
        return upto
    return 0.5 * (ts[-2] + ts[-1]) if len(ts) > 1 else None


class _Cutter:
    """The rows read of the windowed topics, cut into windows at a time both files have
    passed (midway between two plant states, so that no pair of rows of the same step is
    cut apart) and fed to ``stats``; rows of the span topics past ``t_end`` are dropped."""

    def __init__(self, stats: RunStats, t_end: float) -> None:
        self.stats, self.t_end = stats, t_end
        self.pending: dict[str, list[pd.DataFrame]] = {}
        self.cut_t = -math.inf
        self.ends: dict[str, float] = {}
        self.first_states: list[np.ndarray] = []
        self.n_first = 0

    def keep(self, topic: str, df: pd.DataFrame) -> None:
        t = df.index.to_numpy(float)
        if not len(t):
            return
        if t[0] < self.cut_t or np.any(np.diff(t) < 0):
            raise _UnorderedError(topic)
        note_end(self.ends, topic, float(t[-1]))
        if topic == "/plant/state" and self.n_first < 1000:  # for step_guess
            self.first_states.append(t[:1000 - self.n_first])
            self.n_first += len(self.first_states[-1])
        if topic in SPAN_TOPICS and t[-1] > self.t_end + 1e-9:
            df = df.iloc[: int(np.searchsorted(t, self.t_end + 1e-9, side="right"))]
        self.pending.setdefault(topic, []).append(df)

    def window(self, upto: float) -> None:
        """Feed the rows before a cut at or before ``upto`` (inf: all that is left)."""
        if math.isinf(upto):
            cut = math.inf
        else:
            st = self.pending.get("/plant/state")
            ts = np.concatenate([d.index.to_numpy(float) for d in st]) if st else np.zeros(0)
            cut = _cut_between(ts, upto)
            if cut is None:
                return
        w: dict[str, pd.DataFrame] = {}
        for topic, parts in list(self.pending.items()):
            df = parts[0] if len(parts) == 1 else pd.concat(parts)
            t = df.index.to_numpy(float)
            k = len(t) if math.isinf(cut) else int(np.searchsorted(t, cut))
            if k:
                w[topic] = df.iloc[:k]
            if k < len(t):
                self.pending[topic] = [df.iloc[k:]]
            else:
                del self.pending[topic]
        self.cut_t = cut
        if w:
            self.stats.add(w)
