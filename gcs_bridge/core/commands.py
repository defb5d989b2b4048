"""The COMMAND microservice (pure): COMMAND_LONG / COMMAND_INT → what the GCS asks for.

`interpret(command, params)` decodes a command into a request the bridge carries out; the bridge
answers every command with exactly one COMMAND_ACK. Modes are numbered as the personality says
(`personality`): DO_SET_MODE param 1 must carry MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param 2 is the PX4
main mode (param 3 its sub-mode; MAVSDK decodes the flight mode from custom_mode bits 16..23 and 24..31)
or the ArduPilot mode number. A mode the bridge cannot fly is refused, never mapped onto another: of
PX4's AUTO modes only AUTO.LOITER (HOLD: zero twist) is flown — AUTO.RTL, MISSION, LAND, TAKEOFF … are
UNSUPPORTED, as are ArduSub's STABILIZE, AUTO, SURFACE ….
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gcs_bridge.core.personality import Personality
from gcs_bridge.core.vehicle_state import Mode, Trigger
from protocols.mavlink.enums import MavCmd, MavModeFlag, MessageId

MODE_TRIGGER = {Mode.MANUAL: Trigger.MODE_MANUAL, Mode.POSITION: Trigger.MODE_POSITION,
                Mode.OFFBOARD: Trigger.MODE_OFFBOARD, Mode.HOLD: Trigger.MODE_HOLD}


@dataclass(frozen=True, slots=True)
class Arm:
    pass


@dataclass(frozen=True, slots=True)
class Disarm:
    pass


@dataclass(frozen=True, slots=True)
class SetMode:
    mode: Mode


@dataclass(frozen=True, slots=True)
class RequestMessage:
    message_id: int


@dataclass(frozen=True, slots=True)
class SetMessageInterval:
    message_id: int
    interval_us: float


@dataclass(frozen=True, slots=True)
class OperatorControlRequest:
    """MAV_CMD_REQUEST_OPERATOR_CONTROL: params 1..7 as sent (see `operator`)."""

    params: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class Unsupported:
    """A command, or a parameter value, the bridge does not support."""

    invalid_argument: bool = False   # a known command with an argument it cannot take (→ DENIED)


Request = Arm | Disarm | SetMode | RequestMessage | SetMessageInterval | OperatorControlRequest | Unsupported
#: what only the GCS in control may ask for
STATE_CHANGING = (Arm, Disarm, SetMode)


def _integer(value: float) -> int:
    return int(value) if math.isfinite(value) else -1


def set_mode(base_mode: int, custom_mode: int, sub_mode: int, personality: Personality) -> SetMode | Unsupported:
    """DO_SET_MODE, or the SET_MODE message, in ``personality``'s numbering."""
    if not base_mode & MavModeFlag.CUSTOM_MODE_ENABLED:
        return Unsupported()             # a MAV_MODE without a custom mode: nothing the bridge flies
    mode = personality.requested_mode(custom_mode, sub_mode)
    return Unsupported() if mode is None else SetMode(mode)


def interpret(command: int, params: tuple[float, ...], personality: Personality) -> Request:
    """What ``command`` with params 1..7 asks for (COMMAND_INT's x, y as params 5, 6)."""
    if command == MavCmd.COMPONENT_ARM_DISARM:
        if params[0] == 1.0:
            return Arm()
        if params[0] == 0.0:
            return Disarm()
        return Unsupported(invalid_argument=True)
    if command == MavCmd.DO_SET_MODE:
        return set_mode(_integer(params[0]), _integer(params[1]), _integer(params[2]), personality)
    if command == MavCmd.REQUEST_MESSAGE:
        return RequestMessage(_integer(params[0]))
    if command == MavCmd.GET_HOME_POSITION:
        return RequestMessage(MessageId.HOME_POSITION)
    if command == MavCmd.REQUEST_AUTOPILOT_CAPABILITIES:
        return RequestMessage(MessageId.AUTOPILOT_VERSION)
    if command == MavCmd.REQUEST_PROTOCOL_VERSION:
        return RequestMessage(MessageId.PROTOCOL_VERSION)
    if command == MavCmd.REQUEST_OPERATOR_CONTROL:
        return OperatorControlRequest(params)
    if command == MavCmd.SET_MESSAGE_INTERVAL:
        return SetMessageInterval(_integer(params[0]), params[1])
    return Unsupported()


__all__ = [
    "MODE_TRIGGER",
    "STATE_CHANGING",
    "Arm",
    "Disarm",
    "OperatorControlRequest",
    "Request",
    "RequestMessage",
    "SetMessageInterval",
    "SetMode",
    "Unsupported",
    "interpret",
    "set_mode",
]
