"""Batched simulation: vehicle-steps per second of `gcs_bridge.tuning.sampled_loop.simulate_loop` (N
vehicles vectorised along the leading axis) for N = 1 … 1000, and of the paper's batched runs.

    python tools/bench_batched.py [--counts 1,10,100,1000] [--steps 200] [--rounds 3]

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
Target (issue 12): ≥ 200,000 vehicle-steps/s.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from gcs_bridge.model import load_vehicle  # noqa: E402
from gcs_bridge.tuning.sampled_loop import (  # noqa: E402
    LoopTiming,
    PlantCase,
    batched_law_controller,
    simulate_loop,
    truth_plants,
)

VEHICLES = ROOT / "configs" / "vehicles"
SETPOINT = np.array([0.3, 0.1, 0.0, 0.0, 0.0, 0.1])
TARGET = 200_000


def _cases(count: int, seed: int = 0) -> list[PlantCase]:
    rng = np.random.default_rng(seed)
    scales = rng.uniform(0.8, 1.2, size=(count, 3))
    return [PlantCase(f"case{j}", *map(float, s)) for j, s in enumerate(scales)]


def loop_rate(count: int, steps: int, rounds: int) -> tuple[float, float, bool]:
    """Best vehicle-steps per wall second and per CPU second of `simulate_loop` for ``count`` members, and
    whether every member stayed finite."""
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

    timing = LoopTiming()
    best, best_cpu, finite = 0.0, 0.0, True
    for _ in range(rounds):
        t0, c0 = time.perf_counter(), time.process_time()
        result = simulate_loop(params, controller, plant, profile, duration_s=steps * timing.dt_s, timing=timing)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        best, best_cpu = max(best, count * steps / wall), max(best_cpu, count * steps / cpu)
        finite = finite and bool(result.stats.finite.all())
    return best, best_cpu, finite


def floor_rate(count: int, steps: int, rounds: int) -> tuple[float, float]:
    """vehicle-steps per wall and per CPU second of a bare numpy step of the same batch shape (6 DOF,
    8 thrusters, 13 states)."""
    rng = np.random.default_rng(1)
    K, P, A, Bx = (rng.normal(size=s) * 0.01 for s in ((6, 6), (6, 8), (13, 13), (8, 13)))
    lo, hi = np.full(8, -40.0), np.full(8, 51.5)
    x = np.zeros((count, 13))
    nu_d = np.tile(SETPOINT, (count, 1))
    best, best_cpu = 0.0, 0.0
    for _ in range(rounds):
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            tau = (nu_d - x[:, :6]) @ K
            f = np.minimum(np.maximum(tau @ P, lo), hi)
            x = x + 0.01 * (x @ A + f @ Bx)
        best = max(best, count * steps / (time.perf_counter() - t0))
        best_cpu = max(best_cpu, count * steps / (time.process_time() - c0))
    return best, best_cpu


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
    args = parser.parse_args()
    print("| N vehicles (BlueROV2 Heavy, simulate_loop) | vehicle-steps/s | µs per step of the batch "
          "| floor: bare numpy step, vehicle-steps/s | × floor | by CPU time: vehicle-steps/s | CPU µs per step "
          "| floor | × floor | all finite |\n|---|---|---|---|---|---|---|---|---|---|")
    best, best_cpu = 0.0, 0.0
    for count in (int(c) for c in args.counts.split(",")):
        with threadpool_limits(limits=1, user_api="blas"):
            rate, rate_cpu, finite = loop_rate(count, args.steps, args.rounds)
            floor, floor_cpu = floor_rate(count, args.steps, args.rounds)
        best, best_cpu = max(best, rate), max(best_cpu, rate_cpu)
        print(f"| {count} | {rate:,.0f} | {count / rate * 1e6:,.0f} | {floor:,.0f} | {floor / rate:.1f} "
              f"| {rate_cpu:,.0f} | {count / rate_cpu * 1e6:,.0f} | {floor_cpu:,.0f} | {floor_cpu / rate_cpu:.1f} "
              f"| {'yes' if finite else 'NO'} |")
    if args.paper_seconds > 0:
        rate = paper_rate(args.paper_seconds)
        print(f"| paper: 8 runs batched (AS500, 1 kHz, {args.paper_seconds:g} s) | {rate:,.0f} "
              f"| {8 / rate * 1e6:,.0f} | — | — | — | — | — | — | — |")
    verdict = "met" if best >= TARGET else "not met"
    print(f"\nbest by wall clock: {best:,.0f} vehicle-steps/s, by CPU time {best_cpu:,.0f}; target ≥ {TARGET:,} "
          f"— {verdict} by wall clock")


if __name__ == "__main__":
    main()
