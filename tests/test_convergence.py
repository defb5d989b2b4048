"""On every shipped vehicle, both controllers drive a step and a sinusoidal velocity profile to small
error through the whole offline chain (law → allocation → thrust curves → RK4 plant)."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_bridge.core.assembly import VehicleSetup, build_vehicle
from gcs_bridge.core.closed_loop import simulate_closed_loop
from gcs_bridge.model import load_vehicle
from gcs_bridge.model.kinematics import quaternion_rate, rotation_from_quaternion
from tests.conftest import VEHICLES

PERIOD_S = 12.0
DURATION_S = 24.0
DT = 0.005


def _shape(n):
    sign = np.array([(-1.0) ** i for i in range(n)])
    phase = np.arange(n) * 0.9
    w = 2 * np.pi / PERIOD_S
    return {
        "step": lambda amp: (lambda t: (amp * sign * (t >= 0.5), np.zeros(n))),
        "sine": lambda amp: (lambda t: (amp * np.sin(w * t + phase), amp * w * np.cos(w * t + phase))),
    }


def feasible_amplitude(setup: VehicleSetup, make_profile, margin: float = 1.5) -> np.ndarray:
    """The largest 0.3·max_twist·2^-k whose inverse-dynamics wrench (×margin) the actuators can deliver
    along the whole profile, restoring forces at the attitude the profile leads to included (a held roll
    rate tilts an airship until its pendulum moment exceeds T_max,x): a profile the vehicle can follow."""
    model, alloc = setup.model, setup.actuation.allocator
    amp = 0.3 * setup.params.max_twist
    dt = 0.05
    for _ in range(10):
        profile = make_profile(amp)
        q = np.array([1.0, 0, 0, 0])
        ok = True
        for t in np.arange(0.0, DURATION_S, dt):
            nu_d, nu_d_dot = profile(t)
            nu6 = model.embed(nu_d)
            q = q + dt * quaternion_rate(q, nu6[3:])
            q /= np.linalg.norm(q)
            tau_ff = (model.M @ nu_d_dot + model.coriolis_times(nu_d, nu_d) + model.damping_times(nu_d, nu_d)
                      + model.restoring(rotation_from_quaternion(q)))
            if np.abs(alloc.allocate(margin * tau_ff).wrench_unallocated).max() > 1e-6:
                ok = False
                break
        if ok:
            return amp
        amp = amp / 2
    raise AssertionError("no feasible amplitude found")


CASES = [(v, c, s) for v in ("as500", "bluerov2_heavy", "cybership2") for c in ("transformed", "classical")
         for s in ("step", "sine")]


@pytest.mark.parametrize("vehicle,controller,shape", CASES, ids=["-".join(c) for c in CASES])
def test_converges_on_every_shipped_vehicle(vehicle, controller, shape):
    setup = build_vehicle(load_vehicle(VEHICLES / f"{vehicle}.toml"))
    make = _shape(setup.model.n_dof)[shape]
    amp = feasible_amplitude(setup, make)
    log = simulate_closed_loop(setup, make(amp), duration_s=DURATION_S, dt=DT, controller=controller)
    rms = log.rms_error(after_s=DURATION_S - PERIOD_S / 2)
    assert np.all(np.isfinite(log.tau_achieved))
    # the last half period: error RMS below 5 % of each DOF's amplitude
    assert np.all(rms < 0.05 * amp), f"rms/amp = {rms / amp}"


def test_convergence_test_can_fail_on_an_infeasible_profile():
    """The same check fails when the profile is beyond the actuators (the paper's yaw case): the
    feasibility screen is what makes the tests above meaningful."""
    setup = build_vehicle(load_vehicle(VEHICLES / "as500.toml"))
    n = setup.model.n_dof
    amp = 0.3 * setup.params.max_twist
    log = simulate_closed_loop(setup, _shape(n)["step"](amp), duration_s=10.0, dt=DT)
    assert not np.all(log.rms_error(after_s=5.0) < 0.05 * amp)
