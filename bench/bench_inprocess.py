"""The scalar in-process loop (``run_in_process``) against an older version of itself, in
one run: issue 31's target "the scalar in-process loop >= 2.5x today's run_in_process
steps/s in the same bench".

The base version (``--base REV``, default the commit before issue 31 item 3) is exported
with ``git archive`` into a temporary folder and imported from there by a child process;
the current tree is imported, the same way, by another child. Rounds alternate the two
(and their order), so both see the same machine load; per scenario the medians and the
[min-max] of the rounds are printed, and the ratio of the medians.

Each child times, after a warm-up run (pandas imported, the design made), in steps per
second of its own CPU time (``time.process_time``: on a shared machine far steadier than
the wall clock, and the loop never waits, so on an idle core the two agree):

  inproc   ``run_in_process`` of the scenario, table included;
  maths    the loop's maths alone, the calls a lockstep step makes in turn (the plant's
           measurement, the autopilot, the plant's RK4 with the wire-rounded rudder): no
           table, no timing, no parameter script; the bound of the loop without its table;
  floor    (the state-feedback SMC on ARIES only; the current tree only) the same maths
           as one function on local floats, no per-step object or call but the maths'
           own: what Python needs for the loop's arithmetic, the floor of any loop whose
           steps are objects (``_floor_smc``).

Scenarios default to one per thesis controller (SMC, observer SMC, waypoint LOS/CTE),
``--steps`` steps each (the mission does not stop when complete).

Usage: ``python bench/bench_inprocess.py [--steps N] [--repeat R] [--base REV]
[--scenarios A,B]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
#: The commit before issue 31 item 3 (the per-step maths without needless objects).
BASE = "9cff929"
SCENARIOS = ("fig4-01-constant-heading", "fig4-08-observer-varying-heading",
             "fig4-17-waypoints-rectangle")
TARGET = 2.5


def child(scenario: str, steps: int) -> dict[str, float]:
    """Steps/s of ``run_in_process`` and of the bare maths loop (in this interpreter)."""
    import time

    import pandas  # noqa: F401 (imported by the first run otherwise: not the loop's cost)

    from auvlog.scenario import load_scenario
    from auvlog.sim.processes.inprocess import (
        PlantRunner,
        autopilot_for,
        run_in_process,
        wire_task,
    )
    from auvlog.sim.wire import rudder_to_wire

    def rec(n: int) -> Any:
        r0 = load_scenario(scenario)
        over: dict = {"duration_s": n * r0.dt_s}
        if r0.task.waypoints:
            over["mission"] = {"stop_on_complete": False}
        return load_scenario(scenario, over)

    clock = time.process_time
    run_in_process(rec(50))
    sc = rec(steps)
    t0 = clock()
    r = run_in_process(sc)
    inproc = len(r.frame) / (clock() - t0)
    veh, ap = PlantRunner(sc), autopilot_for(sc).reset(wire_task(sc.task))
    norm, n = sc.rudder_norm_rad, 0
    t0 = clock()
    while not veh.finished:
        veh.advance(rudder_to_wire(ap.step(veh.measure()).command.rudder_rad, norm))
        n += 1
    out = {"inproc": inproc, "maths": n / (clock() - t0)}
    if sc.controller.type == "smc" and sc.plant.vehicle == "aries" and hasattr(
            ap.controller.law, "_k"):
        out["floor"] = _floor_smc(sc, ap, steps)
    return out


def pieces(scenario: str, steps: int) -> list[tuple[str, float]]:
    """CPU us of each piece of one in-process step (this interpreter's tree), each timed
    alone over the recorded inputs of a run: where the loop's time goes."""
    import time

    from auvlog.scenario import load_scenario
    from auvlog.sim.control import Command, ControlStep
    from auvlog.sim.processes.inprocess import (
        PlantRunner,
        autopilot_for,
        row_values,
        step_frame,
        wire_task,
    )
    from auvlog.sim.vehicles.model import PlantState
    from auvlog.sim.wire import SensorPacket, rudder_to_wire

    r0 = load_scenario(scenario)
    sc = load_scenario(scenario, {"duration_s": steps * r0.dt_s})
    veh, ap = PlantRunner(sc), autopilot_for(sc).reset(wire_task(sc.task))
    ms, cs, states = [], [], []
    while not veh.finished:
        m = veh.measure()
        c = ap.step(m)
        ms.append(m)
        cs.append(c)
        states.append(veh.state)
        veh.advance(rudder_to_wire(c.command.rudder_rad, sc.rudder_norm_rad))
    rows = [row_values(0.0, s, c, 1.5) for s, c in zip(states, cs, strict=True)]
    ints = [c.command.internals for c in cs]
    plant, sens = veh.plant, veh.sensors

    def fresh(what: str) -> Any:
        a = autopilot_for(sc).reset(wire_task(sc.task))
        return a.step if what == "ap" else a.controller.step

    cases: list[tuple[str, Any, Any]] = [
        ("plant: measurement (Sensors.measure)", lambda: None,
         lambda i: sens.measure(states[i], i, 10 * i, 1.5)),
        ("autopilot step (Autopilot.step)", lambda: fresh("ap"), lambda f, i: f(ms[i])),
        ("  of which the controller's step", lambda: fresh("ctl"), lambda f, i: f(ms[i])),
        ("plant: RK4 step (Vehicle.step)", lambda: None,
         lambda i: plant.step(states[i], 0.01, sc.dt_s)),
        ("table: the row tuple (row_values)", lambda: None,
         lambda i: row_values(0.0, states[i], cs[i], 1.5)),
        ("object alone: SensorPacket", lambda: None,
         lambda i: SensorPacket(i, i, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6)),
        ("object alone: Command (6 fields given)", lambda: None,
         lambda i: Command(0.1, 0.2, 0.3, 0.4, 0.5, 0.6)),
        ("object alone: ControlStep", lambda: None, lambda i: ControlStep(i, 0.1, None, 0.2)),
        ("object alone: PlantState", lambda: None,
         lambda i: PlantState(0.1, 0.2, 0.3, 0.4, 0.5, 0.6)),
    ]
    n = len(ms)
    out = []
    for label, make, call in cases:
        f = make()
        t0 = time.process_time()
        if f is None:
            for i in range(n):
                call(i)
        else:
            for i in range(n):
                call(f, i)
        out.append((label, 1e6 * (time.process_time() - t0) / n))
    step_frame(rows[:50], ints[:50])  # pandas' first call (its lazy set-up) not counted
    t0 = time.process_time()
    step_frame(rows, ints)
    out.append(("table: the frame, per row (step_frame)", 1e6 * (time.process_time() - t0) / n))
    return out


def _floor_smc(sc: Any, ap: Any, steps: int) -> float:
    """Steps/s of the state-feedback SMC loop's maths written as one function on local
    floats: the float32 sensors (heading, yaw rate, position, velocity), the sway from the
    velocity, the reference, eq. 3.17, the wire's rounding, the servo and the RK4 of eq.
    2.40-2.42 with the kinematics, and nothing else (no object, call or table per step but
    the maths' own): what the loop's maths cost in this Python, the floor of any loop that
    builds its per-step values as objects. The same run as the loop's (checked: the final
    state's heading within 1e-9 rad)."""
    import math
    import struct
    import time

    from auvlog.sim.processes.inprocess import PlantRunner

    veh = PlantRunner(sc)
    plant = veh.plant.plant
    a00, a01, a10, a11, b0, b1, u0 = plant._coef
    cn, ce = plant.current_north_mps, plant.current_east_mps
    act = plant.actuator
    lim = act.limit_rad if act.limit_rad is not None else math.inf
    rate = act.rate_radps * sc.dt_s if act.rate_radps is not None else math.inf
    law = ap.controller.law
    (k1, k2, k3), (s1, s2, s3) = law._k, law._s
    inv_stb, eta2, eps = law._inv_stb, law._eta2, law._eps
    ref = ap.controller.reference
    norm, h = sc.rudder_norm_rad, sc.dt_s
    f6, f1 = struct.Struct("<6f"), struct.Struct("<f")
    pack6, unpack6, pack1, unpack1 = f6.pack, f6.unpack, f1.pack, f1.unpack
    fmod, pi, two_pi, cos, sin, tanh = math.fmod, math.pi, 2 * math.pi, math.cos, math.sin, \
        math.tanh
    st = veh.state
    v, r, psi, x, y, prev = st.v, st.r, st.psi, st.x, st.y, st.rudder
    applied = 0.0
    hh, w = 0.5 * h, h / 6.0
    t0 = time.process_time()
    for k in range(steps):
        c, sn = cos(psi), sin(psi)
        wy = fmod(psi + pi, two_pi)
        wy = (wy + two_pi if wy <= 0.0 else wy) - pi
        yaw, yr, _, _, vx, vy = unpack6(pack6(wy, r, x, y, u0 * c - v * sn + cn,
                                              u0 * sn + v * c + ce))
        psi_d, psi_d_dot = ref(k * h)
        sway = -vx * sin(yaw) + vy * cos(yaw)
        e = fmod(yaw - psi_d + pi, two_pi)
        e = (e + two_pi if e <= 0.0 else e) - pi
        sigma = s1 * sway + s2 * (yr - psi_d_dot) + s3 * e
        cmd = -(k1 * sway + k2 * yr + k3 * e) + inv_stb * (s3 * psi_d_dot - eta2 * tanh(
            sigma / eps))
        sent = unpack1(pack1(cmd / norm))[0] * norm
        applied = min(max(min(max(sent, -lim), lim), applied - rate), applied + rate)
        # the plant: the servo again on the received rudder, then RK4
        d = min(max(min(max(sent, -lim), lim), prev - rate), prev + rate)
        bv, br = b0 * d, b1 * d
        k1v, k1r = a00 * v + a01 * r + bv, a10 * v + a11 * r + br
        k1x, k1y = u0 * c - v * sn + cn, u0 * sn + v * c + ce
        v2, r2, p2 = v + hh * k1v, r + hh * k1r, psi + hh * r
        c2, s2_ = cos(p2), sin(p2)
        k2v, k2r = a00 * v2 + a01 * r2 + bv, a10 * v2 + a11 * r2 + br
        k2x, k2y = u0 * c2 - v2 * s2_ + cn, u0 * s2_ + v2 * c2 + ce
        v3, r3, p3 = v + hh * k2v, r + hh * k2r, psi + hh * r2
        c3, s3_ = cos(p3), sin(p3)
        k3v, k3r = a00 * v3 + a01 * r3 + bv, a10 * v3 + a11 * r3 + br
        k3x, k3y = u0 * c3 - v3 * s3_ + cn, u0 * s3_ + v3 * c3 + ce
        v4, r4, p4 = v + h * k3v, r + h * k3r, psi + h * r3
        c4, s4_ = cos(p4), sin(p4)
        k4v, k4r = a00 * v4 + a01 * r4 + bv, a10 * v4 + a11 * r4 + br
        k4x, k4y = u0 * c4 - v4 * s4_ + cn, u0 * s4_ + v4 * c4 + ce
        v, r, psi, x, y, prev = (v + w * (k1v + 2 * k2v + 2 * k3v + k4v),
                                 r + w * (k1r + 2 * k2r + 2 * k3r + k4r),
                                 psi + w * (r + 2 * r2 + 2 * r3 + r4),
                                 x + w * (k1x + 2 * k2x + 2 * k3x + k4x),
                                 y + w * (k1y + 2 * k2y + 2 * k3y + k4y), d)
    t = time.process_time() - t0
    loop = PlantRunner(sc)
    while not loop.finished:
        loop.advance(_loop_control(loop, ap, sc))
    if abs(loop.state.psi - psi) > 1e-9:
        raise SystemExit(f"bench_inprocess: the floor loop is not the loop's run (psi "
                         f"{psi} against {loop.state.psi})")
    return steps / t


def _loop_control(veh: Any, ap: Any, sc: Any) -> float:
    from auvlog.sim.wire import rudder_to_wire

    return rudder_to_wire(ap.step(veh.measure()).command.rudder_rad, sc.rudder_norm_rad)


def _package_tree(rev: str, into: Path) -> Path:
    """``rev`` of this repository laid out as the installed package (auvlog/, with sim/
    and replay/ as auvlog.sim and auvlog.replay, as pyproject's package-dir maps them)."""
    tar = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "auvlog", "sim", "replay"],
                         check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=tar, check=True)
    for sub in ("sim", "replay"):
        (into / sub).rename(into / "auvlog" / sub)
    return into


