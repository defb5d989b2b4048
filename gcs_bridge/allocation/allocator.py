"""Saturation-aware thruster allocation.

Wrenches are body-frame (FRD) vectors over the model's n DOFs, a subset of Fossen's [X, Y, Z, K, M, N]
in that order (N, N·m); thruster forces are in N, positive along each thruster's axis.

Algorithm of :class:`ThrusterAllocator` (redistributed pseudo-inverse with a ratio test, per group):

1. Fast path: ``f = P @ tau`` with ``P`` the precomputed weighted pseudo-inverse of the healthy
   columns. If every thruster is strictly inside its bounds, this is the answer.
2. Otherwise the priority groups are delivered in order, starting from ``f = 0`` (feasible, since
   ``min <= 0 <= max``). Group k aims at ``d_k = R @ tau_k``: ``tau_k`` is ``tau`` with the other
   groups' DOFs zeroed, ``R = B P`` projects onto the wrenches the healthy thrusters can produce
   (``R = I`` when every DOF is reachable). With every healthy thruster free to start with, repeat:
   ``step = P_F @ d_k`` with the cached pseudo-inverse ``P_F`` of the free columns, so ``B @ step = d_k``
   and the wrench already delivered is not disturbed; move ``f += u * step`` with the largest ``u`` (up
   to the undelivered fraction) that keeps every thruster within bounds (ratio test); freeze the
   thruster that blocks on its bound. Stop when the group is complete (``alpha_k = 1``) or the free
   columns no longer span ``d_k``. Group k is delivered as ``alpha_k * d_k``, ``alpha_k`` in [0, 1]:
   direction-preserving, never per-axis clipping. The free-set pseudo-inverses are precomputed for
   every subset of up to 10 healthy thrusters (one batched SVD), so no pseudo-inverse is computed here.
3. Clamp to the bounds (removes rounding overshoot); failed thrusters are exactly 0 throughout.

Limits: the method is greedy. A frozen thruster never leaves its bound within a group and the
minimum-norm step ignores how close the other thrusters are to their bounds, so ``alpha_k`` can fall
short of the linear-programming optimum of "max alpha_k s.t. B f = sum_{j<k} alpha_j d_j + alpha_k d_k,
bounds" (the greedy point is feasible for that LP, so it is never above it, and its first step is the
scaled plain pseudo-inverse solution, so it is never below that). Measured in tests/test_allocation.py:
on the BlueROV2 Heavy layout greedy equals the single-group LP optimum in every sampled case; on random
6x10 geometries the ratio averages 0.999 with a worst case near 0.95. The groups are sequential: group
k is maximised with the lower groups at zero and is not revisited when a lower group later moves a
thruster off a bound. Each group takes at most (healthy thrusters + 1) steps.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from math import isfinite
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs_bridge.model.straight_line import array_of, compile_function, linear_terms, sum_of_products, unpack

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
PriorityGroups = Sequence[Sequence[int]]
_FastPath = tuple[list[float], list[float], list[float]]  # forces, achieved wrench, unallocated wrench

__all__ = [
    "RANGE_ATOL",
    "RANK_RTOL",
    "AllocationResult",
    "PseudoInverseAllocator",
    "ThrusterAllocator",
    "WrenchBoxAllocator",
]

RANK_RTOL = 1e-9
"""Singular values below RANK_RTOL x the largest singular value of the weighted all-thruster matrix
``W^1/2 B`` count as zero, for every subset of thrusters (rank, range, pseudo-inverses)."""
RANGE_ATOL = 1e-6
"""DOF i is reachable if the unit wrench e_i is within this distance of the healthy columns' range."""

_SPAN_RTOL = 1e-9  # relative residual below which a rank-deficient free set still moves along d exactly
#: the scalar form's products differ from numpy's in the last bits: a ratio-test candidate (a fraction
#: of d_k) within this of the winner, or a fast-path force this close (N) to its bound, could go either
#: way, so that allocation is redone in numpy (the same thrusters saturate as in `allocate`). A ratio of
#: exactly 0 (a thruster pinned on its bound pushed outward) is exact in both and ties with nothing.
_TIE_ATOL = 1e-9
_BOUND_ATOL_N = 1e-9
_EAGER_MAX_THRUSTERS = 10  # precompute all 2**N free-set pseudo-inverses up to here (1024 x N x n floats)


