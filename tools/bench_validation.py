"""Identification's held-out validation, per stretch against batched: `validate` (all stretches as members
of one `BatchPlant`, through `velocity_step`) beside the loop it replaced (one `simulate_velocity` per
stretch), on the identification tests' in-memory flight (tests/test_identification.py: BlueROV2 Heavy,
truth damping × 1.5 and added mass × 0.7, 25 Hz, the same seed).

Two validations: the flight's held-out part as `identify` validates it (the last 11 %), and the whole
flight cut into unequal windows given as separate logs (as several ``--validate`` logs would be). Both
paths run interleaved in one process, `rounds` times each; the table gives the medians of CPU time
(`time.process_time`) and wall time per `validate` call, base-file and identified model each. Prints
markdown.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
import tomllib
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gcs_bridge.identification.estimator import identify, segments_of  # noqa: E402
from gcs_bridge.identification.flight_log import FlightLog  # noqa: E402
from gcs_bridge.identification.validation import (  # noqa: E402
    validate,
)
from gcs_bridge.identification.vehicle_toml import identified_vehicle_text  # noqa: E402
from gcs_bridge.model import VehicleModel, load_vehicle  # noqa: E402
from gcs_bridge.model.vehicle_file import parse_vehicle  # noqa: E402
from tests.test_identification import BLUEROV, held_out_part, perturbed_truth, reference_flight  # noqa: E402

MIN_LENGTH_S = 2.0                      # as `gcs-bridge identify` validates
WINDOWS = [(0, 80), (80, 230), (230, 330), (330, 530), (530, 610), (610, 860), (860, 1000)]


def timed(fn: Callable[[], object], rounds: int, other: Callable[[], object]) -> tuple[list[float], list[float],
                                                                                     list[float], list[float]]:
    """CPU and wall seconds of ``fn`` and ``other``, alternated ``rounds`` times."""
    cpu_a, wall_a, cpu_b, wall_b = [], [], [], []
    for _ in range(rounds):
        for f, cpu, wall in ((fn, cpu_a, wall_a), (other, cpu_b, wall_b)):
            c0, w0 = time.process_time(), time.perf_counter()
            f()
            cpu.append(time.process_time() - c0)
            wall.append(time.perf_counter() - w0)
    return cpu_a, wall_a, cpu_b, wall_b


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=15)
    args = parser.parse_args()
    base = load_vehicle(BLUEROV)
    flight = reference_flight(base, load_vehicle(BLUEROV, perturbed_truth(base)))
    estimation, held = held_out_part(flight)
    result = identify(base, [estimation])
    identified = parse_vehicle(tomllib.loads(identified_vehicle_text(BLUEROV.read_text(), result, ["memory.csv"])))
    models = {"base file": base.model(), "identified": identified.model()}
    windows = [flight.window(a, b, f"window {a}-{b}") for a, b in WINDOWS if b <= len(flight)]
    validations = {"held-out part": [held], "unequal windows": windows}
    load = os.getloadavg()
    print(f"load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; {args.rounds} rounds, medians per "
          "`validate` call\n")
    print("| validation | stretches (samples) | model | per stretch CPU / wall ms | batched CPU / wall ms | "
          "CPU ratio |")
    print("|---|---|---|---|---|---|")
    for label, logs in validations.items():
        segments, _ = segments_of(logs, MIN_LENGTH_S)
        lengths = [len(s.t_s) for s in segments]
        shape = f"{len(lengths)} ({sum(lengths)}: {min(lengths)}–{max(lengths)})"
        for name, model in models.items():
            def before(model: VehicleModel = model, logs: list[FlightLog] = logs) -> object:
                return validate(model, logs, result.actuator, MIN_LENGTH_S, batched=False)

            def after(model: VehicleModel = model, logs: list[FlightLog] = logs) -> object:
                return validate(model, logs, result.actuator, MIN_LENGTH_S)

            before(), after()
            cpu_b, wall_b, cpu_a, wall_a = timed(before, args.rounds, after)
            cb, wb = statistics.median(cpu_b) * 1e3, statistics.median(wall_b) * 1e3
            ca, wa = statistics.median(cpu_a) * 1e3, statistics.median(wall_a) * 1e3
            print(f"| {label} | {shape} | {name} | {cb:.1f} / {wb:.1f} | {ca:.1f} / {wa:.1f} | {cb / ca:.2f}× |")
    load = os.getloadavg()
    print(f"\nload average after {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")


if __name__ == "__main__":
    main()
