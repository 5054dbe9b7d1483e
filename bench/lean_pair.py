"""A lean reference SIL pair: what a lockstep plant/controller pair can reach in Python.

Issue 31 item 5: the real pair's steps/s as a ratio to a pair written for speed alone,
measured in the same bench run. Two processes over loopback UDP, lockstep, one datagram
each way per step, with every check the real link makes on a received packet (MAVLink 2
framing, length, message id, sender ids, CRC with the message's CRC_EXTRA, SHA-256
signature, per-stream timestamp replay window, sequence accounting) and the real packing
and signing of the reply, by the real link's own lean step (auvlog.rxcheck.StepRx,
auvlog.codec.pack_values: the same code, not a copy of its checks), but nothing else:

- plant: the ARIES steering model (eq. 2.40-2.42) by RK4 in plain floats with the
  record's coefficients, the servo, the float32 rudder of the wire; it sends heading,
  yaw rate, sway and position (an ATTITUDE whose seven fields carry them);
- controller: the state-feedback SMC (eq. 3.17) in plain floats with the designed K, S
  and switching gains, answering with the rudder (a whole HIL_ACTUATOR_CONTROLS, as the
  real controller sends);
- no logging, no heartbeats, no Link (a bare socket: no hook, no peer bookkeeping, no
  adaptive wait); polling or blocking receive.

Not a product: the real pair logs every datagram and value to MCAP, speaks the whole
protocol (heartbeats, missions, parameters, ground stations) and runs any controller.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import socket
import time

from auvlog.codec import SPECS, Spec, pack_values
from auvlog.rxcheck import LinkStats, RxChecker, StepRx, mavlink2, signing_timestamp_now

SENSORS = SPECS[30]  # ATTITUDE's payload (<Iffffff) carrying step, psi, r, v, x, y, t
RUDDER = SPECS[93]  # HIL_ACTUATOR_CONTROLS: time_usec = step, controls[0] = rudder
_ZEROS_15 = (0.0,) * 15
PLANT_IDS, CONTROLLER_IDS = (1, 1), (1, 191)
#: The LinkStats counters of a refused packet.
REFUSED = ("bad_crc", "bad_signature", "unsigned_rejected", "replayed", "unknown_msgid",
           "parse_errors", "reflected")


class Framer:
    """The real link's own lean step on a bare socket: the reply packed and signed by
    :func:`auvlog.codec.pack_values`, a received datagram checked and unpacked by
    :class:`auvlog.rxcheck.StepRx` (every check of the real receive side: framing,
    length, message id, sender ids, CRC with CRC_EXTRA, signature, replay window,
    sequence), and what it leaves (a stream's first datagram, a rejection) by
    :meth:`auvlog.rxcheck.RxChecker.parse`: one implementation of the checks for the
    real pair and this reference."""

    def __init__(self, key: bytes, ids: tuple[int, int], peer_ids: tuple[int, int],
                 out_spec: Spec, in_spec: Spec) -> None:
        self.mav = mav = mavlink2.MAVLink(None, srcSystem=ids[0], srcComponent=ids[1])
        mav.signing.secret_key, mav.signing.link_id = key, 0
        mav.signing.sign_outgoing, mav.signing.timestamp = True, signing_timestamp_now()
        self.stats = LinkStats()
        self.checker = RxChecker(key, mav, self.stats)
        self.step = StepRx(self.checker, (in_spec,), peer_ids)
        self.out, self.in_spec, self.peer_ids = out_spec, in_spec, peer_ids

    def pack(self, values: tuple) -> bytes:
        data = pack_values(self.out, values, self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        return data

    def check(self, pkt: bytes) -> tuple | None:
        """The wire values of the expected message in pkt, or None (counted)."""
        if self.step.check(pkt):
            return self.step.values[0]
        for p in self.checker.parse(pkt):  # a stream's first datagram, or a rejection
            if (p.sysid, p.compid) == self.peer_ids and p.spec is self.in_spec:
                return p.values
        return None

    @property
    def rejected(self) -> int:
        return sum(getattr(self.stats, k) for k in REFUSED)


def _recv(s: socket.socket, buf: bytearray) -> bytes:
    """One datagram (a polling socket spins; a blocking one waits)."""
    view = memoryview(buf)
    while True:
        try:
            n = s.recv_into(buf)
            return bytes(view[:n])
        except BlockingIOError:
            pass


def _controller(q: mp.Queue, key: bytes, gains: tuple[float, ...], norm: float,
                poll: bool) -> None:
    k1, k2, k3, s1, s2, s3, inv_stb, eta2, eps, psi_d = gains
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    q.put(s.getsockname()[1])
    f = Framer(key, CONTROLLER_IDS, PLANT_IDS, RUDDER, SENSORS)
    buf = bytearray(2048)
    pi, two_pi = math.pi, 2.0 * math.pi
    n, addr = s.recvfrom_into(buf)  # the first one blocks: it tells where to answer
    pkt = bytes(buf[:n])
    s.connect(addr)
    s.setblocking(not poll)
    while True:
        if pkt == b"end":
            break
        got = f.check(pkt)
        if got is not None:
            step, psi, r, v, _, _, _ = got
            e = (psi - psi_d + pi) % two_pi - pi
            sigma = s1 * v + s2 * r + s3 * e
            u = -(k1 * v + k2 * r + k3 * e) - inv_stb * eta2 * math.tanh(sigma / eps)
            s.send(f.pack((step, 0, u / norm, *_ZEROS_15, 0)))
        pkt = _recv(s, buf)
    s.close()


def lean_pair(steps: int, coef: tuple[float, ...], gains: tuple[float, ...],
              limit_rad: float, rate_radps: float, norm: float, dt_s: float,
              poll: bool = True) -> tuple[float, tuple[float, ...]]:
    """Steps/s of the lean pair (plant in this process, controller in a child), and the
    plant's final state (v, r, psi, x, y, rudder): the same closed loop as the real pair's,
    which tests/test_lean_pair.py holds it to."""
    a00, a01, a10, a11, b0, b1, u0 = coef
    key = bytes(range(32))
    q: mp.Queue = mp.Queue()
    p = mp.Process(target=_controller, args=(q, key, gains, norm, poll), daemon=True)
    p.start()
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.connect(("127.0.0.1", q.get(timeout=30)))
    s.setblocking(not poll)
    f = Framer(key, PLANT_IDS, CONTROLLER_IDS, SENSORS, RUDDER)
    buf = bytearray(2048)
    v = r = psi = x = y = d = 0.0
    h, w, step_max = dt_s, dt_s / 6.0, rate_radps * dt_s

    def deriv(v: float, r: float, psi: float, d: float) -> tuple[float, ...]:
        c, sn = math.cos(psi), math.sin(psi)
        return (a00 * v + a01 * r + b0 * d, a10 * v + a11 * r + b1 * d, r,
                u0 * c - v * sn, u0 * sn + v * c)

    t0 = time.perf_counter()
    for k in range(steps):
        s.send(f.pack((k, psi, r, v, x, y, k * dt_s)))
        while (got := f.check(_recv(s, buf))) is None:
            pass
        cmd = got[2] * norm  # controls[0]: float32 on the wire
        cmd = min(max(cmd, -limit_rad), limit_rad)
        d = min(max(cmd, d - step_max), d + step_max)
        k1 = deriv(v, r, psi, d)
        k2 = deriv(v + 0.5 * h * k1[0], r + 0.5 * h * k1[1], psi + 0.5 * h * k1[2], d)
        k3 = deriv(v + 0.5 * h * k2[0], r + 0.5 * h * k2[1], psi + 0.5 * h * k2[2], d)
        k4 = deriv(v + h * k3[0], r + h * k3[1], psi + h * k3[2], d)
        v += w * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        r += w * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        psi += w * (k1[2] + 2 * k2[2] + 2 * k3[2] + k4[2])
        x += w * (k1[3] + 2 * k2[3] + 2 * k3[3] + k4[3])
        y += w * (k1[4] + 2 * k2[4] + 2 * k3[4] + k4[4])
    rate = steps / (time.perf_counter() - t0)
    s.send(b"end")
    p.join(10)
    s.close()
    if f.rejected:
        raise RuntimeError(f"lean pair: {f.rejected} packets rejected")
    return rate, (v, r, psi, x, y, d)


def lean_pair_for(steps: int, poll: bool = True, scenario: str = "fig4-01-constant-heading",
                  state: bool = False) -> float | tuple[float, tuple[float, ...]]:
    """:func:`lean_pair` with the coefficients, gains and servo of ``scenario`` (a heading
    scenario flown by the state-feedback SMC from rest): its steps/s, and with ``state``
    the final plant state too."""
    from auvlog.plugins import launched
    from auvlog.scenario import load_scenario
    from auvlog.sim.processes.inprocess import autopilot_for, vehicle_for

    rec = launched(load_scenario(scenario))
    plant = vehicle_for(rec)
    coef = plant.plant._coef  # the ARIES vehicle's RK4 coefficients, as floats
    law = autopilot_for(rec).controller.law
    d = law.design
    psi_d = rec.task.reference(0.0)[0] if rec.task.reference is not None else 0.0
    gains = (*(float(k) for k in d.K), *(float(x) for x in d.S), 1.0 / d.StB,
             d.gains.eta ** 2, d.gains.eps, float(psi_d))
    act = rec.actuator
    got = lean_pair(steps, coef, gains, act.limit_rad or math.inf, act.rate_radps or math.inf,
                    rec.rudder_norm_rad, rec.dt_s, poll)
    return got if state else got[0]


if __name__ == "__main__":
    for poll in (True, False):
        print(f"lean pair, {'polling' if poll else 'blocking'}: "
              f"{lean_pair_for(20000, poll):.0f} steps/s")