class AllocationResult:
    """Outcome of one allocation (read-only attributes). Arrays are fresh per call.

    forces_N: (N,) per-thruster force, N; within bounds, exactly 0 for failed thrusters. For
        :class:`WrenchBoxAllocator` this is the achieved wrench itself (n,).
    wrench_achieved: (n,) ``B @ forces_N``.
    wrench_unallocated: (n,) ``tau_requested - wrench_achieved``.
    saturated: (N,) bool, healthy thruster (or wrench-box axis) at one of its bounds.
    group_scale: (m,) delivered fraction per priority group (1 for a group with zero request). For
        :class:`ThrusterAllocator` it is alpha_k exactly (group k delivered as alpha_k * requested, up to
        the projection onto reachable wrenches); for the baselines it is the projection coefficient
        ``<achieved_k, requested_k> / |requested_k|**2`` (per axis for :class:`WrenchBoxAllocator`).

    `of_lists` keeps the one-vehicle step's lists and makes each array on first access (most steps'
    results are never read).
    """

    __slots__ = ("_achieved", "_forces", "_saturated", "_scale", "_unallocated")

    _forces: Array | list[float]
    _achieved: Array | list[float]
    _unallocated: Array | list[float]
    _saturated: BoolArray | list[bool]
    _scale: Array | list[float]

    def __init__(self, forces_N: Array, wrench_achieved: Array, wrench_unallocated: Array, saturated: BoolArray,
                 group_scale: Array) -> None:
        self._forces, self._achieved, self._unallocated = forces_N, wrench_achieved, wrench_unallocated
        self._saturated, self._scale = saturated, group_scale

    @classmethod
    def of_lists(cls, forces_N: list[float], wrench_achieved: list[float], wrench_unallocated: list[float],
                 saturated: list[bool], group_scale: list[float]) -> AllocationResult:
        out = object.__new__(cls)
        out._forces, out._achieved, out._unallocated = forces_N, wrench_achieved, wrench_unallocated
        out._saturated, out._scale = saturated, group_scale
        return out

    def _on_read(self, slot: str, make: Callable[[Any], Any]) -> Any:
        """The slot's array, made from its list on the first read and kept."""
        v = getattr(self, slot)
        if isinstance(v, list):
            v = make(v)
            setattr(self, slot, v)
        return v

    @property
    def forces_N(self) -> Array:
        out: Array = self._on_read("_forces", array_of)
        return out

    @property
    def wrench_achieved(self) -> Array:
        out: Array = self._on_read("_achieved", array_of)
        return out

    @property
    def wrench_unallocated(self) -> Array:
        out: Array = self._on_read("_unallocated", array_of)
        return out

    @property
    def saturated(self) -> BoolArray:
        out: BoolArray = self._on_read("_saturated", _bool_array)
        return out

    @property
    def group_scale(self) -> Array:
        out: Array = self._on_read("_scale", array_of)
        return out


def _bool_array(values: list[bool]) -> BoolArray:
    return np.array(values, dtype=bool)


def _as_vector(x: ArrayLike, size: int, name: str) -> Array:
    v = np.asarray(x, dtype=float)
    if v.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},); got {v.shape}.")
    if not np.isfinite(v).all():
        raise ValueError(f"{name} must be finite; got {v}.")
    return v


def _weighted_pinv(a: Array, sqrt_w: Array, cutoff: float) -> tuple[Array, NDArray[np.intp], Array, BoolArray]:
    """Weighted pseudo-inverse of an (..., n, N) stack: f = P tau minimises |f| among the minimisers of
    |W^1/2 (a f - tau)|. The cutoff on singular values is absolute so that a subset of thrusters with only
    negligible columns gets rank 0 rather than a huge inverse. Returns (P, rank, range basis, kept mask)."""
    u, s, vt = np.linalg.svd(sqrt_w[:, None] * a, full_matrices=False)
    keep = s > cutoff
    s_inv = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
    P = (vt.swapaxes(-1, -2) * s_inv[..., None, :]) @ u.swapaxes(-1, -2) * sqrt_w
    return P, keep.sum(axis=-1), u, keep


