"""The scalar hot paths of one vehicle compute what the array forms compute: the law, the integral push, the
controller step, the plant's RK4 step and the thrust curves, on every shipped vehicle (6-DOF with
nonlinear damping, 6-DOF coupled, reduced 3-DOF). The array forms are what a batch (even a batch of one)
runs, so each scalar result is checked against the same call with a leading batch axis."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_bridge.core.assembly import build_vehicle
from gcs_bridge.model import load_vehicle
from gcs_bridge.model.kinematics import rotation_zyx
from gcs_bridge.model.plant import initial_state, step_plant
from gcs_bridge.model.straight_line import array_of, compile_function, sum_of_products
from gcs_bridge.model.thrust_curve import ThrustCurve, ThrustCurveSet
from tests.conftest import VEHICLES

SHIPPED = ("bluerov2_heavy", "as500", "cybership2")


@pytest.fixture(scope="module", params=SHIPPED)
def setup(request):
    return build_vehicle(load_vehicle(VEHICLES / f"{request.param}.toml"))


def _close(a, b, rtol=1e-12):
    scale = 1.0 + np.abs(b)
    return np.max(np.abs(np.asarray(a) - np.asarray(b)) / scale) <= rtol


def test_sum_of_products_writes_only_the_nonzero_terms_and_compiles():
    terms = [(0.0, ("a",)), (1.0, ("b",)), (-1.0, ("c", "d")), (2.5, ("e",))]
    assert sum_of_products(terms) == "b + -(c * d) + 2.5 * e"
    assert sum_of_products([(0.0, ("a",))]) == "0.0"
    f = compile_function("f", ["x", "y"], [f"return {sum_of_products([(0.1, ('x',)), (-3.0, ('x', 'y'))])}"])
    assert f(2.0, 5.0) == 0.1 * 2.0 + -3.0 * 2.0 * 5.0
    with pytest.raises(NameError):   # nothing but abs is reachable from compiled code
        compile_function("g", [], ["return open"])()
    a = array_of([1.5, -2.0, 3.25])
    assert a.dtype == np.float64 and a.flags.writeable and a.tolist() == [1.5, -2.0, 3.25]


def test_scalar_law_equals_the_array_form(setup):
    rng = np.random.default_rng(7)
    for ctl in setup.controllers.values():
        law = ctl.law
        assert law.scalar_wrench is not None and law.scalar_integral_push is not None
        n = law.model.n_dof
        for k in range(100):
            nu, nu_d, nu_d_dot, z = (rng.normal(size=n) for _ in range(4))
            z_dot = None if k % 2 else (nu_d - nu) * (rng.random(n) > 0.3)
            R = rotation_zyx(*rng.uniform(-1, 1, size=3))
            one = law.wrench(nu, R, nu_d, nu_d_dot, z, z_dot)
            batch = law.wrench(nu[None], R[None], nu_d[None], nu_d_dot[None], z[None],
                               None if z_dot is None else z_dot[None])
            for name in ("nu_error", "s", "nu_r", "nu_r_dot"):   # elementwise: the same operations
                assert np.array_equal(getattr(one, name), getattr(batch, name)[0]), name
            assert _close(one.tau, batch.tau[0])
            push = law.scalar_integral_push(nu.tolist(), nu_d.tolist())
            assert _close(push, law.integral_push(nu, nu_d))


def test_scalar_controller_steps_equal_a_batch_of_one(setup):
    """A saturating run: filter, integrator and the anti-windup mask match the array form step by step."""
    ctl, alloc = setup.controller(), setup.actuation.allocator
    n = ctl.n_dof
    one, batch = ctl.initial_state(), ctl.initial_state((1,))
    R = rotation_zyx(0.1, -0.05, 0.4)
    frozen = 0
    for k in range(120):
        nu = 0.05 * np.sin(np.arange(n) + 0.1 * k)
        nu_d = np.full(n, 3.0 if k > 20 else 0.2)        # far outside what the actuators can do
        dt = 0.01 if k % 17 else 0.0                       # a repeated timestamp now and then
        s1 = ctl.compute(one, nu, R, nu_d, None, dt)
        sb = ctl.compute(batch, nu[None], R[None], nu_d[None], None, dt)
        assert np.array_equal(s1.nu_d_dot, sb.nu_d_dot[0]) and np.array_equal(s1.setpoint_filtered,
                                                                               sb.setpoint_filtered[0])
        assert _close(s1.law.tau, sb.law.tau[0])
        unallocated = alloc.allocate(s1.law.tau).wrench_unallocated
        one = ctl.advance(one, s1, unallocated, dt)
        batch = ctl.advance(batch, sb, unallocated[None], dt)
        assert np.array_equal(one.integrating, batch.integrating[0])
        assert _close(one.z, batch.z[0])
        frozen += int((~one.integrating).sum())
    assert frozen > 0   # the run did exercise the anti-windup mask


def test_scalar_rk4_step_equals_the_batched_step(setup):
    model = setup.model
    rng = np.random.default_rng(3)
    x = initial_state((1.0, -2.0, 0.5), (0.2, -0.1, 1.0), np.zeros(6))
    x[7:] = model.embed(rng.normal(size=model.n_dof) * 0.5)
    for _ in range(50):
        tau = rng.normal(size=model.n_dof) * 20.0
        one = step_plant(model, x, tau, 0.01)
        batch = step_plant(model, x[None], tau[None], 0.01)[0]
        assert _close(one, batch, rtol=1e-14)
        assert abs(np.linalg.norm(one[3:7]) - 1.0) < 1e-15
        x = one


def test_thrust_curve_sets_give_numpys_doubles_exactly():
    t200 = ThrustCurve.from_table([-1.0, -0.5, -0.1, 0.1, 0.5, 1.0], [-40.0, -12.0, 0.0, 0.0, 15.0, 51.5])
    plain = ThrustCurve.from_table([-1.0, -0.3, 0.0, 0.2, 1.0], [-30.0, -3.0, 0.0, 0.0, 30.0])
    curves = ThrustCurveSet([t200, plain] * 4)
    rng = np.random.default_rng(5)
    special_forces = [0.0, -0.0, 51.5, -40.0, 15.0, -12.0, 30.0, -3.0, 1e6, -1e6, 1e-300]
    special_commands = [-1.0, 1.0, 0.1, -0.1, 0.5, 0.0, -0.3, 0.2, 2.0, -2.0]
    for k in range(2000):
        forces = rng.normal(size=8) * 30.0
        commands = rng.uniform(-1.2, 1.2, size=8)
        forces[k % 8] = special_forces[k % len(special_forces)]
        commands[k % 8] = special_commands[k % len(special_commands)]
        expected_cmd = [c.command_from_force(np.array([f]))[0] for c, f in zip(curves.curves, forces, strict=True)]
        expected_f = [c.force_from_command(np.array([u]))[0] for c, u in zip(curves.curves, commands, strict=True)]
        assert np.array_equal(curves.command_from_force(forces), expected_cmd)
        assert np.array_equal(curves.force_from_command(commands), expected_f)
    with pytest.raises(ValueError, match="finite"):
        curves.command_from_force([np.nan] + [0.0] * 7)
    with pytest.raises(ValueError, match="shape"):
        curves.force_from_command([0.0] * 7)


def test_compiled_rk4_step_equals_the_stage_by_stage_step(setup):
    """The RK4 step with its four stages compiled into one function gives the same doubles as the
    stage-by-stage scalar step (`_step_one`), which the batch check above compares with the array form."""
    from gcs_bridge.model.plant import _scalar_derivative, _step_one, _step_one_compiled

    rng = np.random.default_rng(11)
    f = _scalar_derivative(setup.model)
    for _ in range(200):
        x = initial_state(rng.normal(size=3), rng.uniform(-1, 1, size=3), rng.normal(size=6))
        tau = rng.normal(size=setup.model.n_dof) * 40
        dt = float(rng.choice([0.001, 0.01, 0.05]))
        want = _step_one(f, x.tolist(), tau.tolist(), dt)
        assert _step_one_compiled(setup.model, x.tolist(), tau.tolist(), dt) == want
