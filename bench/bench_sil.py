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
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from sim.closedloop import run_in_process
from sim.scenario import load_scenario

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
    from sim.autopilot import Autopilot
    from sim.closedloop import Vehicle
    from sim.wire import actuator_message, packet_from_messages, sensor_messages

    sc = load_scenario(SCENARIO)
    key = os.urandom(32)
    plant = Link(system_id=1, component_id=25, signing_key=key, peer=("127.0.0.1", 9))
    veh, ap = Vehicle(sc), Autopilot(sc.controller)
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
    a = ap.parse_args()
    n = a.steps
    raw = raw_pingpong(n)
    raw_poll = raw_pingpong(n, poll=True)
    ip = inproc(n)
    off = sil(n, log=False)
    on = sil(n, log=True)
    on_sleep = sil(n, log=True, spin_us=0)
    print(f"steps per run            {n}")
    print(f"raw UDP ping-pong        {raw:9.0f} round trips/s (blocking recvfrom)")
    print(f"  the same, polling      {raw_poll:9.0f} round trips/s")
    print(f"in-process closed loop   {ip:9.0f} steps/s")
    print(f"SIL lockstep, no logging {off:9.0f} steps/s   ratio to raw {off / raw:.2f}"
          f"  (target >= 0.50; to polling raw {off / raw_poll:.2f})")
    print(f"SIL lockstep, logging    {on:9.0f} steps/s   ratio to raw {on / raw:.2f}"
          f"  (to polling raw {on / raw_poll:.2f})")
    print(f"  logging, --spin-us 0   {on_sleep:9.0f} steps/s   ratio to raw {on_sleep / raw:.2f}")
    print(f"logging cost             {100 * (1 - on / off):8.1f} %  (target < 30 %)")
    print("where a step's CPU goes (us, one process, no sockets):")
    for label, us in step_costs():
        print(f"  {label:52s} {us:6.1f}")
    print(f"  raw round trip for comparison                        {1e6 / raw:6.1f}")


if __name__ == "__main__":
    main()
