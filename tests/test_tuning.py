"""The batched sampled-loop simulator against the project's scalar pieces, and the tuning objective."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gcs_bridge.allocation import ThrustCurve, ThrusterAllocator
from gcs_bridge.control import Gains, make_law
from gcs_bridge.core.assembly import build_vehicle
from gcs_bridge.core.closed_loop import simulate_closed_loop
from gcs_bridge.model import load_vehicle
from gcs_bridge.model.plant import NU, attitude_matrix, initial_state, step_plant
from gcs_bridge.tuning.batch_curves import BatchThrustCurve
from gcs_bridge.tuning.batch_law import BatchLaw
from gcs_bridge.tuning.objective import CASES
from gcs_bridge.tuning.sampled_loop import (
    BatchAllocator,
    LoopTiming,
    PlantCase,
    batched_law_controller,
    simulate_loop,
    truth_plants,
)
from tests.conftest import ROOT

VEHICLES = ROOT / "configs" / "vehicles"
#: the scalar closed loop's timing: control at the integration step, τ applied at once, ν̇_d exact
SCALAR_TIMING = LoopTiming(control_rate_hz=100.0, plant_substeps=1, delay_samples=0, thruster_time_constant_s=0.0,
                           setpoint_rate_hz=None, thrust_resolution_N=0.0)


@pytest.fixture(scope="module")
def heavy():
    return load_vehicle(VEHICLES / "bluerov2_heavy.toml")


@pytest.fixture(scope="module")
def cybership():
    return load_vehicle(VEHICLES / "cybership2.toml")


def _profile(n: int, amplitude: float | np.ndarray):
    """A smooth profile with its exact derivative, large enough to saturate the thrusters."""
    w = np.linspace(0.4, 1.1, n)

    def profile(t: float):
        return amplitude * np.sin(w * t + 0.3), amplitude * w * np.cos(w * t + 0.3)
    return profile


@pytest.mark.parametrize("name, law", [("bluerov2_heavy", "transformed"), ("cybership2", "classical")])
def test_batched_loop_equals_the_scalar_closed_loop(name, law):
    """With the scalar loop's timing the batched simulator is the offline closed loop, saturation included."""
    params = load_vehicle(VEHICLES / f"{name}.toml")
    setup = build_vehicle(params)
    profile = _profile(len(params.dofs), 1.2 * np.asarray(params.max_twist))
    log = simulate_closed_loop(setup, profile, duration_s=2.0, dt=0.01, controller=law)
    assert log.saturated.any()  # the comparison covers the allocator's redistribution
    g = params.gains[law]
    controller = batched_law_controller(law, params, setup.model, g.k_D[None], g.k_I[None], g.Lambda[None])
    trace = simulate_loop(params, controller, setup.model, profile, duration_s=2.0, timing=SCALAR_TIMING,
                          record=True).trace
    assert np.abs(trace.nu[:, 0] - log.nu).max() < 1e-12
    assert np.abs(trace.tau_cmd[:, 0] - log.tau_cmd).max() < 1e-9 * np.abs(log.tau_cmd).max()


@pytest.mark.parametrize("name", ["bluerov2_heavy", "cybership2"])
@pytest.mark.parametrize("kind", ["transformed", "classical"])
def test_batched_gains_give_the_scalar_law_member_by_member(name, kind):
    rng = np.random.default_rng(3)
    heavy = load_vehicle(VEHICLES / f"{name}.toml")
    model = heavy.model()
    b, n = 7, model.n_dof
    k_D, k_I, lam = (np.exp(rng.normal(0, 1, (b, n))) for _ in range(3))
    nu, nu_d, nu_d_dot, z = (rng.normal(0, 0.5, (b, n)) for _ in range(4))
    x = np.tile(initial_state(euler_rad=(0.2, -0.1, 0.7)), (b, 1))
    R = attitude_matrix(x)
    law = batched_law_controller(kind, heavy, model, k_D, k_I, lam).law
    assert isinstance(law, BatchLaw)        # the tuning's own arithmetic is the one checked
    batched = law.wrench(nu, R, nu_d, nu_d_dot, z)
    push = law.integral_push(nu, nu_d_dot)
    for j in range(b):
        one = make_law(kind, model, Gains(k_D[j], k_I[j], lam[j]))
        scalar = one.wrench(nu[j], R[j], nu_d[j], nu_d_dot[j], z[j])
        assert np.abs(batched.tau[j] - scalar.tau).max() <= 1e-12 * (1 + np.abs(scalar.tau).max())
        for got, want in ((batched.s, scalar.s), (batched.nu_r, scalar.nu_r), (batched.nu_r_dot, scalar.nu_r_dot)):
            assert np.array_equal(got[j], want)
        ref = one.integral_push(nu[j], nu_d_dot[j])
        assert np.abs(push[j] - ref).max() <= 1e-12 * (1 + np.abs(ref).max())


