"""The batched validation (`simulate_velocities`, the path `validate` takes) against the one-stretch
reference `simulate_velocity`: on the identification tests' in-memory flight (its held-out part and
unequal windows of it, base and identified models) and on a synthetic case where one stretch blows up."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from gcs_bridge.identification.estimator import Identification, identify
from gcs_bridge.identification.flight_log import FlightLog
from gcs_bridge.identification.validation import (
    fit_summary,
    simulate_velocities,
    simulate_velocity,
    validate,
)
from gcs_bridge.identification.vehicle_toml import identified_vehicle_text
from gcs_bridge.model import VehicleModel, VehicleParams, load_vehicle
from gcs_bridge.model.batch_plant import BatchPlant
from gcs_bridge.model.kinematics import rotation_zyx
from gcs_bridge.model.vehicle_file import parse_vehicle
from tests.test_identification import BLUEROV, held_out_part, perturbed_truth, reference_flight

Array = np.ndarray
RELATIVE = 1e-12


def assert_same_prediction(batched: Array, reference: Array) -> None:
    """Equal shapes, NaN exactly where the reference is NaN, and elsewhere within 1e-12 of each DOF's
    largest |ν̂| in the stretch."""
    assert batched.shape == reference.shape
    np.testing.assert_array_equal(np.isnan(batched), np.isnan(reference))
    finite = ~np.isnan(reference)
    scale = np.max(np.abs(np.where(finite, reference, 0.0)), axis=0)
    error = np.abs(np.where(finite, batched - reference, 0.0))
    assert np.all(error <= RELATIVE * scale), f"largest error / scale {np.max(error / np.maximum(scale, 1e-300)):.3g}"


@pytest.fixture(scope="module")
def base() -> VehicleParams:
    return load_vehicle(BLUEROV)


@pytest.fixture(scope="module")
def flight(base: VehicleParams) -> FlightLog:
    return reference_flight(base, load_vehicle(BLUEROV, perturbed_truth(base)))


@pytest.fixture(scope="module")
def split(flight: FlightLog) -> tuple[FlightLog, FlightLog]:
    return held_out_part(flight)


@pytest.fixture(scope="module")
def identification(base: VehicleParams, split: tuple[FlightLog, FlightLog]) -> Identification:
    return identify(base, [split[0]])


@pytest.fixture(scope="module")
def models(base: VehicleParams, identification: Identification) -> dict[str, VehicleModel]:
    text = identified_vehicle_text(BLUEROV.read_text(), identification, ["memory.csv"])
    return {"base file": base.model(), "identified": parse_vehicle(tomllib.loads(text)).model()}


@pytest.mark.parametrize("which", ["base file", "identified"])
def test_validate_on_the_held_out_flight_equals_the_per_stretch_simulation(which, models, split, identification):
    model, held = models[which], split[1]
    batched = validate(model, [held], identification.actuator, 2.0)
    reference = validate(model, [held], identification.actuator, 2.0, batched=False)
    assert len(batched) == len(reference) >= 1
    for got, want in zip(batched, reference, strict=True):
        assert got.log == want.log
        np.testing.assert_array_equal(got.t_s, want.t_s)
        assert_same_prediction(got.predicted, want.predicted)
    for got_summary, want_summary in zip(fit_summary(batched), fit_summary(reference), strict=True):
        np.testing.assert_allclose(got_summary, want_summary, rtol=RELATIVE, atol=RELATIVE)


def test_unequal_windows_of_the_flight_run_as_one_batch(models, flight, split, identification):
    """Windows of 3.1 s to the whole held-out part, as separate logs: members end at different steps."""
    held = split[1]
    starts_and_ends = [(0, 80), (150, 400), (400, 478), (700, 1100)]
    logs = [flight.window(a, b, f"window {a}-{b}") for a, b in starts_and_ends if b <= len(flight)] + [held]
    model = models["identified"]
    batched = validate(model, logs, identification.actuator, 2.0)
    reference = validate(model, logs, identification.actuator, 2.0, batched=False)
    assert len({len(s.t_s) for s in reference}) >= 3
    for got, want in zip(batched, reference, strict=True):
        assert_same_prediction(got.predicted, want.predicted)


def synthetic_stretches(model: VehicleModel) -> list[tuple[Array, Array, Array, Array]]:
    rng = np.random.default_rng(12)
    n = model.n_dof
    out = []
    for length in (60, 137, 25, 100):
        t = 0.04 * np.arange(length)
        nu = 0.2 * rng.standard_normal((length, n))
        R = np.stack([rotation_zyx(*(0.2 * rng.standard_normal(3))) for _ in range(length)])
        tau = 20.0 * rng.standard_normal((length, n))
        out.append((t, nu, R, tau))
    t, nu, R, tau = out[1]
    tau = tau.copy()
    tau[40:] = 1e160            # ν grows past where the quadratic drag overflows: non-finite within a few steps
    out[1] = (t, nu, R, tau)
    return out


def test_unequal_stretches_and_one_that_blows_up(base):
    model = base.model()
    stretches = synthetic_stretches(model)
    with np.errstate(over="ignore", invalid="ignore"):          # the blow-up, on the reference path
        reference = [simulate_velocity(model, *s) for s in stretches]
    blown = reference[1]
    assert np.isnan(blown).any() and np.isfinite(blown[:40]).all()     # the case this test is about
    assert all(np.isfinite(r).all() for i, r in enumerate(reference) if i != 1)
    batched = simulate_velocities(model, stretches)
    assert len(batched) == len(reference)
    for got, want in zip(batched, reference, strict=True):
        assert_same_prediction(got, want)


def test_no_stretches_give_no_predictions(base):
    assert simulate_velocities(base.model(), []) == []


def test_velocity_step_is_rk4_of_the_models_acceleration(base):
    """One step of `BatchPlant.velocity_step` with a dt per member against RK4 written out on
    `VehicleModel.acceleration`, per member."""
    model = base.model()
    rng = np.random.default_rng(5)
    b, n = 7, model.n_dof
    nu = 0.5 * rng.standard_normal((n, b))
    R = np.stack([rotation_zyx(*(0.3 * rng.standard_normal(3))) for _ in range(b)])
    tau = 30.0 * rng.standard_normal((n, b))
    dt = 0.01 + 0.05 * rng.random(b)
    got = BatchPlant.copies(model, b).velocity_step(nu, R[:, 2, :].T, tau, dt)
    for m in range(b):
        def f(x: Array, m: int = m) -> Array:
            return model.acceleration(x, R[m], tau[:, m])

        x, h = nu[:, m], dt[m]
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        want = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        np.testing.assert_allclose(got[:, m], want, rtol=RELATIVE, atol=RELATIVE * np.max(np.abs(want)))
