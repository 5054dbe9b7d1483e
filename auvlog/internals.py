"""A controller's own internal values, logged on their own channel ``/controller/internals``.

A controller returns named floats in ``Command.internals`` (an integrator state, a
gain-scheduled term, a filter output). The controller process logs them as one protobuf
message per step whose schema is made for the run from the names of the first step:
``auvlog.internals.Internals<digest>`` with ``t_sim_s`` (s), ``wall_time_ns`` (ns),
``step`` and one double per name, in the order given. Foxglove plots each field by name;
the readers (pandas, replay, metrics) see one column per name. Names are identifiers
(``[A-Za-z_][A-Za-z0-9_]*``); a name a later step adds is not logged (one warning event).
"""

from __future__ import annotations

import functools
import hashlib
import math
import re
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.message import Message

if TYPE_CHECKING:  # the controller process logs internals without pandas
    import pandas as pd

TOPIC = "/controller/internals"
PACKAGE = "auvlog.internals"
#: The fields every internals message starts with.
FIXED_FIELDS = ("t_sim_s", "wall_time_ns", "step")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_F = descriptor_pb2.FieldDescriptorProto


#: Columns a reader's frame of ``/controller/internals`` has besides the values: the fixed
#: fields (``t_sim_s`` is the index) and the MCAP reader's ``log_time_ns``.
NOT_VALUES = frozenset(FIXED_FIELDS) | {"log_time_ns"}


def value_columns(frame: pd.DataFrame) -> list[str]:
    """The names of a controller's own values in a read ``/controller/internals`` frame (a
    SIL run's MCAP rows or an in-process run's ``internal.*`` columns mapped onto it), in
    the order logged: the numeric columns that are not :data:`NOT_VALUES`."""
    import pandas as pd

    return [c for c in frame.columns
            if c not in NOT_VALUES and pd.api.types.is_numeric_dtype(frame[c])]


class InternalsError(ValueError):
    """Internal names that cannot be a schema (one line)."""


def check_names(names: Sequence[str]) -> tuple[str, ...]:
    """The names as a tuple, or ``InternalsError`` naming the first bad one."""
    seen: set[str] = set()
    for n in names:
        if not isinstance(n, str) or not _NAME.match(n) or n in FIXED_FIELDS or n in seen:
            raise InternalsError(f"internal value name {n!r}: must be a unique identifier "
                                 f"other than {', '.join(FIXED_FIELDS)}")
        seen.add(n)
    return tuple(names)


@functools.cache
def internals_class(names: tuple[str, ...]) -> type[Message]:
    """The protobuf message class of a set of internal names (made once per set)."""
    names = check_names(names)
    digest = hashlib.sha1("\0".join(names).encode()).hexdigest()[:10]
    fdp = descriptor_pb2.FileDescriptorProto(
        name=f"auvlog/internals_{digest}.proto", package=PACKAGE, syntax="proto3")
    msg = fdp.message_type.add(name=f"Internals{digest}")
    types = (_F.TYPE_DOUBLE, _F.TYPE_INT64, _F.TYPE_UINT64) + (_F.TYPE_DOUBLE,) * len(names)
    for number, (name, typ) in enumerate(zip(FIXED_FIELDS + names, types, strict=True), 1):
        msg.field.add(name=name, number=number, type=typ, label=_F.LABEL_OPTIONAL)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(fdp)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(f"{PACKAGE}.{msg.name}"))


class InternalsLog:
    """The ``/controller/internals`` message of each step (schema fixed by the first
    step's names): the step takes its values as plain floats (:meth:`values`), the log
    fills the message when it encodes (:meth:`fill`)."""

    def __init__(self) -> None:
        self.names: tuple[str, ...] | None = None
        self._msg: Message | None = None
        self.dropped: set[str] = set()

    def values(self, step: int, values: Mapping[str, float]
               ) -> tuple[tuple[float, ...], list[str]]:
        """The step's values in the schema's order (NaN for a name it lacks) and the
        names newly dropped (not in the schema); InternalsError for one not a number."""
        if self.names is None:
            self.names = check_names(list(values))
            self._msg = internals_class(self.names)()
        names = self.names
        out = []
        for n in names:
            v = values.get(n, math.nan)
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise InternalsError(f"internal value {n!r} at step {step}: must be a number "
                                     f"(got {type(v).__name__} {v!r:.40})")
            out.append(float(v))
        new = [n for n in values if n not in names and n not in self.dropped]
        self.dropped.update(new)
        return tuple(out), new

    def fill(self, t_sim_s: float, wall_ns: int, step: int,
             floats: tuple[float, ...]) -> Message:
        """The message of one step's :meth:`values` (one object, reused)."""
        m = self._msg
        assert m is not None and self.names is not None  # values() came first
        m.t_sim_s, m.wall_time_ns, m.step = t_sim_s, wall_ns, step
        for n, v in zip(self.names, floats, strict=True):
            setattr(m, n, v)
        return m

    def message(self, t_sim_s: float, wall_ns: int, step: int,
                values: Mapping[str, float]) -> tuple[Message, list[str]]:
        """The message for one step, and the names newly dropped (not in the schema)."""
        floats, new = self.values(step, values)
        return self.fill(t_sim_s, wall_ns, step, floats), new