@pytest.mark.parametrize("name", ["bluerov2_heavy", "cybership2"])
def test_batch_allocator_equals_the_scalar_allocator(name):
    params = load_vehicle(VEHICLES / f"{name}.toml")
    scalar = build_vehicle(params).actuation.allocator
    assert isinstance(scalar, ThrusterAllocator)
    lo = np.array([params.thrust_curves[t.curve].force_N[0] for t in params.thrusters])
    hi = np.array([params.thrust_curves[t.curve].force_N[-1] for t in params.thrusters])
    batch = BatchAllocator(scalar.B, lo, hi, params.priority_groups, params.wrench_weights)
    rng = np.random.default_rng(5)
    reach = np.abs(scalar.B) @ np.maximum(-lo, hi)
    tau = rng.uniform(-1.5, 1.5, (400, len(params.dofs))) * reach
    forces, saturated = batch.allocate(tau)
    for j in range(len(tau)):
        ref = scalar.allocate(tau[j])
        assert np.abs(forces[j] - ref.forces_N).max() < 1e-9, j
        assert np.array_equal(saturated[j], ref.saturated), j
    assert saturated.any() and not saturated.all()


def test_perturbed_plants_are_the_scaled_models(heavy):
    model = heavy.model()
    cases = [CASES["inertia0.5"], CASES["damping1.3"], PlantCase("all", 0.8, 0.6, 0.7)]
    plants = truth_plants(model, cases)
    rng = np.random.default_rng(1)
    nu, tau = rng.normal(size=(3, 6)), rng.normal(size=(3, 6)) * 10
    R = attitude_matrix(np.tile(initial_state(euler_rad=(0.3, 0.2, -1.0)), (3, 1)))
    acc = plants.acceleration(nu, R, tau)
    for j, c in enumerate(cases):
        s = c.damping_scale
        truth = replace(model, M_RB_full=model.M_RB_full * c.rigid_body_scale,
                        M_A_full=model.M_A_full * c.added_mass_scale, D_L_full=model.D_L_full * s,
                        D_quadratic_full=model.D_quadratic_full * s, D_cubic_full=model.D_cubic_full * s)
        ref = truth.acceleration(nu[j], R[j], tau[j])
        assert np.abs(acc[j] - ref).max() <= 1e-12 * np.abs(ref).max()


def test_a_member_flies_the_same_alone_and_in_a_batch(heavy):
    """Batching changes nothing: the real-time timing (delay, lag, 20 Hz setpoints, sub-steps) per member."""
    model = heavy.model()
    g = heavy.gains["transformed"]
    scale = np.array([[1.0], [0.5], [2.0]])
    profile = _profile(6, 0.3)
    timing = LoopTiming(plant_substeps=2)
    cases = [CASES["nominal"], CASES["inertia0.5"], CASES["damping0.7"]]
    together = simulate_loop(heavy, batched_law_controller("transformed", heavy, model, g.k_D * scale,
                                                           g.k_I * np.ones((3, 1)), g.Lambda * np.ones((3, 1))),
                             truth_plants(model, cases), profile, duration_s=1.0, timing=timing, record=True)
    for j in range(3):
        alone = simulate_loop(heavy, batched_law_controller("transformed", heavy, model, g.k_D[None] * scale[j],
                                                            g.k_I[None], g.Lambda[None]),
                              truth_plants(model, [cases[j]]), profile, duration_s=1.0, timing=timing, record=True)
        assert np.abs(together.trace.nu[:, j] - alone.trace.nu[:, 0]).max() < 1e-12
        assert np.allclose(together.stats.total_variation[j], alone.stats.total_variation[0], rtol=1e-12)


