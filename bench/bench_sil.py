"""Lockstep SIL throughput, measured against its baselines in the same run.

Reports, per round (rounds interleaved; medians and [min-max] of the rounds):
  raw      two Python processes ping-ponging one UDP datagram each way per step, of the
           sizes a SIL step sends: blocking ``recvfrom``, and a plain polling loop
           (non-blocking sockets spinning on ``recv_into``, nothing else: the fastest
           Python round trip, the honest baseline of a polling pair);
  inproc   the in-process closed loop (plant + controller, no sockets);
  maths    the loop's maths alone (measurement, autopilot, RK4; no link, logging or
           table): a lockstep pair runs them in sequence, with one datagram each way, so
           1 / (1 / maths + 1 / polling ping-pong) is the ceiling of any pair;
  sil      the real SIL pair (``auvlog sil``, signing on), logging on and off, each with
           polling (``--spin-us 1000``), sleeping (``--spin-us 0``) and the adaptive wait
           (``--spin-us auto``, the default);
  loaded   the SIL pair with logging again, polling / sleeping / adaptive, while a CPU hog
           process pinned to CPU 0 runs beside it (issue 18: polling was 27 % slower than
           sleeping there; the adaptive wait must be >= sleeping);
and the ratios. Issue 18 target 3: SIL with logging >= 0.3 of the polling ping-pong.
Each SIL round also gives the CPU time per step of the plant and of the controller (user +
sys, from their end records' ``run_cpu_s``: start-up excluded), far less dependent on the
scheduler than wall time; when each side waits for the other no longer than it takes to
get the CPU, a pair steps at 1 / max(CPU per step) at best: that bound against the polling
ping-pong is printed beside target 3 (from the sleeping rounds, whose CPU is the work
alone: a polling wait spends CPU on waiting).
Each SIL round with logging also splits its median step period into four phases, from
the wall times both sides logged with their datagrams (``/<side>/mavlink``: a datagram
sent is stamped when ``sendto`` returned, one received when ``recvfrom`` did, before it is
checked): the sensors on their way to the controller, the controller's turnaround
(checks, autopilot, encode, sign, send), the command on its way back, and the plant's
turnaround (checks, RK4, measurement, encode, sign, send). Each side logs after its send,
while the other works, so logging shows only where it delays the next receive.
The load average the run saw is printed (the machine is shared).
Usage: ``python bench/bench_sil.py [--steps N] [--repeat R]``.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import multiprocessing as mp
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from lean_pair import lean_pair_for

from auvlog.link import RX, TX
from auvlog.mcaplog import read_file
from auvlog.scenario import load_scenario
from auvlog.sim.processes.inprocess import run_in_process

SCENARIO = "fig4-17-waypoints-rectangle"
#: The SIL wait strategies compared (``--spin-us`` values).
WAITS = {"poll": "1000", "sleep": "0", "auto": "auto"}


def _spin_recv(s: socket.socket, buf: bytearray) -> int:
    """Spin on a non-blocking socket until a datagram is in (nothing else)."""
    recv = s.recv_into
    while True:
        try:
            return recv(buf)
        except BlockingIOError:
            pass


def _echo(port_q: mp.Queue, n: int, size: int, poll: bool) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port_q.put(s.getsockname()[1])
    _, addr = s.recvfrom(2048)  # the first one blocks: it tells where to answer
    s.connect(addr)
    s.setblocking(not poll)
    reply, buf = b"r" * size, bytearray(2048)
    s.send(reply)
    for _ in range(n):
        if poll:
            _spin_recv(s, buf)
        else:
            s.recv_into(buf)
        s.send(reply)
    s.close()


def raw_pingpong(n: int, poll: bool = False, out_size: int = 106,
                 back_size: int = 106) -> float:
    """Round trips/s; the sizes are those of a signed waypoint-mission step (bytes)."""
    q: mp.Queue = mp.Queue()
    p = mp.Process(target=_echo, args=(q, n, back_size, poll))
    p.start()
    port = q.get(timeout=10)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.connect(("127.0.0.1", port))
    msg, buf = b"s" * out_size, bytearray(2048)
    s.send(msg)
    s.recv_into(buf)
    s.setblocking(not poll)
    t0 = time.perf_counter()
    for _ in range(n):
        s.send(msg)
        if poll:
            _spin_recv(s, buf)
        else:
            s.recv_into(buf)
    dt = time.perf_counter() - t0
    p.join(10)
    s.close()
    return n / dt


def _hog() -> None:
    os.sched_setaffinity(0, {0})
    while True:
        pass


class Hog:
    """A CPU hog process pinned to CPU 0 while the block runs (the loaded case)."""

    def __enter__(self) -> Hog:
        self.p = mp.Process(target=_hog, daemon=True)
        self.p.start()
        time.sleep(0.2)
        return self

    def __exit__(self, *exc: object) -> None:
        self.p.kill()
        self.p.join()


def inproc(steps: int) -> float:
    sc = load_scenario(SCENARIO, {"duration_s": steps * 0.01, "mission": {
        "stop_on_complete": False}})
    t0 = time.perf_counter()
    r = run_in_process(sc)
    return len(r.frame) / (time.perf_counter() - t0)


def maths(steps: int) -> float:
    """Steps/s of the closed loop's maths alone, in the order a lockstep step runs them
    (the plant's measurement, the autopilot, the plant's RK4 with the wire-rounded rudder):
    no link, no logging, no table. A lockstep pair runs the same calls one after the
    other (the controller cannot start before the plant's measurement is in, nor the
    plant step before the rudder is), and each step also carries one datagram each way,
    which the polling ping-pong times with nothing else: no pair, whatever its link and
    logging cost, steps faster than 1 / (1 / this + 1 / the polling ping-pong)."""
    from auvlog.sim.processes.inprocess import PlantRunner, autopilot_for, wire_task
    from auvlog.sim.wire import rudder_to_wire

    sc = load_scenario(SCENARIO, {"duration_s": steps * 0.01, "mission": {
        "stop_on_complete": False}})
    veh, ap = PlantRunner(sc), autopilot_for(sc).reset(wire_task(sc.task))
    norm = sc.rudder_norm_rad
    n = 0
    t0 = time.perf_counter()
    while not veh.finished:
        veh.advance(rudder_to_wire(ap.step(veh.measure()).command.rudder_rad, norm))
        n += 1
    return n / (time.perf_counter() - t0)


#: The phases of a lockstep step period, in the order they follow each other.
PHASES = ("to controller", "controller turnaround", "to plant", "plant turnaround")


@dataclass(frozen=True)
class SilRound:
    """One SIL run: plant steps per wall second, each side's CPU us per step and the
    median us of each of the step's :data:`PHASES` (logging on; NaN off)."""

    rate: float
    plant_us: float
    controller_us: float
    phases_us: tuple[float, ...] = (math.nan,) * len(PHASES)

    @property
    def bound(self) -> float:
        """Steps/s the pair could reach at best with this CPU per step (1 / the slower)."""
        return 1e6 / max(self.plant_us, self.controller_us)


