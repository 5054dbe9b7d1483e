"""MCAP writer (:class:`McapLog`): fast and crash-safe.

Records are packed directly (no per-message record objects), chunks are zstd-compressed,
closed when they reach ``chunk_size`` bytes, when the oldest buffered message is
``flush_interval_s`` wall seconds old (a background thread also closes an idle chunk), or
when the buffered messages span ``flush_sim_s`` of sim time (a lockstep run goes many
times faster than the wall clock), and each closed chunk goes to the OS in one ``write``.
A writer killed with SIGKILL therefore loses at most about ``flush_interval_s`` of wall
time and ``flush_sim_s`` of sim time; the file then has no summary/footer and the reader
recovers everything before the break.

The file is created with mode 0600: it holds the run's signed datagrams, which a local
process must not read and echo (docs/reliability.md). A write that fails (a full disk)
raises :class:`LogWriteError` once, naming the file; the log is broken from then on:
later writes are dropped and :meth:`McapLog.close` writes no summary, so the file stays
what a killed writer leaves, readable up to its last whole chunk.
"""

from __future__ import annotations

import atexit
import contextlib
import itertools
import logging
import os
import struct
import threading
import time
import zlib
from collections.abc import Iterable, Mapping
from pathlib import Path
from types import TracebackType

import zstandard
from google.protobuf.message import Message

from auvlog import __version__
from auvlog import channels as _channels
from auvlog.mcaplog.format import (
    _CHUNK_HEAD,
    _MSG,
    _MSG_FIXED,
    _OP_CHANNEL,
    _OP_CHUNK,
    _OP_CHUNK_INDEX,
    _OP_DATA_END,
    _OP_HEADER,
    _OP_MESSAGE,
    _OP_MESSAGE_INDEX,
    _OP_METADATA,
    _OP_METADATA_INDEX,
    _OP_SCHEMA,
    _U16,
    _U32,
    _U64,
    _U64_MAX,
    LIBRARY,
    MAGIC,
    RUN_METADATA,
    _map_str,
    _record,
    _str,
    file_descriptor_set,
)
from auvlog.mcaplog.summary import summary_and_footer

# The package's logger: records keep the name they had before the split.
log = logging.getLogger(__package__)


