"""sim_vehicle: pure parts (ESC emulation, telemetry, lockstep matching, truth log) and the real process
on loopback UDP against a small test-double bridge built on the protocols codec."""

from __future__ import annotations

import contextlib
import csv
import math
import os
import random
import re
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from gcs_bridge.model import load_vehicle
from gcs_bridge.model.kinematics import euler_from_quaternion, rotation_from_quaternion
from gcs_bridge.model.plant import NU, P_N, Q_NB, initial_state, step_plant
from gcs_bridge.model.vehicle_file import ThrustCurveTable, ThrusterParams
from protocols.mavlink import (
    Attitude,
    Heartbeat,
    HilActuatorControls,
    LocalPositionNed,
    MavlinkCodec,
    Odometry,
)
from protocols.mavlink.enums import MAV_TYPE_BY_KIND, MavFrame, MavModeFlag
from sim_vehicle import telemetry as tm
from sim_vehicle.cli import build_parser, main, scenario_from_args, vehicle_from_args
from sim_vehicle.config import ScenarioError, SensorNoise, SimConfig, ThrusterFailure
from sim_vehicle.lockstep import LockstepGate
from sim_vehicle.simulator import PlantDiverged, SimulatedVehicle
from sim_vehicle.thrusters import FirstOrderLag, ThrusterBank, WrenchBox, actuator_command
from sim_vehicle.truth_log import TruthLogFormat
from sim_vehicle.truth_plant import TruthPlant, truth_model
from tests.conftest import ROOT, VEHICLES
from tests.test_layering import IO_MODULES, _violations

# real processes / sessions on loopback with timing checks: kept on one worker
# real-time process tests make timing claims: they run on one worker, away from each other
REAL_TIME = pytest.mark.xdist_group("processes")


ARMED = MavModeFlag.SAFETY_ARMED
LINEAR = ThrustCurveTable(np.array([-1.0, 0.0, 1.0]), np.array([-10.0, 0.0, 10.0]))
ASYMMETRIC = ThrustCurveTable(np.array([-1.0, -0.1, 0.1, 1.0]), np.array([-4.0, 0.0, 0.0, 8.0]))


def hil(controls: dict[int, float] | None = None, *, armed: bool = True,
        time_usec: int = 0) -> HilActuatorControls:
    values = [0.0] * 16
    for i, v in (controls or {}).items():
        values[i] = v
    return HilActuatorControls(time_usec=time_usec, controls=tuple(values), mode=ARMED if armed else 0,
                               flags=1)


def thruster(name: str, esc: int, direction: int = 1, axis=(1.0, 0.0, 0.0), position=(0.0, 0.0, 0.0),
             curve: str = "lin") -> ThrusterParams:
    return ThrusterParams(name, np.array(position, float), np.array(axis, float), curve, esc, direction)


def bank(thrusters, *, tc: float = 0.0, dt: float = 0.01, failures=()) -> ThrusterBank:
    return ThrusterBank(thrusters, {"lin": LINEAR, "asym": ASYMMETRIC}, range(6), time_constant_s=tc, dt_s=dt,
                        failures=failures)


# --- ESC emulation -------------------------------------------------------------------------------

def test_thruster_lag_reaches_the_command_with_its_time_constant():
    T, dt = 0.05, 0.001
    b = bank([thruster("a", 0)], tc=T, dt=dt)
    cmd = actuator_command(hil({0: 0.5}).controls, ARMED)       # 0.5 on the linear curve: 5 N
    first = b.step(cmd, 0.0).forces_N[0]
    assert 0 < first < 0.1 * 5.0                                  # no jump: it lags
    for k in range(1, 50):
        b.step(cmd, k * dt)
    assert b.forces_N[0] == pytest.approx(5.0 * (1 - 1 / math.e), rel=1e-9)   # one time constant: 63 %
    for k in range(50, 400):
        b.step(cmd, k * dt)
    assert b.forces_N[0] == pytest.approx(5.0, rel=1e-3)          # reaches the commanded thrust


def test_lag_step_mean_is_the_exact_impulse():
    lag = FirstOrderLag(1, 0.05, 0.01)
    mean = lag.step(np.array([1.0]))[0]
    T, dt = 0.05, 0.01
    assert mean == pytest.approx(1 - T / dt * (1 - math.exp(-dt / T)), rel=1e-12)
    assert lag.value[0] == pytest.approx(1 - math.exp(-dt / T), rel=1e-12)
    no_lag = FirstOrderLag(1, 0.0, 0.01)
    assert no_lag.step(np.array([3.0]))[0] == 3.0


