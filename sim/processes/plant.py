"""The plant process: ARIES dynamics stepping against a controller over MAVLink/UDP.

Lockstep (default): publish the sensors of step k (stamped t_k), wait for the
HIL_ACTUATOR_CONTROLS stamped t_k, integrate to t_k+1. Deterministic; a lost datagram is
re-sent after ``resend_s`` (re-encoded, so it passes the peer's replay check); the
controller answers a repeated step with the command it already computed.

Real time: steps tick on the wall clock (scaled by ``speed``); the rudder is the last
command received (zero-order hold); the loop latency (sensors sent -> matching actuator
received) is measured per step. If no valid command comes for ``peer_timeout_s`` the
rudder is centred (real time) or the run stops with an error (lockstep): "controller
lost" when the controller fell silent (only HEARTBEAT and HIL_ACTUATOR_CONTROLS from the
controller ids count as its life; an echo of the plant's own packets is refused by the
link), "no progress" (exit 5) when it is heard but sends no command the plant accepts.

Without a peer address (an external controller, docs/mavlink.md "Writing a controller in
another process") the plant first waits up to ``wait_controller_s`` for a packet that
passes the link's checks from the controller ids (sysid 1, compid 1) and answers to the
address it came from.
"""

from __future__ import annotations

import select
import sys
import time
from pathlib import Path

from auvlog import exitcodes, health
from auvlog.addresses import LOOPBACK
from auvlog.arrivals import Arrivals
from auvlog.codec import Packet
from auvlog.foxglove import VehicleViews
from auvlog.health import SLOW_STEP_S
from auvlog.link import Datagram, StepRx, mavlink2
from auvlog.mission import GeoOrigin
from auvlog.mission.geodesy import DEFAULT_ORIGIN
from auvlog.node import Failed, Node, PeerLost
from auvlog.progress import say
from auvlog.proto import auvlog_pb2 as pb
from auvlog.record import RunRecord
from auvlog.sidelines import PEER_FROM_LAUNCHER, parse_peer_line, ready_line
from auvlog.sim.angles import wrap_angle
from auvlog.sim.processes.inprocess import PlantRunner
from auvlog.sim.processes.messages import (
    ACTUATOR_SPEC,
    CONTROLLER_COMPID,
    FLAG_MISSION_COMPLETE,
    PLANT_COMPID,
    VEHICLE_SYSID,
    plausible_control,
    sensor_messages,
)

CONTROLLER_IDS = (VEHICLE_SYSID, CONTROLLER_COMPID)
#: How the reason of a plant that no external controller reached starts (the launcher
#: repeats the plant's reason, which says what arrived, from its end record).
NO_CONTROLLER = "no controller connected"
#: How long (wall s) such a plant waits for that line: the launcher's wait for the
#: controller's READY (30 s) plus the mission upload's retries.
PEER_LINE_TIMEOUT_S = 60.0
#: Longest PEER line read (characters): "PEER " + a host name + ":port".
PEER_LINE_MAX = 300
#: What proves the controller lives (Link peer_types): its heartbeat and its commands.
CONTROLLER_LIFE = frozenset({"HEARTBEAT", "HIL_ACTUATOR_CONTROLS"})


