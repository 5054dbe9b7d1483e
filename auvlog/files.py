"""Atomic file writes: a reader (another process, a crash) never sees half a file.

Every file the project writes whole (manifests, run records, campaign rows and tables,
.rrd recordings) goes through ``atomic_path``: written under a temporary name in the
same folder, then renamed over the final name, which POSIX makes atomic. On an error
the temporary file is removed, so nothing half-made is left behind, and the error names
the final file (a full disk: "cannot write runs/x/manifest.json").
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any


def temp_path(final: str | os.PathLike[str]) -> Path:
    """The temporary name ``final`` is written under (hidden, per process, same folder)."""
    final = Path(final)
    return final.with_name(f".{final.name}.{os.getpid()}.tmp")


@contextlib.contextmanager
def atomic_path(final: str | os.PathLike[str]) -> Iterator[Path]:
    """A temporary path next to ``final``; renamed to ``final`` when the block succeeds."""
    tmp = temp_path(final)
    try:
        yield tmp
        os.replace(tmp, final)
    except OSError as exc:
        if exc.filename in (None, str(tmp), tmp):
            # name the file the caller asked for, not the temporary one (a full disk)
            raise type(exc)(exc.errno, exc.strerror, str(final)) from None
        raise
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def write_text_atomic(path: str | os.PathLike[str], text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_json_atomic(path: str | os.PathLike[str], data: Any, **dumps: Any) -> None:
    """``data`` as JSON (``dumps`` passed to ``json.dumps``, e.g. ``indent=2``)."""
    write_text_atomic(path, json.dumps(data, **dumps) + "\n")