class _Geometry:
    """Everything that depends on (B, bounds, weights, groups) and the health mask; shared helpers."""

    __slots__ = ("B", "P", "R", "cutoff", "groups", "healthy", "hi", "lo", "members", "rank", "sqrt_w",
                 "unreachable")

    B: Array
    lo: Array
    hi: Array
    sqrt_w: Array
    groups: tuple[tuple[int, ...], ...]
    members: Array
    cutoff: float
    healthy: BoolArray
    P: Array
    R: Array
    rank: int
    unreachable: tuple[int, ...]

    def __init__(self, B: ArrayLike, force_min_N: ArrayLike, force_max_N: ArrayLike,
                 priority_groups: PriorityGroups | None, wrench_weights: ArrayLike | None,
                 healthy: ArrayLike | None) -> None:
        B = np.array(B, dtype=float)
        if B.ndim != 2 or B.shape[0] == 0 or B.shape[1] == 0 or not np.isfinite(B).all():
            raise ValueError(f"B must be a finite (n, N) matrix; got shape {B.shape}.")
        n, N = B.shape
        lo = _as_vector(force_min_N, N, "force_min_N")
        hi = _as_vector(force_max_N, N, "force_max_N")
        if (lo > 0).any() or (hi < 0).any():
            raise ValueError("thruster bounds must satisfy force_min_N <= 0 <= force_max_N.")
        w = np.ones(n) if wrench_weights is None else _as_vector(wrench_weights, n, "wrench_weights")
        if (w <= 0).any():
            raise ValueError("wrench_weights must be positive.")
        groups = ((tuple(range(n)),) if priority_groups is None
                  else tuple(tuple(int(i) for i in g) for g in priority_groups))
        flat = sorted(i for g in groups for i in g)
        if flat != list(range(n)) or any(len(g) == 0 for g in groups):
            raise ValueError(f"priority_groups must cover each DOF 0..{n - 1} exactly once; got {groups}.")
        ok = np.ones(N, bool) if healthy is None else np.array(healthy, dtype=bool)
        if ok.shape != (N,):
            raise ValueError(f"healthy must have shape ({N},); got {ok.shape}.")
        self.B, self.lo, self.hi, self.sqrt_w, self.groups = B, lo, hi, np.sqrt(w), groups
        self.members = np.array([np.isin(np.arange(n), g) for g in groups], dtype=float)  # (m, n)
        self.cutoff = float(RANK_RTOL * np.linalg.norm(self.sqrt_w[:, None] * B, 2))
        for a in (B, lo, hi, self.sqrt_w):
            a.setflags(write=False)
        self._set_health(ok)

    def _set_health(self, ok: BoolArray) -> None:
        self.healthy = ok
        Bh = self.B * ok  # failed columns zeroed
        P, rank, u, keep = _weighted_pinv(Bh, self.sqrt_w, self.cutoff)
        self.P = P * ok[:, None]  # exact zero rows for failed thrusters
        self.R = Bh @ self.P
        self.rank = int(rank)
        u = u[:, keep]  # orthonormal basis of range(W^1/2 Bh); e_i is in it iff e_i is in range(Bh)
        dist = np.linalg.norm(np.eye(len(Bh)) - u @ u.T, axis=0)
        self.unreachable = tuple(int(i) for i in np.flatnonzero(dist > RANGE_ATOL))

    def with_health(self, healthy: ArrayLike) -> _Geometry:
        ok = np.array(healthy, dtype=bool)
        if ok.shape != self.healthy.shape:
            raise ValueError(f"healthy must have shape {self.healthy.shape}; got {ok.shape}.")
        g = object.__new__(_Geometry)
        for name in ("B", "lo", "hi", "sqrt_w", "groups", "members", "cutoff"):
            setattr(g, name, getattr(self, name))
        g._set_health(ok)
        return g

    def group_scale(self, tau: Array, achieved: Array) -> Array:
        """(m,) projection coefficients <achieved_k, tau_k> / |tau_k|^2, 1 where tau_k = 0."""
        members = self.members
        den = members @ (tau * tau)
        out = np.ones(len(den))
        np.divide(members @ (achieved * tau), den, out=out, where=den > 0)
        return out


class _HealthMixin:
    """Read-only geometry properties shared by the thruster allocators."""

    __slots__ = ()
    _g: _Geometry  # a slot of each concrete allocator

    @property
    def B(self) -> Array:
        """(n, N) effectiveness matrix, including failed thrusters' columns (read-only)."""
        return self._g.B

    @property
    def healthy(self) -> BoolArray:
        """(N,) bool health mask (a copy)."""
        return self._g.healthy.copy()

    @property
    def priority_groups(self) -> tuple[tuple[int, ...], ...]:
        return self._g.groups

    @property
    def unreachable_dofs(self) -> tuple[int, ...]:
        """DOFs i (0..n-1) whose unit wrench e_i is farther than RANGE_ATOL from the range of the healthy
        columns (range from their SVD, singular values cut at RANK_RTOL as documented there)."""
        return self._g.unreachable

    @property
    def rank_deficit(self) -> int:
        """n - rank of the healthy columns."""
        return int(self._g.B.shape[0]) - self._g.rank


