"""Incremental reading of a growing MCAP file (:class:`McapTail`, the live follower's input)."""

from __future__ import annotations

import os
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

from auvlog.mcaplog.format import _OP_DATA_END, _OP_FOOTER, _REC, MAGIC, McapFormatError, _op_name
from auvlog.mcaplog.frames import _decode_channels
from auvlog.mcaplog.reader import (
    _RECORD_ERRORS,
    MAX_CHUNK_BYTES,
    _parse_record,
    _run_epoch,
    _Scan,
    open_regular,
)

#: Bytes one poll reads at most (more only for a record larger than this): a follower
#: that starts on a long file catches up in steps, with bounded memory.
TAIL_READ_BYTES = 16 * 2**20

if TYPE_CHECKING:
    import pandas as pd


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
        self._need = 0  # bytes of the record a poll's window cut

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
                self._fh = open_regular(self.path)  # closed in close()
            except FileNotFoundError:
                return {}
        size = os.fstat(self._fh.fileno()).st_size
        if size < self.offset:
            self.problem = f"file shrank to {size} bytes (below offset {self.offset})"
            return {}
        if size == self.offset or size == self._size_seen:
            return {}
        want = min(size - self.offset, max(TAIL_READ_BYTES, self._need))
        if self.offset + want == size:
            self._size_seen = size
        self._fh.seek(self.offset)
        raw = self._fh.read(want)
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
            if q > n:  # torn last record (or past this poll's window): again next time
                self._need = 9 + ln if ln <= MAX_CHUNK_BYTES + 4096 else 0
                break
            if op in (_OP_DATA_END, _OP_FOOTER):
                self.finished = True
                p = q
                break
            try:
                _parse_record(scan, op, buf, p, q, True)
            except _RECORD_ERRORS as exc:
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
