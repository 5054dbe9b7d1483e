"""Frozen dataclasses that are built as fast as plain objects: the per-step values.

``@dataclass(frozen=True)`` generates an ``__init__`` that stores each field through
``object.__setattr__`` (its own ``__setattr__`` refuses): about 0.4 us a field here, so
3.6 us for a ``SensorPacket``, and a lockstep step builds several such values on each side.
:func:`frozen_dataclass` is ``dataclass(frozen=True)`` (the same class: fields, equality,
hash, repr, immutability after construction) whose ``__init__`` writes the new instance's
``__dict__`` directly instead, with the same signature and defaults (0.6 us for 8 fields).
"""

from __future__ import annotations

import dataclasses
import inspect
from typing import Any, TypeVar

T = TypeVar("T")


def frozen_dataclass(cls: type[T]) -> type[T]:
    """``@dataclass(frozen=True)`` with a fast ``__init__`` (see the module doc).

    For plain fields only: a default_factory, InitVar, kw_only or init=False field, a
    ``__post_init__`` or ``__slots__`` raises TypeError (the generated ``__init__`` would
    not do what dataclass's does)."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    bad = [f.name for f in fields if f.default_factory is not dataclasses.MISSING
           or not f.init or f.kw_only]
    params = list(inspect.signature(cls.__init__).parameters)[1:]
    if bad or hasattr(cls, "__post_init__") or "__slots__" in cls.__dict__ or params != [
            f.name for f in fields]:  # an InitVar is a parameter and no field
        raise TypeError(f"frozen_dataclass {cls.__name__}: only plain fields ({bad})")
    defaults: dict[str, Any] = {f"_d_{f.name}": f.default for f in fields
                                if f.default is not dataclasses.MISSING}
    args = ", ".join(f.name if f.default is dataclasses.MISSING else f"{f.name}=_d_{f.name}"
                     for f in fields)
    body = "".join(f"    d[{f.name!r}] = {f.name}\n" for f in fields) or "    pass\n"
    ns: dict[str, Any] = dict(defaults)
    exec(f"def __init__(self, {args}):\n    d = self.__dict__\n{body}", ns)
    init = ns["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__module__ = cls.__module__
    init.__doc__ = cls.__init__.__doc__
    cls.__init__ = init  # type: ignore[misc]
    return cls
