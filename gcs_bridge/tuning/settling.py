"""How fast and how well damped the sampled loop's error settles: the linearised error dynamics of law
(11) with the bridge's sampling, its command delay and the thruster lag, per truth plant.

Linearised about rest (ν = 0, level, damping D(0) = D_L, no saturation) with a held setpoint, the
feed-forward drops out of the error dynamics and per control period h (e = ν̃ = −ν, all n DOFs at once):

    τ_k     = K_p e_k + K_z z_k,    K_p = M Λ + K_D,  K_z = (K_D + D_L) Λ + k_I   (law 11, nominal M, D_L)
    z_{k+1} = z_k + h e_k                                               (the controller's integrator)
    p_{k+1} = τ_k                                                       (the command waits one sample)
    [ν; f]_{k+1} = A_d [ν; f]_k + B_d p_k                               (truth plant and lag, exact ZOH)

With ``delay_samples`` d > 1 the commands in flight form a shift register p_1 … p_d (p_1 acts in this
period, τ_k enters as p_d).

with the truth plant M_t ν̇ = −D_t ν + f and the actuator lag t_c ḟ = u − f (`PlantCase` scales M_RB, M_A
and D as the simulator does). With ``delay_samples`` 0 the command acts at once (p is dropped); with no
thruster lag f is dropped. The eigenvalues λ of the closed-loop matrix give, per gain set and plant:

    ρ = max |λ|                     spectral radius (≥ 1: the loop is unstable)
    σ = −ln ρ / h                   decay rate of the slowest mode, 1/s
    t_s = ln 50 / σ                 time for that mode to fall to 2 %
    ζ = min over λ of −Re(ln λ)/|ln λ|   the worst damping ratio (a real λ < 0 is a sample-to-sample oscillation)

The tuning objective's settling term (objective.py) penalises t_s above a target and ζ below a target.
Pure: numpy and scipy.linalg only.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.control import Gains
from gcs_bridge.control.law import make_law
from gcs_bridge.model import VehicleModel
from gcs_bridge.tuning.sampled_loop import LoopTiming, PlantCase

Array = NDArray[np.float64]

#: fraction the slowest mode must fall to for the settling time
SETTLED_FRACTION = 0.02
#: eigenvalues smaller than this (pure delays) carry no damping ratio
_NEGLIGIBLE = 1e-9


@dataclass(frozen=True, eq=False)
class Settling:
    """Per gain set and plant case (G, C): spectral radius, slowest decay rate (1/s), 2 % settling time (s;
    inf when unstable), worst damping ratio."""

    spectral_radius: Array
    decay_rate_per_s: Array
    settling_time_s: Array
    damping_ratio: Array

    @property
    def stable(self) -> NDArray[np.bool_]:
        out: NDArray[np.bool_] = self.spectral_radius < 1.0
        return out


def _plant_step(model: VehicleModel, case: PlantCase, timing: LoopTiming) -> tuple[Array, Array]:
    """(A_d, B_d) of the truth plant and actuator lag over one control period, exact for a held command."""
    # scipy.linalg loads here, not with the CLI's parser (`gcs-bridge run` and `paper` build it too)
    from scipy.linalg import expm

    sel = np.asarray(model.dof_indices)
    n = len(sel)
    M = (case.rigid_body_scale * model.M_RB_full + case.added_mass_scale * model.M_A_full)[np.ix_(sel, sel)]
    D = case.damping_scale * model.D_L_full[np.ix_(sel, sel)]
    M_inv = np.linalg.inv(M)
    tc = timing.thruster_time_constant_s
    if tc > 0:
        A = np.block([[-M_inv @ D, M_inv], [np.zeros((n, n)), -np.eye(n) / tc]])
        B = np.vstack([np.zeros((n, n)), np.eye(n) / tc])
    else:
        A, B = -M_inv @ D, M_inv
    m = A.shape[0]
    block = np.zeros((m + n, m + n))
    block[:m, :m], block[:m, m:] = A, B
    phi = expm(block * timing.dt_s)
    return phi[:m, :m], phi[:m, m:]


def closed_loop_matrices(law: str, model: VehicleModel, k_D: Array, k_I: Array, Lambda: Array,
                         case: PlantCase, timing: LoopTiming) -> Array:
    """(G, N, N) one-period transition matrices of the linearised sampled error dynamics (module docstring),
    state [ν, f (with lag), p_1 … p_d (with delay), z], for gain sets (G, n) of ``law`` on the truth plant ``case``."""
    n = model.n_dof
    h = timing.dt_s
    K_D = make_law(law, model, Gains(np.asarray(k_D, float), np.asarray(k_I, float),
                                     np.asarray(Lambda, float))).K_D              # (G, n, n)
    g = K_D.shape[0]
    lam = np.asarray(Lambda, float)[:, None, :]                                   # scales columns
    D_L = model.damping(np.zeros(n))
    K_p = model.M[None] * lam + K_D
    K_z = (K_D + D_L[None]) * lam + np.eye(n)[None] * np.asarray(k_I, float)[:, None, :]
    A_d, B_d = _plant_step(model, case, timing)
    m = A_d.shape[0]                      # ν, and f with a lag
    d = timing.delay_samples              # commands in flight, oldest first: p_1 acts this period
    size = m + d * n + n
    T = np.zeros((g, size, size))
    zi = slice(size - n, size)
    # the law's τ_k = −K_p ν_k + K_z z_k as rows acting on the state
    tau_rows = np.zeros((g, n, size))
    tau_rows[:, :, :n] = -K_p
    tau_rows[:, :, zi] = K_z
    T[:, :m, :m] = A_d
    if d > 0:
        T[:, :m, m:m + n] = B_d
        for i in range(d - 1):            # p_i <- p_{i+1}
            T[:, m + i * n:m + (i + 1) * n, m + (i + 1) * n:m + (i + 2) * n] = np.eye(n)
        T[:, m + (d - 1) * n:m + d * n, :] = tau_rows
    else:
        T[:, :m, :] += B_d[None] @ tau_rows
    T[:, zi, :n] = -h * np.eye(n)
    T[:, zi, zi] = np.eye(n)
    return T


def settling(law: str, model: VehicleModel, k_D: Array, k_I: Array, Lambda: Array,
             cases: Sequence[PlantCase], timing: LoopTiming) -> Settling:
    """`Settling` of gain sets (G, n) on each of ``cases`` (module docstring)."""
    h = timing.dt_s
    per_case = [np.linalg.eigvals(closed_loop_matrices(law, model, k_D, k_I, Lambda, c, timing)) for c in cases]
    eig = np.stack(per_case, axis=1)                                             # (G, C, N)
    radius = np.abs(eig).max(axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        rate = -np.log(radius) / h
        settle = np.where(rate > 0, np.log(1.0 / SETTLED_FRACTION) / rate, np.inf)
        s = np.log(np.where(np.abs(eig) > _NEGLIGIBLE, eig, 1.0).astype(complex))
        zeta = np.where(np.abs(eig) > _NEGLIGIBLE, -s.real / np.maximum(np.abs(s), 1e-300), 1.0)
    zeta = np.where(np.abs(s) == 0, 1.0, zeta)
    return Settling(spectral_radius=radius, decay_rate_per_s=rate, settling_time_s=settle,
                    damping_ratio=zeta.min(axis=-1))


__all__ = ["SETTLED_FRACTION", "Settling", "closed_loop_matrices", "settling"]