def test_esc_index_and_direction_map_channels_to_thrusters():
    b = bank([thruster("fwd", esc=3, direction=-1, curve="asym"), thruster("side", esc=0, axis=(0, 1, 0))])
    out = b.step(actuator_command(hil({3: 0.5}).controls, ARMED), 0.0)
    # channel 3 × direction −1 = −0.5 on the asymmetric curve: −4·(0.4/0.9) N, nothing on the other one
    assert out.forces_N[0] == pytest.approx(-4.0 * 0.4 / 0.9)
    assert out.forces_N[1] == 0.0
    assert out.tau[:3] == pytest.approx([out.forces_N[0], 0.0, 0.0])
    out = b.step(actuator_command(hil({0: -0.25}).controls, ARMED), 0.0)
    assert out.forces_N == pytest.approx([0.0, -2.5])
    assert out.tau[1] == pytest.approx(-2.5)


def test_wrench_is_B_times_the_forces_with_moments():
    b = bank([thruster("a", 0, position=(0.0, 0.5, 0.0)), thruster("b", 1, position=(0.0, -0.5, 0.0))])
    out = b.step(actuator_command(hil({0: 1.0, 1: 1.0}).controls, ARMED), 0.0)
    assert out.tau == pytest.approx([20.0, 0, 0, 0, 0, 0])
    out = b.step(actuator_command(hil({0: 1.0}).controls, ARMED), 0.0)
    assert out.tau == pytest.approx([10.0, 0, 0, 0, 0, -5.0])     # r × e: pushed right of CO, yaws left


def test_failed_thruster_gives_zero_from_its_failure_time():
    b = bank([thruster("a", 0), thruster("b", 1)], tc=0.05, failures=[ThrusterFailure(1, 0.1)])
    cmd = actuator_command(hil({0: 0.5, 1: 0.5}).controls, ARMED)
    before = [b.step(cmd, k * 0.01).forces_N.copy() for k in range(10)]
    after = [b.step(cmd, k * 0.01).forces_N.copy() for k in range(10, 20)]
    assert all(f[1] > 0 for f in before[1:])
    assert all(f[1] == 0.0 and f[0] > 0 for f in after)
    assert b.forces_N[1] == 0.0
    with pytest.raises(ScenarioError, match="out of range"):
        bank([thruster("a", 0)], failures=[ThrusterFailure(1, 0.0)])


def test_wrench_box_maps_channels_times_max_abs():
    box = WrenchBox(np.array([107.0, 13.0, 40.0]), time_constant_s=0.0, dt_s=0.01)
    out = box.step(actuator_command(hil({0: 0.5, 1: -1.0, 2: 0.25, 3: 1.0}).controls, ARMED), 0.0)
    assert out.tau == pytest.approx([53.5, -13.0, 10.0])          # channel 3 is beyond the 3 DOFs
    assert out.forces_N.size == 0


def test_clamping_and_non_finite_commands():
    cmd = actuator_command((2.0, -3.0, math.nan, math.inf, 0.5, -math.inf), ARMED)
    assert cmd.controls[:6].tolist() == [1.0, -1.0, 0.0, 0.0, 0.5, 0.0]
    assert cmd.controls[6:].tolist() == [0.0] * 10
    assert (cmd.clamped, cmd.non_finite, cmd.armed) == (2, 3, True)
    assert actuator_command([0.1] * 20, 0).controls.size == 16    # extra channels dropped
    v = SimulatedVehicle(load_vehicle(VEHICLES / "cybership2.toml"), SimConfig(thruster_time_constant_s=0))
    v.receive(hil({0: math.nan, 1: 5.0}), 0.0)
    assert (v.stats.non_finite_channels, v.stats.clamped_channels) == (1, 1)
    out = v.step(0.0).output
    assert out.forces_N[0] == 0.0 and out.forces_N[1] == pytest.approx(1.0)   # NaN -> 0, 5 -> 1 -> 1.0 N