def _current_tree(into: Path) -> Path:
    """This work tree in the same layout, by symbolic links."""
    (into / "auvlog").mkdir()
    for p in (ROOT / "auvlog").iterdir():
        (into / "auvlog" / p.name).symlink_to(p)
    for sub in ("sim", "replay"):
        (into / "auvlog" / sub).symlink_to(ROOT / sub)
    return into


def _run_child(tree: Path, scenario: str, steps: int, what: str = "child") -> Any:
    env = {**os.environ, "PYTHONPATH": str(tree)}  # before the editable install's finder
    code = ("import json, sys; sys.path.insert(0, sys.argv[1]); import bench_inprocess as b; "
            "import auvlog; assert auvlog.__file__.startswith(sys.argv[2]), auvlog.__file__; "
            f"print(json.dumps(b.{what}(sys.argv[3], int(sys.argv[4]))))")
    # cwd: the tree (``-c`` puts the working folder first on sys.path)
    p = subprocess.run([sys.executable, "-c", code, str(ROOT / "bench"), str(tree), scenario,
                        str(steps)], env=env, cwd=tree, capture_output=True, text=True)
    if p.returncode:
        raise SystemExit(f"bench_inprocess: the {tree.name} child failed:\n{p.stderr[-2000:]}")
    return json.loads(p.stdout.splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=5, help="rounds (medians are reported)")
    ap.add_argument("--base", default=BASE, help=f"the version to compare with (default "
                    f"{BASE}, before issue 31 item 3)")
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    a = ap.parse_args()
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as d:
        for side in ("base", "now"):
            (Path(d) / side).mkdir()
        try:
            base = _package_tree(a.base, Path(d) / "base")
        except (subprocess.CalledProcessError, OSError) as exc:  # a shallow clone, no git
            print(f"bench_inprocess: base {a.base} cannot be exported here ({exc}): the "
                  "current tree stands in for it (ratios 1 by construction)")
            base = _current_tree(Path(d) / "base")
        trees = {"base": base, "now": _current_tree(Path(d) / "now")}
        got: dict[tuple[str, str, str], list[float]] = {}
        for i in range(a.repeat):
            for sc in a.scenarios.split(","):
                for side in (("base", "now") if i % 2 == 0 else ("now", "base")):
                    for k, v in _run_child(trees[side], sc, a.steps).items():
                        got.setdefault((sc, side, k), []).append(v)
        pieces_now = {sc: _run_child(trees["now"], sc, a.steps, "pieces")
                      for sc in a.scenarios.split(",")}
    print(f"bench_inprocess: {a.steps} steps x {a.repeat} rounds, base {a.base}, load average "
          f"{load0:.1f}-{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs; steps/s, median "
          "[min-max], per CPU second")
    ratios = []
    for sc in a.scenarios.split(","):
        if (sc, "now", "floor") in got:
            f = got[(sc, "now", "floor")]
            b = got[(sc, "base", "inproc")]
            print(f"  {sc:36s} floor  now {statistics.median(f):8.0f} [{min(f):.0f}-{max(f):.0f}]"
                  f"  floor/base inproc {statistics.median(f) / statistics.median(b):.2f}")
        for k in ("inproc", "maths"):
            b, n = got[(sc, "base", k)], got[(sc, "now", k)]
            ratio = statistics.median(n) / statistics.median(b)
            paired = [y / x for x, y in zip(b, n, strict=True)]
            if k == "inproc":
                ratios.append(ratio)
            print(f"  {sc:36s} {k:6s} base {statistics.median(b):8.0f} [{min(b):.0f}-{max(b):.0f}]"
                  f"  now {statistics.median(n):8.0f} [{min(n):.0f}-{max(n):.0f}]  now/base "
                  f"{ratio:.2f} (rounds {min(paired):.2f}-{max(paired):.2f})")
    print("where a step of the current tree goes (CPU us, each piece alone over a run's "
          "recorded inputs, first round's machine):")
    for sc, got_pieces in pieces_now.items():
        print(f"  {sc}: " + "; ".join(f"{k} {v:.2f}" for k, v in got_pieces))
    worst = min(ratios)
    print(f"target: run_in_process >= {TARGET}x the base's steps/s in every scenario: "
          f"{'met' if worst >= TARGET else 'NOT met'} (worst {worst:.2f}x)")
    # 3: it ran and missed its target (run_all.TARGET_MISSED), as the other benches
    return 0 if worst >= TARGET else 3


if __name__ == "__main__":
    sys.exit(main())
