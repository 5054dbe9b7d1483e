"""Reading MCAP files to pandas: :func:`read_file`, :func:`read_run` and their results.

Each file is scanned (:mod:`auvlog.mcaplog.reader`), its protobuf messages decoded with the
registered classes (or the file's own schema for unknown types) and turned into one
DataFrame per topic (:mod:`auvlog.mcaplog.columns`).
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from auvlog.mcaplog.columns import _frame
from auvlog.mcaplog.decode import _message_class
from auvlog.mcaplog.format import (
    RUN_METADATA,
    McapReadWarning,
    McapRecoveryWarning,
    RunFileMissingError,
)
from auvlog.mcaplog.reader import _recovery_note, _run_epoch, _Scan, _scan_file

if TYPE_CHECKING:  # pandas is imported when frames are built: writers start faster
    import pandas as pd


@dataclass
class McapData:
    """One MCAP file read to pandas.

    ``topics``: topic -> DataFrame indexed by ``t_sim_s`` (float s), one column per proto
    field (nested dotted, enums int + ``<name>_name`` categorical, Timestamps as int ns,
    bytes as ``bytes``), plus ``log_time_ns``. ``schemas``: topic -> schema name.
    ``metadata``: record name -> {key: value} (later records of the same name win; all of
    them in ``metadata_records``). ``warnings``: recovery notes. ``complete``: footer found.
    ``run_epoch_ns``: from the ``auvlog.run`` record (None when absent).
    """

    path: Path
    topics: dict[str, pd.DataFrame]
    schemas: dict[str, str]
    metadata: dict[str, dict[str, str]]
    metadata_records: list[tuple[str, dict[str, str]]]
    warnings: list[str]
    complete: bool
    run_epoch_ns: int | None
    profile: str = ""
    library: str = ""
    damaged: bool = False
    """Something was lost: read only up to a break, or bad chunks skipped."""

    def __getitem__(self, topic: str) -> pd.DataFrame:
        return self.topics[topic]

    def __contains__(self, topic: object) -> bool:
        return topic in self.topics

    @property
    def message_count(self) -> int:
        """Messages decoded, all topics."""
        return sum(len(df) for df in self.topics.values())


@dataclass
class RunData:
    """Both files of a run folder. ``topics`` merges the two (topic names are disjoint)."""

    path: Path
    plant: McapData
    controller: McapData
    topics: dict[str, pd.DataFrame]
    warnings: list[str]

    def __getitem__(self, topic: str) -> pd.DataFrame:
        return self.topics[topic]

    def __contains__(self, topic: object) -> bool:
        return topic in self.topics

    @property
    def run_epoch_ns(self) -> int | None:
        """The run's epoch (ns) as stored in the plant file (or the controller file)."""
        return self.plant.run_epoch_ns if self.plant.run_epoch_ns is not None else (
            self.controller.run_epoch_ns
        )


def _warn(notes: list[str], text: str, category: type[Warning] = McapReadWarning) -> None:
    notes.append(text)
    warnings.warn(text, category, stacklevel=3)


def _decode_channels(
    scan: _Scan, run_epoch_ns: int, only: Iterable[str] | None = None,
    skip_empty: bool = False,
) -> tuple[dict[str, pd.DataFrame], dict[str, str], int, list[str]]:
    """Decode the raw messages of ``scan`` to one DataFrame per channel (or of ``only``
    those topics: the rest is skipped undecoded, which is most of the cost saved);
    ``skip_empty``: no frame for a channel without messages (a chunk of a stream).

    Returns (topic -> DataFrame, topic -> schema name, messages decoded, problems): every
    protobuf channel gets a frame (possibly empty); non-protobuf channels, undecodable
    schemas and messages that fail to decode are skipped and named in ``problems``."""
    problems: list[str] = []
    topics: dict[str, pd.DataFrame] = {}
    schemas: dict[str, str] = {}
    nmsg = 0
    wanted = None if only is None else set(only)
    for cid, ch in scan.channels.items():
        if (wanted is not None and ch.topic not in wanted) or ch.topic in scan.unwanted:
            continue
        schema = scan.schemas.get(ch.schema_id)
        datas = scan.datas[cid]
        if skip_empty and not datas:
            continue
        if schema is None or ch.message_encoding != "protobuf":
            if datas:
                problems.append(f"{scan.path}: {ch.topic}: not a protobuf channel, skipped")
            continue
        schemas[ch.topic] = schema.name
        cls = _message_class(schema)
        if cls is None:
            problems.append(f"{scan.path}: {ch.topic}: cannot decode schema {schema.name}, "
                            "skipped")
            continue
        times = scan.times[cid]
        parts, failed = [], 0
        # In batches: only one batch of decoded messages (and of their per-field lists)
        # is alive at a time, the columns are what stays (docs/replay.md, long runs).
        for i in range(0, max(len(datas), 1), DECODE_BATCH):
            msgs, ts = _decode(cls, datas[i : i + DECODE_BATCH], times[i : i + DECODE_BATCH])
            failed += min(len(datas), i + DECODE_BATCH) - i - len(msgs)
            nmsg += len(msgs)
            parts.append(_frame(cls, msgs, ts, run_epoch_ns))
        scan.datas[cid] = []  # the bytes are no longer needed
        if failed:
            problems.append(f"{scan.path}: {ch.topic}: {failed} messages failed to decode, "
                            "skipped")
        df = parts[0] if len(parts) == 1 else _concat(parts)
        if not df.index.is_monotonic_increasing:
            df = df.sort_index(kind="stable")
        topics[ch.topic] = df
    return topics, schemas, nmsg, problems


