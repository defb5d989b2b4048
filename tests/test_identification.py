"""Identification from flight data made in memory: the bridge's core flying the excitation programme
against `SimulatedVehicle` (truth damping × 1.5, added mass × 0.7, telemetry noise, thruster lag), the
log rows built with the step log's own functions, then the estimator, the vehicle-file writer, the
validation and the CLI's refusals."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from gcs_bridge.cli import main as gcs_bridge_main
from gcs_bridge.core import BridgeCore
from gcs_bridge.excite import FlightMonitor, setpoint_mode
from gcs_bridge.identification.estimator import ActuatorModel, IdentificationError, actuator_response, identify
from gcs_bridge.identification.flight_log import (
    DeliveredWrench,
    FlightLog,
    FlightLogError,
    parse_flight_log,
    quaternion_from_rotation,
)
from gcs_bridge.identification.manoeuvres import ExcitationPlan, ProgrammeError, build_programme
from gcs_bridge.identification.terms import overrides_for
from gcs_bridge.identification.validation import fit_summary, split_holdout, validate
from gcs_bridge.identification.vehicle_toml import identified_vehicle_text
from gcs_bridge.model import VehicleParams, load_vehicle
from gcs_bridge.model.kinematics import rotation_zyx
from gcs_bridge.model.vehicle_file import parse_vehicle
from protocols.mavlink import events as ev
from protocols.mavlink.enums import MavCmd, MavModeFlag, MavSeverity
from sim_vehicle.config import SensorNoise, SimConfig
from sim_vehicle.simulator import SimulatedVehicle
from sim_vehicle.thrusters import FirstOrderLag
from tests.conftest import VEHICLES

BLUEROV = VEHICLES / "bluerov2_heavy.toml"
ADDED_MASS_SCALE, DAMPING_SCALE = 0.7, 1.5
NOISE = SensorNoise(position_m=0.0, attitude_rad=0.002, velocity_m_s=0.01, angular_rate_rad_s=0.005)


def perturbed_truth(base: VehicleParams) -> dict[str, float]:
    """Overrides: every added-mass entry × 0.7, every damping entry × 1.5 (the issue's example)."""
    out: dict[str, float] = {}
    for i in range(6):
        for j in range(i, 6):
            if base.M_A[i, j]:
                out[f"added_mass.a{i + 1}{j + 1}"] = ADDED_MASS_SCALE * float(base.M_A[i, j])
            if base.D_L[i, j]:
                out[f"damping.linear.d{i + 1}{j + 1}"] = DAMPING_SCALE * float(base.D_L[i, j])
    for k, name in enumerate("uvwpqr"):
        for i in range(6):
            for j in range(6):
                if base.D_quadratic[k, i, j]:
                    out[f"damping.quadratic.d{i + 1}{j + 1}_{name}"] = DAMPING_SCALE * float(base.D_quadratic[k, i, j])
    return out


def fly(base: VehicleParams, truth: VehicleParams, plan: ExcitationPlan, rate_hz: float, seed: int) -> FlightLog:
    """The core flies the programme against the simulator, no wire between them: each step's telemetry
    goes to the core, its HIL_ACTUATOR_CONTROLS to the simulator, setpoints at 25 Hz; one row per
    answered telemetry, as the step log writes it."""
    sim = SimulatedVehicle(truth, SimConfig(rate_hz=rate_hz, noise=NOISE, seed=seed))
    core = BridgeCore(base)
    programme = build_programme(base, plan)
    delivered = DeliveredWrench(base)
    rows: list[tuple[int, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    armed_at: float | None = None
    every = max(1, round(rate_hz / 25))
    k = 0
    while armed_at is None or sim.t_s - armed_at < programme.duration_s:
        now = sim.t_s
        if k % every == 0:
            core.accept_twist(tuple(programme.twist(now - armed_at) if armed_at is not None else np.zeros(6)), now)
        for event in sim.telemetry():
            for out in core.on_vehicle(event, now).to_vehicle:
                if isinstance(out, ev.HilActuatorControls):
                    sim.receive(out, now)
        if armed_at is None and k == 3:
            for command, first in ((MavCmd.DO_SET_MODE, (1.0, 6.0)), (MavCmd.COMPONENT_ARM_DISARM, (1.0, 0.0))):
                core.on_gcs(ev.CommandLong(command=command, params=(*first, 0.0, 0.0, 0.0, 0.0, 0.0),
                                           target_system=1, target_component=1), now)
            assert core.armed
            armed_at = now
        view = core.view()
        if view.armed and view.telemetry is not None:
            tel = view.telemetry
            tau = delivered.of(view.channels, True, view.healthy)
            rows.append((tel.time_usec, tel.nu.copy(), view.nu_d.copy(), tau, quaternion_from_rotation(tel.R_NB)))
        sim.step(now)
        k += 1
    return FlightLog("memory.csv", base.dofs, np.array([r[0] for r in rows]) * 1e-6, np.array([r[1] for r in rows]),
                     np.array([r[2] for r in rows]), np.array([r[3] for r in rows]), np.array([r[4] for r in rows]))


TEST_PLAN = ExcitationPlan(amplitude=0.9, levels=(0.4, 0.7, 1.0), hold_s=1.2, chirp_s=3.0, rest_s=0.5,
                           validation_s=8.0, seed=1)


def reference_flight(base: VehicleParams, truth: VehicleParams) -> FlightLog:
    """The flight these tests identify from (also the batched validation's tests and its bench)."""
    return fly(base, truth, TEST_PLAN, rate_hz=25.0, seed=7)


def held_out_part(flight: FlightLog) -> tuple[FlightLog, FlightLog]:
    """(estimation part, held-out part) of `reference_flight`: its last 11 %."""
    estimation, held = split_holdout(flight, 0.11)
    assert held is not None
    return estimation, held


@pytest.fixture(scope="module")
def base() -> VehicleParams:
    return load_vehicle(BLUEROV)


@pytest.fixture(scope="module")
def truth(base: VehicleParams) -> VehicleParams:
    return load_vehicle(BLUEROV, perturbed_truth(base))


@pytest.fixture(scope="module")
def flight(base: VehicleParams, truth: VehicleParams) -> FlightLog:
    return reference_flight(base, truth)


@pytest.fixture(scope="module")
def held_out_split(flight: FlightLog) -> tuple[FlightLog, FlightLog]:
    return held_out_part(flight)


@pytest.fixture(scope="module")
def identification(base: VehicleParams, held_out_split: tuple[FlightLog, FlightLog]):
    return identify(base, [held_out_split[0]])


def truth_value(truth: VehicleParams, key: str) -> float:
    table, name = key.split(".")[-2:] if key.startswith("damping") else key.split(".")
    i, j = int(name[1]) - 1, int(name[2]) - 1
    if key.startswith("added_mass"):
        return float(truth.M_A[i, j])
    if table == "linear":
        return float(truth.D_L[i, j])
    return float(truth.D_quadratic["uvwpqr".index(name[4]), i, j])


def test_every_diagonal_added_mass_and_damping_term_recovered_within_10_percent(identification, base, truth):
    diagonal = [e for e in identification.estimates if e.term.group in ("added mass", "linear damping",
                                                                         "quadratic damping")]
    assert len(diagonal) == 18                                  # 6 DOFs × (a_ii, d_ii, d_ii|ii|)
    table = []
    for e in diagonal:
        true = truth_value(truth, e.term.key)
        assert e.identified, f"{e.term.key}: {e.note}"
        table.append((e.term.key, true, e.value))
        if true:
            assert e.value == pytest.approx(true, rel=0.10), table
        else:   # a term that is zero in the truth: its force at the flown speeds is within 10 % of the DOF's drag
            i = int(e.term.key[-1]) - 1
            speed = TEST_PLAN.amplitude * float(base.max_twist[i])
            drag = float(truth.D_quadratic[i, i, i]) * speed ** 2
            assert abs(e.value) * speed <= 0.10 * drag, table
    # and the estimates moved from the base file towards the truth (the base is 30 % / 50 % off)
    for key, true, value in table:
        base_value = truth_value(base, key)
        if true:
            assert abs(value - true) < 0.35 * abs(base_value - true), (key, base_value, true, value)


def test_restoring_terms_and_the_thruster_lag_are_recovered(identification, base):
    assert identification.estimate("restoring.lever_z_Nm").value == pytest.approx(
        base.weight_N * base.r_G_m[2] - base.buoyancy_N * base.r_B_m[2], rel=0.05)
    assert identification.estimate("restoring.net_weight_N").value == pytest.approx(
        base.weight_N - base.buoyancy_N, abs=0.15)
    # the simulator's 0.05 s thruster lag; the half sample is the zero-order hold seen at the samples
    assert identification.actuator == ActuatorModel(0.05, 0.5)
    assert all(math.isfinite(c) and c >= 1.0 for c in identification.condition_numbers.values())


def test_the_identified_model_predicts_held_out_motion_better_than_the_base_file(identification, base,
                                                                                  held_out_split):
    identified = parse_vehicle(tomllib.loads(identified_vehicle_text(BLUEROV.read_text(), identification,
                                                                     ["memory.csv"])))
    held = held_out_split[1]
    _, fit_base = fit_summary(validate(base.model(), [held], identification.actuator, 2.0))
    _, fit_new = fit_summary(validate(identified.model(), [held], identification.actuator, 2.0))
    assert np.all(fit_new > 80.0), fit_new
    assert np.all(fit_new > fit_base + 5.0), (fit_base, fit_new)


def test_the_new_vehicle_file_carries_the_estimates_and_cites_the_log(identification, base):
    text = identified_vehicle_text(BLUEROV.read_text(), identification, ["flight-1.csv"])
    written = parse_vehicle(tomllib.loads(text))
    a11 = identification.estimate("added_mass.a11")
    assert written.M_A[0, 0] == pytest.approx(a11.value, rel=1e-5)
    assert written.D_quadratic[5, 5, 5] == pytest.approx(identification.estimate("damping.quadratic.d66_r").value,
                                                         rel=1e-5)
    line = next(x for x in text.splitlines() if x.startswith("a11 ="))
    assert "identified from flight-1.csv" in line and "±" in line
    # untouched: geometry, thrusters, gains, the rigid body
    assert written.mass_kg == base.mass_kg and len(written.thrusters) == 8
    np.testing.assert_array_equal(written.gains["transformed"].k_D, base.gains["transformed"].k_D)


def test_terms_a_flight_does_not_reach_stay_at_their_base_values(base, flight):
    u_only = flight.window(0, round((6 * TEST_PLAN.hold_s + TEST_PLAN.chirp_s) / 0.04))   # u steps and chirp
    result = identify(base, [u_only])
    by_key = {e.term.key: e for e in result.estimates}
    assert by_key["added_mass.a11"].identified and by_key["damping.quadratic.d11_u"].identified
    for key in ("added_mass.a44", "damping.quadratic.d55_q", "damping.quadratic.d66_r", "restoring.lever_z_Nm"):
        assert not by_key[key].identified and by_key[key].note.startswith("not excited"), key
        assert by_key[key].value == by_key[key].term.base
        assert by_key[key].note
    text = identified_vehicle_text(BLUEROV.read_text(), result, ["u.csv"])
    written = parse_vehicle(tomllib.loads(text))
    assert written.D_quadratic[4, 4, 4] == base.D_quadratic[4, 4, 4]
    assert "Kept at the base values" in text and "damping.quadratic.d55_q" in text.splitlines()[2]


def test_actuator_response_is_the_simulators_thruster_lag():
    rng = np.random.default_rng(0)
    target = rng.normal(size=(200, 3))
    dt, lag = 0.02, 0.05
    sim_lag = FirstOrderLag(3, lag, dt)
    expected = np.array([sim_lag.step(row) for row in target])
    np.testing.assert_allclose(actuator_response(target, dt, ActuatorModel(lag, 0.0)), expected, atol=1e-12)
    delayed = actuator_response(target, dt, ActuatorModel(0.0, 1.5))
    np.testing.assert_allclose(delayed[2:], 0.5 * (target[1:-1] + target[:-2]))


def test_programme_is_sized_from_max_twist_and_returns_where_it_started(base):
    plan = ExcitationPlan(amplitude=0.5, levels=(0.5, 1.0), hold_s=1.0, chirp_s=2.0, validation_s=4.0)
    programme = build_programme(base, plan)
    t = np.arange(0.0, programme.duration_s, 0.01)
    twists = np.array([programme.twist(x) for x in t])
    peaks = np.abs(twists).max(axis=0)
    np.testing.assert_allclose(peaks, 0.5 * base.max_twist, rtol=1e-9)
    for segment in programme.segments:
        if segment.label.endswith("steps"):
            inside = (t >= segment.start_s) & (t < segment.end_s)
            i = "uvwpqr".index(segment.dof)
            assert abs(twists[inside, i].sum() * 0.01) < 1e-6            # each +L flown back as −L
            assert np.count_nonzero(twists[inside][:, [k for k in range(6) if k != i]]) == 0
    assert programme.segments[-2].label == "validation" and np.all(twists[-1] == 0)
    with pytest.raises(ProgrammeError, match="does not control"):
        build_programme(load_vehicle(VEHICLES / "cybership2.toml"), ExcitationPlan(dofs=("w",)))


def test_flight_monitor_stops_on_warnings_mode_changes_and_disarm():
    def heartbeat(armed: bool, custom_mode: int) -> ev.Heartbeat:
        hb = ev.Heartbeat(type=12, autopilot=12, base_mode=MavModeFlag.SAFETY_ARMED if armed else 0,
                          custom_mode=custom_mode, system_status=4)
        object.__setattr__(hb, "source_system", 1)
        object.__setattr__(hb, "source_component", 1)
        return hb

    warning = ev.StatusText(severity=MavSeverity.WARNING, text="setpoint stream lost")
    monitor = FlightMonitor()
    monitor.observe(warning, 0.0)                      # before the flight: arming retries are normal
    monitor.observe(heartbeat(True, 6 << 16), 0.0)
    assert monitor.stop_reason is None and monitor.armed
    monitor.start_flying()
    monitor.observe(ev.StatusText(severity=MavSeverity.INFO, text="setpoint clamped"), 0.1)
    monitor.observe(heartbeat(True, 6 << 16), 0.2)
    assert monitor.stop_reason is None
    monitor.observe(warning, 0.3)
    assert monitor.stop_reason == "the bridge reported: setpoint stream lost"

    changed = FlightMonitor()
    changed.observe(heartbeat(True, 6 << 16), 0.0)
    changed.start_flying()
    changed.observe(heartbeat(True, 3 << 16), 0.1)
    assert changed.stop_reason is not None and "changed mode" in changed.stop_reason

    disarmed = FlightMonitor()
    disarmed.observe(heartbeat(True, 6 << 16), 0.0)
    disarmed.start_flying()
    disarmed.observe(ev.Odometry(time_usec=1_000_000, frame_id=1, child_frame_id=12, position_m=(0, 0, 0),
                                 q=(1, 0, 0, 0), velocity_m_s=(0, 0, 0), angular_velocity_rad_s=(0, 0, 0)), 0.0)
    disarmed.check_silence(1.0)
    assert disarmed.stop_reason is None and disarmed.vehicle_time_s == 1.0
    disarmed.check_silence(5.0)
    assert disarmed.stop_reason is not None and "no telemetry" in disarmed.stop_reason
    again = FlightMonitor()
    again.observe(heartbeat(True, 6 << 16), 0.0)
    again.start_flying()
    again.observe(heartbeat(False, 6 << 16), 0.1)
    assert again.stop_reason == "the vehicle disarmed"
    finished = FlightMonitor()                         # our own disarm after the programme: no stop
    finished.observe(heartbeat(True, 6 << 16), 0.0)
    finished.start_flying()
    finished.end_flying()
    finished.observe(heartbeat(False, 6 << 16), 0.1)
    finished.observe(warning, 0.2)
    assert finished.stop_reason is None


# --- logs and the command line ---------------------------------------------------------------------

def log_text(flight: FlightLog, rows: int) -> str:
    """A step log as `gcs-bridge run --log` writes it (the columns identification reads, and others)."""
    from gcs_bridge.identification.flight_log import identification_columns

    dofs = flight.dofs
    header = ["t_s", "time_usec", "armed", *[f"nu_{d}" for d in dofs], *[f"nu_d_{d}" for d in dofs],
              *[f"tau_{d}" for d in dofs], *identification_columns(dofs)]
    lines = [",".join(header)]
    for k in range(rows):
        euler = [0.0, 0.0, 0.0]
        values = [0.01 * k, round(flight.t_s[k] * 1e6), 1, *flight.nu[k], *flight.nu_d[k], *flight.tau[k],
                  *flight.tau[k], *flight.q_NB[k], *euler]
        lines.append(",".join(f"{v:.9g}" for v in values))
    return "\n".join(lines) + "\n"


def test_flight_log_round_trip_and_refusals(flight):
    parsed = parse_flight_log(log_text(flight, 300), "a.csv", flight.dofs)
    np.testing.assert_allclose(parsed.nu, flight.nu[:300], rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(parsed.R_NB, flight.R_NB[:300], atol=1e-7)
    text = log_text(flight, 10)
    with pytest.raises(FlightLogError, match=r"b.csv: has no column tau_delivered_X"):
        parse_flight_log(text.replace("tau_delivered_X", "tau_X_old"), "b.csv", flight.dofs)
    broken = text.splitlines()
    broken[4] = broken[4][: len(broken[4]) // 2]
    with pytest.raises(FlightLogError, match="line 5 is not a row of numbers"):
        parse_flight_log("\n".join(broken), "c.csv", flight.dofs)
    with pytest.raises(FlightLogError, match="is empty"):
        parse_flight_log("", "d.csv", flight.dofs)
    disarmed = text.replace(",1,", ",0,")
    with pytest.raises(FlightLogError, match="armed samples"):
        parse_flight_log(disarmed, "e.csv", flight.dofs)


def test_identify_on_a_log_without_motion_says_so(base, flight):
    still = FlightLog("still.csv", flight.dofs, flight.t_s[:300], np.zeros((300, 6)), np.zeros((300, 6)),
                      np.zeros((300, 6)), np.tile([1.0, 0, 0, 0], (300, 1)))
    with pytest.raises(IdentificationError, match="excite no term: no DOF moved"):
        identify(base, [still])
    with pytest.raises(IdentificationError, match="uninterrupted"):
        identify(base, [still.window(0, 20)])


def test_identify_cli_refuses_bad_input_in_one_sentence(tmp_path: Path, flight, capsys):
    out = tmp_path / "new.toml"
    code = gcs_bridge_main(["identify", "--log", str(tmp_path / "missing.csv"), "--vehicle", str(BLUEROV),
                            "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and err.strip() == f"gcs-bridge: {tmp_path / 'missing.csv'}: no such log"
    old = tmp_path / "old.csv"
    old.write_text("t_s,time_usec,armed,nu_u\n0,0,1,0\n")
    assert gcs_bridge_main(["identify", "--log", str(old), "--vehicle", str(BLUEROV), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "has no column nu_v" in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert gcs_bridge_main(["identify", "--log", str(old), "--vehicle", str(tmp_path / "x.toml"),
                            "--out", str(out)]) == 2
    assert "no such vehicle file" in capsys.readouterr().err
    assert not out.exists()


def test_identify_cli_writes_the_file_and_the_report(tmp_path: Path, flight, base):
    log = tmp_path / "flight.csv"
    log.write_text(log_text(flight, len(flight)))
    out = tmp_path / "identified.toml"
    assert gcs_bridge_main(["identify", "--log", str(log), "--vehicle", str(BLUEROV), "--out", str(out),
                            "--holdout", "0.11", "--no-figures"]) == 0
    written = load_vehicle(out)
    assert written.M_A[2, 2] == pytest.approx(ADDED_MASS_SCALE * base.M_A[2, 2], rel=0.10)
    report = (tmp_path / "identified_identification" / "report.md").read_text()
    assert "Validation on held-out data" in report and "| identified |" in report
    assert "`added_mass.a33`" in report


def test_rotation_quaternion_round_trip():
    for angles in ((0.3, -0.2, 2.9), (-2.5, 1.2, -0.4), (0.0, 0.0, 0.0)):
        R = rotation_zyx(*angles)
        from gcs_bridge.model.kinematics import rotation_from_quaternion

        np.testing.assert_allclose(rotation_from_quaternion(quaternion_from_rotation(R)), R, atol=1e-12)


def test_overrides_turn_net_weight_and_moment_arm_into_buoyancy_and_r_B(base):
    W = base.weight_N
    out = overrides_for(base, {"restoring.net_weight_N": 2.0, "restoring.lever_z_Nm": 1.0})
    assert out["restoring.buoyancy_N"] == pytest.approx(W - 2.0)
    assert out["restoring.r_B_m"][2] == pytest.approx((W * base.r_G_m[2] - 1.0) / (W - 2.0))


def test_tracking_with_the_identified_file_beats_the_nominal_file_on_the_true_vehicle(identification, base, truth):
    """The walkthrough's point, with the same gains: the law's model terms from the identified file."""
    from gcs_bridge.core.assembly import build_vehicle
    from gcs_bridge.core.closed_loop import simulate_closed_loop

    identified = parse_vehicle(tomllib.loads(identified_vehicle_text(BLUEROV.read_text(), identification, ["m.csv"])))
    w = np.array([0.5, 0.4, 0.3, 0.6, 0.5, 0.35])
    amplitude = 0.5 * base.max_twist

    def profile(t: float) -> tuple[np.ndarray, np.ndarray]:
        return amplitude * np.sin(w * t), amplitude * w * np.cos(w * t)

    errors = {name: simulate_closed_loop(build_vehicle(p), profile, duration_s=20.0, dt=0.04,
                                         plant=truth.model()).rms_error(after_s=2.0)
              for name, p in (("nominal", base), ("identified", identified))}
    assert np.all(errors["identified"] < 0.5 * errors["nominal"]), errors


def test_excite_picks_the_setpoint_mode_from_the_heartbeat():
    assert setpoint_mode(autopilot=12, mav_type=12) == (1.0, 6.0)       # PX4: OFFBOARD
    assert setpoint_mode(autopilot=3, mav_type=12) == (1.0, 4.0)        # ArduSub: GUIDED
    assert setpoint_mode(autopilot=3, mav_type=11) == (1.0, 15.0)       # ArduPilot Rover (a boat): GUIDED


@pytest.mark.parametrize("vehicle", ["bluerov2_heavy", "cybership2", "as500"])
def test_the_regressor_times_the_base_values_is_eq_1(vehicle):
    """Σ β_j Y_j + M_RB ν̇ + C_RB(ν)ν equals M ν̇ + C(ν)ν + D(ν)ν + g of the vehicle's own model."""
    from gcs_bridge.identification.terms import model_terms, rigid_body_wrench, term_column

    params = load_vehicle(VEHICLES / f"{vehicle}.toml")
    model = params.model()
    rng = np.random.default_rng(3)
    sel = list(params.dof_indices)
    T = 20
    nu, nu_dot = np.zeros((T, 6)), np.zeros((T, 6))
    nu[:, sel] = rng.normal(size=(T, len(sel)))
    nu_dot[:, sel] = rng.normal(size=(T, len(sel)))
    R = rotation_zyx(*rng.uniform(-1, 1, size=(3, T))) if params.kind != "surface_vessel" else \
        rotation_zyx(np.zeros(T), np.zeros(T), rng.uniform(-3, 3, T))
    total = rigid_body_wrench(params, nu, nu_dot)
    for term in model_terms(params):
        total = total + term.base * term_column(term, nu, nu_dot, R)
    nu_r = nu[:, sel]
    expected = (np.einsum("ij,tj->ti", model.M, nu_dot[:, sel]) + model.velocity_terms_times(nu_r, nu_r)
                + model.restoring(R))
    np.testing.assert_allclose(total[:, sel], expected, rtol=1e-9, atol=1e-9)


def test_a_validation_only_programme_is_the_multisine_and_a_rest(base):
    plan = ExcitationPlan(validation_s=12.0, seed=5, validation_only=True)
    programme = build_programme(base, plan)
    assert [s.label for s in programme.segments] == ["validation", "rest"]
    assert programme.validation_start_s == 0.0 and programme.duration_s == pytest.approx(13.0)
    full = build_programme(base, ExcitationPlan(validation_s=12.0, seed=5))
    t0 = full.validation_start_s
    assert t0 is not None
    for t in (0.5, 3.0, 7.7, 11.9):     # the same multisine as the full programme flies last
        assert np.allclose(programme.twist(t), full.twist(t0 + t))
    with pytest.raises(ProgrammeError, match="validation-only"):
        ExcitationPlan(validation_s=0.0, validation_only=True)


def test_tuned_gains_go_into_a_vehicle_file_and_bad_fragments_are_refused():
    from gcs_bridge.identification.vehicle_toml import with_fragment

    text = BLUEROV.read_text()
    fragment = ("# Tuned by gcs-bridge tune\n[controller.transformed]   # J 0.02 -> 0.019\n"
                "k_D = [2.5, 2.5, 2.5, 3.0, 3.0, 3.0]\nk_I = [9.0, 9.0, 15.0, 0.2, 0.2, 0.3]\n"
                "Lambda = [0.7, 0.7, 0.7, 0.9, 0.9, 0.9]\n")
    merged = with_fragment(text, fragment, "gains.toml")
    params = parse_vehicle(tomllib.loads(merged), "merged")
    original = parse_vehicle(tomllib.loads(text), "original")
    assert list(params.gains["transformed"].k_D) == [2.5, 2.5, 2.5, 3.0, 3.0, 3.0]
    assert list(params.gains["transformed"].Lambda) == [0.7, 0.7, 0.7, 0.9, 0.9, 0.9]
    assert list(params.gains["classical"].k_D) == list(original.gains["classical"].k_D)   # other tables kept
    assert np.array_equal(params.M_A, original.M_A) and "# from gains.toml" in merged
    for bad, why in (("k_D = [1.0]\n", "outside a table"), ("[controller.transformed\n", "not TOML"),
                     ("[controller.transformed]\nk_D = [-1.0, 1, 1, 1, 1, 1]\n", "k_D"),
                     ("[controller.transformed]\nk_D = 'fast'\n", "not a number"), ("", "no values")):
        with pytest.raises(ValueError, match=why):
            with_fragment(text, bad, "gains.toml")