class ThrusterAllocator(_HealthMixin):
    """Priority-group, direction-preserving allocator (algorithm in the module docstring).

    Args:
        B: (n, N) effectiveness matrix, ``tau = B @ f``.
        force_min_N, force_max_N: (N,) bounds, N, with ``min <= 0 <= max`` (asymmetric allowed).
        priority_groups: sequence of sequences of DOF indices (0..n-1) covering each DOF once, highest
            priority first. Default: a single group (the whole wrench is scaled uniformly).
        wrench_weights: (n,) positive. They only matter when the healthy thrusters cannot produce every
            wrench: requests are then projected onto the reachable ones in this weighted least-squares
            sense (for full row rank the weighted pseudo-inverse is the plain one).
        healthy: (N,) bool, False = failed thruster (its column is removed, its force is exactly 0).
    """

    __slots__ = (
        "_bits",
        "_cache",
        "_dirs",
        "_full",
        "_g",
        "_half",
        "_half_l",
        "_healthy_l",
        "_hi",
        "_hi_l",
        "_inside",
        "_lo",
        "_lo_l",
        "_mid",
        "_mid_l",
        "_n_free",
        "_ones",
        "_ratio_move",
        "_row_cache",
        "_scalar",
    )

    def __init__(self, B: ArrayLike, force_min_N: ArrayLike, force_max_N: ArrayLike, *,
                 priority_groups: PriorityGroups | None = None, wrench_weights: ArrayLike | None = None,
                 healthy: ArrayLike | None = None) -> None:
        g = _Geometry(B, force_min_N, force_max_N, priority_groups, wrench_weights, healthy)
        self._setup(g, {}, {})

    def with_health(self, healthy: ArrayLike) -> ThrusterAllocator:
        """New allocator for another failure mask; shares this one's free-set pseudo-inverse cache."""
        new = object.__new__(ThrusterAllocator)
        new._setup(self._g.with_health(healthy), self._cache, self._row_cache)
        return new

    def _setup(self, g: _Geometry, cache: dict[int, tuple[Array, int]],
               row_cache: dict[int, tuple[list[list[float]], int]]) -> None:
        self._g, self._cache, self._row_cache = g, cache, row_cache
        self._scalar: _ScalarForm | None = None  # compiled on the first `allocate_lists`
        ok = g.healthy
        self._bits = sum(1 << int(i) for i in np.flatnonzero(ok))
        self._n_free = int(ok.sum()) + 1
        self._full = g.rank  # a free set spans every reachable wrench iff its rank equals this
        # Working bounds pin failed thrusters to 0; the strict fast-path test |f - mid| < half ignores them.
        self._lo, self._hi = np.where(ok, g.lo, 0.0), np.where(ok, g.hi, 0.0)
        self._lo_l, self._hi_l = self._lo.tolist(), self._hi.tolist()
        self._healthy_l = ok.tolist()
        self._mid = np.where(ok, (g.lo + g.hi) / 2, 0.0)
        self._half = np.where(ok, (g.hi - g.lo) / 2, np.inf)
        self._mid_l, self._half_l = self._mid.tolist(), self._half.tolist()
        self._inside = _strictly_inside(self._mid_l, self._half_l)
        self._ratio_move = _ratio_move(self._lo_l, self._hi_l)
        self._dirs = tuple(g.R * m for m in g.members)  # tau -> d_k = R tau_k
        self._ones = np.ones(len(g.groups))
        cache[self._bits] = (g.P, g.rank)
        if ok.sum() <= _EAGER_MAX_THRUSTERS:
            self._precompute_subsets()

    def _precompute_subsets(self) -> None:
        """Pseudo-inverses for every subset of the healthy thrusters, in one batched SVD."""
        idx = np.flatnonzero(self._g.healthy)
        subsets = (sum(1 << int(idx[j]) for j in range(len(idx)) if m >> j & 1)
                   for m in range(1, 1 << len(idx)))
        todo = [b for b in subsets if b not in self._cache]
        if not todo:
            return
        N = self._g.B.shape[1]
        cols = np.array([[(b >> i) & 1 for i in range(N)] for b in todo], bool)
        P, ranks, _, _ = _weighted_pinv(self._g.B[None] * cols[:, None, :], self._g.sqrt_w, self._g.cutoff)
        P *= cols[:, :, None]
        for row, b in enumerate(todo):
            self._cache[b] = (P[row], int(ranks[row]))

    def _free_set(self, bits: int) -> tuple[Array, int]:
        hit = self._cache.get(bits)
        if hit is None:  # only above _EAGER_MAX_THRUSTERS healthy thrusters
            cols = np.array([(bits >> i) & 1 for i in range(self._g.B.shape[1])], bool)
            Bf = self._g.B * cols
            P, rank, _, _ = _weighted_pinv(Bf, self._g.sqrt_w, self._g.cutoff)
            hit = (P * cols[:, None], int(rank))
            self._cache[bits] = hit
        return hit

    def allocate(self, tau: ArrayLike) -> AllocationResult:
        """Allocate a requested wrench tau (n,), body frame, N / N·m.

        Raises:
            ValueError: tau has the wrong shape, a non-finite entry or a norm so large (> ~1e154) that its
                square overflows.
        """
        g = self._g
        tau = np.asarray(tau, dtype=float)
        # One dot product rejects inf/nan (and absurd magnitudes whose squares overflow, ~1e154).
        if tau.shape != (g.B.shape[0],):
            raise ValueError(f"tau must have shape ({g.B.shape[0]},); got {tau.shape}.")
        if not isfinite(tau @ tau):
            raise ValueError(f"tau must be finite (and |tau| < 1e150); got {tau!r}.")
        return self._allocate(tau)[0]

    def allocate_lists(self, tau: list[float]) -> tuple[AllocationResult, list[float], list[float]]:
        """`allocate` for one (n,) wrench given as a list of floats (length not checked), in scalar code:
        the result (arrays made on access), and its forces and unallocated wrench as lists (one-vehicle
        hot path). The same algorithm as `allocate` with the matrix-vector products written out, so the
        numbers agree with it to rounding (the order of the additions differs from BLAS's). Raises
        ValueError for a non-finite tau as `allocate` does."""
        scalar = self._scalar
        if scalar is None:
            scalar = self._scalar = _ScalarForm(self._g, self._mid_l, [h - _BOUND_ATOL_N for h in self._half_l],
                                                self._lo_l, self._hi_l, self._healthy_l)
        inside = scalar.in_bounds(tau)
        if inside:
            forces, achieved, unallocated = inside
            # the unsaturated flags and unit scales: shared lists, never mutated (each array is made anew)
            return AllocationResult.of_lists(forces, achieved, unallocated, scalar.none_saturated,
                                             scalar.whole_groups), forces, unallocated
        if inside is False:
            raise ValueError(f"tau must be finite (and |tau| < 1e150); got {tau!r}.")
        return self._allocate_saturated_lists(scalar, tau)

    def _free_rows(self, bits: int) -> tuple[list[list[float]], int]:
        """`_free_set` with the pseudo-inverse as rows of floats."""
        hit = self._row_cache.get(bits)
        if hit is None:
            P, rank = self._free_set(bits)
            hit = self._row_cache[bits] = (P.tolist(), rank)
        return hit

    def _allocate_saturated_lists(self, scalar: _ScalarForm,
                                  tau: list[float]) -> tuple[AllocationResult, list[float], list[float]]:
        """The saturated path of `_allocate` on lists (the same passes, the same ratio test)."""
        lo, hi, N = self._lo_l, self._hi_l, len(self._lo_l)
        ratio_move, matvec, span_residual = scalar.ratio_move, scalar.matvec, scalar.span_residual
        span_tol = _SPAN_RTOL**2
        fl = [0.0] * N
        alphas = [1.0] * len(self._dirs)
        for k, (d, dd) in enumerate(scalar.directions(tau)):
            if dd == 0.0:
                continue
            done, free = 0.0, self._bits
            for _ in range(self._n_free):
                if not free:
                    break
                rows, rank = self._free_rows(free)
                step = matvec(rows, d)
                if rank < self._full:
                    rr = span_residual(step, d)
                    if 1e-3 * span_tol * dd < rr <= 1e3 * span_tol * dd:
                        return self._allocate_in_numpy(tau)
                    if rr > span_tol * dd:
                        break
                fl, du, j, second = ratio_move(fl, step, 1.0 - done)
                if second - du <= _TIE_ATOL or (du != 0.0 and -_TIE_ATOL <= du <= _TIE_ATOL):
                    return self._allocate_in_numpy(tau)
                if du > 0.0:
                    done += du
                if j < 0:
                    done = 1.0
                    break
                fl[j] = hi[j] if step[j] > 0.0 else lo[j]
                free &= ~(1 << j)
            alphas[k] = min(done, 1.0)
        forces, achieved, unallocated, saturated = scalar.finish(fl, tau)
        return AllocationResult.of_lists(forces, achieved, unallocated, saturated, alphas), forces, unallocated

    def _allocate_in_numpy(self, tau: list[float]) -> tuple[AllocationResult, list[float], list[float]]:
        """`allocate`'s own arithmetic, for a wrench whose scalar allocation met a near-tie."""
        result, forces = self._allocate(array_of(tau))
        return result, forces, result.wrench_unallocated.tolist()

    def _allocate(self, tau: Array) -> tuple[AllocationResult, list[float]]:
        """`allocate` of a checked tau, with the forces also as a list."""
        g = self._g
        f = g.P @ tau
        # strictly inside, |f - mid| < half for every thruster: nothing saturates (scalar code: for N ~ 8
        # one loop costs less than the four numpy calls of the array form)
        forces = f.tolist()
        if self._inside(forces):
            achieved = g.B @ f
            return (AllocationResult(f, achieved, tau - achieved, np.zeros(f.shape, bool), self._ones.copy()),
                    forces)

        # Saturated path. Scalar Python on lists: for N ~ 8 this is several times faster than
        # small-array numpy calls; only the matrix-vector products stay in numpy.
        B, lo, hi, N = g.B, self._lo_l, self._hi_l, g.B.shape[1]
        ratio_move = self._ratio_move
        fl = [0.0] * N
        alphas = [1.0] * len(self._dirs)
        for k, dir_map in enumerate(self._dirs):
            d = dir_map @ tau
            dd = float(d @ d)
            if dd == 0.0:
                continue
            done, free = 0.0, self._bits  # fraction of d_k delivered so far, free-thruster bit mask
            for _ in range(self._n_free):  # each pass freezes one thruster or finishes the group
                if not free:
                    break
                P, rank = self._free_set(free)
                step_arr = P @ d  # B @ step = d on the free thrusters; frozen/failed rows are exactly 0
                if rank < self._full:  # the free columns may no longer span d: check
                    r = B @ step_arr - d
                    if r @ r > _SPAN_RTOL**2 * dd:
                        break
                step = step_arr.tolist()
                fl, du, j = ratio_move(fl, step, 1.0 - done)
                if du > 0.0:
                    done += du
                if j < 0:  # whole group delivered
                    done = 1.0
                    break
                fl[j] = hi[j] if step[j] > 0.0 else lo[j]  # land exactly on the bound, then freeze
                free &= ~(1 << j)
            alphas[k] = min(done, 1.0)

        # clamp off rounding overshoot (np.minimum(np.maximum(f, lo), hi) for finite f; exact 0 if failed)
        forces = [lo_i if fi < lo_i else hi_i if fi > hi_i else fi for fi, lo_i, hi_i in zip(fl, lo, hi, strict=True)]
        f = np.array(forces)
        achieved = B @ f
        saturated = np.array([ok and (fi >= hi_i or fi <= lo_i)
                              for fi, lo_i, hi_i, ok in zip(forces, lo, hi, self._healthy_l, strict=True)])
        return AllocationResult(f, achieved, tau - achieved, saturated, np.array(alphas)), forces


