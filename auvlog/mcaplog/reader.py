"""Tolerant MCAP reader: the linear scan of the data section.

The summary is not needed: records are read in file order, chunks are decompressed and
CRC-checked, and the scan stops (and says why) at the first break, so a file without
footer (writer killed) is recovered up to its last whole record. Messages stay raw bytes
grouped by channel; :mod:`auvlog.mcaplog.frames` decodes them.
"""

from __future__ import annotations

import os
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import zstandard

from auvlog.mcaplog.format import (
    _CHUNK_HEAD,
    _MSG,
    _MSG_FIXED,
    _OP_CHANNEL,
    _OP_CHUNK,
    _OP_DATA_END,
    _OP_FOOTER,
    _OP_HEADER,
    _OP_MESSAGE,
    _OP_METADATA,
    _OP_SCHEMA,
    _REC,
    _U16,
    _U32,
    _U64,
    MAGIC,
    RUN_METADATA,
    McapFormatError,
    _op_name,
    _read_map,
    _read_str,
)

#: What a damaged record raises while it is parsed (the scan and the tail stop there).
_RECORD_ERRORS = (ValueError, struct.error, KeyError, zstandard.ZstdError, UnicodeDecodeError,
                  RuntimeError)


def _directory_error(path: Path) -> McapFormatError:
    return McapFormatError(f"{path}: is a directory, not an MCAP file")


@dataclass
class _ChannelInfo:
    id: int
    topic: str
    schema_id: int
    message_encoding: str
    metadata: dict[str, str]


@dataclass
class _SchemaInfo:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclass
class _Scan:
    """What a linear scan of one file found (raw message bytes grouped by channel)."""

    path: Path
    profile: str = ""
    library: str = ""
    schemas: dict[int, _SchemaInfo] = field(default_factory=dict)
    channels: dict[int, _ChannelInfo] = field(default_factory=dict)
    times: dict[int, list[int]] = field(default_factory=dict)
    datas: dict[int, list[bytes]] = field(default_factory=dict)
    metadata: list[tuple[str, dict[str, str]]] = field(default_factory=list)
    complete: bool = False
    problem: str = ""  # why the scan stopped early ("" when the file is complete)
    chunks: int = 0
    compressions: set[str] = field(default_factory=set)


def _parse_schema(scan: _Scan, body: bytes) -> None:
    (sid,) = _U16.unpack_from(body, 0)
    name, p = _read_str(body, 2)
    enc, p = _read_str(body, p)
    (n,) = _U32.unpack_from(body, p)
    data = bytes(body[p + 4 : p + 4 + n])
    if len(data) != n:
        raise ValueError("schema data runs past its record")
    scan.schemas[sid] = _SchemaInfo(sid, name, enc, data)


def _parse_channel(scan: _Scan, body: bytes) -> None:
    cid, sid = struct.unpack_from("<HH", body, 0)
    topic, p = _read_str(body, 4)
    enc, p = _read_str(body, p)
    meta, p = _read_map(body, p)
    if cid not in scan.channels:
        scan.channels[cid] = _ChannelInfo(cid, topic, sid, enc, meta)
        scan.times[cid] = []
        scan.datas[cid] = []


def _parse_block(scan: _Scan, block: bytes, p: int, end: int, keep_data: bool) -> None:
    """Parse records of ``block[p:end]`` (a chunk's records); messages go to ``scan``."""
    times, datas = scan.times, scan.datas
    unpack_msg = _MSG.unpack_from
    unpack_rec = _REC.unpack_from
    while p < end:
        if block[p] == _OP_MESSAGE:
            _, ln, cid, _, lt, _ = unpack_msg(block, p)
            q = p + 9 + ln
            if q > end or ln < _MSG_FIXED:
                raise ValueError("message runs past its chunk")
            times[cid].append(lt)
            if keep_data:
                datas[cid].append(block[p + 31 : q])
            p = q
            continue
        op, ln = unpack_rec(block, p)
        q = p + 9 + ln
        if q > end:
            raise ValueError("record runs past its chunk")
        if op == _OP_SCHEMA:
            _parse_schema(scan, block[p + 9 : q])
        elif op == _OP_CHANNEL:
            _parse_channel(scan, block[p + 9 : q])
        p = q


def _decompress(compression: str, data: bytes | memoryview, size: int) -> bytes:
    if compression == "":
        return bytes(data)
    if compression == "zstd":
        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame  # type: ignore[import-untyped]

        return bytes(lz4.frame.decompress(data))
    raise ValueError(f"unsupported chunk compression {compression!r}")