def test_a_delay_of_d_samples_applies_each_command_d_periods_later(heavy):
    model = heavy.model()
    g = heavy.gains["transformed"]
    profile = _profile(6, 0.3)
    timing = LoopTiming(plant_substeps=1, thruster_time_constant_s=0.0, setpoint_rate_hz=None)
    run = {d: simulate_loop(heavy, batched_law_controller("transformed", heavy, model, g.k_D[None], g.k_I[None],
                                                          g.Lambda[None]), model, profile, duration_s=0.05,
                            timing=replace(timing, delay_samples=d), record=True).trace for d in (0, 1, 3)}
    x0 = initial_state()
    drift = step_plant(model, x0, np.zeros(6), 0.01)      # no thrust over the first period
    assert np.abs(run[1].nu[1, 0] - drift[NU]).max() < 1e-15
    assert np.abs(run[0].nu[1, 0] - drift[NU]).max() > 1e-3
    # the delayed loop's second period runs under the first command
    first = run[1].commands[0, 0]
    assert np.any(first != 0)
    # three samples of delay: three periods without thrust, then the first command acts
    coast = x0
    for k in range(1, 4):
        coast = step_plant(model, coast, np.zeros(6), 0.01)
        assert np.abs(run[3].nu[k, 0] - coast[NU]).max() < 1e-15, k
    assert np.abs(run[3].nu[4, 0] - step_plant(model, coast, np.zeros(6), 0.01)[NU]).max() > 1e-3


@pytest.mark.parametrize("name", ["bluerov2_heavy", "cybership2", "as500"])   # AS500: a dense M⁻¹ (einsum path)
def test_state_major_steps_are_step_plant_member_by_member(name):
    """The tuning loop's RK4 (`BatchPlant`, state-major) against `step_plant` of each scaled truth model."""
    params = load_vehicle(VEHICLES / f"{name}.toml")
    model = params.model()
    cases = [CASES["nominal"], CASES["inertia0.5"], PlantCase("all", 1.2, 0.7, 0.8), PlantCase("heavy", 0.9, 1.3, 1.4)]
    plants = truth_plants(model, cases)
    rng = np.random.default_rng(7)
    n = model.n_dof
    x = np.stack([initial_state(euler_rad=rng.normal(0, 0.5, 3), nu=model.embed(rng.normal(0, 0.8, n)))
                  for _ in cases])
    tau = rng.normal(0, 30, (len(cases), n))
    stepped = plants.state_major.step(np.ascontiguousarray(x.T), np.ascontiguousarray(tau.T), 0.005).T
    for j, c in enumerate(cases):
        s = c.damping_scale
        truth = replace(model, M_RB_full=model.M_RB_full * c.rigid_body_scale,
                        M_A_full=model.M_A_full * c.added_mass_scale, D_L_full=model.D_L_full * s,
                        D_quadratic_full=model.D_quadratic_full * s, D_cubic_full=model.D_cubic_full * s)
        ref = step_plant(truth, x[j], tau[j], 0.005)
        assert np.abs(stepped[j] - ref).max() <= 1e-12 * np.abs(ref).max(), c.name
        assert np.abs(stepped[j] - x[j]).max() > 1e-4      # the step moved the state


def test_batch_thrust_curves_give_the_curves_own_doubles():
    """The loop's one-interpolation inverse and unchecked forward curve equal `ThrustCurve` exactly."""
    rng = np.random.default_rng(11)
    checked = 0
    for path in sorted(VEHICLES.glob("*.toml")):
        params = load_vehicle(path)
        for table in params.thrust_curves.values():
            curve = ThrustCurve.from_table(table.command, table.force_N)
            batch = BatchThrustCurve(curve)
            span = curve.force_max_N - curve.force_min_N
            forces = np.concatenate([rng.uniform(curve.force_min_N - 0.1 * span, curve.force_max_N + 0.1 * span,
                                                 2000), curve.force_N, [0.0, -0.0, 1e-300, -1e-300]])
            commands = np.concatenate([rng.uniform(-1.2, 1.2, 2000), curve.command, [0.0]])
            assert np.array_equal(batch.command_from_force(forces[None])[0],
                                  curve.command_from_force(forces))
            assert np.array_equal(batch.force_from_command(commands), curve.force_from_command(commands))
            checked += 1
    assert checked >= 3
