"""The summary section and footer of an MCAP file our writer closes (MCAP spec:
schemas, channels, statistics, chunk and metadata indexes, summary offsets, footer with
its CRC, closing magic)."""

from __future__ import annotations

import zlib

from auvlog.mcaplog.format import (
    _OP_CHANNEL,
    _OP_CHUNK_INDEX,
    _OP_FOOTER,
    _OP_METADATA_INDEX,
    _OP_SCHEMA,
    _OP_STATISTICS,
    _OP_SUMMARY_OFFSET,
    _REC,
    _U16,
    _U32,
    _U64,
    MAGIC,
    _record,
)


def summary_and_footer(summary_start: int, schema_records: list[bytes],
                       channel_records: list[bytes], counts: dict[int, int],
                       times: tuple[int, int], chunk_indexes: list[bytes],
                       metadata_indexes: list[bytes]) -> bytes:
    """The bytes after the data end record, which ends at file offset ``summary_start``:
    ``counts`` messages per channel id, ``times`` (first, last) log time (ns)."""
    groups: list[tuple[int, list[bytes]]] = [
        (_OP_SCHEMA, schema_records),
        (_OP_CHANNEL, channel_records),
    ]
    nmsg = sum(counts.values())
    per_channel = b"".join(_U16.pack(c) + _U64.pack(n) for c, n in sorted(counts.items()))
    stats = _record(
        _OP_STATISTICS,
        _U64.pack(nmsg) + _U16.pack(len(schema_records))
        + _U32.pack(len(channel_records)) + _U32.pack(0)
        + _U32.pack(len(metadata_indexes)) + _U32.pack(len(chunk_indexes))
        + _U64.pack(times[0] if nmsg else 0) + _U64.pack(times[1])
        + _U32.pack(len(per_channel)) + per_channel,
    )
    groups += [
        (_OP_STATISTICS, [stats]),
        (_OP_CHUNK_INDEX, chunk_indexes),
        (_OP_METADATA_INDEX, metadata_indexes),
    ]
    summary = bytearray()
    offsets = bytearray()
    for op, recs in groups:
        if not recs:
            continue
        gstart = summary_start + len(summary)
        blob = b"".join(recs)
        summary += blob
        offsets += _record(
            _OP_SUMMARY_OFFSET, bytes([op]) + _U64.pack(gstart) + _U64.pack(len(blob))
        )
    summary_offset_start = summary_start + len(summary)
    summary += offsets
    footer_head = _REC.pack(_OP_FOOTER, 20) + _U64.pack(summary_start) + _U64.pack(
        summary_offset_start
    )
    crc = zlib.crc32(footer_head, zlib.crc32(summary))
    return bytes(summary) + footer_head + _U32.pack(crc) + MAGIC