class _ScalarForm:
    """`ThrusterAllocator`'s products for one vehicle as compiled straight-line code with the matrices'
    nonzero entries as literals: the fast path (f = P tau, the strict in-bounds test, B f and
    tau - B f in one call), the groups' directions R tau_k, B f, and a product of any (N, n) rows with
    an n-vector for the free-set pseudo-inverses of the greedy passes."""

    __slots__ = ("directions", "finish", "in_bounds", "matvec", "none_saturated", "ratio_move", "span_residual",
                 "whole_groups")

    def __init__(self, g: _Geometry, mid: list[float], half: list[float], lo: list[float],
                 hi: list[float], healthy: list[bool]) -> None:
        n, N = g.B.shape
        t, f, a = [f"t{i}" for i in range(n)], [f"f{i}" for i in range(N)], [f"a{i}" for i in range(n)]
        forces = [f"{f[i]} = {sum_of_products(row)}" for i, row in enumerate(linear_terms(g.P, t))]
        achieved = [f"{a[i]} = {sum_of_products(row)}" for i, row in enumerate(linear_terms(g.B, f))]
        tests = [f"abs({x} - {m!r}) < {h!r}" if isfinite(h) else f"abs({x} - {m!r}) < 1e999"
                 for x, m, h in zip(f, mid, half, strict=True)]
        self.none_saturated, self.whole_groups = [False] * N, [1.0] * len(g.groups)
        # None: not strictly inside; False: tau·tau not finite (the square summed as `allocate`'s check)
        self.in_bounds: Callable[[list[float]], _FastPath | Literal[False] | None] = compile_function(
            "in_bounds", ["tau"], [
                unpack(t, "tau"), f"square = {' + '.join(f'{x} * {x}' for x in t)}",
                "if square - square != 0.0:", "    return False", *forces,
                f"if not ({' and '.join(tests)}):", "    return None", *achieved,
                f"return [{', '.join(f)}], [{', '.join(a)}], [{', '.join(map('{} - {}'.format, t, a))}]"])
        # the groups' directions d_k = R tau_k with d_k·d_k
        directions = [[sum_of_products(row) for row in linear_terms(g.R * m, t)] for m in g.members]
        body = [unpack(t, "tau")]
        pairs = []
        for k, rows in enumerate(directions):
            names = [f"d{k}_{i}" for i in range(n)]
            body += [f"{x} = {row}" for x, row in zip(names, rows, strict=True)]
            pairs.append(f"([{', '.join(names)}], {' + '.join(f'{x} * {x}' for x in names)})")
        body.append(f"return [{', '.join(pairs)}]")
        self.directions: Callable[[list[float]], list[tuple[list[float], float]]] = compile_function(
            "directions", ["tau"], body)
        # |B step - d|² (the span check of a rank-deficient free set)
        d = [f"d{i}" for i in range(n)]
        self.span_residual: Callable[[list[float], list[float]], float] = compile_function(
            "span_residual", ["f", "d"], [unpack(f, "f"), unpack(d, "d"), *achieved,
                                          *(f"r{i} = {a[i]} - {d[i]}" for i in range(n)),
                                          f"return {' + '.join(f'r{i} * r{i}' for i in range(n))}"])
        # clamp (np.minimum(np.maximum(f, lo), hi) for finite f), B f, tau - B f, the saturated thrusters
        clamp = [f"{f[i]} = {lo[i]!r} if {f[i]} < {lo[i]!r} else {hi[i]!r} if {f[i]} > {hi[i]!r} else {f[i]}"
                 for i in range(N)]
        saturated = [f"({f[i]} >= {hi[i]!r} or {f[i]} <= {lo[i]!r})" if healthy[i] else "False" for i in range(N)]
        self.finish: Callable[[list[float], list[float]], tuple[list[float], list[float], list[float], list[bool]]] = \
            compile_function("finish", ["f", "tau"], [
                unpack(f, "f"), unpack(t, "tau"), *clamp, *achieved,
                f"return [{', '.join(f)}], [{', '.join(a)}], [{', '.join(map('{} - {}'.format, t, a))}], "
                f"[{', '.join(saturated)}]"])
        x = [f"x{j}" for j in range(n)]
        p = [[f"p{i}_{j}" for j in range(n)] for i in range(N)]
        targets = ", ".join(f"({', '.join(r)}{',' if n == 1 else ''})" for r in p)
        products = ", ".join(" + ".join(f"{r[j]} * {x[j]}" for j in range(n)) for r in p)
        self.matvec: Callable[[list[list[float]], list[float]], list[float]] = compile_function(
            "matvec", ["rows", "x"],
            [unpack(x, "x"), f"{targets}{',' if N == 1 else ''} = rows", f"return [{products}]"])
        self.ratio_move = _ratio_move_with_runner_up(lo, hi)


