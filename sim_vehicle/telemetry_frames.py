"""The simulator's outgoing MAVLink 2 frames, packed straight from the measured state. Pure, no I/O.

What `MavlinkCodec.encode` makes of the events of `sim_vehicle.telemetry` (HEARTBEAT, ODOMETRY, ATTITUDE,
LOCAL_POSITION_NED), byte for byte, without building the events: each message's payload is packed
with the dialect's own `struct` layout and CRC extra, framed by `protocols.mavlink.fast_path.frame_of`
with this encoder's ids and sequence number. ODOMETRY's covariances and
trailing fields do not change within a run, so their bytes are packed once.
tests/test_telemetry_frames.py checks every frame against pymavlink's own encoder.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any

from protocols.mavlink.enums import MavAutopilot, MavEstimatorType, MavFrame, MavModeFlag, MavState
from protocols.mavlink.fast_path import frame_of
from protocols.mavlink.generated import development as _dialect
from sim_vehicle.config import SensorNoise
from sim_vehicle.telemetry import body_to_ned_of, covariances, euler_zyx_of

_MAVLINK_VERSION = 3


class _Message:
    """One message's payload layout, id and CRC extra byte."""

    __slots__ = ("crc_extra", "layout", "msg_id")

    def __init__(self, message_class: Any, payload_format: str | None = None) -> None:
        self.layout = message_class.unpacker if payload_format is None else struct.Struct(payload_format)
        self.crc_extra = bytes([message_class.crc_extra])
        self.msg_id = message_class.id


_ODOMETRY = _dialect.MAVLink_odometry_message
# ODOMETRY's wire order: time_usec, x y z, q[4], vx vy vz, roll/pitch/yaw speed, then (packed once)
# pose_covariance[21], velocity_covariance[21], frame_id, child_frame_id, reset_counter, estimator_type, quality
_ODOMETRY_HEAD = "<Q13f"
_ODOMETRY_TAIL = struct.Struct("<21f21fBBBBb")
assert struct.calcsize(_ODOMETRY_HEAD) + _ODOMETRY_TAIL.size == _ODOMETRY.unpacker.size


class TelemetryEncoder:
    """Frames of one simulator link: its system and component ids, its sequence number (0..255, one per
    frame) and ``frames_encoded``. ``values`` are the 13 measured floats of
    `sim_vehicle.telemetry.measured_values`: p_N (3), q_NB (4), v_B (3), w_B (3)."""

    def __init__(self, system_id: int, component_id: int, noise: SensorNoise | None = None) -> None:
        for name, value in (("system_id", system_id), ("component_id", component_id)):
            if not isinstance(value, int) or not 1 <= value <= 255:
                raise ValueError(f"{name} must be an int in 1..255, got {value!r}")
        self.system_id = system_id
        self.component_id = component_id
        self.frames_encoded = 0
        self._seq = 0
        self._heartbeat = _Message(_dialect.MAVLink_heartbeat_message)
        self._attitude = _Message(_dialect.MAVLink_attitude_message)
        self._local_position = _Message(_dialect.MAVLink_local_position_ned_message)
        self._odometry = _Message(_ODOMETRY, _ODOMETRY_HEAD)
        pose_cov, vel_cov = covariances(noise)
        tail = _ODOMETRY_TAIL.pack(*pose_cov, *vel_cov, MavFrame.LOCAL_NED, MavFrame.BODY_FRD, 0,
                                   MavEstimatorType.AUTOPILOT, 0)
        # estimator_type is nonzero, so the payload ends in the tail whatever the state: its length is fixed
        self._odometry_tail = tail.rstrip(b"\0")
        assert self._odometry_tail[-1] == MavEstimatorType.AUTOPILOT

    @property
    def next_seq(self) -> int:
        """Sequence number the next frame will carry."""
        return self._seq

    def _frame(self, message: _Message, payload: bytes) -> bytes:
        frame = frame_of(message.msg_id, message.crc_extra, payload, self._seq, self.system_id, self.component_id)
        self._seq = (self._seq + 1) & 0xFF
        self.frames_encoded += 1
        return frame

    def heartbeat(self, mav_type: int, armed: bool) -> bytes:
        """HEARTBEAT of `sim_vehicle.telemetry.heartbeat`."""
        m = self._heartbeat
        return self._frame(m, m.layout.pack(0, mav_type, MavAutopilot.GENERIC,
                                            MavModeFlag.SAFETY_ARMED if armed else 0,
                                            MavState.ACTIVE if armed else MavState.STANDBY, _MAVLINK_VERSION))

    def odometry(self, values: Sequence[float], time_usec: int) -> bytes:
        """ODOMETRY of `sim_vehicle.telemetry.odometry_of`."""
        m = self._odometry
        return self._frame(m, m.layout.pack(time_usec, *values) + self._odometry_tail)

    def attitude(self, values: Sequence[float], time_boot_ms: int) -> bytes:
        """ATTITUDE of `sim_vehicle.telemetry.attitude_of`."""
        roll, pitch, yaw = euler_zyx_of(values[3], values[4], values[5], values[6])
        m = self._attitude
        return self._frame(m, m.layout.pack(time_boot_ms, roll, pitch, yaw, values[10], values[11], values[12]))

    def local_position_ned(self, values: Sequence[float], time_boot_ms: int) -> bytes:
        """LOCAL_POSITION_NED of `sim_vehicle.telemetry.local_position_ned_of`."""
        vn, ve, vd = body_to_ned_of(values[3], values[4], values[5], values[6], values[7], values[8], values[9])
        m = self._local_position
        return self._frame(m, m.layout.pack(time_boot_ms, values[0], values[1], values[2], vn, ve, vd))
