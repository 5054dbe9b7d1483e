"""MCAP telemetry: a fast crash-safe protobuf writer and a tolerant reader to pandas.

Time rule (docs/channels.md): every message is stamped

    log_time = publish_time = run_epoch_ns + round(t_sim_s * 1e9)      [ns]

where ``run_epoch_ns`` is the wall-clock start of the run (ns since the Unix epoch), the same
for both processes of a run and stored in each file's ``auvlog.run`` metadata record. The
wall clock of each message is in its own ``wall_time_ns`` field.

Writer (:class:`McapLog`): records are packed directly (no per-message record objects),
chunks are zstd-compressed, closed when they reach ``chunk_size`` bytes or when the oldest
buffered message is ``flush_interval_s`` wall seconds old (a background thread also closes an
idle chunk), and each closed chunk goes to the OS in one ``write``. A writer killed with
SIGKILL therefore loses at most about ``flush_interval_s`` of messages; the file then has no
summary/footer and the reader recovers everything before the break.

Reader (:func:`read_file`, :func:`read_run`, :func:`iter_messages`): a linear scan of the
data section (the summary is not needed), CRC-checked chunks, protobuf decoding with the
registered classes (or the file's own schema for unknown types), columns built with lists
and numpy.
"""

from __future__ import annotations

import atexit
import itertools
import logging
import os
import struct
import threading
import time
import warnings
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from operator import attrgetter
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np
import zstandard
from google.protobuf.descriptor import Descriptor, FieldDescriptor, FileDescriptor
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from google.protobuf.descriptor_pool import DescriptorPool
from google.protobuf.message import Message
from google.protobuf.message_factory import GetMessageClass

from auvlog import __version__
from auvlog import channels as _channels

if TYPE_CHECKING:  # the reader imports pandas when it builds frames: writers start faster
    import pandas as pd

log = logging.getLogger(__name__)

MAGIC = b"\x89MCAP0\r\n"
LIBRARY = f"auvlog/{__version__}"
#: Name of the metadata record every auvlog file starts with.
RUN_METADATA = "auvlog.run"

# Opcodes (MCAP spec).
_OP_HEADER = 0x01
_OP_FOOTER = 0x02
_OP_SCHEMA = 0x03
_OP_CHANNEL = 0x04
_OP_MESSAGE = 0x05
_OP_CHUNK = 0x06
_OP_MESSAGE_INDEX = 0x07
_OP_CHUNK_INDEX = 0x08
_OP_STATISTICS = 0x0B
_OP_METADATA = 0x0C
_OP_METADATA_INDEX = 0x0D
_OP_SUMMARY_OFFSET = 0x0E
_OP_DATA_END = 0x0F

_REC = struct.Struct("<BQ")  # opcode, record length
# Message record header: opcode, length, channel_id, sequence, log_time, publish_time.
_MSG = struct.Struct("<BQHIQQ")
_MSG_FIXED = 2 + 4 + 8 + 8
_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_CHUNK_HEAD = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed crc
_U64_MAX = 2**64 - 1


class McapFormatError(ValueError):
    """The file is not MCAP at all (or empty); the message names the file."""


class McapReadWarning(UserWarning):
    """Something in a file the reader could read around (see ``McapData.warnings``)."""


class McapRecoveryWarning(McapReadWarning):
    """A file was read only up to a break (writer killed, torn chunk, bad CRC)."""


class RunFileMissingError(FileNotFoundError):
    """A run folder lacks ``plant.mcap`` or ``controller.mcap``."""


# --------------------------------------------------------------------------------------
# record packing helpers (writer side; not per-message hot path)


def _str(s: str) -> bytes:
    b = s.encode()
    return _U32.pack(len(b)) + b


def _map_str(d: Mapping[str, str]) -> bytes:
    body = b"".join(_str(str(k)) + _str(str(v)) for k, v in d.items())
    return _U32.pack(len(body)) + body


def _record(op: int, body: bytes) -> bytes:
    return _REC.pack(op, len(body)) + body


def file_descriptor_set(message_class: type[Message]) -> bytes:
    """Serialized ``FileDescriptorSet`` of ``message_class`` with its dependencies first."""
    fds = FileDescriptorSet()
    seen: set[str] = set()

    def add(fd: FileDescriptor) -> None:
        for dep in fd.dependencies:
            if dep.name not in seen:
                seen.add(dep.name)
                add(dep)
        fd.CopyToProto(fds.file.add())

    seen.add(message_class.DESCRIPTOR.file.name)
    add(message_class.DESCRIPTOR.file)
    return fds.SerializeToString()


# --------------------------------------------------------------------------------------
# writer


