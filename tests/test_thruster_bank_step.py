"""The simulator's thruster bank step (compiled straight-line code) gives the same doubles as the per-thruster
list code it replaced: each channel times its direction through the truth curve, 0 for a failed
thruster, the first-order lag, τ = B f."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_bridge.model import load_vehicle
from protocols.mavlink.enums import HIL_CHANNELS, MavModeFlag
from sim_vehicle.config import ThrusterFailure
from sim_vehicle.thrusters import FirstOrderLag, ThrusterBank, actuator_command
from tests.conftest import VEHICLES


@pytest.mark.parametrize("vehicle", ["bluerov2_heavy", "cybership2"])
@pytest.mark.parametrize("time_constant_s", [0.05, 0.0])
def test_thruster_bank_step_equals_the_list_code(vehicle: str, time_constant_s: float) -> None:
    params = load_vehicle(VEHICLES / f"{vehicle}.toml")
    dt = 0.01
    bank = ThrusterBank(params.thrusters, params.thrust_curves, params.dof_indices, time_constant_s=time_constant_s,
                        dt_s=dt, failures=(ThrusterFailure(1, 1.0),))
    lag = FirstOrderLag(bank.n_thrusters, time_constant_s, dt)
    channel_map = [(t.esc_index, float(t.direction)) for t in params.thrusters]
    rng = np.random.default_rng(4)
    for k in range(300):
        controls = rng.uniform(-1.0, 1.0, size=HIL_CHANNELS)
        controls[rng.random(HIL_CHANNELS) < 0.1] = 0.0
        command = actuator_command(controls.tolist(), MavModeFlag.SAFETY_ARMED)
        t_s = k * dt * 0.5
        out = bank.step(command, t_s)
        healthy = [not (i == 1 and t_s >= 1.0) for i in range(bank.n_thrusters)]
        target = bank.curves.force_from_command_list([controls[i] * d for i, d in channel_map])
        mean = np.array(lag.step_list([f if ok else 0.0 for f, ok in zip(target, healthy, strict=True)]))
        if not all(healthy):
            lag.value[~np.array(healthy)] = 0.0
            mean[~np.array(healthy)] = 0.0
        assert out.forces_N.tolist() == mean.tolist()
        assert bank.forces_N.tolist() == lag.value.tolist()
        assert np.array_equal(out.tau, bank.B @ mean)
    assert not bank.healthy[1]