def _run_cpu_us(mcap: Path, side: str, steps: int) -> float:
    """CPU us per step of one side's run (its end record's run_cpu_s)."""
    end = read_file(mcap, topics=()).metadata[f"auvlog.{side}.end"]
    return 1e6 * float(end["run_cpu_s"]) / steps


def _walls(run: Path, side: str) -> tuple[np.ndarray, np.ndarray]:
    """Wall times (ns, sorted) of one side's accepted datagrams: (sent, received)."""
    f = read_file(run / f"{side}.mcap", topics=[f"/{side}/mavlink"]).topics[f"/{side}/mavlink"]
    ok, way = f["accepted"].to_numpy(bool), f["direction"].to_numpy()
    wall = f["wall_time_ns"].to_numpy(np.int64)
    return np.sort(wall[ok & (way == TX)]), np.sort(wall[ok & (way == RX)])


def step_phases(run: Path) -> tuple[float, ...]:
    """Median us of each of a lockstep run's :data:`PHASES`, from its datagrams' wall times.

    Step k: the plant's sensors leave (``pt``), the controller has them (``cr``), its
    command leaves (``ct``), the plant has it (``pr``), the next sensors leave. Each time
    is the first of its kind after the one before; steps out of that order (a resend, a
    heartbeat of its own) are left out."""
    pt, pr = _walls(run, "plant")
    ct, cr = _walls(run, "controller")

    def after(times: np.ndarray, t: np.ndarray) -> np.ndarray:
        i = np.searchsorted(times, t)
        return np.where(i < len(times), times[np.minimum(i, len(times) - 1)], -1)

    c_in = after(cr, pt[:-1])
    c_out = after(ct, c_in)
    p_in = after(pr, c_out)
    marks = np.stack([pt[:-1], c_in, c_out, p_in, pt[1:]])
    ok = (marks[1:] >= 0).all(axis=0) & (np.diff(marks, axis=0) >= 0).all(axis=0)
    return tuple(float(np.median(d)) / 1e3 for d in np.diff(marks[:, ok], axis=0))


