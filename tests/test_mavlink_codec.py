"""MavlinkCodec: round trips, a GCS ↔ vehicle pair in memory, garbage, non-finite policy, FTP NAK."""

from __future__ import annotations

import dataclasses
import inspect
import math
import struct

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink import mavftp_op
from pymavlink.dialects.v20 import common as pymav

from protocols.mavlink import (
    AttitudeTargetTypemask,
    FtpError,
    FtpOpcode,
    FtpPacket,
    ManualControlExtension,
    MavFrame,
    MavlinkCodec,
    PositionTargetTypemask,
    addressed_to_us,
    body_rates_from_attitude_target,
    ftp_is_request,
    ftp_nak,
    non_finite_fields,
    statustext_chunks,
)
from protocols.mavlink import events as ev

GCS_IDS = (255, 190)
VEHICLE_IDS = (1, 1)
FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# --- strategies: finite values that survive the wire exactly (float32, integer ranges) ----------

f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
u8, u16, u32 = st.integers(0, 0xFF), st.integers(0, 0xFFFF), st.integers(0, 0xFFFF_FFFF)
u64 = st.integers(0, 2**64 - 1)
i8, i16, i32 = st.integers(-128, 127), st.integers(-32768, 32767), st.integers(-(2**31), 2**31 - 1)
i64 = st.integers(-(2**63), 2**63 - 1)
ascii_50 = st.text(alphabet=st.characters(min_codepoint=1, max_codepoint=127), max_size=50)
param_id = st.text(alphabet=st.characters(min_codepoint=33, max_codepoint=126), min_size=1, max_size=16)


def vec(n: int) -> st.SearchStrategy[tuple[float, ...]]:
    return st.tuples(*[f32] * n)


def scaled(ints: st.SearchStrategy[int], scale: float) -> st.SearchStrategy[float]:
    return ints.map(lambda i: i / scale)


