"""The controller process: an ``Autopilot`` answering the plant's sensors over MAVLink/UDP.

It takes its mission over the MAVLink mission protocol (from the launcher or a ground
station) before the first step, answers each step's sensors with one
HIL_ACTUATOR_CONTROLS, answers a repeated step with the command already computed (no
double state update), and ignores stale or invalid sensor bundles (counted). When the
plant says it is powering off the controller closes its log and exits 0; when the plant
falls silent for ``peer_timeout_s`` (only its HEARTBEAT and sensor messages count), or
never speaks within ``wait_plant_s``, it stops commanding, logs it and exits 3; when the
plant is heard but no step could be computed for ``peer_timeout_s`` (its values
rejected, no mission) it stops with exit 5 (no progress) instead of waiting for ever.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

from auvlog import exitcodes, health
from auvlog.addresses import LOOPBACK
from auvlog.channels import MODE_VALUES
from auvlog.foxglove import active_waypoint_scene, mission_scene
from auvlog.internals import TOPIC as INTERNALS_TOPIC
from auvlog.internals import InternalsError, InternalsLog
from auvlog.link import Datagram, StepRx, mavlink2
from auvlog.mission import GeoOrigin, MissionServer
from auvlog.mission.commands import statustext
from auvlog.mission.gcslink import GcsAddress
from auvlog.mission.geodesy import DEFAULT_ORIGIN
from auvlog.mission.params import ParamScript
from auvlog.node import Failed, Node, PeerLost
from auvlog.plugins import PluginError, controller_of, launched
from auvlog.progress import say
from auvlog.proto import auvlog_pb2 as pb
from auvlog.record import RunRecord
from auvlog.sidelines import ready_line
from auvlog.sim.control import WAYPOINT_TASK, ControlStep, Task
from auvlog.sim.processes.gcs import GroundStation
from auvlog.sim.processes.inprocess import autopilot_for
from auvlog.sim.processes.messages import (
    ATTITUDE_SPEC,
    CONTROLLER_COMPID,
    PLANT_COMPID,
    POSITION_SPEC,
    VEHICLE_SYSID,
    actuator_message,
    packet_from_messages,
    packet_from_values,
)
from auvlog.sim.waypoints import Waypoint, mission_problem
from auvlog.sim.wire import SENSOR_SETS, SensorPacket, packet_fields, rudder_to_wire
from auvlog.steptiming import StepTiming, slow_warning, timing_line

#: Plausible magnitudes of received fields (rad, m): beyond them a bundle is rejected.
MAX_ABS = {"yaw": math.pi + 1e-3, "yawspeed": 10.0, "x": 1e7, "y": 1e7, "vx": 100.0,
           "vy": 100.0}


#: What proves the plant lives (Link peer_types): its heartbeat and its sensor messages.
PLANT_LIFE = frozenset({"HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED"})
PLANT_IDS = (VEHICLE_SYSID, PLANT_COMPID)
#: How long (wall s) a controller waits for the plant's first packet by default.
WAIT_PLANT_S = 60.0


def _mission_check(wps: list[Waypoint]) -> tuple[int, str] | None:
    """An uploaded mission's waypoints checked like a scenario's (one waypoint is fine:
    it is flown from where the vehicle is)."""
    return mission_problem(wps) if len(wps) > 1 else None


class ControllerProcess:
    def __init__(self, rec: RunRecord, node: Node, peer_timeout_s: float,
                 gcs: GroundStation | None = None, wait_plant_s: float = WAIT_PLANT_S) -> None:
        self.rec, self.node, self.peer_timeout_s = rec, node, peer_timeout_s
        self.wait_plant_s = wait_plant_s
        #: monotonic s of the last step computed (or of the plant first heard)
        self.progress_at = 0.0
        self.gcs = gcs
        self.dt_ms = rec.dt_ms
        self.field_names = packet_fields(SENSOR_SETS[rec.controller.sensors])
        self._limits = tuple((n, MAX_ABS[n]) for n in self.field_names)
        self.needs_mission = controller_of(rec)[0].task_kind == WAYPOINT_TASK
        self.origin = GeoOrigin(*(rec.origin or DEFAULT_ORIGIN))
        self.mission = MissionServer(system_id=VEHICLE_SYSID, component_id=CONTROLLER_COMPID,
                                     stats=node.link.stats, origin=self.origin,
                                     download_global=True, check=_mission_check)
        #: Mission seq of the controller's waypoint 0 (the track start) minus one: the
        #: guidance's target index + seq_offset is the current mission item.
        self.seq_offset = 0
        self.last_packet: SensorPacket | None = None
        self.params = rec.controller.params
        self._script = ParamScript(rec.param_changes, rec.controller.params)
        # Designed now, before READY: a mission then starts at once (the design imports
        # scipy, which takes most of a second).
        self.design = autopilot_for(rec)
        self.ap = None if self.needs_mission else self.design.reset(rec.task)
        self.mission_version = 0
        self.plant_peer: tuple[str, int] | None = None
        self.last_step = -1
        self.last_reply: list = []
        self.last_wp = -1
        #: the guidance's waypoints (start first), for the scene's active waypoint
        self._wps: list[Waypoint] = []
        self.finished = False
        self.heard_plant = False
        self._done_sent = False
        self._msgs = {name: cls() for name, cls in (
            ("in", pb.ControllerInput), ("cmd", pb.RudderCommand), ("gd", pb.Guidance),
            ("est", pb.Estimate))}
        self._stats_every = max(1, round(1.0 / rec.dt_s))
        self._internals = InternalsLog()
        self._mission_reply: Callable[[list], None] | None = None
        self.timing = StepTiming()
        #: this side's longest step beyond the peer timeout, and the plant's step it gave
        #: up waiting for (``auvlog.health``: which side hung)
        self.hung: dict | None = None
        self.waited: dict | None = None
        #: The lean path of the datagram a lockstep step expects: the sensors the plant
        #: sends for this sensor set (messages.sensor_messages), nothing riding along.
        self.lean = node.link.step_rx(
            (ATTITUDE_SPEC, POSITION_SPEC) if "x" in self.field_names else (ATTITUDE_SPEC,),
            PLANT_IDS)

    # ---------------------------------------------------------------- mission
    def home(self) -> Waypoint:
        """Item 0 of the mission (home) in local NED: the start of the first track line
        of a mission received before the run starts."""
        from auvlog.mission import GLOBAL_FRAMES, global_to_local

        h = self.mission.items[0]
        radius = self.mission.waypoints[0].watch_radius_m
        if h.frame in GLOBAL_FRAMES:
            return Waypoint(*global_to_local(h.x, h.y, self.origin), radius)
        return Waypoint(h.x, h.y, radius)

    def _ts_ns(self) -> int:
        return self.node.run_epoch_ns + round(self.node.t_sim_s * 1e9)

    def fly_from(self, seq: int) -> None:
        """Track toward mission item ``seq`` (>= 1) and on: from home before the run
        starts, from where the vehicle is once it runs (a mid-run upload, a new current
        item, back to AUTO), so the run goes on."""
        wps = self.mission.waypoints[seq - 1:]
        p = self.last_packet
        if p is None or math.isnan(p.x):
            start = self.home() if seq == 1 else self.mission.waypoints[seq - 2]
        else:
            start = Waypoint(float(p.x), float(p.y), wps[0].watch_radius_m)
        self.seq_offset = seq - 1
        self.ap = self.design.reset(Task(waypoints=(start, *wps)))
        self.mission.set_current(seq)
        self.last_wp, self._done_sent = -1, False
        m = pb.Mission(t_sim_s=self.node.t_sim_s, wall_time_ns=time.time_ns(),
                       source="MAVLink mission upload")
        for w in (start, *wps):
            m.waypoints.add(x_m=w.x_m, y_m=w.y_m, watch_radius_m=w.watch_radius_m)
        self.node.write("/controller/mission", m)
        self._wps = [start, *wps]
        self.node.write("/controller/scene", mission_scene(
            self._ts_ns(), [(w.x_m, w.y_m, w.watch_radius_m) for w in self._wps]),
            self.node.t_sim_s)
        self.node.event(f"mission: tracking item {seq} of {len(self.mission.items) - 1} from "
                        f"({start.x_m:.1f}, {start.y_m:.1f}) m")

    def resume(self) -> None:
        """Back to the task: the mission from its current item, or the scenario's."""
        if self.needs_mission:
            if self.mission.waypoints:
                self.fly_from(max(self.mission.current_seq, 1))
        else:
            self.ap = self.design.reset(self.rec.task)

    def set_params(self, params) -> None:
        """New controller parameters from the next step (``Controller.set_params``)."""
        self.design.set_params(params)
        self.params = params

    def scripted_changes(self, t_s: float) -> None:
        """A scenario's ``[[param_change]]`` due by ``t_s``: applied before that step."""
        for c, params in self._script.due(t_s):
            self.set_params(params)
            if self.gcs is not None and self.gcs.params is not None:
                self.gcs.params.params = params
            self.node.event(f"parameter {c.name} -> {c.value:g} at step {self.last_step + 1} "
                            "(scenario script)")

    # ---------------------------------------------------------------- logging
    def log_step(self, p: SensorPacket, c: ControlStep) -> None:
        """The step's input, command, estimate and guidance as rows of plain values, with
        the datagrams so far (encoded when the log's chunk closes: auvlog.mcaplog.rows)."""
        node = self.node
        wall, t, step = time.time_ns(), p.t_s, p.step
        cmd, g = c.command, c.command.guidance
        rows: list = [
            (self._fill_input, t, wall, step, p.yaw, p.yawspeed, p.sway_mps, p.x, p.y),
            (self._fill_command, t, wall, step, cmd.nominal_rad, cmd.switching_rad,
             cmd.rudder_rad, c.applied_rad, cmd.sigma, cmd.psi_ref_rad,
             cmd.psi_ref_rate_radps)]
        if cmd.estimate is not None:
            rows.append((self._fill_estimate, t, wall, *cmd.estimate, cmd.psi_err_rad))
        if g is not None:
            # a mode name of the controller's own is logged as MODE_UNSPECIFIED (0), as the
            # in-process frame maps it: the channel's enum has no room for it
            rows.append((self._fill_guidance, t, wall, g.wp_index, MODE_VALUES.get(g.mode, 0),
                         g.xte_m, g.along_track_m, g.wp_dist_m, cmd.psi_ref_rad,
                         g.psi_track_rad, cmd.sigma))
        node.flush_datagrams(rows)  # with the datagrams so far (the reply is out)
        if cmd.internals:
            self.log_internals(t, wall, step, cmd.internals)
        for e in cmd.events:
            node.event(e)
        if step % self._stats_every == 0:
            node.log_stats()

    # One message object per channel, reused: each row is serialised before the next.
    def _fill_input(self, row: tuple) -> tuple:
        m = self._msgs["in"]
        _, m.t_sim_s, m.wall_time_ns, m.step, m.psi_rad, m.r_radps, m.v_mps, m.x_m, m.y_m = row
        return (("/controller/input", m, None),)

    def _fill_command(self, row: tuple) -> tuple:
        m = self._msgs["cmd"]
        (_, m.t_sim_s, m.wall_time_ns, m.step, m.nominal_rad, m.switching_rad, m.total_rad,
         m.applied_rad, m.sigma, m.psi_ref_rad, m.psi_ref_rate_radps) = row
        return (("/controller/command", m, None),)

    def _fill_estimate(self, row: tuple) -> tuple:
        m = self._msgs["est"]
        _, m.t_sim_s, m.wall_time_ns, m.v_hat_mps, m.r_hat_radps, m.psi_hat_rad, m.psi_err_rad = row
        return (("/controller/estimate", m, None),)

    def _fill_internals(self, row: tuple) -> tuple:
        _, t, wall, step, floats = row
        return ((INTERNALS_TOPIC, self._internals.fill(t, wall, step, floats), None),)

    def _fill_guidance(self, row: tuple) -> tuple:
        m = self._msgs["gd"]
        (_, m.t_sim_s, m.wall_time_ns, m.wp_index, m.mode, m.xte_m, m.along_track_m,
         m.wp_dist_m, m.psi_cmd_rad, m.psi_track_rad, m.sigma) = row
        return (("/controller/guidance", m, None),)

    def log_internals(self, t: float, wall: int, step: int, values: dict[str, float]) -> None:
        try:
            floats, dropped = self._internals.values(step, values)
        except InternalsError as exc:
            self.fail_safe(exc)  # the plant is told at once, not left to its timeout
        self.node.queue((self._fill_internals, t, wall, step, floats))
        if dropped:
            self.node.event(f"internal values {', '.join(dropped)} first reported at t = "
                            f"{t:.2f} s are not logged (the schema is fixed by the first "
                            "step)", "warning")

    # ---------------------------------------------------------------- steps
    def fail_safe(self, exc: Exception) -> NoReturn:
        """The controller raised: stop commanding, tell the plant (HEARTBEAT with
        MAV_STATE_EMERGENCY: it stops the run, or centres the rudder in real time), and
        end this process with its own exit code."""
        hb = self.node.hb.message()
        hb.system_status = mavlink2.MAV_STATE_EMERGENCY
        if self.plant_peer is not None:
            for _ in range(3):
                self.node.link.send([hb], peer=self.plant_peer)
        raise Failed(f"controller {self.rec.controller.type} raised {type(exc).__name__}: "
                     f"{exc} at t = {self.node.t_sim_s:.2f} s; stopped commanding "
                     "(fail safe)", exitcodes.CONTROLLER_FAILED) from exc

    def valid(self, p: SensorPacket) -> bool:
        """Every subscribed field finite and plausible (NaN fails the <= test too)."""
        return all(abs(getattr(p, name)) <= limit for name, limit in self._limits)

    def on_sensors(self, p: SensorPacket) -> None:
        node = self.node
        if not self.valid(p):
            node.rejected_values += 1
            return
        if p.step == self.last_step and self.last_reply:
            node.link.send(self.last_reply, peer=self.plant_peer)  # repeat: same command
            node.resent += 1
            return
        if p.step < self.last_step or self.ap is None:
            return  # stale (reordered or replayed bundle), or no mission yet
        node.t_sim_s = p.t_s
        self.last_packet = p
        if self._script.pending:
            self.scripted_changes(p.t_s)
        t0 = time.perf_counter()
        try:
            c = self.ap.step(p) if self.gcs is None or self.gcs.flying else self.ap.centred(p)
        except Exception as exc:
            self.fail_safe(exc)
        took = time.perf_counter() - t0
        self.timing.add(took)
        if took > self.peer_timeout_s:
            self.hung = health.longer_hang(self.hung, p.step, p.t_s, took, self.peer_timeout_s)
            node.event(f"step {p.step} at t = {p.t_s:.2f} s took {took:.2f} s, longer than "
                       f"the peer timeout {self.peer_timeout_s:.1f} s: the plant stops "
                       "waiting for it", "warning")
        cmd = c.command
        wp_index = cmd.guidance.wp_index if cmd.guidance is not None else -1
        # a mission ends the run only when no ground station may give it another
        done = cmd.done and self.gcs is None
        reply = [actuator_message(p.t_ms, rudder_to_wire(cmd.rudder_rad, self.rec.rudder_norm_rad),
                                  done)]
        if wp_index != self.last_wp and wp_index >= 1:
            mission_msgs = []
            if self.last_wp >= 1:
                # the guidance's target i is mission item i + seq_offset (home is item 0)
                mission_msgs.append(mavlink2.MAVLink_mission_item_reached_message(
                    self.last_wp + self.seq_offset))
            mission_msgs.append(self.mission.set_current(wp_index + self.seq_offset))
            self.last_wp = wp_index
            reply += mission_msgs
            if self._wps:
                w = self._wps[min(wp_index, len(self._wps) - 1)]
                self.node.write("/controller/scene", active_waypoint_scene(
                    self._ts_ns(), w.x_m, w.y_m, w.watch_radius_m), p.t_s)
            if self.gcs is not None:
                self.gcs.send(mission_msgs[:-1] + self.gcs.mission_current())
        if cmd.done and self.gcs is not None and self.last_wp >= 1 and not self._done_sent:
            self._done_sent = True
            self.gcs.send([mavlink2.MAVLink_mission_item_reached_message(
                self.last_wp + self.seq_offset), *statustext("mission complete: holding the "
                                                             "last leg's heading")])
        self.last_step, self.last_reply = p.step, reply
        self.progress_at = now = time.monotonic()
        node.link.send(reply + node.hb.poll(now), peer=self.plant_peer)
        # The plant integrates while this side logs.
        self.log_step(p, c)
        if self.gcs is not None:
            self.gcs.on_step(p, c)

    def on_mission_message(self, msg, reply) -> None:
        """Mission protocol from the launcher or a ground station (``reply`` sends back)."""
        replies = self.mission.handle(msg, time.monotonic())
        # the protocol's retries and its timeout's MISSION_ACK go where the transfer came
        # from (a ground station's upload: the ground station, not the plant's link)
        self._mission_reply = reply
        if replies:
            reply(replies)
        if (self.needs_mission and self.mission.version != self.mission_version
                and self.mission.waypoints
                and self.mission.last_result == mavlink2.MAV_MISSION_ACCEPTED):
            self.mission_version = self.mission.version
            if self.mission.items:
                self.fly_from(1)
        elif self.mission.last_result not in (None, mavlink2.MAV_MISSION_ACCEPTED) \
                and self.mission.last_error:
            err, self.mission.last_error = self.mission.last_error, None
            self.node.event(f"mission upload refused: {err}", "warning")
            if self.gcs is not None:
                self.gcs.status(f"mission refused: {err}", mavlink2.MAV_SEVERITY_WARNING)

    def handle(self, dg) -> None:
        node = self.node
        sensors = []
        for msg in dg.packets:
            t = msg.name
            if t.startswith("MISSION_"):
                self.on_mission_message(msg.message(),
                                        lambda r: node.link.send(r, peer=dg.peer))
            elif (msg.sysid, msg.compid) == PLANT_IDS:
                self.heard_from_plant(dg.peer)
                if t == "HEARTBEAT" and msg.get("system_status") == mavlink2.MAV_STATE_POWEROFF:
                    self.finished = True
                sensors.append(msg)
        if sensors:
            p = packet_from_messages(sensors, self.dt_ms)
            if p is not None:
                self.on_sensors(p)

    def heard_from_plant(self, peer: tuple[str, int]) -> None:
        """An accepted packet from the plant's ids: answer to where it came from."""
        self.plant_peer = peer
        if not self.heard_plant:
            self.heard_plant, self.progress_at = True, time.monotonic()

    def take(self, dg: Datagram | StepRx) -> None:
        """What ``link.recv(timeout, self.lean)`` returned: the step's sensors as the lean
        path took them, or a datagram of the general path."""
        if dg is self.lean:
            self.heard_from_plant(dg.peer)
            v = dg.values
            self.on_sensors(packet_from_values(v[0], v[1] if len(v) > 1 else None,
                                               self.dt_ms))
        elif dg.packets:
            self.handle(dg)

    def check_peer(self, now: float, started: float) -> None:
        """Stop if the plant never spoke, fell silent or makes no progress (module doc)."""
        node = self.node
        if not self.heard_plant:
            if now - started > self.wait_plant_s:
                raise PeerLost(f"no plant connected within {self.wait_plant_s:g} s; "
                               "stopped")
        elif (silent := node.hb.peer_silent_for(now)) > self.peer_timeout_s:
            if self.hung is None:  # the plant fell silent in its step, not after this one's
                self.waited = {"step": self.last_step, "t_sim_s": node.t_sim_s,
                               "waited_s": silent}
            raise PeerLost()
        elif now - self.progress_at > self.peer_timeout_s:
            why = "no mission yet" if self.ap is None else (
                f"{node.rejected_values} sensor bundles rejected as out of range")
            raise Failed(f"no progress: the plant is heard but no step was computed for "
                         f"{self.peer_timeout_s:.1f} s after t = {node.t_sim_s:.2f} s "
                         f"({why}); stopped commanding", exitcodes.NO_PROGRESS)

    def run(self) -> None:
        try:
            self._loop()
        finally:  # the log is still open: a slow step is an event too
            summary = self.timing.summary(self.rec.dt_s)
            if (text := slow_warning(summary, self.rec.controller.type)) is not None:
                self.node.event(text.removeprefix("warning: "), "warning")
            say(timing_line(summary))

    def _loop(self) -> None:
        node, link = self.node, self.node.link
        started = time.monotonic()
        while not self.finished:
            node.check_stop()
            dg = link.recv(0.1, self.lean)
            if dg is None:
                node.flush_datagrams()  # idle: log what came in (garbage, retries)
            else:
                self.take(dg)
            now = time.monotonic()
            if self.gcs is not None:
                self.gcs.idle(now)
            out = self.mission.poll(now)
            if out:
                (self._mission_reply or link.send)(out)
            self.check_peer(now, started)
            if self.plant_peer and node.hb.due(now):
                link.send(node.hb.poll(now), peer=self.plant_peer)


