from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gcs_bridge.model import VehicleModel
from gcs_bridge.model.dynamics import (
    coriolis_from_mass,
    coriolis_times,
    damping_matrix,
    inertia_about_origin,
    inertia_tensor,
    restoring_forces,
    rigid_body_mass_matrix,
)
from gcs_bridge.model.kinematics import rotation_zyx
from gcs_bridge.model.plant import initial_state, step_plant
from tests.conftest import random_spd

seeds = st.integers(0, 2**32 - 1)
nu6 = st.lists(st.floats(-5, 5), min_size=6, max_size=6).map(np.array)


def _model(M_RB, M_A=None, dofs=(0, 1, 2, 3, 4, 5), W=0.0, B=0.0, r_G=(0, 0, 0), r_B=(0, 0, 0), D_L=None):
    z = np.zeros((6, 6, 6))
    return VehicleModel(name="t", dof_indices=tuple(dofs), M_RB_full=np.asarray(M_RB, float),
                        M_A_full=np.zeros((6, 6)) if M_A is None else np.asarray(M_A, float),
                        D_L_full=np.zeros((6, 6)) if D_L is None else D_L, D_quadratic_full=z, D_cubic_full=z,
                        weight_N=np.asarray(W, float), buoyancy_N=np.asarray(B, float),
                        r_G_m=np.asarray(r_G, float), r_B_m=np.asarray(r_B, float))


def test_inertia_tensor_uses_fossens_sign_for_products():
    inertia = inertia_tensor(1.0, 2.0, 3.0, Ixy=0.1, Ixz=0.2, Iyz=0.3)
    assert np.allclose(inertia, [[1, -0.1, -0.2], [-0.1, 2, -0.3], [-0.2, -0.3, 3]])


def test_parallel_axis_and_rigid_body_mass_matrix():
    m, r = 2.0, np.array([1.0, 0.0, 0.0])
    I_O = inertia_about_origin(np.diag([1.0, 1.0, 1.0]), m, r)
    assert np.allclose(I_O, np.diag([1.0, 3.0, 3.0]))  # I_y, I_z gain m·x²
    M = rigid_body_mass_matrix(m, r, I_O)
    assert np.allclose(M, M.T)
    # a force through the CG: M_RB [v; 0] gives the moment r_G × (m v)
    assert np.allclose((M @ [0, 1, 0, 0, 0, 0])[3:], np.cross(r, [0, m, 0]))


@given(seeds, nu6, nu6)
def test_coriolis_is_skew_symmetric_and_matches_its_fast_forms(seed, nu, s):
    M = random_spd(np.random.default_rng(seed), 6)
    C = coriolis_from_mass(M, nu)
    assert np.allclose(C, -C.T)
    assert abs(s @ C @ s) < 1e-9 * (1 + np.abs(C).max() * (s @ s))
    assert np.allclose(coriolis_times(M, nu, s), C @ s)
    model = _model(M)
    assert np.allclose(model.coriolis(nu), C, atol=1e-10)
    assert np.allclose(model.coriolis_times(nu, s), C @ s, atol=1e-9)


def test_coriolis_is_linear_in_the_mass_matrix():
    rng = np.random.default_rng(1)
    A, B, nu = random_spd(rng, 6), random_spd(rng, 6), rng.normal(size=6)
    assert np.allclose(coriolis_from_mass(A + B, nu), coriolis_from_mass(A, nu) + coriolis_from_mass(B, nu))


def test_reduced_3dof_coriolis_equals_fossens_surface_vessel_form():
    # Fossen (2021) eqs. 6.99–6.100: 3-DOF C_RB and C_A for a vessel with CG at (x_g, 0, 0).
    m, x_g, I_z = 23.8, 0.046, 1.76
    M_RB = rigid_body_mass_matrix(m, [x_g, 0, 0], inertia_about_origin(np.diag([1, 1, I_z]), m, [x_g, 0, 0]))
    a11, a22, a26, a66 = 2.0, 10.0, 0.5, 1.0
    M_A = np.zeros((6, 6))
    M_A[0, 0], M_A[1, 1], M_A[5, 5] = a11, a22, a66
    M_A[1, 5] = M_A[5, 1] = a26
    model = _model(M_RB, M_A, dofs=(0, 1, 5))
    u, v, r = 0.7, -0.2, 0.3
    C_RB = np.array([[0, 0, -m * (x_g * r + v)], [0, 0, m * u], [m * (x_g * r + v), -m * u, 0]])
    C_A = np.array([[0, 0, -a22 * v - a26 * r], [0, 0, a11 * u], [a22 * v + a26 * r, -a11 * u, 0]])
    assert np.allclose(model.coriolis(np.array([u, v, r])), C_RB + C_A)


