"""MCAP telemetry: a fast crash-safe protobuf writer and a tolerant reader to pandas.

Modules, one concept each:

- :mod:`~auvlog.mcaplog.format`: magic, opcodes, record layouts, errors, the time rule
  (``log_time = run_epoch_ns + round(t_sim_s * 1e9)``, docs/channels.md);
- :mod:`~auvlog.mcaplog.writer`: :class:`McapLog`, chunks, flushing;
- :mod:`~auvlog.mcaplog.summary`: the summary section and footer a writer closes with;
- :mod:`~auvlog.mcaplog.rows`: :class:`~auvlog.mcaplog.rows.RowLog`, messages a loop
  queues as rows of plain values, encoded when their chunk closes (off the step);
- :mod:`~auvlog.mcaplog.reader`: the linear scan of records and chunks (recovers files
  without footer);
- :mod:`~auvlog.mcaplog.decode`: protobuf classes from schemas, :func:`iter_messages`;
- :mod:`~auvlog.mcaplog.columns`: protobuf messages to columns and DataFrames;
- :mod:`~auvlog.mcaplog.frames`: :func:`read_file`, :func:`read_run`, :class:`McapData`,
  :class:`RunData`;
- :mod:`~auvlog.mcaplog.stream`: :class:`~auvlog.mcaplog.stream.McapStream`, a file (or a
  run, :func:`~auvlog.mcaplog.stream.iter_run`) read in batches of chunks, memory bounded;
- :mod:`~auvlog.mcaplog.tail`: :class:`McapTail`, incremental reading of a growing file;
- :mod:`~auvlog.mcaplog.inspect`: summaries for ``auvlog inspect``.

Import from this package; the names below are its public API.
"""

from auvlog.mcaplog.decode import iter_messages
from auvlog.mcaplog.format import (
    LIBRARY,
    MAGIC,
    RUN_METADATA,
    McapFormatError,
    McapReadWarning,
    McapRecoveryWarning,
    RunFileMissingError,
    file_descriptor_set,
    log_time_ns,
)
from auvlog.mcaplog.frames import (
    RAW_TOPICS,
    RUN_FILES,
    McapData,
    RunData,
    external_controller,
    read_file,
    read_run,
    run_files,
)
from auvlog.mcaplog.inspect import ChannelSummary, FileSummary, schema_fields, summarize_file
from auvlog.mcaplog.tail import McapTail
from auvlog.mcaplog.writer import LogWriteError, McapLog

__all__ = [
    "LIBRARY",
    "MAGIC",
    "RAW_TOPICS",
    "RUN_FILES",
    "RUN_METADATA",
    "ChannelSummary",
    "FileSummary",
    "LogWriteError",
    "McapData",
    "McapFormatError",
    "McapLog",
    "McapReadWarning",
    "McapRecoveryWarning",
    "McapTail",
    "RunData",
    "RunFileMissingError",
    "external_controller",
    "file_descriptor_set",
    "iter_messages",
    "log_time_ns",
    "read_file",
    "read_run",
    "run_files",
    "schema_fields",
    "summarize_file",
]
