"""Personalities on the in-memory pair: what a ground station sees and may ask under ``px4`` and
``ardusub`` — the HEARTBEAT decoded by pymavlink's own mode tables (as MAVProxy and QGC decode it),
ArduSub's modes, GUIDED's 3 s stop, FS_PILOT_INPUT, FRAME_CONFIG, SET_MODE, REQUEST_DATA_STREAM, and
BATTERY_STATUS passed on from the vehicle."""

from __future__ import annotations

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common

from gcs_bridge.core import BridgeConfig, BridgeCore
from gcs_bridge.core.personality import ARDUPILOT_VERSION, personality_for
from gcs_bridge.core.vehicle_state import Mode
from gcs_bridge.model import load_vehicle
from gcs_bridge.testing import SystemPair, vehicle_params
from protocols.mavlink import events as ev
from protocols.mavlink.codec import MavlinkCodec
from protocols.mavlink.enums import MavAutopilot, MavCmd, MavDataStream, MavModeFlag, MavResult, MavType, MessageId

ARDUSUB = BridgeConfig(personality="ardusub")
GUIDED, MANUAL, ALT_HOLD, STABILIZE, POSHOLD = 4, 19, 2, 0, 16
SET_MODE = MavCmd.DO_SET_MODE


def mode_seen_by_pymavlink(hb: ev.Heartbeat) -> str:
    """The mode name pymavlink (and so MAVProxy) shows for this HEARTBEAT, read off its wire bytes."""
    msg = common.MAVLink(None).parse_char(MavlinkCodec(1, 1).encode(hb))
    return str(mavutil.mode_string_v10(msg))


def last_heartbeat(pair: SystemPair) -> ev.Heartbeat:
    pair.run(1.05)
    return pair.gcs.of_type(ev.Heartbeat)[-1]


def ack(pair: SystemPair, command: int, since: float) -> int:
    results = [result for c, result in pair.gcs.acks(since) if c == command]
    assert len(results) == 1, pair.gcs.acks(since)
    return results[0]


@pytest.fixture
def sub() -> SystemPair:
    pair = SystemPair("bluerov2_heavy", bridge=ARDUSUB)
    pair.gcs.heartbeat()
    pair.run(0.3)
    return pair


def test_an_rov_under_ardusub_is_an_ardusub_submarine_in_manual_at_start(sub):
    hb = last_heartbeat(sub)
    assert (hb.autopilot, hb.type) == (MavAutopilot.ARDUPILOTMEGA, MavType.SUBMARINE)
    assert mode_seen_by_pymavlink(hb) == "MANUAL"
    # ArduSub's base_mode: custom mode, stabilize and manual input enabled; not armed, not guided
    assert hb.base_mode == MavModeFlag.CUSTOM_MODE_ENABLED | MavModeFlag.STABILIZE_ENABLED | \
        MavModeFlag.MANUAL_INPUT_ENABLED


def test_guided_needs_no_stream_and_follows_setpoints(sub):
    t = sub.now
    sub.gcs.command(SET_MODE, 1, GUIDED)
    sub.gcs.arm()
    sub.run(0.2)
    assert ack(sub, SET_MODE, t) == MavResult.ACCEPTED              # ArduSub: no PX4 proof of life
    assert ack(sub, MavCmd.COMPONENT_ARM_DISARM, t) == MavResult.ACCEPTED
    hb = last_heartbeat(sub)
    assert mode_seen_by_pymavlink(hb) == "GUIDED"
    assert hb.base_mode & MavModeFlag.GUIDED_ENABLED and hb.base_mode & MavModeFlag.SAFETY_ARMED
    sub.run(6.0, every=lambda p: p.gcs.velocity(0.3, 0.0, 0.0))
    assert sub.core.view().telemetry.nu[0] == pytest.approx(0.3, abs=0.03)


@pytest.mark.parametrize("number", [STABILIZE, 1, 3, 7, 9, 20, 21, 6])   # 6: PX4's OFFBOARD is no ArduSub mode
def test_modes_the_bridge_cannot_fly_are_refused_and_the_mode_stays(sub, number):
    t = sub.now
    sub.gcs.command(SET_MODE, 1, number)
    sub.run(0.1)
    assert ack(sub, SET_MODE, t) == MavResult.UNSUPPORTED
    assert mode_seen_by_pymavlink(last_heartbeat(sub)) == "MANUAL"