@given(st.floats(-1.5, 1.5), st.floats(-1.4, 1.4), st.floats(-3, 3))
def test_restoring_forces_equal_fossens_euler_form(phi, theta, psi):
    W, B, (xg, yg, zg), (xb, yb, zb) = 180.0, 150.0, (-0.5, 0.1, 0.4), (0.2, -0.1, -0.1)
    g = restoring_forces(rotation_zyx(phi, theta, psi), W, B, [xg, yg, zg], [xb, yb, zb])
    s, c = np.sin, np.cos
    expected = [  # Fossen (2021) eq. 4.6
        (W - B) * s(theta),
        -(W - B) * c(theta) * s(phi),
        -(W - B) * c(theta) * c(phi),
        -(yg * W - yb * B) * c(theta) * c(phi) + (zg * W - zb * B) * c(theta) * s(phi),
        (zg * W - zb * B) * s(theta) + (xg * W - xb * B) * c(theta) * c(phi),
        -(xg * W - xb * B) * c(theta) * s(phi) - (yg * W - yb * B) * s(theta),
    ]
    assert np.allclose(g, expected)
    model = _model(np.eye(6), W=W, B=B, r_G=[xg, yg, zg], r_B=[xb, yb, zb])
    assert np.allclose(model.restoring(rotation_zyx(phi, theta, psi)), expected)


def test_damping_matrix_terms():
    D_L = np.diag([1.0, 2, 3, 4, 5, 6])
    Q = np.zeros((6, 6, 6))
    Q[0, 0, 0] = 10.0           # d11_u: |u|
    Q[5, 1, 1] = 7.0            # d22_r: coupled |r| term in sway
    K = np.zeros((6, 6, 6))
    K[0, 0, 0] = 3.0            # d11_u cubic: u²
    nu = np.array([-2.0, 0, 0, 0, 0, 0.5])
    D = damping_matrix(nu, D_L, Q, K)
    assert D[0, 0] == pytest.approx(1 + 10 * 2 + 3 * 4)
    assert D[1, 1] == pytest.approx(2 + 7 * 0.5)
    assert D[5, 5] == pytest.approx(6)


def test_unforced_undamped_plant_conserves_kinetic_energy(as500):
    """C(ν) does no work (νᵀCν = 0): with D = 0, g = 0, τ = 0 the kinetic energy stays constant."""
    p = as500
    model = _model(p.M_RB, p.M_A)
    x = initial_state(nu=[1.0, 0.3, -0.2, 0.1, 0.05, -0.1])
    energy = lambda x: 0.5 * x[7:] @ model.M @ x[7:]  # noqa: E731
    e0 = energy(x)
    for _ in range(2000):
        x = step_plant(model, x, np.zeros(6), 1e-3)
    assert energy(x) == pytest.approx(e0, rel=1e-8)
    assert not np.allclose(x[7:], [1.0, 0.3, -0.2, 0.1, 0.05, -0.1])  # the motion did change


def test_case2_scaling_halves_only_the_rigid_body(as500):
    model = as500.model()
    half = model.with_rigid_body_scaled(0.5)
    assert np.allclose(half.M_RB_full, 0.5 * model.M_RB_full)
    assert np.allclose(half.M_A_full, model.M_A_full)
    assert half.weight_N == model.weight_N
    assert model.with_rigid_body_scaled(0.5, scale_weight=True).weight_N == pytest.approx(0.5 * model.weight_N)


@given(seeds, nu6)
def test_rigid_body_coriolis_equals_newton_euler(seed, nu):
    """C_RB(ν)ν from m2c equals the Newton–Euler terms about CO for a general body: f = m(ω×v + ω×(ω×r_G)),
    m = ω×(I_O ω) + m r_G×(ω×v) (Fossen 2021 §3.3) — with products of inertia and r_G off every axis."""
    rng = np.random.default_rng(seed)
    m = rng.uniform(1, 50)
    r_g = rng.uniform(-1, 1, size=3)
    a = rng.normal(size=(3, 3))
    I_G = a @ a.T + 3 * np.eye(3)          # products of inertia everywhere
    I_O = inertia_about_origin(I_G, m, r_g)
    M = rigid_body_mass_matrix(m, r_g, I_O)
    v, w = nu[:3], nu[3:]
    force = m * (np.cross(w, v) + np.cross(w, np.cross(w, r_g)))
    moment = np.cross(w, I_O @ w) + m * np.cross(r_g, np.cross(w, v))
    assert np.allclose(coriolis_from_mass(M, nu) @ nu, np.concatenate([force, moment]), atol=1e-9)


@given(seeds)
def test_parallel_axis_with_general_offset_and_products(seed):
    rng = np.random.default_rng(seed)
    m, r = rng.uniform(1, 10), rng.uniform(-1, 1, size=3)
    a = rng.normal(size=(3, 3))
    I_G = a @ a.T + np.eye(3)
    expected = I_G + m * ((r @ r) * np.eye(3) - np.outer(r, r))   # Steiner, tensor form
    assert np.allclose(inertia_about_origin(I_G, m, r), expected)
