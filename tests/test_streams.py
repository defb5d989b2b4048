"""What a GCS asks of the bridge's streams, answered as PX4 answers: SET_MESSAGE_INTERVAL per message,
SYS_STATUS health that says whether an arm would be accepted, TIMESYNC. In memory, on the pair's clock."""

from __future__ import annotations

import pytest

from gcs_bridge.core.streams import STOPPED, MessageStreams, StreamDefaults
from gcs_bridge.testing import SystemPair
from protocols.mavlink import events as ev
from protocols.mavlink.enums import MavCmd, MavResult, MavSysStatusSensor, MessageId

SET_INTERVAL = MavCmd.SET_MESSAGE_INTERVAL
PREARM = int(MavSysStatusSensor.PREARM_CHECK)


def rate_hz(pair: SystemPair, kind: type[ev.MavlinkEvent], since: float) -> float:
    """Mean rate of ``kind`` from half a second after ``since`` (a changed rate starts at the next message)."""
    times = [t for t, _ in pair.gcs.timed(kind, since + 0.5)]
    assert len(times) >= 2, f"{kind.__name__}: {len(times)} messages"
    return (len(times) - 1) / (times[-1] - times[0])


def test_set_message_interval_sets_stops_and_restores_each_stream():
    pair = SystemPair("bluerov2_heavy")            # the simulator sends ODOMETRY at 100 Hz
    pair.run(1.0)
    t = pair.now
    pair.run(2.0)
    assert rate_hz(pair, ev.Odometry, t) == pytest.approx(50.0, rel=0.02)   # the default: 50 Hz forwarded
    pair.gcs.command(SET_INTERVAL, MessageId.ODOMETRY, 200_000)            # 5 Hz, as MAVSDK's set_rate_odometry(5)
    assert (SET_INTERVAL, MavResult.ACCEPTED) in pair.gcs.acks(t)
    t = pair.now
    pair.run(4.0)
    assert rate_hz(pair, ev.Odometry, t) == pytest.approx(5.0, rel=0.03)
    assert rate_hz(pair, ev.Attitude, t) == pytest.approx(50.0, rel=0.02)     # the other streams keep theirs
    pair.gcs.command(SET_INTERVAL, MessageId.ACTUATOR_OUTPUT_STATUS, -1)      # -1: stop
    t = pair.now
    pair.run(1.0)
    assert pair.gcs.of_type(ev.ActuatorOutputStatus, t + 1e-9) == []
    pair.gcs.command(SET_INTERVAL, MessageId.ODOMETRY, 0)                     # 0: the default again
    t = pair.now
    pair.run(2.0)
    assert rate_hz(pair, ev.Odometry, t) == pytest.approx(50.0, rel=0.02)
    pair.gcs.command(SET_INTERVAL, MessageId.ODOMETRY, 1_000)                 # faster than the vehicle sends
    t = pair.now
    pair.run(2.0)
    assert rate_hz(pair, ev.Odometry, t) == pytest.approx(100.0, rel=0.02)


@pytest.mark.parametrize("message_id, interval_us, result", [
    (MessageId.HEARTBEAT, 100_000, MavResult.DENIED),        # the heartbeat keeps its 1 Hz
    (9999, 100_000, MavResult.FAILED),                       # not a stream of the bridge
    (MessageId.ODOMETRY, -2, MavResult.DENIED),
    (MessageId.ODOMETRY, float("nan"), MavResult.DENIED),
    (MessageId.SYS_STATUS, 500_000, MavResult.ACCEPTED),
])
def test_set_message_interval_results(message_id, interval_us, result):
    streams = MessageStreams(StreamDefaults(0.02, 1.0, 0.1))
    before = dict(streams.periods_s)
    assert streams.set_interval(message_id, interval_us) == result
    if result != MavResult.ACCEPTED:
        assert streams.periods_s == before                    # a refused request changes nothing
    else:
        assert streams.periods_s[message_id] == pytest.approx(interval_us * 1e-6)


def test_a_stopped_stream_never_goes_out():
    streams = MessageStreams(StreamDefaults(0.02, 1.0, 0.1))
    streams.set_interval(MessageId.ODOMETRY, -1)
    assert streams.periods_s[MessageId.ODOMETRY] == STOPPED
    assert not any(streams.due(MessageId.ODOMETRY, k * 0.5) for k in range(100))
    assert streams.due(MessageId.ATTITUDE, 0.0)


