"""Protobuf decoding of scanned messages: message classes and message-by-message iteration.

The class of a channel is the registered one (:mod:`auvlog.channels`) when its schema name
matches, else one built from the file's own FileDescriptorSet.
"""

from __future__ import annotations

import logging
import os
import warnings
from collections.abc import Iterator

from google.protobuf.descriptor_pb2 import FileDescriptorSet
from google.protobuf.descriptor_pool import DescriptorPool
from google.protobuf.message import Message
from google.protobuf.message_factory import GetMessageClass

from auvlog import channels as _channels
from auvlog.mcaplog.format import McapRecoveryWarning
from auvlog.mcaplog.reader import _recovery_note, _run_epoch, _Scan, _scan_file, _SchemaInfo

# The package's logger: records keep the name they had before the split.
log = logging.getLogger(__package__)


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
    if not full.complete or full.skipped:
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
