from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from gcs_bridge.model.kinematics import (
    cross,
    euler_from_quaternion,
    euler_rate_matrix,
    jacobian_euler,
    jacobian_quaternion,
    quaternion_from_euler,
    quaternion_rate,
    quaternion_rate_matrix,
    rotation_from_quaternion,
    rotation_zyx,
    skew,
)
from gcs_bridge.model.plant import QUATERNION_RATE_OF_QW, attitude_matrix

angle = st.floats(-3.0, 3.0)
pitch = st.floats(-1.4, 1.4)
vec3 = st.lists(st.floats(-10, 10), min_size=3, max_size=3).map(np.array)


@given(vec3, vec3)
def test_skew_and_cross_are_the_cross_product(a, b):
    assert np.allclose(skew(a) @ b, np.cross(a, b))
    assert np.allclose(cross(a, b), np.cross(a, b))
    assert np.allclose(skew(a), -skew(a).T)


@given(angle, pitch, angle)
def test_rotation_is_proper_and_matches_quaternion(phi, theta, psi):
    R = rotation_zyx(phi, theta, psi)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.isclose(np.linalg.det(R), 1.0)
    q = quaternion_from_euler(phi, theta, psi)
    assert np.isclose(np.linalg.norm(q), 1.0)
    assert np.allclose(rotation_from_quaternion(q), R, atol=1e-12)
    assert np.allclose(euler_from_quaternion(q), [phi, theta, psi], atol=1e-9)
    x = np.zeros(13)
    x[3:7] = q
    assert np.allclose(attitude_matrix(x), R, atol=1e-12)


def test_rotation_known_answer():
    # yaw 90°: body x (forward) points east (NED y)
    assert np.allclose(rotation_zyx(0, 0, np.pi / 2) @ [1, 0, 0], [0, 1, 0])
    # pitch 90° nose up: body x points up (NED -z)
    assert np.allclose(rotation_zyx(0, np.pi / 2, 0) @ [1, 0, 0], [0, 0, -1])


@given(angle, pitch, angle, vec3)
def test_euler_rates_reproduce_the_rotation_derivative(phi, theta, psi, w):
    # Ṙ = R S(ω): integrate Θ̇ = T(Θ)ω over a short step and compare (first order).
    dt = 1e-6
    R = rotation_zyx(phi, theta, psi)
    d = euler_rate_matrix(phi, theta) @ w * dt
    R2 = rotation_zyx(phi + d[0], theta + d[1], psi + d[2])
    assert np.allclose((R2 - R) / dt, R @ skew(w), atol=1e-4 * (1 + np.abs(w).max()) / np.cos(theta) ** 2)


@given(angle, pitch, angle, vec3)
def test_quaternion_rates_reproduce_the_rotation_derivative(phi, theta, psi, w):
    dt = 1e-7
    q = quaternion_from_euler(phi, theta, psi)
    qdot = quaternion_rate(q, w)
    assert np.allclose(qdot, quaternion_rate_matrix(q) @ w)
    assert np.allclose(np.outer(q, w).reshape(12) @ QUATERNION_RATE_OF_QW.T, qdot)
    assert abs(q @ qdot) < 1e-12  # unit norm preserved
    R2 = rotation_from_quaternion((q + qdot * dt) / np.linalg.norm(q + qdot * dt))
    assert np.allclose((R2 - rotation_from_quaternion(q)) / dt, rotation_from_quaternion(q) @ skew(w), atol=1e-4)


def test_jacobians_have_the_block_structure():
    eta = np.array([1, 2, 3, 0.1, -0.2, 0.3])
    J = jacobian_euler(eta)
    assert np.allclose(J[:3, :3], rotation_zyx(*eta[3:]))
    assert np.allclose(J[3:, 3:], euler_rate_matrix(*eta[3:5]))
    assert np.all(J[:3, 3:] == 0) and np.all(J[3:, :3] == 0)
    q = quaternion_from_euler(*eta[3:])
    Jq = jacobian_quaternion(q)
    assert Jq.shape == (7, 6)
    assert np.allclose(Jq[:3, :3], rotation_zyx(*eta[3:]))
    # batch axes broadcast
    assert jacobian_euler(np.stack([eta, eta])).shape == (2, 6, 6)
