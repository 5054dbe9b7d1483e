"""Lockstep SIL throughput, measured against its baselines in the same run.

Reports steps/s of:
  raw      two Python processes ping-ponging one UDP datagram each way per step, of the
           sizes a SIL step sends, with blocking ``recvfrom`` (the issue's baseline), and
           the same ping-pong polling its sockets as the SIL pair does (like for like);
  inproc   the in-process closed loop (plant + controller, no sockets);
  sil      the real SIL pair (``auvlog sil``), signing on: logging off, logging on, and
           logging on with polling off (``--spin-us 0``);
and the ratios sil/raw (issue 3 target >= 0.5 of the blocking ping-pong) and logging cost
1 - on/off (issue 4 target < 30 %). Usage: ``python bench/bench_sil.py [--steps N]``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

from auvlog.scenario import load_scenario
from auvlog.sim.closedloop import run_in_process

SCENARIO = "fig4-17-waypoints-rectangle"


def _recv(s: socket.socket, poll: bool) -> tuple[bytes, tuple]:
    if not poll:
        return s.recvfrom(65536)
    while True:  # what auvlog.link does while it spins (without the time limit)
        try:
            return s.recvfrom(65536)
        except BlockingIOError:
            os.sched_yield()


def _echo(port_q: mp.Queue, n: int, size: int, poll: bool) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(not poll)
    port_q.put(s.getsockname()[1])
    reply = b"r" * size
    for _ in range(n):
        _, addr = _recv(s, poll)
        s.sendto(reply, addr)
    s.close()


def raw_pingpong(n: int, poll: bool = False, out_size: int = 106,
                 back_size: int = 106) -> float:
    """Round trips/s; the sizes are those of a signed waypoint-mission step (bytes)."""
    q: mp.Queue = mp.Queue()
    p = mp.Process(target=_echo, args=(q, n, back_size, poll))
    p.start()
    port = q.get(timeout=10)
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setblocking(not poll)
    msg = b"s" * out_size
    t0 = time.perf_counter()
    for _ in range(n):
        s.sendto(msg, ("127.0.0.1", port))
        _recv(s, poll)
    dt = time.perf_counter() - t0
    p.join(10)
    s.close()
    return n / dt


def inproc(steps: int) -> float:
    sc = load_scenario(SCENARIO, {"duration_s": steps * 0.01, "mission": {
        "stop_on_complete": False}})
    t0 = time.perf_counter()
    r = run_in_process(sc)
    return len(r.frame) / (time.perf_counter() - t0)


def sil(steps: int, log: bool, spin_us: float | None = None) -> float:
    """Steps/s of the plant loop, from its own wall-clock stamps (excludes start-up)."""
    with tempfile.TemporaryDirectory() as d:
        sc_path = Path(d) / "bench.toml"
        base = load_scenario(SCENARIO).raw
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
        return float(rate) if rate else steps / wall


def step_costs(n: int = 5000) -> list[tuple[str, float]]:
    """CPU time (us) of each piece of one lockstep step, in this process, no sockets."""

    from auvlog import codec
    from auvlog.link import Link
    from auvlog.sim.closedloop import Vehicle, autopilot_for, wire_task
    from auvlog.sim.messages import actuator_message, packet_from_messages, sensor_messages

    sc = load_scenario(SCENARIO)
    key = os.urandom(32)
    plant = Link(system_id=1, component_id=25, signing_key=key, peer=("127.0.0.1", 9))
    veh, ap = Vehicle(sc), autopilot_for(sc).reset(wire_task(sc.task))
    m = veh.measure()
    sm = sensor_messages(m)
    data = plant.encode(sm)
    from pymavlink.dialects.v20 import common as mav

    rx = mav.MAVLink(None)
    p = packet_from_messages(sm, 10)
    am = actuator_message(p.t_ms, 0.1, False)
    mav = plant.mav
    first = data[1] + 12 + 13  # header + CRC + signature
    pkts = [data[:first], data[first:]]
    pieces = [
        ("plant: measure + build ATTITUDE/LOCAL_POSITION_NED", lambda: sensor_messages(
            veh.measure())),
        ("plant: encode + sign (2 msgs), auvlog.codec", lambda: plant.encode(sm)),
        ("                               pymavlink", lambda: [m.pack(mav) for m in sm]),
        ("controller: check + decode (2 msgs), Link", lambda: plant._parse(data)),
        ("          decode (2 msgs), auvlog.codec", lambda: [codec.decode(k, rx) for k in pkts]),
        ("                           pymavlink", lambda: rx.parse_buffer(data)),
        ("controller: autopilot step", lambda: ap.step(p)),
        ("controller: encode + sign HIL_ACTUATOR_CONTROLS", lambda: plant.encode([am])),
        ("plant: RK4 step", lambda: veh.plant.step(veh.state, 0.01, 0.01)),
    ]
    out = []
    for label, f in pieces:
        t0 = time.process_time()
        for _ in range(n):
            f()
        out.append((label, 1e6 * (time.process_time() - t0) / n))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=3, help="rounds; medians are reported "
                    "(the machine is shared: single runs vary by 20-50 %%)")
    a = ap.parse_args()
    n = a.steps
    cases: dict[str, Callable[[], float]] = {
        "raw": lambda: raw_pingpong(n),
        "raw_poll": lambda: raw_pingpong(n, poll=True),
        "inproc": lambda: inproc(n),
        "off": lambda: sil(n, log=False),
        "on": lambda: sil(n, log=True),
        "on_sleep": lambda: sil(n, log=True, spin_us=0),
    }
    runs: dict[str, list[float]] = {k: [] for k in cases}
    ratios: dict[str, list[float]] = {"off": [], "on": [], "on_sleep": [], "cost": []}
    for _ in range(a.repeat):  # interleaved, so that every ratio is of one round
        got = {k: f() for k, f in cases.items()}
        for k, v in got.items():
            runs[k].append(v)
        for k in ("off", "on", "on_sleep"):
            ratios[k].append(got[k] / got["raw"])
        ratios["cost"].append(1 - got["on"] / got["off"])
    med = {k: statistics.median(v) for k, v in runs.items()}
    rmed = {k: statistics.median(v) for k, v in ratios.items()}

    def spread(k: str) -> str:
        return f"[{min(ratios[k]):.2f}-{max(ratios[k]):.2f}]"

    print(f"steps per run {n}, {a.repeat} rounds, medians (ratios: median [min-max] of the "
          "rounds)")
    print(f"raw UDP ping-pong        {med['raw']:9.0f} round trips/s (blocking recvfrom)")
    print(f"  the same, polling      {med['raw_poll']:9.0f} round trips/s")
    print(f"in-process closed loop   {med['inproc']:9.0f} steps/s")
    print(f"SIL lockstep, no logging {med['off']:9.0f} steps/s   ratio to raw "
          f"{rmed['off']:.2f} {spread('off')}  (target >= 0.50)")
    print(f"SIL lockstep, logging    {med['on']:9.0f} steps/s   ratio to raw "
          f"{rmed['on']:.2f} {spread('on')}")
    print(f"  logging, --spin-us 0   {med['on_sleep']:9.0f} steps/s   ratio to raw "
          f"{rmed['on_sleep']:.2f} {spread('on_sleep')}")
    print(f"logging cost             {100 * rmed['cost']:8.1f} % [{100 * min(ratios['cost']):.1f}"
          f"-{100 * max(ratios['cost']):.1f}]  (target < 30 %)")
    print(f"SIL with logging vs the polling ping-pong: {med['on'] / med['raw_poll']:.2f}")
    print("where a step's CPU goes (us, one process, no sockets):")
    for label, us in step_costs():
        print(f"  {label:52s} {us:6.1f}")
    print(f"  raw round trip for comparison                        {1e6 / med['raw']:6.1f}")


if __name__ == "__main__":
    main()
