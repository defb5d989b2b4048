"""The whole chain at the protocol level, in memory: a GCS codec, `BridgeCore` and the simulated vehicle
joined by `gcs_bridge.testing.SystemPair` (bytes really encoded and decoded on both links, one explicit
clock). These were process tests in tests/test_sitl_chain.py; what needs a process stayed there."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_bridge.model.plant import initial_state
from gcs_bridge.testing import ARMED_FLAG, SystemPair
from protocols.mavlink import events as ev
from protocols.mavlink.enums import MavCmd
from sim_vehicle.config import SensorNoise, SimConfig

MAV_STATE_CRITICAL = 5
TICK = 0.005                     # the service's tick period: a timer fires at most this late
EPS = 1e-9


def body_twist(o: ev.Odometry) -> np.ndarray:
    return np.array([*o.velocity_m_s, *o.angular_velocity_rad_s])


def stream_velocity(u: float, v: float = 0.0, w: float = 0.0, r: float = 0.0):
    return lambda pair: pair.gcs.velocity(u, v, w, r)


CONVERGENCE = [
    # vehicle, simulator scenario, setpoint (u, v, w, yaw rate)
    ("bluerov2_heavy", SimConfig(rate_hz=100), (0.3, -0.15, 0.1, 0.2)),
    ("cybership2", SimConfig(rate_hz=100), (0.15, 0.0, 0.0, 0.03)),
    ("as500", SimConfig(rate_hz=500, thruster_time_constant_s=0.0), (1.0, 0.0, 0.3, 0.05)),
]


@pytest.mark.parametrize("vehicle,sim,setpoint", CONVERGENCE, ids=[c[0] for c in CONVERGENCE])
def test_velocity_tracking_converges_over_mavlink(vehicle, sim, setpoint):
    pair = SystemPair(vehicle, sim=sim)
    pair.gcs.arm_when_ready()
    start = pair.now
    pair.run(15.0, every=stream_velocity(*setpoint))
    target = np.zeros(6)
    target[[0, 1, 2, 5]] = setpoint
    odometry = pair.gcs.timed(ev.Odometry)
    late = [body_twist(o) for t, o in odometry if t > pair.now - 3.0]
    assert 148 <= len(late) <= 151                      # 100 Hz telemetry forwarded at 50 Hz
    err = np.abs(np.mean(late, axis=0) - target)
    scale = np.maximum(np.abs(target), 0.05)
    assert np.all(err < 0.05 * scale + 0.005), f"{vehicle}: mean error {err} for target {target}"
    # what the GCS saw is the truth (no noise): the simulator's own state agrees
    assert np.all(np.abs(pair.truth_twist() - target) < 0.05 * scale + 0.005), pair.truth_twist()
    assert pair.unanswered_steps == 0                   # every ODOMETRY answered before its step, as lockstep
    assert pair.core.counters.control_steps >= round(15.0 * sim.rate_hz) - 1
    assert odometry[0][0] < start + 0.1


def test_manual_control_is_scaled_to_the_vehicles_limits():
    pair = SystemPair("bluerov2_heavy")
    pair.gcs.arm_when_ready()
    pair.gcs.command(MavCmd.DO_SET_MODE, 1.0, 3.0)          # POSITION: the pilot's sticks, not OFFBOARD's stream
    # half stick forward, no extension axes: u_d = 0.5 · MAX_U; z = 0 is neutral (spec range ±1000)
    pair.run(6.0, every=lambda p: p.gcs.manual(x=500, y=0, z=0, r=0))
    max_u = next(e.value for e in pair.gcs.request_params() if e.param_id == "MAX_U")
    u = np.mean([o.velocity_m_s[0] for o in pair.gcs.of_type(ev.Odometry)[-20:]])
    assert u == pytest.approx(0.5 * max_u, rel=0.05)
    assert pair.bridge_view().nu_d[0] == pytest.approx(0.5 * max_u, rel=1e-6)
    # the other axes stay at zero
    assert np.allclose(pair.truth_twist()[1:], 0.0, atol=0.01)


def test_parameters_change_the_controller_live():
    pair = SystemPair("bluerov2_heavy")
    pair.gcs.arm_when_ready()
    values = pair.gcs.request_params()
    count = values[0].param_count
    assert count == len(values) and sorted(v.param_index for v in values) == list(range(count))
    assert {"CTL_TYPE", "TR_KD_U", "MAX_U", "SP_TIMEOUT", "TLM_TIMEOUT"} <= {v.param_id for v in values}
    pair.gcs.param_set("MAX_U", 0.1)
    _, echo = pair.run_until(lambda e: isinstance(e, ev.ParamValue) and e.param_id == "MAX_U" and e.value < 0.2, 0.1)
    assert isinstance(echo, ev.ParamValue) and echo.value == pytest.approx(0.1)
    pair.run(6.0, every=stream_velocity(0.3))
    u = np.mean([o.velocity_m_s[0] for o in pair.gcs.of_type(ev.Odometry)[-20:]])
    assert u == pytest.approx(0.1, abs=0.01)            # clamped to the new limit
    assert pair.core.counters.setpoints_clamped > 0
    assert "setpoint clamped to MAX_* limits" in pair.gcs.texts()
    before = pair.now
    pair.gcs.param_set("TR_KD_U", -3.0)
    pair.run_until(lambda e: isinstance(e, ev.StatusText) and "TR_KD_U refused" in e.text, 0.1)
    echo_kd = [e for e in pair.gcs.of_type(ev.ParamValue, before) if e.param_id == "TR_KD_U"]
    assert echo_kd and echo_kd[-1].value > 0             # the echo carries the value still in force
    assert pair.gcs.param("TR_KD_U") == echo_kd[-1].value


def test_failsafes_fire_within_their_timeouts_and_recover():
    pair = SystemPair("bluerov2_heavy")
    pair.gcs.arm_when_ready()
    sent: list[float] = []

    def setpoints(p: SystemPair) -> None:
        p.gcs.velocity(0.3, 0.0, 0.0)
        sent.append(p.now)

    pair.run(4.0, every=setpoints)
    last_setpoint = sent[-1]
    t_lost, _ = pair.run_until(lambda e: isinstance(e, ev.StatusText) and "setpoint stream lost" in e.text, 3.0)
    # 1 s timeout, seen by the next tick or control step
    assert 1.0 < t_lost - last_setpoint <= 1.0 + TICK + EPS, t_lost - last_setpoint
    pair.run(1.6)                                       # the ramp to zero takes 1 s
    u = np.mean([o.velocity_m_s[0] for o in pair.gcs.of_type(ev.Odometry)[-10:]])
    assert abs(u) < 0.05
    assert pair.bridge_view().armed                      # a lost setpoint stream holds station, armed
    # vehicle telemetry stops (the simulator is paused): thrusters to zero within 0.3 s + one tick
    paused = pair.now
    last_telemetry = paused - (paused % pair.dt_s)
    pair.pause_vehicle()
    t_tlm, lost_tlm = pair.run_until(lambda e: isinstance(e, ev.StatusText) and "telemetry lost" in e.text, 2.0)
    assert isinstance(lost_tlm, ev.StatusText) and "disarmed" in lost_tlm.text
    assert 0.3 < t_tlm - last_telemetry <= 0.3 + TICK + pair.dt_s + EPS, t_tlm - paused
    pair.run(1.2)                                       # the heartbeat is 1 Hz
    after = [c for t, c in pair.vehicle_commands if t >= t_tlm]
    assert after and all(not any(c.controls) and not c.mode & ARMED_FLAG for c in after)   # zero, at the floor rate
    floor = 1.0 / pair.core.config.floor_rate_hz
    assert len(after) >= 1.2 / floor - 1                # at the floor rate (on the 5 ms tick grid too)
    beats = pair.gcs.of_type(ev.Heartbeat, t_tlm)
    assert beats and all(b.system_status == MAV_STATE_CRITICAL and not b.base_mode & ARMED_FLAG for b in beats)
    pair.resume_vehicle()
    t_back, _ = pair.run_until(lambda e: isinstance(e, ev.StatusText) and "telemetry back" in e.text, 0.1)
    # back, but disarmed: no thrust on its own, whatever the GCS streams, until it arms again
    pair.run(1.0, every=stream_velocity(0.3))
    assert not pair.bridge_view().armed
    assert all(not any(c.controls) for t, c in pair.vehicle_commands if t >= t_back)
    assert pair.last_record is not None and not pair.last_record.output.armed
    pair.gcs.arm_when_ready()
    pair.run(2.0, every=stream_velocity(0.3))
    assert pair.truth_twist()[0] > 0.2
    assert pair.core.counters.setpoint_timeouts == 1 and pair.core.counters.telemetry_timeouts == 1


def test_a_killed_bridge_leaves_the_thrusters_to_the_esc_timeout_and_a_new_one_needs_an_arm():
    pair = SystemPair("bluerov2_heavy", sim=SimConfig(actuator_timeout_s=0.2))
    pair.gcs.arm_when_ready()
    pair.run(2.0, every=stream_velocity(0.3))
    assert pair.last_record is not None and pair.last_record.output.armed
    killed = pair.now
    pair.kill_bridge()
    last_command = max(t for t, _ in pair.vehicle_commands)
    pair.run(0.8)
    off = [pair.vehicle.active_command(t) for t in (last_command + 0.2 + EPS,)]
    assert off == [None]                                  # the simulator's own timeout stopped the thrust
    assert not pair.last_record.output.armed
    assert killed - last_command < pair.dt_s + EPS
    since = pair.now
    pair.start_bridge()
    pair.run(1.5, every=stream_velocity(0.3))
    beats = pair.gcs.of_type(ev.Heartbeat, since)
    assert beats and not any(b.base_mode & ARMED_FLAG for b in beats)
    outputs = pair.gcs.of_type(ev.ActuatorOutputStatus, since)
    assert outputs and not any(any(e.actuator[:8]) for e in outputs)      # no thrust before arming
    armed_at = pair.now
    pair.gcs.arm_when_ready()
    pair.run(1.5, every=stream_velocity(0.3))
    outputs = pair.gcs.of_type(ev.ActuatorOutputStatus, armed_at)
    assert any(any(e.actuator[:8]) for e in outputs)                       # thrust after arming


def test_shutdown_sends_zero_thrust_and_says_so():
    pair = SystemPair("bluerov2_heavy", sim=SimConfig(actuator_timeout_s=5.0))
    pair.gcs.arm_when_ready()
    pair.run(2.0, every=stream_velocity(0.3))
    assert any(abs(f) > 0 for f in pair.last_record.output.forces_N)       # thrust was on
    pair.shutdown()
    pair.kill_bridge()                                  # the process exits after its zero command
    pair.step(1)
    assert "bridge stopping: thrusters zeroed" in pair.gcs.texts()
    assert not pair.vehicle_commands[-1][1].mode & ARMED_FLAG and not any(pair.vehicle_commands[-1][1].controls)
    pair.run(0.5)                                       # the long actuator timeout cannot be what stops it
    assert np.allclose(pair.last_record.output.forces_N, 0.0, atol=1e-6)


FRAMES = [
    # frame, type_mask, velocity, yaw rate, vehicle yaw, expected ν_d (u, v, w, r)
    (8, 1479, (0.4, 0.2, 0.1), 0.3, 0.0, (0.4, 0.2, 0.1, 0.3)),            # MAVSDK set_velocity_body
    (8, 4039, (0.3, -0.1, 0.0), 0.5, 0.0, (0.3, -0.1, 0.0, 0.0)),          # MAVProxy velocity: yaw rate ignored
    (12, 1479, (0.2, 0.0, -0.1), -0.2, 1.0, (0.2, 0.0, -0.1, -0.2)),        # BODY_FRD: no rotation whatever the yaw
    (9, 1479, (0.1, 0.1, 0.1), 0.0, 2.0, (0.1, 0.1, 0.1, 0.0)),             # BODY_OFFSET_NED = body axes
    (1, 1479, (0.4, 0.0, 0.0), 0.0, math.pi / 2, (0.0, -0.4, 0.0, 0.0)),    # LOCAL_NED north, facing east
    (1, 1479, (0.0, 0.3, 0.2), 0.1, math.pi, (0.0, -0.3, 0.2, 0.1)),        # LOCAL_NED east, facing south
    (12, 1479 | 32, (0.3, 0.0, 9.9), 0.0, 0.0, (0.3, 0.0, 0.0, 0.0)),      # vz ignored: w is zero, not 9.9
]


@pytest.mark.parametrize("frame,mask,vel,yaw_rate,yaw,expected", FRAMES)
def test_each_setpoint_frame_and_type_mask_gives_the_body_twist(frame, mask, vel, yaw_rate, yaw, expected):
    pair = SystemPair("bluerov2_heavy", x0=initial_state(euler_rad=(0.0, 0.0, yaw)))
    pair.step(3)                                          # the bridge knows the attitude
    pair.gcs.velocity(0.0, 0.0, 0.0)                      # a stream, then OFFBOARD: setpoints act
    pair.gcs.set_offboard()
    pair.gcs.velocity(*vel, yaw_rate, frame=frame, type_mask=mask)
    pair.step(1)                                          # the next control step takes it
    view = pair.bridge_view()
    dofs = pair.params.dofs
    got = [view.nu_d[dofs.index(d)] for d in ("u", "v", "w", "r")]
    assert got == pytest.approx(list(expected), abs=2e-3), (frame, mask, got)
    assert pair.core.counters.setpoints_accepted == 1 and pair.core.counters.setpoints_rejected == 0
    assert pair.core.counters.setpoints_ignored_in_mode == 1      # the one before OFFBOARD


def _lockstep_run() -> str:
    pair = SystemPair("bluerov2_heavy", sim=SimConfig(noise=SensorNoise.parse("0.01"), seed=7), record_truth=True)
    pair.run(0.3, every=stream_velocity(0.3, 0.1, -0.05, 0.2))   # the stream is alive before OFFBOARD and arming
    pair.gcs.heartbeat()
    pair.gcs.set_offboard()
    pair.gcs.arm()
    pair.run(4.0, every=stream_velocity(0.3, 0.1, -0.05, 0.2))
    assert pair.unanswered_steps == 0
    return pair.truth_csv()


def test_runs_are_byte_identical():
    first, second = _lockstep_run(), _lockstep_run()
    rows = first.splitlines()
    assert len(rows) > 400                               # 4.3 s at 100 Hz
    assert first == second
    last = rows[-1].split(",")
    assert any(abs(float(x)) > 0.05 for x in last[1:]), "the vehicle moved"