def sil(steps: int, log: bool, spin_us: str | None = None) -> SilRound:
    """Steps/s of the plant loop, from its own wall-clock stamps (excludes start-up), and
    the CPU per step of each side (from its end record; logging on only: ``--no-log``
    writes no file)."""
    with tempfile.TemporaryDirectory() as d:
        sc_path = Path(d) / "bench.toml"
        import tomllib

        from auvlog.scenario import builtin_scenarios

        base = tomllib.loads(builtin_scenarios()[SCENARIO].read_text(encoding="utf-8"))
        base = {**base, "name": "bench", "duration_s": steps * 0.01,
                "mission": {**base["mission"], "stop_on_complete": False}}
        import tomli_w

        sc_path.write_text(tomli_w.dumps(base))
        out = Path(d) / "run"
        args = [sys.executable, "-m", "auvlog.cli", "sil", str(sc_path), "--out", str(out),
                "--quiet"]
        if not log:
            args += ["--no-log"]
        if spin_us is not None:
            args += ["--spin-us", str(spin_us)]
        t0 = time.perf_counter()
        subprocess.run(args, check=True, capture_output=True, timeout=1200)
        wall = time.perf_counter() - t0
        m = json.loads((out / "manifest.json").read_text())
        rate = m.get("plant_steps_per_s")
        nan = float("nan")
        if not log:
            return SilRound(float(rate) if rate else steps / wall, nan, nan)
        cpu = [_run_cpu_us(out / f"{side}.mcap", side, steps)
               for side in ("plant", "controller")]
        return SilRound(float(rate) if rate else steps / wall, *cpu, step_phases(out))


