"""The parameters identification estimates, named by their vehicle-file keys, and the regressor columns
of each, built from the model's own functions (`gcs_bridge.model.dynamics`). Pure.

Eq. 1, M ν̇ + C(ν)ν + D(ν)ν + g(η) = τ, is linear in every entry of M_A, D and in the restoring terms
(C is linear in M: C(M_RB + M_A) = C(M_RB) + C(M_A)), so τ = known + Σ_j β_j Y_j with

* ``added_mass.aij``: Y = E ν̇ + C(E, ν)ν for the symmetric unit matrix E (so a₁₁ also brings its Munk
  moments into the other rows);
* ``damping.linear.dij``: Y = e_i ν_j; ``damping.quadratic.dij_k``: e_i |ν_k| ν_j; ``damping.cubic``: e_i ν_k² ν_j;
* ``restoring.net_weight_N`` (W − B) and ``restoring.lever_{x,y,z}_Nm`` (the moment arm W r_G − B r_B):
  g = (W − B) g_net(R) + Σ lever_k g_k(R), read off `restoring_forces` at unit values.

Motion identifies M = M_RB + M_A only as a whole: M_RB (mass, inertia, r_G: weighed and measured in air)
is taken from the base file and the added mass is what is estimated. Likewise W and B only as W − B and
the moment arm; W comes from the base file, B and r_B follow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.model import DOF_NAMES, VehicleParams
from gcs_bridge.model.dynamics import coriolis_times, damping_matrix, matvec, restoring_forces

Array = NDArray[np.float64]

GROUPS = ("added mass", "linear damping", "quadratic damping", "cubic damping", "restoring")
LEVER_AXES = ("x", "y", "z")


@dataclass(frozen=True)
class Term:
    """One parameter: its vehicle-file key, group, the DOF equation it belongs to, its base value."""

    key: str
    group: str
    dof: str
    base: float
    unit: str


def _declared(matrix: Array, i: int, j: int) -> bool:
    return bool(matrix[i, j] != 0.0)


def model_terms(params: VehicleParams) -> list[Term]:
    """Diagonal added mass and linear + quadratic damping of every controlled DOF, the off-diagonal
    entries and cubic terms the base file declares (non-zero), and the restoring terms."""
    sel = params.dof_indices
    terms: list[Term] = []
    lin_unit = {True: "N s/m", False: "N m s/rad"}
    quad_unit = {True: "N s²/m²", False: "N m s²/rad²"}
    for i in sel:
        for j in sel:
            if j >= i and (i == j or _declared(params.M_A, i, j)):
                unit = "kg" if i < 3 and j < 3 else ("kg m²" if i >= 3 and j >= 3 else "kg m")
                terms.append(Term(f"added_mass.a{i + 1}{j + 1}", "added mass", DOF_NAMES[i],
                                  float(params.M_A[i, j]), unit))
    for i in sel:
        for j in sel:
            if i == j or _declared(params.D_L, i, j):
                terms.append(Term(f"damping.linear.d{i + 1}{j + 1}", "linear damping", DOF_NAMES[i],
                                  float(params.D_L[i, j]), lin_unit[i < 3]))
    for name, tensor in (("quadratic", params.D_quadratic), ("cubic", params.D_cubic)):
        for k in sel:
            for i in sel:
                for j in sel:
                    diagonal = name == "quadratic" and i == j == k
                    if diagonal or tensor[k, i, j] != 0.0:
                        terms.append(Term(f"damping.{name}.d{i + 1}{j + 1}_{DOF_NAMES[k]}", f"{name} damping",
                                          DOF_NAMES[i], float(tensor[k, i, j]),
                                          quad_unit[i < 3] if name == "quadratic" else "N s³/m³"))
    W, B = params.weight_N, params.buoyancy_N
    lever = W * params.r_G_m - B * params.r_B_m
    terms.append(Term("restoring.net_weight_N", "restoring", "w", W - B, "N"))
    # the arm along x tilts into a pitch moment, along y into a roll moment, along z into both with the tilt
    for k, axis in enumerate(LEVER_AXES):
        terms.append(Term(f"restoring.lever_{axis}_Nm", "restoring", ("q", "p", "p")[k], float(lever[k]), "N m"))
    return terms


def _unit_symmetric(i: int, j: int) -> Array:
    E = np.zeros((6, 6))
    E[i, j] = E[j, i] = 1.0
    return E


def term_column(term: Term, nu_full: Array, nu_dot_full: Array | None, R_NB: Array) -> Array:
    """Y_j (T, 6): the wrench one unit of ``term`` makes along the trajectory (ν (T, 6), ν̇ (T, 6) or None
    for the velocity part only, R_NB (T, 3, 3))."""
    T = nu_full.shape[0]
    key = term.key
    if term.group == "added mass":
        i, j = int(key[-2]) - 1, int(key[-1]) - 1
        E = _unit_symmetric(i, j)
        out = coriolis_times(E, nu_full, nu_full)
        if nu_dot_full is not None:
            out = out + matvec(np.broadcast_to(E, (T, 6, 6)), nu_dot_full)
        return np.asarray(out)
    if term.group.endswith("damping"):
        name = key.split(".")[-1]
        i, j = int(name[1]) - 1, int(name[2]) - 1
        zero, zero3 = np.zeros((6, 6)), np.zeros((6, 6, 6))
        if term.group == "linear damping":
            E = np.zeros((6, 6))
            E[i, j] = 1.0
            D = damping_matrix(nu_full, E, zero3, zero3)
        else:
            k = DOF_NAMES.index(name[4])
            Q = np.zeros((6, 6, 6))
            Q[k, i, j] = 1.0
            D = damping_matrix(nu_full, zero, Q, zero3) if term.group == "quadratic damping" \
                else damping_matrix(nu_full, zero, zero3, Q)
        return np.asarray(matvec(D, nu_full))
    net = restoring_forces(R_NB, 1.0, 0.0, np.zeros(3), np.zeros(3))
    if key == "restoring.net_weight_N":
        return np.asarray(net)
    axis = LEVER_AXES.index(key.split("_")[1])
    return np.asarray(restoring_forces(R_NB, 1.0, 0.0, np.eye(3)[axis], np.zeros(3)) - net)


def rigid_body_wrench(params: VehicleParams, nu_full: Array, nu_dot_full: Array | None) -> Array:
    """M_RB ν̇ + C_RB(ν)ν (T, 6): the part of eq. 1 the base file's rigid body fixes."""
    M_RB = params.M_RB
    out = coriolis_times(M_RB, nu_full, nu_full)
    if nu_dot_full is not None:
        out = out + matvec(np.broadcast_to(M_RB, (nu_full.shape[0], 6, 6)), nu_dot_full)
    return np.asarray(out)


