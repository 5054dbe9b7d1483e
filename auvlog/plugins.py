"""Controller and vehicle types by name: the built-ins, installed plugins, a user's class.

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

``[vehicle] type`` resolves the same four ways to an ``auvlog.sim.vehicles.Vehicle``
subclass (built-in ``aries`` and ``remus100``; entry point group ``auvlog.vehicles``).

Resolving a type *runs its code*: a plugin module or file is imported. Only a launch does
that (the scenario's parser, the controller process, the in-process loop, a campaign);
a reader of a run folder never calls this module: the record carries what readers need
as data (``schema_of``: the declared name, task kind and parameter schema), and a record
read from a file holds its parameters as plain data until ``controller_of`` turns them
back into the class's ``Params`` at a launch.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import importlib.util
import os
import sys
import typing
from pathlib import Path
from typing import Any

from auvlog.record import ControllerSchema, ParamField, RunRecord
from auvlog.recorddata import from_data, to_data
from auvlog.sim.control import Controller, controller_types
from auvlog.sim.vehicles import Vehicle, vehicle_types

#: The entry-point group installed packages register their controllers in.
ENTRY_POINT_GROUP = "auvlog.controllers"
#: ... and their vehicles in.
VEHICLE_ENTRY_POINT_GROUP = "auvlog.vehicles"


class PluginError(ValueError):
    """A controller or vehicle type that cannot be found or is not one (one line)."""


#: (group, sys.path) -> its entry points: scanning every installed distribution's
#: metadata costs ~25 ms, and a campaign worker resolves its plugin three times a run
#: (the scenario, the record's controller, the autopilot): 0.1 s of a 1 s draw.
_EP_CACHE: dict[tuple[str, tuple[str, ...]], dict[str, Any]] = {}


def _entry_points(group: str = ENTRY_POINT_GROUP) -> dict[str, importlib.metadata.EntryPoint]:
    """The installed entry points of ``group`` by name, scanned once per ``sys.path``."""
    key = (group, tuple(sys.path))
    if key not in _EP_CACHE:
        # here: a built-in controller never needs the package metadata (its import is a
        # tenth of a SIL process's start-up)
        import importlib.metadata

        _EP_CACHE[key] = {ep.name: ep for ep in importlib.metadata.entry_points(group=group)}
    return dict(_EP_CACHE[key])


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


def _load(name: str, kind: str = "controller") -> object:
    """The object ``name`` ("module:Attr" or "file.py:Attr") points at."""
    where, _, attr = name.rpartition(":")
    if not where or not attr:
        raise PluginError(f"{kind} type {name!r}: expected NAME, MODULE:CLASS or "
                          "FILE.py:CLASS")
    if where.endswith(".py"):
        path = Path(where)
        if not path.is_file():
            raise PluginError(f"{kind} type {name!r}: no such file {where}")
        module = _module_from_file(path.resolve())
    else:
        try:
            module = importlib.import_module(where)
        except Exception as exc:
            raise PluginError(f"{kind} type {name!r}: cannot import {where}: "
                              f"{type(exc).__name__}: {exc}") from None
    try:
        return getattr(module, attr)
    except AttributeError:
        raise PluginError(f"{kind} type {name!r}: {where} has no {attr}") from None


#: Set to "1" (by ``auvlog --allow-plugin-path``, inherited by every process it starts)
#: to let a scenario name a plugin file outside its own folder.
ALLOW_PATH_ENV = "AUVLOG_ALLOW_PLUGIN_PATH"


def outside_allowed() -> bool:
    return os.environ.get(ALLOW_PATH_ENV) == "1"


#: The plugin files the user named on the command line (``--controller FILE.py:CLASS``,
#: ``auvlog compare FILE.py:CLASS``), os.pathsep-separated: asked for by name, so allowed
#: wherever they lie, in this process and the ones it starts (campaign workers re-read
#: their scenarios).
ALLOWED_FILES_ENV = "AUVLOG_PLUGIN_FILES"


def named_by_user(name: str, base_dir: Path) -> str:
    """A type the user typed (not read from a file): a ``FILE.py`` part made absolute
    against ``base_dir`` (the working folder) and allowed outside any scenario's folder."""
    where, sep, attr = name.rpartition(":")
    if not (sep and where.endswith(".py")):
        return name
    path = str((base_dir / where).resolve())
    files = [f for f in os.environ.get(ALLOWED_FILES_ENV, "").split(os.pathsep) if f]
    if path not in files:
        os.environ[ALLOWED_FILES_ENV] = os.pathsep.join([*files, path])
    return f"{path}:{attr}"


def _allowed(path: Path) -> bool:
    return outside_allowed() or str(path) in os.environ.get(ALLOWED_FILES_ENV, "").split(
        os.pathsep)


def absolute_type(name: str, base_dir: Path) -> str:
    """``name`` with a relative ``file.py`` part made absolute against ``base_dir``.

    The file must be inside ``base_dir`` (the scenario's folder, symlinks resolved), so
    that the code a scenario runs is in the folder one looks at before launching it;
    anywhere else (``/tmp/x.py``, ``../../x.py``) only with ``outside_allowed()``."""
    where, sep, attr = name.rpartition(":")
    if not (sep and where.endswith(".py")):
        return name
    path = (base_dir / where).resolve()
    if not _allowed(path) and not path.is_relative_to(base_dir.resolve()):
        raise PluginError(f"type {name!r}: {path} is outside the scenario's "
                          f"folder {base_dir.resolve()}; put the plugin beside the scenario "
                          "or run auvlog --allow-plugin-path (it runs that file's code)")
    return f"{path}:{attr}"


