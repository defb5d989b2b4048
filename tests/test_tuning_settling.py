"""The settling term of the tuning objective: the linearised sampled error dynamics (delay, thruster lag)
predict what the batched simulator flies, and the term ranks a slowly settling, poorly damped gain set
behind a well-damped one."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from gcs_bridge.model import load_vehicle
from gcs_bridge.model.vehicle_file import GainSet
from gcs_bridge.tuning.objective import CASES, DIVERGED, SettlingTarget, TuningProblem, Weights, training_profiles
from gcs_bridge.tuning.sampled_loop import NOMINAL, LoopTiming, batched_law_controller, simulate_loop
from gcs_bridge.tuning.settling import closed_loop_matrices, settling
from tests.conftest import ROOT

VEHICLES = ROOT / "configs" / "vehicles"
#: CyberShip II: the design by hand (cybership2.toml's comments: real roots, ζ = 1 per DOF without damping)
#: and a set of the kind the objective without a settling term chose (slow integral, Λ ≈ 0.02 1/s)
HAND = GainSet(np.array([60.0, 60.0, 5.5]), np.array([6.45, 8.45, 0.69]), np.array([0.5, 0.5, 0.5]))
SLOW = GainSet(np.array([3.72, 63.1, 4.84]), np.array([1.4, 1.01, 22.6]), np.array([0.0159, 0.0431, 0.0217]))


@pytest.mark.parametrize("delay,lag", [(1, 0.05), (0, 0.0), (1, 0.0)])
@pytest.mark.parametrize("law", ["transformed", "classical"])
def test_linearised_dynamics_predict_the_sampled_loop_on_a_small_step(as500, law, delay, lag):
    """A step of 1e-4 of max_twist (no saturation, quadratic terms negligible) flown by the batched simulator
    follows the powers of the closed-loop matrix: ν_k = a + [T^k x_0]_ν with x_0 = [−a, 0, …], to 5 % of the
    step (what the linearisation leaves out: the law cancels the airship's pendulum moment g(η) one sample
    and a lag late, a few per cent in roll; without delay and lag it is within 2 %)."""
    timing = LoopTiming(control_rate_hz=100.0, plant_substeps=4, delay_samples=delay, thruster_time_constant_s=lag,
                        setpoint_rate_hz=None)
    model = as500.model()
    m_ii = np.diag(model.M)
    bandwidth = np.array([2.0, 2.0, 2.0, 3.0, 3.0, 3.0])
    gains = GainSet(bandwidth * (m_ii if law == "classical" else 1.0), 0.5 * m_ii, np.array([0.8] * 3 + [1.0] * 3))
    a = 1e-4 * np.asarray(as500.max_twist) * np.array([1, -1, 1, -1, 1, -1])
    controller = batched_law_controller(law, as500, model, gains.k_D, gains.k_I, gains.Lambda)
    trace = simulate_loop(as500, controller, model, lambda t: (a, np.zeros(6)), duration_s=3.0, timing=timing,
                          record=True).trace
    T = closed_loop_matrices(law, model, gains.k_D[None], gains.k_I[None], gains.Lambda[None], NOMINAL, timing)[0]
    x = np.zeros(T.shape[0])
    x[:6] = -a
    predicted = []
    for _ in range(len(trace.t)):
        predicted.append(a + x[:6])
        x = T @ x
    error = np.abs(trace.nu[:, 0] - np.array(predicted)).max(axis=0)
    assert np.all(error < (0.05 if delay or lag else 0.02) * np.abs(a)), error / np.abs(a)
    # and the prediction is not trivially the setpoint: after 0.1 s the response is still on its way
    assert np.all(np.abs(np.array(predicted)[10] - a) > 0.05 * np.abs(a))


def _step_prediction(T: np.ndarray, a: np.ndarray, samples: int) -> np.ndarray:
    x = np.zeros(T.shape[0])
    x[:len(a)] = -a
    out = []
    for _ in range(samples):
        out.append(a + x[:len(a)])
        x = T @ x
    return np.array(out)


def test_a_longer_delay_is_predicted_by_its_shift_register_and_not_by_one_sample(as500):
    """Three samples of delay, no lag: the linearisation with the commands in flight as states follows the
    batched simulator's small step to 5 % (2 % but in roll, where the law cancels the pendulum moment three
