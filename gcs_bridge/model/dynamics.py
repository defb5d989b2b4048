"""Fossen's 6-DOF kinetics, M ν̇ + C(ν)ν + D(ν)ν + g(η) = τ (paper eq. 1; Fossen 2021 eq. 7.190).

All terms are pure numpy functions of the state and broadcast over leading batch axes, so several
vehicles (or several parameter sets of one vehicle) are evaluated in one call. Axis order is Fossen's
[u, v, w, p, q, r] / [X, Y, Z, K, M, N]; body frame FRD about the body origin CO.

Reduced models (3-DOF surge–sway–yaw, 4-DOF surge–sway–heave–yaw, …) are the same 6-DOF terms with the
rows and columns of the controlled DOFs selected, the other velocities held at zero (constrained).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs_bridge.model.kinematics import cross, skew
from gcs_bridge.model.straight_line import Term, linear_terms

Array = NDArray[np.float64]

DOF_NAMES = ("u", "v", "w", "p", "q", "r")
WRENCH_NAMES = ("X", "Y", "Z", "K", "M", "N")


def matvec(a: Array, x: Array) -> Array:
    """Batched ``a @ x`` for a (..., n, m) and x (..., m)."""
    if a.ndim == 2 and x.ndim == 1:
        return a @ x
    return (a @ x[..., None])[..., 0]


def inertia_tensor(Ix: float, Iy: float, Iz: float, Ixy: float = 0.0, Ixz: float = 0.0, Iyz: float = 0.0) -> Array:
    """Inertia tensor from moments and products of inertia, Fossen's sign convention (eq. 3.33):
    the products I_xy = ∫xy dm enter the tensor negated."""
    return np.array([[Ix, -Ixy, -Ixz], [-Ixy, Iy, -Iyz], [-Ixz, -Iyz, Iz]], dtype=float)


def inertia_about_origin(I_G: ArrayLike, mass_kg: float, r_G_m: ArrayLike) -> Array:
    """Parallel-axis theorem I_O = I_G − m S²(r_G) (Fossen eq. 3.37)."""
    s = skew(r_G_m)
    return np.asarray(I_G, dtype=float) - mass_kg * (s @ s)


def rigid_body_mass_matrix(mass_kg: float, r_G_m: ArrayLike, I_O: ArrayLike) -> Array:
    """M_RB = [[m I₃, −m S(r_G)], [m S(r_G), I_O]] about CO (Fossen eq. 3.44). Returns (6, 6)."""
    s = skew(r_G_m)
    out = np.zeros((6, 6))
    out[:3, :3] = mass_kg * np.eye(3)
    out[:3, 3:] = -mass_kg * s
    out[3:, :3] = mass_kg * s
    out[3:, 3:] = np.asarray(I_O, dtype=float)
    return out


def coriolis_from_mass(M: ArrayLike, nu: ArrayLike) -> Array:
    """C(ν) from a mass matrix, the velocity-independent parametrisation (Fossen eq. 3.46 / 6.43, `m2c`).

    With M₁₁..M₂₂ the 3×3 blocks of the symmetric part of M:
    C = [[0, −S(M₁₁ν₁ + M₁₂ν₂)], [−S(M₁₁ν₁ + M₁₂ν₂), −S(M₂₁ν₁ + M₂₂ν₂)]], skew-symmetric for every ν,
    hence sᵀC(ν)s = 0 — the property the paper's proof uses. Linear in M, so C_RB + C_A = C(M_RB + M_A).
    M: (..., 6, 6); nu: (..., 6) -> (..., 6, 6).
    """
    M = np.asarray(M, dtype=float)
    nu = np.asarray(nu, dtype=float)
    Ms = 0.5 * (M + np.swapaxes(M, -1, -2))
    a = matvec(Ms[..., :3, :3], nu[..., :3]) + matvec(Ms[..., :3, 3:], nu[..., 3:])
    b = matvec(Ms[..., 3:, :3], nu[..., :3]) + matvec(Ms[..., 3:, 3:], nu[..., 3:])
    sa, sb = skew(a), skew(b)
    out = np.zeros((*np.broadcast_shapes(M.shape[:-2], nu.shape[:-1]), 6, 6))
    out[..., :3, 3:] = -sa
    out[..., 3:, :3] = -sa
    out[..., 3:, 3:] = -sb
    return out


def coriolis_times(M: ArrayLike, nu: ArrayLike, v: ArrayLike) -> Array:
    """C(ν) v without forming C: [ν₂ × a ... ] with a, b as in `coriolis_from_mass`:
    C(ν)v = [−S(a)v₂; −S(a)v₁ − S(b)v₂] = [v₂ × a; v₁ × a + v₂ × b]. Equals ``coriolis_from_mass(M, ν) @ v``."""
    M = np.asarray(M, dtype=float)
    nu = np.asarray(nu, dtype=float)
    v = np.asarray(v, dtype=float)
    Ms = 0.5 * (M + np.swapaxes(M, -1, -2))
    a_b = matvec(Ms, nu)
    a, b = a_b[..., :3], a_b[..., 3:]
    v1, v2 = v[..., :3], v[..., 3:]
    out = np.empty(np.broadcast_shapes(a_b.shape, v.shape))
    out[..., :3] = cross(v2, a)
    out[..., 3:] = cross(v1, a) + cross(v2, b)
    return out


def damping_matrix(nu: ArrayLike, D_L: ArrayLike, Q: ArrayLike, K: ArrayLike) -> Array:
    """D(ν) = D_L + Σ_k |ν_k| Q_k + Σ_k ν_k² K_k (linear + quadratic + cubic drag, Fossen §6.4).

    D_L: (6, 6); Q, K: (6, 6, 6) with Q[k] the coefficient matrix of |ν_k|. Entries use the positive
    convention (D_L[0,0] = −X_u). nu: (..., 6) -> (..., 6, 6).
    """
    nu = np.asarray(nu, dtype=float)
    Q = np.asarray(Q, dtype=float)
    K = np.asarray(K, dtype=float)
    flat = np.abs(nu) @ Q.reshape(6, 36) + (nu * nu) @ K.reshape(6, 36)
    D: Array = np.asarray(D_L, dtype=float) + flat.reshape(*nu.shape[:-1], 6, 6)
    return D


def restoring_forces(R_NB: ArrayLike, weight_N: ArrayLike, buoyancy_N: ArrayLike, r_G_m: ArrayLike,
                     r_B_m: ArrayLike) -> Array:
    """g(η) for any attitude (Fossen eq. 4.5): g = −[f_g + f_b; r_G × f_g + r_B × f_b] with
    f_g = R_NBᵀ[0, 0, W] and f_b = −R_NBᵀ[0, 0, B]. R_NB: (..., 3, 3) -> (..., 6)."""
    R_NB = np.asarray(R_NB, dtype=float)
    down_B = R_NB[..., 2, :]  # NED down axis expressed in body: third row of R_NB
    w = np.asarray(weight_N, dtype=float)[..., None]
    b = np.asarray(buoyancy_N, dtype=float)[..., None]
    lever = w * np.asarray(r_G_m, dtype=float) - b * np.asarray(r_B_m, dtype=float)
    out = np.empty((*np.broadcast_shapes(down_B.shape, lever.shape)[:-1], 6))
    out[..., :3] = (b - w) * down_B
    out[..., 3:] = -cross(lever, down_B)
    return out


@dataclass(frozen=True, eq=False)
class VehicleModel:
    """The kinetic model of one vehicle (or a batch of parameter sets), restricted to its controlled DOFs.

    Arrays may carry a leading batch axis (see `stack`). Quantities with a ``_full`` suffix are 6-DOF;
    the rest live in the reduced space of ``dof_indices`` (n = len(dof_indices)).
    """

    name: str
    dof_indices: tuple[int, ...]
    M_RB_full: Array            # (..., 6, 6) rigid-body inertia about CO
    M_A_full: Array             # (..., 6, 6) added mass
    D_L_full: Array             # (6, 6) linear damping
    D_quadratic_full: Array     # (6, 6, 6) Q[k]: coefficient of |ν_k|
    D_cubic_full: Array         # (6, 6, 6) K[k]: coefficient of ν_k²
    weight_N: Array             # (...,) W
    buoyancy_N: Array           # (...,) B
    r_G_m: Array                # (..., 3)
    r_B_m: Array                # (..., 3)
    M: Array = field(init=False)      # (..., n, n) reduced M_RB + M_A
    M_inv: Array = field(init=False)  # (..., n, n)
    # precomputed in __post_init__ for the hot path
    _sel: NDArray[np.intp] = field(init=False, repr=False)
    _M_full: Array = field(init=False, repr=False)
    _has_nonlinear_damping: bool = field(init=False, repr=False)
    _has_damping: bool = field(init=False, repr=False)
    _coriolis_tensor: Array = field(init=False, repr=False)    # (..., n, n*n)
    _restoring_matrix: Array = field(init=False, repr=False)   # (..., n, 3)
    _velocity_tensor: Array = field(init=False, repr=False)    # (..., n, basis*n)
    _D_L: Array = field(init=False, repr=False)                # (n, n)

    def __post_init__(self) -> None:
        sel = np.asarray(self.dof_indices)
        m_full = self.M_RB_full + self.M_A_full
        m = m_full[..., sel, :][..., sel]
        object.__setattr__(self, "M", m)
        object.__setattr__(self, "M_inv", np.linalg.inv(m))
        object.__setattr__(self, "_sel", sel)
        object.__setattr__(self, "_M_full", m_full)
        object.__setattr__(self, "_has_nonlinear_damping",
                           bool(np.any(self.D_quadratic_full) or np.any(self.D_cubic_full)))
        object.__setattr__(self, "_has_damping", bool(np.any(self.D_L_full)) or self._has_nonlinear_damping)
        # C(ν) is linear in ν, so C(ν)v = Σ_jk T_ijk ν_j v_k exactly with T[i, j, k] = C(e_j)[i, k];
        # g is linear in the body-frame down axis d: g = G d. Precomputed so the hot path is a few matvecs.
        n = len(sel)
        T = np.stack([coriolis_from_mass(m_full, np.eye(6)[j]) for j in range(6)], axis=-2)
        T = T[..., sel, :, :][..., :, sel, :][..., sel]
        object.__setattr__(self, "_coriolis_tensor", T.reshape(*T.shape[:-3], n, n * n))
        w = np.asarray(self.weight_N, dtype=float)[..., None, None]
        b = np.asarray(self.buoyancy_N, dtype=float)[..., None, None]
        lever = w[..., 0] * np.asarray(self.r_G_m, dtype=float) - b[..., 0] * np.asarray(self.r_B_m, dtype=float)
        G = np.concatenate([np.broadcast_to((b - w) * np.eye(3), (*lever.shape[:-1], 3, 3)), -skew(lever)], axis=-2)
        object.__setattr__(self, "_restoring_matrix", G[..., sel, :])
        # (C(ν) + D(ν) − D_L) v = W · (b(ν) ⊗ v) with the basis b(ν) = [ν, |ν|, ν²] (the last two only with
        # nonlinear drag): one outer product and one matvec for all velocity-dependent terms.
        Qr = self.D_quadratic_full[sel][:, sel][:, :, sel]  # (k, i, j)
        Kr = self.D_cubic_full[sel][:, sel][:, :, sel]
        blocks = [T.reshape(*T.shape[:-3], n, n, n)]
        if self._has_nonlinear_damping:
            batch = T.shape[:-3]
            blocks += [np.broadcast_to(np.swapaxes(Qr, 0, 1), (*batch, n, n, n)),
                       np.broadcast_to(np.swapaxes(Kr, 0, 1), (*batch, n, n, n))]
        W = np.concatenate(blocks, axis=-2)  # (..., i, basis, j)
        object.__setattr__(self, "_velocity_tensor", W.reshape(*W.shape[:-2], -1))
        object.__setattr__(self, "_D_L", self.D_L_full[np.ix_(sel, sel)])

    @property
    def n_dof(self) -> int:
        return len(self.dof_indices)

    @property
    def M_full(self) -> Array:
        return self._M_full

    def embed(self, x: ArrayLike) -> Array:
        """Reduced (..., n) vector -> 6-DOF (..., 6) with zeros in the constrained DOFs."""
        x = np.asarray(x, dtype=float)
        if self.n_dof == 6:
            return x
        out = np.zeros((*x.shape[:-1], 6))
        out[..., self._sel] = x
        return out

    def reduce(self, x_full: ArrayLike) -> Array:
        """6-DOF (..., 6) vector -> the controlled DOFs (..., n)."""
        return np.asarray(x_full, dtype=float)[..., self._sel]

    def _reduce_matrix(self, a: Array) -> Array:
        return a if self.n_dof == 6 else a[..., self._sel, :][..., self._sel]

    def coriolis(self, nu: ArrayLike) -> Array:
        """C(ν) (..., n, n) for reduced ν (..., n); skew-symmetric. C_ik = Σ_j T_ijk ν_j."""
        nu = np.asarray(nu, dtype=float)
        n = self.n_dof
        T = self._coriolis_tensor.reshape(*self._coriolis_tensor.shape[:-2], n, n, n)
        C: Array = (np.swapaxes(T, -1, -2) @ nu[..., None, :, None])[..., 0]
        return C

    def damping(self, nu: ArrayLike) -> Array:
        """D(ν) (..., n, n) for reduced ν (..., n)."""
        return self._reduce_matrix(
            damping_matrix(self.embed(nu), self.D_L_full, self.D_quadratic_full, self.D_cubic_full))

    def coriolis_times(self, nu: Array, v: Array) -> Array:
        """C(ν) v (..., n), through the precomputed bilinear tensor (equals ``coriolis(nu) @ v``)."""
        outer = nu[..., :, None] * v[..., None, :]
        return matvec(self._coriolis_tensor, outer.reshape(*outer.shape[:-2], -1))

    def velocity_terms_times(self, nu: Array, v: Array) -> Array:
        """(C(ν) + D(ν)) v (..., n) in one contraction (see `__post_init__`)."""
        basis = np.concatenate([nu, np.abs(nu), nu * nu], axis=-1) if self._has_nonlinear_damping else nu
        outer = basis[..., :, None] * v[..., None, :]
        out = matvec(self._velocity_tensor, outer.reshape(*outer.shape[:-2], -1))
        return out + matvec(self._D_L, v) if self._has_damping else out

    def straight_line_key(self) -> bytes:
        """Everything `straight_line_terms` and M⁻¹ depend on, as bytes: equal keys give equal code (a cache
        key, so that rebuilding a model with the same numbers does not write its code again)."""
        return b"|".join([repr((self.dof_indices, self._has_damping, self._has_nonlinear_damping)).encode(),
                          self._velocity_tensor.tobytes(), self._D_L.tobytes(), self._restoring_matrix.tobytes(),
                          self.M_inv.tobytes()])

    def straight_line_terms(self, nu: Sequence[str], v: Sequence[str],
                            down: Sequence[str] | None) -> tuple[list[str], list[list[Term]]]:
        """For an unbatched model, (C(ν) + D(ν)) v + g written out for `gcs_bridge.model.straight_line`:
        ν, v (n names each) and the body-frame down axis d = R_NB[2, :] (3 names; None leaves g out) are
        named by the caller.
        Returns the source lines that define the |ν_j| and ν_j² it uses (named ``abs_<ν_j>``,
        ``sq_<ν_j>``) and, per DOF i, the terms of the same contraction `velocity_terms_times` and
        `restoring` evaluate."""
        if self.M.ndim != 2:
            raise ValueError("straight-line terms are for one vehicle, not a batch")
        n = self.n_dof
        basis = [*nu, *(f"abs_{x}" for x in nu), *(f"sq_{x}" for x in nu)] if self._has_nonlinear_damping else [*nu]
        W = self._velocity_tensor.reshape(n, len(basis), n)
        terms: list[list[Term]] = [[(float(W[i, b, j]), (basis[b], v[j])) for b in range(len(basis))
                                    for j in range(n)] for i in range(n)]
        if self._has_damping:
            for row, extra in zip(terms, linear_terms(self._D_L, v), strict=True):
                row += extra
        if down is not None:
            for row, extra in zip(terms, linear_terms(self._restoring_matrix, down), strict=True):
                row += extra
        used = {name for row in terms for c, names in row if c != 0.0 for name in names}
        lines = [f"abs_{x} = abs({x})" for x in nu if f"abs_{x}" in used]
        lines += [f"sq_{x} = {x} * {x}" for x in nu if f"sq_{x}" in used]
        return lines, terms

    def damping_times(self, nu: ArrayLike, v: ArrayLike) -> Array:
        """D(ν) v (..., n)."""
        v = np.asarray(v, dtype=float)
        if not self._has_damping:
            return np.zeros_like(v)
        if not self._has_nonlinear_damping:
            return self.reduce(matvec(self.D_L_full, self.embed(v)))
        return matvec(self.damping(nu), v)

    def restoring(self, R_NB: ArrayLike) -> Array:
        """g (..., n) at attitude R_NB (..., 3, 3); equals `restoring_forces` (Fossen eq. 4.5), reduced."""
        return matvec(self._restoring_matrix, np.asarray(R_NB, dtype=float)[..., 2, :])

    def acceleration(self, nu: ArrayLike, R_NB: ArrayLike, tau: ArrayLike) -> Array:
        """ν̇ = M⁻¹(τ − C(ν)ν − D(ν)ν − g) in the reduced space (eq. 1 solved for ν̇)."""
        nu = np.asarray(nu, dtype=float)
        rhs = np.asarray(tau, dtype=float) - self.velocity_terms_times(nu, nu) - self.restoring(R_NB)
        return matvec(self.M_inv, rhs)

    def with_rigid_body_scaled(self, scale: float, *, scale_weight: bool = False) -> VehicleModel:
        """The same vehicle with mass and inertia (M_RB) multiplied by ``scale``; added mass, damping and
        (unless ``scale_weight``) the weight W are unchanged. The paper's Case 2 is scale = 0.5."""
        weight = self.weight_N * scale if scale_weight else self.weight_N
        return replace(self, name=f"{self.name}*{scale:g}", M_RB_full=self.M_RB_full * scale, weight_N=weight)

    @staticmethod
    def stack(models: list[VehicleModel]) -> VehicleModel:
        """One batched model from several with the same DOFs and damping (a leading batch axis)."""
        first = models[0]
        if any(m.dof_indices != first.dof_indices for m in models):
            raise ValueError("stacked models must control the same DOFs")
        for attr in ("D_L_full", "D_quadratic_full", "D_cubic_full"):
            if any(not np.array_equal(getattr(m, attr), getattr(first, attr)) for m in models):
                raise ValueError(f"stacked models must share {attr}")
        return VehicleModel(
            name="+".join(m.name for m in models),
            dof_indices=first.dof_indices,
            M_RB_full=np.stack([m.M_RB_full for m in models]),
            M_A_full=np.stack([m.M_A_full for m in models]),
            D_L_full=first.D_L_full,
            D_quadratic_full=first.D_quadratic_full,
            D_cubic_full=first.D_cubic_full,
            weight_N=np.array([m.weight_N for m in models], dtype=float),
            buoyancy_N=np.array([m.buoyancy_N for m in models], dtype=float),
            r_G_m=np.stack([m.r_G_m for m in models]),
            r_B_m=np.stack([m.r_B_m for m in models]),
        )
