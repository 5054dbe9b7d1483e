"""Controller types by name: the built-ins, installed plugins, and a user's own class.

``controller.type`` in a scenario (and a campaign case) is one of

* a registered name: the thesis' ``smc``, ``observer_smc``, ``waypoint``, or any class
  decorated with ``auvlog.sim.control.register`` in a module already imported;
* an installed plugin: a name in the ``auvlog.controllers`` entry-point group
  (``[project.entry-points."auvlog.controllers"] pid = "mypkg.heading:PidHeading"``);
* an import path ``"package.module:Class"`` (the module importable by the controller
  process: installed, or on PYTHONPATH);
* a file ``"path/to/file.py:Class"``, relative to the scenario's folder; the record keeps
  the absolute path, so both processes and every reader find the same file.

Each resolves to a ``auvlog.sim.control.Controller`` subclass, or a ``PluginError`` with one
line naming the type and what is wrong.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.metadata
import importlib.util
import sys
from pathlib import Path

from auvlog.sim.control import Controller, controller_types

#: The entry-point group installed packages register their controllers in.
ENTRY_POINT_GROUP = "auvlog.controllers"


class PluginError(ValueError):
    """A controller type that cannot be found or is not a Controller (one line)."""


def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def _module_from_file(path: Path) -> object:
    """Import a Python file once per process under a name derived from its path."""
    name = "auvlog_plugin_" + hashlib.sha1(str(path).encode()).hexdigest()[:12]
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise PluginError(f"{path}: cannot import it as a Python module")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as exc:
        del sys.modules[name]
        raise PluginError(f"{path}: import failed: {type(exc).__name__}: {exc}") from None
    return module


def _load(name: str) -> object:
    """The object ``name`` ("module:Attr" or "file.py:Attr") points at."""
    where, _, attr = name.rpartition(":")
    if not where or not attr:
        raise PluginError(f"controller type {name!r}: expected NAME, MODULE:CLASS or "
                          "FILE.py:CLASS")
    if where.endswith(".py"):
        path = Path(where)
        if not path.is_file():
            raise PluginError(f"controller type {name!r}: no such file {where}")
        module = _module_from_file(path.resolve())
    else:
        try:
            module = importlib.import_module(where)
        except Exception as exc:
            raise PluginError(f"controller type {name!r}: cannot import {where}: "
                              f"{type(exc).__name__}: {exc}") from None
    try:
        return getattr(module, attr)
    except AttributeError:
        raise PluginError(f"controller type {name!r}: {where} has no {attr}") from None


def absolute_type(name: str, base_dir: Path) -> str:
    """``name`` with a relative ``file.py`` part made absolute against ``base_dir``."""
    where, sep, attr = name.rpartition(":")
    if sep and where.endswith(".py") and not Path(where).is_absolute():
        return f"{(base_dir / where).resolve()}:{attr}"
    return name


def resolve_controller(name: str) -> type[Controller]:
    """The controller class ``name`` stands for (see the module docstring)."""
    known = controller_types()
    if name in known:
        return known[name]
    eps = _entry_points()
    if name in eps:
        target = eps[name].value
        try:
            obj = eps[name].load()
        except Exception as exc:
            raise PluginError(f"controller type {name!r} (entry point {target}): "
                              f"{type(exc).__name__}: {exc}") from None
    elif ":" in name:
        obj = _load(name)
    else:
        raise PluginError(f"unknown controller type {name!r} (known: "
                          f"{', '.join(sorted({*known, *eps}))}; or MODULE:CLASS, "
                          "FILE.py:CLASS)")
    if not (isinstance(obj, type) and issubclass(obj, Controller)):
        raise PluginError(f"controller type {name!r}: {obj!r} is not a subclass of "
                          "sim.control.Controller")
    if not hasattr(obj, "Params"):
        raise PluginError(f"controller type {name!r}: {obj.__name__} has no Params "
                          "dataclass")
    return obj


def available() -> dict[str, str]:
    """Name -> where it comes from, for ``auvlog controllers``: built-in and installed."""
    out = {n: f"{c.__module__}:{c.__qualname__}" for n, c in controller_types().items()}
    for n, ep in _entry_points().items():
        out.setdefault(n, f"{ep.value} (entry point)")
    return out
