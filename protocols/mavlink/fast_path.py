"""A fast path past pymavlink for the handful of control-loop messages, bytes ⇄ events.

pymavlink's parser spends ~30 µs on one ODOMETRY frame (a byte buffer per frame, a header object, a
message object, attribute copies) and its encoder ~10 µs on one HIL_ACTUATOR_CONTROLS; the control loop
needs neither. Here one frame is checked, CRC'd and unpacked with the dialect's own `struct` layout
(``unpacker``, ``crc_extra``) straight into the event the codec would have built from pymavlink's message.

Only the ordinary case is handled: an unsigned MAVLink 2 frame (no incompat flags) of a message in
`DECODERS`, complete in the buffer, with a payload no longer than the message and a good CRC. Anything
else — signed frames, MAVLink 1, unknown ids, bad CRC, a cut-off frame, garbage — makes `decode_frame`
return None and the codec hands the rest of the datagram to pymavlink, which counts and reports it as
before. An encoder returns None for anything it does not take (a wrong type or length, a value out of its
wire range) and the codec's pymavlink encoder then raises as it always has. tests/test_fast_path.py checks
both directions byte for byte and event for event against pymavlink, on random events and fuzzed datagrams.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import Any

from fastcrc.crc16 import mcrf4xx

from protocols.mavlink.events import (
    ActuatorOutputStatus,
    Attitude,
    AttitudeQuaternion,
    GlobalPositionInt,
    Heartbeat,
    HilActuatorControls,
    LocalPositionNed,
    MavlinkEvent,
    Odometry,
    SetAttitudeTarget,
    SetPositionTargetLocalNed,
)
from protocols.mavlink.generated import development as _dialect

_STX_V2 = 0xFD
_HEADER_LEN = 10
_CRC_LEN = 2
_header = struct.Struct("<BBBBBBBHB")
_crc = struct.Struct("<H")
_UINT16_MAX = 0xFFFF      # GLOBAL_POSITION_INT.hdg: heading unknown

Unpacked = tuple[Any, ...]
Decoder = Callable[[Unpacked, int, int], MavlinkEvent]


def _odometry(t: Unpacked, s: int, c: int) -> MavlinkEvent:
    # wire order: time_usec, x y z, q[4], vx vy vz, roll/pitch/yaw speed, pose_cov[21], vel_cov[21],
    # frame_id, child_frame_id, reset_counter, estimator_type, quality
    return Odometry(time_usec=t[0], frame_id=t[56], child_frame_id=t[57], position_m=t[1:4], q=t[4:8],
                    velocity_m_s=t[8:11], angular_velocity_rad_s=t[11:14], pose_covariance=t[14:35],
                    velocity_covariance=t[35:56], reset_counter=t[58], estimator_type=t[59], quality_pct=t[60],
                    source_system=s, source_component=c)


def _attitude(t: Unpacked, s: int, c: int) -> MavlinkEvent:
    return Attitude(time_boot_ms=t[0], roll_rad=t[1], pitch_rad=t[2], yaw_rad=t[3], body_rates_rad_s=t[4:7],
                    source_system=s, source_component=c)


def _attitude_quaternion(t: Unpacked, s: int, c: int) -> MavlinkEvent:
    return AttitudeQuaternion(time_boot_ms=t[0], q=t[1:5], body_rates_rad_s=t[5:8], repr_offset_q=t[8:12],
                              source_system=s, source_component=c)


def _local_position_ned(t: Unpacked, s: int, c: int) -> MavlinkEvent:
    return LocalPositionNed(time_boot_ms=t[0], position_m=t[1:4], velocity_m_s=t[4:7], source_system=s,
                            source_component=c)


def _hil_actuator_controls(t: Unpacked, s: int, c: int) -> MavlinkEvent:
    # wire order: time_usec, flags, controls[16], mode
    return HilActuatorControls(time_usec=t[0], controls=t[2:18], mode=t[18], flags=t[1], source_system=s,
                               source_component=c)


def _set_position_target_local_ned(t: Unpacked, s: int, c: int) -> MavlinkEvent:
    # wire order: time_boot_ms, x y z, vx vy vz, afx afy afz, yaw, yaw_rate, type_mask, target sys/comp, frame
    return SetPositionTargetLocalNed(time_boot_ms=t[0], coordinate_frame=t[15], type_mask=t[12], position_m=t[1:4],
                                     velocity_m_s=t[4:7], acceleration_m_s2=t[7:10], yaw_rad=t[10],
                                     yaw_rate_rad_s=t[11], target_system=t[13], target_component=t[14],
                                     source_system=s, source_component=c)


def _set_attitude_target(t: Unpacked, s: int, c: int) -> MavlinkEvent:
    # wire order: time_boot_ms, q[4], roll/pitch/yaw rate, thrust, target sys/comp, type_mask, thrust_body[3]
    return SetAttitudeTarget(time_boot_ms=t[0], type_mask=t[11], q=t[1:5], body_rates_rad_s=t[5:8], thrust=t[8],
                             target_system=t[9], target_component=t[10], source_system=s, source_component=c)


def _heartbeat(t: Unpacked, s: int, c: int) -> MavlinkEvent:
    # wire order: custom_mode, type, autopilot, base_mode, system_status, mavlink_version
    return Heartbeat(type=t[1], autopilot=t[2], base_mode=t[3], custom_mode=t[0], system_status=t[4],
                     mavlink_version=t[5], source_system=s, source_component=c)


def _global_position_int(t: Unpacked, s: int, c: int) -> MavlinkEvent:
    # wire order: time_boot_ms, lat, lon, alt, relative_alt, vx, vy, vz, hdg (the codec's scaling)
    return GlobalPositionInt(time_boot_ms=t[0], latitude_deg=t[1] / 1e7, longitude_deg=t[2] / 1e7,
                             altitude_m=t[3] / 1e3, relative_altitude_m=t[4] / 1e3,
                             velocity_m_s=(t[5] / 100, t[6] / 100, t[7] / 100),
                             heading_deg=None if t[8] == _UINT16_MAX else t[8] / 100, source_system=s,
                             source_component=c)


def _actuator_output_status(t: Unpacked, s: int, c: int) -> MavlinkEvent:
    # wire order: time_usec, active, actuator[32]
    return ActuatorOutputStatus(time_usec=t[0], active=t[1], actuator=t[2:34], source_system=s, source_component=c)


def _spec(message_class: Any) -> tuple[struct.Struct, bytes]:
    return message_class.unpacker, bytes([message_class.crc_extra])


_DECODER_OF: dict[Any, Decoder] = {
    _dialect.MAVLink_odometry_message: _odometry,
    _dialect.MAVLink_attitude_message: _attitude,
    _dialect.MAVLink_attitude_quaternion_message: _attitude_quaternion,
    _dialect.MAVLink_local_position_ned_message: _local_position_ned,
    _dialect.MAVLink_hil_actuator_controls_message: _hil_actuator_controls,
    _dialect.MAVLink_set_position_target_local_ned_message: _set_position_target_local_ned,
    _dialect.MAVLink_set_attitude_target_message: _set_attitude_target,
    _dialect.MAVLink_heartbeat_message: _heartbeat,
    _dialect.MAVLink_global_position_int_message: _global_position_int,
    _dialect.MAVLink_actuator_output_status_message: _actuator_output_status,
}
#: msg id -> (payload layout, crc_extra byte, decoder)
DECODERS: dict[int, tuple[struct.Struct, bytes, Decoder]] = {
    cls.id: (*_spec(cls), decoder) for cls, decoder in _DECODER_OF.items()}


def decode_frame(buf: bytes, offset: int) -> tuple[int, int, int, int, MavlinkEvent] | None:
    """The frame at ``buf[offset:]`` as (end offset, seq, source system, source component, event), or
    None when it is not the ordinary case (see the module docstring) and pymavlink must parse it."""
    if len(buf) - offset < _HEADER_LEN + _CRC_LEN or buf[offset] != _STX_V2 or buf[offset + 2]:
        return None
    length = buf[offset + 1]
    end = offset + _HEADER_LEN + length + _CRC_LEN
    spec = DECODERS.get(buf[offset + 7] | buf[offset + 8] << 8 | buf[offset + 9] << 16)
    if spec is None or end > len(buf):
        return None
    layout, crc_extra, decoder = spec
    size = layout.size
    if length > size:
        return None
    view = memoryview(buf)
    payload_end = end - _CRC_LEN
    if mcrf4xx(crc_extra, mcrf4xx(view[offset + 1:payload_end])) != buf[payload_end] | buf[payload_end + 1] << 8:
        return None
    if length == size:
        values = layout.unpack_from(buf, offset + _HEADER_LEN)
    else:   # MAVLink 2 trims trailing zero bytes: put them back
        values = layout.unpack(bytes(view[offset + _HEADER_LEN:payload_end]).ljust(size, b"\0"))
    seq, system, component = buf[offset + 4], buf[offset + 5], buf[offset + 6]
    return end, seq, system, component, decoder(values, system, component)


def _finite(*values: float) -> bool:
    # a finite sum proves every value finite (NaN and Inf propagate); an overflow only sends the
    # event to the exact check
    try:
        return math.isfinite(sum(values))
    except TypeError:
        return False


def _no_inf(values: tuple[float, ...]) -> bool:
    """No ±Inf (NaN allowed: ODOMETRY's covariances use it for "unknown")."""
    try:
        return math.isfinite(sum(values)) or not any(map(math.isinf, values))
    except TypeError:
        return False


def surely_finite(event: MavlinkEvent) -> bool:
    """True when every float field of a fast-path event is finite (then `non_finite_fields` finds
    nothing); False means "ask `non_finite_fields`", which knows the exemptions."""
    if isinstance(event, Odometry):
        return (_finite(*event.position_m, *event.q, *event.velocity_m_s, *event.angular_velocity_rad_s)
                and _no_inf(event.pose_covariance) and _no_inf(event.velocity_covariance))
    if isinstance(event, HilActuatorControls):
        return _finite(*event.controls)
    if isinstance(event, Attitude):
        return _finite(event.roll_rad, event.pitch_rad, event.yaw_rad, *event.body_rates_rad_s)
    if isinstance(event, LocalPositionNed):
        return _finite(*event.position_m, *event.velocity_m_s)
    if isinstance(event, AttitudeQuaternion):
        return _finite(*event.q, *event.body_rates_rad_s, *event.repr_offset_q)
    if isinstance(event, SetPositionTargetLocalNed):
        return _finite(*event.position_m, *event.velocity_m_s, *event.acceleration_m_s2, event.yaw_rad,
                       event.yaw_rate_rad_s)
    if isinstance(event, SetAttitudeTarget):
        return _finite(*event.q, *event.body_rates_rad_s, event.thrust)
    if isinstance(event, ActuatorOutputStatus):
        return _finite(*event.actuator)
    return isinstance(event, Heartbeat | GlobalPositionInt)    # integers on the wire


# --- encoders: event -> frame bytes --------------------------------------------------------------

def frame_of(msg_id: int, crc_extra: bytes, payload: bytes, seq: int, system: int, component: int) -> bytes:
    """An unsigned MAVLink 2 frame of a packed payload, its trailing zero bytes trimmed as pymavlink does."""
    body = payload.rstrip(b"\0") or payload[:1]   # pymavlink keeps at least one payload byte
    frame = _header.pack(_STX_V2, len(body), 0, 0, seq, system, component, msg_id & 0xFFFF, msg_id >> 16) + body
    return frame + _crc.pack(mcrf4xx(crc_extra, mcrf4xx(memoryview(frame)[1:])))


def _tuple_of(value: object, n: int) -> bool:
    return type(value) is tuple and len(value) == n


Encoder = Callable[[Any, int, int, int], bytes | None]


def _encoder(message_class: Any, wire_values: Callable[[Any], tuple[Any, ...] | None]) -> Encoder:
    layout, crc_extra = _spec(message_class)
    msg_id = message_class.id
    pack = layout.pack

    def encode(event: Any, seq: int, system: int, component: int) -> bytes | None:
        values = wire_values(event)
        if values is None:
            return None
        try:
            payload = pack(*values)
        except (struct.error, TypeError, OverflowError):
            return None
        return frame_of(msg_id, crc_extra, payload, seq, system, component)

    return encode


def _w_hil_actuator_controls(e: HilActuatorControls) -> tuple[Any, ...] | None:
    if not _tuple_of(e.controls, 16):
        return None
    return (e.time_usec, e.flags, *e.controls, e.mode)


def _w_odometry(e: Odometry) -> tuple[Any, ...] | None:
    if not (_tuple_of(e.position_m, 3) and _tuple_of(e.q, 4) and _tuple_of(e.velocity_m_s, 3)
            and _tuple_of(e.angular_velocity_rad_s, 3) and _tuple_of(e.pose_covariance, 21)
            and _tuple_of(e.velocity_covariance, 21)):
        return None
    return (e.time_usec, *e.position_m, *e.q, *e.velocity_m_s, *e.angular_velocity_rad_s, *e.pose_covariance,
            *e.velocity_covariance, e.frame_id, e.child_frame_id, e.reset_counter, e.estimator_type, e.quality_pct)


def _w_attitude(e: Attitude) -> tuple[Any, ...] | None:
    if not _tuple_of(e.body_rates_rad_s, 3):
        return None
    return (e.time_boot_ms, e.roll_rad, e.pitch_rad, e.yaw_rad, *e.body_rates_rad_s)


def _w_local_position_ned(e: LocalPositionNed) -> tuple[Any, ...] | None:
    if not (_tuple_of(e.position_m, 3) and _tuple_of(e.velocity_m_s, 3)):
        return None
    return (e.time_boot_ms, *e.position_m, *e.velocity_m_s)


def _w_set_position_target_local_ned(e: SetPositionTargetLocalNed) -> tuple[Any, ...] | None:
    if not (_tuple_of(e.position_m, 3) and _tuple_of(e.velocity_m_s, 3) and _tuple_of(e.acceleration_m_s2, 3)):
        return None
    return (e.time_boot_ms, *e.position_m, *e.velocity_m_s, *e.acceleration_m_s2, e.yaw_rad, e.yaw_rate_rad_s,
            e.type_mask, e.target_system, e.target_component, e.coordinate_frame)


def _w_global_position_int(e: GlobalPositionInt) -> tuple[Any, ...] | None:
    # the codec's conversion (`codec._e_global_position_int`); anything it would refuse goes to it
    if not _tuple_of(e.velocity_m_s, 3):
        return None
    heading = e.heading_deg
    try:
        vx, vy, vz = (float(v) for v in e.velocity_m_s)
        if not _finite(e.latitude_deg, e.longitude_deg, e.altitude_m, e.relative_altitude_m, vx, vy, vz,
                       0.0 if heading is None else heading):
            return None
        vx_cm, vy_cm, vz_cm = round(vx * 100), round(vy * 100), round(vz * 100)
        hdg = _UINT16_MAX if heading is None else round(heading * 100) % 36000
        return (e.time_boot_ms, round(e.latitude_deg * 1e7), round(e.longitude_deg * 1e7), round(e.altitude_m * 1e3),
                round(e.relative_altitude_m * 1e3), vx_cm, vy_cm, vz_cm, hdg)
    except (TypeError, ValueError, OverflowError):
        return None


def _w_actuator_output_status(e: ActuatorOutputStatus) -> tuple[Any, ...] | None:
    if not _tuple_of(e.actuator, 32):
        return None
    return (e.time_usec, e.active, *e.actuator)


def _w_heartbeat(e: Heartbeat) -> tuple[Any, ...] | None:
    return (e.custom_mode, e.type, e.autopilot, e.base_mode, e.system_status, e.mavlink_version)


#: event type -> encoder(event, seq, system id, component id) -> frame, or None (pymavlink's path decides)
ENCODERS: dict[type, Encoder] = {
    HilActuatorControls: _encoder(_dialect.MAVLink_hil_actuator_controls_message, _w_hil_actuator_controls),
    Odometry: _encoder(_dialect.MAVLink_odometry_message, _w_odometry),
    Attitude: _encoder(_dialect.MAVLink_attitude_message, _w_attitude),
    LocalPositionNed: _encoder(_dialect.MAVLink_local_position_ned_message, _w_local_position_ned),
    SetPositionTargetLocalNed: _encoder(_dialect.MAVLink_set_position_target_local_ned_message,
                                        _w_set_position_target_local_ned),
    Heartbeat: _encoder(_dialect.MAVLink_heartbeat_message, _w_heartbeat),
    GlobalPositionInt: _encoder(_dialect.MAVLink_global_position_int_message, _w_global_position_int),
    ActuatorOutputStatus: _encoder(_dialect.MAVLink_actuator_output_status_message, _w_actuator_output_status),
}

__all__ = ["DECODERS", "ENCODERS", "decode_frame", "surely_finite"]
