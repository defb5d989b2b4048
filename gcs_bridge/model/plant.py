"""The vehicle as a dynamical system, ẋ = f(x, τ), and a fixed-step RK4 integrator.

State x (..., 13) = [p_N (3, m, NED), q_NB (4, unit quaternion, scalar first), ν (6, body FRD)].
Attitude is integrated as a quaternion (no Euler singularity); ν of the constrained DOFs of a reduced
model stays zero. τ (..., n) is in the model's reduced space and held constant over a step (zero-order
hold, as a digital controller applies it).
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from functools import partial
from weakref import WeakKeyDictionary

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs_bridge.model.dynamics import VehicleModel, matvec
from gcs_bridge.model.kinematics import quaternion_from_euler, quaternion_rate
from gcs_bridge.model.straight_line import compile_function, linear_terms, sum_of_products, unpack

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


#: flat R_NB = ROTATION_OF_QQ · (q ⊗ q) (9, 16) and q̇ = QUATERNION_RATE_OF_QW · (q ⊗ ω) (4, 12)
ROTATION_OF_QQ, QUATERNION_RATE_OF_QW = _bilinear_tensors()


def attitude_matrix(x: Array) -> Array:
    """R_NB (..., 3, 3) of plant states x (..., 13), through the quadratic form (cheap in batches)."""
    q = x[..., Q_NB]
    batch = x.shape[:-1]
    return ((q[..., :, None] * q[..., None, :]).reshape(*batch, 16) @ ROTATION_OF_QQ.T).reshape(*batch, 3, 3)


def plant_derivative(model: VehicleModel, x: Array, tau: Array) -> Array:
    """ẋ for eqs. (1)–(2) with quaternion kinematics (Fossen eq. 2.83)."""
    q = x[..., Q_NB]
    nu_full = x[..., NU]
    batch = x.shape[:-1]
    R_NB = attitude_matrix(x)
    dx = np.empty(np.broadcast_shapes(x.shape, (*np.shape(tau)[:-1], STATE_SIZE)))
    dx[..., P_N] = matvec(R_NB, nu_full[..., :3])
    dx[..., Q_NB] = (q[..., :, None] * nu_full[..., None, 3:]).reshape(*batch, 12) @ QUATERNION_RATE_OF_QW.T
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
    if x.ndim == 1 and model.M.ndim == 2 and np.ndim(tau) == 1:
        return np.array(_step_one_compiled(model, x.tolist(), np.asarray(tau, dtype=float).tolist(), dt))
    x_next = rk4_step(lambda s: plant_derivative(model, s, tau), x, dt)
    x_next[..., Q_NB] /= np.linalg.norm(x_next[..., Q_NB], axis=-1, keepdims=True)
    return x_next


ScalarDerivative = Callable[[list[float], list[float]], list[float]]
_SCALAR_DERIVATIVES: WeakKeyDictionary[VehicleModel, ScalarDerivative] = WeakKeyDictionary()
_BY_NUMBERS: dict[bytes, ScalarDerivative] = {}   # models rebuilt with the same numbers share their code


def _step_one(f: ScalarDerivative, x: list[float], tau: list[float], dt: float) -> list[float]:
    """`step_plant` for one vehicle on lists: the same RK4 combinations in the same order."""
    h = 0.5 * dt
    k1 = f(x, tau)
    k2 = f([a + h * b for a, b in zip(x, k1, strict=True)], tau)
    k3 = f([a + h * b for a, b in zip(x, k2, strict=True)], tau)
    k4 = f([a + dt * b for a, b in zip(x, k3, strict=True)], tau)
    c = dt / 6.0
    out = [a + c * (b1 + 2.0 * b2 + 2.0 * b3 + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)]
    q0, q1, q2, q3 = out[3:7]
    norm = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    out[3:7] = q0 / norm, q1 / norm, q2 / norm, q3 / norm
    return out


ScalarStep = Callable[[list[float], list[float], float], list[float]]
_SCALAR_STEPS: dict[ScalarDerivative, ScalarStep] = {}


def _step_one_compiled(model: VehicleModel, x: list[float], tau: list[float], dt: float) -> list[float]:
    """`_step_one` with the RK4 stages compiled into one function (`_compile_rk4`): the same doubles."""
    return scalar_step(model)(x, tau, dt)


def _scalar_derivative(model: VehicleModel) -> ScalarDerivative:
    """`plant_derivative` of one (unbatched) model as compiled scalar code on lists, built on first use."""
    f = _SCALAR_DERIVATIVES.get(model)
    if f is None:
        key = model.straight_line_key()
        f = _BY_NUMBERS.get(key)
        if f is None:
            if len(_BY_NUMBERS) > 256:
                _BY_NUMBERS.clear()
            f = _BY_NUMBERS[key] = _compile_derivative(model)
        _SCALAR_DERIVATIVES[model] = f
    return f


def _compile_derivative(model: VehicleModel) -> ScalarDerivative:
    """ẋ = [R_NB v_B; T_q(q) ω_B; ν̇] with R_NB the homogeneous quadratic of `_rotation_homogeneous`, T_q of
    `quaternion_rate` and ν̇ = M⁻¹(τ − (C(ν) + D(ν))ν − g) over the model's DOFs (zero in the others)."""
    sel = list(model.dof_indices)
    n = len(sel)
    nu_full = [f"v{i}" for i in range(6)]
    nu, tau, rhs = [nu_full[k] for k in sel], [f"t{i}" for i in range(n)], [f"rhs{i}" for i in range(n)]
    body = [unpack(["p0", "p1", "p2", "qn", "q1", "q2", "q3", *nu_full], "x"), unpack(tau, "tau")]
    # the ten products of R_NB computed once each (the same products as eq. 2.65 written out), and
    # 2.0 for 2: a float literal takes CPython's float fast path, the product is the same double
    body += [
        "qnqn = qn * qn", "q1q1 = q1 * q1", "q2q2 = q2 * q2", "q3q3 = q3 * q3",
        "q1q2 = q1 * q2", "q3qn = q3 * qn", "q1q3 = q1 * q3", "q2qn = q2 * qn", "q2q3 = q2 * q3", "q1qn = q1 * qn",
        "R00 = qnqn + q1q1 - q2q2 - q3q3", "R01 = 2.0 * (q1q2 - q3qn)", "R02 = 2.0 * (q1q3 + q2qn)",
        "R10 = 2.0 * (q1q2 + q3qn)", "R11 = qnqn - q1q1 + q2q2 - q3q3", "R12 = 2.0 * (q2q3 - q1qn)",
        "R20 = 2.0 * (q1q3 - q2qn)", "R21 = 2.0 * (q2q3 + q1qn)", "R22 = qnqn - q1q1 - q2q2 + q3q3",
    ]
    lines, terms = model.straight_line_terms(nu, nu, ["R20", "R21", "R22"])
    body += lines
    body += [f"{rhs[i]} = {tau[i]} - ({sum_of_products(terms[i])})" for i in range(n)]
    accel = linear_terms(model.M_inv, rhs)
    dv = ["0.0"] * 6
    for i, k in enumerate(sel):
        dv[k] = f"({sum_of_products(accel[i])})"
    body.append("return [" + ", ".join([
        "R00 * v0 + R01 * v1 + R02 * v2", "R10 * v0 + R11 * v1 + R12 * v2", "R20 * v0 + R21 * v1 + R22 * v2",
        "-0.5 * (q1 * v3 + q2 * v4 + q3 * v5)", "0.5 * (qn * v3 - q3 * v4 + q2 * v5)",
        "0.5 * (q3 * v3 + qn * v4 - q1 * v5)", "0.5 * (-q2 * v3 + q1 * v4 + qn * v5)", *dv]) + "]")
    derivative: ScalarDerivative = compile_function("plant_derivative", ["x", "tau"], body)
    return derivative