def step_costs(n: int = 5000) -> list[tuple[str, float]]:
    """CPU time (us) of each piece of one lockstep step, in this process, no sockets."""

    from pymavlink.dialects.v20 import common as mav

    from auvlog import codec
    from auvlog.link import Link, StepRx
    from auvlog.sim.processes.inprocess import PlantRunner, autopilot_for, wire_task
    from auvlog.sim.processes.messages import (
        ACTUATOR_SPEC,
        ATTITUDE_SPEC,
        POSITION_SPEC,
        actuator_message,
        packet_from_messages,
        sensor_messages,
    )

    sc = load_scenario(SCENARIO)
    key = os.urandom(32)
    plant = Link(system_id=1, component_id=25, signing_key=key, peer=("127.0.0.1", 9))
    ctl = Link(system_id=1, component_id=1, signing_key=key, peer=("127.0.0.1", 9))
    veh, ap = PlantRunner(sc), autopilot_for(sc).reset(wire_task(sc.task))
    sm = sensor_messages(veh.measure())
    objs = [o.spec.cls(*o.spec.args(o.values)) for o in sm]  # the same as pymavlink objects
    data = plant.encode(sm)
    rx = mav.MAVLink(None)
    pk = ctl._parse(plant.encode(sm))
    p = packet_from_messages(pk, 10)
    am = actuator_message(p.t_ms, 0.1, False)
    first = data[1] + 12 + 13  # header + CRC + signature
    pkts = [data[:first], data[first:]]
    fresh = iter(range(10**9))

    def check(link: Link = ctl) -> list:
        next(fresh)
        return link._parse(plant.encode(sm))  # fresh timestamps: a repeat is a replay

    # the lean path (StepRx) of each side, fed fresh datagrams made beforehand (a pair of
    # its own: the pieces above move the others' sequence numbers and timestamps)
    lp = Link(system_id=1, component_id=25, signing_key=key)
    lc = Link(system_id=1, component_id=1, signing_key=key)
    ctl_step = lc.step_rx((ATTITUDE_SPEC, POSITION_SPEC), (1, 25))
    plant_step = lp.step_rx((ACTUATOR_SPEC,), (1, 1))
    lc._parse(lp.encode(sm))  # its streams known, as after a run's first step
    lp._parse(lc.encode([am]))
    sensors = iter([lp.encode(sm) for _ in range(n)])
    commands = iter([lc.encode([am]) for _ in range(n)])

    def lean(step: StepRx, data: Iterator[bytes]) -> None:
        if not step.check(next(data)):
            raise RuntimeError("bench: the lean path refused a step")

    # the link's whole per-step cost, both sides, over loopback in this process: each
    # side encodes, signs and sends, the other receives and checks (lean), no hook
    a = Link(system_id=1, component_id=25, signing_key=key)
    b = Link(system_id=1, component_id=1, signing_key=key, peer=a.address)
    a.peer = b.address
    a_step, b_step = a.step_rx((ACTUATOR_SPEC,), (1, 1)), b.step_rx(
        (ATTITUDE_SPEC, POSITION_SPEC), (1, 25))
    a.send(sm)
    b.recv(1.0)
    b.send([am])
    a.recv(1.0)

    def link_step() -> None:
        a.send(sm)
        if b.recv(1.0, b_step) is not b_step:
            raise RuntimeError("bench: the controller's link refused a step")
        b.send([am])
        if a.recv(1.0, a_step) is not a_step:
            raise RuntimeError("bench: the plant's link refused a step")

    pieces = [
        ("plant: measure + sensor values (codec.Outgoing)", lambda: sensor_messages(
            veh.measure())),
        ("plant: encode + sign (2 msgs), auvlog.codec", lambda: plant.encode(sm)),
        ("                               pymavlink", lambda: [m.pack(plant.mav) for m in objs]),
        ("controller: encode + check + unpack (2 msgs), parse", check),
        ("controller: check + unpack (2 msgs), lean StepRx", lambda: lean(ctl_step,
                                                                          sensors)),
        ("plant: check + unpack the command, lean StepRx", lambda: lean(plant_step,
                                                                        commands)),
        ("link, both sides: send + recv both ways, lean", link_step),
        ("          decode to pymavlink objects, codec", lambda: [codec.decode(k, rx)
                                                              for k in pkts]),
        ("                                   pymavlink", lambda: rx.parse_buffer(data)),
        ("controller: SensorPacket from the packets", lambda: packet_from_messages(pk, 10)),
        ("controller: autopilot step", lambda: ap.step(p)),
        ("controller: encode + sign HIL_ACTUATOR_CONTROLS", lambda: ctl.encode([am])),
        ("plant: RK4 step", lambda: veh.plant.step(veh.state, 0.01, 0.01)),
    ]
    with tempfile.TemporaryDirectory() as d, _logging_pieces(Path(d), sc, p, ap.step(p),
                                                             n) as logging:
        pieces += logging
        out = []
        for label, f in pieces:
            t0 = time.process_time()
            for _ in range(n):
                f()
            out.append((label, 1e6 * (time.process_time() - t0) / n))
    for link in (plant, ctl, lp, lc, a, b):
        link.close()
    return out