def test_disarmed_or_timed_out_commands_give_zero_wrench():
    params = load_vehicle(VEHICLES / "bluerov2_heavy.toml")
    v = SimulatedVehicle(params, SimConfig(actuator_timeout_s=0.2))
    v.receive(hil({i: 0.8 for i in range(8)}, armed=False), 0.0)
    out = v.step(0.0).output
    assert not out.armed and not out.tau.any() and not out.forces_N.any()
    v.receive(hil({i: 0.8 for i in range(8)}, armed=True), 0.01)
    out = v.step(0.1).output
    assert out.armed and np.abs(out.tau).max() > 1.0
    assert v.step(0.21).output.tau.any()                           # 0.20 s old: still live
    out = v.step(0.2101).output                                    # older than the timeout: cut at once
    assert not out.armed and not out.tau.any() and not out.forces_N.any()
    assert v.stats.timeouts == 1
    never_commanded = SimulatedVehicle(params, SimConfig())
    assert never_commanded.step(0.0).output.tau.tolist() == [0.0] * 6


def test_esc_index_beyond_the_hil_channels_is_a_scenario_error():
    with pytest.raises(ScenarioError, match="16 channels"):
        bank([thruster("a", 17)])


# --- plant and telemetry -------------------------------------------------------------------------

def test_truth_plant_is_the_model_plant_with_scaled_rigid_body():
    params = load_vehicle(VEHICLES / "as500.toml")
    half = truth_model(params, 0.5)
    assert half.M_RB_full == pytest.approx(0.5 * params.model().M_RB_full)
    assert half.M_A_full == pytest.approx(params.model().M_A_full)
    plant = TruthPlant(half, 0.01)
    tau = np.array([50.0, 0, 0, 0, 0, 0])
    x = step_plant(half, initial_state(), tau, 0.01)
    assert plant.step(tau) == pytest.approx(x, abs=0)
    assert plant.t_s == pytest.approx(0.01)


def test_a_diverging_plant_stops_with_the_last_finite_state():
    v = SimulatedVehicle(load_vehicle(VEHICLES / "bluerov2_heavy.toml"), SimConfig())
    v.step(0.0)
    v.plant.x[NU] = 1e200                                          # overflows in the quadratic damping
    x = v.plant.x.copy()
    with np.errstate(over="ignore", invalid="ignore"), pytest.raises(PlantDiverged, match=r"t = 0\.010000"):
        v.step(0.01)
    assert v.step_index == 1 and np.array_equal(v.plant.x, x)


def a_state() -> np.ndarray:
    return initial_state((1.0, -2.0, 3.0), (0.1, -0.2, 0.7), (0.5, -0.3, 0.2, 0.05, -0.04, 0.3))


def test_odometry_carries_the_plant_quaternion_and_body_velocity():
    x = a_state()
    odo = tm.odometry(tm.measure(x), 1_230_000)
    assert (odo.frame_id, odo.child_frame_id) == (MavFrame.LOCAL_NED, MavFrame.BODY_FRD)
    assert odo.time_usec == 1_230_000
    assert odo.position_m == pytest.approx(tuple(x[P_N]), abs=0)
    assert odo.q == pytest.approx(tuple(x[Q_NB]), abs=0)
    assert odo.velocity_m_s == pytest.approx(tuple(x[NU][:3]), abs=0)              # body frame, not NED
    assert odo.angular_velocity_rad_s == pytest.approx(tuple(x[NU][3:]), abs=0)
    assert math.isnan(odo.pose_covariance[0])
    # through the wire (float32) and back
    codec = MavlinkCodec(1, 1)
    (back,) = MavlinkCodec(2, 1).feed(codec.encode(odo), 0.0)
    assert back.q == pytest.approx(odo.q, abs=1e-7)
    assert back.velocity_m_s == pytest.approx(odo.velocity_m_s, abs=1e-7)


def test_attitude_and_local_position_follow_the_state():
    x = a_state()
    m = tm.measure(x)
    att = tm.attitude(m, 42)
    assert (att.roll_rad, att.pitch_rad, att.yaw_rad) == pytest.approx(tuple(euler_from_quaternion(x[Q_NB])))
    assert (att.roll_rad, att.pitch_rad, att.yaw_rad) == pytest.approx((0.1, -0.2, 0.7))
    assert att.body_rates_rad_s == pytest.approx(tuple(x[NU][3:]))
    lpn = tm.local_position_ned(m, 42)
    assert lpn.velocity_m_s == pytest.approx(tuple(rotation_from_quaternion(x[Q_NB]) @ x[NU][:3]))
    assert lpn.position_m == pytest.approx(tuple(x[P_N]))


