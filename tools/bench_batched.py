"""Batched simulation: vehicle-steps per second of `gcs_bridge.tuning.sampled_loop.simulate_loop` (N
vehicles vectorised along the leading axis) for N = 1 … 1000, and of the paper's batched runs.

    python tools/bench_batched.py [--counts 1,10,100,1000] [--steps 200] [--rounds 3] [--stages]

BlueROV2 Heavy with its transformed-law gains, each member a truth plant of its own (rigid-body, added
mass and damping scaled by up to ±20 %), a constant velocity setpoint streamed at 20 Hz, `LoopTiming`'s
defaults (100 Hz control, 2 plant sub-steps, 50 ms thruster lag): the loop the tuning search flies.
A vehicle-step is one control period of one member (law, allocation, thrust curves, 2 RK4 sub-steps).
Reported: the best of ``--rounds`` rounds by wall clock and by this process's CPU time (on a shared
machine the CPU time is the steadier of the two) and, beside it, a floor measured in the same run: a bare
numpy step of the same batch shape (τ = K e, f = P τ, clamp, ẋ = A x + B f, one Euler step), so the
ratio says how far the loop is from numpy's own throughput. BLAS runs on one thread, as in
`gcs-bridge tune`.
The paper row is `gcs_bridge.paper.runs.simulate` (8 runs × ``--paper-seconds`` at 1 kHz, AS500).
``--stages`` adds where a period's CPU time goes at N = ``--stage-count`` (each stage timed inside the
loop, so the shares include the machine's cache contention as the loop meets it).
Target (issue 12): ≥ 200,000 vehicle-steps/s, measured by CPU time at N = 1000 (TARGET line).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import gcs_bridge.tuning.sampled_loop as sampled_loop  # noqa: E402
from gcs_bridge.control import VelocityController  # noqa: E402
from gcs_bridge.model import VehicleModel, VehicleParams, load_vehicle  # noqa: E402
from gcs_bridge.model.batch_plant import BatchPlant  # noqa: E402
from gcs_bridge.tuning.sampled_loop import (  # noqa: E402
    LoopTiming,
    PlantCase,
    batched_law_controller,
    simulate_loop,
    truth_plants,
)
from tools.bench_targets import report_target  # noqa: E402

VEHICLES = ROOT / "configs" / "vehicles"
SETPOINT = np.array([0.3, 0.1, 0.0, 0.0, 0.0, 0.1])
TARGET = 200_000
TARGET_N = 1000


def _cases(count: int, seed: int = 0) -> list[PlantCase]:
    rng = np.random.default_rng(seed)
    scales = rng.uniform(0.8, 1.2, size=(count, 3))
    return [PlantCase(f"case{j}", *map(float, s)) for j, s in enumerate(scales)]


def _setup(count: int) -> tuple[VehicleParams, VelocityController, VehicleModel,
                                 Callable[[float], tuple[np.ndarray, np.ndarray]]]:
    """The benched loop's parameters, controller, truth plants and profile for ``count`` members."""
    params = load_vehicle(VEHICLES / "bluerov2_heavy.toml")
    model = params.model()
    gains = params.gains["transformed"]
    k_D, k_I, lam = (np.tile(np.asarray(g, float), (count, 1)) for g in (gains.k_D, gains.k_I, gains.Lambda))
    controller = batched_law_controller("transformed", params, model, k_D, k_I, lam)
    plant = truth_plants(model, _cases(count))
    nu_d = np.tile(SETPOINT[: model.n_dof], (count, 1))
    zero = np.zeros_like(nu_d)

    def profile(t: float) -> tuple[np.ndarray, np.ndarray]:
        return nu_d, zero

    return params, controller, plant, profile