@contextlib.contextmanager
def _logging_pieces(run: Path, sc, p, c, n: int
                    ) -> Iterator[list[tuple[str, Callable[[], None]]]]:
    """Each side's MCAP logging of one step as the processes do it (log_state /
    log_step with their datagrams, a step's sim time apart: the rows' encoding and the
    chunk's compression and write fall in the steps that close a chunk, every 0.5 s of
    sim time), on real files in ``run``."""
    from auvlog.node import Node
    from auvlog.sim.processes.controller import ControllerProcess
    from auvlog.sim.processes.plant import PlantProcess

    (run / "manifest.json").write_text(json.dumps({"run_epoch_ns": time.time_ns()}))
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGTERM, signal.SIGINT,
                                                        signal.SIGHUP)}
    nodes = [Node(side, run, sc, peer=None, key=None, system_id=1, component_id=cid,
                  mav_type=0) for side, cid in (("plant", 25), ("controller", 1))]
    plant = PlantProcess(sc, nodes[0], mode="lockstep", speed=1.0, peer_timeout_s=1.0,
                         resend_s=0.1, progress=False)
    ctl = ControllerProcess(sc, nodes[1], 1.0)
    sensors, command = bytes(76), bytes(37)  # a step's two datagrams (sizes of the wire's)
    packets = iter([dataclasses.replace(p, step=k, t_ms=sc.dt_ms * k) for k in range(n)])

    def plant_step() -> None:
        node, veh = plant.node, plant.veh
        node._on_datagram(RX, command, time.time_ns(), "127.0.0.1:1", True)
        veh.step += 1
        node.t_sim_s = veh.t_ms / 1000.0
        node._on_datagram(TX, sensors, time.time_ns(), "127.0.0.1:1", True)
        plant.log_state()

    def controller_step() -> None:
        node, q = ctl.node, next(packets)
        node._on_datagram(RX, sensors, time.time_ns(), "127.0.0.1:1", True)
        node.t_sim_s = q.t_s
        node._on_datagram(TX, command, time.time_ns(), "127.0.0.1:1", True)
        ctl.log_step(q, c)

    try:
        yield [("plant: MCAP logging (state + 2 datagrams)", plant_step),
               ("controller: MCAP logging (4 channels + 2 datagrams)", controller_step)]
    finally:
        for node in nodes:
            node.close("completed")
        for sig, h in handlers.items():
            signal.signal(sig, h)


def _cases(n: int, waits: dict[str, str]) -> dict[str, Callable[[], float | SilRound]]:
    cases: dict[str, Callable[[], float | SilRound]] = {
        "raw": lambda: raw_pingpong(n),
        "raw_poll": lambda: raw_pingpong(n, poll=True),
        "inproc": lambda: inproc(n),
        "maths": lambda: maths(n),
        "lean_poll": lambda: lean_pair_for(n, poll=True),
        "lean": lambda: lean_pair_for(n, poll=False),
    }
    for log in ("on", "off"):
        for w, us in waits.items():
            cases[f"{log}_{w}"] = lambda log=log, us=us: sil(n, log=log == "on", spin_us=us)
    return cases


