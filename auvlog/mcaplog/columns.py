"""Protobuf messages to pandas columns: one builder per column, built with lists and numpy.

Nested messages become dotted columns, enums an int column plus a ``<name>_name``
categorical, Timestamps int ns, repeated fields and deep nesting object columns of plain
dicts and lists.
"""

from __future__ import annotations

from collections.abc import Callable
from operator import attrgetter
from typing import TYPE_CHECKING, Any

import numpy as np
from google.protobuf.descriptor import Descriptor, FieldDescriptor
from google.protobuf.message import Message

if TYPE_CHECKING:  # pandas is imported when frames are built: writers start faster
    import pandas as pd


_NP_TYPES: dict[int, Any] = {
    FieldDescriptor.TYPE_DOUBLE: np.float64,
    FieldDescriptor.TYPE_FLOAT: np.float32,
    FieldDescriptor.TYPE_INT64: np.int64,
    FieldDescriptor.TYPE_SINT64: np.int64,
    FieldDescriptor.TYPE_SFIXED64: np.int64,
    FieldDescriptor.TYPE_UINT64: np.uint64,
    FieldDescriptor.TYPE_FIXED64: np.uint64,
    FieldDescriptor.TYPE_INT32: np.int32,
    FieldDescriptor.TYPE_SINT32: np.int32,
    FieldDescriptor.TYPE_SFIXED32: np.int32,
    FieldDescriptor.TYPE_UINT32: np.uint32,
    FieldDescriptor.TYPE_FIXED32: np.uint32,
    FieldDescriptor.TYPE_BOOL: np.bool_,
    FieldDescriptor.TYPE_ENUM: np.int32,
}

Column = Callable[[list[Message]], list[tuple[str, Any]]]


def _is_repeated(f: FieldDescriptor) -> bool:
    rep = getattr(f, "is_repeated", None)
    if rep is not None:
        return bool(rep)
    return f.label == FieldDescriptor.LABEL_REPEATED  # protobuf < 6


def _to_py(value: Any) -> Any:
    """Nested message / repeated container -> plain dicts and lists."""
    if isinstance(value, Message):
        return {f.name: _to_py(getattr(value, f.name)) for f in value.DESCRIPTOR.fields}
    if hasattr(value, "__len__") and not isinstance(value, str | bytes):
        return [_to_py(v) for v in value]
    return value


def _column_builders(desc: Descriptor, prefix: str = "", depth: int = 0) -> list[Column]:
    """One builder per column of a message type; each maps decoded messages to columns."""
    out: list[Column] = []
    for f in desc.fields:
        name = prefix + f.name
        if _is_repeated(f):
            get = attrgetter(name)
            out.append(lambda ms, n=name, g=get: [(n, _obj([_to_py(g(m)) for m in ms]))])
        elif f.type == FieldDescriptor.TYPE_MESSAGE:
            sub = f.message_type
            if sub.full_name == "google.protobuf.Timestamp":
                gs, gn = attrgetter(name + ".seconds"), attrgetter(name + ".nanos")
                out.append(
                    lambda ms, n=name, gs=gs, gn=gn: [
                        (n, np.array(list(map(gs, ms)), np.int64) * 1_000_000_000
                         + np.array(list(map(gn, ms)), np.int64))
                    ]
                )
            elif depth < 4:
                out += _column_builders(sub, name + ".", depth + 1)
            else:
                get = attrgetter(name)
                out.append(lambda ms, n=name, g=get: [(n, _obj([_to_py(g(m)) for m in ms]))])
        elif f.type == FieldDescriptor.TYPE_ENUM:
            get = attrgetter(name)
            numbers = sorted(v.number for v in f.enum_type.values)
            names = [f.enum_type.values_by_number[v].name for v in numbers]
            nums_arr = np.array(numbers)
            out.append(
                lambda ms, n=name, g=get, nums=nums_arr, cats=names: _enum_cols(
                    n, np.array(list(map(g, ms)), np.int32), nums, cats
                )
            )
        elif f.type in (FieldDescriptor.TYPE_STRING, FieldDescriptor.TYPE_BYTES):
            get = attrgetter(name)
            out.append(lambda ms, n=name, g=get: [(n, _obj(list(map(g, ms))))])
        else:
            get = attrgetter(name)
            dt = _NP_TYPES.get(f.type, object)
            out.append(lambda ms, n=name, g=get, dt=dt: [(n, np.array(list(map(g, ms)), dt))])
    return out


def _obj(values: list[Any]) -> np.ndarray:
    arr = np.empty(len(values), dtype=object)
    arr[:] = values
    return arr


def _enum_cols(
    name: str, values: np.ndarray, numbers: np.ndarray, cats: list[str]
) -> list[tuple[str, Any]]:
    pos = np.searchsorted(numbers, values)
    pos_c = np.minimum(pos, len(numbers) - 1)
    codes = np.where(numbers[pos_c] == values, pos_c, -1)
    import pandas as pd

    return [(name, values), (name + "_name", pd.Categorical.from_codes(codes, categories=cats))]


_BUILDERS: dict[str, list[Column]] = {}


def _builders_for(cls: type[Message]) -> list[Column]:
    key = f"{cls.DESCRIPTOR.full_name}@{id(cls)}"
    b = _BUILDERS.get(key)
    if b is None:
        b = _BUILDERS[key] = _column_builders(cls.DESCRIPTOR)
    return b


def _frame(
    cls: type[Message], msgs: list[Message], log_times: list[int], run_epoch_ns: int
) -> pd.DataFrame:
    cols: dict[str, Any] = {}
    for build in _builders_for(cls):
        for name, values in build(msgs):
            cols[name] = values
    lt = np.array(log_times, dtype=np.uint64).astype(np.int64)
    t = cols.pop("t_sim_s", None)
    if t is None or t.dtype != np.float64:
        t = (lt - run_epoch_ns) / 1e9
    cols["log_time_ns"] = lt
    import pandas as pd

    return pd.DataFrame(cols, index=pd.Index(t, name="t_sim_s", dtype=np.float64))