def loop_rate(count: int, steps: int, rounds: int) -> tuple[float, float, bool]:
    """Best vehicle-steps per wall second and per CPU second of `simulate_loop` for ``count`` members, and
    whether every member stayed finite."""
    params, controller, plant, profile = _setup(count)
    timing = LoopTiming()
    best, best_cpu, finite = 0.0, 0.0, True
    for _ in range(rounds):
        t0, c0 = time.perf_counter(), time.process_time()
        result = simulate_loop(params, controller, plant, profile, duration_s=steps * timing.dt_s, timing=timing)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        best, best_cpu = max(best, count * steps / wall), max(best_cpu, count * steps / cpu)
        finite = finite and bool(result.stats.finite.all())
    return best, best_cpu, finite


def floor_step(count: int) -> Callable[[], None]:
    """One bare numpy step of the batch shape (6 DOF, 8 thrusters, 13 states): τ = K e, f = P τ, clamp,
    one Euler step of a linear model."""
    rng = np.random.default_rng(1)
    K, P, A, Bx = (rng.normal(size=s) * 0.01 for s in ((6, 6), (6, 8), (13, 13), (8, 13)))
    lo, hi = np.full(8, -40.0), np.full(8, 51.5)
    state = [np.zeros((count, 13))]
    nu_d = np.tile(SETPOINT, (count, 1))

    def step() -> None:
        x = state[0]
        tau = (nu_d - x[:, :6]) @ K
        f = np.minimum(np.maximum(tau @ P, lo), hi)
        state[0] = x + 0.01 * (x @ A + f @ Bx)
    return step


def floor_rate(count: int, steps: int, rounds: int) -> tuple[float, float]:
    """vehicle-steps per wall and per CPU second of `floor_step`."""
    step = floor_step(count)
    best, best_cpu = 0.0, 0.0
    for _ in range(rounds):
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            step()
        best = max(best, count * steps / (time.perf_counter() - t0))
        best_cpu = max(best_cpu, count * steps / (time.process_time() - c0))
    return best, best_cpu


ACTUATORS = sampled_loop._Actuators   # noqa: SLF001 - the loop's allocation and curves, timed as a stage
#: the loop's stages, timed where the loop calls them: (label, owner, method name)
STAGES = [
    ("truth plants' RK4 (all sub-steps)", BatchPlant, "step"),
    ("law (controller.compute)", VelocityController, "compute"),
    ("allocation + thrust curves (command)", ACTUATORS, "command"),
    ("anti-windup (controller.advance)", VelocityController, "advance"),
    ("actuators' thrust curves (force_target)", ACTUATORS, "force_target"),
    ("thrusters' wrench", ACTUATORS, "wrench_rows"),
]


@contextmanager
def _timed_stages(spent: dict[str, float]) -> Iterator[None]:
    """Adds each stage's CPU time to ``spent`` while the block runs (methods wrapped, then restored)."""
    originals = []
    for label, owner, name in STAGES:
        if not hasattr(owner, name):
            continue
        method = getattr(owner, name)
        originals.append((owner, name, method))

        def timed(*args: Any, _method: Any = method, _label: str = label, **kwargs: Any) -> Any:
            start = time.process_time()
            try:
                return _method(*args, **kwargs)
            finally:
                spent[_label] = spent.get(_label, 0.0) + time.process_time() - start
        setattr(owner, name, timed)
    try:
        yield
    finally:
        for owner, name, method in originals:
            setattr(owner, name, method)


def stage_table(count: int, steps: int, rounds: int) -> None:
    """CPU µs per period of each stage inside `simulate_loop` (best round by total CPU time)."""
    params, controller, plant, profile = _setup(count)
    timing = LoopTiming()
    best: tuple[float, dict[str, float]] | None = None
    for _ in range(rounds):
        spent: dict[str, float] = {}
        with _timed_stages(spent):
            start = time.process_time()
            simulate_loop(params, controller, plant, profile, duration_s=steps * timing.dt_s, timing=timing)
            total = time.process_time() - start
        if best is None or total < best[0]:
            best = (total, spent)
    assert best is not None
    total, spent = best
    print(f"\n| where a period goes, N = {count} (CPU µs per period, best of {rounds} × {steps} periods) | µs "
          "| share |\n|---|---|---|")
    for label, _, _ in STAGES:
        if label in spent:
            print(f"| {label} | {spent[label] / steps * 1e6:,.0f} | {spent[label] / total:.0%} |")
    rest = total - sum(spent.values())
    print(f"| the loop's own arithmetic (stats, lag, checks) | {rest / steps * 1e6:,.0f} | {rest / total:.0%} |")
    print(f"| total | {total / steps * 1e6:,.0f} | {count * steps / total / 1e3:,.0f} k vehicle-steps/CPU-s |")


