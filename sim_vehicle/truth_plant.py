"""The truth plant: the vehicle model with the simulator's own parameters, advanced by fixed-step RK4.

State layout is `gcs_bridge.model.plant`'s: x = [p_N (3), q_NB (4, scalar first), ν (6, body FRD)].
The simulator owns time here and nowhere else: step k is at t = k·dt.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs_bridge.model import VehicleModel, VehicleParams
from gcs_bridge.model.plant import initial_state, step_plant

Array = NDArray[np.float64]


def truth_model(params: VehicleParams, mass_scale: float = 1.0) -> VehicleModel:
    """The plant's model: the vehicle file's, with M_RB (mass and inertia) times ``mass_scale``
    (weight unchanged; 0.5 is the paper's Case 2)."""
    model = params.model()
    return model if mass_scale == 1.0 else model.with_rigid_body_scaled(mass_scale)


class TruthPlant:
    """One vehicle's state, stepped under a wrench τ (n,) over its DOFs, held for each step."""

    __slots__ = ("dt_s", "model", "step_index", "x")

    def __init__(self, model: VehicleModel, dt_s: float, x0: ArrayLike | None = None) -> None:
        self.model = model
        self.dt_s = float(dt_s)
        self.x: Array = initial_state() if x0 is None else np.array(x0, dtype=float)
        self.step_index = 0

    @property
    def t_s(self) -> float:
        return self.step_index * self.dt_s

    def step(self, tau: Array) -> Array:
        """x_{k+1} from x_k under τ (RK4, quaternion renormalised); returns the new state."""
        self.x = step_plant(self.model, self.x, np.asarray(tau, dtype=float), self.dt_s)
        self.step_index += 1
        return self.x
