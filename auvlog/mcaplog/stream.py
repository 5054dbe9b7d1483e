"""Streaming MCAP reading: one file, or both files of a run, chunk by chunk.

:class:`McapStream` yields, per batch of whole chunks of the file (:data:`BATCH_MESSAGES`),
their messages of the wanted topics as small DataFrames (the same columns and index as
:func:`auvlog.mcaplog.read_file`), then forgets them: memory does not grow with the length
of the run, only with what the consumer keeps. :func:`iter_run` merges the two files of a
run folder by the time of their batches, so a consumer pairing plant and controller rows
(the replay's heading command waits for the plant state around it) holds a batch or two of
each, never a whole file.

Tolerant like :func:`~auvlog.mcaplog.read_file` (the same scan, :mod:`auvlog.mcaplog.reader`):
a bad chunk is skipped, a file cut short is read up to the break; the notes are in
:attr:`McapStream.warnings` once the iteration has ended. Rows are in file order within a
chunk (sorted by ``t_sim_s`` per chunk; the writer never puts rows out of order).
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from auvlog.mcaplog.format import RUN_METADATA, RunFileMissingError
from auvlog.mcaplog.frames import RUN_FILES, _decode_channels
from auvlog.mcaplog.reader import (
    _check_magic,
    _records,
    _recovery_note,
    _run_epoch,
    _Scan,
    open_regular,
)

if TYPE_CHECKING:
    import pandas as pd

#: Messages decoded together: the chunks of a run are small (the writer flushes one every
#: 0.5 s of wall time, a few hundred messages in lockstep), and a DataFrame per chunk and
#: topic would cost more than the decoding; a batch of whole chunks this large (a few MB)
#: bounds the memory all the same.
BATCH_MESSAGES = 32768
#: Messages scanned (kept or not) after which a batch is taken all the same: the log time
#: of each is held until then (for the counts and the recovery note).
SCAN_MESSAGES = 4 * BATCH_MESSAGES

__all__ = ["McapStream", "iter_run", "merge_run", "open_run"]


class McapStream:
    """The chunks of one MCAP file, decoded as they are read (see the module docstring).

    Iterate it once: each item is ``{topic: DataFrame}`` of the chunk's messages of the
    wanted topics (``topics``; never those of ``exclude``), only the topics the chunk
    holds. After the iteration: ``warnings`` (reader notes), ``complete`` (footer found),
    ``damaged`` (something lost), ``run_epoch_ns``, ``metadata`` (name -> {key: value}),
    ``counts`` (topic -> messages decoded). Raises :class:`McapFormatError` for an empty
    or non-MCAP file when the iteration starts, ``FileNotFoundError`` when it is missing.
    """

    def __init__(self, path: str | os.PathLike[str], topics: Iterable[str] | None = None,
                 exclude: Iterable[str] = ()) -> None:
        self.path = Path(path)
        self.topics = None if topics is None else list(topics)
        self.exclude = frozenset(exclude)
        self.warnings: list[str] = []
        self.complete = False
        self.damaged = False
        self.run_epoch_ns: int | None = None
        self.metadata: dict[str, dict[str, str]] = {}
        self.counts: dict[str, int] = {}

    def __iter__(self) -> Iterator[dict[str, pd.DataFrame]]:
        with open_regular(self.path) as fh:
            n = _check_magic(self.path, fh)
            scan = _Scan(self.path, wanted=None if self.topics is None else set(self.topics),
                         unwanted=self.exclude)
            total, last_t, problems = 0, None, []
            for _op in _records(scan, fh, n, True):
                # the bytes kept, and the log times of every message scanned (a stream of
                # a rare topic, the mission, keeps no bytes for hours of run)
                if (sum(map(len, scan.datas.values())) < BATCH_MESSAGES
                        and sum(map(len, scan.times.values())) < SCAN_MESSAGES):
                    continue
                frames, nt, lt = self._take(scan, problems)
                total, last_t = total + nt, lt if lt is not None else last_t
                if frames:
                    yield frames
            frames, nt, lt = self._take(scan, problems)
            total, last_t = total + nt, lt if lt is not None else last_t
            if frames:
                yield frames
        self._finish(scan, problems, total, last_t)

    def _take(self, scan: _Scan, problems: list[str]
              ) -> tuple[dict[str, pd.DataFrame], int, int | None]:
        """Decode and forget what the scan holds: (frames, messages scanned, last
        log_time)."""
        if self.run_epoch_ns is None:
            self.run_epoch_ns = _run_epoch(scan.metadata)
        frames, _schemas, _n, probs = _decode_channels(scan, self.run_epoch_ns or 0,
                                                       self.topics, skip_empty=True)
        problems += [p for p in probs if p not in problems]
        nt = sum(map(len, scan.times.values()))
        last = max((ts[-1] for ts in scan.times.values() if ts), default=None)
        for cid in scan.times:  # the counts are kept, the lists forgotten
            scan.times[cid] = []
        out = {}
        for topic, df in frames.items():
            if len(df):
                self.counts[topic] = self.counts.get(topic, 0) + len(df)
                out[topic] = df
        return out, nt, last

    def _finish(self, scan: _Scan, problems: list[str], total: int, last_t: int | None
                ) -> None:
        self.warnings += problems
        if self.run_epoch_ns is None and self.counts:
            self.warnings.append(f"{scan.path}: no {RUN_METADATA} metadata with run_epoch_ns; "
                                 "t_sim_s of messages without a t_sim_s field is log_time / 1e9")
        if not scan.complete or scan.skipped:
            if last_t is not None:  # what the note reads: the last time of the scan
                scan.times = {0: [last_t]}
            self.warnings.append(_recovery_note(scan, total, self.run_epoch_ns))
        for name, m in scan.metadata:
            self.metadata[name] = m
        self.complete = scan.complete
        self.damaged = not scan.complete or bool(scan.skipped)


def _first_t(frames: dict[str, pd.DataFrame]) -> float:
    return min(float(df.index[0]) for df in frames.values())


def open_run(run_dir: str | os.PathLike[str], topics: Iterable[str] | None = None,
             exclude: Iterable[str] = (), files: Sequence[str] = RUN_FILES
             ) -> tuple[McapStream, ...]:
    """The streams of ``files`` of a run folder (``plant.mcap`` and ``controller.mcap``;
    ``plant.mcap`` alone for a run flown by an external controller); raises
    :class:`RunFileMissingError` naming a missing folder or file (before any reading)."""
    run = Path(run_dir)
    if not run.is_dir():
        raise RunFileMissingError(f"{run}: no such run folder")
    for name in files:
        if not (run / name).is_file():
            raise RunFileMissingError(f"{run}: run folder lacks {name}")
    return tuple(McapStream(run / f, topics, exclude) for f in files)


def iter_run(streams: Iterable[McapStream]) -> Iterator[dict[str, pd.DataFrame]]:
    """The chunks of several streams (the two files of a run) merged by the first
    ``t_sim_s`` of each chunk (ties: the earlier stream first); each stream is read
    lazily, a chunk ahead of the merge."""
    for frames, _frontier in merge_run(streams):
        yield frames


def merge_run(streams: Iterable[McapStream]
              ) -> Iterator[tuple[dict[str, pd.DataFrame], float]]:
    """:func:`iter_run`, each batch with the frontier: the earliest ``t_sim_s`` not yet
    given of any stream (its next batch's first; inf once all have ended), what a consumer
    pairing the files' rows may take as read on both sides."""
    its = [iter(s) for s in streams]
    heads: dict[int, dict[str, pd.DataFrame]] = {}
    for k, it in enumerate(its):
        if (b := next(it, None)) is not None:
            heads[k] = b
    while heads:
        k = min(heads, key=lambda i: (_first_t(heads[i]), i))
        frames = heads.pop(k)
        if (b := next(its[k], None)) is not None:
            heads[k] = b
        yield frames, min((_first_t(h) for h in heads.values()), default=math.inf)