def overrides_for(params: VehicleParams, values: dict[str, float]) -> dict[str, object]:
    """Vehicle-file overrides (dotted keys, `load_vehicle` style) that put ``values`` (term key ->
    value) into the base file: added mass absolute (scale 1), damping entries, buoyancy and r_B from
    W − B and the moment arm (W from the file)."""
    out: dict[str, object] = {}
    scale_changed = False
    for key, value in values.items():
        if key.startswith("added_mass."):
            scale_changed = True
            out[key] = value
        elif key.startswith("damping."):
            out[key] = value
    if scale_changed:
        out["added_mass.scale"] = 1.0
        for i in range(6):
            for j in range(i, 6):
                key = f"added_mass.a{i + 1}{j + 1}"
                if key not in out and params.M_A[i, j] != 0.0:
                    out[key] = float(params.M_A[i, j])     # already scaled: absolute with scale 1
    W = params.weight_N
    base_lever = W * params.r_G_m - params.buoyancy_N * params.r_B_m
    net = values.get("restoring.net_weight_N", W - params.buoyancy_N)
    lever = np.array([values.get(f"restoring.lever_{a}_Nm", float(base_lever[k])) for k, a in enumerate(LEVER_AXES)])
    if "restoring.net_weight_N" in values or any(f"restoring.lever_{a}_Nm" in values for a in LEVER_AXES):
        B = W - net
        if B <= 0:
            raise ValueError(f"the identified net weight W − B = {net:.4g} N leaves no buoyancy (W = {W:.4g} N)")
        out["restoring.buoyancy_N"] = float(B)
        out["restoring.r_B_m"] = [float(x) for x in (W * params.r_G_m - lever) / B]
    return out


__all__ = ["GROUPS", "Term", "model_terms", "overrides_for", "rigid_body_wrench", "term_column"]
