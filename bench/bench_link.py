"""Lockstep ping-pong between two real processes over UDP on 127.0.0.1.

(a) raw UDP bytes of the same sizes, (b) auvlog.link.Link with ATTITUDE +
LOCAL_POSITION_NED one way and HIL_ACTUATOR_CONTROLS back, signing off and on, sleeping in
recvfrom like (a), and signed with ``spin_s`` = 1 ms (polling, as ``auvlog sil`` does).
Prints steps/s and the ratio to raw.

    .venv/bin/python bench/bench_link.py [--steps 20000]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import socket
import sys
import time
from multiprocessing.connection import Connection
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from auvlog.link import Link, mavlink2

KEY = bytes(range(32))
M = mavlink2


def _raw_controller(conn: Connection, steps: int, reply_size: int) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    conn.send(s.getsockname())
    reply = bytes(reply_size)
    try:
        for _ in range(steps):
            _, addr = s.recvfrom(65536)
            s.sendto(reply, addr)
    finally:
        s.close()


def _link_controller(conn: Connection, steps: int, key: bytes | None, spin_s: float) -> None:
    lk = Link(system_id=1, component_id=1, signing_key=key, spin_s=spin_s)
    conn.send(lk.address)
    controls = [0.0] * 16
    try:
        done = 0
        while done < steps:
            d = lk.recv(5.0)
            if d is None:
                raise SystemExit("controller: timeout")
            if not d.accepted:
                continue
            att = d.messages[0]
            controls[0] = -0.5 * att.yaw
            lk.send([M.MAVLink_hil_actuator_controls_message(att.time_boot_ms * 1000,
                                                             controls, 0, 0)])
            done += 1
    finally:
        lk.close()


def bench_raw(steps: int) -> float:
    """Steps/s of raw UDP ping-pong with the same datagram sizes as the Link case."""
    parent, child = mp.Pipe()
    p = mp.Process(target=_raw_controller, args=(child, steps, 32))
    p.start()
    try:
        addr = parent.recv()
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.settimeout(5.0)
        msg = bytes(59)
        t0 = time.perf_counter()
        for _ in range(steps):
            s.sendto(msg, addr)
            s.recvfrom(65536)
        dt = time.perf_counter() - t0
        s.close()
    finally:
        p.join(10)
        if p.is_alive():
            p.terminate()
            p.join()
    return steps / dt


def bench_link(steps: int, key: bytes | None, spin_s: float = 0.0) -> tuple[float, dict[str, int]]:
    """Steps/s of Link ping-pong (plant side here, controller in another process)."""
    parent, child = mp.Pipe()
    p = mp.Process(target=_link_controller, args=(child, steps, key, spin_s))
    p.start()
    try:
        addr = parent.recv()
        lk = Link(system_id=2, component_id=1, signing_key=key, peer=tuple(addr),
                  spin_s=spin_s)
        att = M.MAVLink_attitude_message(0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        pos = M.MAVLink_local_position_ned_message(0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0)
        t0 = time.perf_counter()
        for k in range(steps):
            att.time_boot_ms = k
            att.yaw = 0.001 * (k % 1000)
            pos.time_boot_ms = k
            pos.x = 0.1 * k
            lk.send([att, pos])
            while True:
                d = lk.recv(5.0)
                if d is None:
                    raise SystemExit("plant: timeout")
                if d.accepted:
                    break
        dt = time.perf_counter() - t0
        stats = lk.stats.as_dict()
        lk.close()
    finally:
        p.join(10)
        if p.is_alive():
            p.terminate()
            p.join()
    return steps / dt, stats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeat", type=int, default=3, help="runs per case; the best is shown "
                    "(the machine is shared: the best run is the least disturbed)")
    args = ap.parse_args()
    n = args.steps
    raw = max(bench_raw(n) for _ in range(args.repeat))
    print(f"raw UDP bytes        : {raw:9.0f} steps/s  (best of {args.repeat})")
    for name, key, spin in (("Link, signing off", None, 0.0), ("Link, signing on", KEY, 0.0),
                            ("Link, signed, polling", KEY, 1e-3)):
        rate, st = max((bench_link(n, key, spin) for _ in range(args.repeat)),
                       key=lambda r: r[0])
        print(f"{name:21s}: {rate:9.0f} steps/s  ({rate / raw:.2f} x raw)  "
              f"tx {st['tx_bytes'] // st['tx_datagrams']} B/step, "
              f"rx {st['rx_bytes'] // st['rx_datagrams']} B/step, "
              f"lost {st['lost_by_sequence']}")


if __name__ == "__main__":
    mp.set_start_method("spawn")
    main()
