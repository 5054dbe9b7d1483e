"""What ``auvlog inspect`` prints: per-file and per-channel summaries, schema fields.

Files are scanned without decoding payloads.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from google.protobuf.descriptor import FieldDescriptor

from auvlog import channels as _channels
from auvlog.mcaplog.columns import _is_repeated
from auvlog.mcaplog.reader import _run_epoch, _scan_file


@dataclass
class ChannelSummary:
    """Per-channel facts for ``inspect``: times in sim seconds (NaN when no message)."""

    topic: str
    schema_name: str
    schema_encoding: str
    message_encoding: str
    count: int
    t_first_s: float
    t_last_s: float

    @property
    def rate_hz(self) -> float:
        """Mean message rate over the channel's own span (Hz); NaN under two messages."""
        span = self.t_last_s - self.t_first_s
        return (self.count - 1) / span if self.count >= 2 and span > 0 else float("nan")


@dataclass
class FileSummary:
    """What ``inspect`` prints for one file (no payload decoding)."""

    path: Path
    profile: str
    library: str
    channels: list[ChannelSummary]
    metadata: list[tuple[str, dict[str, str]]]
    complete: bool
    problem: str
    run_epoch_ns: int | None
    chunks: int
    compressions: list[str]
    size_bytes: int

    @property
    def message_count(self) -> int:
        """All messages in the file."""
        return sum(c.count for c in self.channels)


def summarize_file(path: str | os.PathLike[str]) -> FileSummary:
    """Scan ``path`` (without decoding payloads) for ``inspect``."""
    scan = _scan_file(path, keep_data=False)
    epoch = _run_epoch(scan.metadata)
    base = epoch or 0
    chans = []
    for cid, ch in scan.channels.items():
        s = scan.schemas.get(ch.schema_id)
        ts = scan.times[cid]
        chans.append(
            ChannelSummary(
                topic=ch.topic,
                schema_name=s.name if s else "",
                schema_encoding=s.encoding if s else "",
                message_encoding=ch.message_encoding,
                count=len(ts),
                t_first_s=(min(ts) - base) / 1e9 if ts else float("nan"),
                t_last_s=(max(ts) - base) / 1e9 if ts else float("nan"),
            )
        )
    return FileSummary(
        path=scan.path, profile=scan.profile, library=scan.library, channels=chans,
        metadata=scan.metadata, complete=scan.complete,
        problem=scan.problem or (f"skipped {len(scan.skipped)} bad stretch(es), "
                                 f"{scan.skipped_bytes} bytes ({scan.skipped[0]})"
                                 if scan.skipped else ""),
        run_epoch_ns=epoch, chunks=scan.chunks, compressions=sorted(scan.compressions),
        size_bytes=scan.path.stat().st_size,
    )


def schema_fields(schema_name: str) -> list[tuple[str, str]]:
    """(field name, type) of a registered schema, for ``inspect --fields``."""
    cls = _channels.message_classes().get(schema_name)
    if cls is None:
        return []
    out = []
    for f in cls.DESCRIPTOR.fields:
        if f.type == FieldDescriptor.TYPE_MESSAGE:
            typ = f.message_type.full_name
        elif f.type == FieldDescriptor.TYPE_ENUM:
            typ = f.enum_type.full_name
        else:
            typ = _TYPE_NAMES.get(f.type, str(f.type))
        if _is_repeated(f):
            typ = "repeated " + typ
        out.append((f.name, typ))
    return out


_TYPE_NAMES = {
    FieldDescriptor.TYPE_DOUBLE: "double", FieldDescriptor.TYPE_FLOAT: "float",
    FieldDescriptor.TYPE_INT64: "int64", FieldDescriptor.TYPE_UINT64: "uint64",
    FieldDescriptor.TYPE_INT32: "int32", FieldDescriptor.TYPE_UINT32: "uint32",
    FieldDescriptor.TYPE_FIXED32: "fixed32", FieldDescriptor.TYPE_FIXED64: "fixed64",
    FieldDescriptor.TYPE_BOOL: "bool", FieldDescriptor.TYPE_STRING: "string",
    FieldDescriptor.TYPE_BYTES: "bytes", FieldDescriptor.TYPE_SINT32: "sint32",
    FieldDescriptor.TYPE_SINT64: "sint64",
}
