"""How a :class:`~auvlog.link.Link` waits for a datagram: poll, sleep, or choose by measuring.

Polling (spinning on the non-blocking socket, ``os.sched_yield()`` between polls) skips
the wake-up of an idle CPU, which on the 2-core machine is most of a blocking round trip:
a lockstep pair polls about 2x faster than it sleeps, when the machine is otherwise idle.
On a loaded machine it turns around: a spinning process is always runnable, so it shares
its CPU with the other job instead of leaving that CPU to it while it waits, every
``sched_yield`` hands the CPU away for the other job's slice (0.5 µs idle, 8-17 µs and
more loaded), and the pair runs slower than sleeping (27 % in issue 18's measurement).

:class:`AdaptiveSpin` (``--spin-us auto``, the lockstep default) measures that on every
wait it polls: the mean wall time of one poll + yield, and whether the data came within
the budget. While polls are cheap and the peer answers within the budget it polls; when a
poll costs more than :data:`SLOW_POLL_S` (another runnable job shares this CPU) or most
spins run out without data (the peer is slower than the budget), or more tasks are
runnable than there are CPUs (the pair then shares a CPU with another job, whichever
side it is), it sleeps for a while
(:data:`SLEEP_WAITS` waits, doubled each time a probe confirms it, up to
:data:`MAX_SLEEP_WAITS`), then probes polling again for :data:`PROBE_WAITS` waits
(one wait whose polls average over :data:`HANDOFF_S` decides at once: a probe on a
hogged CPU costs one wait). The load average itself is not used (it lags by a minute);
the runnable count of /proc/loadavg is read once per decision.

Decision logic with no clock and no socket: the link times its polls and reports them
(:meth:`AdaptiveSpin.record`), so the choices are testable with made-up measurements.
"""

from __future__ import annotations

import os
from collections.abc import Callable

__all__ = [
    "AUTO",
    "AUTO_BUDGET_S",
    "HANDOFF_S",
    "MAX_SLEEP_WAITS",
    "PROBE_WAITS",
    "SLEEP_WAITS",
    "SLOW_POLL_S",
    "AdaptiveSpin",
    "parse_spin_us",
]

#: The ``--spin-us`` value (and manifest ``spin_us``) that selects :class:`AdaptiveSpin`.
AUTO = "auto"
#: Longest poll per wait (s) when adaptive: a lockstep peer answers within tens of µs.
AUTO_BUDGET_S = 1e-3
#: Mean wall time of one poll + sched_yield (s) above which the CPU is taken to be shared
#: with another runnable job (idle: about 1-2 µs here, loaded: 8 µs and more).
SLOW_POLL_S = 5e-6
#: Waits of a probe: polled and measured before a decision is made.
PROBE_WAITS = 16
#: Mean poll + yield time (s) of one wait that decides at once, without the rest of the
#: probe: the yields handed the CPU to another job for whole time slices.
HANDOFF_S = 100e-6
#: Waits slept after a probe found polling not worth it (doubled on each repeat).
SLEEP_WAITS = 256
#: Longest run of sleeping waits between two probes.
MAX_SLEEP_WAITS = 8192


def runnable_now() -> int | None:
    """Tasks runnable on the machine right now (the 4th field of /proc/loadavg, this one
    included), or None where it cannot be read."""
    try:
        with open("/proc/loadavg", "rb") as f:
            return int(f.read().split()[3].split(b"/")[0])
    except (OSError, ValueError, IndexError):
        return None


def _cpus() -> int:
    aff = getattr(os, "sched_getaffinity", None)
    return len(aff(0)) if aff is not None else (os.cpu_count() or 1)


class AdaptiveSpin:
    """The polling budget of each wait of one link, chosen from what past waits measured.

    ``budget_s``: the longest poll of one wait (s). Call :meth:`budget` before a wait
    (0.0: sleep at once) and :meth:`record` after each wait that polled. ``runnable``
    and ``cpus``: tasks runnable now and CPUs this process may use; while it polls, a
    pair needs a CPU each, so more runnable tasks than CPUs means a polling side pushes
    its peer (or itself) onto a CPU shared with another job, even when its own polls
    look cheap (the side on the free CPU sees only a slow peer): it sleeps then too.
    """

    def __init__(self, budget_s: float = AUTO_BUDGET_S,
                 runnable: Callable[[], int | None] = runnable_now,
                 cpus: int | None = None) -> None:
        self.budget_s = float(budget_s)
        self._runnable = runnable
        self._ncpu = cpus if cpus is not None else _cpus()
        #: True while polling (probing or chosen), False while sleeping.
        self.polling = True
        #: How many times polling was given up / taken up again (for the run's end record).
        self.switches = 0
        self._sleep_for = SLEEP_WAITS
        self._left = 0  # sleeping waits left before the next probe
        self._crowded = False  # the last decision saw more runnable tasks than CPUs
        self._waits = self._hits = self._polls = 0
        self._spun_s = 0.0

    def budget(self) -> float:
        """Polling budget (s) of the next wait: ``budget_s`` or 0.0 (sleep)."""
        if self.polling:
            return self.budget_s
        self._left -= 1
        if self._left <= 0:
            self.polling = True  # probe again: the load may have gone
        return 0.0

    def record(self, spun_s: float, polls: int, got: bool) -> None:
        """One polled wait: spun_s wall seconds over ``polls`` polls, ``got`` data."""
        self._waits += 1
        self._hits += got
        self._polls += max(polls, 1)
        self._spun_s += spun_s
        if self._waits < PROBE_WAITS and spun_s / max(polls, 1) <= HANDOFF_S:
            return
        slow = self._spun_s / self._polls > SLOW_POLL_S
        late = 2 * self._hits < self._waits
        if not (slow or late):
            # crowded at two decisions in a row: a task that was runnable for a moment
            # (a kernel thread, the launcher's progress reader) is no reason to sleep
            n = self._runnable()
            crowded = n is not None and n > self._ncpu
            slow = crowded and self._crowded
            self._crowded = crowded
        self._waits = self._hits = self._polls = 0
        self._spun_s = 0.0
        if slow or late:
            if self.polling:
                self.switches += 1
            self.polling = False
            self._left = self._sleep_for
            self._sleep_for = min(2 * self._sleep_for, MAX_SLEEP_WAITS)
        else:
            self._sleep_for = SLEEP_WAITS  # polling pays: the next slump is judged afresh


def parse_spin_us(text: str) -> float | str:
    """A ``--spin-us`` value: :data:`AUTO` or microseconds 0..1e6 (ValueError otherwise)."""
    if text.strip().lower() == AUTO:
        return AUTO
    v = float(text)  # ValueError for text that is no number
    if not 0.0 <= v <= 1e6:
        raise ValueError(f"expected 0..1000000 microseconds or {AUTO!r}, got {text!r}")
    return v
