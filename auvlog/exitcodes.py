"""Exit codes of every auvlog process and command, the one definition.

A launcher names a failed side by its code (``describe``), a test or a campaign tells a
lost peer from a user error, and the docs (docs/reliability.md) list the same numbers.
"""

from __future__ import annotations

import signal

OK = 0
FAILED = 1
"""A run or check that failed (a side failed, a limit was exceeded)."""
USAGE = 2
"""Bad input: argument, scenario, file (one line on stderr, nothing half-made left)."""
PEER_LOST = 3
"""A SIL process lost its peer and failed safe."""
CONTROLLER_FAILED = 4
"""The controller (a plugin's ``step``, say) raised: the process stopped commanding."""
INTERRUPTED = 130
"""Stopped by SIGINT/SIGTERM (128 + SIGINT, the shell's convention)."""

_MEANING = {PEER_LOST: "lost its peer", CONTROLLER_FAILED: "its controller raised",
            INTERRUPTED: "was stopped",
            -signal.SIGKILL: "was killed"}


def describe(code: int) -> str:
    """``"exited 3 (lost its peer)"``: a child's exit code for a one-line message."""
    why = _MEANING.get(code)
    return f"exited {code}" + (f" ({why})" if why else "")