_NAME = re.compile(r"\b[A-Za-z_]\w*\b")
_TAU_NAME = re.compile(r"t\d+")


def _compile_rk4(derivative: ScalarDerivative) -> ScalarStep:
    """`_step_one`'s RK4 before the renormalisation as one compiled straight-line function: the four
    derivative bodies inlined (their local names suffixed per stage, τ's shared) and the RK4
    combinations written out, the same operations in the same order as `_step_one` with ``derivative``.
    A stage state no derivative reads (the position: ẋ does not depend on p_N) is not formed, and each
    value is its own assignment (no 13-tuples built and unpacked): neither changes a result."""
    source: str = derivative.source  # type: ignore[attr-defined]
    state_unpack, tau_unpack, *core, ret = [line[4:] for line in source.splitlines()[1:]]
    assert state_unpack.endswith(" = x") and tau_unpack.endswith(" = tau") and ret.startswith("return [")
    state_names = state_unpack[: -len(" = x")].split(", ")
    outputs = ret[len("return ["):-1].split(", ")
    n = STATE_SIZE
    assert len(state_names) == n and len(outputs) == n, (state_names, outputs)
    read = {name for line in [*core, *outputs] for name in _NAME.findall(line)}

    def rename(text: str, k: int) -> str:
        return _NAME.sub(lambda m: m.group(0) if m.group(0) == "abs" or _TAU_NAME.fullmatch(m.group(0))
                         else f"{m.group(0)}_{k}", text)

    x = [f"{name}_1" for name in state_names]      # the first stage's state is x itself
    body = ["h = 0.5 * dt", unpack(x, "x"), tau_unpack]
    for k, combine in enumerate(("", "{x} + h * k1_{i}", "{x} + h * k2_{i}", "{x} + dt * k3_{i}"), start=1):
        if k > 1:
            body += [f"{name}_{k} = {combine.format(x=x[i], i=i)}" for i, name in enumerate(state_names)
                     if name in read]
        body += [rename(line, k) for line in core]
        body += [f"k{k}_{i} = {rename(output, k)}" for i, output in enumerate(outputs)]
    body.append("c = dt / 6.0")
    combined = [f"{x[i]} + c * (k1_{i} + 2.0 * k2_{i} + 2.0 * k3_{i} + k4_{i})" for i in range(n)]
    body.append(f"return [{', '.join(combined)}]")
    step: ScalarStep = compile_function("plant_rk4", ["x", "tau", "dt"], body)
    return step


def scalar_step(model: VehicleModel) -> Callable[[list[float], list[float], float], list[float]]:
    """`step_plant` for one unbatched vehicle on lists, ``(x, tau, dt) -> x_next`` (renormalised): the
    function `step_plant` calls, for a caller that steps one model many times and keeps its state as
    lists."""
    if model.M.ndim != 2:
        raise ValueError("a scalar step is for one vehicle, not a batch")
    derivative = _scalar_derivative(model)
    rk4 = _SCALAR_STEPS.get(derivative)
    if rk4 is None:
        if len(_SCALAR_STEPS) > 256:
            _SCALAR_STEPS.clear()
        rk4 = _SCALAR_STEPS[derivative] = _compile_rk4(derivative)
    return partial(_renormalised, rk4)


def _renormalised(rk4: ScalarStep, x: list[float], tau: list[float], dt: float) -> list[float]:
    out = rk4(x, tau, dt)
    q0, q1, q2, q3 = out[3:7]
    norm = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    out[3:7] = q0 / norm, q1 / norm, q2 / norm, q3 / norm
    return out
