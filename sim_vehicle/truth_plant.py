"""The truth plant: the vehicle model with the simulator's own parameters, advanced by fixed-step RK4.

State layout is `gcs_bridge.model.plant`'s: x = [p_N (3), q_NB (4, scalar first), ν (6, body FRD)].
The simulator owns time here and nowhere else: step k is at t = k·dt.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs_bridge.model import VehicleModel, VehicleParams
from gcs_bridge.model.plant import initial_state, scalar_step
from gcs_bridge.model.straight_line import array_of

Array = NDArray[np.float64]


def truth_model(params: VehicleParams, mass_scale: float = 1.0) -> VehicleModel:
    """The plant's model: the vehicle file's, with M_RB (mass and inertia) times ``mass_scale``
    (weight unchanged; 0.5 is the paper's Case 2)."""
    model = params.model()
    return model if mass_scale == 1.0 else model.with_rigid_body_scaled(mass_scale)


class TruthPlant:
    """One vehicle's state, stepped under a wrench τ (n,) over its DOFs, held for each step."""

    __slots__ = ("_scalar_step", "_stepped_model", "dt_s", "model", "step_index", "x")

    def __init__(self, model: VehicleModel, dt_s: float, x0: ArrayLike | None = None) -> None:
        self.model = model
        self.dt_s = float(dt_s)
        self.x: Array = initial_state() if x0 is None else np.array(x0, dtype=float)
        self.step_index = 0
        self._stepped_model = model
        self._scalar_step = scalar_step(model)

    @property
    def t_s(self) -> float:
        return self.step_index * self.dt_s

    def step(self, tau: Array) -> Array:
        """x_{k+1} from x_k under τ (RK4, quaternion renormalised); returns the new state."""
        self.step_list(np.asarray(tau, dtype=float).tolist())
        return self.x

    def step_list(self, tau: list[float]) -> list[float]:
        """`step` with τ and the new state as lists (``x`` is the new state as an array, too): the same
        doubles as `gcs_bridge.model.plant.step_plant`, which runs the same compiled step."""
        if self.model is not self._stepped_model:
            self._stepped_model, self._scalar_step = self.model, scalar_step(self.model)
        x_next = self._scalar_step(self.x.tolist(), tau, self.dt_s)
        self.x = array_of(x_next)
        self.step_index += 1
        return x_next
