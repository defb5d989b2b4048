"""The law (11) is implemented exactly as the paper states it, and its closed loop behaves as proved."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_bridge.control import ClassicalVelocityLaw, Gains, TransformedVelocityLaw, inertia_factor, make_law
from gcs_bridge.control.decomposition import transformed_matrix, transformed_vector
from gcs_bridge.model import parse_vehicle
from gcs_bridge.model.kinematics import rotation_zyx
from tests.conftest import VEHICLES, random_spd

seeds = st.integers(0, 2**32 - 1)


@pytest.fixture(scope="module")
def damped_as500():
    """AS500 with damping (linear, quadratic and a coupled term) so that every term of (11) is exercised."""
    data = tomllib.loads((VEHICLES / "as500.toml").read_text())
    data["damping"] = {"linear": {"d11": 2.0, "d22": 5.0, "d33": 5.0, "d44": 3.0, "d55": 30.0, "d66": 30.0,
                                  "d26": 1.0},
                       "quadratic": {"d11_u": 1.5, "d66_r": 20.0, "d22_r": 0.7}}
    data["restoring"]["buoyancy_N"] = 170.0  # a little heavy: g(η) ≠ 0 at level
    return parse_vehicle(data, "as500+damping")


def _gains(p, kind):
    g = p.gains[kind]
    return Gains(g.k_D, g.k_I, g.Lambda)


def _random_state(rng):
    nu = rng.normal(size=6) * [1, 0.5, 0.5, 0.2, 0.2, 0.2]
    R = rotation_zyx(*rng.uniform(-0.5, 0.5, size=3))
    nu_d = rng.normal(size=6)
    nu_d_dot = rng.normal(size=6) * 0.3
    z = rng.normal(size=6) * 0.2
    return nu, R, nu_d, nu_d_dot, z


@given(seeds)
def test_factor_is_upper_triangular_with_M_equal_PhiT_Phi(seed):
    M = random_spd(np.random.default_rng(seed), 6)
    Phi = inertia_factor(M)
    assert np.allclose(np.tril(Phi, -1), 0)
    assert np.all(np.diag(Phi) > 0)
    assert np.allclose(Phi.T @ Phi, M)


def test_factor_rejects_non_symmetric_and_indefinite():
    with pytest.raises(ValueError):
        inertia_factor(np.array([[2.0, 1.0], [0.0, 2.0]]))
    with pytest.raises(np.linalg.LinAlgError):
        inertia_factor(np.diag([1.0, -1.0]))


def test_as500_factor(as500):
    M = as500.model().M
    Phi = inertia_factor(M)
    assert np.allclose(Phi.T @ Phi, M, atol=1e-12 * np.abs(M).max())
    assert np.allclose(np.tril(Phi, -1), 0)


@given(seeds)
@settings(max_examples=50)
def test_nu_form_equals_zeta_form_of_law_11(damped_as500, seed):
    law = TransformedVelocityLaw(model=damped_as500.model(), gains=_gains(damped_as500, "transformed"))
    nu, R, nu_d, nu_d_dot, z = _random_state(np.random.default_rng(seed))
    z_dot = (nu_d - nu) * (np.random.default_rng(seed).random(6) > 0.3)  # anti-windup may freeze some
    tau_nu = law.wrench(nu, R, nu_d, nu_d_dot, z, z_dot).tau
    tau_zeta = law.wrench_zeta(nu, R, nu_d, nu_d_dot, z, z_dot)
    assert np.allclose(tau_nu, tau_zeta, rtol=1e-10, atol=1e-9)


def test_gain_matrices(as500):
    model = as500.model()
    delta = 7.0
    law = TransformedVelocityLaw(model=model, gains=Gains.from_lists([delta] * 6, [1] * 6, [1] * 6))
    assert np.allclose(law.K_D, delta * model.M)          # §3.2: k_D = δI gives K_D = δM
    classical = ClassicalVelocityLaw(model=model, gains=_gains(as500, "classical"))
    assert np.allclose(classical.K_D, np.diag(as500.gains["classical"].k_D))
    with pytest.raises(ValueError):
        make_law("pid", model, _gains(as500, "classical"))
    with pytest.raises(ValueError):
        Gains.from_lists([1, 1, 1, 1, 1, -1], [1] * 6, [1] * 6)


@given(seeds)
@settings(max_examples=50)
def test_closed_loop_satisfies_eq_17_and_the_lyapunov_derivative_21(damped_as500, seed):
    """With exact parameters and no limits: ṡ_ζ + [C_ζ + D_ζ + k_D]s_ζ + Φ⁻ᵀk_I z = 0 (17), and
    L̇ = −s_ζᵀ(D_ζ + k_D)s_ζ − zᵀΛk_I z (21) along the plant's true dynamics."""
    model = damped_as500.model()
    gains = _gains(damped_as500, "transformed")
    law = TransformedVelocityLaw(model=model, gains=gains)
    nu, R, nu_d, nu_d_dot, z = _random_state(np.random.default_rng(seed))
    out = law.wrench(nu, R, nu_d, nu_d_dot, z)
    nu_dot = model.acceleration(nu, R, out.tau)          # the plant, eq. (1)
    Phi, Phi_inv, lam = law.Phi, law.Phi_inv, gains.Lambda
    nu_err = nu_d - nu
    s_zeta = Phi @ (nu_err + lam * z)                   # (14)
    s_zeta_dot = Phi @ (nu_d_dot - nu_dot + lam * nu_err)  # (15), corrected
    C_zeta = transformed_matrix(Phi_inv, model.coriolis(nu))
    D_zeta = transformed_matrix(Phi_inv, model.damping(nu))
    residual = s_zeta_dot + (C_zeta + D_zeta + np.diag(gains.k_D)) @ s_zeta + transformed_vector(Phi_inv, gains.k_I * z)
    assert np.abs(residual).max() < 1e-9 * (1 + np.abs(s_zeta_dot).max())
    L_dot = s_zeta @ s_zeta_dot + z @ (gains.k_I * nu_err)                     # (19)
    L_dot_21 = -s_zeta @ (D_zeta + np.diag(gains.k_D)) @ s_zeta - z @ (lam * gains.k_I * z)  # (21)
    assert L_dot == pytest.approx(L_dot_21, rel=1e-8, abs=1e-9)
    assert L_dot_21 <= 0