class _Chan:
    """Per-topic writer state (slots: the hot path reads these attributes)."""

    __slots__ = ("cls", "id", "index", "seq", "topic")

    def __init__(self, topic: str, cid: int, cls: type[Message]) -> None:
        self.topic = topic
        self.id = cid
        self.cls = cls
        self.seq = itertools.count(1)
        self.index: list[int] = []  # flat (log_time, offset-in-chunk) pairs of the open chunk


class McapLog:
    """Crash-safe MCAP writer of protobuf messages (one per process; context manager).

    ``path``: output file (created/truncated). ``run_epoch_ns``: wall-clock start of the run
    in ns since the Unix epoch; log_time = run_epoch_ns + round(t_sim_s * 1e9).
    ``metadata``: name -> {key: value} records written at the start (``auvlog.run`` gets
    ``run_epoch_ns`` added). ``profile``: MCAP header profile.
    ``chunk_size``: uncompressed chunk size (bytes) that closes a chunk.
    ``flush_interval_s``: wall seconds after which an open chunk is closed and written to
    the OS, whether or not more messages come (bounds the loss on SIGKILL).
    ``compression``: ``"zstd"`` or ``""`` (none).

    Thread-safe: ``write`` may be called from several threads.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        run_epoch_ns: int,
        metadata: dict[str, dict[str, str]] | None = None,
        profile: str = "auvlog",
        *,
        chunk_size: int = 512 * 1024,
        flush_interval_s: float = 0.5,
        compression: str = "zstd",
        zstd_level: int = 1,
    ) -> None:
        if not isinstance(run_epoch_ns, int) or run_epoch_ns < 0:
            raise ValueError(f"run_epoch_ns must be a non-negative int (ns), got {run_epoch_ns!r}")
        if compression not in ("zstd", ""):
            raise ValueError(f"compression must be 'zstd' or '', got {compression!r}")
        self.path = Path(path)
        self.run_epoch_ns = run_epoch_ns
        self._chunk_size = int(chunk_size)
        self._flush_interval = float(flush_interval_s)
        self._compression = compression
        self._zstd = zstandard.ZstdCompressor(level=zstd_level) if compression else None
        self._lock = threading.Lock()
        self._fh = open(self.path, "wb", buffering=0)  # noqa: SIM115 (closed in close())
        self._pos = 0
        self._crc = 0
        self._closed = False
        # open chunk
        self._buf = bytearray()
        self._nmsg_chunk = 0
        self._deadline = float("inf")
        self._due = False  # set by the flusher thread: the open chunk is old, close it
        # registries and summary
        self._chans: dict[str, _Chan] = {}
        self._schema_ids: dict[str, int] = {}
        self._schema_records: list[bytes] = []
        self._channel_records: list[bytes] = []
        self._counts: dict[int, int] = {}
        self._start_time = _U64_MAX
        self._end_time = 0
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []

        self._emit(MAGIC + _record(_OP_HEADER, _str(profile) + _str(LIBRARY)))
        meta = {k: dict(v) for k, v in (metadata or {}).items()}
        run = meta.pop(RUN_METADATA, {})
        run = {
            "run_epoch_ns": str(run_epoch_ns),
            "auvlog_version": __version__,
            "pid": str(os.getpid()),
            **run,
        }
        self._write_metadata(RUN_METADATA, run)
        for name, data in meta.items():
            self._write_metadata(name, data)

        self._stop = threading.Event()
        self._flusher = threading.Thread(
            target=self._flush_loop, name=f"McapLog-flush:{self.path.name}", daemon=True
        )
        self._flusher.start()
        # A normal interpreter exit without close() still gets a footer.
        atexit.register(self.close)

    # -- public API ---------------------------------------------------------------------

    def write(self, topic: str, message: Message, t_sim_s: float | None = None) -> None:
        """Log ``message`` on ``topic`` at sim time ``t_sim_s`` (s).

        ``t_sim_s`` defaults to ``message.t_sim_s`` (all auvlog messages have it); pass it
        for Foxglove messages. The topic must be registered in :mod:`auvlog.channels` and
        ``message`` must be an instance of its class.
        """
        ch = self._chans.get(topic)
        if ch is None:
            ch = self._register(topic, message)
        if type(message) is not ch.cls:
            raise TypeError(
                f"{topic} takes {ch.cls.DESCRIPTOR.full_name}, "
                f"got {type(message).__name__}"
            )
        if t_sim_s is None:
            t_sim_s = message.t_sim_s  # type: ignore[attr-defined]
        data = message.SerializeToString()
        try:
            t = self.run_epoch_ns + round(t_sim_s * 1e9)
            head = _MSG.pack(_OP_MESSAGE, _MSG_FIXED + len(data), ch.id, next(ch.seq) & 0xFFFFFFFF,
                             t, t)
        except (ValueError, OverflowError, struct.error, TypeError) as exc:
            raise ValueError(f"{topic}: bad sim time t_sim_s={t_sim_s!r}: {exc}") from None
        with self._lock:
            if self._closed:
                raise ValueError(f"{self.path}: write after close")
            buf = self._buf
            ch.index += (t, len(buf))
            buf += head
            buf += data
            self._nmsg_chunk += 1
            if self._nmsg_chunk == 1:
                self._deadline = time.monotonic() + self._flush_interval
            elif len(buf) >= self._chunk_size or self._due:
                self._close_chunk()

    def metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a metadata record ``name`` with string keys/values (goes to the OS now)."""
        with self._lock:
            if self._closed:
                raise ValueError(f"{self.path}: metadata after close")
            self._write_metadata(name, data)

    def flush(self) -> None:
        """Close the open chunk and hand everything written so far to the OS."""
        with self._lock:
            if not self._closed:
                self._close_chunk()

    def close(self) -> None:
        """Close the open chunk, write the summary and footer, close the file. Idempotent."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._close_chunk()
                self._write_summary()
            finally:
                self._fh.close()
        atexit.unregister(self.close)
        self._stop.set()
        if self._flusher is not threading.current_thread():
            self._flusher.join(timeout=2.0)

    @property
    def closed(self) -> bool:
        """True once :meth:`close` ran."""
        return self._closed

    def __enter__(self) -> McapLog:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- internals ----------------------------------------------------------------------

    def _emit(self, data: bytes | bytearray) -> None:
        """Write bytes of the data section straight to the OS (unbuffered file)."""
        self._crc = zlib.crc32(data, self._crc)
        view = memoryview(data)
        while view:
            n = self._fh.write(view)
            if n is None:  # pragma: no cover - only for non-blocking files
                n = 0
            view = view[n:]
        self._pos += len(data)

    def _register(self, topic: str, message: Message) -> _Chan:
        spec = _channels.get(topic)
        cls = spec.message_class
        with self._lock:
            ch = self._chans.get(topic)
            if ch is not None:
                return ch
            name = spec.schema_name
            sid = self._schema_ids.get(name)
            rec = b""
            if sid is None:
                sid = len(self._schema_ids) + 1
                self._schema_ids[name] = sid
                srec = _record(
                    _OP_SCHEMA,
                    _U16.pack(sid) + _str(name) + _str("protobuf")
                    + _U32.pack(len(fds := file_descriptor_set(cls))) + fds,
                )
                self._schema_records.append(srec)
                rec += srec
            cid = len(self._chans) + 1
            meta = {"writer": spec.writer}
            crec = _record(
                _OP_CHANNEL,
                _U16.pack(cid) + _U16.pack(sid) + _str(topic) + _str("protobuf") + _map_str(meta),
            )
            self._channel_records.append(crec)
            # Schema and channel go into the open chunk, before the channel's first message.
            self._buf += rec + crec
            ch = _Chan(topic, cid, cls)
            self._chans[topic] = ch
            return ch

    def _write_metadata(self, name: str, data: Mapping[str, str]) -> None:
        for k, v in data.items():
            if not isinstance(k, str) or not isinstance(v, str):
                raise TypeError(f"metadata {name!r}: keys and values must be str, got {k!r}: {v!r}")
        rec = _record(_OP_METADATA, _str(name) + _map_str(data))
        offset = self._pos
        self._emit(rec)
        self._metadata_indexes.append(
            _record(_OP_METADATA_INDEX, _U64.pack(offset) + _U64.pack(len(rec)) + _str(name))
        )

    def _flush_loop(self) -> None:
        # A busy writer thread closes the chunk itself when it sees ``_due`` (no lock
        # contention on the hot path); an idle one gets its chunk closed here a tick later.
        interval = max(0.01, self._flush_interval / 4)
        while not self._stop.wait(interval):
            if self._nmsg_chunk and time.monotonic() >= self._deadline:
                if not self._due:
                    self._due = True
                    continue
                with self._lock:
                    if (
                        not self._closed
                        and self._nmsg_chunk
                        and time.monotonic() >= self._deadline
                    ):
                        try:
                            self._close_chunk()
                        except Exception:  # pragma: no cover - disk full etc.
                            log.exception("%s: background flush failed", self.path)

    def _close_chunk(self) -> None:
        """Compress the open chunk and write chunk + message indexes (lock held)."""
        buf = self._buf
        if not buf:
            return
        self._buf = bytearray()
        self._nmsg_chunk = 0
        self._deadline = float("inf")
        self._due = False
        start, end = _U64_MAX, 0
        msg_indexes: list[tuple[int, bytes]] = []
        for ch in self._chans.values():
            idx = ch.index
            if not idx:
                continue
            ch.index = []
            times = idx[0::2]
            start = min(start, min(times))
            end = max(end, max(times))
            n = len(times)
            self._counts[ch.id] = self._counts.get(ch.id, 0) + n
            body = _U16.pack(ch.id) + _U32.pack(16 * n) + struct.pack(f"<{2 * n}Q", *idx)
            msg_indexes.append((ch.id, _record(_OP_MESSAGE_INDEX, body)))
        if start == _U64_MAX:  # only schema/channel records: still a valid chunk
            start = end = 0
        else:
            self._start_time = min(self._start_time, start)
            self._end_time = max(self._end_time, end)
        raw = bytes(buf)
        data = self._zstd.compress(raw) if self._zstd is not None else raw
        chunk = _record(
            _OP_CHUNK,
            _CHUNK_HEAD.pack(start, end, len(raw), zlib.crc32(raw))
            + _str(self._compression) + _U64.pack(len(data)) + data,
        )
        chunk_offset = self._pos
        mi_start = chunk_offset + len(chunk)
        offsets = b""
        pos = mi_start
        for cid, rec in msg_indexes:
            offsets += _U16.pack(cid) + _U64.pack(pos)
            pos += len(rec)
        mi_bytes = b"".join(rec for _, rec in msg_indexes)
        self._chunk_indexes.append(
            _record(
                _OP_CHUNK_INDEX,
                _U64.pack(start) + _U64.pack(end) + _U64.pack(chunk_offset)
                + _U64.pack(len(chunk)) + _U32.pack(len(offsets)) + offsets
                + _U64.pack(len(mi_bytes)) + _str(self._compression)
                + _U64.pack(len(data)) + _U64.pack(len(raw)),
            )
        )
        self._emit(chunk + mi_bytes)  # one write: a kill leaves the chunk whole or torn

    def _write_summary(self) -> None:
        self._emit(_record(_OP_DATA_END, _U32.pack(self._crc)))
        summary_start = self._pos
        groups: list[tuple[int, list[bytes]]] = [
            (_OP_SCHEMA, self._schema_records),
            (_OP_CHANNEL, self._channel_records),
        ]
        nmsg = sum(self._counts.values())
        counts = b"".join(_U16.pack(c) + _U64.pack(n) for c, n in sorted(self._counts.items()))
        stats = _record(
            _OP_STATISTICS,
            _U64.pack(nmsg) + _U16.pack(len(self._schema_records))
            + _U32.pack(len(self._channel_records)) + _U32.pack(0)
            + _U32.pack(len(self._metadata_indexes)) + _U32.pack(len(self._chunk_indexes))
            + _U64.pack(self._start_time if nmsg else 0) + _U64.pack(self._end_time)
            + _U32.pack(len(counts)) + counts,
        )
        groups += [
            (_OP_STATISTICS, [stats]),
            (_OP_CHUNK_INDEX, self._chunk_indexes),
            (_OP_METADATA_INDEX, self._metadata_indexes),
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
        self._fh.write(bytes(summary) + footer_head + _U32.pack(crc) + MAGIC)


# --------------------------------------------------------------------------------------
# reader: scanning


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


def _read_str(b: bytes | memoryview, p: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(b, p)
    p += 4
    if p + n > len(b):
        raise ValueError("string runs past its record")
    return bytes(b[p : p + n]).decode(), p + n


def _read_map(b: bytes | memoryview, p: int) -> tuple[dict[str, str], int]:
    (n,) = _U32.unpack_from(b, p)
    p += 4
    end = p + n
    if end > len(b):
        raise ValueError("map runs past its record")
    out: dict[str, str] = {}
    while p < end:
        k, p = _read_str(b, p)
        v, p = _read_str(b, p)
        out[k] = v
    return out, p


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
        raise McapFormatError(f"{path}: is a directory, not an MCAP file") from None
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
        except (ValueError, struct.error, KeyError, zstandard.ZstdError, UnicodeDecodeError,
                RuntimeError) as exc:
            scan.problem = f"bad {_op_name(op)} record at byte {p} ({exc})"
            break
        p = q
    return scan


def _op_name(op: int) -> str:
    return {
        _OP_HEADER: "header", _OP_SCHEMA: "schema", _OP_CHANNEL: "channel",
        _OP_MESSAGE: "message", _OP_CHUNK: "chunk", _OP_METADATA: "metadata",
    }.get(op, f"opcode 0x{op:02x}")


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


# --------------------------------------------------------------------------------------
# reader: decoding


_CLASS_CACHE: dict[tuple[str, bytes], type[Message] | None] = {}


def _message_class(schema: _SchemaInfo) -> type[Message] | None:
    """Class for ``schema``: the registered one when the name matches, else built from the
    file's FileDescriptorSet; ``None`` when it is not protobuf."""
    if schema.encoding != "protobuf":
        return None
    known = _channels.message_classes().get(schema.name)
    if known is not None:
        return known
    key = (schema.name, schema.data)
    if key in _CLASS_CACHE:
        return _CLASS_CACHE[key]
    cls: type[Message] | None = None
    try:
        fds = FileDescriptorSet.FromString(schema.data)
        pool = DescriptorPool()
        by_name = {fd.name: fd for fd in fds.file}

        def add(name: str) -> None:
            fd = by_name.pop(name, None)
            if fd is None:
                return
            for dep in fd.dependency:
                add(dep)
            pool.Add(fd)

        while by_name:
            add(next(iter(by_name)))
        cls = GetMessageClass(pool.FindMessageTypeByName(schema.name))
    except Exception as exc:  # malformed schema: the topic is skipped with a warning
        log.debug("cannot build class for %s: %s", schema.name, exc)
        cls = None
    _CLASS_CACHE[key] = cls
    return cls