STRATEGIES: dict[type, st.SearchStrategy[ev.MavlinkEvent]] = {
    ev.Heartbeat: st.builds(ev.Heartbeat, type=u8, autopilot=u8, base_mode=u8, custom_mode=u32,
                            system_status=u8, mavlink_version=u8),
    ev.SysStatus: st.builds(
        ev.SysStatus, sensors_present=u32, sensors_enabled=u32, sensors_health=u32, load_permille=u16,
        battery_voltage_v=st.none() | scaled(st.integers(0, 0xFFFE), 1e3),
        battery_current_a=st.none() | scaled(i16.filter(lambda i: i != -1), 1e2),
        battery_remaining_pct=st.none() | i8.filter(lambda i: i != -1), drop_rate_comm_cpct=u16,
        errors_comm=u16, errors_count=st.tuples(u16, u16, u16, u16), sensors_present_extended=u32,
        sensors_enabled_extended=u32, sensors_health_extended=u32),
    ev.Ping: st.builds(ev.Ping, time_usec=u64, seq=u32, target_system=u8, target_component=u8),
    ev.ParamRequestRead: st.builds(ev.ParamRequestRead, param_id=param_id, param_index=i16, target_system=u8,
                                   target_component=u8),
    ev.ParamRequestList: st.builds(ev.ParamRequestList, target_system=u8, target_component=u8),
    ev.ParamValue: st.builds(ev.ParamValue, param_id=param_id, value=f32, param_type=u8, param_count=u16,
                             param_index=u16),
    ev.ParamSet: st.builds(ev.ParamSet, param_id=param_id, value=f32, param_type=u8, target_system=u8,
                           target_component=u8),
    ev.Attitude: st.builds(ev.Attitude, time_boot_ms=u32, roll_rad=f32, pitch_rad=f32, yaw_rad=f32,
                           body_rates_rad_s=vec(3)),
    ev.AttitudeQuaternion: st.builds(ev.AttitudeQuaternion, time_boot_ms=u32, q=vec(4), body_rates_rad_s=vec(3),
                                     repr_offset_q=vec(4)),
    ev.LocalPositionNed: st.builds(ev.LocalPositionNed, time_boot_ms=u32, position_m=vec(3), velocity_m_s=vec(3)),
    ev.ManualControl: st.builds(ev.ManualControl, target=u8, x=i16, y=i16, z=i16, r=i16, buttons=u16,
                                buttons2=u16, enabled_extensions=u8, s=i16, t=i16, aux=st.tuples(*[i16] * 6)),
    ev.CommandInt: st.builds(ev.CommandInt, command=u16, frame=u8, current=u8, autocontinue=u8, params=vec(4),
                             x=i32, y=i32, z=f32, target_system=u8, target_component=u8),
    ev.CommandLong: st.builds(ev.CommandLong, command=u16, confirmation=u8, params=vec(7), target_system=u8,
                              target_component=u8),
    ev.CommandAck: st.builds(ev.CommandAck, command=u16, result=u8, progress=u8, result_param2=i32,
                             target_system=u8, target_component=u8),
    ev.SetAttitudeTarget: st.builds(ev.SetAttitudeTarget, time_boot_ms=u32, type_mask=u8, q=vec(4),
                                    body_rates_rad_s=vec(3), thrust=f32, target_system=u8, target_component=u8),
    ev.SetPositionTargetLocalNed: st.builds(
        ev.SetPositionTargetLocalNed, time_boot_ms=u32, coordinate_frame=u8, type_mask=u16, position_m=vec(3),
        velocity_m_s=vec(3), acceleration_m_s2=vec(3), yaw_rad=f32, yaw_rate_rad_s=f32, target_system=u8,
        target_component=u8),
    ev.HilActuatorControls: st.builds(ev.HilActuatorControls, time_usec=u64, controls=vec(16), mode=u8, flags=u64),
    ev.FileTransferProtocol: st.builds(ev.FileTransferProtocol, target_network=u8, target_system=u8,
                                       target_component=u8, payload=st.binary(max_size=251)),
    ev.Timesync: st.builds(ev.Timesync, tc1_ns=i64, ts1_ns=i64),
    ev.SetMode: st.builds(ev.SetMode, target_system=u8, base_mode=u8, custom_mode=u32),
    ev.RequestDataStream: st.builds(ev.RequestDataStream, target_system=u8, target_component=u8, req_stream_id=u8,
                                    req_message_rate=u16, start_stop=u8),
    ev.BatteryStatus: st.builds(ev.BatteryStatus, id=u8, battery_function=u8, type=u8, temperature=i16,
                                voltages=st.tuples(*[u16] * 10), current_battery=i16, current_consumed=i32,
                                energy_consumed=i32, battery_remaining=i8, time_remaining=i32,
                                charge_state=u8, voltages_ext=st.tuples(*[u16] * 4), mode=u8, fault_bitmask=u32),
    ev.MissionRequestList: st.builds(ev.MissionRequestList, target_system=u8, target_component=u8, mission_type=u8),
    ev.MissionCount: st.builds(ev.MissionCount, target_system=u8, target_component=u8, count=u16, mission_type=u8),
    ev.MissionClearAll: st.builds(ev.MissionClearAll, target_system=u8, target_component=u8, mission_type=u8),
    ev.MissionAck: st.builds(ev.MissionAck, target_system=u8, target_component=u8, type=u8, mission_type=u8),
    ev.ExtendedSysState: st.builds(ev.ExtendedSysState, vtol_state=u8, landed_state=u8),
    ev.ControlStatus: st.builds(ev.ControlStatus, flags=u8, gcs_main=u8, gcs_secondary=st.tuples(*[u8] * 10)),
    ev.ProtocolVersion: st.builds(ev.ProtocolVersion, version=u16, min_version=u16, max_version=u16,
                                  spec_version_hash=st.binary(min_size=8, max_size=8),
                                  library_version_hash=st.binary(min_size=8, max_size=8)),
    ev.GlobalPositionInt: st.builds(ev.GlobalPositionInt, time_boot_ms=u32, latitude_deg=scaled(i32, 1e7),
                                    longitude_deg=scaled(i32, 1e7), altitude_m=scaled(i32, 1e3),
                                    relative_altitude_m=scaled(i32, 1e3),
                                    velocity_m_s=st.tuples(*[scaled(i16, 100)] * 3),
                                    heading_deg=st.none() | scaled(st.integers(0, 35999), 100)),
    ev.AutopilotVersion: st.builds(
        ev.AutopilotVersion, capabilities=u64, flight_sw_version=u32, middleware_sw_version=u32,
        os_sw_version=u32, board_version=u32, flight_custom_version=st.binary(min_size=8, max_size=8),
        middleware_custom_version=st.binary(min_size=8, max_size=8),
        os_custom_version=st.binary(min_size=8, max_size=8), vendor_id=u16, product_id=u16, uid=u64,
        uid2=st.binary(min_size=18, max_size=18)),
    ev.HomePosition: st.builds(ev.HomePosition, latitude_deg=scaled(st.integers(-900_000_000, 900_000_000), 1e7),
                               longitude_deg=scaled(st.integers(-1_800_000_000, 1_800_000_000), 1e7),
                               altitude_m=scaled(i32, 1e3), position_m=vec(3), q=vec(4), approach_m=vec(3),
                               time_usec=u64),
    ev.StatusText: st.builds(ev.StatusText, severity=u8, text=ascii_50, id=u16,
                             chunk_seq=u8),
    ev.Odometry: st.builds(ev.Odometry, time_usec=u64, frame_id=u8, child_frame_id=u8, position_m=vec(3),
                           q=vec(4), velocity_m_s=vec(3), angular_velocity_rad_s=vec(3),
                           pose_covariance=vec(21), velocity_covariance=vec(21), reset_counter=u8,
                           estimator_type=u8, quality_pct=i8),
    ev.ActuatorOutputStatus: st.builds(ev.ActuatorOutputStatus, time_usec=u64, active=u32, actuator=vec(32)),
}

