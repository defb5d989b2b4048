"""One control step of the bridge (law (11) + 6x8 saturation-aware allocation + thrust curves, BlueROV2
Heavy), part by part, against a bare numpy floor measured in the same run.

    python tools/bench_control.py [--calls 10000] [--rounds 5] [--instructions 2000]

Each row times single calls with time.perf_counter_ns and reports the median of the round with the
lowest median (rounds are interleaved over all rows, so a busy moment of the shared machine hits every
row alike) and that round's 90th percentile. The floor is a bare numpy P-controller step of the same
shape: τ = M K_p e + C ν, f = B⁺τ, clamp, finite check. "in bounds" needs no thruster at a bound;
"saturated" sends a request the thrusters cannot make (two priority groups, greedy redistribution).
``--instructions N`` adds instructions per call counted by callgrind over N calls
(tools/callgrind_segments.py), which the load of a shared machine does not move. The issue's targets
(TARGET lines, tools/bench_targets.py) are judged on the instruction ratios when they are counted, on the
medians otherwise.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import callgrind_segments  # noqa: E402
from bench_targets import report_target  # noqa: E402

from gcs_bridge.core.actuation import ActuationChain  # noqa: E402
from gcs_bridge.core.assembly import build_vehicle  # noqa: E402
from gcs_bridge.core.telemetry import TelemetrySample  # noqa: E402
from gcs_bridge.model import load_vehicle  # noqa: E402
from gcs_bridge.model.kinematics import rotation_zyx  # noqa: E402

VEHICLES = ROOT / "configs" / "vehicles"
DT_S = 0.01


def _samples_us(fn: Callable[[], object], calls: int) -> np.ndarray:
    clock = time.perf_counter_ns
    out = np.empty(calls)
    for i in range(calls):
        t0 = clock()
        fn()
        out[i] = clock() - t0
    return out / 1e3


def best_medians(cases: dict[str, Callable[[], object]], calls: int, rounds: int) -> dict[str, tuple[float, float]]:
    """name -> (median µs, p90 µs) of the round with the lowest median; rounds interleaved over the cases."""
    best: dict[str, tuple[float, float]] = {}
    for fn in cases.values():                     # warm-up (caches, lazily built tables)
        _samples_us(fn, 50)
    for _ in range(rounds):
        for name, fn in cases.items():
            t = _samples_us(fn, calls)
            stats = (float(np.median(t)), float(np.percentile(t, 90)))
            if name not in best or stats[0] < best[name][0]:
                best[name] = stats
    return best


def cases() -> tuple[dict[str, Callable[[], object]], list[str]]:
    """The timed calls (floor first) and the row order for the report."""
    setup = build_vehicle(load_vehicle(VEHICLES / "bluerov2_heavy.toml"))
    ctl, alloc, curves, model = setup.controller(), setup.actuation.allocator, setup.actuation.curves, setup.model
    assert curves is not None and setup.actuation.B is not None
    R_NB = rotation_zyx(0.05, 0.02, 0.3)
    nu = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.05])
    setpoints = {"in bounds": np.array([0.3, 0.1, 0.0, 0.0, 0.0, 0.1]),
                 "saturated": np.array([2.0, 1.5, 1.0, 0.0, 0.0, 1.0])}
    M, P = model.M, np.linalg.pinv(setup.actuation.B)
    K = np.full(6, 3.0)
    C = model.coriolis(nu)
    lo, hi = np.full(8, -40.0), np.full(8, 51.5)
    e = setpoints["in bounds"] - nu

    def floor() -> None:
        tau = M @ (K * e) + C @ nu
        u = np.minimum(np.maximum(P @ tau, lo), hi)
        bool(np.isfinite(u).all())

    sample = TelemetrySample(1_000_000, nu, R_NB, 0.0, R_NB @ nu[:3], None)
    timed: dict[str, Callable[[], object]] = {"floor: bare numpy P step + pinv + clamp": floor}
    order = []
    for label, nu_d in setpoints.items():
        # a state one period into the run (setpoint filter primed), as the bridge steps it
        state = ctl.initial_state()
        first = ctl.compute(state, nu, R_NB, nu_d, None, DT_S)
        state = ctl.advance(state, first, alloc.allocate(first.law.tau).wrench_unallocated, DT_S)
        step = ctl.compute(state, nu, R_NB, nu_d, None, DT_S)
        result = alloc.allocate(step.law.tau)
        z_dot = (nu_d - nu) * state.integrating
        assert bool(result.saturated.any()) == (label == "saturated"), label

        def full(state=state, nu_d=nu_d) -> None:
            s = ctl.compute(state, nu, R_NB, nu_d, None, DT_S)
            r = alloc.allocate(s.law.tau)
            ctl.advance(state, s, r.wrench_unallocated, DT_S)

        def full_curves(state=state, nu_d=nu_d) -> None:
            s = ctl.compute(state, nu, R_NB, nu_d, None, DT_S)
            r = alloc.allocate(s.law.tau)
            curves.command_from_force(r.forces_N)
            ctl.advance(state, s, r.wrench_unallocated, DT_S)

        fused = ActuationChain(setup.params, setup.actuation, ctl)
        separate = ActuationChain(setup.params, setup.actuation, ctl, fused=False)

        def chain_step(chain: ActuationChain, state=state, nu_d=nu_d) -> None:
            chain.controller_state = state      # the same state every call (read back out of numpy each time)
            chain.step(ctl, sample, nu_d, None, DT_S)

        forces = fused.step(ctl, sample, nu_d, None, DT_S).allocation.forces_N.tolist()
        channels_of = fused._channels_of  # noqa: SLF001  (the curves and channels inside the fused step)
        assert channels_of is not None
        parts: dict[str, Callable[[], object]] = {
            f"control step, {label}, fused (ActuationChain.step: law + allocation + curves + channels)":
                lambda chain=fused, step=chain_step: step(chain),
            f"  {label}: thrust curves + channels inside the fused step":
                lambda f=forces, channels_of=channels_of: channels_of(f),
            f"control step, {label}, separate calls (ActuationChain fused=False)":
                lambda chain=separate, step=chain_step: step(chain),
            f"control step, {label} (law + allocation)": full,
            f"control step, {label}, + thrust curves": full_curves,
            f"  {label}: controller.compute": lambda state=state, nu_d=nu_d: ctl.compute(state, nu, R_NB, nu_d, None,
                                                                                        DT_S),
            f"  {label}:   of which law.wrench": lambda state=state, nu_d=nu_d, st=step, z_dot=z_dot: ctl.law.wrench(
                nu, R_NB, nu_d, st.nu_d_dot, state.z, z_dot),
            f"  {label}: allocator.allocate": lambda tau=step.law.tau: alloc.allocate(tau),
            f"  {label}: controller.advance": lambda state=state, st=step, r=result: ctl.advance(
                state, st, r.wrench_unallocated, DT_S),
            f"  {label}: thrust curves (8 thrusters)": lambda f=result.forces_N: curves.command_from_force(f),
        }
        timed.update(parts)
        order += list(parts)
    return timed, order


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=10000, help="calls per row per round")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--instructions", type=int, default=0, metavar="CALLS",
                        help="also count instructions per call under callgrind over CALLS calls")
    args = parser.parse_args()
    timed, order = cases()
    report_targets(*report(timed, order, args.calls, args.rounds, args.instructions))


TARGETS = (  # issue 12's rows: (row, the case measured, the target ratio to the floor)
    ("control step, in bounds (ActuationChain.step)",
     "control step, in bounds, fused (ActuationChain.step: law + allocation + curves + channels)", 3.0),
    ("control step, saturated (ActuationChain.step)",
     "control step, saturated, fused (ActuationChain.step: law + allocation + curves + channels)", 6.0),
)
CURVES_TARGET_US = 3.0
#: the floor's median on the quiet machine of issue 12's table, against which its +3 µs was set: on a
#: loaded machine the curves' cost is judged as the same fraction of the floor measured in the run
ISSUE_FLOOR_US = 4.7
CURVES_CASE = "  in bounds: thrust curves + channels inside the fused step"


def report_targets(stats: dict[str, tuple[float, float]], counts: dict[str, float] | None, floor_name: str) -> None:
    """One TARGET line per row of the issue's table this bench measures."""
    for row, case, target in TARGETS:
        if counts is not None:
            ratio = counts[case] / counts[floor_name]
            measured = f"{ratio:.1f}× ({counts[case] / 1e3:.0f} k instr)"
            floor = f"{counts[floor_name] / 1e3:.0f} k instr"
        else:
            ratio = stats[case][0] / stats[floor_name][0]
            measured, floor = f"{ratio:.1f}× median ({stats[case][0]:.1f} µs)", f"{stats[floor_name][0]:.1f} µs"
        report_target(row, measured, floor, f"≤ {target:.0f}×", met=ratio <= target)
    curves_us, floor_us = stats[CURVES_CASE][0], stats[floor_name][0]
    measured = f"+{curves_us:.1f} µs median = {curves_us / floor_us:.2f}× floor" + (
        f" ({counts[CURVES_CASE] / 1e3:.0f} k instr)" if counts else "")
    limit = CURVES_TARGET_US / ISSUE_FLOOR_US
    report_target("thrust curves, extra cost", measured, f"{floor_us:.1f} µs median (issue: {ISSUE_FLOOR_US} µs)",
                  f"≤ +{CURVES_TARGET_US:.0f} µs = {limit:.2f}× floor", met=curves_us <= CURVES_TARGET_US
                  or curves_us / floor_us <= limit)


def report(timed: dict[str, Callable[[], object]], order: list[str], calls: int, rounds: int,
           instruction_calls: int) -> tuple[dict[str, tuple[float, float]], dict[str, float] | None, str]:
    """Print the markdown table: medians, p90, ratio to the floor (the first case), and with
    ``instruction_calls`` the callgrind counts and their ratio. Returns (medians, counts, floor case)."""
    counts = callgrind_segments.instructions_per_call(timed, instruction_calls) if instruction_calls else None
    stats = best_medians(timed, calls, rounds)
    floor_name = next(iter(timed))
    floor = stats[floor_name][0]
    head = "| case | median µs | p90 µs | × floor |"
    if counts is not None:
        head += " instructions | × floor |"
    print(head + "\n|" + "---|" * head.count(" |"))
    for name in [*order, floor_name]:
        med, p90 = stats[name]
        row = f"| {name} | {med:.1f} | {p90:.1f} | {med / floor:.1f} |"
        if counts is not None:
            row += f" {counts[name]:,.0f} | {counts[name] / counts[floor_name]:.1f} |"
        print(row)
    if instruction_calls and counts is None:
        print("\n(valgrind is not installed: no instruction counts)")
    print()
    return stats, counts, floor_name


if __name__ == "__main__":
    main()
