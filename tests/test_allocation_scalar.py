"""The scalar one-vehicle allocation (`ThrusterAllocator.allocate_lists`, straight-line products) against
the numpy allocation (`allocate`): the same thrusters saturate and every number agrees to 1e-12, over
random wrenches in and out of bounds and over the symmetric ones (one or two equal axes) where the
ratio test meets ties, for every shipped thruster vehicle healthy, with each thruster failed and with
two failed."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from gcs_bridge.allocation import ThrusterAllocator
from gcs_bridge.core.assembly import build_vehicle
from gcs_bridge.model import load_vehicle
from tests.conftest import VEHICLES

THRUSTER_VEHICLES = ("bluerov2_heavy", "cybership2")


def _wrenches(n: int, scale: float, rng: np.random.Generator, count: int) -> list[np.ndarray]:
    taus = [rng.normal(size=n) * scale * 10.0 ** s for s in rng.uniform(-3.0, 0.3, size=count)]
    for i in range(n):
        for s in (0.1, 0.5, 1.0, 2.0, 5.0, 20.0):
            e = np.zeros(n)
            e[i] = s * scale / 10
            taus += [e, -e]
    for i, j in itertools.combinations(range(n), 2):
        for s in (0.3, 1.0, 3.0, 10.0):
            for sign in (1.0, -1.0):
                e = np.zeros(n)
                e[i], e[j] = s * scale / 10, sign * s * scale / 10
                taus.append(e)
    return taus


def _allocators(base: ThrusterAllocator) -> list[ThrusterAllocator]:
    N = base.B.shape[1]
    return [base, *(base.with_health(np.arange(N) != k) for k in range(N)),
            base.with_health(~np.isin(np.arange(N), [0, N - 1]))]


@pytest.mark.parametrize("vehicle", THRUSTER_VEHICLES)
def test_scalar_allocation_equals_numpy(vehicle: str) -> None:
    allocator = build_vehicle(load_vehicle(VEHICLES / f"{vehicle}.toml")).actuation.allocator
    assert isinstance(allocator, ThrusterAllocator)
    n = allocator.B.shape[0]
    scale = float(np.abs(allocator.B).sum(axis=1).max()) * 60.0
    rng = np.random.default_rng(2026)
    saturated = in_bounds = 0
    for alloc in _allocators(allocator):
        for tau in _wrenches(n, scale, rng, 400):
            want = alloc.allocate(tau)
            got, forces, unallocated = alloc.allocate_lists(tau.tolist())
            assert np.array_equal(got.saturated, want.saturated), tau
            assert got.saturated.dtype == want.saturated.dtype
            for name in ("forces_N", "wrench_achieved", "wrench_unallocated", "group_scale"):
                a, b = getattr(got, name), getattr(want, name)
                assert a.shape == b.shape and a.dtype == b.dtype, name
                assert np.all(np.abs(a - b) <= 1e-12 * (1.0 + np.abs(b))), (name, tau, a - b)
            assert forces == got.forces_N.tolist() and unallocated == got.wrench_unallocated.tolist()
            if want.saturated.any():
                saturated += 1
            else:
                in_bounds += 1
    assert saturated > 1000 and in_bounds > 100, (saturated, in_bounds)


def test_scalar_allocation_redoes_a_near_tie_in_numpy(monkeypatch: pytest.MonkeyPatch) -> None:
    """Sway against heave on BlueROV2 Heavy: two thrusters reach their bounds in the same pass, a tie the
    last bits of the products decide; the scalar form hands it to numpy and agrees with `allocate`."""
    allocator = build_vehicle(load_vehicle(VEHICLES / "bluerov2_heavy.toml")).actuation.allocator
    assert isinstance(allocator, ThrusterAllocator)
    redone = []
    original = ThrusterAllocator._allocate_in_numpy  # noqa: SLF001  (counting the hand-over)

    def counting(self: ThrusterAllocator, tau: list[float]):
        redone.append(tau)
        return original(self, tau)

    monkeypatch.setattr(ThrusterAllocator, "_allocate_in_numpy", counting)
    tau = [0.0, 240.0, -240.0, 0.0, 0.0, 0.0]
    got, _, _ = allocator.allocate_lists(tau)
    want = allocator.allocate(np.array(tau))
    assert redone == [tau]
    assert np.array_equal(got.saturated, want.saturated)
    assert np.array_equal(got.forces_N, want.forces_N)
    redone.clear()
    allocator.allocate_lists([10.0, 5.0, -3.0, 0.5, 0.2, 1.0])   # in bounds: no tie, nothing redone
    assert redone == []


def test_lazy_result_arrays_are_made_once() -> None:
    allocator = build_vehicle(load_vehicle(VEHICLES / "bluerov2_heavy.toml")).actuation.allocator
    assert isinstance(allocator, ThrusterAllocator)
    result, _, _ = allocator.allocate_lists([10.0, 5.0, -3.0, 0.5, 0.2, 1.0])
    assert result.forces_N is result.forces_N and result.saturated is result.saturated
    assert result.saturated.dtype == bool and not result.saturated.any()
    with pytest.raises(AttributeError):
        result.forces_N = np.zeros(8)  # type: ignore[misc]