class LogWriteError(OSError):
    """Writing the MCAP file failed (errno, strerror and filename of the OS error)."""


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
    ``flush_sim_s``: sim seconds of messages (by log time) after which the open chunk is
    closed (None: no such bound), the same bound in sim time.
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
        flush_sim_s: float | None = None,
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
        self._flush_sim_ns = _U64_MAX if flush_sim_s is None else round(flush_sim_s * 1e9)
        self._chunk_t0 = 0  # log time (ns) of the open chunk's first message
        self._compression = compression
        self._zstd = zstandard.ZstdCompressor(level=zstd_level) if compression else None
        # re-entrant: a subclass encodes queued messages while closing a chunk
        self._lock = threading.RLock()
        #: The write error that broke the log (raised once), or None.
        self.error: LogWriteError | None = None
        self._error_raised = False
        fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        os.fchmod(fd, 0o600)  # a file that existed keeps its mode otherwise
        self._fh = open(fd, "wb", buffering=0)  # noqa: SIM115 (closed in close())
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

        meta = {k: dict(v) for k, v in (metadata or {}).items()}
        run = meta.pop(RUN_METADATA, {})
        run = {
            "run_epoch_ns": str(run_epoch_ns),
            "auvlog_version": __version__,
            "pid": str(os.getpid()),
            **run,
        }
        try:
            self._emit(MAGIC + _record(_OP_HEADER, _str(profile) + _str(LIBRARY)))
            self._write_metadata(RUN_METADATA, run)
            for name, data in meta.items():
                self._write_metadata(name, data)
        except BaseException:
            self._closed = True
            with contextlib.suppress(OSError):
                self._fh.close()
            raise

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
        self.write_many(((topic, message, t_sim_s),))

    def write_many(self, items: Iterable[tuple[str, Message, float | None]]) -> None:
        """Log (topic, message, t_sim_s) items as :meth:`write` does, in one go: one lock
        and one chunk check for all of them (a step's messages). Each message is
        serialised here: reusing one message object across items is fine."""
        recs = self._pack(items)
        if not recs:
            return
        with self._lock:
            if self._closed:
                raise ValueError(f"{self.path}: write after close")
            if self.error is not None:
                self._raise_once()
                return
            self._add(recs)
            if self._nmsg_chunk > 1 and (len(self._buf) >= self._chunk_size or self._due
                                         or recs[-1][1] - self._chunk_t0 >= self._flush_sim_ns):
                self._close_chunk()

    def metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a metadata record ``name`` with string keys/values (goes to the OS now)."""
        with self._lock:
            if self._closed:
                raise ValueError(f"{self.path}: metadata after close")
            if self.error is not None:
                self._raise_once()
                return
            self._write_metadata(name, data)

    def flush(self) -> None:
        """Close the open chunk and hand everything written so far to the OS."""
        with self._lock:
            if self._closed:
                return
            if self.error is not None:
                self._raise_once()
                return
            self._close_chunk()

    def close(self) -> None:
        """Close the open chunk, write the summary and footer, close the file. Idempotent.
        A broken log (:attr:`error`) is only closed; a write error here is raised once."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                if self.error is None:
                    self._close_chunk()
                    self._write_summary()
            except LogWriteError:
                self._error_raised = False  # raised below, once the file is closed
            finally:
                with contextlib.suppress(OSError):  # what a full disk could not take
                    self._fh.close()
        atexit.unregister(self.close)
        self._stop.set()
        if self._flusher is not threading.current_thread():
            self._flusher.join(timeout=2.0)
        self._raise_once()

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

    def _raise_once(self) -> None:
        """Raise the error that broke the log, the first time only (lock held or closed)."""
        if self.error is not None and not self._error_raised:
            self._error_raised = True
            raise self.error

    def _pack(self, items: Iterable[tuple[str, Message, float | None]]
              ) -> list[tuple[_Chan, int, bytes, bytes]]:
        """Each item serialised, with its channel, log time and record head (no lock:
        a bad item raises before anything is added)."""
        recs = []
        for topic, message, t_sim_s in items:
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
                head = _MSG.pack(_OP_MESSAGE, _MSG_FIXED + len(data), ch.id,
                                 next(ch.seq) & 0xFFFFFFFF, t, t)
            except (ValueError, OverflowError, struct.error, TypeError) as exc:
                raise ValueError(f"{topic}: bad sim time t_sim_s={t_sim_s!r}: {exc}") from None
            recs.append((ch, t, head, data))
        return recs

    def _add(self, recs: list[tuple[_Chan, int, bytes, bytes]]) -> None:
        """Packed records into the open chunk (lock held; the caller closes it)."""
        buf = self._buf
        for ch, t, head, data in recs:
            ch.index += (t, len(buf))
            buf += head
            buf += data
        if recs and self._nmsg_chunk == 0:
            self._deadline = min(self._deadline, time.monotonic() + self._flush_interval)
            self._chunk_t0 = recs[0][1]
        self._nmsg_chunk += len(recs)

    def _write_os(self, data: bytes | bytearray) -> None:
        """All of data to the OS; an OS error breaks the log (:attr:`error`) and is raised."""
        view = memoryview(data)
        try:
            while view:
                n = self._fh.write(view)
                if n is None:  # pragma: no cover - only for non-blocking files
                    n = 0
                view = view[n:]
        except OSError as exc:
            self.error = LogWriteError(exc.errno, exc.strerror, str(self.path))
            self._error_raised = True
            raise self.error from None

    def _emit(self, data: bytes | bytearray) -> None:
        """Write bytes of the data section straight to the OS (unbuffered file)."""
        self._crc = zlib.crc32(data, self._crc)
        self._write_os(data)
        self._pos += len(data)

    def _register(self, topic: str, message: Message) -> _Chan:
        spec = _channels.get(topic)
        # the message's own class: the registered one, or a schema made for the run
        # (/controller/internals, auvlog.internals)
        cls = type(message)
        with self._lock:
            ch = self._chans.get(topic)
            if ch is not None:
                return ch
            name = str(cls.DESCRIPTOR.full_name)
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

    def _pending(self) -> bool:
        """Messages wait in the open chunk (a subclass adds its queued ones)."""
        return self._nmsg_chunk > 0

    def _flush_loop(self) -> None:
        # A busy writer thread closes the chunk itself when it sees ``_due`` (no lock
        # contention on the hot path); an idle one gets its chunk closed here a tick later.
        interval = max(0.01, self._flush_interval / 4)
        while not self._stop.wait(interval):
            if not self._pending():
                continue
            if self._deadline == float("inf"):  # queued by a loop that set no deadline
                self._deadline = time.monotonic() + self._flush_interval
            if time.monotonic() >= self._deadline:
                if not self._due:
                    self._due = True
                    continue
                with self._lock:
                    if (
                        not self._closed
                        and self.error is None
                        and self._pending()
                        and time.monotonic() >= self._deadline
                    ):
                        try:
                            self._close_chunk()
                        except LogWriteError:
                            # the writer thread raises it at its next write or close
                            self._error_raised = False
                            return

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
        self._write_os(summary_and_footer(
            self._pos, self._schema_records, self._channel_records, self._counts,
            (self._start_time, self._end_time), self._chunk_indexes, self._metadata_indexes))