def test_noise_perturbs_telemetry_only_and_is_seeded():
    x = a_state()
    noise = SensorNoise(0.1, 0.01, 0.05, 0.02)
    a = tm.measure(x, noise, np.random.default_rng(7))
    b = tm.measure(x, noise, np.random.default_rng(7))
    assert np.array_equal(a.p_N, b.p_N) and np.array_equal(a.q_NB, b.q_NB)
    assert not np.allclose(a.p_N, x[P_N]) and not np.allclose(a.v_B, x[NU][:3])
    assert np.linalg.norm(a.q_NB) == pytest.approx(1.0)
    assert abs(float(a.q_NB @ x[Q_NB])) > 0.999                     # a small rotation
    assert x == pytest.approx(a_state(), abs=0)                      # truth untouched
    odo = tm.odometry(a, 0, noise)
    assert odo.pose_covariance[0] == pytest.approx(0.01)
    assert odo.velocity_covariance[20] == pytest.approx(0.0004)


def test_heartbeat_type_from_the_vehicle_kind_matches_pymavlink():
    assert MAV_TYPE_BY_KIND == {
        "rov": mavlink2.MAV_TYPE_SUBMARINE, "surface_vessel": mavlink2.MAV_TYPE_SURFACE_BOAT,
        "airship": mavlink2.MAV_TYPE_AIRSHIP, "hovercraft": mavlink2.MAV_TYPE_GROUND_ROVER}
    assert MavFrame.LOCAL_NED == mavlink2.MAV_FRAME_LOCAL_NED
    assert MavFrame.BODY_FRD == mavlink2.MAV_FRAME_BODY_FRD
    hb = tm.heartbeat("rov", armed=True)
    assert hb.type == mavlink2.MAV_TYPE_SUBMARINE and hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
    assert not tm.heartbeat("airship", armed=False).base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED


def test_scalar_kinematics_equal_the_model_ones():
    rng = np.random.default_rng(1)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        v = rng.normal(size=3)
        assert tm.euler_zyx(q) == pytest.approx(tuple(euler_from_quaternion(q)), abs=1e-12)
        assert tm.body_to_ned(q, v) == pytest.approx(tuple(rotation_from_quaternion(q) @ v), abs=1e-12)


def test_telemetry_rates_divide_the_step_rate():
    v = SimulatedVehicle(load_vehicle(VEHICLES / "cybership2.toml"), SimConfig(rate_hz=200.0))
    counts: dict[type, int] = {}
    for _ in range(400):                                           # 2 s
        for e in v.telemetry():
            counts[type(e)] = counts.get(type(e), 0) + 1
        assert v.telemetry() is v.telemetry()                      # one draw per step
        v.step(v.t_s)
    assert counts == {Heartbeat: 2, Odometry: 400, Attitude: 100, LocalPositionNed: 100}
    assert [tm.RateDivider(30, 100).due(k) for k in range(100)].count(True) == 30


# --- lockstep and truth log ----------------------------------------------------------------------

def test_lockstep_gate_takes_only_the_matching_answer():
    gate = LockstepGate(0.2)
    assert not gate.offer(hil(time_usec=0))                       # nothing awaited
    gate.expect(20_000, now_s=5.0)
    assert not gate.offer(hil(time_usec=10_000))                  # stale
    assert not gate.offer(hil(time_usec=30_000))                  # not yet asked
    assert gate.waiting and not gate.resend_due(5.1)
    assert gate.resend_due(5.2) and not gate.resend_due(5.3) and gate.resend_due(5.41)
    assert gate.offer(hil(time_usec=20_000)) and not gate.waiting
    assert not gate.offer(hil(time_usec=20_000))                  # a duplicate answer
    assert not gate.resend_due(99.0)
    s = gate.stats
    assert (s.matched, s.stale, s.early, s.unexpected, s.resends) == (1, 1, 1, 2, 2)
    assert tm.time_usec_of_step(3, 300.0) == 10_000


def test_truth_log_rows_have_fixed_format():
    fmt = TruthLogFormat(["a", "b"], (0, 1, 5))
    assert fmt.header().startswith("t_s,x_m,y_m,z_m,roll_rad,pitch_rad,yaw_rad,u_m_s")
    assert fmt.header().rstrip().endswith("tau_N_Nm,f_a_N,f_b_N,armed")
    x = initial_state()
    x[NU][0] = -0.0
    row = fmt.row(0.01, x, np.array([1.0, -0.0, 2.5]), np.array([0.25, -1.0]), True)
    cells = row.rstrip("\n").split(",")
    assert len(cells) == len(fmt.columns) == 1 + 12 + 6 + 2 + 1
    assert cells[0] == "0.010000" and cells[-1] == "1"
    assert cells[13:19] == ["1.000000000e+00", "0.000000000e+00", "0.000000000e+00", "0.000000000e+00",
                            "0.000000000e+00", "2.500000000e+00"]              # τ_N in column N, -0 as 0
    assert "-0.0" not in row