EVENT_CLASSES = sorted(
    (c for _, c in inspect.getmembers(ev, inspect.isclass)
     if issubclass(c, ev.MavlinkEvent) and c not in (ev.MavlinkEvent, ev.UnknownMessage)),
    key=lambda c: c.__name__)


def error_total(codec: MavlinkCodec) -> int:
    s = codec.stats
    return (s.bad_prefix + s.bad_crc + s.bad_frame + s.truncated + s.unknown_msg_id + s.decode_errors
            + s.non_finite)


def as_received(event: ev.MavlinkEvent, ids: tuple[int, int] = GCS_IDS) -> ev.MavlinkEvent:
    return dataclasses.replace(event, source_system=ids[0], source_component=ids[1])


def velocity_setpoint(**changes) -> ev.SetPositionTargetLocalNed:
    base = ev.SetPositionTargetLocalNed(time_boot_ms=1000, coordinate_frame=MavFrame.BODY_NED, type_mask=1479,
                                        velocity_m_s=(0.5, 0.0, 0.25), yaw_rate_rad_s=0.125, target_system=1,
                                        target_component=1)
    return dataclasses.replace(base, **changes)


class Pair:
    """A GCS codec and a vehicle codec joined by an in-memory link (h11's ConnectionPair)."""

    def __init__(self) -> None:
        self.gcs = MavlinkCodec(*GCS_IDS)
        self.vehicle = MavlinkCodec(*VEHICLE_IDS)

    def to_vehicle(self, event: ev.MavlinkEvent, now_s: float = 0.0) -> list[ev.MavlinkEvent]:
        return self.vehicle.feed(self.gcs.encode(event), now_s)

    def to_gcs(self, event: ev.MavlinkEvent, now_s: float = 0.0) -> list[ev.MavlinkEvent]:
        return self.gcs.feed(self.vehicle.encode(event), now_s)


# --- round trips ---------------------------------------------------------------------------------

def test_every_event_class_has_a_round_trip_strategy():
    assert set(EVENT_CLASSES) == set(STRATEGIES)