_NP_TYPES: dict[int, Any] = {
    FieldDescriptor.TYPE_DOUBLE: np.float64,
    FieldDescriptor.TYPE_FLOAT: np.float32,
    FieldDescriptor.TYPE_INT64: np.int64,
    FieldDescriptor.TYPE_SINT64: np.int64,
    FieldDescriptor.TYPE_SFIXED64: np.int64,
    FieldDescriptor.TYPE_UINT64: np.uint64,
    FieldDescriptor.TYPE_FIXED64: np.uint64,
    FieldDescriptor.TYPE_INT32: np.int32,
    FieldDescriptor.TYPE_SINT32: np.int32,
    FieldDescriptor.TYPE_SFIXED32: np.int32,
    FieldDescriptor.TYPE_UINT32: np.uint32,
    FieldDescriptor.TYPE_FIXED32: np.uint32,
    FieldDescriptor.TYPE_BOOL: np.bool_,
    FieldDescriptor.TYPE_ENUM: np.int32,
}

Column = Callable[[list[Message]], list[tuple[str, Any]]]


def _is_repeated(f: FieldDescriptor) -> bool:
    rep = getattr(f, "is_repeated", None)
    if rep is not None:
        return bool(rep)
    return f.label == FieldDescriptor.LABEL_REPEATED  # protobuf < 6


