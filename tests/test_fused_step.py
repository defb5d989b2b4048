"""The fused one-vehicle control step (`ActuationChain` with ``fused=True``: `compute` → `allocate` →
`advance` → thrust curves on Python floats) equals the separate calls (``fused=False``) to ≤ 1e-12 on
random states, in bounds and saturated, with thrust curves, with a thruster failed, for both laws of
each thruster vehicle."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_bridge.allocation import ThrusterAllocator
from gcs_bridge.core.actuation import ActuationChain, ControlResult
from gcs_bridge.core.assembly import build_vehicle
from gcs_bridge.core.telemetry import TelemetrySample
from gcs_bridge.model import load_vehicle
from gcs_bridge.model.kinematics import rotation_zyx
from tests.conftest import VEHICLES

THRUSTER_VEHICLES = ("bluerov2_heavy", "cybership2")


def _close(a: np.ndarray, b: np.ndarray, rtol: float = 1e-12) -> bool:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and bool(np.all(np.abs(a - b) <= rtol * (1.0 + np.abs(b))))


def _assert_same(fused: ControlResult, ref: ControlResult) -> None:
    assert _close(fused.tau_cmd, ref.tau_cmd)
    for name in ("forces_N", "wrench_achieved", "wrench_unallocated", "group_scale"):
        assert _close(getattr(fused.allocation, name), getattr(ref.allocation, name)), name
    assert np.array_equal(fused.allocation.saturated, ref.allocation.saturated)
    assert _close(fused.command.channels, ref.command.channels)
    assert fused.command.time_usec == ref.command.time_usec and fused.command.armed == ref.command.armed
    assert fused.non_finite == ref.non_finite


def _assert_same_state(fused: ActuationChain, ref: ActuationChain) -> None:
    a, b = fused.controller_state, ref.controller_state
    assert _close(a.z, b.z) and _close(a.setpoint_rate, b.setpoint_rate)
    assert np.array_equal(a.integrating, b.integrating) and a.integrating.dtype == b.integrating.dtype
    assert (a.setpoint_filtered is None) == (b.setpoint_filtered is None)
    if a.setpoint_filtered is not None:
        assert _close(a.setpoint_filtered, b.setpoint_filtered)


@pytest.mark.parametrize("vehicle", THRUSTER_VEHICLES)
@pytest.mark.parametrize("failed", [None, 0], ids=["all healthy", "thruster 0 failed"])
def test_fused_step_equals_the_separate_calls(vehicle: str, failed: int | None,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    setup = build_vehicle(load_vehicle(VEHICLES / f"{vehicle}.toml"))
    params = setup.params
    n = setup.model.n_dof
    rng = np.random.default_rng(12)
    calls = {"fused": 0}
    original = ThrusterAllocator.allocate_lists

    def counting(*args):   # the fused path is the one that ran (the reference never calls it)
        calls["fused"] += 1
        return original(*args)

    monkeypatch.setattr(ThrusterAllocator, "allocate_lists", counting)
    for kind, controller in setup.controllers.items():
        fused = ActuationChain(params, setup.actuation, controller)
        ref = ActuationChain(params, setup.actuation, controller, fused=False)
        if failed is not None:
            healthy = np.ones(setup.actuation.n_thrusters, dtype=bool)
            healthy[failed] = False
            assert fused.set_health(healthy) and ref.set_health(healthy)
        assert fused.fusable(controller), "the fused path must be the one under test"
        calls["fused"] = 0
        limit = np.asarray(params.max_twist, dtype=float)
        saturated = in_bounds = frozen = 0
        time_usec = 1_000_000
        for k in range(300):
            scale = (0.0005, 0.005, 0.05, 0.3, 3.0)[k % 5]   # from tiny to far out of reach
            nu = rng.normal(size=n) * limit * scale * 0.5
            nu_d = rng.normal(size=n) * limit * scale
            nu_d_dot = None if k % 4 else rng.normal(size=n) * limit * scale
            dt = (0.01, 0.0025, 0.0, 0.02)[k % 3]
            time_usec += int(dt * 1e6)
            R = rotation_zyx(*rng.uniform(-0.6, 0.6, size=3))
            sample = TelemetrySample(time_usec, nu, R, 0.0, R @ np.pad(nu[:3], (0, max(0, 3 - n))), None)
            a = fused.step(controller, sample, nu_d, nu_d_dot, dt)
            b = ref.step(controller, sample, nu_d, nu_d_dot, dt)
            _assert_same(a, b)
            _assert_same_state(fused, ref)
            if bool(b.allocation.saturated.any()):
                saturated += 1
            else:
                in_bounds += 1
            frozen += int(not ref.controller_state.integrating.all())
            if k % 60 == 59:    # a reset (arming again) drops the integral state in both
                fused.reset(controller)
                ref.reset(controller)
        assert calls["fused"] == 300, kind
        assert saturated > 30 and in_bounds > 30 and frozen > 5, (kind, saturated, in_bounds, frozen)


def test_fused_step_keeps_the_state_when_it_is_replaced_from_outside() -> None:
    """A controller state set from outside (a swap, a bench restoring it) is read afresh."""
    setup = build_vehicle(load_vehicle(VEHICLES / "bluerov2_heavy.toml"))
    controller = setup.controller()
    fused = ActuationChain(setup.params, setup.actuation, controller)
    ref = ActuationChain(setup.params, setup.actuation, controller, fused=False)
    R = rotation_zyx(0.1, -0.2, 0.3)
    nu, nu_d = np.array([0.1, 0.0, 0.05, 0.0, 0.0, 0.02]), np.array([0.3, 0.1, 0.0, 0.0, 0.0, 0.1])
    sample = TelemetrySample(10_000, nu, R, 0.0, R @ nu[:3], None)
    for _ in range(3):
        ref.step(controller, sample, nu_d, None, 0.01)
    fused.step(controller, sample, nu_d, None, 0.01)
    fused.controller_state = ref.controller_state
    _assert_same(fused.step(controller, sample, nu_d, None, 0.01), ref.step(controller, sample, nu_d, None, 0.01))
    _assert_same_state(fused, ref)


@pytest.mark.filterwarnings("ignore:overflow encountered")
def test_fused_step_rejects_a_non_finite_wrench_as_the_allocator_does() -> None:
    setup = build_vehicle(load_vehicle(VEHICLES / "bluerov2_heavy.toml"))
    controller = setup.controller()
    R = np.eye(3)
    nu = np.array([1e200, 0.0, 0.0, 0.0, 0.0, 0.0])
    sample = TelemetrySample(10_000, nu, R, 0.0, R @ nu[:3], None)
    for fused in (True, False):
        chain = ActuationChain(setup.params, setup.actuation, controller, fused=fused)
        with pytest.raises(ValueError, match="tau must be finite"):
            chain.step(controller, sample, np.zeros(6), None, 0.01)


@pytest.mark.parametrize("vehicle", THRUSTER_VEHICLES)
def test_compiled_inverse_curves_give_the_same_doubles(vehicle: str) -> None:
    """The straight-line inverse curves equal `ThrustCurveSet.command_from_force` exactly, at random
    forces, at every table point and beyond the table."""
    from gcs_bridge.model.straight_line import compile_function, unpack

    curves = build_vehicle(load_vehicle(VEHICLES / f"{vehicle}.toml")).actuation.curves
    assert curves is not None
    n = len(curves)
    forces, commands = [f"f{k}" for k in range(n)], [f"c{k}" for k in range(n)]
    compiled = compile_function("commands", ["forces"], [unpack(forces, "forces"),
                                                         *curves.straight_line_commands(forces, commands),
                                                         f"return [{', '.join(commands)}]"])
    rng = np.random.default_rng(3)
    points = np.unique(np.concatenate([c.force_N for c in curves.curves]))
    trials = [rng.uniform(1.2 * curves.force_min_N, 1.2 * curves.force_max_N) for _ in range(300)]
    trials += [rng.choice(points, size=n) for _ in range(100)] + [np.zeros(n), -np.zeros(n)]
    for f in trials:
        assert compiled(f.tolist()) == curves.command_from_force(f).tolist()


def _ratio_move_loop(lo: list[float], hi: list[float], f: list[float], step: list[float],
                     du: float) -> tuple[list[float], float, int]:
    """The greedy pass's ratio test and move as a loop over thrusters (what the compiled form replaces)."""
    j = -1
    for i, s in enumerate(step):
        if s > 0.0:
            r = (hi[i] - f[i]) / s
        elif s < 0.0:
            r = (lo[i] - f[i]) / s
        else:
            continue
        if r < du:
            du, j = r, i
    return ([a + du * b for a, b in zip(f, step, strict=True)] if du > 0.0 else f), du, j


def test_compiled_ratio_test_equals_the_loop() -> None:
    from gcs_bridge.allocation.allocator import _ratio_move

    rng = np.random.default_rng(5)
    lo, hi = (-rng.uniform(1, 50, size=8)).tolist(), rng.uniform(1, 60, size=8).tolist()
    lo[2] = hi[2] = 0.0                                   # a failed thruster: pinned at 0, never moves
    compiled = _ratio_move(lo, hi)
    blocked = 0
    for _ in range(2000):
        f = [float(rng.uniform(a, b)) for a, b in zip(lo, hi, strict=True)]
        step = rng.normal(size=8) * rng.uniform(0, 200)
        step[2] = 0.0
        step[rng.random(8) < 0.2] = 0.0
        du = float(rng.uniform(0, 1))
        got, want = compiled(f, step.tolist(), du), _ratio_move_loop(lo, hi, f, step.tolist(), du)
        assert got == want
        blocked += got[2] >= 0
    assert blocked > 500
