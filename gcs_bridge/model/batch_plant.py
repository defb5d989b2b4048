"""RK4 of many truth plants at once, in state-major layout (pure numpy, no I/O).

The batch's state is X (13, B): row r is state component r of every member (`gcs_bridge.model.plant`'s
order [p_N, q_NB, ν]), so every term of ẋ is either an elementwise operation on contiguous (B,) rows
or one shared (rows × features) @ (features × B) product, which numpy hands to BLAS.

The members differ from the nominal model only by `PlantCase`'s scales (s_RB, s_A, s_D per member), and
every term of M ν̇ is linear in what a case scales:
    M_b ν̇ = τ − s_RB·C_RB(ν)ν − s_A·C_A(ν)ν − s_D·D(ν)ν − g(R_NB),
so the bilinear terms of all members are one product of a fixed weight matrix with the features
[ν_j ν_k, |ν_j| ν_k, ν_j² ν_k, ν, R_NB] (only the pairs with a nonzero weight), and only M_b⁻¹ is per
member (inverted once). Every array of a step is preallocated per batch size, and the pairs are formed
as products of row ranges (ν_j ν_k for consecutive j and k at once) instead of picked row by row: at
B ≈ 1000 numpy's per-call cost and the passes over memory are what a step costs. The sums run in
another order than `plant_derivative`'s, so results agree with `step_plant` to rounding
(tests/test_tuning.py: ~1e-12 relative), not to the bit.

`BatchPlant.copies` and `velocity_step` integrate ν alone under a given attitude, through the same ν̇ as
ẋ: identification's validation runs all its held-out stretches as members of one batch that way.
"""

from __future__ import annotations

from dataclasses import dataclass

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
_ROTATION_SIZE = 9
_UPPER_QQ_ROWS = [slice(0, 4), slice(4, 7), slice(7, 9), slice(9, 10)]   # q_i q_j, j >= i, by i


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


@dataclass(frozen=True)
class RowProducts:
    """Products of row ranges: out[first + t] = left[l + t] · right[r + t] for t < length."""

    first: int
    left: int
    right: int
    length: int


def row_product_runs(pairs: list[tuple[int, int]]) -> tuple[list[tuple[int, int]], list[RowProducts]]:
    """``pairs`` (left row, right row) reordered so that pairs on one diagonal (l + t, r + t) are
    consecutive, and the runs that form them in one product each."""
    ordered = sorted(pairs, key=lambda p: (p[1] - p[0], p[0]))
    runs: list[RowProducts] = []
    for i, (left, right) in enumerate(ordered):
        last = runs[-1] if runs else None
        if last is not None and left == last.left + last.length and right == last.right + last.length:
            runs[-1] = RowProducts(last.first, last.left, last.right, last.length + 1)
        else:
            runs.append(RowProducts(i, left, right, 1))
    return ordered, runs


class BandedStack:
    """Per-member matrices A (n, n, B) (batch axis last) applied as y = A x for x (n, B), through the
    diagonals that hold a nonzero entry: a diagonal inertia or gain (BlueROV2's) is one product of rows
    instead of an einsum over n² entries. Entries left out are exact zeros, so the sums are the same terms."""

    #: more off-diagonals than this and one einsum over the whole stack is cheaper
    MAX_OFF_DIAGONALS = 2

    def __init__(self, stack: Array) -> None:
        n, b = stack.shape[0], stack.shape[2]
        nonzero = np.any(stack != 0.0, axis=2)
        offsets = [0, *sorted({int(j - i) for i, j in np.argwhere(nonzero)} - {0})]    # the diagonal first: it sets y
        self.dense = np.ascontiguousarray(stack) if len(offsets) - 1 > self.MAX_OFF_DIAGONALS else None
        # offset d: rows i of y get A[i, i + d] x[i + d] for max(0, -d) <= i < min(n, n - d)
        self.bands = [(d, np.ascontiguousarray(np.stack([stack[i, i + d] for i in range(max(0, -d), min(n, n - d))])))
                      for d in offsets]
        self.work = np.empty((n, b))

    def apply(self, x: Array, out: Array) -> None:
        """out (n, B) = A x; ``out`` must not be ``x``."""
        if self.dense is not None:
            np.einsum("ijb,jb->ib", self.dense, x, out=out)
            return
        n = x.shape[0]
        for d, band in self.bands:
            rows = slice(max(0, -d), min(n, n - d))
            source = x[rows.start + d:rows.stop + d]
            if d == 0:
                np.multiply(band, source, out=out)
            else:
                term = self.work[:rows.stop - rows.start]
                np.multiply(band, source, out=term)
                out[rows] += term