@pytest.mark.parametrize("cls", EVENT_CLASSES, ids=lambda c: c.__name__)
@FAST
@given(data=st.data())
def test_round_trip(cls, data):
    event = data.draw(STRATEGIES[cls])
    gcs, vehicle = MavlinkCodec(*GCS_IDS), MavlinkCodec(*VEHICLE_IDS)
    assert vehicle.feed(gcs.encode(event), 1.0) == [as_received(event)]
    stats = vehicle.stats
    assert (stats.frames_ok, stats.events, error_total(vehicle)) == (1, 1, 0)


def test_defaults_round_trip_including_nan_defaults():
    """Odometry's NaN covariance and CommandInt's NaN params are legal "unknown/unused" values."""
    pair = Pair()
    odometry = ev.Odometry(time_usec=1, frame_id=MavFrame.LOCAL_NED, child_frame_id=MavFrame.BODY_FRD,
                           position_m=(1.0, 2.0, 3.0), q=(1.0, 0.0, 0.0, 0.0), velocity_m_s=(0.5, 0.0, 0.0),
                           angular_velocity_rad_s=(0.0, 0.0, 0.25))
    [got] = pair.to_vehicle(odometry)
    assert math.isnan(got.pose_covariance[0]) and got.pose_covariance[1:] == (0.0,) * 20
    [cmd] = pair.to_vehicle(ev.CommandInt(command=400))
    assert cmd.command == 400 and all(math.isnan(p) for p in cmd.params)
    assert pair.vehicle.stats.non_finite == 0


def test_float32_rounding_is_what_comes_back():
    [got] = Pair().to_vehicle(velocity_setpoint(velocity_m_s=(0.1, 0.2, 0.3)))
    assert got.velocity_m_s == tuple(struct.unpack("<3f", struct.pack("<3f", 0.1, 0.2, 0.3)))


def test_param_id_nuls_are_stripped_and_16_bytes_fit():
    [got] = Pair().to_gcs(ev.ParamValue(param_id="A" * 16, value=1.0, param_type=9, param_count=1,
                                        param_index=0))
    assert got.param_id == "A" * 16
    [got] = Pair().to_gcs(ev.ParamValue(param_id="PILOT_SPEED", value=0.5, param_type=9, param_count=1,
                                        param_index=0))
    assert got.param_id == "PILOT_SPEED"


# --- the pair: identity, sequence numbers --------------------------------------------------------

def test_pair_exchanges_heartbeat_command_and_ack():
    pair = Pair()
    [hb] = pair.to_gcs(ev.Heartbeat(type=12, autopilot=12, base_mode=0, custom_mode=3 << 16, system_status=4))
    assert (hb.source_system, hb.source_component) == VEHICLE_IDS
    [cmd] = pair.to_vehicle(ev.CommandLong(command=176, params=(1.0, 6.0, 0.0) + (math.nan,) * 4,
                                           target_system=1, target_component=1))
    assert addressed_to_us(cmd, *VEHICLE_IDS) and cmd.params[:3] == (1.0, 6.0, 0.0)
    [ack] = pair.to_gcs(ev.CommandAck(command=cmd.command, result=0, target_system=cmd.source_system,
                                      target_component=cmd.source_component))
    assert (ack.command, ack.result, ack.target_system, ack.target_component) == (176, 0, 255, 190)
    assert addressed_to_us(ack, *GCS_IDS)


def test_sequence_number_increments_and_wraps():
    codec = MavlinkCodec(*VEHICLE_IDS)
    heartbeat = ev.Heartbeat(type=12, autopilot=12, base_mode=0, custom_mode=0, system_status=4)
    seqs = [codec.encode(heartbeat)[4] for _ in range(258)]
    assert seqs[:3] == [0, 1, 2] and seqs[255:] == [255, 0, 1]
    assert codec.next_seq == 2 and codec.stats.frames_encoded == 258


def test_frame_header_carries_own_ids_and_mavlink2():
    frame = MavlinkCodec(*VEHICLE_IDS).encode(ev.Heartbeat(type=12, autopilot=12, base_mode=0, custom_mode=0,
                                                           system_status=4, source_system=99))
    magic, _len, incompat, _compat, seq, sysid, compid = frame[:7]
    assert (magic, incompat, seq, sysid, compid) == (0xFD, 0, 0, 1, 1)