def test_sys_status_prearm_health_says_whether_an_arm_would_be_accepted():
    pair = SystemPair("bluerov2_heavy")
    pair.vehicle_to_bridge.down = True                    # no telemetry yet: an arm would be refused
    pair.run(1.5)
    (first, *_) = pair.gcs.of_type(ev.SysStatus)
    assert first.sensors_present & PREARM and first.sensors_enabled & PREARM
    assert not first.sensors_health & PREARM
    assert first.sensors_health & (1 << 20)               # GEOFENCE "healthy": MAVProxy reads 0 as a breach
    pair.gcs.arm()
    assert (MavCmd.COMPONENT_ARM_DISARM, MavResult.TEMPORARILY_REJECTED) in pair.gcs.acks()
    pair.vehicle_to_bridge.down = False
    t = pair.now
    pair.run(1.5)
    assert all(s.sensors_health & PREARM for s in pair.gcs.of_type(ev.SysStatus, t + 0.1))
    pair.gcs.arm()
    assert (MavCmd.COMPONENT_ARM_DISARM, MavResult.ACCEPTED) in pair.gcs.acks(pair.now - 1e-9)
    pair.pause_vehicle()                                  # telemetry lost: not armable any more
    t = pair.now
    pair.run(2.0)
    late = pair.gcs.of_type(ev.SysStatus, t + 0.5)
    assert late and not any(s.sensors_health & PREARM for s in late)


def test_a_failed_thruster_clears_the_motor_outputs_health_bit():
    pair = SystemPair("bluerov2_heavy")
    pair.run(1.5)
    motors = int(MavSysStatusSensor.SENSOR_MOTOR_OUTPUTS)
    assert all(s.sensors_health & motors for s in pair.gcs.of_type(ev.SysStatus))
    pair.gcs.param_set("THR_FAILED", 4.0)
    t = pair.now
    pair.run(1.5)
    late = pair.gcs.of_type(ev.SysStatus, t)
    assert late and not any(s.sensors_health & motors for s in late)


def test_timesync_requests_are_answered_with_the_bridge_clock_and_replies_are_not():
    pair = SystemPair("bluerov2_heavy")
    pair.run(0.5)
    pair.gcs.send(ev.Timesync(tc1_ns=0, ts1_ns=123_456_789))
    (reply,) = pair.gcs.of_type(ev.Timesync)
    assert reply.ts1_ns == 123_456_789 and reply.tc1_ns == round(pair.now * 1e9)
    pair.gcs.send(ev.Timesync(tc1_ns=5, ts1_ns=6))        # a reply from the GCS: nothing to answer
    assert len(pair.gcs.of_type(ev.Timesync)) == 1


def test_autopilot_version_names_what_the_bridge_implements_and_a_stable_uid():
    from protocols.mavlink.enums import MavProtocolCapability as Cap

    def version(vehicle: str) -> ev.AutopilotVersion:
        pair = SystemPair(vehicle)
        pair.gcs.command(MavCmd.REQUEST_MESSAGE, MessageId.AUTOPILOT_VERSION)
        (answer,) = pair.gcs.of_type(ev.AutopilotVersion)
        return answer

    rov, rov_again, ship = version("bluerov2_heavy"), version("bluerov2_heavy"), version("cybership2")
    assert rov.capabilities & Cap.MAVLINK2 and rov.capabilities & Cap.SET_POSITION_TARGET_LOCAL_NED
    assert rov.capabilities & Cap.SET_ATTITUDE_TARGET and rov.capabilities & Cap.COMMAND_INT
    assert not rov.capabilities & (1 << 5) and not rov.capabilities & (1 << 2)   # no FTP, no missions
    assert rov.uid == rov_again.uid != ship.uid and rov.uid != 0