#: Messages decoded at a time (see :func:`_decode_channels`).
DECODE_BATCH = 32768


def _decode(cls: type, datas: list[bytes], times: list[int]) -> tuple[list, list[int]]:
    """Decoded messages and their times; undecodable ones are left out."""
    try:
        return list(map(cls.FromString, datas)), times
    except Exception:
        msgs, keep = [], []
        for d, t in zip(datas, times, strict=True):
            try:
                msgs.append(cls.FromString(d))
                keep.append(t)
            except Exception:
                continue
        return msgs, keep


def _concat(parts: list[pd.DataFrame]) -> pd.DataFrame:
    import pandas as pd

    return pd.concat(parts)


def read_file(path: str | os.PathLike[str], topics: Iterable[str] | None = None,
              exclude: Iterable[str] = ()) -> McapData:
    """Read one MCAP file into per-topic DataFrames (see :class:`McapData`); with
    ``topics``, decode only those, and never those in ``exclude`` (the rest of the file is
    scanned, not kept or decoded).

    A file cut short (writer killed, torn chunk, bad CRC) is read up to the break and a
    warning says how much was recovered (also issued as :class:`McapRecoveryWarning`).
    Raises :class:`McapFormatError` for an empty or non-MCAP file, ``FileNotFoundError``
    when it does not exist.
    """
    wanted = None if topics is None else list(topics)
    scan = _scan_file(path, topics=wanted, exclude=exclude)
    epoch = _run_epoch(scan.metadata)
    notes: list[str] = []
    frames, schemas, nmsg, problems = _decode_channels(scan, epoch or 0, wanted)
    for text in problems:
        _warn(notes, text)
    if epoch is None and nmsg:
        _warn(notes, f"{scan.path}: no {RUN_METADATA} metadata with run_epoch_ns; t_sim_s of "
              "messages without a t_sim_s field is log_time / 1e9")
    if not scan.complete or scan.skipped:
        total = sum(map(len, scan.times.values()))
        _warn(notes, _recovery_note(scan, total, epoch), McapRecoveryWarning)
    meta: dict[str, dict[str, str]] = {}
    for name, m in scan.metadata:
        meta[name] = m
    return McapData(
        path=scan.path, topics=frames, schemas=schemas, metadata=meta,
        metadata_records=list(scan.metadata), warnings=notes, complete=scan.complete,
        run_epoch_ns=epoch, profile=scan.profile, library=scan.library,
        damaged=not scan.complete or bool(scan.skipped),
    )


RUN_FILES: tuple[str, ...] = ("plant.mcap", "controller.mcap")
#: The raw datagram topics: most of a run's bytes, used by no reader but ``inspect``.
RAW_TOPICS: tuple[str, ...] = ("/plant/mavlink", "/controller/mavlink")


def external_controller(run_dir: str | os.PathLike[str]) -> bool:
    """True for a run flown by an external controller (``auvlog sil --controller
    external``: the manifest says so and there is no ``controller.mcap``)."""
    from auvlog.runfolder import read_manifest

    run = Path(run_dir)
    manifest = read_manifest(run) if run.is_dir() else {}  # wrong shape: one line, exit 2
    if (run / "controller.mcap").exists():
        return False
    return manifest.get("controller") == "external"


def run_files(run_dir: str | os.PathLike[str]) -> tuple[str, ...]:
    """The MCAP files a run folder must hold: both of :data:`RUN_FILES`, or ``plant.mcap``
    alone for a run flown by an external controller (the other program logs nothing here)."""
    return RUN_FILES[:1] if external_controller(run_dir) else RUN_FILES


def _no_file(path: Path) -> McapData:
    """The side of a run with no file of its own (an external controller): no topics, and
    nothing lost."""
    return McapData(path, {}, {}, {}, [], [], complete=True, run_epoch_ns=None)


def read_run(run_dir: str | os.PathLike[str], topics: Iterable[str] | None = None,
             exclude: Iterable[str] = ()) -> RunData:
    """Read ``plant.mcap`` and ``controller.mcap`` of a run folder (see :class:`RunData`; a
    run flown by an external controller has an empty ``controller`` side);
    ``topics`` and ``exclude`` limit what is decoded, as for :func:`read_file`
    (``exclude=RAW_TOPICS``: all but the raw MAVLink datagrams).

    Raises :class:`RunFileMissingError` (a ``FileNotFoundError``) naming a missing file.
    """
    run = Path(run_dir)
    if not run.is_dir():
        raise RunFileMissingError(f"{run}: no such run folder")
    files = run_files(run)
    for name in files:
        if not (run / name).is_file():
            raise RunFileMissingError(f"{run}: run folder lacks {name}")
    wanted = None if topics is None else list(topics)
    plant = read_file(run / "plant.mcap", wanted, exclude)
    controller = (read_file(run / "controller.mcap", wanted, exclude)
                  if "controller.mcap" in files else _no_file(run / "controller.mcap"))
    merged = {**plant.topics, **controller.topics}
    return RunData(run, plant, controller, merged, [*plant.warnings, *controller.warnings])