def _loaded(n: int, waits: dict[str, str]) -> dict[str, SilRound]:
    with Hog():
        return {f"hog_{w}": sil(n, log=True, spin_us=us) for w, us in waits.items()}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=3, help="rounds; medians are reported "
                    "(the machine is shared: single runs vary by 20-50 %%)")
    ap.add_argument("--waits", default=",".join(WAITS),
                    help=f"comma-separated subset of {','.join(WAITS)} (default all; "
                    "the hog ratios need sleep)")
    ap.add_argument("--cost-steps", type=int, default=5000,
                    help="calls per piece in the CPU-per-piece table (default 5000)")
    a = ap.parse_args()
    waits = {w: WAITS[w] for w in a.waits.split(",") if w in WAITS}
    if not waits or len(waits) != len(a.waits.split(",")) or "sleep" not in waits:
        ap.error(f"--waits: a comma-separated subset of {','.join(WAITS)} with sleep")
    n = a.steps
    cases = _cases(n, waits)
    runs: dict[str, list[float]] = {}
    ratios: dict[str, list[float]] = {}
    cpu: dict[str, list[float]] = {}  # "<case> plant" / "<case> controller": us per step
    phases: dict[str, list[tuple[float, ...]]] = {}  # per logging case: its rounds' phases
    loads = [os.getloadavg()[0]]

    def keep(d: dict[str, list[float]], k: str, v: float) -> None:
        d.setdefault(k, []).append(v)

    for _ in range(a.repeat):  # interleaved, so that every ratio is of one round
        got: dict[str, float | SilRound] = {k: f() for k, f in cases.items()}
        got.update(_loaded(n, waits))
        loads.append(os.getloadavg()[0])
        rate: dict[str, float] = {}
        for k, v in got.items():
            if isinstance(v, SilRound):
                keep(cpu, f"{k} plant", v.plant_us)
                keep(cpu, f"{k} controller", v.controller_us)
                if not math.isnan(v.phases_us[0]):
                    phases.setdefault(k, []).append(v.phases_us)
                v = v.rate
            rate[k] = v
            keep(runs, k, v)
        for w in waits:
            keep(ratios, f"on_{w}/raw_poll", rate[f"on_{w}"] / rate["raw_poll"])
            keep(ratios, f"on_{w}/raw", rate[f"on_{w}"] / rate["raw"])
            keep(ratios, f"on_{w}/inproc", rate[f"on_{w}"] / rate["inproc"])
            keep(ratios, f"cost_{w}", 1 - rate[f"on_{w}"] / rate[f"off_{w}"])
            keep(ratios, f"hog_{w}/hog_sleep", rate[f"hog_{w}"] / rate["hog_sleep"])
            keep(ratios, f"on_{w}/lean_poll", rate[f"on_{w}"] / rate["lean_poll"])
            keep(ratios, f"on_{w}/lean", rate[f"on_{w}"] / rate["lean"])
        keep(ratios, "lean_poll/raw_poll", rate["lean_poll"] / rate["raw_poll"])
        keep(ratios, "raw_poll/raw", rate["raw_poll"] / rate["raw"])
        # the ceiling of any pair (maths() docstring) against the polling ping-pong
        keep(ratios, "ceiling/raw_poll", rate["maths"] / (rate["maths"] + rate["raw_poll"]))
        sleep = got["on_sleep"]
        assert isinstance(sleep, SilRound)
        keep(ratios, "bound/raw_poll", sleep.bound / rate["raw_poll"])
    _report(n, a.repeat, runs, ratios, cpu, loads, waits, a.cost_steps)
    _report_phases(phases, statistics.median(runs["raw_poll"]))


def _report_phases(phases: dict[str, list[tuple[float, ...]]], raw_poll: float) -> None:
    """Where a step's wall time goes (module doc), medians over the rounds."""
    print("where a step's period goes (us, medians over the rounds of each case's median "
          f"step; logging on): {' | '.join(PHASES)} | period")
    for k, rounds in phases.items():
        med = [statistics.median(r[i] for r in rounds) for i in range(len(PHASES))]
        print(f"  {k:9s} " + "  ".join(f"{x:6.1f}" for x in med) + f"  {sum(med):6.1f}")
    print(f"  a polling ping-pong's whole round trip: {1e6 / raw_poll:.1f}")


