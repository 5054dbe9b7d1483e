"""Reading a run folder for the metrics chunk by chunk: only the columns the metrics use.

:func:`load_run_stream` gives the same :class:`RunInputs` as :func:`load_run` for the
metrics (so :func:`compute_inputs` returns bit-identical values), but each chunk of the
MCAP files is decoded, cut to the columns of :data:`COLUMNS` and forgotten as it is read
(:class:`auvlog.mcaplog.stream.McapStream`): the raw message bytes, the per-message lists
and the columns no metric reads are never held for the whole run. What stays grows with
the run, by design: every RMS, integral and percentile of the catalogue is numpy's
(pairwise) sum or sort over the whole series, and a chunk-by-chunk accumulator would change
the last bits of the results. The columns kept are listed here with what they cost
(docs/metrics.md, "Long runs"; README, measured table).
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np
import pandas as pd

from auvlog.mcaplog import RUN_FILES, external_controller
from auvlog.mcaplog.reader import channel_message_counts
from auvlog.mcaplog.stream import open_run
from auvlog.record import read_record
from auvlog.replay.metrics.catalogue import MetricOptions
from auvlog.replay.metrics.inputs import TOPICS, RunInputs
from auvlog.replay.metrics.run import RunMetrics, compute_inputs

#: topic -> the columns its metrics read over the whole run (the index, ``t_sim_s``, too).
COLUMNS: dict[str, tuple[str, ...]] = {
    "/plant/state": ("psi_rad", "x_m", "y_m", "rudder_rad", "v_mps", "r_radps", "u0_mps",
                     "wall_time_ns"),
    "/controller/command": ("psi_ref_rad", "psi_ref_rate_radps", "nominal_rad",
                            "switching_rad", "total_rad"),
    "/controller/guidance": ("wp_index", "mode", "xte_m"),
    "/controller/estimate": ("v_hat_mps", "r_hat_radps", "psi_hat_rad"),
    "/plant/latency": ("latency_s",),
}
#: Topics of which only the last row counts (cumulative link counters, the mission flown).
LAST_ROW: tuple[str, ...] = ("/plant/link", "/controller/link", "/controller/mission")
# Every other topic of TOPICS (events, a controller's internals) is kept whole: events are
# few, and every numeric internal value gets its RMS / max / final.


class _Columns:
    """One topic's kept columns, filled in place up to the count of the file's statistics
    record: no list of per-batch frames and no concatenation, which cost as much again as
    the columns themselves (docs/metrics.md, Long runs)."""

    def __init__(self, capacity: int, df: pd.DataFrame) -> None:
        self.n = 0
        self.index = np.empty(capacity, dtype=np.float64)
        self.index_name = df.index.name
        self.cols = {c: np.empty(capacity, dtype=df[c].dtype) for c in df.columns}

    def add(self, df: pd.DataFrame) -> bool:
        """Append ``df``'s rows; False (nothing appended) when they do not fit: more rows
        than counted, other columns or other dtypes."""
        k, n = len(df), self.n
        if (n + k > len(self.index) or list(df.columns) != list(self.cols)
                or df.index.dtype != np.float64
                or any(df[c].dtype != a.dtype for c, a in self.cols.items())):
            return False
        self.index[n:n + k] = df.index.to_numpy()
        for c, a in self.cols.items():
            a[n:n + k] = df[c].to_numpy()
        self.n = n + k
        return True

    def frame(self) -> pd.DataFrame:
        n = self.n
        return pd.DataFrame({c: a[:n] for c, a in self.cols.items()},
                            index=pd.Index(self.index[:n], name=self.index_name), copy=False)


class _Collector:
    """The kept parts of each topic's chunks, joined at the end: the columns of
    :data:`COLUMNS` filled in place (:class:`_Columns`) when the files' statistics give
    their counts, else (and for the other topics) a list of frames concatenated."""

    def __init__(self, counts: dict[str, int] | None = None) -> None:
        self.counts = counts or {}
        self.filled: dict[str, _Columns] = {}
        self.parts: dict[str, list[pd.DataFrame]] = {}

    def add(self, frames: dict[str, pd.DataFrame]) -> None:
        for topic, df in frames.items():
            if topic in LAST_ROW:
                self.parts[topic] = [df.iloc[-1:]]
                continue
            cols = COLUMNS.get(topic)
            if cols is None:
                self.parts.setdefault(topic, []).append(df)
                continue
            df = df[[c for c in cols if c in df.columns]]
            fill = self.filled.get(topic)
            if fill is None and topic not in self.parts and topic in self.counts:
                fill = self.filled[topic] = _Columns(self.counts[topic], df)
            if fill is not None and fill.add(df):
                continue
            if fill is not None:  # rows beyond the count, or a dtype changed: concatenate
                self.parts[topic] = [self.filled.pop(topic).frame()]
            self.parts.setdefault(topic, []).append(df)

    def frames(self) -> dict[str, pd.DataFrame]:
        out = {}
        for topic in [*self.filled, *self.parts]:
            if topic in self.filled:
                df = self.filled.pop(topic).frame()
            else:
                parts = self.parts.pop(topic)  # each topic's chunks freed as it is joined
                df = parts[0] if len(parts) == 1 else pd.concat(parts)
            if not df.index.is_monotonic_increasing:
                df = df.sort_index(kind="stable")
            out[topic] = df
        return out


def load_run_stream(run_dir: str | os.PathLike[str]) -> RunInputs:
    """:func:`auvlog.replay.metrics.load_run` chunk by chunk, keeping only what the metrics read
    (module docstring); raises what it raises."""
    path = Path(run_dir)
    streams = open_run(path, TOPICS, files=RUN_FILES[:1] if external_controller(path)
                       else RUN_FILES)
    col = _Collector({t: n for s in streams for t, n in channel_message_counts(s.path).items()})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for s in streams:
            for frames in s:
                col.add(frames)
    rec = read_record(path)
    notes = [w for s in streams for w in s.warnings]
    complete = {s.path.name: s.complete for s in streams}
    damaged = [s.path.name for s in streams if s.damaged]
    return RunInputs(path, col.frames(), rec, rec.mode, notes, complete, damaged)


def compute_stream(run_dir: str | os.PathLike[str], opts: MetricOptions = MetricOptions()
                   ) -> RunMetrics:
    """:func:`auvlog.replay.metrics.compute` with :func:`load_run_stream`: the same values, less
    memory (``.inputs`` holds only the columns the metrics read: no plots from it)."""
    return compute_inputs(load_run_stream(run_dir), opts)