def _to_py(value: Any) -> Any:
    """Nested message / repeated container -> plain dicts and lists."""
    if isinstance(value, Message):
        return {f.name: _to_py(getattr(value, f.name)) for f in value.DESCRIPTOR.fields}
    if hasattr(value, "__len__") and not isinstance(value, str | bytes):
        return [_to_py(v) for v in value]
    return value


def _column_builders(desc: Descriptor, prefix: str = "", depth: int = 0) -> list[Column]:
    """One builder per column of a message type; each maps decoded messages to columns."""
    out: list[Column] = []
    for f in desc.fields:
        name = prefix + f.name
        if _is_repeated(f):
            get = attrgetter(name)
            out.append(lambda ms, n=name, g=get: [(n, _obj([_to_py(g(m)) for m in ms]))])
        elif f.type == FieldDescriptor.TYPE_MESSAGE:
            sub = f.message_type
            if sub.full_name == "google.protobuf.Timestamp":
                gs, gn = attrgetter(name + ".seconds"), attrgetter(name + ".nanos")
                out.append(
                    lambda ms, n=name, gs=gs, gn=gn: [
                        (n, np.array(list(map(gs, ms)), np.int64) * 1_000_000_000
                         + np.array(list(map(gn, ms)), np.int64))
                    ]
                )
            elif depth < 4:
                out += _column_builders(sub, name + ".", depth + 1)
            else:
                get = attrgetter(name)
                out.append(lambda ms, n=name, g=get: [(n, _obj([_to_py(g(m)) for m in ms]))])
        elif f.type == FieldDescriptor.TYPE_ENUM:
            get = attrgetter(name)
            numbers = sorted(v.number for v in f.enum_type.values)
            names = [f.enum_type.values_by_number[v].name for v in numbers]
            nums_arr = np.array(numbers)
            out.append(
                lambda ms, n=name, g=get, nums=nums_arr, cats=names: _enum_cols(
                    n, np.array(list(map(g, ms)), np.int32), nums, cats
                )
            )
        elif f.type in (FieldDescriptor.TYPE_STRING, FieldDescriptor.TYPE_BYTES):
            get = attrgetter(name)
            out.append(lambda ms, n=name, g=get: [(n, _obj(list(map(g, ms))))])
        else:
            get = attrgetter(name)
            dt = _NP_TYPES.get(f.type, object)
            out.append(lambda ms, n=name, g=get, dt=dt: [(n, np.array(list(map(g, ms)), dt))])
    return out