def test_pure_modules_do_no_io():
    for name in ("config", "thrusters", "truth_plant", "telemetry", "lockstep", "truth_log", "simulator"):
        assert (ROOT / "sim_vehicle" / f"{name}.py").exists()
    bad = [v for v in _violations("sim_vehicle", IO_MODULES) if not v.startswith(("sim_vehicle/node.py",
                                                                                 "sim_vehicle/cli.py",
                                                                                 "sim_vehicle/can_host.py",
                                                                                 "sim_vehicle/truth_zenoh.py"))]
    assert bad == []


# --- the process ---------------------------------------------------------------------------------

def sim_cmd(vehicle: str, port: int, *extra: str) -> list[str]:
    return [sys.executable, "-m", "sim_vehicle.cli", "--vehicle", str(VEHICLES / f"{vehicle}.toml"),
            "--link", f"udpout:127.0.0.1:{port}", *extra]


def start_sim(args: list[str], tmp: Path, name: str = "sim") -> tuple[subprocess.Popen, Path]:
    err = tmp / f"{name}.stderr"
    with open(err, "wb") as stderr:       # the child has its own copy of the descriptor
        proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=stderr,
                                env={**os.environ, "PYTHONUNBUFFERED": "1"})
    return proc, err


class BridgeDouble:
    """Stands in for gcs-bridge on the vehicle link: answers ODOMETRY with HIL_ACTUATOR_CONTROLS."""

    def __init__(self, port: int = 0) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.codec = MavlinkCodec(255, 190)
        self.odometry: list[Odometry] = []
        self.heartbeats: list[Heartbeat] = []
        self.answered_usec: list[int] = []
        self.last_answer_sim_s = math.nan   # when the last answer left, on the simulator's clock (real time)
        self._clock_offset_s = math.inf     # min over ODOMETRY of (arrival − time_usec): sim clock -> ours

    def serve(self, proc: subprocess.Popen, policy, *, answers: int | None = None, timeout_s: float = 15.0,
              decoy=None, return_after: int | None = None) -> None:
        """Answer each ODOMETRY with ``policy(odometry) -> controls`` until the process ends (or ``answers``
        have been sent: then keep listening without answering; or ``return_after`` have been sent: then
        return). ``decoy`` controls go out first with a stale and an early time_usec: a lockstep simulator
        must ignore them."""
        end = time.monotonic() + timeout_s
        while proc.poll() is None and time.monotonic() < end:
            if return_after is not None and len(self.answered_usec) >= return_after:
                return
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            for e in self.codec.feed(data, time.monotonic()):
                if isinstance(e, Heartbeat):
                    self.heartbeats.append(e)
                if not isinstance(e, Odometry):
                    continue
                self.odometry.append(e)
                self._clock_offset_s = min(self._clock_offset_s, time.monotonic() - e.time_usec / 1e6)
                if decoy is not None:
                    for t in (e.time_usec - 1, e.time_usec + 1):
                        if t >= 0:
                            wrong = HilActuatorControls(time_usec=t, controls=tuple(decoy), mode=ARMED)
                            self.sock.sendto(self.codec.encode(wrong), addr)
                if answers is None or len(self.answered_usec) < answers:
                    ctl = HilActuatorControls(time_usec=e.time_usec, controls=tuple(policy(e)), mode=ARMED,
                                              flags=1)
                    self.sock.sendto(self.codec.encode(ctl), addr)
                    self.answered_usec.append(e.time_usec)
                    self.last_answer_sim_s = time.monotonic() - self._clock_offset_s

    def close(self) -> None:
        self.sock.close()


