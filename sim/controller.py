"""The controller process: an ``Autopilot`` answering the plant's sensors over MAVLink/UDP.

It takes its mission over the MAVLink mission protocol (from the launcher or a ground
station) before the first step, answers each step's sensors with one
HIL_ACTUATOR_CONTROLS, answers a repeated step with the command already computed (no
double state update), and ignores stale or invalid sensor bundles (counted). When the
plant says it is powering off the controller closes its log and exits 0; when the plant
falls silent for ``peer_timeout_s`` it stops commanding, logs it and exits 3.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import NoReturn

from auvlog import exitcodes
from auvlog.addresses import LOOPBACK
from auvlog.channels import MODE_VALUES
from auvlog.foxglove import active_waypoint_scene, mission_scene
from auvlog.internals import TOPIC as INTERNALS_TOPIC
from auvlog.internals import InternalsError, InternalsLog
from auvlog.link import mavlink2
from auvlog.mission import MissionServer
from auvlog.mission.geodesy import DEFAULT_ORIGIN
from auvlog.node import Failed, Node, PeerLost
from auvlog.plugins import resolve_controller
from auvlog.proto import auvlog_pb2 as pb
from auvlog.record import RunRecord
from sim.closedloop import autopilot_for
from sim.control import WAYPOINT_TASK, ControlStep, Task
from sim.messages import (
    CONTROLLER_COMPID,
    PLANT_COMPID,
    VEHICLE_SYSID,
    actuator_message,
    packet_from_messages,
)
from sim.waypoints import Waypoint
from sim.wire import SENSOR_SETS, SensorPacket, packet_fields, rudder_to_wire

#: Plausible magnitudes of received fields (rad, m): beyond them a bundle is rejected.
MAX_ABS = {"yaw": math.pi + 1e-3, "yawspeed": 10.0, "x": 1e7, "y": 1e7, "vx": 100.0,
           "vy": 100.0}


class GroundStation:
    """The controller as the vehicle towards a ground station (MAVProxy, QGroundControl).

    Sends HEARTBEAT (submarine) at 1 Hz and ATTITUDE, GLOBAL_POSITION_INT and
    NAV_CONTROLLER_OUTPUT at ``rate_hz`` of wall time, MISSION_CURRENT and
    MISSION_ITEM_REACHED as they happen; takes mission uploads (unsigned: ground stations
    do not sign by default, so bind it to loopback).
    """

    def __init__(self, address: tuple[str, int], origin: tuple[float, float],
                 rate_hz: float = 10.0) -> None:
        from auvlog.link import Heartbeat, Link
        from auvlog.mission import GeoOrigin

        self.link = Link(peer=address, system_id=VEHICLE_SYSID, component_id=CONTROLLER_COMPID)
        self.hb = Heartbeat(self.link, mav_type=mavlink2.MAV_TYPE_SUBMARINE,
                            autopilot=mavlink2.MAV_AUTOPILOT_GENERIC,
                            base_mode=mavlink2.MAV_MODE_FLAG_AUTO_ENABLED
                            | mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)
        self.origin = GeoOrigin(*origin)
        self.period = 1.0 / rate_hz
        self._next = 0.0

    def telemetry(self, p: SensorPacket, c: ControlStep, now: float) -> None:
        """Send the periodic messages if due (wall clock ``now``, monotonic s)."""
        out = self.hb.poll(now)
        cmd, g = c.command, c.command.guidance
        if now >= self._next:
            self._next = now + self.period
            out.append(mavlink2.MAVLink_attitude_message(p.t_ms, 0.0, 0.0, p.yaw, 0.0, 0.0,
                                                         p.yawspeed))
            if not math.isnan(p.x):
                from auvlog.mission import local_to_global

                lat, lon = local_to_global(p.x, p.y, self.origin)
                hdg = round(math.degrees(p.yaw) % 360.0 * 100) % 36000
                out.append(mavlink2.MAVLink_global_position_int_message(
                    p.t_ms, round(lat * 1e7), round(lon * 1e7), 0, 0, 0, 0, 0, hdg))
            if g is not None and not math.isnan(g.wp_dist_m):
                bearing = round(math.degrees(cmd.psi_ref_rad))
                out.append(mavlink2.MAVLink_nav_controller_output_message(
                    0.0, 0.0, bearing, bearing, min(round(g.wp_dist_m), 65535), 0.0, 0.0,
                    g.xte_m))
        if out:
            self.send(out)

    def send(self, msgs: list) -> None:
        self.link.send(msgs)


class ControllerProcess:
    def __init__(self, rec: RunRecord, node: Node, peer_timeout_s: float,
                 gcs: GroundStation | None = None) -> None:
        self.rec, self.node, self.peer_timeout_s = rec, node, peer_timeout_s
        self.gcs = gcs
        self.dt_ms = rec.dt_ms
        self.field_names = packet_fields(SENSOR_SETS[rec.controller.sensors])
        self.needs_mission = resolve_controller(rec.controller.type).task_kind == WAYPOINT_TASK
        self.mission = MissionServer(system_id=VEHICLE_SYSID, component_id=CONTROLLER_COMPID,
                                     stats=node.link.stats)
        # Designed now, before READY: a mission then starts at once (the design imports
        # scipy, which takes most of a second).
        self.design = autopilot_for(rec)
        self.ap = None if self.needs_mission else self.design.reset(rec.task)
        self.mission_version = 0
        self.plant_peer: tuple[str, int] | None = None
        self.last_step = -1
        self.last_reply: list = []
        self.last_wp = -1
        self.finished = False
        self.heard_plant = False
        self._done_sent = False
        self._msgs = {name: cls() for name, cls in (
            ("in", pb.ControllerInput), ("cmd", pb.RudderCommand), ("gd", pb.Guidance),
            ("est", pb.Estimate))}
        self._stats_every = max(1, round(1.0 / rec.dt_s))
        self._internals = InternalsLog()

    # ---------------------------------------------------------------- mission
    def home(self) -> Waypoint:
        """Item 0 of the mission (home) in local NED: the start of the first track line."""
        from auvlog.mission import GLOBAL_FRAMES, global_to_local

        h = self.mission.items[0]
        radius = self.mission.waypoints[0].watch_radius_m
        if h.frame in GLOBAL_FRAMES:
            origin = self.mission.mission_origin
            x, y = global_to_local(h.x, h.y, origin) if origin else (0.0, 0.0)
            return Waypoint(x, y, radius)
        return Waypoint(h.x, h.y, radius)

    def _ts_ns(self) -> int:
        return self.node.run_epoch_ns + round(self.node.t_sim_s * 1e9)

    def start_mission(self) -> None:
        wps = [self.home(), *self.mission.waypoints]
        self.ap = self.design.reset(Task(waypoints=tuple(wps)))
        m = pb.Mission(t_sim_s=self.node.t_sim_s, wall_time_ns=time.time_ns(),
                       source="MAVLink mission upload")
        for w in wps:
            m.waypoints.add(x_m=w.x_m, y_m=w.y_m, watch_radius_m=w.watch_radius_m)
        self.node.write("/controller/mission", m)
        self._wps = wps
        self.node.write("/controller/scene", mission_scene(
            self._ts_ns(), [(w.x_m, w.y_m, w.watch_radius_m) for w in wps]), self.node.t_sim_s)
        self.node.event(f"mission received: {len(wps)} waypoints")

    # ---------------------------------------------------------------- logging
    def log_step(self, p: SensorPacket, c: ControlStep) -> None:
        node, M = self.node, self._msgs
        wall = time.time_ns()
        t = p.t_s
        mi = M["in"]
        mi.t_sim_s, mi.wall_time_ns, mi.step = t, wall, p.step
        mi.psi_rad, mi.r_radps, mi.v_mps, mi.x_m, mi.y_m = p.yaw, p.yawspeed, p.sway_mps, p.x, p.y
        node.write("/controller/input", mi)
        cmd, g = c.command, c.command.guidance
        mc = M["cmd"]
        mc.t_sim_s, mc.wall_time_ns, mc.step = t, wall, p.step
        mc.nominal_rad, mc.switching_rad = cmd.nominal_rad, cmd.switching_rad
        mc.total_rad, mc.applied_rad, mc.sigma = cmd.rudder_rad, c.applied_rad, cmd.sigma
        mc.psi_ref_rad, mc.psi_ref_rate_radps = cmd.psi_ref_rad, cmd.psi_ref_rate_radps
        node.write("/controller/command", mc)
        if cmd.estimate is not None:
            me = M["est"]
            me.t_sim_s, me.wall_time_ns = t, wall
            me.v_hat_mps, me.r_hat_radps, me.psi_hat_rad = cmd.estimate
            me.psi_err_rad = cmd.psi_err_rad
            node.write("/controller/estimate", me)
        if g is not None:
            mg = M["gd"]
            mg.t_sim_s, mg.wall_time_ns = t, wall
            mg.wp_index, mg.mode = g.wp_index, MODE_VALUES[g.mode]
            mg.xte_m, mg.along_track_m, mg.wp_dist_m = g.xte_m, g.along_track_m, g.wp_dist_m
            mg.psi_cmd_rad, mg.psi_track_rad, mg.sigma = cmd.psi_ref_rad, g.psi_track_rad, cmd.sigma
            node.write("/controller/guidance", mg)
        if cmd.internals:
            self.log_internals(t, wall, p.step, cmd.internals)
        for e in cmd.events:
            node.event(e)
        if p.step % self._stats_every == 0:
            node.log_stats()

    def log_internals(self, t: float, wall: int, step: int, values: dict[str, float]) -> None:
        try:
            msg, dropped = self._internals.message(t, wall, step, values)
        except InternalsError as exc:
            raise Failed(f"controller {self.rec.controller.type}: {exc}",
                         exitcodes.CONTROLLER_FAILED) from None
        self.node.write(INTERNALS_TOPIC, msg)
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
        return all(abs(getattr(p, n)) <= MAX_ABS[n] for n in self.field_names)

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
        try:
            c = self.ap.step(p)
        except Exception as exc:
            self.fail_safe(exc)
        cmd = c.command
        wp_index = cmd.guidance.wp_index if cmd.guidance is not None else -1
        reply = [actuator_message(p.t_ms, rudder_to_wire(cmd.rudder_rad, self.rec.rudder_norm_rad),
                                  cmd.done)]
        if wp_index != self.last_wp and wp_index >= 0:
            mission_msgs = []
            if self.last_wp >= 0:
                # seq counts the home item at 0, so waypoint i is item i + 1
                mission_msgs.append(mavlink2.MAVLink_mission_item_reached_message(self.last_wp + 1))
            mission_msgs.append(self.mission.set_current(wp_index + 1))
            self.last_wp = wp_index
            reply += mission_msgs
            w = self._wps[min(wp_index, len(self._wps) - 1)]
            self.node.write("/controller/scene", active_waypoint_scene(
                self._ts_ns(), w.x_m, w.y_m, w.watch_radius_m), p.t_s)
            if self.gcs is not None:
                self.gcs.send(mission_msgs)
        if cmd.done and self.gcs is not None and self.last_wp >= 0 and not self._done_sent:
            self._done_sent = True
            self.gcs.send([mavlink2.MAVLink_mission_item_reached_message(self.last_wp + 1)])
        self.last_step, self.last_reply = p.step, reply
        now = time.monotonic()
        node.link.send(reply + node.hb.poll(now), peer=self.plant_peer)
        # The plant integrates while this side logs.
        self.log_step(p, c)
        node.flush_datagrams()
        if self.gcs is not None:
            self.gcs.telemetry(p, c, now)

    def on_mission_message(self, msg, reply) -> None:
        """Mission protocol from the launcher or a ground station (``reply`` sends back)."""
        replies = self.mission.handle(msg, time.monotonic())
        if replies:
            reply(replies)
        if (self.needs_mission and self.mission.version != self.mission_version
                and self.mission.waypoints
                and self.mission.last_result == mavlink2.MAV_MISSION_ACCEPTED):
            self.mission_version = self.mission.version
            if self.mission.items:
                self.start_mission()
                self.last_wp = -1

    def handle_gcs(self) -> None:
        dg = self.gcs.link.recv(0) if self.gcs is not None else None
        while dg is not None:
            for msg in dg.messages:
                if msg.get_type().startswith("MISSION_"):
                    self.on_mission_message(msg, self.gcs.send)
            dg = self.gcs.link.recv(0)

    def handle(self, dg) -> None:
        node = self.node
        sensors = []
        for msg in dg.messages:
            t = msg.get_type()
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            if t.startswith("MISSION_"):
                self.on_mission_message(msg, lambda r: node.link.send(r, peer=dg.peer))
            elif src == (VEHICLE_SYSID, PLANT_COMPID):
                self.plant_peer = dg.peer
                self.heard_plant = True
                if t == "HEARTBEAT" and msg.system_status == mavlink2.MAV_STATE_POWEROFF:
                    self.finished = True
                sensors.append(msg)
        if sensors:
            p = packet_from_messages(sensors, self.dt_ms)
            if p is not None:
                self.on_sensors(p)

    def run(self) -> None:
        node, link = self.node, self.node.link
        while not self.finished:
            node.check_stop()
            dg = link.recv(0.1)
            if dg is None:
                node.flush_datagrams()  # idle: log what came in (garbage, retries)
            elif dg.messages:
                self.handle(dg)
            if self.gcs is not None:
                self.handle_gcs()
            now = time.monotonic()
            out = self.mission.poll(now)
            if out:
                link.send(out)
            if self.heard_plant and node.hb.peer_silent_for(now) > self.peer_timeout_s:
                raise PeerLost()
            if self.plant_peer and node.hb.due(now):
                link.send(node.hb.poll(now), peer=self.plant_peer)


def run(run_dir: Path, rec: RunRecord, *, port: int, key: bytes | None, peer_timeout_s: float,
        host: str = LOOPBACK,
        log: bool = True, gcs: tuple[str, int] | None = None, spin_s: float = 0.0) -> int:
    """The controller process body; returns its exit code."""
    node = Node("controller", run_dir, rec, host=host, port=port, peer=None, key=key,
                system_id=VEHICLE_SYSID,
                component_id=CONTROLLER_COMPID, mav_type=mavlink2.MAV_TYPE_SUBMARINE,
                log_enabled=log, faults=rec.faults.get("to_plant"), spin_s=spin_s)
    ground = GroundStation(gcs, rec.origin or DEFAULT_ORIGIN) if gcs else None
    # READY only once designed: the plant starts on READY, and its peer timeout must not
    # run while this side imports scipy (seconds on a loaded machine)
    c = ControllerProcess(rec, node, peer_timeout_s, ground)
    print(f"READY {node.link.address[0]}:{node.link.address[1]}", flush=True)
    node.event(f"controller start: {rec.name}, {rec.controller.type}")
    try:
        code, _ = node.run(c.run, lambda: f"plant lost: nothing for {peer_timeout_s:.1f} s "
                           f"after t = {node.t_sim_s:.2f} s; stopped commanding")
    finally:
        if ground is not None:
            ground.link.close()
    return code