def _obj(values: list[Any]) -> np.ndarray:
    arr = np.empty(len(values), dtype=object)
    arr[:] = values
    return arr


def _enum_cols(
    name: str, values: np.ndarray, numbers: np.ndarray, cats: list[str]
) -> list[tuple[str, Any]]:
    pos = np.searchsorted(numbers, values)
    pos_c = np.minimum(pos, len(numbers) - 1)
    codes = np.where(numbers[pos_c] == values, pos_c, -1)
    import pandas as pd

    return [(name, values), (name + "_name", pd.Categorical.from_codes(codes, categories=cats))]


_BUILDERS: dict[str, list[Column]] = {}


def _builders_for(cls: type[Message]) -> list[Column]:
    key = f"{cls.DESCRIPTOR.full_name}@{id(cls)}"
    b = _BUILDERS.get(key)
    if b is None:
        b = _BUILDERS[key] = _column_builders(cls.DESCRIPTOR)
    return b


def _frame(
    cls: type[Message], msgs: list[Message], log_times: list[int], run_epoch_ns: int
) -> pd.DataFrame:
    cols: dict[str, Any] = {}
    for build in _builders_for(cls):
        for name, values in build(msgs):
            cols[name] = values
    lt = np.array(log_times, dtype=np.uint64).astype(np.int64)
    t = cols.pop("t_sim_s", None)
    if t is None or t.dtype != np.float64:
        t = (lt - run_epoch_ns) / 1e9
    cols["log_time_ns"] = lt
    import pandas as pd

    return pd.DataFrame(cols, index=pd.Index(t, name="t_sim_s", dtype=np.float64))


