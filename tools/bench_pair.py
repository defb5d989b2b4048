"""The in-process closed loop: `gcs_bridge.testing.SystemPair` (GCS ⇄ bridge core ⇄ simulator on one
simulated clock, every message encoded to MAVLink bytes and decoded again) as a fast deterministic
runner. BlueROV2 Heavy, simulator at 100 Hz, armed in OFFBOARD, the GCS streaming a velocity setpoint at
20 Hz, so every step runs the law, the allocation and the thrust curves.

    python tools/bench_pair.py [--seconds 20] [--rounds 3] [--instructions 40]

Reports closed-loop steps per wall-clock second (best of the rounds; a round is ``--seconds`` of
simulated time), µs per step, where the time goes (cProfile's own time per part of the system, as a
share: profiling inflates every call alike, so shares are indicative), and with ``--instructions``
the callgrind instructions per step (tools/callgrind_segments.py). Target (issue 12): ≥ 15,000 steps/s.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import callgrind_segments  # noqa: E402
from bench_targets import report_target  # noqa: E402

from gcs_bridge.testing import SystemPair  # noqa: E402

SETPOINT = (0.3, 0.1, 0.0, 0.1)         # u, v, w (m/s), yaw rate (rad/s), body FRD
SETPOINT_PERIOD_S = 0.05
TARGET_STEPS_PER_S = 15_000              # issue 12
PARTS = (                                # (label, path fragments of the functions it owns), first match wins
    ("MAVLink codec (protocols/, pymavlink dialect)", ("/protocols/",)),
    ("bridge core (gcs_bridge/core)", ("/gcs_bridge/core/",)),
    ("control + allocation + model", ("/gcs_bridge/control/", "/gcs_bridge/allocation/", "/gcs_bridge/model/",
                                      "<straight-line")),
    ("simulator (sim_vehicle)", ("/sim_vehicle/",)),
    ("pair runner (gcs_bridge/testing.py)", ("/gcs_bridge/testing.py",)),
    ("numpy", ("/numpy/", "numpy.")),
)


def armed_pair() -> SystemPair:
    pair = SystemPair("bluerov2_heavy")
    pair.gcs.arm_when_ready()
    pair.run(1.0, every=stream)
    if not pair.core.armed:
        raise RuntimeError("the bridge did not arm")
    return pair


def stream(pair: SystemPair) -> None:
    pair.gcs.velocity(*SETPOINT[:3], yaw_rate=SETPOINT[3])


def steps_per_second(pair: SystemPair, seconds: float) -> float:
    first = pair.vehicle.step_index
    t0 = time.perf_counter()
    pair.run(seconds, every=stream, every_s=SETPOINT_PERIOD_S)
    return (pair.vehicle.step_index - first) / (time.perf_counter() - t0)


def shares(pair: SystemPair, seconds: float) -> list[tuple[str, float]]:
    profile = cProfile.Profile()
    profile.enable()
    pair.run(seconds, every=stream, every_s=SETPOINT_PERIOD_S)
    profile.disable()
    own: dict[str, float] = {}
    stats = pstats.Stats(profile).stats  # type: ignore[attr-defined]
    for (filename, _, name), (_, _, tottime, _, _) in stats.items():
        where = f"{filename}:{name}"
        label = next((lab for lab, keys in PARTS if any(k in where for k in keys)), "other (Python built-ins)")
        own[label] = own.get(label, 0.0) + tottime
    total = sum(own.values())
    return sorted(((label, t / total) for label, t in own.items()), key=lambda x: -x[1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per round")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--instructions", type=int, default=0, metavar="CHUNKS",
                        help="also count instructions per step under callgrind over CHUNKS setpoint periods")
    args = parser.parse_args()
    pair = armed_pair()
    steps_per_chunk = round(SETPOINT_PERIOD_S / pair.dt_s)
    counts = None
    if args.instructions:
        counts = callgrind_segments.instructions_per_call(
            {"chunk": lambda: pair.run(SETPOINT_PERIOD_S, every=stream, every_s=SETPOINT_PERIOD_S)},
            args.instructions)
    rate = max(steps_per_second(pair, args.seconds) for _ in range(args.rounds))
    twist = pair.truth_twist()
    tracking = abs(twist[0] - SETPOINT[0]) < 0.02 and abs(twist[5] - SETPOINT[3]) < 0.02
    print("| in-process closed loop (SystemPair, BlueROV2 Heavy, 100 Hz, armed, tracking) | value |\n|---|---|")
    print(f"| closed-loop steps per wall-clock second (best of {args.rounds} x {args.seconds:g} s simulated) "
          f"| {rate:,.0f} |")
    print(f"| µs per step | {1e6 / rate:.0f} |")
    if counts is not None:
        print(f"| instructions per step (callgrind) | {counts['chunk'] / steps_per_chunk:,.0f} |")
    print(f"| tracking the setpoint (u, r within 0.02 of {SETPOINT[0]}, {SETPOINT[3]}) "
          f"| {'yes' if tracking else 'NO'} |")
    print(f"| steps integrated before their answer arrived | {pair.unanswered_steps} |")
    print("\n| where the time goes (cProfile own time) | share |\n|---|---|")
    for label, share in shares(pair, min(args.seconds, 5.0)):
        print(f"| {label} | {100 * share:.0f} % |")
    instructions = "" if counts is None else f" ({counts['chunk'] / steps_per_chunk / 1e6:.2f} M instr/step)"
    report_target("in-process closed loop (SystemPair), armed", f"{rate:,.0f} steps/s{instructions}", "—",
                  "≥ 15,000 steps/s", met=rate >= TARGET_STEPS_PER_S and tracking)


if __name__ == "__main__":
    main()