samples late); the one-sample linearisation misses it by over 8 % (9.4 % in sway)."""
    timing = LoopTiming(control_rate_hz=100.0, plant_substeps=4, delay_samples=3, thruster_time_constant_s=0.0,
                        setpoint_rate_hz=None)
    model = as500.model()
    m_ii = np.diag(model.M)
    gains = GainSet(np.array([2.0, 2.0, 2.0, 3.0, 3.0, 3.0]), 0.5 * m_ii, np.array([0.8] * 3 + [1.0] * 3))
    a = 1e-4 * np.asarray(as500.max_twist) * np.array([1, -1, 1, -1, 1, -1])
    controller = batched_law_controller("transformed", as500, model, gains.k_D, gains.k_I, gains.Lambda)
    trace = simulate_loop(as500, controller, model, lambda t: (a, np.zeros(6)), duration_s=3.0, timing=timing,
                          record=True).trace
    error = {}
    for d in (3, 1):
        T = closed_loop_matrices("transformed", model, gains.k_D[None], gains.k_I[None], gains.Lambda[None], NOMINAL,
                                 replace(timing, delay_samples=d))[0]
        assert T.shape == ((2 + d) * 6, (2 + d) * 6)
        error[d] = np.abs(trace.nu[:, 0] - _step_prediction(T, a, len(trace.t))).max(axis=0) / np.abs(a)
    assert np.all(error[3] < 0.05), error[3]
    assert error[1].max() > 0.08, error[1]


def test_the_printed_as500_gains_are_unstable_at_100_hz_with_a_lag_and_the_simulator_agrees(as500):
    """Paper gains (k_D = 80 1/s in rotation) behind one 10 ms sample of delay and a 50 ms lag: |λ| > 1, and
    the sampled loop's response to a tiny step grows instead of settling."""
    timing = LoopTiming(control_rate_hz=100.0, plant_substeps=4, thruster_time_constant_s=0.05, setpoint_rate_hz=None)
    g = as500.gains["transformed"]
    linear = settling("transformed", as500.model(), g.k_D[None], g.k_I[None], g.Lambda[None], (NOMINAL,), timing)
    assert not linear.stable.any()
    model = as500.model()
    a = 1e-6 * np.asarray(as500.max_twist)
    trace = simulate_loop(as500, batched_law_controller("transformed", as500, model, g.k_D, g.k_I, g.Lambda), model,
                          lambda t: (a, np.zeros(6)), duration_s=4.0, timing=timing, record=True).trace
    error = np.abs(trace.nu_error[:, 0] / a).max(axis=1)
    assert error[-50:].max() > 10 * error[:50].max()


def test_a_slowly_settling_gain_set_is_penalised_more_than_a_well_damped_one():
    params = load_vehicle(VEHICLES / "cybership2.toml")
    timing = LoopTiming()
    cases = (CASES["nominal"], CASES["inertia0.5"])
    model = params.model()
    both = [np.stack([getattr(g, key) for g in (HAND, SLOW)]) for key in ("k_D", "k_I", "Lambda")]
    linear = settling("classical", model, *both, cases, timing)
    assert np.all(linear.settling_time_s[0] < 8.0) and np.all(linear.settling_time_s[1] > 30.0)
    assert np.all(linear.damping_ratio[0] > 0.8) and np.all(linear.damping_ratio[1] < 0.5)
    target = SettlingTarget()
    q = target.penalty(linear.settling_time_s, linear.damping_ratio)
    assert np.all(q[1] > 5.0) and np.all(q[0] < 0.5)
    # in the objective: the same flights, the settling term makes the difference
    problem = TuningProblem(params, "classical", cases, training_profiles(params, 1, duration_s=2.0, fraction=0.15),
                            2.0, timing)
    without = TuningProblem(params, "classical", cases, problem.profiles, 2.0, timing,
                            Weights(settling=0.0))
    terms, plain = problem.terms(*both), without.terms(*both)
    assert np.allclose(terms.total - plain.total, Weights().settling * terms.settling)
    assert terms.settling[1] > 10 * terms.settling[0]
    assert terms.total[1] - terms.total[0] > plain.total[1] - plain.total[0] + 0.2


def test_a_gain_set_whose_sampled_loop_is_unstable_scores_diverged():
    """k_D far above what one sample of delay allows: the linearised loop has |λ| > 1."""
    params = load_vehicle(VEHICLES / "cybership2.toml")
    timing = LoopTiming(control_rate_hz=20.0, plant_substeps=1, setpoint_rate_hz=10.0, thruster_time_constant_s=0.0)
    fast = GainSet(np.array([60.0, 60.0, 60.0]), HAND.k_I, HAND.Lambda)
    linear = settling("transformed", params.model(), fast.k_D[None], fast.k_I[None], fast.Lambda[None], (NOMINAL,),
                      timing)
    assert not linear.stable.any() and np.isinf(linear.settling_time_s).all()
    problem = TuningProblem(params, "transformed", (NOMINAL,), training_profiles(params, 1, duration_s=1.0), 1.0,
                            timing)
    assert problem.terms(fast.k_D[None], fast.k_I[None], fast.Lambda[None]).total[0] == DIVERGED


def test_settling_target_rejects_nonsense():
    with pytest.raises(ValueError):
        SettlingTarget(time_s=0.0)
    with pytest.raises(ValueError):
        SettlingTarget(damping_ratio=1.5)