class PlantProcess:
    def __init__(self, rec: RunRecord, node: Node, *, mode: str, speed: float,
                 peer_timeout_s: float, resend_s: float, progress: bool) -> None:
        self.rec, self.node, self.mode, self.speed = rec, node, mode, speed
        self.peer_timeout_s, self.resend_s = peer_timeout_s, resend_s
        #: The run's health (auvlog.health): steps centred by the fail-safe, slow answers.
        self.failsafe_steps = self.slow_steps = 0
        #: Real time: give up after this long without the controller (wall s).
        self.abort_after_s = max(10.0, 5.0 * peer_timeout_s)
        self.veh = PlantRunner(rec)
        self.progress = progress
        self._state = pb.PlantState(u0_mps=self.veh.plant.surge_mps(self.veh.state))
        self._latency = pb.LoopLatency()
        self._pose_every = max(1, round(0.1 / rec.dt_s))  # foxglove pose at 10 Hz sim
        self._views = VehicleViews(GeoOrigin(*(rec.origin or DEFAULT_ORIGIN)))
        self._stats_every = max(1, round(1.0 / rec.dt_s))  # link stats at 1 Hz sim
        self.latencies: list[float] = []
        self.complete = False
        self._t0 = time.monotonic()
        self._last_progress = 0.0
        #: monotonic s of the last command accepted (or of the start of stepping)
        self.commanded_at = self._t0
        #: this side's longest step beyond the peer timeout, and the controller's step it
        #: gave up waiting for (``auvlog.health``: which side hung)
        self.hung: dict | None = None
        self.waited: dict | None = None
        #: The lean path of the datagram a lockstep step expects: the command alone (a
        #: heartbeat or anything else riding along takes the general path, Link.recv).
        self.lean = node.link.step_rx((ACTUATOR_SPEC,), CONTROLLER_IDS)

    def advance(self, control: float) -> None:
        """One integration step, timed: a vehicle (a plugin's) that takes longer than the
        peer timeout is this side's hang, not its controller's."""
        step, t_s, t0 = self.veh.step, self.veh.t_ms / 1000.0, time.perf_counter()
        self.veh.advance(control)
        took = time.perf_counter() - t0
        if took > self.peer_timeout_s:
            self.hung = health.longer_hang(self.hung, step, t_s, took, self.peer_timeout_s)
            self.node.event(f"step {step} took {took:.2f} s to integrate, longer than the "
                            f"peer timeout {self.peer_timeout_s:.1f} s", "warning")

    # ---------------------------------------------------------------- logging
    def log_state(self) -> None:
        """The step's state (and at 10 Hz its pose) as rows of plain values, with the
        datagrams so far (encoded when the log's chunk closes: auvlog.mcaplog.rows)."""
        v, s, node = self.veh, self.veh.state, self.node
        # a vehicle whose speed is a state changes u0 (surge_mps)
        rows: list = [(self._fill_state, v.t_ms / 1000.0, time.time_ns(), v.step, s.v, s.r,
                       wrap_angle(s.psi), s.x, s.y, s.rudder, v.rudder_cmd,
                       v.plant.surge_mps(s))]
        if v.step % self._pose_every == 0:
            rows.append((self._fill_pose, v.t_ms, s.x, s.y, s.psi))
        node.flush_datagrams(rows)
        if v.step % self._stats_every == 0:
            node.log_stats(self.latency_summary())

    def _fill_state(self, row: tuple) -> tuple:
        """A state row as its /plant/state message (one object, reused)."""
        m = self._state
        (_, m.t_sim_s, m.wall_time_ns, m.step, m.v_mps, m.r_radps, m.psi_rad, m.x_m, m.y_m,
         m.rudder_rad, m.rudder_cmd_rad, m.u0_mps) = row
        return (("/plant/state", m, None),)

    def _fill_latency(self, row: tuple) -> tuple:
        """A latency row as its /plant/latency message (one object, reused)."""
        m = self._latency
        _, m.t_sim_s, m.wall_time_ns, m.step, m.latency_s = row
        return (("/plant/latency", m, None),)

    def _fill_pose(self, row: tuple) -> tuple:
        """A pose row (t ms, x m, y m, psi rad) as Foxglove's views of the vehicle
        (auvlog.foxglove): pose, geodetic fix, frames."""
        _, t_ms, x, y, psi = row
        pose, fix, tfs = self._views.update(self.node.run_epoch_ns + t_ms * 1_000_000, x, y, psi)
        t = t_ms / 1000.0
        return (("/plant/pose", pose, t), ("/plant/location", fix, t), ("/plant/tf", tfs, t))

    def latency_summary(self) -> tuple[float, float, float] | None:
        if not self.latencies:
            return None
        srt = sorted(self.latencies[-1000:])
        return self.latencies[-1], srt[len(srt) // 2], max(self.latencies)

    def show_progress(self) -> None:
        now = time.monotonic()
        if self.progress and now - self._last_progress > 0.5:
            self._last_progress = now
            rate = self.veh.step / max(now - self._t0, 1e-9)
            say(f"progress {self.veh.t_ms / 1000.0:.2f} {self.rec.duration_s:.2f} {rate:.0f}")

    # ---------------------------------------------------------------- stepping
    def peer_from_launcher(self, timeout_s: float = PEER_LINE_TIMEOUT_S) -> None:
        """The controller's address from the launcher's PEER line on stdin; PeerLost (one
        line) on EOF (the launcher gave up on the controller), timeout or a bad line."""
        node, end = self.node, time.monotonic() + timeout_s
        while (left := end - time.monotonic()) > 0:
            node.check_stop()
            if select.select([sys.stdin], [], [], min(left, 0.1))[0]:
                raw = sys.stdin.readline(PEER_LINE_MAX)  # bounded: stdin may be anyone's
                if not raw:
                    raise PeerLost("the launcher closed stdin before naming the controller")
                try:
                    self.node.link.peer = parse_peer_line(raw)
                except ValueError as exc:
                    raise PeerLost(f"--peer stdin: {exc}") from None
                host, port = self.node.link.peer
                node.event(f"controller at {host}:{port} (from the launcher)")
                return
        raise PeerLost(f"the launcher named no controller within {timeout_s:g} s")

    def wait_for_controller(self, timeout_s: float) -> None:
        """Learn the controller's address from its first accepted packet (any message from
        the controller ids, signed with the run's key when signing is on)."""
        node, link = self.node, self.node.link
        end = time.monotonic() + timeout_s
        arrived = Arrivals(CONTROLLER_IDS)
        while (left := end - time.monotonic()) > 0:
            node.check_stop()
            dg = link.recv(min(left, 0.1))
            if dg is None:
                continue
            arrived.add(dg)
            if not dg.messages:
                continue
            if any((m.get_srcSystem(), m.get_srcComponent()) == CONTROLLER_IDS
                   for m in dg.messages):
                link.peer = dg.peer
                node.event(f"controller connected from {dg.peer[0]}:{dg.peer[1]}")
                return
            link.peer = None  # accepted, but not from the controller: keep waiting
        host, port = link.address
        raise PeerLost(f"{NO_CONTROLLER} within {timeout_s:g} s at udp:{host}:{port}; "
                       f"{arrived.describe()}")

    def _actuator_for(self, msgs: list[Packet], t_ms: int) -> float | None:
        """controls[0] of the HIL_ACTUATOR_CONTROLS answering t_ms, if valid."""
        for msg in msgs:
            kind = msg.name
            if kind == "HEARTBEAT":
                self._peer_state(msg)
            if kind != "HIL_ACTUATOR_CONTROLS":
                continue
            if (msg.sysid, msg.compid) != CONTROLLER_IDS:
                continue
            c = self._command(msg.get("time_usec"), msg.get("flags"), msg.get("controls")[0],
                              t_ms)
            if c is not None:
                return c
        return None

    def command_in(self, dg: Datagram | StepRx | None, t_ms: int) -> float | None:
        """The command answering t_ms in what ``link.recv(timeout, self.lean)`` returned:
        the lean step's values, or the packets of a datagram the general path took."""
        if dg is self.lean:  # time_usec, flags, controls[0] of its wire values
            v = dg.values[0]
            return self._command(v[0], v[1], v[2], t_ms)
        if dg is not None and dg.packets:
            return self._actuator_for(dg.packets, t_ms)
        return None

    def _command(self, time_usec: int, flags: int, control: float, t_ms: int) -> float | None:
        """control (a HIL_ACTUATOR_CONTROLS' controls[0]) if it answers the step stamped
        t_ms and is plausible; None if not (out of range: counted, whatever step it
        claims to answer). The one check of a command, on the lean path and the other."""
        if not plausible_control(control):
            self.node.rejected_values += 1
            return None
        if time_usec != t_ms * 1000:
            return None
        if flags & FLAG_MISSION_COMPLETE:
            self.complete = True
        return control

    def stalled(self, now: float, waited_s: float) -> Exception:
        """Why no valid command came for waited_s: the controller fell silent (PeerLost,
        the default message) or it is heard but sends nothing the plant accepts (Failed,
        exit NO_PROGRESS: the livelock of a pair where one side rejects the other's
        values, which heartbeats alone would keep going for ever)."""
        silence = self.node.hb.peer_silent_for(now)
        if silence > self.peer_timeout_s:
            self.waited = {"step": self.veh.step, "t_sim_s": self.veh.t_ms / 1000.0,
                           "waited_s": now - self.commanded_at}
            return PeerLost()
        return Failed(
            f"no progress: the controller is heard (last {silence:.1f} s ago) but sent no "
            f"command the plant accepts for {waited_s:.1f} s at t = {self.veh.t_ms / 1000.0:.2f}"
            f" s ({self.node.rejected_values} rejected as out of range); stopping "
            f"({self.mode})", exitcodes.NO_PROGRESS)

    def _peer_state(self, hb: Packet) -> None:
        """A controller that says it failed (MAV_STATE_EMERGENCY) ends the run now: no
        waiting out the peer timeout on a rudder nobody commands."""
        if (hb.get("system_status") == mavlink2.MAV_STATE_EMERGENCY
                and (hb.sysid, hb.compid) == CONTROLLER_IDS):
            raise PeerLost(f"controller failed (MAV_STATE_EMERGENCY) at t = "
                           f"{self.veh.t_ms / 1000.0:.2f} s: stopping, rudder centred")

    def publish(self) -> tuple[list, float]:
        """Send this step's sensors, then log the step while the controller works on it.

        Returns the sensor messages and when they left (monotonic s)."""
        node = self.node
        node.t_sim_s = self.veh.t_ms / 1000.0
        msgs = sensor_messages(self.veh.measure())
        node.link.send(msgs + node.hb.poll(time.monotonic()))
        sent = time.monotonic()
        self.log_state()
        return msgs, sent

    def run_lockstep(self) -> None:
        veh, node, link = self.veh, self.node, self.node.link
        step = self.lean
        self.commanded_at = time.monotonic()
        while not veh.finished:
            node.check_stop()
            t_ms = veh.t_ms
            msgs, sent = self.publish()
            resend_at = sent + self.resend_s
            control = None
            while control is None:
                control = self.command_in(link.recv(max(resend_at - time.monotonic(), 0.0),
                                                    step), t_ms)
                now = time.monotonic()
                if control is None and now >= resend_at:
                    if now - self.commanded_at > self.peer_timeout_s:
                        raise self.stalled(now, self.peer_timeout_s)
                    node.check_stop()
                    link.send(msgs + node.hb.poll(now))
                    node.resent += 1
                    resend_at = now + self.resend_s
            self.commanded_at = time.monotonic()
            self.advance(control)
            self.show_progress()
            if self.complete and self.rec.stop_on_complete:
                node.event(f"mission complete at t = {veh.t_ms / 1000.0:.2f} s")
                break

    #: Real time, behind schedule: datagrams still read per tick (a loop that cannot keep
    #: up must still hear its controller; a flood must not hold the tick).
    BEHIND_READS = 64

    def collect(self, next_tick: float, sent_at: dict[int, float]) -> float | None:
        """Read commands until next_tick (at least the waiting ones, up to BEHIND_READS,
        when behind); the newest valid one (ZOH), or None."""
        node, veh, control = self.node, self.veh, None
        behind = 0
        while True:
            wait = next_tick - time.monotonic()
            if wait <= 0.0:
                behind += 1
                if behind > self.BEHIND_READS:
                    return control
            dg = node.link.recv(max(wait, 0.0))
            if dg is None:
                if wait <= 0.0:
                    return control
                continue
            for msg in dg.packets:
                if msg.name == "HEARTBEAT":
                    self._peer_state(msg)
                if msg.name != "HIL_ACTUATOR_CONTROLS":
                    continue
                t_ms = msg.get("time_usec") // 1000
                c = self._actuator_for([msg], t_ms)
                t_sent = sent_at.pop(t_ms, None)
                if c is None or t_sent is None:
                    continue
                control = c
                self.commanded_at = time.monotonic()
                lat = self.commanded_at - t_sent
                self.latencies.append(lat)
                self.slow_steps += lat > SLOW_STEP_S
                node.queue((self._fill_latency, t_ms / 1000.0, dg.wall_time_ns,
                            t_ms // veh.dt_ms, lat))

    def run_realtime(self) -> None:
        veh, node = self.veh, self.node
        period = self.rec.dt_s / self.speed
        sent_at: dict[int, float] = {}
        control = 0.0
        centred = False
        next_tick = self.commanded_at = time.monotonic()
        while not veh.finished:
            node.check_stop()
            sent_at[veh.t_ms] = self.publish()[1]
            next_tick += period
            # Collect commands until the next tick; the newest one is held (ZOH).
            got = self.collect(next_tick, sent_at)
            control = control if got is None else got
            while sent_at and next(iter(sent_at)) < veh.t_ms - 5000:
                del sent_at[next(iter(sent_at))]  # answers older than 5 s sim: not waited for
            now = time.monotonic()
            idle = now - self.commanded_at  # fail safe on this clock, whatever else came
            if idle > self.abort_after_s:
                raise self.stalled(now, self.abort_after_s)
            silent = idle > self.peer_timeout_s
            if silent and not centred:
                heard = node.hb.peer_silent_for(now) <= self.peer_timeout_s
                node.event("controller lost: " + (
                    f"no command accepted for {idle:.1f} s although it is heard; "
                    if heard else "") + "rudder centred (fail safe)", "warning")
                centred = True
            elif not silent and centred:
                node.event("controller back: following its commands again")
                centred = False
            self.advance(0.0 if centred else control)
            self.failsafe_steps += centred
            self.show_progress()
            if self.complete and self.rec.stop_on_complete:
                node.event(f"mission complete at t = {veh.t_ms / 1000.0:.2f} s")
                break

    def finish(self) -> None:
        """Log the final state and tell the controller the run is over."""
        self.node.t_sim_s = self.veh.t_ms / 1000.0
        self.log_state()
        hb = self.node.hb.message()
        hb.system_status = mavlink2.MAV_STATE_POWEROFF
        for _ in range(3):
            self.node.link.send([hb])


def run(run_dir: Path, rec: RunRecord, *, peer: tuple[str, int] | str | None, port: int,
        key: bytes | None, host: str = LOOPBACK,
        mode: str, speed: float, peer_timeout_s: float, resend_s: float,
        progress: bool, log: bool = True, spin_s: float = 0.0,
        wait_controller_s: float = 60.0) -> int:
    """The plant process body; returns its exit code. ``peer`` None: wait up to
    ``wait_controller_s`` (wall s) for the controller's first packet (exit 3 without);
    :data:`PEER_FROM_LAUNCHER`: read it from the launcher's PEER line on stdin."""
    from_launcher = peer == PEER_FROM_LAUNCHER
    node = Node("plant", run_dir, rec, host=host, port=port,
                peer=None if isinstance(peer, str) else peer, key=key,
                system_id=VEHICLE_SYSID,
                component_id=PLANT_COMPID, mav_type=mavlink2.MAV_TYPE_SUBMARINE,
                log_enabled=log, faults=rec.faults.get("to_controller"), spin_s=spin_s,
                peer_ids=frozenset({CONTROLLER_IDS}), peer_types=CONTROLLER_LIFE)
    say(ready_line(node.link.address))
    p = PlantProcess(rec, node, mode=mode, speed=speed, peer_timeout_s=peer_timeout_s,
                     resend_s=resend_s, progress=progress)
    node.event(f"plant start: {rec.name}, {mode}, dt = {rec.dt_s} s")

    def body() -> None:
        if from_launcher:
            p.peer_from_launcher()
        elif peer is None:
            p.wait_for_controller(wait_controller_s)
        if mode == "lockstep":
            p.run_lockstep()
        else:
            p.run_realtime()
        p.finish()

    waited = p.peer_timeout_s if mode == "lockstep" else p.abort_after_s
    code, status = node.run(body, lambda: f"controller lost: no answer for {waited:.1f} s "
                            f"at t = {node.t_sim_s:.2f} s; stopping ({mode})")
    health.write_side(run_dir, "plant", {
        "steps": p.veh.step, "failsafe_steps": p.failsafe_steps, "slow_steps": p.slow_steps,
        "resends": node.resent, **({"hung": p.hung} if p.hung else {}),
        **({"waited": p.waited} if p.waited else {})})
    rate = p.veh.step / max(time.monotonic() - p._t0, 1e-9)
    say(f"done {status} {p.veh.t_ms / 1000.0:.3f} {p.veh.step} {rate:.1f}")
    return code

