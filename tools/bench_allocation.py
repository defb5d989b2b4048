"""Micro-benchmark of gcs_bridge.allocation on a BlueROV2 Heavy-like 6x8 layout.

Each case times single calls with time.perf_counter_ns over a cycle of pre-generated inputs and reports
the median and 90th percentile in µs, against a floor measured in the same run: the median of a bare
``B_pinv @ tau`` numpy matrix-vector product (the least any pinv-based allocation can cost here).
The cases are run in several interleaved rounds and each row reports the round with the lowest median:
on a shared (virtual) machine a slow round is someone else's load, not the code's.

    python tools/bench_allocation.py [repeats]
"""

from __future__ import annotations

import sys
import time

import numpy as np
from scipy.optimize import lsq_linear

from gcs_bridge.allocation import (
    PseudoInverseAllocator,
    ThrustCurve,
    ThrustCurveSet,
    ThrusterAllocator,
    effectiveness_matrix,
)

_H = np.sqrt(0.5)
POSITIONS = [
    (0.156, -0.111, 0.085), (0.156, 0.111, 0.085), (-0.156, -0.111, 0.085), (-0.156, 0.111, 0.085),
    (0.12, -0.218, 0.0), (0.12, 0.218, 0.0), (-0.12, -0.218, 0.0), (-0.12, 0.218, 0.0),
]
AXES = [(_H, -_H, 0), (_H, _H, 0), (_H, _H, 0), (_H, -_H, 0), (0, 0, 1), (0, 0, -1), (0, 0, -1), (0, 0, 1)]
F_MIN, F_MAX = np.full(8, -40.0), np.full(8, 51.5)
GROUPS = ((2, 3, 4), (0, 1, 5))
T200 = ThrustCurve.from_table([-1.0, -0.5, -0.1, 0.1, 0.5, 1.0], [-40.0, -12.0, 0.0, 0.0, 15.0, 51.5])


def _time_us(fn, inputs, repeats: int) -> np.ndarray:
    for x in inputs[:50]:  # warm-up
        fn(x)
    out = np.empty(repeats)
    clock = time.perf_counter_ns
    k = len(inputs)
    for i in range(repeats):
        x = inputs[i % k]
        t0 = clock()
        fn(x)
        out[i] = clock() - t0
    return out / 1e3


def _inputs(alloc: ThrusterAllocator, saturated: bool, count: int = 64, seed: int = 0) -> list[np.ndarray]:
    """Random requests that do (or do not) leave the fast path."""
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        tau = rng.normal(size=6) * ([150, 150, 150, 20, 20, 5] if saturated else [20, 20, 20, 2, 2, 0.5])
        if saturated == bool(alloc.allocate(tau).saturated.any()):
            out.append(tau)
    return out


def measure(repeats: int = 20000, rounds: int = 5) -> list[dict]:
    """Time the allocation cases; returns dicts with name, median_us, p90_us, floor_us, ratio, repeats
    (calls per case over all rounds)."""
    B = effectiveness_matrix(POSITIONS, AXES)
    ours = ThrusterAllocator(B, F_MIN, F_MAX, priority_groups=GROUPS)
    base = PseudoInverseAllocator(B, F_MIN, F_MAX)
    fast, sat = _inputs(ours, False), _inputs(ours, True)
    fast_l, sat_l = [t.tolist() for t in fast], [t.tolist() for t in sat]
    P = np.linalg.pinv(B)
    curves = ThrustCurveSet([T200] * 8)
    mixed = [T200, ThrustCurve.from_table([-1, 0, 1], [-30.0, 0, 30.0])] * 4
    mixed_set = ThrustCurveSet(mixed)
    forces = [ours.allocate(t).forces_N for t in sat]

    def loop_curves(f):
        return np.array([c.command_from_force(x) for c, x in zip(mixed, f, strict=True)])

    cases = [
        ("6x8 fast path (in bounds)", ours.allocate, fast, repeats),
        ("6x8 saturated, 2 priority groups", ours.allocate, sat, repeats),
        ("6x8 fast path, scalar (allocate_lists)", ours.allocate_lists, fast_l, repeats),
        ("6x8 saturated, scalar (allocate_lists)", ours.allocate_lists, sat_l, repeats),
        ("pinv + clip baseline (saturated)", base.allocate, sat, repeats),
        ("lsq_linear reference (saturated)",
         lambda t: lsq_linear(B, t, bounds=(F_MIN, F_MAX), method="bvls"), sat, max(50, repeats // 100)),
        ("8 curves, one shared: ThrustCurveSet", curves.command_from_force, forces, repeats),
        ("8 curves, 2 kinds: ThrustCurveSet", mixed_set.command_from_force, forces, repeats),
        ("8 curves, 2 kinds: per-curve loop", loop_curves, forces, repeats // 4),
    ]
    best: dict[str, tuple[float, float]] = {}
    floor = np.inf
    for _ in range(rounds):
        floor = min(floor, float(np.median(_time_us(lambda t: P @ t, fast, repeats // rounds))))
        for name, fn, inputs, n in cases:
            t = _time_us(fn, inputs, max(n // rounds, 10))
            stats = (float(np.median(t)), float(np.percentile(t, 90)))
            best[name] = min(best.get(name, stats), stats)
    return [{"name": name, "median_us": best[name][0], "p90_us": best[name][1], "floor_us": floor,
             "ratio": best[name][0] / floor, "repeats": n} for name, _, _, n in cases]


def main(argv: list[str]) -> None:
    rows = measure(int(argv[0]) if argv else 20000)
    print(f"floor (bare B_pinv @ tau): {rows[0]['floor_us']:.2f} µs")
    print(f"{'case':<40} {'median µs':>10} {'p90 µs':>9} {'x floor':>8}")
    for r in rows:
        print(f"{r['name']:<40} {r['median_us']:>10.2f} {r['p90_us']:>9.2f} {r['ratio']:>8.1f}")


if __name__ == "__main__":
    main(sys.argv[1:])
