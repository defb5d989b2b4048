"""One excitation flight through the real processes, shared by the tests that need it.

`sim-vehicle` flies a truth that differs from the nominal BlueROV2 Heavy file (every added-mass entry
× 0.7, every damping entry × 1.5, via --set) with telemetry noise, in lockstep at 50 Hz; `gcs-bridge run
--log` is the bridge; `gcs-bridge excite` is the GCS. tests/test_identification_chain.py checks what
`identify` recovers from the log, tests/test_walkthrough.py carries on from it to tune and run. The
flight is made once per test process (both tests are in the xdist group "processes", so one worker runs
them) and its directory kept for the tests that follow.

The programme is sized for the 10 % bound, not for speed: at 25 Hz with 1.2 s holds the linear surge
damping d11 scattered with a standard deviation of 8.8 % over noise seeds (the velocity noise seen
through the quadratic drag's slope; docs/identification.md), at 50 Hz with 2 s holds by 2 %.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from gcs_bridge.model import VehicleParams, load_vehicle
from tests.conftest import VEHICLES
from tests.sitl import bridge_args, free_udp_port, processes, sim_args, start
from tests.test_identification import perturbed_truth

BLUEROV = VEHICLES / "bluerov2_heavy.toml"
RATE_HZ = 50
NOISE = "0,0.002,0.01,0.005"          # position, attitude (rad), velocity (m/s), rate (rad/s)
EXCITE = ["--amplitude", "0.9", "--levels", "0.4,0.7,1.0", "--hold", "2", "--chirp", "3", "--validation", "8"]
HOLDOUT = "0.09"                      # the validation manoeuvre: the last ~9 % of this programme


@dataclass(frozen=True)
class Flight:
    directory: Path
    log: Path
    truth: VehicleParams
    sets: tuple[str, ...]             # the --set arguments that made the simulator's truth
    excite_code: int
    excite_stderr: str
    stopped_early: tuple[str, ...]    # processes that had exited before the flight ended
    wall_s: float


_flights: dict[Path, Flight] = {}


def truth_sets(base: VehicleParams) -> tuple[dict[str, float], tuple[str, ...]]:
    overrides = perturbed_truth(base)
    return overrides, tuple(arg for key, value in overrides.items() for arg in ("--set", f"{key}={value!r}"))


def perturbed_flight(directory: Path) -> Flight:
    """The flight, flown into ``directory`` on the first call in this process and returned as it was after."""
    if _flights:
        return next(iter(_flights.values()))
    base = load_vehicle(BLUEROV)
    overrides, sets = truth_sets(base)
    gcs_port, vehicle_port = free_udp_port(), free_udp_port()
    log = directory / "flight.csv"
    sim = sim_args("bluerov2_heavy", vehicle_port, "--lockstep", "--start-when-armed", "--rate", str(RATE_HZ),
                   "--noise", NOISE, "--seed", "3", *sets)
    # a lockstep simulator starved of CPU on a loaded machine can be silent for longer than the 0.3 s default
    bridge = bridge_args("bluerov2_heavy", gcs_port, vehicle_port, "--log", str(log), "--telemetry-timeout", "5",
                         "--setpoint-timeout", "3")
    started = time.monotonic()
    with processes(("sim", sim), ("bridge", bridge), tmp=directory) as procs:
        excite = start("excite", ["-m", "gcs_bridge.cli", "excite", "--vehicle", str(BLUEROV), "--link",
                                  f"udpin:127.0.0.1:{gcs_port}", "--telemetry-silence", "5", *EXCITE], directory)
        try:
            code = excite.popen.wait(timeout=300)
        finally:
            excite.stop()
        stopped = tuple(p.name for p in procs if p.popen.poll() is not None)
    flight = Flight(directory, log, load_vehicle(BLUEROV, overrides), sets, code, excite.stderr, stopped,
                    time.monotonic() - started)
    _flights[directory] = flight
    return flight


def identified_file(flight: Flight) -> Path:
    """`gcs-bridge identify` on the flight's log (once; the file is kept in the flight's directory)."""
    from gcs_bridge.cli import main as gcs_bridge_main

    out = flight.directory / "identified.toml"
    if not out.exists():
        code = gcs_bridge_main(["identify", "--log", str(flight.log), "--vehicle", str(BLUEROV), "--out", str(out),
                                "--holdout", HOLDOUT])
        assert code == 0, "gcs-bridge identify failed"
    return out


__all__ = ["BLUEROV", "EXCITE", "HOLDOUT", "NOISE", "RATE_HZ", "Flight", "identified_file", "perturbed_flight",
           "truth_sets"]
