"""Which autopilot the bridge presents itself as (pure): PX4, or ArduPilot (ArduSub for an ROV).

A ground station reads a vehicle through its HEARTBEAT: ``autopilot`` picks the firmware family, and
for ArduPilot ``type`` (MAV_TYPE) picks the mode table — pymavlink's ``AP_MAV_TYPE_MODE_MAP``, MAVProxy
and QGC all decode ``custom_mode`` that way. The bridge flies the same four modes under every
personality (`Mode`); a personality only says how they are numbered on the wire, what else differs
(PX4's proof of life before OFFBOARD, ArduSub's 3 s GUIDED timeout that stops the vehicle and stays
in GUIDED, ArduSub's throttle axis centred at 500) and which firmware version it claims.

ArduPilot personality, per MAV_TYPE (numbers from ArduSub/mode.h, Rover/mode.h, Blimp/mode.h):

- SUBMARINE (ArduSub): GUIDED 4 = OFFBOARD, MANUAL 19 = MANUAL, ALT_HOLD 2 = POSITION (the joystick as
  velocity commands; centred sticks hold zero velocity, so depth is held by the velocity loop — there is
  no depth sensor loop), POSHOLD 16 = HOLD (zero twist). STABILIZE, ACRO, AUTO, CIRCLE, SURFACE,
  MOTOR_DETECT, SURFTRAK are refused: they need attitude, depth or position loops the bridge has not.
- SURFACE_BOAT / GROUND_ROVER (Rover): GUIDED 15 = OFFBOARD, MANUAL 0 = MANUAL, STEERING 3 = POSITION
  (speed and turn rate from the sticks), HOLD 4 = HOLD (Rover's HOLD stops the vehicle: zero twist).
- AIRSHIP (Blimp): MANUAL 1 = MANUAL, VELOCITY 2 = POSITION, HOLD 6 = HOLD (Blimp's HOLD zeroes its
  outputs; here: zero twist). Blimp has no GUIDED, so setpoint streams need the PX4 personality.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from enum import StrEnum

from gcs_bridge.core.vehicle_state import Mode, VehicleState
from protocols.mavlink.enums import MAV_TYPE_BY_KIND, MavAutopilot, MavModeFlag, MavType

#: SP_LOSS_ACT values: what a lost offboard setpoint stream ends in after its ramp
LOSS_ACTION_HOLD, LOSS_ACTION_DISARM, LOSS_ACTION_STOP = 0, 1, 2

#: AUTOPILOT_VERSION.flight_sw_version layout (MAVLink): major << 24 | minor << 16 | patch << 8 | type
FIRMWARE_VERSION_TYPE_OFFICIAL = 255


def firmware_version(major: int, minor: int, patch: int) -> int:
    return major << 24 | minor << 16 | patch << 8 | FIRMWARE_VERSION_TYPE_OFFICIAL


class PersonalityName(StrEnum):
    PX4 = "px4"
    ARDUSUB = "ardusub"


#: PX4 main modes (custom_mode bits 16..23); AUTO (4) with sub-mode LOITER (bits 24..31) is HOLD
PX4_MAIN_MODE: Mapping[Mode, int] = {Mode.MANUAL: 1, Mode.POSITION: 3, Mode.HOLD: 4, Mode.OFFBOARD: 6}
PX4_AUTO = PX4_MAIN_MODE[Mode.HOLD]
PX4_AUTO_LOITER = 3

ARDUSUB_MODE: Mapping[Mode, int] = {Mode.OFFBOARD: 4, Mode.MANUAL: 19, Mode.POSITION: 2, Mode.HOLD: 16}
ARDUROVER_MODE: Mapping[Mode, int] = {Mode.OFFBOARD: 15, Mode.MANUAL: 0, Mode.POSITION: 3, Mode.HOLD: 4}
BLIMP_MODE: Mapping[Mode, int] = {Mode.MANUAL: 1, Mode.POSITION: 2, Mode.HOLD: 6}
#: ArduPilot modes that set MAV_MODE_FLAG_GUIDED_ENABLED (ArduSub's base_mode(): AUTO, GUIDED, CIRCLE,
#: POSHOLD; Rover and Blimp set it for their guided and position-holding modes alike)
_GUIDED_FLAG_MODES = (Mode.OFFBOARD, Mode.HOLD)


@dataclass(frozen=True, slots=True)
class Personality:
    """Everything that differs between the autopilots the bridge can present itself as."""

    name: PersonalityName
    family: str                          # "PX4", "ArduSub", "Rover", "Blimp": for messages and the banner
    autopilot: MavAutopilot
    mav_type: MavType
    modes: Mapping[Mode, int]            # the wire number of each mode flown (PX4: the main mode)
    offboard_needs_stream: bool          # PX4: OFFBOARD only with a live stream (> 2 Hz proof of life)
    setpoint_timeout_s: float            # PX4 COM_OF_LOSS_T 1 s; ArduSub GUIDED_POSVEL_TIMEOUT_MS 3 s
    loss_action: int                     # SP_LOSS_ACT default: PX4 hold; ArduPilot stop, staying in GUIDED
    throttle_centred_at_500: bool        # MANUAL_CONTROL.z: ArduSub and QGC's sub joystick send 0..1000
    flight_sw_version: int
    initial_mode: Mode = Mode.POSITION   # PX4 boots in POSCTL here; ArduPilot's INITIAL_MODE default is MANUAL

    @property
    def ardupilot(self) -> bool:
        return self.autopilot is MavAutopilot.ARDUPILOTMEGA

    def custom_mode(self, mode: Mode) -> int:
        if self.ardupilot:
            return self.modes[mode]
        custom = PX4_MAIN_MODE[mode] << 16
        return custom | (PX4_AUTO_LOITER << 24 if mode is Mode.HOLD else 0)

    def base_mode(self, state: VehicleState) -> int:
        flags = MavModeFlag.CUSTOM_MODE_ENABLED | (MavModeFlag.SAFETY_ARMED if state.armed else 0)
        if self.ardupilot:   # as ArduSub's GCS_MAVLINK_Sub::base_mode() sets them
            flags |= MavModeFlag.STABILIZE_ENABLED | MavModeFlag.MANUAL_INPUT_ENABLED
            if state.mode in _GUIDED_FLAG_MODES:
                flags |= MavModeFlag.GUIDED_ENABLED
        return int(flags)

    def requested_mode(self, custom_mode: int, sub_mode: int = 0) -> Mode | None:
        """The mode a DO_SET_MODE (param 2 ``custom_mode``, param 3 ``sub_mode``) asks for; None: a mode
        the bridge cannot fly (refused, never mapped onto another)."""
        if self.ardupilot:
            return next((mode for mode, number in self.modes.items() if number == custom_mode), None)
        if custom_mode == PX4_AUTO and sub_mode != PX4_AUTO_LOITER:
            return None
        return next((mode for mode, main in PX4_MAIN_MODE.items() if main == custom_mode), None)

    def mode_name(self, mode: Mode) -> str:
        """The name a GCS shows for ``mode`` (QGC's PX4 names: Manual, Position, Hold, Offboard)."""
        if not self.ardupilot:
            return mode.value.upper()
        return _ARDUPILOT_NAMES[self.family][mode]


_ARDUPILOT_NAMES: dict[str, dict[Mode, str]] = {
    "ArduSub": {Mode.OFFBOARD: "GUIDED", Mode.MANUAL: "MANUAL", Mode.POSITION: "ALT_HOLD", Mode.HOLD: "POSHOLD"},
    "Rover": {Mode.OFFBOARD: "GUIDED", Mode.MANUAL: "MANUAL", Mode.POSITION: "STEERING", Mode.HOLD: "HOLD"},
    "Blimp": {Mode.MANUAL: "MANUAL", Mode.POSITION: "VELOCITY", Mode.HOLD: "HOLD"},
}
#: what the ArduPilot personality claims: ArduSub 4.5.0 (QGC's ArduSub support starts at 4.0); Rover and
#: Blimp share the 4.5 release line. The PX4 personality claims no release (0: unknown), so that no GCS
#: expects a PX4 feature the bridge has not.
ARDUPILOT_VERSION = firmware_version(4, 5, 0)
PX4_VERSION = 0


def personality_for(name: str, kind: str) -> Personality:
    """The personality ``name`` for a vehicle of ``kind`` (the vehicle file's); ValueError if unknown."""
    try:
        which = PersonalityName(name)
    except ValueError:
        raise ValueError(f"unknown personality {name!r} (px4 or ardusub)") from None
    mav_type = MAV_TYPE_BY_KIND[kind]
    if which is PersonalityName.PX4:
        return Personality(which, "PX4", MavAutopilot.PX4, mav_type, PX4_MAIN_MODE, offboard_needs_stream=True,
                           setpoint_timeout_s=1.0, loss_action=LOSS_ACTION_HOLD, throttle_centred_at_500=False,
                           flight_sw_version=PX4_VERSION)
    if mav_type is MavType.SUBMARINE:
        family, modes = "ArduSub", ARDUSUB_MODE
    elif mav_type is MavType.AIRSHIP:
        family, modes = "Blimp", BLIMP_MODE
    else:
        family, modes = "Rover", ARDUROVER_MODE
    return Personality(which, family, MavAutopilot.ARDUPILOTMEGA, mav_type, modes, offboard_needs_stream=False,
                       setpoint_timeout_s=3.0, loss_action=LOSS_ACTION_STOP,
                       throttle_centred_at_500=mav_type is MavType.SUBMARINE, flight_sw_version=ARDUPILOT_VERSION,
                       initial_mode=Mode.MANUAL)


__all__ = ["ARDUPILOT_VERSION", "ARDUROVER_MODE", "ARDUSUB_MODE", "BLIMP_MODE", "LOSS_ACTION_DISARM",
           "LOSS_ACTION_HOLD", "LOSS_ACTION_STOP", "PX4_AUTO", "PX4_AUTO_LOITER", "PX4_MAIN_MODE", "PX4_VERSION",
           "Personality", "PersonalityName", "firmware_version", "personality_for"]
