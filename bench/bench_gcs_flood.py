"""A datagram flood on the ground-station port must not starve the control loop.

Starts a real-time SIL run (10 Hz, 10x) with ``--gcs`` towards a ground station played
here, then floods the controller's ground-station port from another socket for
``--flood-s`` wall seconds, and prints how many plant steps fell in the flood and how
many got their controller answer (``/plant/latency`` rows), with the loop latency in and
before the flood, and what the controller read of the flood (``/controller/gcs_link``).
Target: every step in the flood answered (the controller reads at most 8 datagrams of
that port per loop turn; the kernel drops the rest).
Usage: ``python bench/bench_gcs_flood.py [--flood-s 5]``.
"""

from __future__ import annotations

import argparse
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from auvlog.link import Link, mavlink2
from auvlog.mcaplog import read_run

SCENARIO = """
name = "gcs-flood"
duration_s = 300.0
dt_s = 0.1
[run]
mode = "realtime"
speed = 10.0
[controller]
type = "waypoint"
[mission]
waypoints = [[0.0, 0.0, 4.0], [400.0, 0.0, 4.0], [400.0, 300.0, 4.0]]
"""


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flood-s", type=float, default=5.0)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp())
    (tmp / "s.toml").write_text(SCENARIO)
    gcs = Link(system_id=255, component_id=190)
    p = subprocess.Popen([sys.executable, "-m", "auvlog.cli", "sil", str(tmp / "s.toml"),
                          "--out", str(tmp / "run"), "--quiet", "--gcs",
                          f"udp:127.0.0.1:{gcs.address[1]}"], stderr=subprocess.PIPE, text=True)
    vehicle = None
    while vehicle is None:  # the run is under way: 5 s of sim time flown
        dg = gcs.recv(1.0)
        if dg and any(m.get_type() == "ATTITUDE" and m.time_boot_ms > 5000
                      for m in dg.messages):
            vehicle = dg.peer
    raw = Link(system_id=254).encode([mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)])
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    wall = time.time_ns() - time.monotonic_ns()
    t0, n = time.monotonic(), 0
    while time.monotonic() - t0 < args.flood_s:
        for _ in range(100):
            s.sendto(raw, vehicle)
        n += 100
    t1 = time.monotonic()
    time.sleep(3.0)
    p.send_signal(signal.SIGINT)
    p.communicate(timeout=60)
    gcs.close()
    log = read_run(tmp / "run").topics
    lat, st = log["/plant/latency"], log["/plant/state"]
    a, b = t0 * 1e9 + wall, t1 * 1e9 + wall
    inside = lat[(lat.wall_time_ns >= a) & (lat.wall_time_ns <= b)]
    before = lat[lat.wall_time_ns < a]
    steps = int(((st.wall_time_ns >= a) & (st.wall_time_ns <= b)).sum())
    gl = log["/controller/gcs_link"].iloc[-1]
    print(f"flood: {n} datagrams in {t1 - t0:.1f} s ({n / (t1 - t0):.0f}/s); controller read "
          f"{int(gl.rx_datagrams)} ({int(gl.foreign)} foreign)")
    print(f"plant steps in the flood: {steps}, answered: {len(inside)}; latency p50 / max "
          f"{inside.latency_s.median() * 1e3:.2f} / {inside.latency_s.max() * 1e3:.2f} ms "
          f"(before: {before.latency_s.median() * 1e3:.2f} / "
          f"{before.latency_s.max() * 1e3:.2f} ms)")
    return 0 if steps and len(inside) >= steps else 1


if __name__ == "__main__":
    sys.exit(main())
