"""The MAVLink messages of one SIL step: sensors out of the plant, the rudder back.

The values are those of ``auvlog.sim.wire`` (float32 fields, rudder normalised by the rudder
limit); the message table with units and rates is in docs/mavlink.md.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as _common

from auvlog.sim.wire import SensorPacket

# Ids (docs/mavlink.md): the controller is the vehicle's autopilot, the plant a simulator
# component of the same vehicle, the launcher a ground station.
VEHICLE_SYSID = 1
CONTROLLER_COMPID = 1  # MAV_COMP_ID_AUTOPILOT1
PLANT_COMPID = 25  # MAV_COMP_ID_USER1: the simulated vehicle hardware
GCS_SYSID, GCS_COMPID = 255, 190  # MAV_COMP_ID_MISSIONPLANNER

#: HIL_ACTUATOR_CONTROLS.flags bit: the controller's mission is complete.
FLAG_MISSION_COMPLETE = 1


def sensor_messages(p: SensorPacket) -> list:
    """ATTITUDE (+ LOCAL_POSITION_NED when position is in the set) for one step."""
    m = _common
    out = [m.MAVLink_attitude_message(p.t_ms, 0.0, 0.0, p.yaw, 0.0, 0.0, p.yawspeed)]
    if not math.isnan(p.x):
        out.append(m.MAVLink_local_position_ned_message(p.t_ms, p.x, p.y, 0.0, p.vx, p.vy, 0.0))
    return out


def packet_from_messages(msgs: list, dt_ms: int) -> SensorPacket | None:
    """The SensorPacket of one received bundle (None if it holds no ATTITUDE)."""
    att = pos = None
    for msg in msgs:
        t = msg.get_type()
        if t == "ATTITUDE":
            att = msg
        elif t == "LOCAL_POSITION_NED":
            pos = msg
    if att is None:
        return None
    t_ms = int(att.time_boot_ms)
    fields = {"yaw": att.yaw, "yawspeed": att.yawspeed}
    if pos is not None and int(pos.time_boot_ms) == t_ms:
        fields.update(x=pos.x, y=pos.y, vx=pos.vx, vy=pos.vy)
    return SensorPacket(step=t_ms // dt_ms, t_ms=t_ms, **fields)


def actuator_message(t_ms: int, control: float, complete: bool):
    """HIL_ACTUATOR_CONTROLS answering the sensors stamped ``t_ms`` (time_usec = t_ms 1e3)."""
    m = _common
    controls = [control] + [0.0] * 15
    return m.MAVLink_hil_actuator_controls_message(
        t_ms * 1000, controls, m.MAV_MODE_AUTO_ARMED, FLAG_MISSION_COMPLETE if complete else 0
    )


