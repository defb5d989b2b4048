"""The batched loop's arithmetic pieces against the forms they replace: banded per-member products
against einsum, the pair runs against the pair list, the curves' sent commands against the composed
rounding and inverse, and that a vehicle with a dense inverse inertia (AS500) takes the einsum path."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_bridge.allocation import ThrustCurve
from gcs_bridge.core.actuation import THRUST_RESOLUTION_N
from gcs_bridge.model import load_vehicle
from gcs_bridge.model.batch_plant import BandedStack, row_product_runs
from gcs_bridge.tuning.batch_curves import BatchThrustCurve
from gcs_bridge.tuning.sampled_loop import PlantCase, truth_plants
from tests.conftest import ROOT

VEHICLES = ROOT / "configs" / "vehicles"


@pytest.mark.parametrize("offsets", [(0,), (0, 1, -1), (0, 2, -2, 4), tuple(range(-4, 5))])
def test_banded_stack_equals_einsum(offsets):
    rng = np.random.default_rng(4)
    n, b = 5, 37
    stack = np.zeros((n, n, b))
    for i in range(n):
        for j in range(n):
            if j - i in offsets:
                stack[i, j] = rng.normal(size=b)
    x = rng.normal(size=(n, b))
    out = np.empty((n, b))
    BandedStack(stack).apply(x, out)
    ref = np.einsum("ijb,jb->ib", stack, x)
    assert np.abs(out - ref).max() <= 1e-14 * np.abs(ref).max()
    assert np.any(out != 0)


def test_row_product_runs_form_every_pair_once():
    pairs = [(0, 1), (1, 2), (2, 3), (0, 2), (1, 3), (3, 0), (5, 5), (4, 4)]
    ordered, runs = row_product_runs(pairs)
    assert sorted(ordered) == sorted(pairs)
    formed = [None] * len(pairs)
    for run in runs:
        for t in range(run.length):
            formed[run.first + t] = (run.left + t, run.right + t)
    assert formed == ordered
    assert len(runs) < len(pairs)        # consecutive pairs share a product


def _curve_cases():
    for path in sorted(VEHICLES.glob("*.toml")):
        for name, table in load_vehicle(path).thrust_curves.items():
            yield pytest.param(table.command, table.force_N, id=f"{path.stem}:{name}")
    # a thruster that only pushes: clamping makes 0 N from negative forces
    yield pytest.param(np.array([-1.0, 0.0, 0.5, 1.0]), np.array([0.0, 0.0, 10.0, 30.0]), id="one-way")


@pytest.mark.parametrize("command, force", list(_curve_cases()))
@pytest.mark.parametrize("resolution", [0.0, THRUST_RESOLUTION_N, 1.0])
def test_commands_sent_are_the_rounded_forces_through_the_inverse(command, force, resolution):
    curve = ThrustCurve.from_table(command, force)
    batch = BatchThrustCurve(curve)
    rng = np.random.default_rng(12)
    span = curve.force_max_N - curve.force_min_N
    forces = np.concatenate([rng.uniform(curve.force_min_N - 0.1 * span, curve.force_max_N + 0.1 * span, 3000),
                             rng.uniform(-2 * resolution, 2 * resolution, 200), curve.force_N,
                             [0.0, -0.0, 1e-300, -1e-300, resolution, -resolution]])[None]
    want = batch.command_from_force(np.where(np.abs(forces) < resolution, 0.0, forces))
    assert np.array_equal(batch.commands_sent(forces, resolution), want)


def test_as500_takes_the_dense_inverse_inertia_path():
    """AS500's M⁻¹ couples more DOFs than `BandedStack` takes by diagonals: its plants step through the
    einsum path, which tests/test_tuning.py checks against `step_plant` member by member."""
    params = load_vehicle(VEHICLES / "as500.toml")
    cases = [PlantCase("nominal"), PlantCase("all", 1.2, 0.7, 0.8), PlantCase("heavy", 0.9, 1.3, 1.4)]
    assert truth_plants(params.model(), cases).state_major.inverse_inertia.dense is not None