def _report(n: int, repeat: int, runs: dict[str, list[float]],
            ratios: dict[str, list[float]], cpu: dict[str, list[float]],
            loads: list[float], waits: dict[str, str], cost_steps: int) -> None:
    med = {k: statistics.median(v) for k, v in runs.items()}

    def r(k: str) -> str:
        v = ratios[k]
        return f"{statistics.median(v):.2f} [{min(v):.2f}-{max(v):.2f}]"

    def rate(k: str) -> str:
        v = runs[k]
        return f"{med[k]:9.0f} [{min(v):.0f}-{max(v):.0f}]"

    def cpu_us(k: str) -> str:
        """CPU us per step of both sides of SIL case k (logging on: from its files)."""
        if k.startswith("off_"):
            return ""
        p, c = cpu[f"{k} plant"], cpu[f"{k} controller"]
        return (f"   CPU us/step plant {statistics.median(p):5.1f} [{min(p):.1f}-{max(p):.1f}]"
                f" controller {statistics.median(c):5.1f} [{min(c):.1f}-{max(c):.1f}]")

    print(f"steps per run {n}, {repeat} rounds, medians [min-max of the rounds]; load "
          f"average (1 min) {min(loads):.1f}-{max(loads):.1f} on {os.cpu_count()} CPUs")
    print(f"raw UDP ping-pong, blocking   {rate('raw')} round trips/s")
    print(f"raw UDP ping-pong, polling    {rate('raw_poll')} round trips/s   "
          f"(x{r('raw_poll/raw')} blocking)")
    print(f"in-process closed loop        {rate('inproc')} steps/s")
    print(f"the loop's maths alone        {rate('maths')} steps/s   (measure + autopilot + "
          "RK4, in sequence in any lockstep pair)")
    print(f"lean reference pair, polling  {rate('lean_poll')} steps/s   (x{r('lean_poll/raw_poll')}"
          " the polling ping-pong; bench/lean_pair.py)")
    print(f"lean reference pair, blocking {rate('lean')} steps/s")
    for log in ("off", "on"):
        for w in waits:
            print(f"SIL lockstep, logging {log:3s}, {w:5s} {rate(f'{log}_{w}')} steps/s"
                  f"{cpu_us(f'{log}_{w}')}")
    for w in waits:
        print(f"SIL logging, {w:5s}: vs polling ping-pong {r(f'on_{w}/raw_poll')}  vs blocking "
              f"{r(f'on_{w}/raw')}  vs in-process {r(f'on_{w}/inproc')}  logging cost "
              f"{r(f'cost_{w}')}  vs the lean pair polling {r(f'on_{w}/lean_poll')} / "
              f"blocking {r(f'on_{w}/lean')}")
    print("target (issue 31): SIL with logging >= 0.15 of the polling ping-pong and >= 0.75 of "
          "the lean reference pair")
    print("target: SIL with logging >= 0.30 of the polling ping-pong; at best, from the CPU "
          f"per step of the sleeping rounds (1 / the slower side): {r('bound/raw_poll')}; "
          f"with a link and logging that cost nothing (the maths plus one polling round trip "
          f"per step): {r('ceiling/raw_poll')}")
    print("loaded (a CPU hog pinned to CPU 0 beside the pair), logging on:")
    for w in waits:
        print(f"  {w:5s} {rate(f'hog_{w}')} steps/s   vs sleeping {r(f'hog_{w}/hog_sleep')}"
              f"{cpu_us(f'hog_{w}')}")
    print("target: adaptive >= sleeping when loaded")
    print("where a step's CPU goes (us, one process, no sockets):")
    for label, us in step_costs(cost_steps):
        print(f"  {label:52s} {us:6.1f}")
    print(f"  raw polling round trip for comparison                {1e6 / med['raw_poll']:6.1f}")


if __name__ == "__main__":
    main()