def _resolve(name: str, kind: str, known: dict[str, type], group: str, base: type) -> type:
    """The class ``name`` stands for among ``known``, the entry points of ``group`` and
    MODULE:CLASS / FILE.py:CLASS: a subclass of ``base`` with a ``Params`` dataclass."""
    if name in known:
        return known[name]
    eps = _entry_points(group)
    if name in eps:
        target = eps[name].value
        try:
            obj = eps[name].load()
        except Exception as exc:
            raise PluginError(f"{kind} type {name!r} (entry point {target}): "
                              f"{type(exc).__name__}: {exc}") from None
    elif ":" in name:
        obj = _load(name, kind)
    else:
        raise PluginError(f"unknown {kind} type {name!r} (known: "
                          f"{', '.join(sorted({*known, *eps}))}; or MODULE:CLASS, "
                          "FILE.py:CLASS)")
    if not (isinstance(obj, type) and issubclass(obj, base)):
        raise PluginError(f"{kind} type {name!r}: {obj!r} is not a subclass of "
                          f"{base.__module__}.{base.__qualname__}")
    if not hasattr(obj, "Params"):
        raise PluginError(f"{kind} type {name!r}: {obj.__name__} has no Params "
                          "dataclass")
    return obj


def resolve_controller(name: str) -> type[Controller]:
    """The controller class ``name`` stands for (see the module docstring)."""
    return _resolve(name, "controller", controller_types(), ENTRY_POINT_GROUP, Controller)


def resolve_vehicle(name: str) -> type[Vehicle]:
    """The vehicle class ``name`` stands for (see the module docstring)."""
    return _resolve(name, "vehicle", vehicle_types(), VEHICLE_ENTRY_POINT_GROUP, Vehicle)


def _available(known: dict[str, type], group: str) -> dict[str, str]:
    out = {n: f"{c.__module__}:{c.__qualname__}" for n, c in known.items()}
    for n, ep in _entry_points(group).items():
        out.setdefault(n, f"{ep.value} (entry point)")
    return out


def available() -> dict[str, str]:
    """Name -> where it comes from, for ``auvlog controllers``: built-in and installed."""
    return _available(controller_types(), ENTRY_POINT_GROUP)


def available_vehicles() -> dict[str, str]:
    """Name -> where it comes from, for ``auvlog vehicles``: built-in and installed."""
    return _available(vehicle_types(), VEHICLE_ENTRY_POINT_GROUP)


# ---------------------------------------------------------------- launch side only


def _type_text(tp: Any) -> str:
    return tp.__name__ if isinstance(tp, type) else str(tp).replace("typing.", "")


def _default(f: dataclasses.Field) -> Any:
    if f.default is not dataclasses.MISSING:
        return to_data(f.default)
    if f.default_factory is not dataclasses.MISSING:
        return to_data(f.default_factory())
    return None


def _fields(cls: type, path: tuple[str, ...]) -> list[tuple[tuple[str, ...], str, Any]]:
    """(path, annotation text, default) of each leaf field of a Params dataclass."""
    out = []
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp = hints.get(f.name, Any)
        if dataclasses.is_dataclass(tp):
            out += _fields(tp, (*path, f.name))
        else:
            out.append(((*path, f.name), _type_text(tp), _default(f)))
    return out


def schema_of(cls: type[Controller], params: Any) -> ControllerSchema:
    """The controller as data for the record: declared name, task kind, and each
    parameter's name, type, default and (where tunable) MAVLink id and bounds."""
    from auvlog.mission.params import tunables

    by_path = {t.path: t for t in tunables(params).values()}
    fields = []
    for path, tp, default in _fields(type(params), ()):
        t = by_path.get(path)
        fields.append(ParamField(".".join(path), tp, default, t and t.name, t and t.lo,
                                 t and t.hi))
    return ControllerSchema(f"{cls.__module__}:{cls.__qualname__}", cls.task_kind,
                            tuple(fields))


def controller_of(rec: RunRecord) -> tuple[type[Controller], Any]:
    """Launch side: the record's controller class (importing a plugin) and its ``Params``
    (from the record's data when the record was read from a file)."""
    cls = resolve_controller(rec.controller.type)
    params = rec.controller.params
    if not isinstance(params, cls.Params):
        try:
            params = from_data(cls.Params, params, "controller.params")
        except (TypeError, ValueError, KeyError) as exc:
            raise PluginError(f"controller type {rec.controller.type!r}: {exc}") from None
    return cls, params


def launched(rec: RunRecord) -> RunRecord:
    """``rec`` with its controller parameters as the class's ``Params`` (see
    ``controller_of``): what the processes that fly the controller work on."""
    _, params = controller_of(rec)
    if params is rec.controller.params:
        return rec
    return dataclasses.replace(rec, controller=dataclasses.replace(rec.controller,
                                                                   params=params))