# --------------------------------------------------------------------------------------
# reader: public API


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


def _recovery_note(scan: _Scan, nmsg: int, epoch: int | None) -> str:
    last = max((ts[-1] for ts in scan.times.values() if ts), default=None)
    if last is None:
        upto = ""
    elif epoch is not None:
        upto = f" up to t_sim={(last - epoch) / 1e9:.3f} s"
    else:
        upto = f" up to log_time={last} ns"
    return f"{scan.path}: {scan.problem}; recovered {nmsg} messages{upto}"


def _warn(notes: list[str], text: str, category: type[Warning] = McapReadWarning) -> None:
    notes.append(text)
    warnings.warn(text, category, stacklevel=3)


def _decode_channels(
    scan: _Scan, run_epoch_ns: int, only: Iterable[str] | None = None
) -> tuple[dict[str, pd.DataFrame], dict[str, str], int, list[str]]:
    """Decode the raw messages of ``scan`` to one DataFrame per channel (or of ``only``
    those topics: the rest is skipped undecoded, which is most of the cost saved).

    Returns (topic -> DataFrame, topic -> schema name, messages decoded, problems): every
    protobuf channel gets a frame (possibly empty); non-protobuf channels, undecodable
    schemas and messages that fail to decode are skipped and named in ``problems``."""
    problems: list[str] = []
    topics: dict[str, pd.DataFrame] = {}
    schemas: dict[str, str] = {}
    nmsg = 0
    wanted = None if only is None else set(only)
    for cid, ch in scan.channels.items():
        if wanted is not None and ch.topic not in wanted:
            continue
        schema = scan.schemas.get(ch.schema_id)
        datas = scan.datas[cid]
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
        try:
            msgs = list(map(cls.FromString, datas))
        except Exception:
            msgs, keep = [], []
            for i, d in enumerate(datas):
                try:
                    msgs.append(cls.FromString(d))
                    keep.append(i)
                except Exception:
                    continue
            problems.append(f"{scan.path}: {ch.topic}: {len(datas) - len(msgs)} messages "
                            "failed to decode, skipped")
            times = [times[i] for i in keep]
        nmsg += len(msgs)
        df = _frame(cls, msgs, times, run_epoch_ns)
        if not df.index.is_monotonic_increasing:
            df = df.sort_index(kind="stable")
        topics[ch.topic] = df
    return topics, schemas, nmsg, problems


def read_file(path: str | os.PathLike[str], topics: Iterable[str] | None = None) -> McapData:
    """Read one MCAP file into per-topic DataFrames (see :class:`McapData`); with
    ``topics``, decode only those (the rest of the file is scanned, not decoded).

    A file cut short (writer killed, torn chunk, bad CRC) is read up to the break and a
    warning says how much was recovered (also issued as :class:`McapRecoveryWarning`).
    Raises :class:`McapFormatError` for an empty or non-MCAP file, ``FileNotFoundError``
    when it does not exist.
    """
    scan = _scan_file(path)
    epoch = _run_epoch(scan.metadata)
    notes: list[str] = []
    frames, schemas, nmsg, problems = _decode_channels(scan, epoch or 0, topics)
    for text in problems:
        _warn(notes, text)
    if epoch is None and nmsg:
        _warn(notes, f"{scan.path}: no {RUN_METADATA} metadata with run_epoch_ns; t_sim_s of "
              "messages without a t_sim_s field is log_time / 1e9")
    if not scan.complete:
        total = sum(map(len, scan.times.values()))
        _warn(notes, _recovery_note(scan, total, epoch), McapRecoveryWarning)
    meta: dict[str, dict[str, str]] = {}
    for name, m in scan.metadata:
        meta[name] = m
    return McapData(
        path=scan.path, topics=frames, schemas=schemas, metadata=meta,
        metadata_records=list(scan.metadata), warnings=notes, complete=scan.complete,
        run_epoch_ns=epoch, profile=scan.profile, library=scan.library,
    )