def test_lost_frames_are_counted_from_sequence_gaps():
    pair = Pair()
    frames = [pair.gcs.encode(velocity_setpoint(time_boot_ms=t)) for t in range(5)]
    for frame in frames[:2] + frames[4:]:
        pair.vehicle.feed(frame, 0.0)
    assert pair.vehicle.stats.rx_seq_lost == 2


def test_failed_encode_does_not_consume_a_sequence_number():
    codec = MavlinkCodec(*GCS_IDS)
    with pytest.raises(ValueError):
        codec.encode(velocity_setpoint(target_system=300))
    assert codec.next_seq == 0


# --- garbage never raises and is counted ---------------------------------------------------------

@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=600), datagram=st.booleans())
def test_feed_never_raises_on_garbage(data, datagram):
    codec = MavlinkCodec(*VEHICLE_IDS, datagram=datagram)
    events = codec.feed(data, 0.0) + codec.feed(data, 0.0)
    assert codec.stats.events == len(events)
    assert all(isinstance(e, ev.MavlinkEvent) and non_finite_fields(e) == [] for e in events)
    # the garbage leaves the codec working: a valid frame after it decodes to exactly what was sent
    frames = [MavlinkCodec(*GCS_IDS).encode(velocity_setpoint(time_boot_ms=t)) for t in range(8)]
    if datagram:  # every datagram starts afresh
        assert codec.feed(frames[0], 1.0) == [as_received(velocity_setpoint(time_boot_ms=0))]
    else:  # a stream may swallow up to one maximal (280-byte) frame into a pending garbage frame
        after = codec.feed(b"".join(frames), 1.0)
        assert after[-1] == as_received(velocity_setpoint(time_boot_ms=7))


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_mutated_frames_never_raise_and_are_counted(data):
    original = velocity_setpoint()
    frame = bytearray(MavlinkCodec(*GCS_IDS).encode(original))
    index = data.draw(st.integers(0, len(frame) - 1))
    frame[index] ^= data.draw(st.integers(1, 255))
    codec = MavlinkCodec(*VEHICLE_IDS)
    assert as_received(original) not in codec.feed(bytes(frame), 0.0)
    assert error_total(codec) >= 1


@pytest.mark.parametrize("cut", [1, 5, 10, 30, -1])
def test_truncated_datagram_is_counted_and_does_not_poison_the_next(cut):
    pair = Pair()
    frame = pair.gcs.encode(velocity_setpoint())
    assert pair.vehicle.feed(frame[:cut], 0.0) == []
    assert pair.vehicle.stats.truncated == 1
    assert pair.vehicle.feed(frame, 0.0) == [as_received(velocity_setpoint())]


def test_stream_mode_reassembles_split_frames():
    gcs, vehicle = MavlinkCodec(*GCS_IDS), MavlinkCodec(*VEHICLE_IDS, datagram=False)
    stream = gcs.encode(velocity_setpoint()) + gcs.encode(velocity_setpoint(time_boot_ms=2))
    out = [e for i in range(0, len(stream), 7) for e in vehicle.feed(stream[i:i + 7], 0.0)]
    assert out == [as_received(velocity_setpoint()), as_received(velocity_setpoint(time_boot_ms=2))]
    assert vehicle.stats.truncated == 0


def test_two_frames_in_one_datagram_and_garbage_in_between():
    gcs, vehicle = MavlinkCodec(*GCS_IDS), MavlinkCodec(*VEHICLE_IDS)
    heartbeat = ev.Heartbeat(type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4)
    datagram = b"\x00junk" + gcs.encode(heartbeat) + b"\x01\x02" + gcs.encode(velocity_setpoint())
    assert vehicle.feed(datagram, 2.5) == [as_received(heartbeat), as_received(velocity_setpoint())]
    stats = vehicle.stats
    assert (stats.bad_prefix, stats.events, stats.last_frame_ok_s) == (2, 2, 2.5)


def test_bad_crc_is_counted():
    frame = bytearray(MavlinkCodec(*GCS_IDS).encode(velocity_setpoint()))
    frame[-1] ^= 0xFF
    codec = MavlinkCodec(*VEHICLE_IDS)
    assert codec.feed(bytes(frame), 0.0) == [] and codec.stats.bad_crc == 1