def _strictly_inside(mid: list[float], half: list[float]) -> Callable[[list[float]], bool]:
    """``f -> all(|f_i - mid_i| < half_i)`` as compiled straight-line code with the bounds as literals
    (the same comparisons; an unbounded (failed) thruster's half-width is inf, written 1e999)."""
    names = [f"f{i}" for i in range(len(mid))]
    tests = [f"abs({x} - {m!r}) < {h!r}" if isfinite(h) else f"abs({x} - {m!r}) < 1e999"
             for x, m, h in zip(names, mid, half, strict=True)]
    inside: Callable[[list[float]], bool] = compile_function("strictly_inside", ["f"],
                                                             [unpack(names, "f"), f"return {' and '.join(tests)}"])
    return inside


def _ratio_move(lo: list[float], hi: list[float]) -> Callable[[list[float], list[float], float],
                                                               tuple[list[float], float, int]]:
    """The greedy pass's ratio test and move as compiled straight-line code with the bounds as literals:
    ``(f, step, du) -> (f', du', j)`` with du' the largest move ≤ du keeping lo ≤ f + du'·step ≤ hi, j the
    thruster that blocks it (-1: none), f' = f + du'·step when du' > 0 (else f itself). The same
    operations in the same order as the loop over thrusters it replaces."""
    n = len(lo)
    f, s = [f"f{i}" for i in range(n)], [f"s{i}" for i in range(n)]
    body = [unpack(f, "f"), unpack(s, "step"), "j = -1"]
    for i in range(n):
        body += [f"if {s[i]} > 0.0:", f"    r = ({hi[i]!r} - {f[i]}) / {s[i]}", "    if r < du:", "        du = r",
                 f"        j = {i}", f"elif {s[i]} < 0.0:", f"    r = ({lo[i]!r} - {f[i]}) / {s[i]}", "    if r < du:",
                 "        du = r", f"        j = {i}"]
    body += ["if du > 0.0:", f"    return [{', '.join(f'{a} + du * {b}' for a, b in zip(f, s, strict=True))}], du, j",
             "return f, du, j"]
    move: Callable[[list[float], list[float], float], tuple[list[float], float, int]] = compile_function(
        "ratio_move", ["f", "step", "du"], body)
    return move


