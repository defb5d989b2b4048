"""A vehicle file turned into the pieces that run it: nominal model, controllers, allocator and thrust
curves, with the checks that need more than one section of the file. Pure (no I/O beyond the loader)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.allocation import ThrusterAllocator, WrenchBoxAllocator
from gcs_bridge.control import Gains, VelocityController, make_law
from gcs_bridge.control.decomposition import inertia_factor
from gcs_bridge.model import DOF_NAMES, VehicleFileError, VehicleModel, VehicleParams
from gcs_bridge.model.effectiveness import effectiveness_matrix
from gcs_bridge.model.thrust_curve import ThrustCurve, ThrustCurveSet

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Actuation:
    """How τ becomes actuator commands. ``curves``/``B`` are None for a wrench-box vehicle."""

    allocator: ThrusterAllocator | WrenchBoxAllocator
    B: Array | None                 # (n, N) effectiveness
    curves: ThrustCurveSet | None   # per thruster, in thruster order

    @property
    def n_thrusters(self) -> int:
        return 0 if self.B is None else self.B.shape[1]


@dataclass(frozen=True, eq=False)
class VehicleSetup:
    params: VehicleParams
    model: VehicleModel
    controllers: dict[str, VelocityController]   # "transformed", "classical" (those the file gives gains for)
    actuation: Actuation

    def controller(self, kind: str | None = None) -> VelocityController:
        kind = kind or self.params.controller_default
        if kind not in self.controllers:
            raise VehicleFileError(f"{self.params.path}: controller.{kind}: the file gives no gains for it")
        return self.controllers[kind]


def build_actuation(params: VehicleParams) -> Actuation:
    """Allocator from the file; an allocation that cannot reach a controlled DOF is an error."""
    if params.wrench_box_max_abs is not None:
        return Actuation(WrenchBoxAllocator(params.wrench_box_max_abs), None, None)
    positions = np.array([t.position_m for t in params.thrusters])
    axes = np.array([t.axis for t in params.thrusters])
    B = effectiveness_matrix(positions, axes, params.dof_indices)
    curves = ThrustCurveSet([ThrustCurve.from_table(params.thrust_curves[t.curve].command,
                                                    params.thrust_curves[t.curve].force_N)
                             for t in params.thrusters])
    f_min = np.array([params.thrust_curves[t.curve].force_N[0] for t in params.thrusters])
    f_max = np.array([params.thrust_curves[t.curve].force_N[-1] for t in params.thrusters])
    allocator = ThrusterAllocator(B, f_min, f_max, priority_groups=params.priority_groups,
                                  wrench_weights=params.wrench_weights)
    if allocator.unreachable_dofs:
        names = " ".join(params.dofs[i] for i in allocator.unreachable_dofs)
        raise VehicleFileError(f"{params.path}: thrusters: the thrusters cannot produce a wrench in DOF(s) {names}")
    return Actuation(allocator, B, curves)


def check_gains(params: VehicleParams, model: VehicleModel) -> None:
    """The paper's condition behind (22): k_D* = Φ⁻ᵀDΦ⁻¹ + k_D > 0 (classical: D + k_D > 0), checked at
    ν = 0 with the linear damping. Matters when the published D_L is not dissipative (CyberShip II)."""
    sel = np.asarray(params.dof_indices)
    D = params.D_L[np.ix_(sel, sel)]
    phi_inv = np.linalg.inv(inertia_factor(model.M))
    for kind, g in params.gains.items():
        base = phi_inv.T @ D @ phi_inv if kind == "transformed" else D
        k_star = 0.5 * (base + base.T) + np.diag(g.k_D)
        if np.linalg.eigvalsh(k_star).min() <= 0:
            raise VehicleFileError(f"{params.path}: controller.{kind}.k_D: too small for the damping: "
                                   "k_D* = Φ⁻ᵀD_LΦ⁻¹ + k_D is not positive definite (paper eq. 22)")


def make_controller(kind: str, model: VehicleModel, gains: Gains, params: VehicleParams,
                    anti_windup: str | None = None) -> VelocityController:
    """The one place a controller is built: law ``kind`` over ``model`` with ``gains``, the file's
    derivative cut-off and anti-windup (or ``anti_windup`` when the PARAM AW_ENABLE overrides it)."""
    return VelocityController(make_law(kind, model, gains), derivative_cutoff_hz=params.derivative_cutoff_hz,
                              anti_windup=anti_windup or params.anti_windup)


def build_vehicle(params: VehicleParams) -> VehicleSetup:
    """Everything that runs the vehicle of ``params``; raises VehicleFileError on a cross-section problem."""
    model = params.model()
    check_gains(params, model)
    controllers = {kind: make_controller(kind, model, Gains(g.k_D, g.k_I, g.Lambda), params)
                   for kind, g in params.gains.items()}
    return VehicleSetup(params=params, model=model, controllers=controllers, actuation=build_actuation(params))


def dof_label(params: VehicleParams, index: int) -> str:
    """Name of a reduced DOF index, e.g. 2 -> 'r' on a 3-DOF u-v-r vessel."""
    return DOF_NAMES[params.dof_indices[index]]