def test_unknown_id_and_unsupported_type():
    codec = MavlinkCodec(*VEHICLE_IDS)
    payload = b"\x01\x02"
    unknown = bytes([0xFD, len(payload), 0, 0, 0, 255, 190, 0x00, 0xF0, 0xFF]) + payload + b"\x00\x00"
    system_time = pymav.MAVLink_system_time_message(123, 456).pack(pymav.MAVLink(None, 255, 190))
    assert codec.feed(unknown + system_time, 0.0) == []
    assert (codec.stats.unknown_msg_id, codec.stats.unsupported_type, codec.stats.frames_ok) == (1, 1, 1)
    emitting = MavlinkCodec(*VEHICLE_IDS, emit_unknown=True)
    assert emitting.feed(system_time, 0.0) == [ev.UnknownMessage(msg_id=2, name="SYSTEM_TIME", source_system=255,
                                                                 source_component=190)]


def test_mavlink1_and_signed_frames_are_decoded_and_counted():
    sender = pymav.MAVLink(None, 255, 190)
    heartbeat = pymav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3)
    v1 = heartbeat.pack(sender, force_mavlink1=True)
    sender.signing.secret_key, sender.signing.sign_outgoing, sender.signing.timestamp = bytes(32), True, 1
    signed = pymav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(sender)
    codec = MavlinkCodec(*VEHICLE_IDS)
    assert len(codec.feed(v1, 0.0)) == 1 and len(codec.feed(signed, 0.0)) == 1
    assert (codec.stats.mavlink1_frames, codec.stats.signed_unverified) == (1, 1)


# --- non-finite values ---------------------------------------------------------------------------

@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_used_setpoint_field_is_dropped(bad):
    pair = Pair()
    assert pair.to_vehicle(velocity_setpoint(velocity_m_s=(bad, 0.0, 0.0))) == []
    assert pair.to_vehicle(velocity_setpoint(yaw_rate_rad_s=bad)) == []
    assert pair.vehicle.stats.non_finite == 2


def test_non_finite_ignored_setpoint_fields_are_accepted():
    pair = Pair()
    masked = velocity_setpoint(position_m=(math.nan,) * 3, acceleration_m_s2=(math.inf,) * 3, yaw_rad=math.nan)
    [got] = pair.to_vehicle(masked)
    assert math.isnan(got.yaw_rad) and pair.vehicle.stats.non_finite == 0


def test_mavsdk_attitude_rate_with_zero_quaternion_is_accepted():
    pair = Pair()
    mavsdk = ev.SetAttitudeTarget(time_boot_ms=5, type_mask=AttitudeTargetTypemask.ATTITUDE_IGNORE,
                                  q=(0.0, 0.0, 0.0, 0.0), body_rates_rad_s=(0.0, 0.0, 0.349), thrust=0.5,
                                  target_system=1, target_component=1)
    [got] = pair.to_vehicle(mavsdk)
    rates = body_rates_from_attitude_target(got)
    assert rates.body_rates_rad_s == pytest.approx((0.0, 0.0, 0.349)) and rates.q is None
    [got_nan_q] = pair.to_vehicle(dataclasses.replace(mavsdk, q=(math.nan,) * 4))
    assert math.isnan(got_nan_q.q[0])
    assert pair.to_vehicle(dataclasses.replace(mavsdk, q=(math.nan,) * 4, type_mask=0)) == []
    assert pair.vehicle.stats.non_finite == 1


def test_command_long_nan_params_mean_unused_but_inf_is_dropped():
    pair = Pair()
    assert len(pair.to_vehicle(ev.CommandLong(command=512, params=(148.0,) + (math.nan,) * 6))) == 1
    assert pair.to_vehicle(ev.CommandLong(command=512, params=(math.inf,) + (0.0,) * 6)) == []
    assert pair.vehicle.stats.non_finite == 1