def _parse_record(scan: _Scan, op: int, buf: memoryview, p: int, q: int,
                  keep_data: bool) -> None:
    """Parse the complete data-section record ``buf[p:q]`` (opcode ``op``) into ``scan``.

    Handles chunk, message, schema, channel, metadata and header records; any other opcode
    is skipped (the caller handles data end and footer). Raises
    ``ValueError``, ``struct.error``, ``KeyError``, ``zstandard.ZstdError`` etc. for a bad
    record."""
    if op == _OP_CHUNK:
        body = buf[p + 9 : q]
        _start, _end, usize, ucrc = _CHUNK_HEAD.unpack_from(body, 0)
        comp, r = _read_str(body, 28)
        (csize,) = _U64.unpack_from(body, r)
        r += 8
        if r + csize > len(body):
            raise ValueError("chunk data runs past its record")
        block = _decompress(comp, body[r : r + csize], usize)
        if len(block) != usize:
            raise ValueError("chunk size mismatch")
        if ucrc and zlib.crc32(block) != ucrc:
            raise ValueError("chunk CRC mismatch")
        _parse_block(scan, block, 0, len(block), keep_data)
        scan.chunks += 1
        scan.compressions.add(comp)
    elif op == _OP_MESSAGE:
        body = buf[p + 9 : q]
        cid, _seq, lt, _pt = struct.unpack_from("<HIQQ", body, 0)
        scan.times[cid].append(lt)
        if keep_data:
            scan.datas[cid].append(bytes(body[_MSG_FIXED:]))
    elif op == _OP_SCHEMA:
        _parse_schema(scan, bytes(buf[p + 9 : q]))
    elif op == _OP_CHANNEL:
        _parse_channel(scan, bytes(buf[p + 9 : q]))
    elif op == _OP_METADATA:
        body = bytes(buf[p + 9 : q])
        name, r = _read_str(body, 0)
        meta, r = _read_map(body, r)
        scan.metadata.append((name, meta))
    elif op == _OP_HEADER:
        body = bytes(buf[p + 9 : q])
        scan.profile, r = _read_str(body, 0)
        scan.library, r = _read_str(body, r)


def _scan_file(path: str | os.PathLike[str], keep_data: bool = True) -> _Scan:
    """Scan the data section of ``path``; stops (and says why) at the first break."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except IsADirectoryError:
        raise _directory_error(path) from None
    if not raw:
        raise McapFormatError(f"{path}: empty file, not MCAP")
    if not raw.startswith(MAGIC):
        what = "text" if _looks_like_text(raw[:512]) else "data"
        raise McapFormatError(f"{path}: not an MCAP file (no MCAP magic; looks like {what})")
    scan = _Scan(path)
    buf = memoryview(raw)
    n = len(raw)
    p = len(MAGIC)
    unpack_rec = _REC.unpack_from
    while True:
        if p == n:
            scan.problem = "no footer (writer killed?)"
            break
        if p + 9 > n:
            scan.problem = f"torn record at byte {p} (writer killed?)"
            break
        op, ln = unpack_rec(buf, p)
        q = p + 9 + ln
        if q > n:
            what = "chunk" if op == _OP_CHUNK else "record"
            scan.problem = f"torn last {what} at byte {p} (writer killed?)"
            break
        try:
            if op == _OP_DATA_END:
                scan.complete = raw.endswith(MAGIC) and n >= 2 * len(MAGIC) + 9
                if not scan.complete:
                    scan.problem = "data end but no footer (file cut in its summary?)"
                break
            if op == _OP_FOOTER:
                scan.complete = True
                break
            _parse_record(scan, op, buf, p, q, keep_data)
        except _RECORD_ERRORS as exc:
            scan.problem = f"bad {_op_name(op)} record at byte {p} ({exc})"
            break
        p = q
    return scan


def _looks_like_text(head: bytes) -> bool:
    try:
        head.decode("utf-8")
    except UnicodeDecodeError:
        return False
    return True


def _run_epoch(metadata: list[tuple[str, dict[str, str]]]) -> int | None:
    for name, meta in metadata:
        if name == RUN_METADATA and "run_epoch_ns" in meta:
            try:
                return int(meta["run_epoch_ns"])
            except ValueError:
                return None
    return None


def _recovery_note(scan: _Scan, nmsg: int, epoch: int | None) -> str:
    last = max((ts[-1] for ts in scan.times.values() if ts), default=None)
    if last is None:
        upto = ""
    elif epoch is not None:
        upto = f" up to t_sim={(last - epoch) / 1e9:.3f} s"
    else:
        upto = f" up to log_time={last} ns"
    return f"{scan.path}: {scan.problem}; recovered {nmsg} messages{upto}"