class _Work:
    """The preallocated arrays of one batch size."""

    def __init__(self, plant: BatchPlant, b: int) -> None:
        n = plant.n_dof
        # features: [C_RB pairs (× s_RB) | C_A pairs (× s_A) | drag pairs, ν (× s_D) | R_NB (9, row-major)];
        # zeros so that the rotation rows an `acceleration` call leaves unset are finite
        self.features = np.zeros((plant.feature_count, b))
        self.nu = self.features[plant.nu_rows]
        self.rotation = self.features[plant.rotation_rows]
        self.basis = np.empty((2 * n, b))       # [|ν|, ν²]
        self.rhs = np.empty((n, b))
        self.nu_dot = np.empty((n, b))
        self.qq_upper = np.empty((10, b))
        self.qw = np.empty((4, 3, b))
        self.stage = np.zeros((STATE_SIZE, b))   # its p_N rows are never read
        self.k = [np.empty((STATE_SIZE, b)) for _ in range(4)]
        self.norm = np.empty(b)
        self.velocity_k = [np.empty((n, b)) for _ in range(4)]


class BatchPlant:
    """ẋ and RK4 steps of B scaled copies of ``nominal`` in state-major layout (see the module docstring).

    ``scales`` (B, 3): s_RB, s_A, s_D per member; ``M_inv`` (B, n, n): each member's inverse inertia."""

    def __init__(self, nominal: VehicleModel, scales: Array, M_inv: Array) -> None:
        sel = np.asarray(nominal.dof_indices)
        n = len(sel)
        self.n_dof = n
        self.batch = int(scales.shape[0])
        self._nu_state: slice | IndexArray = slice(NU.start, NU.stop) if n == 6 else NU.start + sel
        self._constrained_state = NU.start + np.setdiff1d(np.arange(6), sel)
        upper = np.triu(np.ones((n, n)), 1)
        coriolis = []
        for M in (nominal.M_RB_full, nominal.M_A_full):
            T = coriolis_weights(M, sel)
            coriolis.append(T * np.eye(n) + (T + np.swapaxes(T, 1, 2)) * upper)   # ν_j ν_k = ν_k ν_j: j <= k
        used = np.any(np.stack(coriolis) != 0.0, axis=(0, 1))               # (n, n) pairs (j, k)
        coriolis_pairs, self._coriolis_runs = row_product_runs(
            [(int(j), int(k)) for j, k in np.argwhere(used)])
        drag = drag_weights(nominal)                                        # (n, 2n, n)
        drag_pairs, self._drag_runs = row_product_runs(
            [(int(a), int(k)) for a, k in np.argwhere(np.any(drag != 0.0, axis=0))])
        self._cubic = any(a >= n for a, _ in drag_pairs)
        pc, pd = len(coriolis_pairs), len(drag_pairs)
        self._rb_rows, self._a_rows = slice(0, pc), slice(pc, 2 * pc)
        self._damped_rows = slice(2 * pc, 2 * pc + pd + n)                 # drag pairs and ν: × s_D
        self._drag_start = 2 * pc
        self.nu_rows = slice(2 * pc + pd, 2 * pc + pd + n)
        self.rotation_rows = slice(self.nu_rows.stop, self.nu_rows.stop + _ROTATION_SIZE)
        self.feature_count = self.rotation_rows.stop
        down = np.zeros((3, 3, 3))
        down[:, 2, :] = np.eye(3)             # R_NB whose third row is e_c: g is linear in that row
        columns = [np.array([c[:, j, k] for j, k in coriolis_pairs]).reshape(pc, n).T for c in coriolis]
        gravity = np.zeros((n, _ROTATION_SIZE))
        gravity[:, 6:] = nominal.restoring(down).T
        self._weights = np.ascontiguousarray(np.concatenate(
            [*columns, np.array([drag[:, a, k] for a, k in drag_pairs]).reshape(pd, n).T,
             nominal.D_L_full[np.ix_(sel, sel)], gravity], axis=1))
        self._scales = np.ascontiguousarray(scales.T)                      # (3, B): s_RB, s_A, s_D rows
        self.inverse_inertia = BandedStack(np.transpose(np.broadcast_to(M_inv, (self.batch, n, n)), (1, 2, 0)))
        # R = P (q ⊗ q) with P symmetric in the two q indices: the (i, j) and (j, i) columns folded into one
        # (2 P_ij, exact), so only the products q_i q_j with j >= i are formed
        P = ROTATION_OF_QQ.reshape(_ROTATION_SIZE, 4, 4)
        self._rotation_of_upper_qq = np.ascontiguousarray(np.stack(
            [P[:, i, j] if i == j else P[:, i, j] + P[:, j, i] for i in range(4) for j in range(i, 4)], axis=1))
        self._work: dict[int, _Work] = {}

    @classmethod
    def copies(cls, model: VehicleModel, batch: int) -> BatchPlant:
        """``batch`` unscaled members of ``model`` (every scale 1, its own M⁻¹): one vehicle under several
        inputs at once."""
        return cls(model, np.ones((batch, 3)), model.M_inv)

    def _work_for(self, b: int) -> _Work:
        work = self._work.get(b)
        if work is None:
            work = self._work[b] = _Work(self, b)
        return work

    def attitude_rows(self, x: Array, out: Array) -> Array:
        """R_NB (9, B), row-major per member, of states x (13, B) (the quadratic form of `attitude_matrix`)."""
        work = self._work_for(x.shape[1])
        q = x[_Q_ROWS]
        for i, rows_i in enumerate(_UPPER_QQ_ROWS):      # q_i q_j for j >= i: 10 products, not 16
            np.multiply(q[i], q[i:], out=work.qq_upper[rows_i])
        rows: Array = np.matmul(self._rotation_of_upper_qq, work.qq_upper, out=out)
        return rows

    def _nu_dot(self, work: _Work, tau: Array, out: Array) -> None:
        """ν̇ into ``out`` (n, B) from the features' ν and R_NB rows."""
        n, f, nu, basis = self.n_dof, work.features, work.nu, work.basis
        np.abs(nu, out=basis[:n])
        if self._cubic:
            np.multiply(nu, nu, out=basis[n:])
        for run in self._coriolis_runs:
            np.multiply(nu[run.left:run.left + run.length], nu[run.right:run.right + run.length],
                        out=f[run.first:run.first + run.length])
        start = self._drag_start
        for run in self._drag_runs:
            np.multiply(basis[run.left:run.left + run.length], nu[run.right:run.right + run.length],
                        out=f[start + run.first:start + run.first + run.length])
        np.multiply(f[self._rb_rows], self._scales[1], out=f[self._a_rows])
        f[self._rb_rows] *= self._scales[0]
        f[self._damped_rows] *= self._scales[2]
        np.matmul(self._weights, f, out=work.rhs)
        np.subtract(tau, work.rhs, out=work.rhs)
        self.inverse_inertia.apply(work.rhs, out)

    def acceleration(self, nu: Array, down: Array, tau: Array, out: Array | None = None) -> Array:
        """ν̇ (n, B) for ν (n, B), the body-frame down axis R_NB[2, :] (3, B) and τ (n, B)."""
        work = self._work_for(nu.shape[1])
        work.nu[...] = nu
        work.rotation[:6] = 0.0
        work.rotation[6:] = down
        accel = np.empty_like(work.nu_dot) if out is None else out
        self._nu_dot(work, tau, accel)
        return accel

    def velocity_step(self, nu: Array, down: Array, tau: Array, dt: float | Array,
                      out: Array | None = None) -> Array:
        """One RK4 step of ν̇ alone (`acceleration`) over dt (a float or one per member, (B,)), with the
        down axis (3, B) and τ (n, B) held over the step; ``out`` may be ``nu``."""
        work = self._work_for(nu.shape[1])
        k1, k2, k3, k4 = work.velocity_k
        stage = work.nu                      # each stage is formed where `_nu_dot` reads ν
        work.rotation[:6] = 0.0
        work.rotation[6:] = down             # held over the step: set once for the four stages
        half = 0.5 * np.asarray(dt, dtype=float)
        stage[...] = nu
        self._nu_dot(work, tau, k1)
        np.multiply(half, k1, out=stage)
        stage += nu
        self._nu_dot(work, tau, k2)
        np.multiply(half, k2, out=stage)
        stage += nu
        self._nu_dot(work, tau, k3)
        np.multiply(dt, k3, out=stage)
        stage += nu
        self._nu_dot(work, tau, k4)
        # nu + dt/6 (k1 + 2 k2 + 2 k3 + k4), summed in that order
        k2 *= 2.0
        k2 += k1
        k3 *= 2.0
        k2 += k3
        k2 += k4
        k2 *= np.asarray(dt, dtype=float) / 6.0
        return np.add(nu, k2, out=np.empty_like(nu) if out is None else out)

    def derivative(self, x: Array, tau: Array, out: Array | None = None) -> Array:
        """ẋ (13, B) for states x (13, B) under τ (n, B) (eqs. 1–2, quaternion kinematics); ``out`` must
        not be ``x``."""
        b = x.shape[1]
        work = self._work_for(b)
        dx = np.empty((STATE_SIZE, b)) if out is None else out
        q = x[_Q_ROWS]
        rotation = self.attitude_rows(x, work.rotation)
        np.einsum("ijb,jb->ib", rotation.reshape(3, 3, b), x[_V_ROWS], out=dx[0:3])
        np.multiply(q[:, None, :], x[None, _W_ROWS], out=work.qw)
        np.matmul(QUATERNION_RATE_OF_QW, work.qw.reshape(12, b), out=dx[_Q_ROWS])
        if isinstance(self._nu_state, slice):
            work.nu[...] = x[self._nu_state]
            self._nu_dot(work, tau, dx[self._nu_state])
        else:
            np.take(x, self._nu_state, axis=0, out=work.nu)
            self._nu_dot(work, tau, work.nu_dot)
            dx[self._nu_state] = work.nu_dot
            dx[self._constrained_state] = 0.0
        return dx

    def step(self, x: Array, tau: Array, dt: float, out: Array | None = None) -> Array:
        """One RK4 step of dt under a held τ (n, B), the quaternion renormalised (as `step_plant`);
        ``out`` may be ``x``."""
        work = self._work_for(x.shape[1])
        k1, k2, k3, k4 = work.k
        stage = work.stage
        moving = slice(Q_NB.start, STATE_SIZE)    # ẋ does not depend on p_N: the stages need q and ν only
        h = 0.5 * dt
        self.derivative(x, tau, k1)
        np.multiply(k1[moving], h, out=stage[moving])
        stage[moving] += x[moving]
        self.derivative(stage, tau, k2)
        np.multiply(k2[moving], h, out=stage[moving])
        stage[moving] += x[moving]
        self.derivative(stage, tau, k3)
        np.multiply(k3[moving], dt, out=stage[moving])
        stage[moving] += x[moving]
        self.derivative(stage, tau, k4)
        k2 += k3
        k2 *= 2.0
        k2 += k1
        k2 += k4
        k2 *= dt / 6.0
        x_next = np.add(x, k2, out=np.empty_like(x) if out is None else out)
        q = x_next[_Q_ROWS]
        np.multiply(q, q, out=work.qw[:, 0])
        np.sum(work.qw[:, 0], axis=0, out=work.norm)
        np.sqrt(work.norm, out=work.norm)
        q /= work.norm
        return x_next


__all__ = ["BandedStack", "BatchPlant", "RowProducts", "coriolis_weights", "drag_weights", "row_product_runs"]