def test_non_finite_telemetry_is_dropped_and_named():
    attitude = ev.Attitude(time_boot_ms=1, roll_rad=math.nan, pitch_rad=0.0, yaw_rad=0.0,
                           body_rates_rad_s=(0.0, math.inf, 0.0))
    assert non_finite_fields(attitude) == ["roll_rad", "body_rates_rad_s[1]"]
    pair = Pair()
    assert pair.to_gcs(attitude) == [] and pair.gcs.stats.non_finite == 1


# --- encode errors: our bugs raise ---------------------------------------------------------------

@pytest.mark.parametrize("event", [
    velocity_setpoint(velocity_m_s=(1.0, 2.0)),
    velocity_setpoint(target_system=256),
    velocity_setpoint(type_mask=-1),
    velocity_setpoint(yaw_rate_rad_s=1e39),
    ev.ParamSet(param_id="X" * 17, value=1.0, param_type=9),
    ev.ParamSet(param_id="ÄNDERUNG", value=1.0, param_type=9),
    ev.ManualControl(target=1, x=40000, y=0, z=0, r=0),
    ev.ManualControl(target=1, x=0.5, y=0, z=0, r=0),
    ev.HilActuatorControls(time_usec=0, controls=(0.0,) * 8),
    ev.UnknownMessage(msg_id=2, name="SYSTEM_TIME"),
    ev.SysStatus(battery_voltage_v=math.nan),
    ev.AutopilotVersion(capabilities=0, uid2=bytes(19)),
], ids=lambda e: type(e).__name__)
def test_invalid_outgoing_event_raises_value_error(event):
    with pytest.raises(ValueError):
        MavlinkCodec(*GCS_IDS).encode(event)


def test_non_event_raises_type_error_and_bad_ids_raise():
    with pytest.raises(TypeError):
        MavlinkCodec(*GCS_IDS).encode(object())  # type: ignore[arg-type]
    for ids in [(0, 1), (1, 0), (256, 1)]:
        with pytest.raises(ValueError):
            MavlinkCodec(*ids)
    with pytest.raises(ValueError):
        ev.FileTransferProtocol(payload=bytes(252))


def test_statustext_truncates_and_chunks():
    [got] = Pair().to_gcs(ev.StatusText(severity=4, text="x" * 80))
    assert got.text == "x" * 50
    chunks = statustext_chunks(6, "y" * 100, chunk_id=7)
    assert [(c.id, c.chunk_seq, len(c.text)) for c in chunks] == [(7, 0, 50), (7, 1, 50), (7, 2, 0)]
    assert "".join(c.text for c in statustext_chunks(6, "hello world", 1)) == "hello world"
    with pytest.raises(ValueError):
        statustext_chunks(6, "z", chunk_id=0)


# --- addressing ----------------------------------------------------------------------------------

@pytest.mark.parametrize(("target", "expected"), [
    ((0, 0), True), ((1, 0), True), ((1, 1), True), ((0, 1), True), ((2, 1), False), ((1, 2), False)])
def test_addressed_to_us(target, expected):
    assert addressed_to_us(velocity_setpoint(target_system=target[0], target_component=target[1]), 1, 1) is expected


def test_addressed_to_us_manual_control_and_telemetry():
    assert addressed_to_us(ev.ManualControl(target=1, x=0, y=0, z=0, r=0), 1, 1)
    assert not addressed_to_us(ev.ManualControl(target=3, x=0, y=0, z=0, r=0), 1, 1)
    assert addressed_to_us(ev.Heartbeat(type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4), 1, 1)


# --- MAVLink-FTP NAK -----------------------------------------------------------------------------

def ftp_request(opcode: int, seq: int, data: bytes = b"", session: int = 0) -> ev.FileTransferProtocol:
    header = struct.pack("<HBBBBBBI", seq, session, opcode, len(data), 0, 0, 0, 0)
    return ev.FileTransferProtocol(target_system=1, target_component=1, payload=header + data)


