"""How a :class:`~auvlog.link.Link` waits for a datagram: poll, sleep, or choose by measuring.

Polling (spinning on the non-blocking socket, ``os.sched_yield()`` between polls) skips
the wake-up of an idle CPU, which on the 2-core machine is most of a blocking round trip:
a lockstep pair polls about 2x faster than it sleeps, when the machine is otherwise idle.
On a loaded machine it turns around: a spinning process is always runnable, so it shares
its CPU with the other job instead of leaving that CPU to it while it waits, every
``sched_yield`` hands the CPU away for the other job's slice (0.5 µs idle, 8-17 µs and
more loaded), and the pair runs slower than sleeping (27 % in issue 18's measurement).

:class:`AdaptiveSpin` (``--spin-us auto``, the lockstep default) measures that on every
wait it polls: the mean wall time of one poll + yield (of the polls that found nothing:
the recv that gets the datagram is no cost of polling, and it costs 3 x an empty poll
here), and whether the data came within the budget. While polls are cheap and the peer
answers within the budget it polls; when a poll costs more than :data:`SLOW_FACTOR`
times this host's own idle poll (another runnable job shares this CPU) or most spins run
out without data (the peer is slower than the budget), or more tasks are runnable than
there are CPUs (the pair then shares a CPU with another job, whichever side it is), it
sleeps for a while (:data:`SLEEP_WAITS` waits, doubled each time a probe confirms it, up to
:data:`MAX_SLEEP_WAITS`), then probes polling again for :data:`PROBE_WAITS` waits
(one wait whose polls average over :data:`HANDOFF_S` decides at once: a probe on a
hogged CPU costs one wait). The load average itself is not used (it lags by a minute);
the runnable count of /proc/loadavg is read once per decision.

"Cheap" is relative to the host: a poll + yield is two system calls, and what they cost
differs between machines (1-2 µs in the first measurements of issue 18, 3.5-7.5 µs on
the 2-core VM it is measured on now, where a raw ``sendto`` costs 7 µs), so no absolute
threshold fits them all. The host's idle cost is the cheapest wait this link has timed
(its mean over the wait's polls, of waits that polled at least :data:`MIN_POLLS` times;
two adaptive links ping-ponging on the VM: 3.8-4.0 µs). A probe is slow when its mean
exceeds :data:`SLOW_FACTOR` times that, and never below :data:`SLOW_POLL_S` (a poll that
cheap had no other job in its yield on any host). A side that shares its CPU with a hog
from its first wait on may time no cheap wait (cheapest 7.7 µs on the hog's free CPU, 117
µs on its own, in one run): its polls are then judged against a loaded cost, and the
hand-off (:data:`HANDOFF_S`) and the runnable count are what make it sleep.

Decision logic with no clock and no socket: the wait loop, :func:`poll`, times its polls
and reports them (:meth:`AdaptiveSpin.record`), so the choices are testable with made-up
measurements.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")

__all__ = [
    "AUTO",
    "AUTO_BUDGET_S",
    "HANDOFF_S",
    "MAX_SLEEP_WAITS",
    "MIN_POLLS",
    "PROBE_WAITS",
    "SLEEP_WAITS",
    "SLOW_FACTOR",
    "SLOW_POLL_S",
    "AdaptiveSpin",
    "parse_spin_us",
    "poll",
]

#: The ``--spin-us`` value (and manifest ``spin_us``) that selects :class:`AdaptiveSpin`.
AUTO = "auto"
#: Longest poll per wait (s) when adaptive: a lockstep peer answers within tens of µs.
AUTO_BUDGET_S = 1e-3
#: A probe whose mean poll + sched_yield costs more than this many times the host's idle
#: cost (the cheapest wait seen) shares its CPU with another runnable job. Measured on the
#: VM of issue 18: quiet probes average up to 2 x the cheapest wait (p90 7.3-7.8 µs against
#: 3.8-4.0 µs: the two vCPUs differ), probes beside a CPU hog 18 x and more (70-80 µs).
SLOW_FACTOR = 3.0
#: Absolute floor (s) of the slow-poll threshold: a mean poll + yield this cheap had no
#: other job run in its yields, whatever the host (a context switch there and back alone
#: costs more). Also the threshold while no idle cost is known yet.
SLOW_POLL_S = 5e-6
#: Fewest polls of a wait that times the host's idle poll: the mean of several, not one
#: poll's luck (the cheapest of thousands of single polls is below what idle polls cost).
MIN_POLLS = 4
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
        #: Decisions that gave polling up (a probe that finds it still not worth it counts
        #: too): for the run's end record.
        self.switches = 0
        #: Waits that polled (:meth:`record`) and that slept at once (budget 0), all told.
        self.waits_polled = self.waits_slept = 0
        #: This host's idle cost of one poll + yield (s): the cheapest mean of a wait that
        #: yielded at least :data:`MIN_POLLS` times; None until one did.
        self.idle_poll_s: float | None = None
        self._sleep_for = SLEEP_WAITS
        self._left = 0  # sleeping waits left before the next probe
        self._crowded = False  # the last decision saw more runnable tasks than CPUs
        self._waits = self._hits = self._polls = 0
        self._spun_s = 0.0

    def budget(self) -> float:
        """Polling budget (s) of the next wait: ``budget_s`` or 0.0 (sleep)."""
        if self.polling:
            return self.budget_s
        self.waits_slept += 1
        self._left -= 1
        if self._left <= 0:
            self.polling = True  # probe again: the load may have gone
        return 0.0

    def record(self, spun_s: float, polls: int, got: bool) -> None:
        """One polled wait: ``polls`` polls found nothing (each followed by a yield) in
        spun_s wall seconds, then ``got`` data (False: the budget ran out)."""
        self.waits_polled += 1
        if polls >= MIN_POLLS and (self.idle_poll_s is None
                                   or spun_s < polls * self.idle_poll_s):
            self.idle_poll_s = spun_s / polls
        self._waits += 1
        self._hits += got
        self._polls += polls
        self._spun_s += spun_s
        if self._waits < PROBE_WAITS and spun_s / max(polls, 1) <= HANDOFF_S:
            return
        slow = self._polls > 0 and self._spun_s / self._polls > self.slow_poll_s()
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

    def slow_poll_s(self) -> float:
        """Mean poll + yield time (s) above which a probe shares its CPU with another job:
        :data:`SLOW_FACTOR` x the host's idle cost, at least :data:`SLOW_POLL_S`."""
        idle = self.idle_poll_s
        return SLOW_POLL_S if idle is None else max(SLOW_POLL_S, SLOW_FACTOR * idle)

    def summary(self) -> dict[str, float | int | None]:
        """What this wait did, for the run's end record (JSON-ready; SI units)."""
        return {"switches": self.switches, "waits_polled": self.waits_polled,
                "waits_slept": self.waits_slept, "idle_poll_s": self.idle_poll_s,
                "slow_poll_s": self.slow_poll_s()}


