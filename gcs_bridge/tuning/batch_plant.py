"""RK4 of many truth plants at once, in state-major layout (pure numpy, no I/O).

The batch's state is X (13, B): row r is state component r of every member (`gcs_bridge.model.plant`'s
order [p_N, q_NB, ν]), so every term of ẋ is either an elementwise operation on contiguous (B,) rows
or one shared (rows × features) @ (features × B) product, which numpy hands to BLAS. The per-member
stacked products of the (B, 13) layout (`matvec` over (B, 6, 6) stacks) are what that layout pays for.

The members differ from the nominal model only by `PlantCase`'s scales (s_RB, s_A, s_D per member), and
every term of M ν̇ is linear in what a case scales:
    M_b ν̇ = τ − s_RB·C_RB(ν)ν − s_A·C_A(ν)ν − s_D·D(ν)ν − g(R_NB),
so the bilinear terms of all members are one product of a fixed weight matrix with the features
[ν_j ν_k, |ν_j| ν_k, ν_j² ν_k, ν, R_NB[2, :]] (only those with a nonzero weight), and only M_b⁻¹ is per
member (inverted once). The sums run in another order than `plant_derivative`'s, so results agree with
`step_plant` to rounding (tests/test_tuning.py: ~1e-12 relative), not to the bit.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.model import VehicleModel
from gcs_bridge.model.dynamics import coriolis_from_mass
from gcs_bridge.model.plant import NU, Q_NB, QUATERNION_RATE_OF_QW, ROTATION_OF_QQ, STATE_SIZE

Array = NDArray[np.float64]
IndexArray = NDArray[np.intp]

_Q_ROWS = slice(Q_NB.start, Q_NB.stop)
_V_ROWS = slice(NU.start, NU.start + 3)
_W_ROWS = slice(NU.start + 3, NU.stop)




def coriolis_weights(M_full: Array, sel: IndexArray) -> Array:
    """T (n, n, n) with C(ν)v = Σ_jk T[i, j, k] ν_j v_k over the DOFs ``sel`` (C is linear in ν:
    T[:, j, :] = C(e_j), Fossen's form built from M)."""
    eye = np.eye(6)
    T = np.stack([coriolis_from_mass(M_full, eye[j]) for j in range(6)], axis=1)
    reduced: Array = T[np.ix_(sel, sel, sel)]
    return reduced


def drag_weights(model: VehicleModel) -> Array:
    """W (n, 2n, n) with (D(ν) − D_L)v = Σ_ak W[i, a, k] b_a v_k over the basis b = [|ν|, ν²] (reduced)."""
    sel = np.asarray(model.dof_indices)
    Qd = model.D_quadratic_full[np.ix_(sel, sel, sel)]   # Q[k, i, j]: |ν_k| v_j -> row i
    Kd = model.D_cubic_full[np.ix_(sel, sel, sel)]       # K[k, i, j]: ν_k² v_j -> row i
    weights: Array = np.concatenate([np.transpose(Qd, (1, 0, 2)), np.transpose(Kd, (1, 0, 2))], axis=1)
    return weights


class BatchPlant:
    """ẋ and RK4 steps of B scaled copies of ``nominal`` in state-major layout (see the module docstring).

    ``scales`` (B, 3): s_RB, s_A, s_D per member; ``M_inv`` (B, n, n): each member's inverse inertia."""

    def __init__(self, nominal: VehicleModel, scales: Array, M_inv: Array) -> None:
        sel = np.asarray(nominal.dof_indices)
        n = len(sel)
        self.n_dof = n
        self.batch = int(scales.shape[0])
        self._nu_rows: IndexArray | slice = slice(NU.start, NU.stop) if n == 6 else NU.start + sel
        # features [ν_j ν_k (j <= k, as ν_j ν_k = ν_k ν_j) for C_RB, the same for C_A, b_a ν_k, ν, R_NB[2, :]]
        # with b = [|ν|, ν²]; each scaled per member (s_RB, s_A, s_D, s_D, 1); one weight matrix maps them
        # to C ν + D ν + g. A feature b_a ν_k is the product of rows ``pair_rows`` of [ν, |ν|, ν²].
        upper = np.triu(np.ones((n, n)), 1)
        coriolis = []
        for M in (nominal.M_RB_full, nominal.M_A_full):
            T = coriolis_weights(M, sel)
            coriolis.append(T * np.eye(n) + (T + np.swapaxes(T, 1, 2)) * upper)
        used = np.any(np.stack(coriolis) != 0.0, axis=(0, 1))               # (n, n) pairs (j, k)
        cj, ck = np.nonzero(used)
        drag = drag_weights(nominal)                                        # (n, 2n, n)
        drag_used = np.any(drag != 0.0, axis=0)
        da, dk = np.nonzero(drag_used)
        self._basis_rows = n * (1 + (2 if np.any(da >= n) else 1 if len(da) else 0))
        self._pair_rows = np.stack([np.concatenate([cj, cj, n + da]), np.concatenate([ck, ck, dk])]).astype(np.intp)
        down = np.zeros((3, 3, 3))
        down[:, 2, :] = np.eye(3)             # R_NB whose third row is e_c: g is linear in that row
        self._weights = np.ascontiguousarray(np.concatenate(
            [coriolis[0][:, used], coriolis[1][:, used], drag[:, drag_used], nominal.D_L_full[np.ix_(sel, sel)],
             nominal.restoring(down).T], axis=1))
        pairs = self._pair_rows.shape[1]
        self._rows_nu = slice(pairs, pairs + n)
        self._rows_down = slice(pairs + n, pairs + n + 3)
        s_rb, s_a, s_d = scales.T
        self._feature_scales = np.ascontiguousarray(np.concatenate(
            [np.repeat(s_rb[None], len(cj), 0), np.repeat(s_a[None], len(cj), 0),
             np.repeat(s_d[None], len(da) + n, 0)]))
        self._M_inv = np.ascontiguousarray(np.transpose(np.broadcast_to(M_inv, (self.batch, n, n)), (1, 2, 0)))

    def acceleration(self, nu: Array, down: Array, tau: Array, out: Array | None = None) -> Array:
        """ν̇ (n, B) for ν (n, B), the body-frame down axis R_NB[2, :] (3, B) and τ (n, B)."""
        n, b = self.n_dof, nu.shape[1]
        basis = np.empty((self._basis_rows, b))
        basis[:n] = nu
        if self._basis_rows > n:
            np.abs(nu, out=basis[n:2 * n])
        if self._basis_rows > 2 * n:
            np.multiply(nu, nu, out=basis[2 * n:])
        features = np.empty((self._weights.shape[1], b))
        left, right = basis[self._pair_rows]
        scaled = features[:self._rows_nu.stop]
        np.multiply(left, right, out=features[:self._rows_nu.start])
        features[self._rows_nu] = nu
        scaled *= self._feature_scales
        features[self._rows_down] = down
        rhs = self._weights @ features
        np.subtract(tau, rhs, out=rhs)
        accel: Array = np.einsum("ijb,jb->ib", self._M_inv, rhs, out=out)
        return accel

    def derivative(self, x: Array, tau: Array) -> Array:
        """ẋ (13, B) for states x (13, B) under τ (n, B) (eqs. 1–2, quaternion kinematics)."""
        q = x[_Q_ROWS]
        b = x.shape[1]
        rotation = ROTATION_OF_QQ @ (q[:, None, :] * q[None, :, :]).reshape(16, b)            # (9, B), row-major R_NB
        v = x[_V_ROWS]
        dx = np.empty((STATE_SIZE, b))
        if self.n_dof < 6:
            dx[NU] = 0.0
        np.einsum("ijb,jb->ib", rotation.reshape(3, 3, b), v, out=dx[0:3])
        np.matmul(QUATERNION_RATE_OF_QW, (q[:, None, :] * x[None, _W_ROWS]).reshape(12, b), out=dx[_Q_ROWS])
        if isinstance(self._nu_rows, slice):
            self.acceleration(x[self._nu_rows], rotation[6:9], tau, out=dx[self._nu_rows])
        else:
            dx[self._nu_rows] = self.acceleration(x[self._nu_rows], rotation[6:9], tau)
        return dx

    def step(self, x: Array, tau: Array, dt: float) -> Array:
        """One RK4 step of dt under a held τ (n, B), the quaternion renormalised (as `step_plant`)."""
        h = 0.5 * dt
        k1 = self.derivative(x, tau)
        k2 = self.derivative(x + h * k1, tau)
        k3 = self.derivative(x + h * k2, tau)
        k4 = self.derivative(x + dt * k3, tau)
        k2 += k3
        k2 *= 2.0
        k2 += k1
        k2 += k4
        k2 *= dt / 6.0
        x_next = x + k2
        q = x_next[_Q_ROWS]
        q /= np.sqrt((q * q).sum(axis=0))
        return x_next


__all__ = ["BatchPlant", "coriolis_weights", "drag_weights"]
