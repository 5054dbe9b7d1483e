"""The MAVLink messages of one SIL step: sensors out of the plant, the rudder back.

The values are those of ``auvlog.sim.wire`` (float32 fields, rudder normalised by the rudder
limit); the message table with units and rates is in docs/mavlink.md. They are built as
:class:`auvlog.codec.Outgoing` values and read from :class:`auvlog.codec.Packet` s: a
lockstep step makes no pymavlink message object on either side.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as _common

from auvlog.codec import Outgoing, Packet, spec_of
from auvlog.sim.wire import SensorPacket

# Ids (docs/mavlink.md): the controller is the vehicle's autopilot, the plant a simulator
# component of the same vehicle, the launcher a ground station.
VEHICLE_SYSID = 1
CONTROLLER_COMPID = 1  # MAV_COMP_ID_AUTOPILOT1
PLANT_COMPID = 25  # MAV_COMP_ID_USER1: the simulated vehicle hardware
GCS_SYSID, GCS_COMPID = 255, 190  # MAV_COMP_ID_MISSIONPLANNER

#: HIL_ACTUATOR_CONTROLS.flags bit: the controller's mission is complete.
FLAG_MISSION_COMPLETE = 1


def _wire(cls: type, order: tuple[str, ...]):
    """cls's Spec, once its wire order is checked to be ``order`` (the values below are
    written in it)."""
    if tuple(cls.ordered_fieldnames) != order:
        raise ImportError(f"{cls.msgname}: wire order {cls.ordered_fieldnames} changed")
    return spec_of(cls)


_ATTITUDE = _wire(_common.MAVLink_attitude_message, (
    "time_boot_ms", "roll", "pitch", "yaw", "rollspeed", "pitchspeed", "yawspeed"))
_POSITION = _wire(_common.MAVLink_local_position_ned_message, (
    "time_boot_ms", "x", "y", "z", "vx", "vy", "vz"))
_ACTUATOR = _wire(_common.MAVLink_hil_actuator_controls_message, (
    "time_usec", "flags", "controls", "mode"))
_ZEROS_15 = (0.0,) * 15
#: The Specs of a step's messages: what a lockstep side's lean receive path expects
#: (auvlog.link.Link.step_rx), in the order they are sent.
ATTITUDE_SPEC, POSITION_SPEC, ACTUATOR_SPEC = _ATTITUDE, _POSITION, _ACTUATOR
#: Largest |controls[0]| a plant takes (normalised rudder; beyond it: not a command).
MAX_ABS_CONTROL = 1e3


def plausible_control(c: float) -> bool:
    """A received controls[0] is finite and at most MAX_ABS_CONTROL in magnitude."""
    return math.isfinite(c) and abs(c) <= MAX_ABS_CONTROL


def sensor_messages(p: SensorPacket) -> list[Outgoing]:
    """ATTITUDE (+ LOCAL_POSITION_NED when position is in the set) for one step."""
    out = [Outgoing(_ATTITUDE, (p.t_ms, 0.0, 0.0, p.yaw, 0.0, 0.0, p.yawspeed))]
    if not math.isnan(p.x):
        out.append(Outgoing(_POSITION, (p.t_ms, p.x, p.y, 0.0, p.vx, p.vy, 0.0)))
    return out


def packet_from_messages(msgs: list[Packet], dt_ms: int) -> SensorPacket | None:
    """The SensorPacket of one received bundle (None if it holds no ATTITUDE)."""
    att = pos = None
    for msg in msgs:
        t = msg.name
        if t == "ATTITUDE":
            att = msg
        elif t == "LOCAL_POSITION_NED":
            pos = msg
    if att is None:
        return None
    return packet_from_values(_wire_values(att, _ATTITUDE),
                              None if pos is None else _wire_values(pos, _POSITION), dt_ms)


def _wire_values(msg: Packet, spec) -> tuple:
    """A packet's wire tuple (one pymavlink decoded, a MAVLink 1 packet: from its fields)."""
    if msg.values is not None:
        return msg.values
    return tuple(msg.get(n) for n in spec.cls.ordered_fieldnames)


def packet_from_values(att: tuple, pos: tuple | None, dt_ms: int) -> SensorPacket:
    """The SensorPacket of an ATTITUDE's and (or None) a LOCAL_POSITION_NED's wire tuples
    (the lean receive path hands them over as they are); the position only if stamped
    with the attitude's time."""
    t_ms = int(att[0])
    if pos is not None and int(pos[0]) == t_ms:
        return SensorPacket(step=t_ms // dt_ms, t_ms=t_ms, yaw=att[3], yawspeed=att[6],
                            x=pos[1], y=pos[2], vx=pos[4], vy=pos[5])
    return SensorPacket(step=t_ms // dt_ms, t_ms=t_ms, yaw=att[3], yawspeed=att[6])


def actuator_message(t_ms: int, control: float, complete: bool) -> Outgoing:
    """HIL_ACTUATOR_CONTROLS answering the sensors stamped ``t_ms`` (time_usec = t_ms 1e3)."""
    return Outgoing(_ACTUATOR, (t_ms * 1000, FLAG_MISSION_COMPLETE if complete else 0,
                                control, *_ZEROS_15, _common.MAV_MODE_AUTO_ARMED))