def _ratio_move_with_runner_up(lo: list[float], hi: list[float]) -> Callable[
        [list[float], list[float], float], tuple[list[float], float, int, float]]:
    """`_ratio_move` that also returns the runner-up: the smallest other nonzero candidate of the ratio
    test (the given du among them; 1e999 when there is none), to detect a near-tie."""
    n = len(lo)
    f, s = [f"f{i}" for i in range(n)], [f"s{i}" for i in range(n)]
    body = [unpack(f, "f"), unpack(s, "step"), "j = -1", "second = 1e999"]
    for i in range(n):
        for k, (test, bound) in enumerate(((f"{s[i]} > 0.0", hi[i]), (f"{s[i]} < 0.0", lo[i]))):
            body += [f"{'elif' if k else 'if'} {test}:", f"    r = ({bound!r} - {f[i]}) / {s[i]}",
                     "    if r < du:", "        if du != 0.0:", "            second = du", "        du = r",
                     f"        j = {i}", "    elif r < second and r != 0.0:", "        second = r"]
    body += ["if du > 0.0:",
             f"    return [{', '.join(f'{a} + du * {b}' for a, b in zip(f, s, strict=True))}], du, j, second",
             "return f, du, j, second"]
    move: Callable[[list[float], list[float], float], tuple[list[float], float, int, float]] = compile_function(
        "ratio_move_with_runner_up", ["f", "step", "du"], body)
    return move