def test_ftp_nak_layout_for_mavproxy_param_download():
    pair = Pair()
    [request] = pair.to_vehicle(ftp_request(mavftp_op.OP_OpenFileRO, seq=41, data=b"@PARAM/param.pck", session=3))
    assert ftp_is_request(request)
    [nak] = pair.to_gcs(ftp_nak(request))
    assert (nak.target_system, nak.target_component) == GCS_IDS
    seq, session, opcode, size, req_opcode, burst_complete, _pad, _offset = struct.unpack_from("<HBBBBBBI",
                                                                                              nak.payload)
    assert (seq, session, opcode, size, req_opcode, burst_complete) == (42, 3, mavftp_op.OP_Nack, 1,
                                                                        mavftp_op.OP_OpenFileRO, 0)
    assert nak.payload[12] == FtpError.FILE_NOT_FOUND == 10
    assert not ftp_is_request(nak)
    with pytest.raises(ValueError):
        ftp_nak(nak)


def test_ftp_nak_unknown_command_and_seq_wrap():
    nak = FtpPacket.from_payload(ftp_nak(as_received(ftp_request(mavftp_op.OP_ResetSessions, seq=0xFFFF))).payload)
    assert (nak.seq_number, nak.opcode, nak.req_opcode, nak.data) == (0, FtpOpcode.NAK, FtpOpcode.RESET_SESSIONS,
                                                                      bytes([FtpError.UNKNOWN_COMMAND]))


# --- our enums match the dialect -----------------------------------------------------------------

def test_enums_match_the_dialect():
    """Checked against the generated dialect the codec speaks (a superset of pymavlink's common)."""
    from protocols.mavlink.enums import (
        GcsControlStatusFlags,
        MavAutopilot,
        MavCmd,
        MavComponent,
        MavDataStream,
        MavEstimatorType,
        MavLandedState,
        MavMissionResult,
        MavMissionType,
        MavModeFlag,
        MavParamType,
        MavProtocolCapability,
        MavResult,
        MavSeverity,
        MavState,
        MavSysStatusSensor,
        MavType,
        MessageId,
    )
    from protocols.mavlink.generated import development as dialect

    for flag in PositionTargetTypemask:
        assert getattr(dialect, f"POSITION_TARGET_TYPEMASK_{flag.name}") == flag
    for flag in AttitudeTargetTypemask:
        assert getattr(dialect, f"ATTITUDE_TARGET_TYPEMASK_{flag.name}") == flag
    for frame in MavFrame:
        assert getattr(dialect, f"MAV_FRAME_{frame.name}") == frame
    for enum, prefix in ((MavType, "MAV_TYPE_"), (MavComponent, "MAV_COMP_ID_"), (MavAutopilot, "MAV_AUTOPILOT_"),
                         (MavModeFlag, "MAV_MODE_FLAG_"),
                         (MavState, "MAV_STATE_"), (MavResult, "MAV_RESULT_"), (MavCmd, "MAV_CMD_"),
                         (MavSeverity, "MAV_SEVERITY_"), (MavEstimatorType, "MAV_ESTIMATOR_TYPE_"),
                         (MavParamType, "MAV_PARAM_TYPE_"), (MavSysStatusSensor, "MAV_SYS_STATUS_"),
                         (MavMissionType, "MAV_MISSION_TYPE_"), (MavMissionResult, "MAV_MISSION_"),
                         (MavLandedState, "MAV_LANDED_STATE_"), (GcsControlStatusFlags, "GCS_CONTROL_STATUS_FLAGS_"),
                         (MavProtocolCapability, "MAV_PROTOCOL_CAPABILITY_"), (MavDataStream, "MAV_DATA_STREAM_"),
                         (MessageId, "MAVLINK_MSG_ID_")):
        for member in enum:
            assert getattr(dialect, f"{prefix}{member.name}") == member, f"{prefix}{member.name}"
    assert (ManualControlExtension.PITCH_S, ManualControlExtension.ROLL_T) == (1, 2)
    pymavlink_ftp_opcodes = (mavftp_op.OP_OpenFileRO, mavftp_op.OP_Ack, mavftp_op.OP_Nack)
    assert pymavlink_ftp_opcodes == (FtpOpcode.OPEN_FILE_RO, FtpOpcode.ACK, FtpOpcode.NAK)