@pytest.mark.parametrize("number,name", [(ALT_HOLD, "ALT_HOLD"), (POSHOLD, "POSHOLD"), (MANUAL, "MANUAL"),
                                         (GUIDED, "GUIDED")])
def test_each_flown_mode_is_reported_back_by_its_ardusub_name(sub, number, name):
    sub.gcs.command(SET_MODE, 1, number)
    assert mode_seen_by_pymavlink(last_heartbeat(sub)) == name


def test_the_set_mode_message_is_acknowledged_as_ardupilot_does(sub):
    t = sub.now
    sub.gcs.send(ev.SetMode(target_system=1, base_mode=1, custom_mode=GUIDED))
    sub.run(0.1)
    assert ack(sub, 11, t) == MavResult.ACCEPTED
    assert mode_seen_by_pymavlink(last_heartbeat(sub)) == "GUIDED"
    t = sub.now
    sub.gcs.send(ev.SetMode(target_system=1, base_mode=1, custom_mode=STABILIZE))
    sub.run(0.1)
    assert ack(sub, 11, t) == MavResult.UNSUPPORTED


def test_px4_takes_set_mode_with_main_and_sub_mode_packed_and_sends_no_ack():
    pair = SystemPair("bluerov2_heavy")
    pair.gcs.heartbeat()
    pair.run(0.3)
    t = pair.now
    pair.gcs.send(ev.SetMode(target_system=1, base_mode=1, custom_mode=4 << 16 | 3 << 24))   # AUTO.LOITER
    hb = last_heartbeat(pair)
    assert mode_seen_by_pymavlink(hb) == "LOITER" and pair.gcs.acks(t) == []


def test_a_lost_guided_stream_stops_the_vehicle_after_3_s_and_stays_in_guided(sub):
    assert sub.core.settings.setpoint_timeout_s == 3.0             # ArduSub's GUIDED_POSVEL_TIMEOUT_MS
    sub.gcs.command(SET_MODE, 1, GUIDED)
    sub.gcs.arm()
    sub.run(4.0, every=lambda p: p.gcs.velocity(0.3, 0.0, 0.0))
    t_last = sub.now
    sub.run(2.9)
    assert sub.core.view().nu_d[0] == pytest.approx(0.3)             # within the 3 s: still followed
    sub.run(2.5)                                                     # 3 s + the 1 s ramp have passed
    view = sub.core.view()
    assert view.nu_d[0] == 0.0 and view.state.armed
    assert mode_seen_by_pymavlink(last_heartbeat(sub)) == "GUIDED"
    assert any("staying in GUIDED" in text for text in sub.gcs.texts(t_last)), sub.gcs.texts(t_last)


@pytest.mark.parametrize("fs_pilot_input,armed_after", [(1, True), (2, False)])
def test_fs_pilot_input_decides_what_a_lost_joystick_does(sub, fs_pilot_input, armed_after):
    sub.gcs.param_set("FS_PILOT_INPUT", fs_pilot_input)
    sub.gcs.param_set("FS_PILOT_TIMEOUT", 1.0)
    sub.gcs.arm()
    sub.run(2.0, every=lambda p: p.gcs.manual(x=500, z=500))      # ArduSub's throttle: 500 is neutral
    assert sub.core.view().nu_d[2] == 0.0 and sub.core.view().nu_d[0] > 0
    t = sub.now
    sub.run(1.0 + 1.0 + 0.2)                                         # FS_PILOT_TIMEOUT + ramp
    assert sub.core.view().state.armed is armed_after
    assert any("pilot input lost" in text for text in sub.gcs.texts(t)), sub.gcs.texts(t)


def test_frame_config_is_the_vehicle_files_and_read_only(sub):
    assert sub.gcs.param("FRAME_CONFIG") == 2.0                      # bluerov2_heavy: Vectored_6DOF
    sub.gcs.param_set("FRAME_CONFIG", 0)
    assert sub.gcs.param("FRAME_CONFIG") == 2.0
    assert any("read-only" in text for text in sub.gcs.texts())


