"""What the bridge tells the GCS about itself (pure): HEARTBEAT, SYS_STATUS, AUTOPILOT_VERSION,
rate-limited STATUSTEXT, and the clock-rounding rule every timer of the core uses.
"""

from __future__ import annotations

import hashlib
import math

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.core.personality import Personality
from gcs_bridge.core.telemetry import TelemetrySample
from gcs_bridge.core.vehicle_state import VehicleState
from gcs_bridge.model.geodesy import GeodeticOrigin
from protocols.mavlink import events as ev
from protocols.mavlink.enums import (
    MavLandedState,
    MavProtocolCapability,
    MavSeverity,
    MavState,
    MavSysStatusSensor,
)

Array = NDArray[np.float64]

#: rounding in differences of clock readings: a period that has elapsed but for this much has elapsed
#: (without it a 20 ms period on a 5 ms tick grid fires every 25 ms whenever the difference rounds down)
CLOCK_EPS_S = 1e-6


def elapsed(now: float, since: float | None, period_s: float) -> bool:
    """Whether ``period_s`` has passed since ``since`` (None: never happened, so yes)."""
    return since is None or now - since >= period_s - CLOCK_EPS_S


def heartbeat(state: VehicleState, personality: Personality) -> ev.Heartbeat:
    """HEARTBEAT as the personality's autopilot sends it: its MAV_TYPE, base_mode flags and mode number."""
    if state.telemetry is state.telemetry.LOST:
        status = MavState.CRITICAL
    else:
        status = MavState.ACTIVE if state.armed else MavState.STANDBY
    return ev.Heartbeat(type=personality.mav_type, autopilot=personality.autopilot,
                        base_mode=personality.base_mode(state), custom_mode=personality.custom_mode(state.mode),
                        system_status=status)


#: what SYS_STATUS says is there: thruster outputs and the arming check
_PRESENT = MavSysStatusSensor.SENSOR_MOTOR_OUTPUTS | MavSysStatusSensor.PREARM_CHECK
#: health is 1 = "no error" for every bit, present or not (MAVProxy reads a 0 GEOFENCE health bit as a
#: fence breach); the bits the bridge knows to be failing are cleared
_ALL_HEALTHY = 0xFFFFFFFF


def sys_status(state: VehicleState, *, thrusters_healthy: bool) -> ev.SysStatus:
    """SYS_STATUS: PREARM_CHECK healthy exactly when an ARM would be accepted (MAVSDK's ``is_armable``),
    MOTOR_OUTPUTS healthy while no thruster is failed."""
    failing = 0     # plain ints: ~ of an IntFlag member complements only the enum's own bits
    if not state.telemetry_live:
        failing |= int(MavSysStatusSensor.PREARM_CHECK)
    if not thrusters_healthy:
        failing |= int(MavSysStatusSensor.SENSOR_MOTOR_OUTPUTS)
    health = _ALL_HEALTHY & ~failing
    return ev.SysStatus(sensors_present=int(_PRESENT), sensors_enabled=int(_PRESENT), sensors_health=health)


def global_position(sample: TelemetrySample, p_N: Array, origin: GeodeticOrigin) -> ev.GlobalPositionInt:
    """GLOBAL_POSITION_INT of a telemetry sample whose local NED position ``p_N`` is known, about ``origin``
    (home is the origin: the relative altitude is −z)."""
    latitude, longitude, altitude = origin.to_geodetic(float(p_N[0]), float(p_N[1]), float(p_N[2]))
    R = sample.R_NB
    heading = math.degrees(math.atan2(float(R[1, 0]), float(R[0, 0]))) % 360.0
    vn, ve, vd = (float(v) for v in sample.v_N)
    return ev.GlobalPositionInt(time_boot_ms=sample.time_usec // 1000, latitude_deg=latitude, longitude_deg=longitude,
                                altitude_m=altitude, relative_altitude_m=-float(p_N[2]), velocity_m_s=(vn, ve, vd),
                                heading_deg=heading)