def test_qgc_mission_requests_get_an_empty_list_of_each_type_at_once():
    from protocols.mavlink.enums import MavMissionResult, MavMissionType

    pair = SystemPair("bluerov2_heavy")
    pair.run(0.2)
    for mission_type in (MavMissionType.MISSION, MavMissionType.FENCE, MavMissionType.RALLY):
        pair.gcs.send(ev.MissionRequestList(target_system=1, target_component=1, mission_type=mission_type))
    counts = pair.gcs.of_type(ev.MissionCount)
    assert [(c.count, c.mission_type) for c in counts] == [(0, 0), (0, 1), (0, 2)]     # no retry needed
    assert all((c.target_system, c.target_component) == (pair.gcs.codec.system_id, pair.gcs.codec.component_id)
               for c in counts)
    pair.gcs.send(ev.MissionCount(target_system=1, target_component=1, count=0, mission_type=0))   # empty upload
    pair.gcs.send(ev.MissionCount(target_system=1, target_component=1, count=3, mission_type=0))   # a mission
    pair.gcs.send(ev.MissionClearAll(target_system=1, target_component=1, mission_type=MavMissionType.ALL))
    assert [(a.type, a.mission_type) for a in pair.gcs.of_type(ev.MissionAck)] == [
        (MavMissionResult.ACCEPTED, 0), (MavMissionResult.UNSUPPORTED, 0), (MavMissionResult.ACCEPTED, 255)]
    pair.gcs.send(ev.MissionRequestList(target_system=7, target_component=1))           # another vehicle's
    assert len(pair.gcs.of_type(ev.MissionCount)) == 3


def test_extended_sys_state_says_at_rest_while_disarmed_and_under_way_while_armed():
    from protocols.mavlink.enums import MavLandedState

    pair = SystemPair("bluerov2_heavy")
    pair.run(1.5)
    assert [s.landed_state for s in pair.gcs.of_type(ev.ExtendedSysState)] == [MavLandedState.ON_GROUND] * 2
    pair.gcs.arm_when_ready()
    t = pair.now
    pair.run(2.1)
    states = pair.gcs.of_type(ev.ExtendedSysState, t)
    assert len(states) == 2 and all(s.landed_state == MavLandedState.IN_AIR for s in states)


def test_global_position_follows_the_local_position_about_the_origin_at_5_hz():
    import math

    import numpy as np

    from gcs_bridge.core import BridgeConfig
    from gcs_bridge.model.geodesy import GeodeticOrigin

    origin = GeodeticOrigin(59.9, 10.7, 2.0)
    pair = SystemPair("bluerov2_heavy", bridge=BridgeConfig(origin=origin))
    pair.gcs.arm_when_ready()
    t = pair.now

    def stream(p: SystemPair) -> None:
        p.gcs.velocity(0.4, 0.2, 0.1, 0.2)
    pair.run(6.0, every=stream, every_s=0.05)
    assert rate_hz(pair, ev.GlobalPositionInt, t) == pytest.approx(5.0, rel=0.03)
    (last_time, fix), odometry = pair.gcs.timed(ev.GlobalPositionInt)[-1], pair.gcs.of_type(ev.Odometry)
    (same,) = [o for o in odometry if o.time_usec // 1000 == fix.time_boot_ms]
    north, east, down = same.position_m
    assert (north, east, down) != (0.0, 0.0, 0.0)
    assert (fix.latitude_deg, fix.longitude_deg) == pytest.approx(origin.to_geodetic(north, east, down)[:2], abs=1e-7)
    assert fix.altitude_m == pytest.approx(2.0 - down, abs=1e-3) and fix.relative_altitude_m == pytest.approx(-down,
                                                                                                              abs=1e-3)
    w, x, y, z = same.q
    yaw = math.degrees(math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))) % 360.0
    assert fix.heading_deg == pytest.approx(yaw, abs=0.01)
    R = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                  [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                  [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
    np.testing.assert_allclose(fix.velocity_m_s, R @ np.array(same.velocity_m_s), atol=0.006)   # cm/s on the wire
    pair.gcs.command(MavCmd.GET_HOME_POSITION)
    (home,) = pair.gcs.of_type(ev.HomePosition, last_time)
    assert (home.latitude_deg, home.longitude_deg, home.altitude_m) == pytest.approx((59.9, 10.7, 2.0), abs=1e-7)


@pytest.mark.parametrize("request_params", [(MavCmd.REQUEST_PROTOCOL_VERSION, 1.0),
                                            (MavCmd.REQUEST_MESSAGE, MessageId.PROTOCOL_VERSION)])
def test_protocol_version_is_answered_as_mavlink_2(request_params):
    pair = SystemPair("bluerov2_heavy")
    pair.gcs.command(*request_params)
    (answer,) = pair.gcs.of_type(ev.ProtocolVersion)
    assert (answer.version, answer.min_version, answer.max_version) == (200, 100, 200)
    assert answer.spec_version_hash == bytes.fromhex("de1e078a3a7c53c9")       # the definitions' commit
    assert (request_params[0], MavResult.ACCEPTED) in pair.gcs.acks()