def paper_rate(seconds: float) -> float:
    from gcs_bridge.paper.runs import PAPER_RUNS, simulate

    params = load_vehicle(VEHICLES / "as500.toml")
    dt = 1e-3
    t0 = time.perf_counter()
    simulate(params, PAPER_RUNS, duration_s=seconds, dt=dt)
    return len(PAPER_RUNS) * round(seconds / dt) / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--counts", default="1,10,100,1000", help="batch sizes N")
    parser.add_argument("--steps", type=int, default=200, help="control periods per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--paper-seconds", type=float, default=5.0, help="simulated seconds of the paper runs")
    parser.add_argument("--stages", action="store_true", help="print where a period's CPU time goes")
    parser.add_argument("--stage-count", type=int, default=1000, help="N for --stages")
    args = parser.parse_args()
    print("| N vehicles (BlueROV2 Heavy, simulate_loop) | vehicle-steps/s | µs per step of the batch "
          "| floor: bare numpy step, vehicle-steps/s | × floor | by CPU time: vehicle-steps/s | CPU µs per step "
          "| floor | × floor | all finite |\n|---|---|---|---|---|---|---|---|---|---|")
    best, best_cpu = 0.0, 0.0
    at_target_n: tuple[float, float] | None = None
    for count in (int(c) for c in args.counts.split(",")):
        with threadpool_limits(limits=1, user_api="blas"):
            rate, rate_cpu, finite = loop_rate(count, args.steps, args.rounds)
            floor, floor_cpu = floor_rate(count, args.steps, args.rounds)
        best, best_cpu = max(best, rate), max(best_cpu, rate_cpu)
        if count == TARGET_N:
            at_target_n = (rate_cpu, floor_cpu)
        print(f"| {count} | {rate:,.0f} | {count / rate * 1e6:,.0f} | {floor:,.0f} | {floor / rate:.1f} "
              f"| {rate_cpu:,.0f} | {count / rate_cpu * 1e6:,.0f} | {floor_cpu:,.0f} | {floor_cpu / rate_cpu:.1f} "
              f"| {'yes' if finite else 'NO'} |")
    if args.paper_seconds > 0:
        rate = paper_rate(args.paper_seconds)
        print(f"| paper: 8 runs batched (AS500, 1 kHz, {args.paper_seconds:g} s) | {rate:,.0f} "
              f"| {8 / rate * 1e6:,.0f} | — | — | — | — | — | — | — |")
    if args.stages:
        with threadpool_limits(limits=1, user_api="blas"):
            stage_table(args.stage_count, args.steps, args.rounds)
    print(f"\nbest by wall clock: {best:,.0f} vehicle-steps/s, by CPU time {best_cpu:,.0f}; target ≥ {TARGET:,} "
          f"by CPU time at N = {TARGET_N}")
    row = f"batched simulation, N = {TARGET_N}"
    if at_target_n is None:
        report_target(row, "—", "—", "≥ 200 k vehicle-steps/s", met=None)
    else:
        rate_cpu, floor_cpu = at_target_n
        report_target(row, f"{rate_cpu / 1e3:.0f} k vehicle-steps/CPU-s ({floor_cpu / rate_cpu:.1f}× the floor)",
                      f"bare numpy step {floor_cpu / 1e3:,.0f} k vehicle-steps/CPU-s", "≥ 200 k vehicle-steps/s",
                      met=rate_cpu >= TARGET)


if __name__ == "__main__":
    main()
