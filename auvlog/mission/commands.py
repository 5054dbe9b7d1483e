"""COMMAND_LONG / COMMAND_INT towards the vehicle: one COMMAND_ACK for every command.

The dispatch only: what each command does is a method of the vehicle (a
:class:`VehicleCommands`, the controller process's ground-station side), which returns
None when done or the reason it was refused (then DENIED, the reason also in a
STATUSTEXT). A command not in :data:`HANDLERS` gets UNSUPPORTED. The table of commands
and custom modes is docs/mavlink.md's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, Protocol

from auvlog.link import mavlink2

__all__ = [
    "AUTO",
    "CUSTOM_MODES",
    "HANDLERS",
    "HEADING",
    "HOLD",
    "MANUAL",
    "VehicleCommands",
    "command_ack",
    "handle_command",
    "mode_name",
]

M = mavlink2

#: Custom modes (HEARTBEAT.custom_mode, DO_SET_MODE param2). MANUAL and HOLD centre the
#: rudder (no manual input in a steering SIL); HEADING holds a heading (CONDITION_YAW
#: sets it); AUTO flies the mission (or a heading scenario's reference).
MANUAL, HOLD, HEADING, AUTO = 0, 1, 2, 3
CUSTOM_MODES = {MANUAL: "MANUAL", HOLD: "HOLD", HEADING: "HEADING", AUTO: "AUTO"}


def mode_name(mode: int) -> str:
    return CUSTOM_MODES.get(mode, f"mode {mode}")


class VehicleCommands(Protocol):
    """What the commands do; each returns None (ACCEPTED) or why it is refused (DENIED)."""

    def arm(self, armed: bool) -> str | None: ...
    def set_mode(self, mode: int) -> str | None: ...
    def set_mission_current(self, seq: int) -> str | None: ...
    def set_heading(self, heading_deg: float, relative: bool) -> str | None: ...
    def request_message(self, msg_id: int) -> str | None: ...
    def set_message_interval(self, msg_id: int, interval_us: float) -> str | None: ...
    def send_message_interval(self, msg_id: int) -> str | None: ...


def _arm(v: VehicleCommands, p: list[float]) -> str | None:
    if p[0] not in (0.0, 1.0):
        return f"param1 {p[0]:g}: 1 arms, 0 disarms"
    return v.arm(p[0] == 1.0)


def _mode(v: VehicleCommands, p: list[float]) -> str | None:
    if not int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return "only custom modes (base mode with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)"
    mode = int(p[1])
    if mode not in CUSTOM_MODES:
        return f"unknown custom mode {mode} (known: " + ", ".join(
            f"{k} {n}" for k, n in CUSTOM_MODES.items()) + ")"
    return v.set_mode(mode)


def _yaw(v: VehicleCommands, p: list[float]) -> str | None:
    if not math.isfinite(p[0]):
        return "param1 (heading, deg) must be finite"
    return v.set_heading(p[0], p[3] == 1.0)


#: command id -> (name, what it does: fn(vehicle, params 1-7)).
HANDLERS: dict[int, tuple[str, Callable[[Any, list[float]], str | None]]] = {
    M.MAV_CMD_COMPONENT_ARM_DISARM: ("COMPONENT_ARM_DISARM", _arm),
    M.MAV_CMD_DO_SET_MODE: ("DO_SET_MODE", _mode),
    M.MAV_CMD_MISSION_START: ("MISSION_START", lambda v, p: v.set_mode(AUTO)),
    M.MAV_CMD_DO_SET_MISSION_CURRENT: (
        "DO_SET_MISSION_CURRENT", lambda v, p: v.set_mission_current(int(p[0]))),
    M.MAV_CMD_CONDITION_YAW: ("CONDITION_YAW", _yaw),
    M.MAV_CMD_REQUEST_MESSAGE: ("REQUEST_MESSAGE", lambda v, p: v.request_message(int(p[0]))),
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: (
        "REQUEST_AUTOPILOT_CAPABILITIES",
        lambda v, p: v.request_message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)),
    M.MAV_CMD_SET_MESSAGE_INTERVAL: (
        "SET_MESSAGE_INTERVAL", lambda v, p: v.set_message_interval(int(p[0]), p[1])),
    M.MAV_CMD_GET_MESSAGE_INTERVAL: (
        "GET_MESSAGE_INTERVAL", lambda v, p: v.send_message_interval(int(p[0]))),
    M.MAV_CMD_DO_SET_HOME: (
        "DO_SET_HOME", lambda v, p: "the geodetic origin (home) is fixed for the run"),
}


def command_ack(msg: Any, result: int) -> Any:
    return M.MAVLink_command_ack_message(int(msg.command), result, 0, 0,
                                         msg.get_srcSystem(), msg.get_srcComponent())


def handle_command(msg: Any, vehicle: VehicleCommands) -> tuple[Any, str, str | None]:
    """(COMMAND_ACK, command name, refusal reason or None) of a COMMAND_LONG / _INT.

    A handler that raises ``ValueError`` is FAILED (with its text)."""
    cmd = int(msg.command)
    if msg.get_type() == "COMMAND_INT":
        # x, y are int32 (degE7 for global frames); the commands here use param1-4 only
        params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z]
    else:
        params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6,
                  msg.param7]
    entry = HANDLERS.get(cmd)
    if entry is None:
        e = M.enums["MAV_CMD"].get(cmd)
        name = e.name.removeprefix("MAV_CMD_") if e is not None else f"command {cmd}"
        return command_ack(msg, M.MAV_RESULT_UNSUPPORTED), name, "not supported"
    name, fn = entry
    try:
        why = fn(vehicle, [float(x) for x in params])
    except (ValueError, OverflowError) as exc:  # int() of NaN / inf parameters
        return command_ack(msg, M.MAV_RESULT_FAILED), name, str(exc)
    result = M.MAV_RESULT_ACCEPTED if why is None else M.MAV_RESULT_DENIED
    return command_ack(msg, result), name, why


def statustext(text: str, severity: int = M.MAV_SEVERITY_INFO) -> Any:
    """A STATUSTEXT (text cut to the field's 50 characters)."""
    return M.MAVLink_statustext_message(severity, text.encode()[:50], 0, 0)
