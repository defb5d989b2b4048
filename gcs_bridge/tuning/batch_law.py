"""Law (11) over a batch of gain sets with shared products (pure numpy, no I/O).

`VelocityLaw.wrench` evaluates a batch through stacked per-member products (`matvec` over (B, n, 3n)
and (B, n, basis·n) stacks), numpy's slow path for small matrices. Here everything that is the same for
every member (the nominal model's M, C(ν), D(ν), g) is one (weights) @ (features, B) product over
the features [b_a(ν) v_k, v, R_NB[2, :], ν̇_r] (only the pairs with a nonzero weight, b = [ν, |ν|, ν²],
formed as products of row ranges into preallocated rows), and only K_D (per member) is applied per
member, through its nonzero diagonals. The same law in another summation order: tests/test_tuning.py
checks it against the law member by member to 1e-12.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.control.law import LawOutput, VelocityLaw, reference_terms
from gcs_bridge.model.batch_plant import BandedStack, RowProducts, coriolis_weights, drag_weights, row_product_runs

Array = NDArray[np.float64]
IndexArray = NDArray[np.intp]


@dataclass(frozen=True, eq=False)
class BatchLaw(VelocityLaw):
    """``base`` (a law with batched gains over an unbatched nominal model) with `wrench` and
    `integral_push` evaluated through shared products for batches; anything else is ``base``'s."""

    base: VelocityLaw | None = None
    _pair_runs: list[RowProducts] = field(init=False, repr=False)
    _pair_count: int = field(init=False, repr=False)
    _has_drag_pairs: bool = field(init=False, repr=False)
    _weights: Array = field(init=False, repr=False)    # (n, pairs + n + 3 + n): [pairs, v, down, ν̇_r] -> τ
    _K_D_rows: BandedStack | None = field(init=False, repr=False)   # per-member K_D, batch axis last
    _buffers: dict[tuple[int, int], Array] = field(init=False, repr=False, default_factory=dict)

    @staticmethod
    def of(law: VelocityLaw) -> VelocityLaw:
        """``law`` with the batched arithmetic where it applies (an unbatched nominal model), else ``law``."""
        if law.model.M.ndim != 2:
            return law
        return BatchLaw(model=law.model, gains=law.gains, base=law)

    def __post_init__(self) -> None:
        assert self.base is not None
        object.__setattr__(self, "name", self.base.name)
        super().__post_init__()
        m = self.model
        sel = np.asarray(m.dof_indices)
        n = m.n_dof
        pair_weight = np.zeros((n, 3 * n, n))                 # (i, basis a, k): b_a(ν) v_k -> τ_i
        pair_weight[:, :n, :] = coriolis_weights(m.M_full, sel)
        pair_weight[:, n:, :] = drag_weights(m)
        used = np.any(pair_weight != 0.0, axis=0)
        pairs, runs = row_product_runs([(int(a), int(k)) for a, k in np.argwhere(used)])
        object.__setattr__(self, "_pair_runs", runs)
        object.__setattr__(self, "_pair_count", len(pairs))
        object.__setattr__(self, "_has_drag_pairs", any(a >= n for a, _ in pairs))
        down = np.zeros((3, 3, 3))
        down[:, 2, :] = np.eye(3)             # R_NB whose third row is e_c: g is linear in that row
        pair_columns = np.array([pair_weight[:, a, k] for a, k in pairs]).reshape(len(pairs), n).T
        weights = np.concatenate([pair_columns, m.D_L_full[np.ix_(sel, sel)], m.restoring(down).T, m.M], axis=1)
        object.__setattr__(self, "_weights", np.ascontiguousarray(weights))
        K_D = self.K_D
        object.__setattr__(self, "_K_D_rows", BandedStack(np.transpose(K_D, (1, 2, 0))) if K_D.ndim == 3 else None)

    def gain_matrix(self) -> Array:
        assert self.base is not None
        return self.base.K_D

    def _buffer(self, name: int, rows: int, b: int) -> Array:
        """A preallocated (rows, b) array, one per use ``name`` and batch size (the law is evaluated once
        per period and its results are copied out before the next call)."""
        buffer = self._buffers.get((name, b))
        if buffer is None or buffer.shape[0] != rows:
            buffer = self._buffers[(name, b)] = np.empty((rows, b))
        return buffer

    def _velocity_features(self, nu: Array, v: Array, extra: int) -> Array:
        """[b_a(ν) v_k for the used pairs, v, then ``extra`` rows left for the caller] (features, B): the
        batch axis last, so that the pairs are products of whole rows."""
        n, b = nu.shape[-1], nu.shape[0]
        pairs = self._pair_count
        basis = self._buffer(0, 3 * n if self._has_drag_pairs else n, b)
        basis[:n] = nu.T
        if self._has_drag_pairs:
            np.abs(basis[:n], out=basis[n:2 * n])
            np.multiply(basis[:n], basis[:n], out=basis[2 * n:])
        features = self._buffer(1 + extra, pairs + n + extra, b)
        v_rows = features[pairs:pairs + n]
        v_rows[...] = v.T
        for run in self._pair_runs:
            np.multiply(basis[run.left:run.left + run.length], v_rows[run.right:run.right + run.length],
                        out=features[run.first:run.first + run.length])
        return features

    def _batched(self, *arrays: Array) -> bool:
        return all(np.ndim(a) == 2 for a in arrays) and self.gains.Lambda.ndim <= 2

    def _add_K_D_times(self, v: Array, out: Array) -> None:
        """out (n, B) += K_D v for v (B, n)."""
        if self._K_D_rows is None:
            out += self.K_D @ v.T
        else:
            term = self._buffer(-1, v.shape[1], v.shape[0])
            self._K_D_rows.apply(np.ascontiguousarray(v.T), term)
            out += term

    def wrench(self, nu: Array, R_NB: Array, nu_d: Array, nu_d_dot: Array, z: Array,
               z_dot: Array | None = None) -> LawOutput:
        if not (self._batched(nu, nu_d, z, np.asarray(nu_d_dot)) and np.ndim(R_NB) == 3
                and (z_dot is None or z_dot.ndim == 2)):
            return super().wrench(nu, R_NB, nu_d, nu_d_dot, z, z_dot)
        nu_error, s, nu_r, nu_r_dot = reference_terms(self.gains.Lambda, nu, nu_d, nu_d_dot, z, z_dot)
        n = nu.shape[-1]
        features = self._velocity_features(nu, nu_r, 3 + n)
        features[-3 - n:-n] = R_NB[:, 2, :].T
        features[-n:] = nu_r_dot.T
        tau_rows = self._weights @ features
        self._add_K_D_times(s, tau_rows)
        tau_rows += (self.gains.k_I * z).T
        tau = np.ascontiguousarray(tau_rows.T)
        return LawOutput.of(tau, nu, nu_error, s, nu_r, nu_r_dot)

    def integral_push(self, nu: Array, v: Array) -> Array:
        if not self._batched(nu, v):
            return super().integral_push(nu, v)
        lam_v = self.gains.Lambda * v
        features = self._velocity_features(nu, lam_v, 0)
        push_rows = self._weights[:, :features.shape[0]] @ features
        self._add_K_D_times(lam_v, push_rows)
        push_rows += (self.gains.k_I * v).T
        push = np.ascontiguousarray(push_rows.T)
        return push


__all__ = ["BatchLaw"]
