"""The velocity tracking law (paper Theorem 1, eqs. 11–15) and the paper's classical baseline.

Written in ν coordinates, law (11) with τ = Φᵀϖ (eq. 10) is

    τ = M ν̇_r + C(ν) ν_r + D(ν) ν_r + g(η) + K_D s + k_I z,
    ν_r = ν_d + Λz,   s = ν̃ + Λz = Φ⁻¹ s_ζ,   ν̇_r = ν̇_d + Λż,   ż = ν̃ = ν_d − ν,

with K_D = Φᵀ k_D Φ for the transformed law (the paper's contribution, §3.2; k_D = δI gives K_D = δM)
and K_D = k_D for the classical baseline, whose gains are chosen without the model. The two differ only
in K_D, so they share one implementation. `TransformedVelocityLaw.wrench_zeta` evaluates (11) literally
in ζ coordinates; the tests check the two forms agree.

Eq. (15) as printed reads Φ(ν̃̇ + Λν̃̇); differentiating (13)–(14) gives ζ̇_r = Φ(ν̇_d + Λν̃) and
ṡ_ζ = Φ(ν̃̇ + Λν̃), which is what is implemented.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs_bridge.control.decomposition import (
    inertia_factor,
    transformed_matrix,
    transformed_vector,
    transformed_velocity,
)
from gcs_bridge.model.dynamics import VehicleModel, matvec
from gcs_bridge.model.straight_line import array_of, compile_function, linear_terms, sum_of_products, unpack

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Gains:
    """Diagonal gains of law (11), one value per controlled DOF (Remark 3): k_D, k_I, Λ, all > 0."""

    k_D: Array
    k_I: Array
    Lambda: Array

    def __post_init__(self) -> None:
        for name in ("k_D", "k_I", "Lambda"):
            value = np.asarray(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(value)) or np.any(value <= 0):
                raise ValueError(f"gain {name} must be finite and positive, got {value}")
            object.__setattr__(self, name, value)

    @staticmethod
    def from_lists(k_D: ArrayLike, k_I: ArrayLike, Lambda: ArrayLike) -> Gains:
        return Gains(np.asarray(k_D, float), np.asarray(k_I, float), np.asarray(Lambda, float))


@dataclass(frozen=True, eq=False)
class LawOutput:
    """Everything law (11) computed at one instant; reduced-DOF vectors (..., n)."""

    tau: Array          # generalised force τ (N, N·m), body frame
    nu: Array           # measured ν the law was evaluated at
    nu_error: Array     # ν̃ = ν_d − ν
    s: Array            # s = ν̃ + Λz (ν coordinates); s_ζ = Φ s
    nu_r: Array         # ν_r = ν_d + Λz
    nu_r_dot: Array     # ν̇_r = ν̇_d + Λż

    @classmethod
    def of(cls, tau: Array, nu: Array, nu_error: Array, s: Array, nu_r: Array, nu_r_dot: Array) -> LawOutput:
        """The same object as the constructor builds, for the hot path (a frozen dataclass's __init__
        sets each field through object.__setattr__, which costs more than the law's arithmetic)."""
        out = object.__new__(cls)
        out.__dict__.update(tau=tau, nu=nu, nu_error=nu_error, s=s, nu_r=nu_r, nu_r_dot=nu_r_dot)
        return out


@dataclass(frozen=True, eq=False)
class VelocityLaw:
    """Law (11) in ν coordinates with a gain matrix K_D; see the module docstring.

    ``model`` holds the controller's (nominal) parameters, never the plant's truth.
    """

    model: VehicleModel
    gains: Gains
    K_D: Array = field(init=False)
    name: str = field(init=False, default="velocity law")
    _linear: Array = field(init=False, repr=False)  # [M, K_D, k_I] acting on [ν̇_r; s; z]
    # one vehicle: `wrench` and `integral_push` as straight-line scalar code, compiled on first use
    _one_vehicle: bool = field(init=False, repr=False, default=False)
    _scalar: dict[str, Callable[..., list[float]]] = field(init=False, repr=False, default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "K_D", self.gain_matrix())
        # the linear part M ν̇_r + K_D s + k_I z as one matrix acting on [ν̇_r; s; z] (hot path)
        K_D = self.K_D
        M = np.broadcast_to(self.model.M, K_D.shape)
        object.__setattr__(self, "_linear", np.concatenate([M, K_D, _diag(self.gains.k_I)], axis=-1))
        object.__setattr__(self, "_one_vehicle",
                           K_D.ndim == 2 and self.model.M.ndim == 2 and self.gains.Lambda.ndim == 1)

    @property
    def scalar_wrench(self) -> Callable[..., list[float]] | None:
        """`wrench` for one vehicle on lists, ``f(ν, ν_d, ν̇_d, z, ż or None, d)`` with d = R_NB[2, :],
        returning [τ, ν̃, s, ν_r, ν̇_r] flattened (None for a batch)."""
        return self._scalar_code("wrench", self._straight_line_wrench)

    @property
    def scalar_integral_push(self) -> Callable[[list[float], list[float]], list[float]] | None:
        """`integral_push` for one vehicle on lists, ``f(ν, v)`` (None for a batch)."""
        return self._scalar_code("push", self._straight_line_push)

    @property
    def scalar_period(self) -> Callable[..., list[float]] | None:
        """One controller period of one vehicle on lists (see `_straight_line_period`); None for a batch."""
        return self._scalar_code("period", self._straight_line_period)

    def _scalar_code(self, what: str, build: Callable[[], Callable[..., list[float]]]
                     ) -> Callable[..., list[float]] | None:
        """The compiled straight-line ``what`` of this law, built on first use (None for a batch)."""
        if not self._one_vehicle:
            return None
        f = self._scalar.get(what)
        if f is None:
            f = self._scalar[what] = _cached(self._scalar_key(what), build)
        return f

    def _scalar_key(self, what: str) -> bytes:
        return b"|".join([what.encode(), self.model.straight_line_key(), self._linear.tobytes(), self.K_D.tobytes(),
                          self.gains.Lambda.tobytes(), self.gains.k_I.tobytes()])

    def _straight_line_wrench(self) -> Callable[..., list[float]]:
        """`wrench` for one vehicle as compiled scalar code: ``f(ν, ν_d, ν̇_d, z, ż or None, d)`` on lists
        (d = R_NB[2, :]) returns [τ, ν̃, s, ν_r, ν̇_r] flattened. The elementwise steps are the numpy ones in
        the same order; τ sums the same nonzero products as the matrix form."""
        n = self.model.n_dof
        u, d, dd, z, zd, r, e, s, rd = ([f"{p}{i}" for i in range(n)] for p in ("u", "d", "dd", "z", "zd", "r", "e",
                                                                                  "s", "rd"))
        down = ["g0", "g1", "g2"]
        lam = self.gains.Lambda.tolist()
        body = [unpack(u, "nu"), unpack(d, "nu_d"), unpack(dd, "nu_d_dot"), unpack(z, "z"), unpack(down, "down")]
        body += [f"{e[i]} = {d[i]} - {u[i]}" for i in range(n)]
        body += [f"lz{i} = {lam[i]!r} * {z[i]}" for i in range(n)]
        body += [f"{r[i]} = {d[i]} + lz{i}" for i in range(n)]
        body += [f"{s[i]} = {e[i]} + lz{i}" for i in range(n)]
        body += ["if z_dot is None:", f"    {unpack(zd, ', '.join(e) + (',' if n == 1 else ''))}", "else:",
                 f"    {unpack(zd, 'z_dot')}"]
        body += [f"{rd[i]} = {dd[i]} + {lam[i]!r} * {zd[i]}" for i in range(n)]
        lines, velocity = self.model.straight_line_terms(u, r, down)
        body += lines
        linear = linear_terms(self._linear, [*rd, *s, *z])
        body += [f"t{i} = {sum_of_products(linear[i] + velocity[i])}" for i in range(n)]
        body.append(f"return [{', '.join([*(f't{i}' for i in range(n)), *e, *s, *r, *rd])}]")
        return compile_function("law_wrench", ["nu", "nu_d", "nu_d_dot", "z", "z_dot", "down"], body)

    def _straight_line_period(self) -> Callable[..., list[float]]:
        """`VelocityController`'s period for one vehicle as compiled scalar code:
        ``f(ν, ν_d, ν̇_d or None, filtered or None, last_rate, α, dt, z, integrating, d, h)`` on lists
        (d = R_NB[2, :], α the setpoint filter's gain for dt, h = max(dt, 0)) returns
        [τ, ν̃, s, ν_r, ν̇_r, ν̇_d, setpoint filter, z after the period] flattened. The setpoint filter,
        ż = ν̃·integrating and z + h·ν̃·integrating are the controller's elementwise steps in the same
        order; τ is `_straight_line_wrench`'s."""
        n = self.model.n_dof
        u, d, dd, z, zd, r, e, s, rd, f, o, i = ([f"{p}{k}" for k in range(n)] for p in (
            "u", "d", "dd", "z", "zd", "r", "e", "s", "rd", "f", "o", "i"))
        down = ["g0", "g1", "g2"]
        lam = self.gains.Lambda.tolist()
        one = "," if n == 1 else ""
        body = [unpack(u, "nu"), unpack(d, "nu_d"), unpack(z, "z"), unpack(i, "integrating"), unpack(down, "down")]
        zeros = ", ".join(["0.0"] * n) + one
        body += ["if nu_d_dot is not None:", f"    {unpack(dd, 'nu_d_dot')}", f"    {unpack(f, 'nu_d')}",
                 "elif filtered is None:", f"    {unpack(dd, zeros)}", f"    {unpack(f, 'nu_d')}",
                 "elif dt > 0:", f"    {unpack(o, 'filtered')}"]
        body += [f"    {f[k]} = {o[k]} + alpha * ({d[k]} - {o[k]})" for k in range(n)]
        body += [f"    {dd[k]} = ({f[k]} - {o[k]}) / dt" for k in range(n)]
        body += ["else:", f"    {unpack(f, 'filtered')}", f"    {unpack(dd, 'last_rate')}"]
        body += [f"{e[k]} = {d[k]} - {u[k]}" for k in range(n)]
        body += [f"lz{k} = {lam[k]!r} * {z[k]}" for k in range(n)]
        body += [f"{r[k]} = {d[k]} + lz{k}" for k in range(n)]
        body += [f"{s[k]} = {e[k]} + lz{k}" for k in range(n)]
        body += [f"{zd[k]} = {e[k]} * {i[k]}" for k in range(n)]
        body += [f"{rd[k]} = {dd[k]} + {lam[k]!r} * {zd[k]}" for k in range(n)]
        lines, velocity = self.model.straight_line_terms(u, r, down)
        body += lines
        linear = linear_terms(self._linear, [*rd, *s, *z])
        body += [f"t{k} = {sum_of_products(linear[k] + velocity[k])}" for k in range(n)]
        body += [f"nz{k} = {z[k]} + h * {e[k]} * {i[k]}" for k in range(n)]
        returned = [*(f"t{k}" for k in range(n)), *e, *s, *r, *rd, *dd, *f, *(f"nz{k}" for k in range(n))]
        body.append(f"return [{', '.join(returned)}]")
        return compile_function("law_period", ["nu", "nu_d", "nu_d_dot", "filtered", "last_rate", "alpha", "dt", "z",
                                               "integrating", "down", "h"], body)

    def _straight_line_push(self) -> Callable[[list[float], list[float]], list[float]]:
        """`integral_push` for one vehicle as compiled scalar code on lists: ``f(ν, v)``."""
        n = self.model.n_dof
        u, v, lv = ([f"{p}{i}" for i in range(n)] for p in ("u", "v", "lv"))
        lam, k_I = self.gains.Lambda.tolist(), self.gains.k_I.tolist()
        body = [unpack(u, "nu"), unpack(v, "v")]
        body += [f"{lv[i]} = {lam[i]!r} * {v[i]}" for i in range(n)]
        lines, velocity = self.model.straight_line_terms(u, lv, None)
        body += lines
        gain = linear_terms(self.K_D, lv)
        body += [f"p{i} = {sum_of_products([*velocity[i], *gain[i], (k_I[i], (v[i],))])}" for i in range(n)]
        body.append(f"return [{', '.join(f'p{i}' for i in range(n))}]")
        return compile_function("law_integral_push", ["nu", "v"], body)

    def gain_matrix(self) -> Array:
        raise NotImplementedError

    def wrench(self, nu: Array, R_NB: Array, nu_d: Array, nu_d_dot: Array, z: Array,
               z_dot: Array | None = None) -> LawOutput:
        """τ for measured ν (..., n), attitude R_NB (..., 3, 3), setpoint ν_d and its rate ν̇_d (..., n),
        integral state z (..., n). ``z_dot`` is the integrator's actual rate (defaults to ν̃; anti-windup
        passes the frozen rate so that ν̇_r is the true derivative of ν_r)."""
        straight = self.scalar_wrench
        if straight is not None and nu.ndim == 1 and nu_d.ndim == 1 and z.ndim == 1 and R_NB.ndim == 2 \
                and np.ndim(nu_d_dot) == 1 and (z_dot is None or z_dot.ndim == 1):
            n = nu.shape[0]
            out = array_of(straight(nu.tolist(), nu_d.tolist(), nu_d_dot.tolist(), z.tolist(),
                                    None if z_dot is None else z_dot.tolist(), R_NB[2].tolist()))
            return LawOutput.of(out[:n], nu, out[n:2 * n], out[2 * n:3 * n], out[3 * n:4 * n], out[4 * n:])
        m = self.model
        nu_error, s, nu_r, nu_r_dot = reference_terms(self.gains.Lambda, nu, nu_d, nu_d_dot, z, z_dot)
        # τ = M ν̇_r + K_D s + k_I z  +  (C(ν) + D(ν)) ν_r  +  g(η)
        if nu_r_dot.shape == s.shape == z.shape:
            linear_in = np.concatenate((nu_r_dot, s, z), axis=-1)
        else:
            linear_in = np.concatenate(np.broadcast_arrays(nu_r_dot, s, z), axis=-1)
        tau = matvec(self._linear, linear_in) + m.velocity_terms_times(nu, nu_r) + m.restoring(R_NB)
        return LawOutput(tau=tau, nu=nu, nu_error=nu_error, s=s, nu_r=nu_r, nu_r_dot=nu_r_dot)

    def integral_push(self, nu: Array, v: Array) -> Array:
        """(∂τ/∂z) v = (C(ν) + D(ν) + K_D)Λv + k_I v without forming the matrix (anti-windup's test)."""
        lam_v = self.gains.Lambda * v
        return self.model.velocity_terms_times(nu, lam_v) + matvec(self.K_D, lam_v) + self.gains.k_I * v

    def integral_gain(self, nu: Array) -> Array:
        """∂τ/∂z = (C(ν) + D(ν) + K_D)Λ + k_I, (..., n, n): how the integral state moves τ (anti-windup)."""
        m = self.model
        return (m.coriolis(nu) + m.damping(nu) + self.K_D) * self.gains.Lambda[..., None, :] + _diag(self.gains.k_I)


def reference_terms(lam: Array, nu: Array, nu_d: Array, nu_d_dot: Array, z: Array,
                    z_dot: Array | None) -> tuple[Array, Array, Array, Array]:
    """ν̃ = ν_d − ν, s = ν̃ + Λz, ν_r = ν_d + Λz and ν̇_r = ν̇_d + Λż (ż = ν̃ unless given): eq. (11)'s
    reference velocity and sliding variable."""
    nu_error = nu_d - nu
    z_dot = nu_error if z_dot is None else z_dot
    return nu_error, nu_error + lam * z, nu_d + lam * z, nu_d_dot + lam * z_dot


_SCALAR_CODE: dict[bytes, Callable[..., list[float]]] = {}


def _cached(key: bytes, build: Callable[[], Callable[..., list[float]]]) -> Callable[..., list[float]]:
    """The compiled code for ``key``, written once (laws are rebuilt with the same numbers often: every
    controller swap and PARAM change, every test example)."""
    f = _SCALAR_CODE.get(key)
    if f is None:
        if len(_SCALAR_CODE) > 256:
            _SCALAR_CODE.clear()
        f = _SCALAR_CODE[key] = build()
    return f


def _diag(v: Array) -> Array:
    return v[..., :, None] * np.eye(v.shape[-1])


@dataclass(frozen=True, eq=False)
class TransformedVelocityLaw(VelocityLaw):
    """The paper's law: K_D = Φᵀ k_D Φ with M = ΦᵀΦ (eqs. 3, 11; §3.2)."""

    Phi: Array = field(init=False)
    Phi_inv: Array = field(init=False)

    def __post_init__(self) -> None:
        phi = inertia_factor(self.model.M)
        object.__setattr__(self, "Phi", phi)
        object.__setattr__(self, "Phi_inv", np.linalg.inv(phi))
        object.__setattr__(self, "name", "transformed")
        super().__post_init__()

    def gain_matrix(self) -> Array:
        return np.swapaxes(self.Phi, -1, -2) @ _diag(self.gains.k_D) @ self.Phi

    def wrench_zeta(self, nu: Array, R_NB: Array, nu_d: Array, nu_d_dot: Array, z: Array,
                    z_dot: Array | None = None) -> Array:
        """τ = Φᵀϖ with ϖ from eq. (11) evaluated term by term in ζ coordinates (reference form)."""
        m, phi, phi_inv = self.model, self.Phi, self.Phi_inv
        lam = self.gains.Lambda
        nu_error = nu_d - nu
        z_dot = nu_error if z_dot is None else z_dot
        zeta = transformed_velocity(phi, nu)                          # (4)
        zeta_r = transformed_velocity(phi, nu_d + lam * z)            # (13)
        s_zeta = zeta_r - zeta                                        # (14)
        zeta_r_dot = transformed_velocity(phi, nu_d_dot + lam * z_dot)  # (15), corrected
        C_zeta = transformed_matrix(phi_inv, m.coriolis(nu))          # (7)
        D_zeta = transformed_matrix(phi_inv, m.damping(nu))           # (8)
        g_zeta = transformed_vector(phi_inv, m.restoring(R_NB))       # (9)
        varpi = (
            zeta_r_dot
            + matvec(C_zeta, zeta_r)
            + matvec(D_zeta, zeta_r)
            + g_zeta
            + self.gains.k_D * s_zeta
            + transformed_vector(phi_inv, self.gains.k_I * z)
        )                                                             # (11)
        return matvec(np.swapaxes(phi, -1, -2), varpi)                # τ = Φᵀϖ, (10)


@dataclass(frozen=True, eq=False)
class ClassicalVelocityLaw(VelocityLaw):
    """The paper's baseline: the same structure with K_D = k_D chosen without the model."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "name", "classical")
        super().__post_init__()

    def gain_matrix(self) -> Array:
        return _diag(self.gains.k_D)


LAWS: dict[str, type[VelocityLaw]] = {"transformed": TransformedVelocityLaw, "classical": ClassicalVelocityLaw}


def make_law(kind: str, model: VehicleModel, gains: Gains) -> VelocityLaw:
    """The law named ``kind`` ("transformed" or "classical")."""
    try:
        return LAWS[kind](model=model, gains=gains)
    except KeyError:
        raise ValueError(f"unknown controller {kind!r}; choose one of {sorted(LAWS)}") from None


@dataclass(frozen=True, eq=False)
class StackedVelocityLaw(VelocityLaw):
    """Several laws over one nominal model evaluated as one batch (leading axis = member), so that
    transformed and classical runs share one vectorised simulation. Built with `StackedVelocityLaw.of`."""

    members: tuple[VelocityLaw, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "name", "+".join(m.name for m in self.members))
        super().__post_init__()

    def gain_matrix(self) -> Array:
        return np.stack([m.K_D for m in self.members])

    @staticmethod
    def of(laws: list[VelocityLaw]) -> StackedVelocityLaw:
        model = laws[0].model
        if any(law.model is not model for law in laws):
            raise ValueError("stacked laws must share one nominal model object")
        gains = Gains(np.stack([law.gains.k_D for law in laws]), np.stack([law.gains.k_I for law in laws]),
                      np.stack([law.gains.Lambda for law in laws]))
        return StackedVelocityLaw(model=model, gains=gains, members=tuple(laws))
