"""auvlog: the run record, channels, MCAP, MAVLink link and run folders (layer 2), and
the applications on top of everything: the command line (:mod:`auvlog.cli`) and
campaigns (:mod:`auvlog.campaign`). The layers: docs/architecture.md.

The DataFrame API is public here (``from auvlog import read_run``): :func:`read_run`
(both MCAP files of a run folder, one pandas DataFrame per topic, indexed by sim time),
:func:`read_file`, :func:`read_record` (the run record), :class:`RunData`,
:class:`McapData`. The names are imported on first use (module ``__getattr__``), so the
plant and controller processes, which import ``auvlog`` submodules, do not load pandas
through this package.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

#: public name -> module that defines it (imported when the name is first used)
_LAZY = {
    "read_run": "auvlog.mcaplog",
    "read_file": "auvlog.mcaplog",
    "RunData": "auvlog.mcaplog",
    "McapData": "auvlog.mcaplog",
    "read_record": "auvlog.record",
}

__all__ = ["McapData", "RunData", "__version__", "read_file", "read_record", "read_run"]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'auvlog' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY])