#: the first 8 bytes of the upstream definitions' commit (protocols/mavlink/definitions/SOURCE)
SPEC_VERSION_HASH = bytes.fromhex("de1e078a3a7c53c9")


def protocol_version() -> ev.ProtocolVersion:
    """PROTOCOL_VERSION: MAVLink 2 only (min 100 because MAVLink 1 frames are read), and the hash of the
    message definitions the dialect was generated from."""
    return ev.ProtocolVersion(version=200, min_version=100, max_version=200, spec_version_hash=SPEC_VERSION_HASH)


def home_position(origin: GeodeticOrigin) -> ev.HomePosition:
    """HOME_POSITION: the origin of the local frame."""
    return ev.HomePosition(latitude_deg=origin.latitude_deg, longitude_deg=origin.longitude_deg,
                           altitude_m=origin.altitude_m)


def extended_sys_state(state: VehicleState) -> ev.ExtendedSysState:
    """EXTENDED_SYS_STATE: IN_AIR (under way: the thrusters are driven) while armed, else ON_GROUND (at
    rest) — landed exactly when disarmed, as PX4's rover and airship land detectors decide; no VTOL state."""
    landed = MavLandedState.IN_AIR if state.armed else MavLandedState.ON_GROUND
    return ev.ExtendedSysState(vtol_state=0, landed_state=landed)


#: what the bridge really implements (AUTOPILOT_VERSION.capabilities): float parameters, COMMAND_INT,
#: body-rate and local velocity setpoints, MAVLink 2 — no missions, no FTP
CAPABILITIES = (MavProtocolCapability.PARAM_FLOAT | MavProtocolCapability.COMMAND_INT
                | MavProtocolCapability.SET_ATTITUDE_TARGET | MavProtocolCapability.SET_POSITION_TARGET_LOCAL_NED
                | MavProtocolCapability.MAVLINK2)


def autopilot_version(vehicle_name: str, system_id: int, personality: Personality) -> ev.AutopilotVersion:
    """AUTOPILOT_VERSION with the capabilities above, the firmware version the personality claims (QGC
    checks it against the oldest release it supports) and a uid that is stable for one vehicle and
    system id (a GCS keys its per-vehicle settings on it)."""
    uid = int.from_bytes(hashlib.blake2b(f"{vehicle_name}/{system_id}".encode(), digest_size=8).digest(), "little")
    return ev.AutopilotVersion(capabilities=int(CAPABILITIES), flight_sw_version=personality.flight_sw_version,
                               uid=uid)


class StatusTexts:
    """STATUSTEXT at most once per ``min_interval_s`` per key, unless forced (state changes are). A text
    longer than one frame's 50 bytes goes out in MAVLink 2 chunks (shared ``id``, ``chunk_seq``), never cut."""

    __slots__ = ("_chunk_id", "_last_s", "min_interval_s")

    def __init__(self, min_interval_s: float) -> None:
        self.min_interval_s = min_interval_s
        self._last_s: dict[str, float] = {}
        self._chunk_id = 0

    def text(self, now: float, key: str, severity: MavSeverity, text: str, *,
             force: bool = False) -> list[ev.StatusText]:
        if not force and not elapsed(now, self._last_s.get(key), self.min_interval_s):
            return []
        self._last_s[key] = now
        if len(text.encode("ascii", "replace")) <= ev.STATUSTEXT_LEN:
            return [ev.StatusText(severity=severity, text=text)]       # id 0: not chunked
        self._chunk_id = self._chunk_id % 0xFFFF + 1
        return ev.statustext_chunks(severity, text, self._chunk_id)


__all__ = ["CAPABILITIES", "CLOCK_EPS_S", "StatusTexts", "autopilot_version", "elapsed",
           "extended_sys_state", "global_position", "heartbeat", "home_position", "protocol_version", "sys_status"]
