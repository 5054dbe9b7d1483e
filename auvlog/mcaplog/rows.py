"""Messages queued as rows of plain values, encoded when their chunk closes (:class:`RowLog`).

A SIL loop's step appends one tuple per message it logs: the message's *fill* first, then
the step's values (plain floats and ints, a datagram's bytes). Nothing is encoded in the
step: when the chunk closes (every ``flush_sim_s`` of sim time at the latest, see
:meth:`RowLog.tick`, or when the writer's background thread finds it ``flush_interval_s``
wall seconds old), the queued rows are turned into messages by their fills, serialised and
framed in one batch, then the chunk is compressed and handed to the OS in one ``write``.
So a SIGKILL loses the rows since the last close: at most ``flush_sim_s`` of sim time plus
one step, as :class:`~auvlog.mcaplog.writer.McapLog` promises for its open chunk.

A fill is ``fill(row) -> (topic, message, t_sim_s) items``, the items
:meth:`McapLog.write_many <auvlog.mcaplog.writer.McapLog.write_many>` takes; it may set
the fields of one message object it reuses (each item is serialised before the next row
is filled). The messages a file holds, their order, log times and bytes are those the
same calls would write message by message (``tests/test_rowlog.py``): a direct
:meth:`~RowLog.write` first encodes the rows queued before it.

Rows must hold values that do not change after the step (no reused buffers or arrays).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable
from typing import Any

from google.protobuf.message import Message

from auvlog.mcaplog.format import _MSG, _MSG_FIXED, _OP_MESSAGE, _U64_MAX
from auvlog.mcaplog.writer import McapLog

#: A row's first element: its values (the whole row, fill included) to log items.
Fill = Callable[[tuple[Any, ...]], Iterable[tuple[str, Message, float | None]]]
#: Rows queued at most before a tick closes the chunk (a flood of datagrams between
#: steps: bounded memory; ~150 bytes a row).
MAX_ROWS = 4096
_INF = float("inf")


class RowLog(McapLog):
    """:class:`McapLog` whose loop queues rows (:meth:`queue`) and says when a step is
    logged (:meth:`tick`); the rows are encoded when the chunk closes. ``max_rows``: rows
    queued at most before a tick closes the chunk. Other arguments: :class:`McapLog`'s."""

    def __init__(self, *args: Any, max_rows: int = MAX_ROWS, **kwargs: Any) -> None:
        self._rows: deque[tuple[Any, ...]] = deque()
        self._rows_t0: float | None = None  # sim s of the first tick with rows queued
        self._max_rows = max_rows
        super().__init__(*args, **kwargs)
        self._flush_sim_s = _INF if self._flush_sim_ns == _U64_MAX else self._flush_sim_ns / 1e9

    def queue(self, rows: Iterable[tuple[Any, ...]]) -> None:
        """Queue rows ``(fill, value, ...)``: no encoding now (thread-safe: a deque)."""
        self._rows.extend(rows)

    def tick(self, t_sim_s: float) -> None:
        """The loop logged its step at ``t_sim_s`` (s): close the chunk (rows encoded)
        once the rows queued span ``flush_sim_s`` of sim time, the chunk is due (wall
        age, marked by the background thread) or ``max_rows`` rows wait."""
        t0 = self._rows_t0
        if t0 is None:
            if self._rows:
                self._rows_t0 = t_sim_s
                if self._deadline == _INF:
                    self._deadline = time.monotonic() + self._flush_interval
        elif (t_sim_s - t0 >= self._flush_sim_s or self._due
              or len(self._rows) >= self._max_rows):
            self.flush()

    def write_many(self, items: Iterable[tuple[str, Message, float | None]]) -> None:
        """:meth:`McapLog.write_many`, after the rows queued before it (file order is
        call order)."""
        if self._rows and not self._closed:
            with self._lock:
                self._encode_rows()
        super().write_many(items)

    # -- internals ----------------------------------------------------------------------

    def _pending(self) -> bool:
        return self._nmsg_chunk > 0 or bool(self._rows)

    def _encode_rows(self) -> None:
        """The rows queued so far into the open chunk (lock held; rows queued meanwhile
        by the loop's thread wait for the next close)."""
        rows = self._rows
        n = len(rows)
        if self.error is not None:  # broken: nothing more reaches the file
            rows.clear()
            return
        if not n:
            return
        pop = rows.popleft
        # one loop, straight into the chunk (McapLog._pack + _add without their lists):
        # each row is filled once the previous one's items are serialised, so a fill may
        # reuse its message object
        buf, chans, epoch, head = self._buf, self._chans, self.run_epoch_ns, _MSG.pack
        count = 0
        for _ in range(n):
            row = pop()
            for topic, message, t_sim_s in row[0](row):
                ch = chans.get(topic) or self._register(topic, message)
                if type(message) is not ch.cls:
                    raise TypeError(f"{topic} takes {ch.cls.DESCRIPTOR.full_name}, "
                                    f"got {type(message).__name__}")
                data = message.SerializeToString()
                t = epoch + round((message.t_sim_s if t_sim_s is None else t_sim_s) * 1e9)
                ch.index += (t, len(buf))
                buf += head(_OP_MESSAGE, _MSG_FIXED + len(data), ch.id,
                            next(ch.seq) & 0xFFFFFFFF, t, t)
                buf += data
                if not count and not self._nmsg_chunk:
                    self._chunk_t0 = t
                    self._deadline = min(self._deadline,
                                         time.monotonic() + self._flush_interval)
                count += 1
        self._nmsg_chunk += count

    def _close_chunk(self) -> None:
        self._encode_rows()
        self._rows_t0 = None
        super()._close_chunk()
