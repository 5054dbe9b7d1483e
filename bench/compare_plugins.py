"""The example plugins without their vectorised step, for bench/bench_compare.py: the same
class, ``step_batch`` removed, so ``auvlog compare`` flies it on the scalar in-process loop
(``compare_plugins.py:PidScalar``, ``compare_plugins.py:IlosScalar``)."""

from __future__ import annotations

from pathlib import Path

from auvlog.plugins import resolve_controller

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"

PidHeading = resolve_controller(f"{EXAMPLES / 'pid_heading.py'}:PidHeading")
IlosTracker = resolve_controller(f"{EXAMPLES / 'ilos.py'}:IlosTracker")


class PidScalar(PidHeading):  # type: ignore[misc, valid-type]
    """examples/pid_heading.py's PID, scalar ``step`` only."""

    step_batch = None


class IlosScalar(IlosTracker):  # type: ignore[misc, valid-type]
    """examples/ilos.py's ILOS, scalar ``step`` only."""

    step_batch = None
