"""MavlinkCodec: bytes ⇄ events over pymavlink's generated common dialect (no ``mavutil``).

Wire input never raises: garbage, bad CRCs, cut-off frames, unknown ids and non-finite values are
dropped and counted in :class:`MavlinkStats`. Encoding an invalid event is our bug and raises ValueError.

Signing (`SigningConfig`): incoming frames are checked by `SignatureChecker`, which verifies the
signature *before* it records the timestamp (pymavlink does it the other way round); outgoing frames are
signed by a second pymavlink object that never parses. Every timestamp the codec signs with also
advances the checker's local timestamp, the reference of the new-stream rule. Without signing, signed
frames are accepted unverified and counted.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from typing import Any

from protocols.mavlink import fast_path as _fast_path
from protocols.mavlink.enums import HIL_CHANNELS, AttitudeTargetTypemask, PositionTargetTypemask
from protocols.mavlink.events import (
    FTP_PAYLOAD_LEN,
    PARAM_ID_LEN,
    STATUSTEXT_LEN,
    ActuatorOutputStatus,
    Attitude,
    AttitudeQuaternion,
    AutopilotVersion,
    BatteryStatus,
    CommandAck,
    CommandInt,
    CommandLong,
    ControlStatus,
    ExtendedSysState,
    FileTransferProtocol,
    GlobalPositionInt,
    Heartbeat,
    HilActuatorControls,
    HomePosition,
    LocalPositionNed,
    ManualControl,
    MavlinkEvent,
    MissionAck,
    MissionClearAll,
    MissionCount,
    MissionRequestList,
    Odometry,
    ParamRequestList,
    ParamRequestRead,
    ParamSet,
    ParamValue,
    Ping,
    ProtocolVersion,
    RequestDataStream,
    SetAttitudeTarget,
    SetMode,
    SetPositionTargetLocalNed,
    StatusText,
    SysStatus,
    Timesync,
    UnknownMessage,
    Vec3,
)
from protocols.mavlink.generated import development as _dialect
from protocols.mavlink.signing import SignatureChecker, timestamp_from_unix

# the generated classes are typed, but the encoders below spread tuples into them: typed as pymavlink's
# own dialects always were here (untyped), the wire format is pinned by the codec tests instead
mavlink2: Any = _dialect

_MAVLINK1_MARKER = 0xFE
_IFLAG_SIGNED = 0x01
_UINT16_MAX = 0xFFFF


@dataclass(slots=True)
class MavlinkStats:
    """Counters of one codec. ``frames_ok`` counts CRC-valid frames, ``events`` what ``feed`` returned."""

    frames_ok: int = 0
    events: int = 0
    bad_prefix: int = 0  #: runs of bytes before a start marker (garbage, line noise)
    bad_crc: int = 0
    bad_frame: int = 0  #: wrong length, unknown incompat flags, unpack failures
    truncated: int = 0  #: a datagram ended inside a frame (datagram mode); the partial frame is discarded
    unknown_msg_id: int = 0  #: id not in the common dialect (its CRC cannot be checked)
    unsupported_type: int = 0  #: valid common message without an event class
    non_finite: int = 0  #: dropped for NaN/Inf in a field that must be finite
    decode_errors: int = 0  #: pymavlink or a converter raised anyway; data dropped
    signed_unverified: int = 0  #: signed frames accepted without verification (signing not configured)
    signature_rejected: int = 0  #: signing on: unsigned (not exempt), forged, replayed or too old
    signature_ok: int = 0  #: signing on: frames whose signature verified and were fresh
    unsigned_rejected: int = 0  #: signing on: unsigned frames of a message that must be signed
    bad_signature: int = 0  #: signing on: the signature does not match the key (forged, or another key)
    replayed: int = 0  #: signing on: a timestamp already seen, or a new stream older than a minute
    mavlink1_frames: int = 0
    rx_seq_lost: int = 0  #: frames missing according to each sender's sequence numbers
    frames_encoded: int = 0
    last_frame_ok_s: float | None = None  #: ``now_s`` of the last frame that produced an event


@dataclass
class SigningConfig:
    """MAVLink 2 signing on a link: incoming frames must verify (`SignatureChecker`, signature first),
    outgoing frames are signed. HEARTBEAT (0) and RADIO_STATUS (109) may arrive unsigned, as PX4 allows."""

    checker: SignatureChecker
    link_id: int = 0
    allow_unsigned: frozenset[int] = frozenset({0, 109})


class MavlinkCodec:
    """Sans-I/O MAVLink 2 codec for one link (h11-style: ``feed`` bytes in, ``encode`` events out).

    ``datagram=True`` (UDP): every ``feed`` is one whole datagram; an incomplete frame at its end is
    counted as ``truncated`` and discarded so it cannot swallow the next datagram. ``datagram=False``
    (TCP, serial): bytes of a partial frame are kept for the next ``feed``.

    Messages of the common dialect without an event class are counted in ``unsupported_type``; with
    ``emit_unknown=True`` they are also returned as :class:`UnknownMessage`.

    Unsigned links take the ordinary control-loop frames past pymavlink (`fast_path`: same events, same
    counters, same bytes); ``fast_path=False`` sends every frame through pymavlink (the reference the
    fast path is checked against, and the "before" of the benchmarks).
    """

    def __init__(self, system_id: int, component_id: int, *, datagram: bool = True,
                 emit_unknown: bool = False, signing: SigningConfig | None = None, fast_path: bool = True) -> None:
        for name, value in (("system_id", system_id), ("component_id", component_id)):
            if not isinstance(value, int) or not 1 <= value <= 255:
                raise ValueError(f"{name} must be an int in 1..255, got {value!r}")
        self.system_id = system_id
        self.component_id = component_id
        self._datagram = datagram
        self._emit_unknown = emit_unknown
        self._mav = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self._mav.robust_parsing = True
        self._signing = signing
        self._fast = fast_path and signing is None
        # outgoing frames are signed by a separate pymavlink object: the parser's object never holds the
        # key, so pymavlink's record-before-verify check never runs (SignatureChecker verifies instead)
        self._tx = self._mav
        if signing is not None:
            self._tx = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
            self._tx.signing.secret_key = signing.checker.key
            self._tx.signing.link_id = signing.link_id
            self._tx.signing.sign_outgoing = True
        self._tx_seq = 0
        self._rx_seq: dict[tuple[int, int], int] = {}
        self._stats = MavlinkStats()

    @property
    def stats(self) -> MavlinkStats:
        """A snapshot of the counters."""
        return replace(self._stats)

    @property
    def next_seq(self) -> int:
        """Sequence number the next encoded frame will carry (0..255, wraps)."""
        return self._tx_seq

    def feed(self, data: bytes, now_s: float) -> list[MavlinkEvent]:
        """Parse a datagram (or a chunk of a stream) into events, in wire order. Never raises on content."""
        events: list[MavlinkEvent] = []
        chunk = bytes(data)
        if self._fast and self._mav.buf_len() == 0:
            # the ordinary control-loop frames go past pymavlink; from the first frame that is not
            # ordinary (signed, unknown, damaged, cut off, garbage) on, pymavlink parses as always
            offset = self._feed_fast(chunk, now_s, events)
            if offset == len(chunk):
                return events
            chunk = chunk[offset:]
        while True:
            try:
                message = self._mav.parse_char(chunk)
            except Exception:  # noqa: BLE001 - robust_parsing should prevent this; wire input must not raise
                self._stats.decode_errors += 1
                self._discard_partial_frame()
                break
            chunk = b""
            if message is None:
                break
            event = self._accept(message, now_s)
            if event is not None:
                events.append(event)
        if self._datagram and self._mav.buf_len() > 0:
            self._stats.truncated += 1
            self._discard_partial_frame()
        return events

    def encode(self, event: MavlinkEvent, now_unix_s: float | None = None) -> bytes:
        """One MAVLink 2 frame with this codec's ids and the next sequence number. With signing, the
        frame is signed with the timestamp of ``now_unix_s`` (or one tick after the last one).

        Raises ValueError for an event that cannot be encoded (wrong vector length, value out of its
        wire range, too long param_id, UnknownMessage); TypeError for a non-event.
        """
        if not isinstance(event, MavlinkEvent):
            raise TypeError(f"not a MAVLink event: {type(event).__name__}")
        if self._fast:
            fast = _fast_path.ENCODERS.get(type(event))
            fast_frame = fast(event, self._tx_seq, self.system_id, self.component_id) if fast is not None else None
            if fast_frame is not None:
                self._tx_seq = (self._tx_seq + 1) % 256
                self._stats.frames_encoded += 1
                return fast_frame
        encoder = _ENCODERS.get(type(event))
        if encoder is None:
            raise ValueError(f"{type(event).__name__} cannot be encoded")
        try:
            message = encoder(event)
            self._tx.seq = self._tx_seq
            if self._signing is not None:
                stamp = timestamp_from_unix(now_unix_s) if now_unix_s is not None else 0
                self._tx.signing.timestamp = max(stamp, self._tx.signing.timestamp + 1)
                self._signing.checker.advance_clock(self._tx.signing.timestamp)
            frame: bytes = message.pack(self._tx)  # pymavlink is untyped; pack returns bytes
        except (struct.error, OverflowError, TypeError) as exc:
            raise ValueError(f"cannot encode {type(event).__name__}: {exc}") from exc
        self._tx_seq = (self._tx_seq + 1) % 256
        self._stats.frames_encoded += 1
        return frame

    # --- internals -------------------------------------------------------------------------------

    def _feed_fast(self, chunk: bytes, now_s: float, events: list[MavlinkEvent]) -> int:
        """Decode ordinary frames from the start of ``chunk`` (`fast_path`), with the counters `_accept`
        keeps; returns where the first frame it does not take begins."""
        stats = self._stats
        offset, end = 0, len(chunk)
        decode_frame, surely_finite = _fast_path.decode_frame, _fast_path.surely_finite
        while offset < end:
            frame = decode_frame(chunk, offset)
            if frame is None:
                break
            offset, seq, system, component, event = frame
            stats.frames_ok += 1
            self._track_sequence((system, component), seq)
            if not surely_finite(event) and non_finite_fields(event):
                stats.non_finite += 1
                continue
            stats.events += 1
            stats.last_frame_ok_s = now_s
            events.append(event)
        return offset

    def _discard_partial_frame(self) -> None:
        # pymavlink 2.4.50 keeps its receive state in these three attributes (see MAVLink.__init__).
        self._mav.buf = bytearray()
        self._mav.buf_index = 0
        self._mav.expected_length = mavlink2.HEADER_LEN_V1 + 2

    def _accept(self, message: Any, now_s: float) -> MavlinkEvent | None:
        stats = self._stats
        if isinstance(message, mavlink2.MAVLink_bad_data):
            reason = str(message.reason)
            if reason == "Bad prefix":
                stats.bad_prefix += 1
            elif "CRC" in reason:
                stats.bad_crc += 1
            else:
                stats.bad_frame += 1
            return None
        if isinstance(message, mavlink2.MAVLink_unknown):
            stats.unknown_msg_id += 1
            return None
        stats.frames_ok += 1
        source = (message.get_srcSystem(), message.get_srcComponent())
        self._track_sequence(source, message.get_seq())
        raw = message.get_msgbuf()
        if self._signing is not None:
            rejection = self._signing.checker.check(bytes(raw))
            exempt = rejection == "unsigned" and message.get_msgId() in self._signing.allow_unsigned
            if rejection is not None and not exempt:
                stats.signature_rejected += 1
                if rejection == "unsigned":
                    stats.unsigned_rejected += 1
                elif rejection == "bad signature":
                    stats.bad_signature += 1
                else:
                    stats.replayed += 1
                return None
            if rejection is None:
                stats.signature_ok += 1
        if raw[0] == _MAVLINK1_MARKER:
            stats.mavlink1_frames += 1
        elif raw[2] & _IFLAG_SIGNED and self._signing is None:
            stats.signed_unverified += 1
        decoder = _DECODERS.get(message.get_msgId())
        if decoder is None:
            stats.unsupported_type += 1
            if not self._emit_unknown:
                return None
            event: MavlinkEvent = UnknownMessage(msg_id=message.get_msgId(), name=message.get_type(),
                                                 source_system=source[0], source_component=source[1])
        else:
            try:
                event = decoder(message, source[0], source[1])
            except Exception:  # noqa: BLE001 - a converter bug must not take the link down
                stats.decode_errors += 1
                return None
            if non_finite_fields(event):
                stats.non_finite += 1
                return None
        stats.events += 1
        stats.last_frame_ok_s = now_s
        return event

    def _track_sequence(self, source: tuple[int, int], seq: int) -> None:
        last = self._rx_seq.get(source)
        if last is not None:
            self._stats.rx_seq_lost += (seq - last - 1) % 256
        self._rx_seq[source] = seq


def addressed_to_us(event: MavlinkEvent, system_id: int, component_id: int) -> bool:
    """False if the event targets another system or component (target 0 = broadcast).

    Events without target fields (telemetry, HEARTBEAT, …) are for everyone. MANUAL_CONTROL has
    ``target`` (system only).
    """
    target_system = event.target if isinstance(event, ManualControl) else getattr(event, "target_system", None)
    if target_system not in (None, 0, system_id):
        return False
    target_component = getattr(event, "target_component", None)
    return target_component in (None, 0, component_id)


# --- non-finite policy ---------------------------------------------------------------------------

def _exempt(event: MavlinkEvent, name: str, index: int | None, value: float) -> bool:
    """Where NaN/Inf is allowed: ignored setpoint fields, "unused"/"unknown" NaNs of the spec."""
    if isinstance(event, SetPositionTargetLocalNed):
        mask = event.type_mask
        bit = {"position_m": PositionTargetTypemask.X_IGNORE, "velocity_m_s": PositionTargetTypemask.VX_IGNORE,
               "acceleration_m_s2": PositionTargetTypemask.AX_IGNORE, "yaw_rad": PositionTargetTypemask.YAW_IGNORE,
               "yaw_rate_rad_s": PositionTargetTypemask.YAW_RATE_IGNORE}[name]
        return bool(mask & (bit << (index or 0)))
    if isinstance(event, SetAttitudeTarget):
        mask = event.type_mask
        if name == "q":
            return bool(mask & AttitudeTargetTypemask.ATTITUDE_IGNORE)
        if name == "thrust":
            return bool(mask & AttitudeTargetTypemask.THROTTLE_IGNORE)
        return bool(mask & (AttitudeTargetTypemask.BODY_ROLL_RATE_IGNORE << (index or 0)))
    nan_means_unused = {
        CommandLong: ("params",), CommandInt: ("params", "z"), Odometry: ("pose_covariance", "velocity_covariance"),
        HomePosition: ("q", "approach_m"), ActuatorOutputStatus: ("actuator",),
    }
    if name in nan_means_unused.get(type(event), ()):
        return math.isnan(value)
    # PARAM_* values may carry int32 bit patterns (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE).
    return isinstance(event, (ParamValue, ParamSet)) and name == "value"


_FIELD_NAMES: dict[type, tuple[str, ...]] = {}


def non_finite_fields(event: MavlinkEvent) -> list[str]:
    """Names (``field`` or ``field[i]``) of float fields holding NaN/Inf where the spec does not allow it.

    Allowed: SET_POSITION_TARGET_LOCAL_NED / SET_ATTITUDE_TARGET fields whose ignore bit is set (incl.
    MAVSDK's q = 0 with attitude-ignore), NaN in COMMAND_LONG/COMMAND_INT params (= unused), ODOMETRY
    covariances, HOME_POSITION q/approach, ACTUATOR_OUTPUT_STATUS values, PARAM_* values (bytewise ints).
    """
    bad: list[str] = []
    names = _FIELD_NAMES.get(type(event))
    if names is None:
        names = _FIELD_NAMES[type(event)] = tuple(f.name for f in fields(event))
    for name in names:
        value = getattr(event, name)
        if isinstance(value, float):
            if not math.isfinite(value) and not _exempt(event, name, None, value):
                bad.append(name)
        elif isinstance(value, tuple):
            # a finite sum proves every float finite (any NaN/Inf makes the sum non-finite); only
            # the rare non-finite case pays for the per-item walk
            try:
                if math.isfinite(sum(value)):
                    continue
            except TypeError:
                pass
            for i, item in enumerate(value):
                if isinstance(item, float) and not math.isfinite(item) and not _exempt(event, name, i, item):
                    bad.append(f"{name}[{i}]")
    return bad


# --- decoders: pymavlink message -> event --------------------------------------------------------

def _f(values: Any) -> tuple[float, ...]:
    return tuple(float(v) for v in values)


# fixed-size vectors: pymavlink's float[N] fields always carry their declared N values
def _f3(values: Any) -> Vec3:
    x, y, z = values
    return float(x), float(y), float(z)


def _f4(values: Any) -> tuple[float, float, float, float]:
    a, b, c, d = values
    return float(a), float(b), float(c), float(d)


def _text(value: Any) -> str:
    """pymavlink hands char[] fields over as str (NUL-terminated, ASCII with replacement)."""
    if isinstance(value, (bytes, bytearray)):
        value = bytes(value).split(b"\x00", 1)[0].decode("ascii", "replace")
    return str(value).split("\x00", 1)[0]


Decoder = Callable[[Any, int, int], MavlinkEvent]


def _d_heartbeat(m: Any, s: int, c: int) -> MavlinkEvent:
    return Heartbeat(type=m.type, autopilot=m.autopilot, base_mode=m.base_mode, custom_mode=m.custom_mode,
                     system_status=m.system_status, mavlink_version=m.mavlink_version,
                     source_system=s, source_component=c)


def _d_sys_status(m: Any, s: int, c: int) -> MavlinkEvent:
    return SysStatus(
        sensors_present=m.onboard_control_sensors_present, sensors_enabled=m.onboard_control_sensors_enabled,
        sensors_health=m.onboard_control_sensors_health, load_permille=m.load,
        battery_voltage_v=None if m.voltage_battery == _UINT16_MAX else m.voltage_battery / 1000.0,
        battery_current_a=None if m.current_battery == -1 else m.current_battery / 100.0,
        battery_remaining_pct=None if m.battery_remaining == -1 else m.battery_remaining,
        drop_rate_comm_cpct=m.drop_rate_comm, errors_comm=m.errors_comm,
        errors_count=(m.errors_count1, m.errors_count2, m.errors_count3, m.errors_count4),
        sensors_present_extended=m.onboard_control_sensors_present_extended,
        sensors_enabled_extended=m.onboard_control_sensors_enabled_extended,
        sensors_health_extended=m.onboard_control_sensors_health_extended,
        source_system=s, source_component=c)


def _d_ping(m: Any, s: int, c: int) -> MavlinkEvent:
    return Ping(time_usec=m.time_usec, seq=m.seq, target_system=m.target_system,
                target_component=m.target_component, source_system=s, source_component=c)


def _d_param_request_read(m: Any, s: int, c: int) -> MavlinkEvent:
    return ParamRequestRead(param_id=_text(m.param_id), param_index=m.param_index, target_system=m.target_system,
                            target_component=m.target_component, source_system=s, source_component=c)


def _d_param_request_list(m: Any, s: int, c: int) -> MavlinkEvent:
    return ParamRequestList(target_system=m.target_system, target_component=m.target_component,
                            source_system=s, source_component=c)


def _d_param_value(m: Any, s: int, c: int) -> MavlinkEvent:
    return ParamValue(param_id=_text(m.param_id), value=float(m.param_value), param_type=m.param_type,
                      param_count=m.param_count, param_index=m.param_index, source_system=s, source_component=c)


def _d_param_set(m: Any, s: int, c: int) -> MavlinkEvent:
    return ParamSet(param_id=_text(m.param_id), value=float(m.param_value), param_type=m.param_type,
                    target_system=m.target_system, target_component=m.target_component,
                    source_system=s, source_component=c)


def _d_attitude(m: Any, s: int, c: int) -> MavlinkEvent:
    return Attitude(time_boot_ms=m.time_boot_ms, roll_rad=float(m.roll), pitch_rad=float(m.pitch),
                    yaw_rad=float(m.yaw), body_rates_rad_s=_f3((m.rollspeed, m.pitchspeed, m.yawspeed)),
                    source_system=s, source_component=c)


def _d_attitude_quaternion(m: Any, s: int, c: int) -> MavlinkEvent:
    return AttitudeQuaternion(time_boot_ms=m.time_boot_ms, q=_f4((m.q1, m.q2, m.q3, m.q4)),
                              body_rates_rad_s=_f3((m.rollspeed, m.pitchspeed, m.yawspeed)),
                              repr_offset_q=_f4(m.repr_offset_q), source_system=s, source_component=c)


def _d_local_position_ned(m: Any, s: int, c: int) -> MavlinkEvent:
    return LocalPositionNed(time_boot_ms=m.time_boot_ms, position_m=_f3((m.x, m.y, m.z)),
                            velocity_m_s=_f3((m.vx, m.vy, m.vz)), source_system=s, source_component=c)


def _d_manual_control(m: Any, s: int, c: int) -> MavlinkEvent:
    return ManualControl(target=m.target, x=m.x, y=m.y, z=m.z, r=m.r, buttons=m.buttons, buttons2=m.buttons2,
                         enabled_extensions=m.enabled_extensions, s=m.s, t=m.t,
                         aux=(m.aux1, m.aux2, m.aux3, m.aux4, m.aux5, m.aux6), source_system=s, source_component=c)


def _d_command_int(m: Any, s: int, c: int) -> MavlinkEvent:
    return CommandInt(command=m.command, frame=m.frame, current=m.current, autocontinue=m.autocontinue,
                      params=_f4((m.param1, m.param2, m.param3, m.param4)), x=m.x, y=m.y, z=float(m.z),
                      target_system=m.target_system, target_component=m.target_component,
                      source_system=s, source_component=c)


def _d_command_long(m: Any, s: int, c: int) -> MavlinkEvent:
    return CommandLong(command=m.command, confirmation=m.confirmation,
                       params=(float(m.param1), float(m.param2), float(m.param3), float(m.param4),
                               float(m.param5), float(m.param6), float(m.param7)),
                       target_system=m.target_system, target_component=m.target_component,
                       source_system=s, source_component=c)


def _d_command_ack(m: Any, s: int, c: int) -> MavlinkEvent:
    return CommandAck(command=m.command, result=m.result, progress=m.progress, result_param2=m.result_param2,
                      target_system=m.target_system, target_component=m.target_component,
                      source_system=s, source_component=c)


def _d_set_attitude_target(m: Any, s: int, c: int) -> MavlinkEvent:
    return SetAttitudeTarget(time_boot_ms=m.time_boot_ms, type_mask=m.type_mask, q=_f4(m.q),
                             body_rates_rad_s=_f3((m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate)),
                             thrust=float(m.thrust), target_system=m.target_system,
                             target_component=m.target_component, source_system=s, source_component=c)


def _d_set_position_target_local_ned(m: Any, s: int, c: int) -> MavlinkEvent:
    return SetPositionTargetLocalNed(
        time_boot_ms=m.time_boot_ms, coordinate_frame=m.coordinate_frame, type_mask=m.type_mask,
        position_m=_f3((m.x, m.y, m.z)), velocity_m_s=_f3((m.vx, m.vy, m.vz)),
        acceleration_m_s2=_f3((m.afx, m.afy, m.afz)), yaw_rad=float(m.yaw), yaw_rate_rad_s=float(m.yaw_rate),
        target_system=m.target_system, target_component=m.target_component, source_system=s, source_component=c)


def _d_hil_actuator_controls(m: Any, s: int, c: int) -> MavlinkEvent:
    return HilActuatorControls(time_usec=m.time_usec, controls=_f(m.controls), mode=m.mode, flags=m.flags,
                               source_system=s, source_component=c)


def _d_file_transfer_protocol(m: Any, s: int, c: int) -> MavlinkEvent:
    return FileTransferProtocol(target_network=m.target_network, target_system=m.target_system,
                                target_component=m.target_component, payload=bytes(m.payload),
                                source_system=s, source_component=c)


def _d_mission_request_list(m: Any, s: int, c: int) -> MavlinkEvent:
    return MissionRequestList(target_system=m.target_system, target_component=m.target_component,
                              mission_type=m.mission_type, source_system=s, source_component=c)


def _d_mission_count(m: Any, s: int, c: int) -> MavlinkEvent:
    return MissionCount(target_system=m.target_system, target_component=m.target_component, count=m.count,
                        mission_type=m.mission_type, source_system=s, source_component=c)


def _d_mission_clear_all(m: Any, s: int, c: int) -> MavlinkEvent:
    return MissionClearAll(target_system=m.target_system, target_component=m.target_component,
                           mission_type=m.mission_type, source_system=s, source_component=c)


def _d_mission_ack(m: Any, s: int, c: int) -> MavlinkEvent:
    return MissionAck(target_system=m.target_system, target_component=m.target_component, type=m.type,
                      mission_type=m.mission_type, source_system=s, source_component=c)


def _d_extended_sys_state(m: Any, s: int, c: int) -> MavlinkEvent:
    return ExtendedSysState(vtol_state=m.vtol_state, landed_state=m.landed_state, source_system=s,
                            source_component=c)


def _d_set_mode(m: Any, s: int, c: int) -> MavlinkEvent:
    return SetMode(target_system=m.target_system, base_mode=m.base_mode, custom_mode=m.custom_mode, source_system=s,
                   source_component=c)


def _d_request_data_stream(m: Any, s: int, c: int) -> MavlinkEvent:
    return RequestDataStream(target_system=m.target_system, target_component=m.target_component,
                             req_stream_id=m.req_stream_id, req_message_rate=m.req_message_rate,
                             start_stop=m.start_stop, source_system=s, source_component=c)


def _d_battery_status(m: Any, s: int, c: int) -> MavlinkEvent:
    return BatteryStatus(id=m.id, battery_function=m.battery_function, type=m.type, temperature=m.temperature,
                         voltages=tuple(m.voltages), current_battery=m.current_battery,
                         current_consumed=m.current_consumed, energy_consumed=m.energy_consumed,
                         battery_remaining=m.battery_remaining, time_remaining=m.time_remaining,
                         charge_state=m.charge_state, voltages_ext=tuple(m.voltages_ext), mode=m.mode,
                         fault_bitmask=m.fault_bitmask, source_system=s, source_component=c)


def _d_timesync(m: Any, s: int, c: int) -> MavlinkEvent:
    return Timesync(tc1_ns=m.tc1, ts1_ns=m.ts1, source_system=s, source_component=c)


def _d_control_status(m: Any, s: int, c: int) -> MavlinkEvent:
    return ControlStatus(flags=m.flags, gcs_main=m.gcs_main, gcs_secondary=tuple(m.gcs_secondary), source_system=s,
                         source_component=c)


def _d_protocol_version(m: Any, s: int, c: int) -> MavlinkEvent:
    return ProtocolVersion(version=m.version, min_version=m.min_version, max_version=m.max_version,
                           spec_version_hash=bytes(m.spec_version_hash),
                           library_version_hash=bytes(m.library_version_hash), source_system=s, source_component=c)


def _d_autopilot_version(m: Any, s: int, c: int) -> MavlinkEvent:
    return AutopilotVersion(
        capabilities=m.capabilities, flight_sw_version=m.flight_sw_version,
        middleware_sw_version=m.middleware_sw_version, os_sw_version=m.os_sw_version,
        board_version=m.board_version, flight_custom_version=bytes(m.flight_custom_version),
        middleware_custom_version=bytes(m.middleware_custom_version), os_custom_version=bytes(m.os_custom_version),
        vendor_id=m.vendor_id, product_id=m.product_id, uid=m.uid, uid2=bytes(m.uid2),
        source_system=s, source_component=c)


def _d_global_position_int(m: Any, s: int, c: int) -> MavlinkEvent:
    return GlobalPositionInt(time_boot_ms=m.time_boot_ms, latitude_deg=m.lat / 1e7, longitude_deg=m.lon / 1e7,
                             altitude_m=m.alt / 1e3, relative_altitude_m=m.relative_alt / 1e3,
                             velocity_m_s=(m.vx / 100, m.vy / 100, m.vz / 100),
                             heading_deg=None if m.hdg == _UINT16_MAX else m.hdg / 100,
                             source_system=s, source_component=c)


def _d_home_position(m: Any, s: int, c: int) -> MavlinkEvent:
    return HomePosition(latitude_deg=m.latitude / 1e7, longitude_deg=m.longitude / 1e7, altitude_m=m.altitude / 1e3,
                        position_m=_f3((m.x, m.y, m.z)), q=_f4(m.q),
                        approach_m=_f3((m.approach_x, m.approach_y, m.approach_z)), time_usec=m.time_usec,
                        source_system=s, source_component=c)


def _d_statustext(m: Any, s: int, c: int) -> MavlinkEvent:
    return StatusText(severity=m.severity, text=_text(m.text), id=m.id, chunk_seq=m.chunk_seq,
                      source_system=s, source_component=c)


def _d_odometry(m: Any, s: int, c: int) -> MavlinkEvent:
    return Odometry(time_usec=m.time_usec, frame_id=m.frame_id, child_frame_id=m.child_frame_id,
                    position_m=_f3((m.x, m.y, m.z)), q=_f4(m.q), velocity_m_s=_f3((m.vx, m.vy, m.vz)),
                    angular_velocity_rad_s=_f3((m.rollspeed, m.pitchspeed, m.yawspeed)),
                    pose_covariance=_f(m.pose_covariance), velocity_covariance=_f(m.velocity_covariance),
                    reset_counter=m.reset_counter, estimator_type=m.estimator_type, quality_pct=m.quality,
                    source_system=s, source_component=c)


def _d_actuator_output_status(m: Any, s: int, c: int) -> MavlinkEvent:
    return ActuatorOutputStatus(time_usec=m.time_usec, active=m.active, actuator=_f(m.actuator),
                                source_system=s, source_component=c)


_DECODERS: dict[int, Decoder] = {
    mavlink2.MAVLINK_MSG_ID_HEARTBEAT: _d_heartbeat,
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS: _d_sys_status,
    mavlink2.MAVLINK_MSG_ID_PING: _d_ping,
    mavlink2.MAVLINK_MSG_ID_PARAM_REQUEST_READ: _d_param_request_read,
    mavlink2.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: _d_param_request_list,
    mavlink2.MAVLINK_MSG_ID_PARAM_VALUE: _d_param_value,
    mavlink2.MAVLINK_MSG_ID_PARAM_SET: _d_param_set,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE: _d_attitude,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: _d_attitude_quaternion,
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: _d_local_position_ned,
    mavlink2.MAVLINK_MSG_ID_MANUAL_CONTROL: _d_manual_control,
    mavlink2.MAVLINK_MSG_ID_COMMAND_INT: _d_command_int,
    mavlink2.MAVLINK_MSG_ID_COMMAND_LONG: _d_command_long,
    mavlink2.MAVLINK_MSG_ID_COMMAND_ACK: _d_command_ack,
    mavlink2.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: _d_set_attitude_target,
    mavlink2.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: _d_set_position_target_local_ned,
    mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS: _d_hil_actuator_controls,
    mavlink2.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: _d_file_transfer_protocol,
    mavlink2.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: _d_mission_request_list,
    mavlink2.MAVLINK_MSG_ID_MISSION_COUNT: _d_mission_count,
    mavlink2.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: _d_mission_clear_all,
    mavlink2.MAVLINK_MSG_ID_MISSION_ACK: _d_mission_ack,
    mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: _d_extended_sys_state,
    mavlink2.MAVLINK_MSG_ID_TIMESYNC: _d_timesync,
    mavlink2.MAVLINK_MSG_ID_SET_MODE: _d_set_mode,
    mavlink2.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: _d_request_data_stream,
    mavlink2.MAVLINK_MSG_ID_BATTERY_STATUS: _d_battery_status,
    mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION: _d_autopilot_version,
    mavlink2.MAVLINK_MSG_ID_PROTOCOL_VERSION: _d_protocol_version,
    mavlink2.MAVLINK_MSG_ID_CONTROL_STATUS: _d_control_status,
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: _d_global_position_int,
    mavlink2.MAVLINK_MSG_ID_HOME_POSITION: _d_home_position,
    mavlink2.MAVLINK_MSG_ID_STATUSTEXT: _d_statustext,
    mavlink2.MAVLINK_MSG_ID_ODOMETRY: _d_odometry,
    mavlink2.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: _d_actuator_output_status,
}


# --- encoders: event -> pymavlink message --------------------------------------------------------

def _vec(event: MavlinkEvent, name: str, n: int) -> list[float]:
    value = getattr(event, name)
    if not isinstance(value, (tuple, list)) or len(value) != n:
        raise ValueError(f"{type(event).__name__}.{name} must be a sequence of {n} numbers, got {value!r}")
    return [float(v) for v in value]


def _ints(event: MavlinkEvent, name: str, n: int) -> list[int]:
    value = getattr(event, name)
    if not isinstance(value, (tuple, list)) or len(value) != n:
        raise ValueError(f"{type(event).__name__}.{name} must be a sequence of {n} ints, got {value!r}")
    return [int(v) for v in value]


def _fixed_bytes(event: MavlinkEvent, name: str, n: int) -> list[int]:
    value = bytes(getattr(event, name))
    if len(value) > n:
        raise ValueError(f"{type(event).__name__}.{name} is {len(value)} bytes, at most {n} fit")
    return list(value.ljust(n, b"\x00"))


def _param_id(event: ParamSet | ParamValue | ParamRequestRead) -> bytes:
    try:
        raw = event.param_id.encode("ascii")
    except UnicodeEncodeError as exc:
        raise ValueError(f"param_id {event.param_id!r} is not ASCII") from exc
    if len(raw) > PARAM_ID_LEN:
        raise ValueError(f"param_id {event.param_id!r} is {len(raw)} bytes, at most {PARAM_ID_LEN} fit")
    return raw


def _round_int(value: float, scale: float, name: str) -> int:
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return round(value * scale)


def _e_sys_status(e: SysStatus) -> Any:
    voltage = _UINT16_MAX if e.battery_voltage_v is None else _round_int(e.battery_voltage_v, 1e3, "battery_voltage_v")
    current = -1 if e.battery_current_a is None else _round_int(e.battery_current_a, 1e2, "battery_current_a")
    remaining = -1 if e.battery_remaining_pct is None else e.battery_remaining_pct
    errors = _ints(e, "errors_count", 4)
    return mavlink2.MAVLink_sys_status_message(
        e.sensors_present, e.sensors_enabled, e.sensors_health, e.load_permille, voltage, current, remaining,
        e.drop_rate_comm_cpct, e.errors_comm, *errors, e.sensors_present_extended, e.sensors_enabled_extended,
        e.sensors_health_extended)


def _e_attitude(e: Attitude) -> Any:
    return mavlink2.MAVLink_attitude_message(e.time_boot_ms, e.roll_rad, e.pitch_rad, e.yaw_rad,
                                             *_vec(e, "body_rates_rad_s", 3))


def _e_attitude_quaternion(e: AttitudeQuaternion) -> Any:
    return mavlink2.MAVLink_attitude_quaternion_message(e.time_boot_ms, *_vec(e, "q", 4),
                                                        *_vec(e, "body_rates_rad_s", 3), _vec(e, "repr_offset_q", 4))


def _e_manual_control(e: ManualControl) -> Any:
    return mavlink2.MAVLink_manual_control_message(e.target, e.x, e.y, e.z, e.r, e.buttons, e.buttons2,
                                                   e.enabled_extensions, e.s, e.t, *_ints(e, "aux", 6))


def _e_statustext(e: StatusText) -> Any:
    raw = e.text.encode("ascii", "replace")[:STATUSTEXT_LEN]
    return mavlink2.MAVLink_statustext_message(e.severity, raw, e.id, e.chunk_seq)


def _e_file_transfer_protocol(e: FileTransferProtocol) -> Any:
    return mavlink2.MAVLink_file_transfer_protocol_message(e.target_network, e.target_system, e.target_component,
                                                           _fixed_bytes(e, "payload", FTP_PAYLOAD_LEN))


def _e_global_position_int(e: GlobalPositionInt) -> Any:
    vx, vy, vz = (_round_int(v, 100, "velocity_m_s") for v in _vec(e, "velocity_m_s", 3))
    if not all(-0x8000 <= v <= 0x7FFF for v in (vx, vy, vz)):
        raise ValueError(f"GlobalPositionInt.velocity_m_s {e.velocity_m_s} does not fit int16 cm/s")
    heading = _UINT16_MAX if e.heading_deg is None else _round_int(e.heading_deg, 100, "heading_deg") % 36000
    return mavlink2.MAVLink_global_position_int_message(
        e.time_boot_ms, _round_int(e.latitude_deg, 1e7, "latitude_deg"),
        _round_int(e.longitude_deg, 1e7, "longitude_deg"),
        _round_int(e.altitude_m, 1e3, "altitude_m"), _round_int(e.relative_altitude_m, 1e3, "relative_altitude_m"),
        vx, vy, vz, heading)


def _e_home_position(e: HomePosition) -> Any:
    return mavlink2.MAVLink_home_position_message(
        _round_int(e.latitude_deg, 1e7, "latitude_deg"), _round_int(e.longitude_deg, 1e7, "longitude_deg"),
        _round_int(e.altitude_m, 1e3, "altitude_m"), *_vec(e, "position_m", 3), _vec(e, "q", 4),
        *_vec(e, "approach_m", 3), e.time_usec)


def _e_odometry(e: Odometry) -> Any:
    return mavlink2.MAVLink_odometry_message(
        e.time_usec, e.frame_id, e.child_frame_id, *_vec(e, "position_m", 3), _vec(e, "q", 4),
        *_vec(e, "velocity_m_s", 3), *_vec(e, "angular_velocity_rad_s", 3), _vec(e, "pose_covariance", 21),
        _vec(e, "velocity_covariance", 21), e.reset_counter, e.estimator_type, e.quality_pct)


_ENCODERS: dict[type, Callable[[Any], Any]] = {
    Heartbeat: lambda e: mavlink2.MAVLink_heartbeat_message(e.type, e.autopilot, e.base_mode, e.custom_mode,
                                                            e.system_status, e.mavlink_version),
    SysStatus: _e_sys_status,
    Ping: lambda e: mavlink2.MAVLink_ping_message(e.time_usec, e.seq, e.target_system, e.target_component),
    ParamRequestRead: lambda e: mavlink2.MAVLink_param_request_read_message(
        e.target_system, e.target_component, _param_id(e), e.param_index),
    ParamRequestList: lambda e: mavlink2.MAVLink_param_request_list_message(e.target_system, e.target_component),
    ParamValue: lambda e: mavlink2.MAVLink_param_value_message(_param_id(e), e.value, e.param_type, e.param_count,
                                                               e.param_index),
    ParamSet: lambda e: mavlink2.MAVLink_param_set_message(e.target_system, e.target_component, _param_id(e),
                                                           e.value, e.param_type),
    Attitude: _e_attitude,
    AttitudeQuaternion: _e_attitude_quaternion,
    LocalPositionNed: lambda e: mavlink2.MAVLink_local_position_ned_message(
        e.time_boot_ms, *_vec(e, "position_m", 3), *_vec(e, "velocity_m_s", 3)),
    ManualControl: _e_manual_control,
    CommandInt: lambda e: mavlink2.MAVLink_command_int_message(
        e.target_system, e.target_component, e.frame, e.command, e.current, e.autocontinue, *_vec(e, "params", 4),
        e.x, e.y, e.z),
    CommandLong: lambda e: mavlink2.MAVLink_command_long_message(
        e.target_system, e.target_component, e.command, e.confirmation, *_vec(e, "params", 7)),
    CommandAck: lambda e: mavlink2.MAVLink_command_ack_message(e.command, e.result, e.progress, e.result_param2,
                                                               e.target_system, e.target_component),
    SetAttitudeTarget: lambda e: mavlink2.MAVLink_set_attitude_target_message(
        e.time_boot_ms, e.target_system, e.target_component, e.type_mask, _vec(e, "q", 4),
        *_vec(e, "body_rates_rad_s", 3), e.thrust),
    SetPositionTargetLocalNed: lambda e: mavlink2.MAVLink_set_position_target_local_ned_message(
        e.time_boot_ms, e.target_system, e.target_component, e.coordinate_frame, e.type_mask,
        *_vec(e, "position_m", 3), *_vec(e, "velocity_m_s", 3), *_vec(e, "acceleration_m_s2", 3), e.yaw_rad,
        e.yaw_rate_rad_s),
    HilActuatorControls: lambda e: mavlink2.MAVLink_hil_actuator_controls_message(
        e.time_usec, _vec(e, "controls", HIL_CHANNELS), e.mode, e.flags),
    FileTransferProtocol: _e_file_transfer_protocol,
    MissionRequestList: lambda e: mavlink2.MAVLink_mission_request_list_message(
        e.target_system, e.target_component, e.mission_type),
    MissionCount: lambda e: mavlink2.MAVLink_mission_count_message(e.target_system, e.target_component, e.count,
                                                                   e.mission_type),
    MissionClearAll: lambda e: mavlink2.MAVLink_mission_clear_all_message(e.target_system, e.target_component,
                                                                          e.mission_type),
    MissionAck: lambda e: mavlink2.MAVLink_mission_ack_message(e.target_system, e.target_component, e.type,
                                                               e.mission_type),
    ExtendedSysState: lambda e: mavlink2.MAVLink_extended_sys_state_message(e.vtol_state, e.landed_state),
    Timesync: lambda e: mavlink2.MAVLink_timesync_message(e.tc1_ns, e.ts1_ns),
    SetMode: lambda e: mavlink2.MAVLink_set_mode_message(e.target_system, e.base_mode, e.custom_mode),
    RequestDataStream: lambda e: mavlink2.MAVLink_request_data_stream_message(
        e.target_system, e.target_component, e.req_stream_id, e.req_message_rate, e.start_stop),
    BatteryStatus: lambda e: mavlink2.MAVLink_battery_status_message(
        e.id, e.battery_function, e.type, e.temperature, _ints(e, "voltages", 10), e.current_battery,
        e.current_consumed, e.energy_consumed, e.battery_remaining, e.time_remaining, e.charge_state,
        _ints(e, "voltages_ext", 4), e.mode, e.fault_bitmask),
    AutopilotVersion: lambda e: mavlink2.MAVLink_autopilot_version_message(
        e.capabilities, e.flight_sw_version, e.middleware_sw_version, e.os_sw_version, e.board_version,
        _fixed_bytes(e, "flight_custom_version", 8), _fixed_bytes(e, "middleware_custom_version", 8),
        _fixed_bytes(e, "os_custom_version", 8), e.vendor_id, e.product_id, e.uid, _fixed_bytes(e, "uid2", 18)),
    GlobalPositionInt: _e_global_position_int,
    HomePosition: _e_home_position,
    ControlStatus: lambda e: mavlink2.MAVLink_control_status_message(e.flags, e.gcs_main,
                                                                     _ints(e, "gcs_secondary", 10)),
    ProtocolVersion: lambda e: mavlink2.MAVLink_protocol_version_message(
        e.version, e.min_version, e.max_version, _fixed_bytes(e, "spec_version_hash", 8),
        _fixed_bytes(e, "library_version_hash", 8)),
    StatusText: _e_statustext,
    Odometry: _e_odometry,
    ActuatorOutputStatus: lambda e: mavlink2.MAVLink_actuator_output_status_message(
        e.time_usec, e.active, _vec(e, "actuator", 32)),
}