def read_truth(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    return {name: np.array([float(r[i]) for r in rows[1:]]) for i, name in enumerate(rows[0])}


def run_lockstep(tmp: Path, name: str, vehicle: str, policy, *extra: str,
                 decoy=None) -> tuple[Path, BridgeDouble, str]:
    double = BridgeDouble()
    log = tmp / f"{name}.csv"
    args = sim_cmd(vehicle, double.port, "--lockstep", "--truth-log", str(log), *extra)
    proc, err = start_sim(args, tmp, name)
    try:
        double.serve(proc, policy, decoy=decoy)
        assert proc.wait(10) == 0, err.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
        double.close()
    return log, double, err.read_text()


def one_thruster(channel: int, value: float):
    controls = [0.0] * 16
    controls[channel] = value
    return lambda odo: controls


def test_lockstep_advances_on_answers_and_accelerates_the_vehicle(tmp_path):
    log, double, stderr = run_lockstep(tmp_path, "surge", "cybership2", one_thruster(0, 1.0),
                                       "--duration", "2", "--system-id", "7",
                                       decoy=one_thruster(1, -1.0)(None))
    truth = read_truth(log)
    assert len(truth["t_s"]) == 200
    assert sorted(set(double.answered_usec)) == [k * 10_000 for k in range(200)]   # time_usec = k·dt
    assert np.all(np.diff(truth["u_m_s"][1:]) > 0) and truth["u_m_s"][-1] > 0.05
    assert truth["x_m"][-1] > 0.02 and abs(truth["y_m"][-1]) < truth["x_m"][-1]
    assert np.all(truth["f_main_port_N"][1:] > 0) and not truth["f_main_starboard_N"].any()
    assert np.allclose(truth["tau_X_N"], truth["f_main_port_N"])
    assert truth["f_main_port_N"][-1] == pytest.approx(1.0, rel=1e-6)   # full command on the truth curve
    assert truth["armed"].all()
    assert double.odometry[-1].velocity_m_s[0] == pytest.approx(truth["u_m_s"][-1], rel=1e-3)
    hb = double.heartbeats[0]
    assert (hb.source_system, hb.source_component, hb.type) == (7, 1, mavlink2.MAV_TYPE_SURFACE_BOAT)
    stale, early = map(int, re.search(r"lockstep: (\d+) stale, (\d+) early", stderr).groups())
    assert "200 steps" in stderr and stale >= 199 and stale + early >= 399            # decoys ignored


def surge_hold(odo: Odometry) -> list[float]:
    """A closed loop in the double, so any difference in telemetry would show in the truth."""
    controls = [0.0] * 16
    controls[0] = controls[1] = max(-1.0, min(1.0, 4.0 * (0.15 - odo.velocity_m_s[0])))
    controls[2] = max(-1.0, min(1.0, -2.0 * odo.angular_velocity_rad_s[2]))
    return controls


def test_lockstep_is_deterministic(tmp_path):
    extra = ("--duration", "1.5", "--noise", "0.01,0.002,0.01,0.002", "--seed", "3",
             "--fail-thruster", "1@0.7")
    a, _, _ = run_lockstep(tmp_path, "a", "cybership2", surge_hold, *extra)
    b, _, _ = run_lockstep(tmp_path, "b", "cybership2", surge_hold, *extra)
    assert a.read_bytes() == b.read_bytes()
    truth = read_truth(a)
    assert truth["u_m_s"][-1] > 0.01
    starboard = truth["f_main_starboard_N"]
    assert not starboard[truth["t_s"] >= 0.7].any() and starboard[5:70].all()
    c, _, _ = run_lockstep(tmp_path, "c", "cybership2", surge_hold, *extra[:-3], "4", *extra[-2:])
    assert c.read_bytes() != a.read_bytes()                    # the noise seed matters: the check can fail


def test_lockstep_waits_for_a_bridge_that_starts_later(tmp_path):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    log = tmp_path / "late.csv"
    proc, err = start_sim(sim_cmd("bluerov2_heavy", port, "--lockstep", "--duration", "0.3",
                                  "--truth-log", str(log)), tmp_path)
    double = BridgeDouble(port)      # bound, but silent: the steps the simulator sends queue up unanswered
    try:
        readable, _, _ = select.select([double.sock], [], [], 30.0)   # the simulator is up (a loaded machine
        assert readable, err.read_text()                              # may take seconds to start it)
        time.sleep(1.0)
        assert proc.poll() is None                              # no answer yet: waiting, not running
        double.serve(proc, one_thruster(4, 0.5))
        double.close()
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
    truth = read_truth(log)
    assert len(truth["t_s"]) == 30 and truth["z_m"][-1] > 0     # vertical thruster M5 pushes down (+z)
    assert double.answered_usec[0] == 0                         # it re-sent step 0 until answered
    resends = int(err.read_text().split(" resends")[0].rsplit(" ", 1)[1])
    assert resends >= 1


@REAL_TIME
def test_real_time_thrust_stops_after_the_actuator_timeout(tmp_path):
    rate, timeout = 50.0, 0.2
    dt = 1 / rate
    double = BridgeDouble()
    log = tmp_path / "rt.csv"
    proc, err = start_sim(sim_cmd("bluerov2_heavy", double.port, "--rate", str(rate), "--duration", "1.6",
                                  "--actuator-timeout", str(timeout), "--truth-log", str(log)), tmp_path)
    try:
        double.serve(proc, one_thruster(2, 0.6), answers=30)
        assert proc.wait(10) == 0, err.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
        double.close()
    truth = read_truth(log)
    t, tau = truth["t_s"], np.abs(np.stack([truth[c] for c in ("tau_X_N", "tau_Y_N", "tau_N_Nm")]))
    assert len(t) == 80
    t_last = double.answered_usec[-1] / 1e6                     # the last telemetry answered
    t_sent = double.last_answer_sim_s                           # the last answer left (sim clock)
    assert t_sent >= t_last
    live = tau.sum(axis=0) > 0
    t_zero = t[(t > t_last) & ~live][0]
    # The exact cut (live at 0.20 s, cut at 0.2101 s) is pinned on explicit times by
    # test_disarmed_or_timed_out_commands_give_zero_wrench. Here, in real time, only what a loaded machine
    # cannot bend: steps are labelled k·dt, so a simulator running late labels its steps *earlier* than the
    # wall clock it judges the timeout on, which only moves the cut earlier in sim time. Hence thrust is
    # live while answers come, ends after the last one, and no later than timeout + 1.5 steps after it left.
    assert t_last < t_zero <= t_sent + timeout + 1.5 * dt, (t_last, t_sent, t_zero)
    assert live[(t > t[live].min() + 2 * dt) & (t <= t_last)].all()
    assert not live[t >= t_zero].any() and not truth["armed"][t >= t_zero].any()
    assert truth["tau_X_N"][live][5] > 0 and truth["tau_Y_N"][live][5] > 0   # M3 pushes forward-right


@REAL_TIME
def test_sigterm_ends_a_real_time_run_cleanly(tmp_path):
    double = BridgeDouble()
    log = tmp_path / "sig.csv"
    proc, err = start_sim(sim_cmd("as500", double.port, "--truth-log", str(log)), tmp_path)
    try:
        double.serve(proc, one_thruster(0, 0.2), return_after=50)   # running (not still starting up)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(10) == 0, err.read_text()
    finally:
        if proc.poll() is None:
            proc.kill()
        double.close()
    assert "Traceback" not in err.read_text()
    truth = read_truth(log)
    assert len(truth["t_s"]) > 20 and truth["tau_X_N"].max() == pytest.approx(0.2 * 107.0, rel=0.05)
    assert double.heartbeats[0].type == mavlink2.MAV_TYPE_AIRSHIP


@pytest.mark.parametrize("argv", [
    ["--link", "udpout:127.0.0.1:1"],                                               # no --vehicle
    ["--vehicle", "configs/vehicles/nope.toml"],
    ["--vehicle", "configs/vehicles/cybership2.toml", "--link", "tcp:1.2.3.4:5"],
    ["--vehicle", "configs/vehicles/cybership2.toml", "--rate", "-5"],
    ["--vehicle", "configs/vehicles/cybership2.toml", "--rate", "fast"],
    ["--vehicle", "configs/vehicles/cybership2.toml", "--telemetry-rate", "500"],
    ["--vehicle", "configs/vehicles/cybership2.toml", "--fail-thruster", "9@1"],
    ["--vehicle", "configs/vehicles/cybership2.toml", "--fail-thruster", "one"],
    ["--vehicle", "configs/vehicles/as500.toml", "--fail-thruster", "0@1"],
    ["--vehicle", "configs/vehicles/cybership2.toml", "--set", "rigid_body.mass_kg=-1"],
    ["--vehicle", "configs/vehicles/cybership2.toml", "--set", "nonsense"],
    ["--vehicle", "configs/vehicles/cybership2.toml", "--noise", "1,2"],
    ["--vehicle", "configs/vehicles/cybership2.toml", "--system-id", "300"],
    ["--vehicle", "configs/vehicles/cybership2.toml", "--truth-log", "/nonexistent/dir/t.csv"],
    ["--vehicle", "configs/vehicles/cybership2.toml", "--link", "udpin:192.0.2.1:14560"],   # not our address
    ["--vehicle", "configs/vehicles/cybership2.toml", "--vehicles", "0"],
    ["--vehicle", "configs/vehicles/cybership2.toml", "--vehicles", "2", "--link", "udpout:127.0.0.1:65535"],
    ["--vehicle", "configs/vehicles/cybership2.toml", "--vehicles", "2", "--truth-log", "t.csv"],
])
def test_bad_input_is_one_sentence_and_exit_2(argv, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("sim-vehicle: ") and "Traceback" not in err


def test_cli_flags_reach_the_scenario_and_the_truth_parameters(monkeypatch):
    monkeypatch.chdir(ROOT)
    args = build_parser().parse_args([
        "--vehicle", "configs/vehicles/bluerov2_heavy.toml", "--mass-scale", "0.5",
        "--set", "restoring.buoyancy_N=140",
        "--set", "thrust_curves.t200_16v.force_N=[-20, -14, -6, 0, 0, 4, 10, 20, 23, 25]", "--rate", "200",
        "--telemetry-rate", "100", "--thruster-time-constant", "0", "--actuator-timeout", "0.5",
        "--noise", "0.1",
        "--seed", "9", "--system-id", "3", "--lockstep", "--duration", "2", "--fail-thruster", "2@1.5"])
    config = scenario_from_args(args)
    assert (config.rate_hz, config.odometry_rate_hz, config.attitude_position_rate_hz) == (200, 100, 50)
    assert (config.thruster_time_constant_s, config.actuator_timeout_s) == (0, 0.5)
    assert (config.seed, config.system_id) == (9, 3)
    assert config.lockstep and config.steps == 400 and config.failures == (ThrusterFailure(2, 1.5),)
    assert config.noise == SensorNoise(0.1, 0.1, 0.1, 0.1)
    params = vehicle_from_args(args)
    v = SimulatedVehicle(params, config)
    assert v.plant.model.M_RB_full == pytest.approx(0.5 * params.M_RB) and params.buoyancy_N == 140
    v.receive(hil({0: 1.0}), 0.0)
    assert v.step(0.0).output.forces_N[0] == pytest.approx(25.0)     # the overridden truth curve


def test_bad_input_process_exits_2_with_one_line(tmp_path):
    for args in (["--vehicle", "configs/vehicles/nope.toml"], ["--vehicle", "configs/vehicles/as500.toml",
                                                               "--mass-scale", "0"]):
        r = subprocess.run([sys.executable, "-m", "sim_vehicle.cli", *args], cwd=ROOT, capture_output=True,
                           text=True, timeout=20)
        assert r.returncode == 2
        assert len(r.stderr.splitlines()) == 1 and "Traceback" not in r.stderr, r.stderr


def test_vehicles_n_runs_n_vehicles_in_one_process_each_on_its_own_port(monkeypatch, capsys):
    """``--vehicles 3``: three plants, each sending its telemetry to the --link port + i and to no other."""
    monkeypatch.chdir(ROOT)
    for _ in range(50):
        base = random.randrange(20000, 60000)
        socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(4)]
        try:
            for i, sock in enumerate(socks):
                sock.bind(("127.0.0.1", base + i))
            break
        except OSError:
            for sock in socks:
                sock.close()
    else:
        pytest.skip("no 4 consecutive free UDP ports")
    try:
        assert main(["--vehicle", "configs/vehicles/bluerov2_heavy.toml", "--link", f"udpout:127.0.0.1:{base}",
                     "--vehicles", "3", "--duration", "0.2", "--rate", "100"]) == 0
        err = capsys.readouterr().err
        for i in range(3):
            assert f"[udpout:127.0.0.1:{base + i}]" in err and "20 steps" in err
        received = []
        for sock in socks:
            sock.setblocking(False)
            codec = MavlinkCodec(255, 190)
            events = []
            with contextlib.suppress(BlockingIOError):
                while True:
                    events += codec.feed(sock.recv(65536), 0.0)
            received.append(sum(isinstance(e, Odometry) for e in events))
        assert all(n >= 15 for n in received[:3]) and received[3] == 0, received
    finally:
        for sock in socks:
            sock.close()
