"""Offline closed loop of one vehicle: controller → allocation → thrust curves → plant (RK4), all pure.

The same chain the bridge runs, without the wire: used by the convergence tests and the tools. The plant
may have other ("truth") parameters than the controller and may lose thrusters mid-run.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.allocation import ThrusterAllocator
from gcs_bridge.core.assembly import VehicleSetup
from gcs_bridge.model import VehicleModel
from gcs_bridge.model.plant import NU, attitude_matrix, initial_state, step_plant

Array = NDArray[np.float64]
Profile = Callable[[float], tuple[Array, Array | None]]   # t -> (ν_d, ν̇_d or None), reduced DOFs


@dataclass(frozen=True, eq=False)
class ClosedLoopLog:
    t: Array               # (T,)
    nu_d: Array            # (T, n)
    nu: Array              # (T, n)
    tau_cmd: Array         # (T, n) from the law
    tau_achieved: Array    # (T, n) what the actuators delivered
    forces_N: Array        # (T, N) thruster forces (empty for a wrench box)
    saturated: Array       # (T, N) bool

    @property
    def nu_error(self) -> Array:
        return self.nu_d - self.nu

    def rms_error(self, after_s: float = 0.0) -> Array:
        late = self.t >= after_s
        rms: Array = np.sqrt(np.mean(self.nu_error[late] ** 2, axis=0))
        return rms


def simulate_closed_loop(setup: VehicleSetup, profile: Profile, *, duration_s: float, dt: float = 0.01,
                         controller: str | None = None, plant: VehicleModel | None = None,
                         failures: dict[float, tuple[int, ...]] | None = None) -> ClosedLoopLog:
    """Run the chain at a fixed period dt. ``failures`` maps a time to the thrusters failed from then on
    (the allocator is told at once, as ESC feedback would)."""
    ctl = setup.controller(controller)
    model = setup.model
    plant = plant or model
    act = setup.actuation
    allocator = act.allocator
    x = initial_state()
    state = ctl.initial_state()
    failed_at = sorted((failures or {}).items())
    healthy = np.ones(act.n_thrusters, dtype=bool)
    steps = round(duration_s / dt)
    log: dict[str, list[Array]] = {k: [] for k in ("nu_d", "nu", "tau_cmd", "tau", "forces", "sat")}
    for k in range(steps):
        t = k * dt
        while failed_at and failed_at[0][0] <= t:
            if not isinstance(act.allocator, ThrusterAllocator):
                raise ValueError("thruster failures need a vehicle with thrusters, not a wrench box")
            healthy[list(failed_at.pop(0)[1])] = False
            allocator = act.allocator.with_health(healthy)
        nu = model.reduce(x[NU])
        nu_d, nu_d_dot = profile(t)
        step = ctl.compute(state, nu, attitude_matrix(x), nu_d, nu_d_dot, dt)
        result = allocator.allocate(step.law.tau)
        if act.curves is not None and act.B is not None:
            commands = act.curves.command_from_force(result.forces_N)       # what goes to the ESCs
            tau = act.B @ act.curves.force_from_command(commands)           # what the thrusters make
        else:
            tau = result.wrench_achieved
        state = ctl.advance(state, step, result.wrench_unallocated, dt)
        x = step_plant(plant, x, tau, dt)
        for key, value in (("nu_d", nu_d), ("nu", nu), ("tau_cmd", step.law.tau), ("tau", tau),
                           ("forces", result.forces_N if act.curves is not None else np.zeros(0)),
                           ("sat", result.saturated if act.curves is not None else np.zeros(0, bool))):
            log[key].append(np.asarray(value))
    return ClosedLoopLog(t=np.arange(steps, dtype=float) * dt, nu_d=np.array(log["nu_d"]), nu=np.array(log["nu"]),
                         tau_cmd=np.array(log["tau_cmd"]), tau_achieved=np.array(log["tau"]),
                         forces_N=np.array(log["forces"]), saturated=np.array(log["sat"]))