def test_ardusub_parameters_exist_only_under_ardusub():
    pair = SystemPair("bluerov2_heavy")
    names = {p.param_id for p in pair.gcs.request_params()}
    assert "SP_TIMEOUT" in names and not names & {"FRAME_CONFIG", "FS_PILOT_INPUT", "FS_PILOT_TIMEOUT"}


def test_autopilot_version_claims_ardusub_4_5(sub):
    t = sub.now
    sub.gcs.command(MavCmd.REQUEST_MESSAGE, MessageId.AUTOPILOT_VERSION)
    sub.run(0.1)
    (version,) = sub.gcs.of_type(ev.AutopilotVersion, t)
    assert version.flight_sw_version == ARDUPILOT_VERSION
    assert (version.flight_sw_version >> 24, version.flight_sw_version >> 16 & 0xFF) == (4, 5)


def test_request_data_stream_sets_a_group_under_ardupilot_and_is_ignored_by_px4():
    for personality, expected_hz in (("ardusub", 2.0), ("px4", 50.0)):
        pair = SystemPair("bluerov2_heavy", bridge=BridgeConfig(personality=personality))
        pair.gcs.heartbeat()
        pair.gcs.send(ev.RequestDataStream(target_system=1, target_component=1, req_stream_id=MavDataStream.EXTRA1,
                                           req_message_rate=2, start_stop=1))
        pair.run(1.0)
        t = pair.now
        pair.run(5.0)
        times = [when for when, _ in pair.gcs.timed(ev.Attitude, t)]
        rate = (len(times) - 1) / (times[-1] - times[0])
        assert rate == pytest.approx(expected_hz, rel=0.1), personality


def test_request_data_stream_stop_stops_the_group(sub):
    sub.gcs.send(ev.RequestDataStream(target_system=1, target_component=1, req_stream_id=MavDataStream.POSITION,
                                      req_message_rate=0, start_stop=0))
    sub.run(0.2)
    t = sub.now
    sub.run(2.0)
    assert sub.gcs.of_type(ev.GlobalPositionInt, t) == [] and sub.gcs.of_type(ev.Odometry, t) == []
    assert sub.gcs.of_type(ev.Attitude, t)                            # another group goes on


@pytest.mark.parametrize("personality", ["px4", "ardusub"])
def test_battery_status_from_the_vehicle_reaches_the_gcs(personality):
    core = BridgeCore(vehicle_params("bluerov2_heavy"), BridgeConfig(personality=personality))
    battery = ev.BatteryStatus(id=0, voltages=(16_100, *(0xFFFF,) * 9), current_battery=1_250, battery_remaining=81,
                               source_system=1, source_component=1)
    assert core.on_vehicle(battery, 0.0).to_gcs == [battery]


@pytest.mark.parametrize("vehicle,mav_type,guided,family", [
    ("cybership2", MavType.SURFACE_BOAT, 15, "Rover"),          # ArduRover numbers GUIDED 15
    ("as500", MavType.AIRSHIP, None, "Blimp"),                  # Blimp has no GUIDED
])
def test_other_kinds_take_their_ardupilot_family_mode_table(vehicle, mav_type, guided, family):
    params = load_vehicle(f"configs/vehicles/{vehicle}.toml")
    persona = personality_for("ardusub", params.kind)
    assert (persona.mav_type, persona.family) == (mav_type, family)
    pair = SystemPair(vehicle, bridge=ARDUSUB)
    pair.gcs.heartbeat()
    pair.run(0.3)
    t = pair.now
    pair.gcs.command(SET_MODE, 1, guided if guided is not None else 4)   # Blimp 4 is RTL: refused
    pair.run(0.1)
    assert ack(pair, SET_MODE, t) == (MavResult.ACCEPTED if guided is not None else MavResult.UNSUPPORTED)
    hb = last_heartbeat(pair)
    assert hb.type == mav_type
    assert mode_seen_by_pymavlink(hb) == ("GUIDED" if guided is not None else "MANUAL")
    assert (Mode.OFFBOARD in persona.modes) is (guided is not None)


def test_an_unknown_personality_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown personality 'apm'"):
        personality_for("apm", "rov")
