"""MCAP wire format shared by the writer, the reader and the tail.

Magic, opcodes, record layouts, the error and warning classes, and the small helpers that
pack and unpack strings and maps.

Time rule (docs/channels.md): every message is stamped

    log_time = publish_time = run_epoch_ns + round(t_sim_s * 1e9)      [ns]

where ``run_epoch_ns`` is the wall-clock start of the run (ns since the Unix epoch), the same
for both processes of a run and stored in each file's ``auvlog.run`` metadata record. The
wall clock of each message is in its own ``wall_time_ns`` field.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping

from google.protobuf.descriptor import FileDescriptor
from google.protobuf.descriptor_pb2 import FileDescriptorSet
from google.protobuf.message import Message

from auvlog import __version__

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


def log_time_ns(run_epoch_ns: int, t_sim_s: float) -> int:
    """The time rule: MCAP log_time (ns) of a message at sim time ``t_sim_s`` (s)."""
    return run_epoch_ns + round(t_sim_s * 1e9)


# --------------------------------------------------------------------------------------
# record unpacking helpers (reader side)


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


def _op_name(op: int) -> str:
    return {
        _OP_HEADER: "header", _OP_SCHEMA: "schema", _OP_CHANNEL: "channel",
        _OP_MESSAGE: "message", _OP_CHUNK: "chunk", _OP_METADATA: "metadata",
    }.get(op, f"opcode 0x{op:02x}")
