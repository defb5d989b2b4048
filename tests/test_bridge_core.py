"""BridgeCore, the bridge's pure state machine: events in, events out, time passed in (no sleeping)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_bridge.core import BridgeCore
from gcs_bridge.model import load_vehicle
from protocols.mavlink import events as ev
from protocols.mavlink.enums import MavAutopilot, MavCmd, MavResult
from tests.conftest import VEHICLES

MAV_AUTOPILOT_PX4 = MavAutopilot.PX4
MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_SET_MODE = MavCmd.COMPONENT_ARM_DISARM, MavCmd.DO_SET_MODE
MAV_RESULT_ACCEPTED, MAV_RESULT_UNSUPPORTED = MavResult.ACCEPTED, MavResult.UNSUPPORTED
MAV_RESULT_TEMPORARILY_REJECTED = MavResult.TEMPORARILY_REJECTED

GCS = dict(source_system=245, source_component=190)


@pytest.fixture
def rov():
    return BridgeCore(load_vehicle(VEHICLES / "bluerov2_heavy.toml"))


def odometry(t_s, v=(0.0, 0.0, 0.0), w=(0.0, 0.0, 0.0), q=(1.0, 0.0, 0.0, 0.0)):
    return ev.Odometry(time_usec=round(t_s * 1e6), frame_id=1, child_frame_id=12, position_m=(0, 0, 0),
                       q=q, velocity_m_s=v, angular_velocity_rad_s=w, source_system=1, source_component=1)


def velocity_body(vx, vy, vz, yaw_rate=0.0):  # what MAVSDK's set_velocity_body sends
    return ev.SetPositionTargetLocalNed(time_boot_ms=0, coordinate_frame=8, type_mask=1479,
                                        velocity_m_s=(vx, vy, vz), yaw_rate_rad_s=yaw_rate,
                                        target_system=1, target_component=1, **GCS)


def command(cmd, *p):
    params = tuple(p) + (0.0,) * (7 - len(p))
    return ev.CommandLong(command=cmd, params=params, target_system=1, target_component=1, **GCS)


def acks(out):
    return [(e.command, e.result) for e in out.to_gcs if isinstance(e, ev.CommandAck)]


def hil(out):
    return [e for e in out.to_vehicle if isinstance(e, ev.HilActuatorControls)]


def texts(out):
    return [e.text for e in out.to_gcs if isinstance(e, ev.StatusText)]


def armed_core(core, t=0.0):
    """Telemetry, a zero setpoint (the stream OFFBOARD needs), OFFBOARD, ARM."""
    core.on_vehicle(odometry(t), t)
    core.on_gcs(velocity_body(0.0, 0.0, 0.0), t)
    assert acks(core.on_gcs(command(MAV_CMD_DO_SET_MODE, 1.0, 6.0), t)) == [(176, MAV_RESULT_ACCEPTED)]
    assert acks(core.on_gcs(command(MAV_CMD_COMPONENT_ARM_DISARM, 1.0), t)) == [(400, MAV_RESULT_ACCEPTED)]
    return core


def test_heartbeat_identity_and_disarmed_start(rov):
    out = rov.tick(0.0)
    hb = [e for e in out.to_gcs if isinstance(e, ev.Heartbeat)]
    assert len(hb) == 1 and hb[0].autopilot == MAV_AUTOPILOT_PX4 and hb[0].type == 12  # SUBMARINE
    assert hb[0].base_mode & 128 == 0
    assert not rov.armed


def test_each_telemetry_sample_is_answered_with_its_timestamp_and_zero_while_disarmed(rov):
    out = rov.on_vehicle(odometry(1.25), 0.0)
    (cmd,) = hil(out)
    assert cmd.time_usec == 1_250_000 and cmd.mode & 128 == 0 and not any(cmd.controls)
    fwd = [e for e in out.to_gcs if isinstance(e, ev.Odometry)]
    assert fwd, "telemetry is forwarded to the GCS"


def test_arming_needs_telemetry(rov):
    out = rov.on_gcs(command(MAV_CMD_COMPONENT_ARM_DISARM, 1.0), 0.0)
    assert acks(out) == [(400, MAV_RESULT_TEMPORARILY_REJECTED)]
    assert not rov.armed and "no vehicle telemetry" in texts(out)[0]


def test_setpoint_drives_thrusters_in_the_commanded_direction(rov):
    armed_core(rov)
    rov.on_gcs(velocity_body(0.5, 0.0, 0.0), 0.0)
    cmd = hil(rov.on_vehicle(odometry(0.01), 0.01))[0]
    assert cmd.mode & 128
    tau = rov.view().tau_achieved
    assert tau is not None and tau[0] > 1.0 and abs(tau[1]) < 1e-6 * tau[0] + 1e-9
    assert all(-1.0 <= c <= 1.0 for c in cmd.controls) and any(cmd.controls)


def test_mavsdk_offboard_start_is_acknowledged_and_reported(rov):
    out = rov.on_gcs(command(MAV_CMD_DO_SET_MODE, 1.0, 6.0, 0.0), 0.0)    # no setpoint stream yet: as PX4
    assert acks(out) == [(176, MAV_RESULT_TEMPORARILY_REJECTED)] and any("offboard refused" in t for t in texts(out))
    assert rov.heartbeat().custom_mode == 3 << 16                           # still POSITION
    assert not rov.on_gcs(velocity_body(0.3, 0.0, 0.0), 0.1).setpoint_accepted   # proof of life, not followed
    assert rov.counters.setpoints_ignored_in_mode == 1
    out = rov.on_gcs(command(MAV_CMD_DO_SET_MODE, 1.0, 6.0, 0.0), 0.5)    # 0.4 s later: the stream is alive
    assert acks(out) == [(176, MAV_RESULT_ACCEPTED)]
    assert acks(rov.on_gcs(command(MAV_CMD_DO_SET_MODE, 1.0, 6.0, 0.0), 1.2)) == [(176, MAV_RESULT_ACCEPTED)]
    hb = rov.heartbeat()
    assert hb.custom_mode == 6 << 16   # MAVSDK reads OFFBOARD from the PX4 main mode
    assert acks(rov.on_gcs(command(4242), 0.0)) == [(4242, MAV_RESULT_UNSUPPORTED)]


def test_setpoint_loss_ramps_to_zero_within_timeout_plus_ramp(rov):
    armed_core(rov)
    rov.on_gcs(velocity_body(0.4, 0.2, 0.0), 0.0)
    rov.on_vehicle(odometry(0.5), 0.5)
    assert rov.view().nu_d[0] == pytest.approx(0.4)
    rov.on_vehicle(odometry(0.95), 0.95)         # telemetry keeps coming
    out = rov.tick(1.2)                          # 1 s timeout passed
    assert any("setpoint stream lost" in t for t in texts(out))
    rov.on_vehicle(odometry(1.5), 1.5)           # 0.5 s into the 1 s ramp
    assert rov.view().nu_d[0] == pytest.approx(0.2) and rov.view().nu_d[1] == pytest.approx(0.1)
    rov.on_gcs(velocity_body(0.1, 0.0, 0.0), 1.6)   # a new stream during the ramp takes over at once
    rov.on_vehicle(odometry(1.7), 1.7)
    assert rov.view().nu_d[0] == pytest.approx(0.1)
    said = []
    for k in range(18, 40):                      # lost again at 2.6 s, and the ramp runs out: HOLD, as PX4's
        said += texts(rov.on_vehicle(odometry(k / 10), k / 10))     # offboard loss does
    assert np.all(rov.view().nu_d == 0) and rov.view().state.mode.value == "hold" and rov.armed
    assert any("holding" in t for t in said)
    assert not rov.on_gcs(velocity_body(0.1, 0.0, 0.0), 4.0).setpoint_accepted   # OFFBOARD must be asked again
    assert acks(rov.on_gcs(command(MAV_CMD_DO_SET_MODE, 1.0, 6.0), 4.1)) == [(176, MAV_RESULT_ACCEPTED)]
    assert rov.on_gcs(velocity_body(0.1, 0.0, 0.0), 4.2).setpoint_accepted


def test_the_setpoint_loss_action_can_disarm(rov):
    armed_core(rov)
    rov.on_gcs(ev.ParamSet(param_id="SP_LOSS_ACT", value=1.0, param_type=9, target_system=1, **GCS), 0.0)
    rov.on_gcs(velocity_body(0.4, 0.0, 0.0), 0.0)
    said, last = [], None
    for k in range(1, 24):                                   # telemetry goes on; the stream stopped at 0 s
        last = rov.on_vehicle(odometry(k / 10), k / 10)
        said += texts(last)
    assert not rov.armed and any("disarmed (SP_LOSS_ACT 1)" in t for t in said)   # after timeout + ramp
    assert last is not None and not any(hil(last)[-1].controls)


def test_telemetry_loss_zeroes_thrusters_disarms_and_recovers_without_a_kick(rov):
    armed_core(rov)
    rov.on_gcs(velocity_body(0.5, 0.0, 0.0), 0.0)
    for k in range(1, 50):
        rov.on_vehicle(odometry(k * 0.01), k * 0.01)
        rov.on_gcs(velocity_body(0.5, 0.0, 0.0), k * 0.01)
    assert np.any(rov.view().integral_z != 0)
    out = rov.tick(0.49 + 0.31)
    zero = hil(out)
    assert zero and not any(zero[0].controls)
    assert any("telemetry lost" in t for t in texts(out))
    assert rov.heartbeat().system_status == 5                # CRITICAL while it lasts
    assert any("disarmed" in t for t in texts(out))
    assert np.all(rov.view().integral_z == 0)                    # no wound-up integrator on return
    assert not rov.armed                                     # disarmed: thrust again only after re-arming
    rov.on_gcs(velocity_body(0.5, 0.0, 0.0), 0.85)
    back = rov.on_vehicle(odometry(0.9), 0.9)
    assert any("telemetry back" in t for t in texts(back)) and not any(hil(back)[0].controls)
    assert acks(rov.on_gcs(command(MAV_CMD_COMPONENT_ARM_DISARM, 1.0), 0.91)) == [(400, MAV_RESULT_ACCEPTED)]
    rov.on_gcs(velocity_body(0.5, 0.0, 0.0), 0.92)
    resumed = rov.on_vehicle(odometry(0.93), 0.93)
    assert any(hil(resumed)[0].controls)


def test_parameters_list_set_and_refuse(rov):
    out = rov.on_gcs(ev.ParamRequestList(target_system=1, target_component=1, **GCS), 0.0)
    values = [e for e in out.to_gcs if isinstance(e, ev.ParamValue)]
    assert len(values) == len(rov.parameters.table) and [v.param_index for v in values] == list(range(len(values)))
    assert all(v.param_count == len(values) for v in values)
    names = {v.param_id: v.value for v in values}
    assert names["TR_KD_U"] == pytest.approx(float(rov.params.gains["transformed"].k_D[0]))
    out = rov.on_gcs(ev.ParamSet(param_id="TR_KD_U", value=7.5, param_type=9, target_system=1, **GCS), 0.0)
    echo = [e for e in out.to_gcs if isinstance(e, ev.ParamValue)]
    assert echo[0].value == pytest.approx(7.5)
    assert rov.parameters.controller.law.gains.k_D[0] == pytest.approx(7.5)          # live, for the next step
    out = rov.on_gcs(ev.ParamSet(param_id="TR_KD_U", value=-1.0, param_type=9, target_system=1, **GCS), 0.0)
    echo = [e for e in out.to_gcs if isinstance(e, ev.ParamValue)]
    assert echo[0].value == pytest.approx(7.5) and "refused" in texts(out)[0]
    out = rov.on_gcs(ev.ParamSet(param_id="CTL_TYPE", value=1.0, param_type=9, target_system=1, **GCS), 0.0)
    assert rov.parameters.controller.law.name == "classical"
    read = rov.on_gcs(ev.ParamRequestRead(param_id="CTL_TYPE", target_system=1, **GCS), 0.0)
    assert [e.value for e in read.to_gcs if isinstance(e, ev.ParamValue)] == [1.0]


def test_bad_and_foreign_setpoints(rov):
    armed_core(rov)
    nan = ev.SetPositionTargetLocalNed(time_boot_ms=0, coordinate_frame=8, type_mask=1479,
                                       velocity_m_s=(math.nan, 0.0, 0.0), target_system=1, target_component=1, **GCS)
    out = rov.on_gcs(nan, 0.0)
    assert rov.counters.setpoints_rejected == 1 and any("rejected" in t for t in texts(out))
    foreign = ev.SetPositionTargetLocalNed(time_boot_ms=0, coordinate_frame=8, type_mask=1479,
                                           velocity_m_s=(0.3, 0, 0), target_system=7, target_component=1, **GCS)
    rov.on_gcs(foreign, 0.0)
    assert rov.counters.foreign_target == 1 and rov.counters.setpoints_accepted == 0
    rov.on_gcs(velocity_body(50.0, 0.0, 0.0), 0.0)
    rov.on_vehicle(odometry(0.01), 0.01)
    assert rov.counters.setpoints_clamped == 1
    assert rov.view().nu_d[0] == pytest.approx(rov.settings.max_twist[0])


def test_ftp_is_refused_so_mavproxy_falls_back_to_param_list(rov):
    req = ev.FileTransferProtocol(target_system=1, target_component=1, payload=bytes([7, 0, 0, 4]) + bytes(247),
                                  **GCS)
    out = rov.on_gcs(req, 0.0)
    (nak,) = [e for e in out.to_gcs if isinstance(e, ev.FileTransferProtocol)]
    assert nak.payload[3] == 129   # NAK opcode


@pytest.mark.parametrize("opcode", [128, 129])   # ACK, NAK: replies, which a GCS should never send to a vehicle
def test_an_ftp_reply_from_the_gcs_is_dropped_not_answered(rov, opcode):
    reply = ev.FileTransferProtocol(target_system=1, target_component=1,
                                    payload=bytes([7, 0, 0, opcode]) + bytes(247), **GCS)
    assert rov.on_gcs(reply, 0.0).to_gcs == []


def test_commands_stay_finite_and_bounded_on_wild_telemetry(rov):
    armed_core(rov)
    rng = np.random.default_rng(0)
    rov.on_gcs(velocity_body(0.8, -0.6, 0.5, 0.7), 0.0)
    for k in range(1, 300):
        q = rng.normal(size=4)
        t = k * 0.01 if k % 7 else (k - 3) * 0.01   # some timestamps go backwards
        out = rov.on_vehicle(odometry(t, v=tuple(rng.normal(size=3) * 3), w=tuple(rng.normal(size=3) * 2),
                                      q=tuple(q / np.linalg.norm(q))), k * 0.01)
        for cmd in hil(out):
            assert all(math.isfinite(c) and -1.0 <= c <= 1.0 for c in cmd.controls)
    assert rov.counters.duplicate_telemetry > 0


def test_shutdown_sends_zero(rov):
    armed_core(rov)
    rov.on_gcs(velocity_body(0.5, 0.0, 0.0), 0.0)
    rov.on_vehicle(odometry(0.01), 0.01)
    out = rov.shutdown()
    assert not any(hil(out)[0].controls) and not rov.armed


def test_wrench_box_vehicle_outputs_normalised_wrench():
    core = BridgeCore(load_vehicle(VEHICLES / "as500.toml"))
    armed_core(core)
    core.on_gcs(velocity_body(1.0, 0.0, 0.0), 0.0)
    cmd = hil(core.on_vehicle(odometry(0.01), 0.01))[0]
    box = core.params.wrench_box_max_abs
    assert np.allclose(np.array(cmd.controls[:6]) * box, core.view().tau_achieved)


def test_thruster_failure_reallocates_and_reports(rov):
    armed_core(rov)
    rov.on_gcs(velocity_body(0.3, 0.0, 0.2), 0.0)
    healthy = np.ones(8, dtype=bool)
    healthy[4] = False
    out = rov.set_thruster_health(healthy, 0.0)
    assert any("thrusters out: M5" in t for t in texts(out)), out
    cmd = hil(rov.on_vehicle(odometry(0.01), 0.01))[0]
    esc = rov.params.thrusters[4].esc_index
    assert cmd.controls[esc] == 0.0 and any(cmd.controls)
    two = healthy.copy()
    two[6] = False                                   # both right-side verticals: roll/heave/sway coupled
    out = rov.set_thruster_health(two, 0.1)
    assert any("cannot hold" in t for t in texts(out))


def test_external_twist_is_validated_like_mavlink(rov):
    armed_core(rov)
    rov.accept_twist((0.2, None, None, None, None, 0.1), 0.0)
    rov.on_vehicle(odometry(0.01), 0.01)
    assert rov.view().nu_d[0] == pytest.approx(0.2) and rov.view().nu_d[5] == pytest.approx(0.1)
    out = rov.accept_twist((math.nan, 0, 0, 0, 0, 0), 0.02)
    assert rov.counters.setpoints_rejected == 1 and texts(out)


def test_attitude_and_local_position_drive_the_loop_without_odometry(rov):
    yaw = math.pi / 2
    rov.on_vehicle(ev.Attitude(time_boot_ms=10, roll_rad=0.0, pitch_rad=0.0, yaw_rad=yaw,
                               body_rates_rad_s=(0.0, 0.0, 0.1)), 0.0)
    out = rov.on_vehicle(ev.LocalPositionNed(time_boot_ms=10, position_m=(0, 0, 0), velocity_m_s=(0.0, 0.5, 0.0)),
                         0.0)
    (cmd,) = hil(out)
    assert cmd.time_usec == 10_000
    nu = rov.view().telemetry.nu
    assert nu[0] == pytest.approx(0.5) and nu[5] == pytest.approx(0.1)   # east = forward
    rov.on_vehicle(odometry(0.02), 0.02)           # once ODOMETRY flows, the fallback stops driving
    assert hil(rov.on_vehicle(ev.LocalPositionNed(time_boot_ms=30, position_m=(0, 0, 0),
                                                  velocity_m_s=(0, 0, 0)), 0.03)) == []


def test_px4_do_set_actuator_output():
    from gcs_bridge.core import BridgeConfig
    MAV_CMD_DO_SET_ACTUATOR = MavCmd.DO_SET_ACTUATOR

    core = BridgeCore(load_vehicle(VEHICLES / "bluerov2_heavy.toml"), BridgeConfig(output="do_set_actuator"))
    armed_core(core)
    core.on_gcs(velocity_body(0.4, 0.0, 0.0), 0.0)
    out = core.on_vehicle(odometry(0.01), 0.01)
    first, second = [e for e in out.to_vehicle if isinstance(e, ev.CommandLong)]   # 8 thrusters: two sets
    assert first.command == second.command == MAV_CMD_DO_SET_ACTUATOR
    assert first.params[6] == 0.0 and second.params[6] == 1.0      # actuators 1..6, then 7..12
    values = list(first.params[:6]) + list(second.params[:2])
    hil_core = BridgeCore(load_vehicle(VEHICLES / "bluerov2_heavy.toml"))
    armed_core(hil_core)
    hil_core.on_gcs(velocity_body(0.4, 0.0, 0.0), 0.0)
    expected = hil(hil_core.on_vehicle(odometry(0.01), 0.01))[0].controls[:8]
    assert values == pytest.approx(list(expected)) and any(values)


def test_gcs_allow_list_ignores_other_systems():
    from gcs_bridge.core import BridgeConfig

    core = BridgeCore(load_vehicle(VEHICLES / "bluerov2_heavy.toml"),
                      BridgeConfig(gcs_allowed_systems=frozenset({245})))
    core.on_vehicle(odometry(0.0), 0.0)
    intruder = ev.CommandLong(command=400, params=(1.0,) + (0.0,) * 6, target_system=1, target_component=1,
                              source_system=66, source_component=190)
    assert acks(core.on_gcs(intruder, 0.0)) == [] and not core.armed
    core.on_gcs(ev.SetPositionTargetLocalNed(time_boot_ms=0, coordinate_frame=12, type_mask=1479,
                                             velocity_m_s=(0.5, 0, 0), target_system=1, source_system=66), 0.0)
    assert core.counters.foreign_source == 2 and core.counters.setpoints_accepted == 0
    armed_core(core)                                   # from 245 (GCS): accepted
    assert core.armed


def test_time_faults_never_divide_by_zero_or_blow_up_the_integrator(rov):
    """Telemetry timestamps that repeat, jump backwards or jump far forwards (a paused sender): dt is
    0 for the first two and at most 0.1 s for the last, so z grows by at most 0.1·ν̃ per sample."""
    armed_core(rov)
    rov.on_gcs(velocity_body(0.5, 0.0, 0.0), 0.0)
    rov.on_vehicle(odometry(1.00), 0.01)
    z0 = rov.view().integral_z.copy()
    rov.on_vehicle(odometry(1.00), 0.02)                       # duplicate
    rov.on_vehicle(odometry(0.50), 0.03)                       # backwards
    assert np.array_equal(rov.view().integral_z, z0) and rov.counters.duplicate_telemetry == 2
    rov.on_vehicle(odometry(0.51), 0.04)
    rov.on_vehicle(odometry(500.0), 0.05)                      # 500 s forward: integrates as 0.1 s
    step = np.abs(rov.view().integral_z - z0).max()
    assert step <= 0.1 * 0.5 + 0.01 * 0.5 + 1e-9
    for cmd in hil(rov.on_vehicle(odometry(500.01), 0.06)):
        assert all(math.isfinite(c) and -1 <= c <= 1 for c in cmd.controls)


def test_a_failure_parameter_declares_thrusters_failed(rov):
    armed_core(rov)
    out = rov.on_gcs(ev.ParamSet(param_id="THR_FAILED", value=float(1 << 2), param_type=9, target_system=1,
                                 **GCS), 0.0)
    assert any("thrusters out: M3" in t for t in texts(out))
    assert list(rov.view().healthy) == [True, True, False, True, True, True, True, True]
    out = rov.on_gcs(ev.ParamSet(param_id="THR_FAILED", value=0.0, param_type=9, target_system=1, **GCS), 0.1)
    assert rov.view().healthy.all() and any("thrusters out: none" in t for t in texts(out))
    out = rov.on_gcs(ev.ParamSet(param_id="THR_FAILED", value=256.0, param_type=9, target_system=1, **GCS), 0.2)
    assert any("refused" in t for t in texts(out)) and rov.view().healthy.all()


def test_hold_zeroes_the_twist_and_refuses_setpoints_until_another_mode(rov):
    armed_core(rov)
    assert rov.on_gcs(velocity_body(0.4, 0.0, 0.0), 0.0).setpoint_accepted
    rov.on_vehicle(odometry(0.01), 0.01)
    assert rov.view().nu_d[0] == pytest.approx(0.4)
    assert acks(rov.on_gcs(command(MAV_CMD_DO_SET_MODE, 1.0, 4.0, 3.0), 0.02)) == [(176, MAV_RESULT_ACCEPTED)]
    hb = rov.heartbeat()
    assert hb.custom_mode == (4 << 16) | (3 << 24)          # PX4 AUTO.LOITER, which MAVSDK decodes as HOLD
    ignored = rov.counters.setpoints_ignored_in_mode
    out = rov.on_gcs(velocity_body(0.4, 0.0, 0.0), 0.03)
    assert not out.setpoint_accepted and rov.counters.setpoints_ignored_in_mode == ignored + 1
    assert not texts(out)                                   # told once a second at most: armed_core's was
    rov.on_vehicle(odometry(0.04), 0.04)
    assert np.all(rov.view().nu_d == 0) and rov.armed           # holds: zero twist, still armed
    rov.on_gcs(command(MAV_CMD_DO_SET_MODE, 1.0, 6.0, 0.0), 0.05)  # offboard again (the stream is alive)
    assert rov.on_gcs(velocity_body(0.2, 0.0, 0.0), 0.06).setpoint_accepted
    rov.on_vehicle(odometry(0.07), 0.07)
    assert rov.view().nu_d[0] == pytest.approx(0.2)


def test_the_output_back_end_is_chosen_once_and_the_commands_are_always_reported():
    from gcs_bridge.core import BridgeConfig

    params = load_vehicle(VEHICLES / "bluerov2_heavy.toml")
    outs = {}
    for output in ("hil", "do_set_actuator", "dronecan"):
        core = BridgeCore(params, BridgeConfig(output=output))
        armed_core(core)
        core.on_gcs(velocity_body(0.4, 0.0, 0.0), 0.0)
        outs[output] = core.on_vehicle(odometry(0.01), 0.01)
    assert [type(e) for e in outs["hil"].to_vehicle] == [ev.HilActuatorControls]
    assert [type(e) for e in outs["do_set_actuator"].to_vehicle] == [ev.CommandLong, ev.CommandLong]
    assert outs["dronecan"].to_vehicle == []                    # the CAN link sends these
    (can_command,) = outs["dronecan"].actuator_commands
    (hil_command,) = outs["hil"].actuator_commands
    assert can_command.armed and can_command.time_usec == 10_000
    np.testing.assert_array_equal(can_command.channels, hil_command.channels)
    assert list(outs["hil"].to_vehicle[0].controls) == can_command.channels.tolist()
    with pytest.raises(ValueError, match="output must be one of"):
        BridgeCore(params, BridgeConfig(output="pwm"))


def test_the_view_is_a_snapshot_that_later_calls_do_not_change(rov):
    armed_core(rov)
    rov.on_gcs(velocity_body(0.4, 0.0, 0.0), 0.0)
    rov.on_vehicle(odometry(0.01), 0.01)
    before = rov.view()
    channels, nu_d, accepted = before.channels.copy(), before.nu_d.copy(), before.counters.setpoints_accepted
    rov.on_gcs(velocity_body(-0.3, 0.1, 0.0), 0.02)
    rov.on_vehicle(odometry(0.03), 0.03)
    assert np.array_equal(before.channels, channels) and np.array_equal(before.nu_d, nu_d)
    assert before.counters.setpoints_accepted == accepted == rov.view().counters.setpoints_accepted - 1
    assert rov.view().nu_d[0] == pytest.approx(-0.3)


def test_an_absolute_yaw_setpoint_is_refused_with_its_reason_not_flown_in_part(rov):
    armed_core(rov)
    rov.on_gcs(velocity_body(0.2, 0.0, 0.0), 0.0)
    with_yaw = ev.SetPositionTargetLocalNed(time_boot_ms=0, coordinate_frame=8, type_mask=1479 & ~1024,
                                            velocity_m_s=(0.5, 0.0, 0.0), yaw_rad=1.0, target_system=1,
                                            target_component=1, **GCS)
    out = rov.on_gcs(with_yaw, 0.05)
    assert not out.setpoint_accepted and rov.counters.setpoints_rejected == 1
    assert any("absolute yaw is not flown" in t for t in texts(out))
    assert rov.view().twist_setpoint_B[0] == pytest.approx(0.2)     # the last flyable setpoint still holds


def test_a_long_statustext_goes_out_in_chunks_not_cut(rov):
    name = "CL_KD_U" if "classical" in rov.params.gains else "TR_KD_U"
    out = rov.on_gcs(ev.ParamSet(param_id=name, value=float("inf"), param_type=9, target_system=1, **GCS), 0.0)
    chunks = [e for e in out.to_gcs if isinstance(e, ev.StatusText)]
    text = "".join(c.text for c in chunks)
    assert text == f"{name} refused: not a finite number"           # 33 characters: one frame, id 0
    assert [c.id for c in chunks] == [0]
    out = rov.set_thruster_health(np.array([False] * 7 + [True]), 0.1)      # seven names: > 50 characters
    groups: dict[int, list[ev.StatusText]] = {}
    for e in out.to_gcs:
        if isinstance(e, ev.StatusText) and e.id:
            groups.setdefault(e.id, []).append(e)
    (chunked,) = [g for g in groups.values() if g[0].text.startswith("thrusters out")]
    assert [c.chunk_seq for c in chunked] == list(range(len(chunked))) and len(chunked) >= 2
    names = [t.name for t in rov.params.thrusters[:7]]
    assert "".join(c.text for c in chunked) == f"thrusters out: {', '.join(names)}"


@pytest.mark.parametrize("params, result", [
    ((1.0, 6.0, 0.0), MAV_RESULT_ACCEPTED),          # OFFBOARD (MAVSDK's offboard.start)
    ((129.0, 4.0, 3.0), MAV_RESULT_ACCEPTED),        # AUTO.LOITER with the armed flag (MAVSDK's offboard.stop)
    ((1.0, 4.0, 5.0), MAV_RESULT_UNSUPPORTED),       # AUTO.RTL (MAVSDK's return_to_launch): not flown
    ((1.0, 4.0, 4.0), MAV_RESULT_UNSUPPORTED),       # AUTO.MISSION
    ((1.0, 4.0, 6.0), MAV_RESULT_UNSUPPORTED),       # AUTO.LAND
    ((1.0, 2.0, 0.0), MAV_RESULT_UNSUPPORTED),       # ALTCTL
    ((0.0, 6.0, 0.0), MAV_RESULT_UNSUPPORTED),       # no CUSTOM_MODE_ENABLED: not a PX4 mode
    ((1.0, math.nan, 0.0), MAV_RESULT_UNSUPPORTED),
])
def test_modes_the_bridge_cannot_fly_are_refused_not_mapped(rov, params, result):
    rov.on_gcs(velocity_body(0.0, 0.0, 0.0), 0.0)             # a live stream: OFFBOARD may be entered
    before = rov.heartbeat().custom_mode
    assert acks(rov.on_gcs(command(MAV_CMD_DO_SET_MODE, *params), 0.0)) == [(176, result)]
    if result == MAV_RESULT_UNSUPPORTED:
        assert rov.heartbeat().custom_mode == before          # the heartbeat reports the mode really flown
    else:
        assert rov.heartbeat().custom_mode >> 16 & 0xFF == int(params[1])


@pytest.mark.parametrize("wall_per_vehicle_s", [0.1, 3.0])
def test_the_feed_forward_is_the_same_whether_the_vehicle_runs_faster_or_slower_than_real_time(wall_per_vehicle_s):
    """A lockstep simulator's clock runs at any speed against the shell's: ν̇_d is taken on the vehicle's
    clock, so the commands are those of a real-time run, step for step."""
    def fly(wall_scale):
        core = BridgeCore(load_vehicle(VEHICLES / "bluerov2_heavy.toml"))
        armed_core(core)
        taus = []
        for k in range(1, 121):                                  # 100 Hz telemetry, a 20 Hz ramp of setpoints
            t_vehicle = 0.01 * k
            now = t_vehicle * wall_scale
            core.on_vehicle(odometry(t_vehicle), now)
            taus.append(core.view().tau_cmd.copy())
            if k % 5 == 0:
                core.on_gcs(velocity_body(0.002 * k, 0.0, 0.0), now + 0.2 * 0.01 * wall_scale)
        return np.array(taus)

    real_time = fly(1.0)
    assert np.abs(np.diff(real_time[:, 0])).max() > 0        # the ramp's feed-forward is in the commands
    np.testing.assert_allclose(fly(wall_per_vehicle_s), real_time, rtol=1e-12, atol=1e-12)