RUN_FILES: tuple[str, ...] = ("plant.mcap", "controller.mcap")


def read_run(run_dir: str | os.PathLike[str], topics: Iterable[str] | None = None) -> RunData:
    """Read ``plant.mcap`` and ``controller.mcap`` of a run folder (see :class:`RunData`);
    ``topics`` limits what is decoded, as for :func:`read_file`.

    Raises :class:`RunFileMissingError` (a ``FileNotFoundError``) naming a missing file.
    """
    run = Path(run_dir)
    if not run.is_dir():
        raise RunFileMissingError(f"{run}: no such run folder")
    for name in RUN_FILES:
        if not (run / name).is_file():
            raise RunFileMissingError(f"{run}: run folder lacks {name}")
    wanted = None if topics is None else list(topics)
    plant = read_file(run / "plant.mcap", wanted)
    controller = read_file(run / "controller.mcap", wanted)
    merged = {**plant.topics, **controller.topics}
    return RunData(run, plant, controller, merged, [*plant.warnings, *controller.warnings])


class McapTail:
    """Incremental reader of a growing MCAP file (written by :class:`McapLog`).

    Each :meth:`poll` reads only the bytes added since the previous one and returns the
    messages of the complete records among them: topic -> DataFrame in the layout of
    :func:`read_file` (only topics with new messages). The offset of the next unread
    record is kept; a torn last record (a chunk still being written) is read again at the
    next poll, so the cost of a poll is the new bytes (plus at most one torn chunk), not
    the file size. Schemas, channels and metadata seen so far are kept (channels may be
    registered inside chunks), so the frames of all polls concatenated equal
    ``read_file(path).topics`` of the final file.

    A file that does not exist yet (or is shorter than the MCAP magic) gives ``{}``;
    :attr:`finished` becomes true at the data end record (the writer closed the file);
    a damaged record stops the tail for good and is named in :attr:`problem`. Raises
    :class:`McapFormatError` when the file does not start with the MCAP magic. Keeps the
    file open between polls; :meth:`close` (or ``with``) closes it.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.offset = 0
        """Byte offset of the next unread record (0 until the magic was read)."""
        self.finished = False
        """The data end record was read: the writer closed the file, nothing more comes."""
        self.problem = ""
        """Why the tail stopped early ("" unless a record was damaged)."""
        self.warnings: list[str] = []
        """Decoding problems (non-protobuf channels, undecodable messages), each once."""
        self.bytes_read = 0
        """Total bytes read from the file by all polls (for cost checks)."""
        self._scan = _Scan(self.path)
        self._fh: Any = None
        self._size_seen = -1  # file size at the last read (a torn tail is not re-read
        # until the file grows)

    # -- what is known so far ---------------------------------------------------------

    @property
    def metadata(self) -> dict[str, dict[str, str]]:
        """Metadata records read so far: name -> {key: value} (later records win)."""
        return {name: m for name, m in self._scan.metadata}

    @property
    def run_epoch_ns(self) -> int | None:
        """The ``auvlog.run`` record's ``run_epoch_ns`` once read (None before)."""
        return _run_epoch(self._scan.metadata)

    @property
    def schemas(self) -> dict[str, str]:
        """topic -> schema name of the channels registered so far."""
        out = {}
        for ch in self._scan.channels.values():
            sc = self._scan.schemas.get(ch.schema_id)
            if sc is not None:
                out[ch.topic] = sc.name
        return out

    @property
    def done(self) -> bool:
        """Nothing more will be read: finished, or stopped at a damaged record."""
        return self.finished or bool(self.problem)

    # -- reading ----------------------------------------------------------------------

    def poll(self) -> dict[str, pd.DataFrame]:
        """The messages added since the last poll (topic -> DataFrame, see the class)."""
        if self.done:
            return {}
        if self._fh is None:
            try:
                self._fh = open(self.path, "rb")  # noqa: SIM115 (closed in close())
            except FileNotFoundError:
                return {}
            except IsADirectoryError:
                raise McapFormatError(f"{self.path}: is a directory, not an MCAP file") from None
        size = os.fstat(self._fh.fileno()).st_size
        if size < self.offset:
            self.problem = f"file shrank to {size} bytes (below offset {self.offset})"
            return {}
        if size == self.offset or size == self._size_seen:
            return {}
        self._size_seen = size
        self._fh.seek(self.offset)
        raw = self._fh.read(size - self.offset)
        self.bytes_read += len(raw)
        buf = memoryview(raw)
        p = 0
        if self.offset == 0:
            if len(raw) < len(MAGIC):
                return {}
            if not raw.startswith(MAGIC):
                raise McapFormatError(f"{self.path}: not an MCAP file (no MCAP magic)")
            p = len(MAGIC)
        n = len(raw)
        scan = self._scan
        unpack_rec = _REC.unpack_from
        while p + 9 <= n:
            op, ln = unpack_rec(buf, p)
            q = p + 9 + ln
            if q > n:  # torn last record: read it again next time
                break
            if op in (_OP_DATA_END, _OP_FOOTER):
                self.finished = True
                p = q
                break
            try:
                _parse_record(scan, op, buf, p, q, True)
            except (ValueError, struct.error, KeyError, zstandard.ZstdError,
                    UnicodeDecodeError, RuntimeError) as exc:
                self.problem = (f"bad {_op_name(op)} record at byte {self.offset + p} "
                                f"({exc})")
                break
            p = q
        self.offset += p
        return self._take()

    def _take(self) -> dict[str, pd.DataFrame]:
        """Decode the messages collected in the scan and forget them (keep channels)."""
        scan = self._scan
        if not any(scan.times.values()):
            return {}
        topics, _schemas, _n, problems = _decode_channels(scan, self.run_epoch_ns or 0)
        for text in problems:
            if text not in self.warnings:
                self.warnings.append(text)
        for cid in scan.channels:
            scan.times[cid] = []
            scan.datas[cid] = []
        return {t: df for t, df in topics.items() if len(df)}

    def close(self) -> None:
        """Close the file (idempotent); a later :meth:`poll` opens it again."""
        if self._fh is not None:
            self._fh.close()
            self._fh = None

    def __enter__(self) -> McapTail:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def iter_messages(path: str | os.PathLike[str]) -> Iterator[tuple[str, int, Message]]:
    """Yield ``(topic, log_time_ns, decoded message)`` in log_time order (ties: per
    channel in file order, channels in registration order).

    Tolerant like :func:`read_file`: reads up to a break (then warns with
    :class:`McapRecoveryWarning`); undecodable messages are skipped."""
    full = _scan_file(path)
    classes: dict[int, type[Message] | None] = {}
    for cid, ch in full.channels.items():
        schema = full.schemas.get(ch.schema_id)
        classes[cid] = _message_class(schema) if schema is not None else None
    for topic, lt, cid, data in _ordered(full):
        cls = classes.get(cid)
        if cls is None:
            continue
        try:
            msg = cls.FromString(data)
        except Exception:
            continue
        yield topic, lt, msg
    if not full.complete:
        warnings.warn(_recovery_note(full, sum(map(len, full.times.values())),
                                     _run_epoch(full.metadata)),
                      McapRecoveryWarning, stacklevel=2)


