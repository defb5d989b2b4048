"""docs/your-own-vehicle.md, run end to end on a short budget: a simulator whose truth differs from the
nominal BlueROV2 Heavy file (added mass × 0.7, damping × 1.5, telemetry noise) flown by `gcs-bridge
excite` through `gcs-bridge run --log` (the flight of tests/identification_flight.py), `gcs-bridge
identify`, `gcs-bridge tune` on the identified file with a tiny budget, the tuned gains put into it, then
`gcs-bridge run` with the nominal and with the identified-and-tuned file flying the same held-out
setpoint profile against the same truth. The identified-and-tuned file must track it better."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_bridge.cli import main as gcs_bridge_main
from gcs_bridge.identification.flight_log import parse_flight_log
from gcs_bridge.identification.vehicle_toml import with_fragment
from gcs_bridge.model import load_vehicle
from tests.identification_flight import BLUEROV, NOISE, RATE_HZ, identified_file, perturbed_flight
from tests.sitl import free_udp_port, processes, start

# tune: the sampled loop of this SITL (lockstep: no command delay; the simulator's 50 ms thruster lag;
# excite's 25 Hz setpoints), one generation on the identified plant only, for tracking alone at the
# amplitude the profile flies. With the default weights a generation this short trades tracking for effort
# and settling, and a 6 s training profile let one seed pick gains that fit it and little else
# (docs/your-own-vehicle.md, "Tested").
TUNE = ["--law", "transformed", "--cases", "nominal", "--budget", "1", "--popsize", "1", "--duration", "12",
        "--amplitude", "1.0", "--rate", str(RATE_HZ), "--delay", "0", "--setpoint-rate", "25",
        "--w-effort", "0", "--w-chatter", "0", "--w-saturation", "0", "--w-settling", "0",
        "--seed", "0", "--no-figures", "--quiet"]
# the held-out profile: every DOF at once, a multisine with phases neither identification nor tuning saw
HELD_OUT = ["--validation-only", "--validation", "20", "--amplitude", "1.0", "--seed", "5"]


# The GCS is outside the lockstep: it answers each ODOMETRY the bridge forwards with the setpoint of that
# vehicle time, which must reach the bridge before the next step's telemetry. Paced at real time, it has
# a whole 20 ms step for that, so a flight of a file is the same flight every time (docs/your-own-vehicle.md).
PROFILE_REAL_TIME_FACTOR = 1.0


def fly_profile(vehicle_file, sets, directory) -> tuple[np.ndarray, np.ndarray]:
    """The held-out profile through sim-vehicle (the perturbed truth) and `gcs-bridge run --vehicle
    vehicle_file`, in lockstep; returns ν_d and the tracking error ν − ν_d (T, 6) of the bridge's log, from
    the first setpoint to the last.

    The simulator is paced at PROFILE_REAL_TIME_FACTOR: unpaced, the GCS's setpoints would meet the
    simulator's steps where the machine lets them, and two flights of one file would differ."""
    directory.mkdir()
    gcs_port, vehicle_port = free_udp_port(), free_udp_port()
    log = directory / "profile.csv"
    sim = ["-m", "sim_vehicle.cli", "--vehicle", str(BLUEROV), "--link", f"udpout:127.0.0.1:{vehicle_port}",
           "--lockstep", "--max-real-time-factor", str(PROFILE_REAL_TIME_FACTOR), "--start-when-armed",
           "--rate", str(RATE_HZ), "--noise", NOISE, "--seed", "11", *sets]
    bridge = ["-m", "gcs_bridge.cli", "run", "--vehicle", str(vehicle_file), "--gcs", f"udpout:127.0.0.1:{gcs_port}",
              "--vehicle-link", f"udpin:127.0.0.1:{vehicle_port}", "--log", str(log), "--telemetry-timeout", "5",
              "--setpoint-timeout", "3"]
    with processes(("sim", sim), ("bridge", bridge), tmp=directory):
        gcs = start("excite", ["-m", "gcs_bridge.cli", "excite", "--vehicle", str(BLUEROV), "--link",
                               f"udpin:127.0.0.1:{gcs_port}", "--telemetry-silence", "5", *HELD_OUT], directory)
        try:
            code = gcs.popen.wait(timeout=180)
        finally:
            gcs.stop()
    assert code == 0 and "programme complete" in gcs.stderr, gcs.stderr
    flown = parse_flight_log(log.read_text(), log.name, load_vehicle(vehicle_file).dofs)
    moving = np.any(flown.nu_d != 0.0, axis=1)
    first, last = np.flatnonzero(moving)[[0, -1]]      # from the first setpoint to the last
    nu_d = flown.nu_d[first:last + 1]
    return nu_d, flown.nu[first:last + 1] - nu_d


def normalised_rms(error: np.ndarray, max_twist: np.ndarray) -> float:
    return float(math.sqrt(np.mean((error / max_twist) ** 2)))


@pytest.mark.identification_chain
@pytest.mark.xdist_group("processes")
def test_the_identified_and_tuned_file_tracks_a_held_out_profile_better_than_the_nominal_file(tmp_path_factory,
                                                                                              tmp_path):
    flight = perturbed_flight(tmp_path_factory.mktemp("perturbed_flight"))
    assert flight.excite_code == 0, flight.excite_stderr
    identified = identified_file(flight)
    assert gcs_bridge_main(["tune", "--vehicle", str(identified), *TUNE, "--out", str(tmp_path / "tune")]) == 0
    gains = tmp_path / "tune" / "gains.toml"
    tuned = tmp_path / "tuned.toml"
    tuned.write_text(with_fragment(identified.read_text(), gains.read_text(), str(gains)))

    base = load_vehicle(BLUEROV)
    nominal_setpoints, nominal_error = fly_profile(BLUEROV, flight.sets, tmp_path / "nominal")
    tuned_setpoints, tuned_error = fly_profile(tuned, flight.sets, tmp_path / "tuned")
    rows = min(len(nominal_setpoints), len(tuned_setpoints))
    same_setpoints = float(np.mean(np.all(nominal_setpoints[:rows] == tuned_setpoints[:rows], axis=1)))
    nominal_rms = normalised_rms(nominal_error, base.max_twist)
    tuned_rms = normalised_rms(tuned_error, base.max_twist)
    per_dof = {d: (round(float(np.sqrt(np.mean(nominal_error[:, i] ** 2))), 4),
                   round(float(np.sqrt(np.mean(tuned_error[:, i] ** 2))), 4)) for i, d in enumerate(base.dofs)}
    print(f"held-out RMS |nu - nu_d| / max_twist: nominal {nominal_rms:.4f}, identified + tuned {tuned_rms:.4f} "
          f"({tuned_rms / nominal_rms - 1:+.1%}); per DOF (nominal, tuned): {per_dof}; setpoint rows the same in "
          f"both flights: {same_setpoints:.1%}")
    # flights of one file scatter by up to 3.4 % (docs/your-own-vehicle.md): the margin is three times that
    assert tuned_rms < 0.9 * nominal_rms, (nominal_rms, tuned_rms, per_dof)