def poll(try_recv: Callable[[], T | None], budget_s: float,
         adaptive: AdaptiveSpin | None = None) -> T | None:
    """Poll ``try_recv`` (a non-blocking receive: None while nothing is there) for up to
    ``budget_s`` wall seconds, yielding the CPU between polls; what it got, or None.

    Polling before sleeping skips the wake-up of an idle CPU (tens of us here, more than a
    lockstep step's work). ``adaptive`` is told what the wait says about polling: the time
    of the polls that found nothing, each with its yield; the receive that got the
    datagram (3 x an empty one here) is no cost of polling.
    """
    clock, yield_cpu = time.perf_counter, os.sched_yield
    t0 = now = clock()
    end = t0 + budget_s
    polls = 0
    while (got := try_recv()) is None:
        yield_cpu()  # a runnable peer on this CPU gets it
        polls += 1
        if (now := clock()) >= end:
            break
    if adaptive is not None:
        adaptive.record(now - t0, polls, got is not None)
    return got


def parse_spin_us(text: str) -> float | str:
    """A ``--spin-us`` value: :data:`AUTO` or microseconds 0..1e6 (ValueError otherwise)."""
    if text.strip().lower() == AUTO:
        return AUTO
    v = float(text)  # ValueError for text that is no number
    if not 0.0 <= v <= 1e6:
        raise ValueError(f"expected 0..1000000 microseconds or {AUTO!r}, got {text!r}")
    return v