def _ordered(scan: _Scan) -> Iterator[tuple[str, int, int, bytes]]:
    """Messages of a scan merged in log_time order (stable within a channel)."""
    import heapq

    def stream(cid: int, topic: str) -> Iterator[tuple[int, int, int, str, bytes]]:
        for i, (t, d) in enumerate(zip(scan.times[cid], scan.datas[cid], strict=True)):
            yield t, cid, i, topic, d

    streams = [stream(cid, ch.topic) for cid, ch in scan.channels.items()]
    for t, cid, _i, topic, d in heapq.merge(*streams):
        yield topic, t, cid, d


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
        metadata=scan.metadata, complete=scan.complete, problem=scan.problem,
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


def log_time_ns(run_epoch_ns: int, t_sim_s: float) -> int:
    """The time rule: MCAP log_time (ns) of a message at sim time ``t_sim_s`` (s)."""
    return run_epoch_ns + round(t_sim_s * 1e9)


__all__ = [
    "LIBRARY",
    "MAGIC",
    "RUN_FILES",
    "RUN_METADATA",
    "ChannelSummary",
    "FileSummary",
    "McapData",
    "McapFormatError",
    "McapLog",
    "McapReadWarning",
    "McapRecoveryWarning",
    "McapTail",
    "RunData",
    "RunFileMissingError",
    "file_descriptor_set",
    "iter_messages",
    "log_time_ns",
    "read_file",
    "read_run",
    "schema_fields",
    "summarize_file",
]