class PseudoInverseAllocator(_HealthMixin):
    """Baseline: weighted pseudo-inverse, then clip each thruster to its bounds (not direction-preserving).

    Same constructor as :class:`ThrusterAllocator`; ``priority_groups`` only shape ``group_scale``.
    """

    __slots__ = ("_g", "_hi", "_lo")

    def __init__(self, B: ArrayLike, force_min_N: ArrayLike, force_max_N: ArrayLike, *,
                 priority_groups: PriorityGroups | None = None, wrench_weights: ArrayLike | None = None,
                 healthy: ArrayLike | None = None) -> None:
        self._setup(_Geometry(B, force_min_N, force_max_N, priority_groups, wrench_weights, healthy))

    def _setup(self, g: _Geometry) -> None:
        self._g = g
        self._lo, self._hi = np.where(g.healthy, g.lo, 0.0), np.where(g.healthy, g.hi, 0.0)

    def with_health(self, healthy: ArrayLike) -> PseudoInverseAllocator:
        new = object.__new__(PseudoInverseAllocator)
        new._setup(self._g.with_health(healthy))
        return new

    def allocate(self, tau: ArrayLike) -> AllocationResult:
        g = self._g
        tau = np.asarray(tau, dtype=float)
        if tau.shape != (g.B.shape[0],) or not np.isfinite(tau).all():
            raise ValueError(f"tau must be a finite vector of shape ({g.B.shape[0]},); got {tau!r}.")
        f = np.minimum(np.maximum(g.P @ tau, self._lo), self._hi)
        achieved = g.B @ f
        saturated = ((f >= self._hi) | (f <= self._lo)) & g.healthy
        return AllocationResult(f, achieved, tau - achieved, saturated, g.group_scale(tau, achieved))


class WrenchBoxAllocator:
    """For vehicles described by per-axis wrench limits instead of thruster geometry.

    Args:
        max_abs: (n,) limits |tau_i| <= max_abs_i, N or N·m (0 makes a DOF unreachable).

    ``allocate`` clips each axis independently; ``forces_N`` is the achieved wrench, ``saturated`` and
    ``group_scale`` are per axis.
    """

    __slots__ = ("_max", "_min")

    def __init__(self, max_abs: ArrayLike) -> None:
        m = np.array(max_abs, dtype=float)
        if m.ndim != 1 or m.size == 0 or not np.isfinite(m).all() or (m < 0).any():
            raise ValueError(f"max_abs must be a non-empty vector of finite values >= 0; got {max_abs!r}.")
        m.setflags(write=False)
        self._max, self._min = m, -m

    @property
    def max_abs(self) -> Array:
        return self._max

    @property
    def unreachable_dofs(self) -> tuple[int, ...]:
        return tuple(int(i) for i in np.flatnonzero(self._max == 0))

    @property
    def rank_deficit(self) -> int:
        return len(self.unreachable_dofs)

    def allocate(self, tau: ArrayLike) -> AllocationResult:
        tau = np.asarray(tau, dtype=float)
        if tau.shape != self._max.shape or not np.isfinite(tau).all():
            raise ValueError(f"tau must be a finite vector of shape {self._max.shape}; got {tau!r}.")
        w = np.minimum(np.maximum(tau, self._min), self._max)
        scale = np.ones(w.shape)
        np.divide(w, tau, out=scale, where=tau != 0)
        return AllocationResult(w, w.copy(), tau - w, np.abs(w) >= self._max, scale)
