"""The discrete controller: integral state, ν̇_d estimation, anti-windup, purity, and the Lyapunov
function (18) decreasing along a simulated closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_bridge.control import Gains, VelocityController, make_law
from gcs_bridge.model.plant import NU, attitude_matrix, initial_state, step_plant
from gcs_bridge.paper.runs import desired_velocity


def _controller(p, kind="transformed", **kw):
    g = p.gains[kind]
    return VelocityController(make_law(kind, p.model(), Gains(g.k_D, g.k_I, g.Lambda)), **kw)


def test_compute_and_advance_do_not_mutate_their_inputs(as500):
    ctl = _controller(as500)
    s0 = ctl.initial_state()
    nu, nu_d = np.zeros(6), np.ones(6)
    step = ctl.compute(s0, nu, np.eye(3), nu_d, None, 0.01)
    s1 = ctl.advance(s0, step, None, 0.01)
    assert np.all(s0.z == 0) and s0.setpoint_filtered is None
    assert np.allclose(s1.z, 0.01 * nu_d)                # forward Euler of ż = ν̃ (eq. 12)
    again = ctl.compute(s0, nu, np.eye(3), nu_d, None, 0.01)
    assert np.array_equal(again.law.tau, step.law.tau)   # same inputs, same output: replayable


def test_setpoint_derivative_filter_tracks_a_ramp_and_survives_bad_dt(as500):
    ctl = _controller(as500, derivative_cutoff_hz=5.0)
    state = ctl.initial_state()
    slope = np.array([0.5, 0, -0.2, 0, 0, 0.1])
    dt = 0.01
    for k in range(200):
        step = ctl.compute(state, np.zeros(6), np.eye(3), slope * k * dt, None, dt)
        state = ctl.advance(state, step, None, dt)
    assert np.allclose(step.nu_d_dot, slope, rtol=1e-6)
    # a repeated timestamp (dt = 0) or a backward one holds the last estimate: no division by zero
    for bad in (0.0, -0.5):
        held = ctl.compute(state, np.zeros(6), np.eye(3), slope * 300 * dt, None, bad)
        assert np.all(np.isfinite(held.law.tau))
        assert np.allclose(held.nu_d_dot, state.setpoint_rate)


def test_first_setpoint_gives_no_derivative_kick(as500):
    ctl = _controller(as500)
    step = ctl.compute(ctl.initial_state(), np.zeros(6), np.eye(3), np.full(6, 3.0), None, 0.01)
    assert np.all(step.nu_d_dot == 0)


def test_feed_forward_is_used_when_given(as500):
    ctl = _controller(as500)
    ff = np.array([1.0, 0, 0, 0, 0, 0])
    step = ctl.compute(ctl.initial_state(), np.zeros(6), np.eye(3), np.zeros(6), ff, 0.01)
    assert np.array_equal(step.nu_d_dot, ff)


def test_conditional_anti_windup_freezes_only_the_winding_dof(as500):
    ctl = _controller(as500, anti_windup="conditional")
    state = ctl.initial_state()
    nu_d = np.array([2.0, 0, 0, 0, 0, 0])
    step = ctl.compute(state, np.zeros(6), np.eye(3), nu_d, None, 0.01)
    unallocated = np.zeros(6)
    unallocated[0] = step.law.tau[0] - 107.0             # surge saturated in the direction of growth
    s1 = ctl.advance(state, step, unallocated, 0.01)
    assert not s1.integrating[0] and s1.integrating[1:].all()
    s2 = ctl.advance(s1, ctl.compute(s1, np.zeros(6), np.eye(3), nu_d, None, 0.01), unallocated, 0.01)
    assert s2.z[0] == s1.z[0]                            # frozen
    # the opposite sign of shortfall (the error would unwind it) keeps integrating
    s3 = ctl.advance(state, step, -unallocated, 0.01)
    assert s3.integrating.all()
    # "none" never freezes
    plain = _controller(as500, anti_windup="none")
    assert plain.advance(state, step, unallocated, 0.01).integrating.all()


def test_controller_rejects_bad_settings(as500):
    with pytest.raises(ValueError):
        _controller(as500, anti_windup="clamp-ish")
    with pytest.raises(ValueError):
        _controller(as500, derivative_cutoff_hz=math.nan)


@pytest.mark.parametrize("kind", ["transformed", "classical"])
def test_lyapunov_function_18_decreases_along_the_closed_loop(as500, kind):
    """Exact parameters, no limits, profile (27): L = ½ s_ζᵀs_ζ + ½ zᵀk_I z (18) never increases (beyond
    the O(dt) of the held control), and ν̃ → 0. For the classical law the analogous L = ½ sᵀMs + ½ zᵀk_I z."""
    ctl = _controller(as500, kind)
    model = ctl.law.model
    g = ctl.law.gains
    Phi = np.linalg.cholesky(model.M).T
    x = initial_state()
    state = ctl.initial_state()
    dt = 2e-4
    L = []
    for k in range(int(3.0 / dt)):
        t = k * dt
        nu, R = x[NU], attitude_matrix(x)
        nu_d, nu_d_dot = desired_velocity(t)
        step = ctl.compute(state, nu, R, nu_d, nu_d_dot, dt)
        s = step.law.s
        energy = 0.5 * (Phi @ s) @ (Phi @ s) if kind == "transformed" else 0.5 * s @ model.M @ s
        L.append(energy + 0.5 * state.z @ (g.k_I * state.z))
        state = ctl.advance(state, step, None, dt)
        x = step_plant(model, x, step.law.tau, dt)
    L = np.array(L)
    assert np.all(np.diff(L) <= 1e-3 * dt * L[0])
    assert L[-1] < 0.05 * L[0]   # the slow z-mode (Λ = 0.2 rad/s in rotation) is still decaying at 3 s
    assert np.abs(desired_velocity(3.0)[0] - x[NU]).max() < 0.05  # inside the paper's 0.05 band


def test_batched_runs_equal_single_runs(as500):
    """StackedVelocityLaw and the batched paper simulation give exactly what one run at a time gives."""
    from gcs_bridge.control import StackedVelocityLaw
    from gcs_bridge.paper.runs import RunSpec, simulate

    model = as500.model()
    laws = [make_law(k, model, Gains(**vars(as500.gains[k]))) for k in ("transformed", "classical")]
    stacked = StackedVelocityLaw.of(laws)
    rng = np.random.default_rng(1)
    nu, nu_d, nu_d_dot, z = (rng.normal(size=(2, 6)) for _ in range(4))
    R = np.stack([np.eye(3)] * 2)
    batch = stacked.wrench(nu, R, nu_d, nu_d_dot, z).tau
    for i, law in enumerate(laws):
        assert np.allclose(batch[i], law.wrench(nu[i], R[i], nu_d[i], nu_d_dot[i], z[i]).tau, rtol=1e-12)
    runs = [RunSpec("transformed", 2, True), RunSpec("classical", 1, False)]
    together = simulate(as500, runs, duration_s=1.0)
    for spec, joint in zip(runs, together, strict=True):
        (alone,) = simulate(as500, [spec], duration_s=1.0)
        assert np.allclose(joint.nu, alone.nu, atol=1e-12) and np.allclose(joint.tau, alone.tau, atol=1e-9)


def test_anti_windup_freezes_a_coupled_dof_and_the_frozen_rate_enters_nu_r_dot(as500):
    """Saturate yaw only on the coupled airship: yaw stops integrating, sway (coupled to yaw through
    M and K_D) keeps integrating, and ν̇_r of the frozen DOF no longer carries Λν̃."""
    ctl = _controller(as500, anti_windup="conditional")
    state = ctl.initial_state()
    nu_d = np.array([0.0, 0.2, 0.0, 0.0, 0.0, 0.3])
    step = ctl.compute(state, np.zeros(6), np.eye(3), nu_d, np.zeros(6), 0.01)
    short = np.zeros(6)
    short[5] = step.law.tau[5] - np.sign(step.law.tau[5]) * 27.0      # yaw beyond T_max,z
    state = ctl.advance(state, step, short, 0.01)
    assert not state.integrating[5] and state.integrating[1]
    step2 = ctl.compute(state, np.zeros(6), np.eye(3), nu_d, np.zeros(6), 0.01)
    lam = ctl.law.gains.Lambda
    assert step2.law.nu_r_dot[5] == pytest.approx(0.0)                 # ż_r frozen: ν̇_r = ν̇_d = 0
    assert step2.law.nu_r_dot[1] == pytest.approx(lam[1] * nu_d[1])    # sway still integrating
    z_before = state.z.copy()
    state = ctl.advance(state, step2, short, 0.01)
    assert state.z[5] == z_before[5] and state.z[1] > z_before[1]