def run(run_dir: Path, rec: RunRecord, *, port: int, key: bytes | None, peer_timeout_s: float,
        host: str = LOOPBACK,
        log: bool = True, gcs: GcsAddress | None = None, gcs_key: bytes | None = None,
        spin_s: float = 0.0, wait_plant_s: float = WAIT_PLANT_S) -> int:
    """The controller process body; returns its exit code."""
    try:
        rec = launched(rec)  # the launch: this imports the plugin the record names
    except PluginError as exc:
        print(f"auvlog controller: {exc}", file=sys.stderr)
        return exitcodes.USAGE
    node = Node("controller", run_dir, rec, host=host, port=port, peer=None, key=key,
                system_id=VEHICLE_SYSID,
                component_id=CONTROLLER_COMPID, mav_type=mavlink2.MAV_TYPE_SUBMARINE,
                log_enabled=log, faults=rec.faults.get("to_plant"), spin_s=spin_s,
                peer_ids=frozenset({PLANT_IDS}), peer_types=PLANT_LIFE)
    ground = GroundStation(gcs, GeoOrigin(*(rec.origin or DEFAULT_ORIGIN)),
                           system_id=VEHICLE_SYSID, component_id=CONTROLLER_COMPID,
                           key=gcs_key) if gcs else None
    # READY only once designed: the plant starts on READY, and its peer timeout must not
    # run while this side imports and designs (seconds on a loaded machine)
    c = ControllerProcess(rec, node, peer_timeout_s, ground, wait_plant_s)
    if ground is not None:
        ground.attach(c)
    say(ready_line(node.link.address))
    node.event(f"controller start: {rec.name}, {rec.controller.type}")
    try:
        body = c.run if ground is None else lambda: _with_stats(c, ground)
        code, _ = node.run(body, lambda: _lost(c))
    finally:
        if ground is not None:
            ground.gl.close()
        health.write_side(run_dir, "controller", {
            "steps": c.last_step + 1, "valid_commands": c.design.valid,
            "invalid_commands": c.design.invalid, "resends": node.resent,
            **({"hung": c.hung} if c.hung else {}),
            **({"waited": c.waited} if c.waited else {})})
    return code


def _lost(c: ControllerProcess) -> str:
    """Why the plant is gone: it fell silent, or it stopped waiting for this side's step."""
    if c.hung is not None:
        h = c.hung
        return (f"plant lost: it stopped waiting while this side's step {h['step']} at t = "
                f"{h['t_sim_s']:.2f} s took {h['step_s']:.2f} s (more than the peer timeout "
                f"{c.peer_timeout_s:.1f} s); stopped commanding")
    return (f"plant lost: nothing for {c.peer_timeout_s:.1f} s after t = {c.node.t_sim_s:.2f}"
            " s; stopped commanding")


def _with_stats(c: ControllerProcess, ground: GroundStation) -> None:
    try:
        c.run()
    finally:  # the last counts, while the log is still open
        ground.log_stats()