def test_classical_closed_loop_has_the_same_structure(damped_as500):
    """The baseline's error dynamics M ṡ + (C + D + k_D)s + k_I z = 0 (ν coordinates)."""
    model = damped_as500.model()
    gains = _gains(damped_as500, "classical")
    law = ClassicalVelocityLaw(model=model, gains=gains)
    nu, R, nu_d, nu_d_dot, z = _random_state(np.random.default_rng(3))
    out = law.wrench(nu, R, nu_d, nu_d_dot, z)
    nu_dot = model.acceleration(nu, R, out.tau)
    s = out.s
    s_dot = nu_d_dot - nu_dot + gains.Lambda * (nu_d - nu)
    residual = model.M @ s_dot + (model.coriolis(nu) + model.damping(nu) + np.diag(gains.k_D)) @ s + gains.k_I * z
    assert np.abs(residual).max() < 1e-9 * (1 + np.abs(model.M @ s_dot).max())


def test_law_broadcasts_over_a_batch(as500):
    model = as500.model()
    law = TransformedVelocityLaw(model=model, gains=_gains(as500, "transformed"))
    rng = np.random.default_rng(5)
    states = [_random_state(rng) for _ in range(4)]
    batch = [np.stack(x) for x in zip(*states, strict=True)]
    out = law.wrench(*batch).tau
    for i, st_ in enumerate(states):
        assert np.allclose(out[i], law.wrench(*st_).tau)


@pytest.mark.parametrize("sel", [(0, 1, 5), (0, 1, 2, 5)], ids=["3dof-surge-sway-yaw", "4dof-surge-sway-heave-yaw"])
def test_reduced_law_uses_the_selected_rows_and_columns(as500, sel):
    """The same law code on a reduced model equals the 6-DOF law restricted to the other velocities held
    at zero, with the reduced mass matrix — the paper's universality claim, in code."""
    import dataclasses

    full = as500.model()
    reduced = dataclasses.replace(full, dof_indices=sel)
    n = len(sel)
    gains = Gains.from_lists([20] * n, [50] * n, [0.9] * n)
    law = TransformedVelocityLaw(model=reduced, gains=gains)
    assert law.Phi.shape == (n, n)
    assert np.allclose(law.Phi.T @ law.Phi, full.M[np.ix_(sel, sel)])
    rng = np.random.default_rng(2)
    nu, nu_d, nu_d_dot, z = (rng.normal(size=n) for _ in range(4))
    R = rotation_zyx(0.1, -0.05, 0.3)
    tau = law.wrench(nu, R, nu_d, nu_d_dot, z).tau
    assert np.allclose(tau, law.wrench_zeta(nu, R, nu_d, nu_d_dot, z))
    # explicit evaluation from the 6-DOF terms
    sel = list(sel)
    M3 = full.M[np.ix_(sel, sel)]
    nu6 = np.zeros(6)
    nu6[sel] = nu
    C3 = full.coriolis(nu6)[np.ix_(sel, sel)]
    nu_r = nu_d + gains.Lambda * z
    s = nu_d - nu + gains.Lambda * z
    K_D = law.Phi.T @ np.diag(gains.k_D) @ law.Phi
    g3 = full.restoring(R)[sel]
    expected = M3 @ (nu_d_dot + gains.Lambda * (nu_d - nu)) + C3 @ nu_r + g3 + K_D @ s + gains.k_I * z
    assert np.allclose(tau, expected)


def test_integral_push_is_the_integral_gain_times_a_vector(damped_as500):
    law = TransformedVelocityLaw(model=damped_as500.model(), gains=_gains(damped_as500, "transformed"))
    rng = np.random.default_rng(9)
    nu, v = rng.normal(size=6), rng.normal(size=6)
    assert np.allclose(law.integral_push(nu, v), law.integral_gain(nu) @ v)
    # and it is ∂τ/∂z: a finite difference of the law in z
    R, nu_d, nu_d_dot, z = np.eye(3), rng.normal(size=6), rng.normal(size=6), rng.normal(size=6)
    h = 1e-6
    z_dot = np.zeros(6)
    tau_pushed = law.wrench(nu, R, nu_d, nu_d_dot, z + h * v, z_dot).tau
    diff = (tau_pushed - law.wrench(nu, R, nu_d, nu_d_dot, z, z_dot).tau) / h
    assert np.allclose(diff, law.integral_push(nu, v), rtol=1e-5, atol=1e-5)
