"""The vehicle as a dynamical system, ẋ = f(x, τ), and a fixed-step RK4 integrator.

State x (..., 13) = [p_N (3, m, NED), q_NB (4, unit quaternion, scalar first), ν (6, body FRD)].
Attitude is integrated as a quaternion (no Euler singularity); ν of the constrained DOFs of a reduced
model stays zero. τ (..., n) is in the model's reduced space and held constant over a step (zero-order
hold, as a digital controller applies it).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs_bridge.model.dynamics import VehicleModel, matvec
from gcs_bridge.model.kinematics import quaternion_from_euler, quaternion_rate

Array = NDArray[np.float64]

P_N = slice(0, 3)
Q_NB = slice(3, 7)
NU = slice(7, 13)
STATE_SIZE = 13


def initial_state(p_N_m: ArrayLike = (0, 0, 0), euler_rad: ArrayLike = (0, 0, 0), nu: ArrayLike = (0,) * 6) -> Array:
    """Plant state from position, ZYX Euler angles and 6-DOF body velocity."""
    x = np.zeros(STATE_SIZE)
    x[P_N] = p_N_m
    x[Q_NB] = quaternion_from_euler(*np.asarray(euler_rad, dtype=float))
    x[NU] = nu
    return x


def _rotation_homogeneous(q: Array) -> Array:
    """R_NB(q) written as a homogeneous quadratic in q (uses η² + |ε|² = 1); equals eq. 2.65 for unit q."""
    n, e1, e2, e3 = q
    return np.array([
        [n * n + e1 * e1 - e2 * e2 - e3 * e3, 2 * (e1 * e2 - e3 * n), 2 * (e1 * e3 + e2 * n)],
        [2 * (e1 * e2 + e3 * n), n * n - e1 * e1 + e2 * e2 - e3 * e3, 2 * (e2 * e3 - e1 * n)],
        [2 * (e1 * e3 - e2 * n), 2 * (e2 * e3 + e1 * n), n * n - e1 * e1 - e2 * e2 + e3 * e3],
    ])


def _bilinear_tensors() -> tuple[Array, Array]:
    """R_NB(q) is quadratic in q and T_q(q)ω bilinear in (q, ω): flat(R) = P·(q⊗q), q̇ = Q·(q⊗ω).
    The coefficients are read off the explicit formulas at basis vectors (polarisation), so the tensor
    forms equal them by construction; the tests check it."""
    eye4, eye3 = np.eye(4), np.eye(3)
    P = np.zeros((9, 4, 4))
    for i in range(4):
        for j in range(4):
            f_ij = _rotation_homogeneous(eye4[i] + eye4[j])
            f_i, f_j = _rotation_homogeneous(eye4[i]), _rotation_homogeneous(eye4[j])
            P[:, i, j] = (f_i if i == j else 0.5 * (f_ij - f_i - f_j)).reshape(9)
    Q = np.stack([np.stack([quaternion_rate(eye4[i], eye3[k]) for k in range(3)], axis=-1) for i in range(4)],
                 axis=1)  # (4 out, 4 q, 3 ω)
    return P.reshape(9, 16), Q.reshape(4, 12)


_R_OF_QQ, _QDOT_OF_QW = _bilinear_tensors()


def attitude_matrix(x: Array) -> Array:
    """R_NB (..., 3, 3) of plant states x (..., 13), through the quadratic form (cheap in batches)."""
    q = x[..., Q_NB]
    batch = x.shape[:-1]
    return ((q[..., :, None] * q[..., None, :]).reshape(*batch, 16) @ _R_OF_QQ.T).reshape(*batch, 3, 3)


def plant_derivative(model: VehicleModel, x: Array, tau: Array) -> Array:
    """ẋ for eqs. (1)–(2) with quaternion kinematics (Fossen eq. 2.83)."""
    q = x[..., Q_NB]
    nu_full = x[..., NU]
    batch = x.shape[:-1]
    R_NB = attitude_matrix(x)
    dx = np.empty(np.broadcast_shapes(x.shape, (*np.shape(tau)[:-1], STATE_SIZE)))
    dx[..., P_N] = matvec(R_NB, nu_full[..., :3])
    dx[..., Q_NB] = (q[..., :, None] * nu_full[..., None, 3:]).reshape(*batch, 12) @ _QDOT_OF_QW.T
    dx[..., NU] = model.embed(model.acceleration(model.reduce(nu_full), R_NB, tau))
    return dx


def rk4_step(f: Callable[[Array], Array], x: Array, dt: float) -> Array:
    """One classical Runge–Kutta step of ẋ = f(x)."""
    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def step_plant(model: VehicleModel, x: Array, tau: Array, dt: float) -> Array:
    """Advance the plant by dt under a held τ; the quaternion is renormalised after the step."""
    x_next = rk4_step(lambda s: plant_derivative(model, s, tau), x, dt)
    x_next[..., Q_NB] /= np.linalg.norm(x_next[..., Q_NB], axis=-1, keepdims=True)
    return x_next
