"""CPU us per lockstep step of each SIL side's own work, without the waits.

Both sides of the lockstep SIL in ONE process, stepped in turn over two real
:class:`~auvlog.link.Link` s on 127.0.0.1 (signed), each with its real
:class:`~auvlog.node.Node` logging to MCAP: the plant publishes its sensors and logs the
step, the controller checks them, steps the autopilot, answers and logs, the plant
checks the answer and integrates. ``time.process_time`` around each side's part gives
its CPU per step with no sleep, wake-up or spin in it: steadier than the SIL pair's own
end records (``run_cpu_s``, bench/bench_sil.py) on a shared machine, so the figure to
compare code versions with (run the same file with each version's interpreter). The
waypoint mission is given to the controller directly (no mission upload).

``--pieces`` adds one run with the link, the logging and the plant's maths of each step
timed in place (both sides' calls of each added up): which piece holds the CPU.

Usage: ``python bench/bench_step.py [--steps N] [--repeat R] [--scenario NAME]
[--pieces]``.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

from auvlog.link import Link, mavlink2
from auvlog.node import Node
from auvlog.scenario import load_scenario
from auvlog.sim.processes.controller import PLANT_LIFE, ControllerProcess
from auvlog.sim.processes.inprocess import PlantRunner, wire_task
from auvlog.sim.processes.launcher import prepare
from auvlog.sim.processes.messages import CONTROLLER_COMPID, PLANT_COMPID, VEHICLE_SYSID
from auvlog.sim.processes.plant import CONTROLLER_IDS, CONTROLLER_LIFE, PlantProcess

SCENARIO = "rectangle-endurance-1h-50hz"


def _pair(run_dir: Path, rec, key: bytes | None) -> tuple[PlantProcess, ControllerProcess]:
    """The plant and the controller of a run, each on its own Node, linked to each other."""
    common = {"key": key, "system_id": VEHICLE_SYSID, "mav_type": mavlink2.MAV_TYPE_SUBMARINE}
    cn = Node("controller", run_dir, rec, peer=None, component_id=CONTROLLER_COMPID,
              peer_ids=frozenset({(VEHICLE_SYSID, PLANT_COMPID)}), peer_types=PLANT_LIFE,
              **common)
    pn = Node("plant", run_dir, rec, peer=cn.link.address, component_id=PLANT_COMPID,
              peer_ids=frozenset({CONTROLLER_IDS}), peer_types=CONTROLLER_LIFE, **common)
    plant = PlantProcess(rec, pn, mode="lockstep", speed=1.0, peer_timeout_s=5.0,
                         resend_s=1.0, progress=False)
    ctl = ControllerProcess(rec, cn, 5.0)
    ctl.ap = ctl.design.reset(wire_task(rec.task))
    return plant, ctl


def cpu_per_step(steps: int, scenario: str = SCENARIO) -> tuple[float, float]:
    """(plant, controller) CPU us per step over ``steps`` lockstep steps."""
    rec = load_scenario(scenario)
    if steps > rec.steps:
        raise SystemExit(f"{scenario} has {rec.steps} steps, fewer than {steps}")
    with tempfile.TemporaryDirectory() as d:
        run_dir, key = prepare(rec, Path(d) / "run", Path(d), signing=True)
        plant, ctl = _pair(run_dir, rec, key)
        veh, plink, clink = plant.veh, plant.node.link, ctl.node.link
        clock = time.process_time
        t_plant = t_ctl = 0.0
        for _ in range(steps):
            t0 = clock()
            t_ms = veh.t_ms
            plant.publish()
            t1 = clock()
            ctl.take(clink.recv(1.0, ctl.lean))  # the lean path, as the processes
            t2 = clock()
            control = None
            while control is None:
                control = plant.command_in(plink.recv(1.0, plant.lean), t_ms)
            veh.advance(control)
            t_plant += t1 - t0 + clock() - t2
            t_ctl += t2 - t1
        for node in (plant.node, ctl.node):
            node.close("completed", 0)
    return 1e6 * t_plant / steps, 1e6 * t_ctl / steps


#: The pieces ``--pieces`` times: (owner, method, label). Both sides' calls add up.
PIECES = (
    (Link, "recv", "link receive, both sides (recvfrom, checks, unpack, hook)"),
    (Link, "send", "link send, both sides (encode, sign, sendto, hook)"),
    (PlantProcess, "log_state", "plant logging (log_state)"),
    (ControllerProcess, "log_step", "controller logging (log_step)"),
    (PlantRunner, "measure", "plant measurement (PlantRunner.measure)"),
    (PlantRunner, "advance", "plant RK4 (PlantRunner.advance)"),
)


@contextlib.contextmanager
def timed_pieces(spent: dict[str, float]) -> Iterator[None]:
    """Time each of :data:`PIECES` (CPU s, added into spent) while the block runs: which
    piece holds a step's CPU, in place (a timer costs ~0.5 us a call)."""
    clock = time.process_time
    saved = [(owner, name, owner.__dict__[name]) for owner, name, _ in PIECES]

    def timer(f, label: str):
        def timed(*a, **k):
            t0 = clock()
            try:
                return f(*a, **k)
            finally:
                spent[label] = spent.get(label, 0.0) + clock() - t0
        return timed

    for (owner, name, f), (_, _, label) in zip(saved, PIECES, strict=True):
        setattr(owner, name, timer(f, label))
    try:
        yield
    finally:
        for owner, name, f in saved:
            setattr(owner, name, f)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=10000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scenario", default=SCENARIO)
    ap.add_argument("--pieces", action="store_true",
                    help="one more run with the pieces of a step timed (link, logging, "
                    "maths): which piece holds the CPU")
    a = ap.parse_args()
    if a.pieces:
        spent: dict[str, float] = {}
        with timed_pieces(spent):
            p_us, c_us = cpu_per_step(a.steps, a.scenario)
        print(f"pieces of a step, CPU us per step (one run, timers on: plant {p_us:.1f}, "
              f"controller {c_us:.1f}):")
        for label, s_ in sorted(spent.items(), key=lambda kv: -kv[1]):
            print(f"  {label:58s} {1e6 * s_ / a.steps:6.1f}")
        print(f"  {'the autopilot step and the rest of each loop: the remainder':58s} "
              f"{p_us + c_us - 1e6 * sum(spent.values()) / a.steps:6.1f}")
    load = os.getloadavg()[0]
    got = [cpu_per_step(a.steps, a.scenario) for _ in range(a.repeat)]
    p, c = [g[0] for g in got], [g[1] for g in got]
    print(f"{a.scenario}, {a.steps} steps x {a.repeat}, load average {load:.1f}-"
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; CPU us per step, median "
          f"[min-max]: plant {statistics.median(p):.1f} [{min(p):.1f}-{max(p):.1f}], "
          f"controller {statistics.median(c):.1f} [{min(c):.1f}-{max(c):.1f}]")


if __name__ == "__main__":
    main()
