"""The real chain: `sim-vehicle` whose truth differs from the nominal file (damping × 1.5, added mass
× 0.7 via --set) with telemetry noise, `gcs-bridge run --log`, and `gcs-bridge excite` as the GCS; then
`gcs-bridge identify` on the bridge's log recovers every diagonal added-mass and damping term."""

from __future__ import annotations

import pytest

from gcs_bridge.cli import main as gcs_bridge_main
from gcs_bridge.model import load_vehicle
from tests.conftest import VEHICLES
from tests.sitl import bridge_args, free_udp_port, processes, sim_args, start
from tests.test_identification import perturbed_truth, truth_value

BLUEROV = VEHICLES / "bluerov2_heavy.toml"
# a short programme at 25 Hz in lockstep, so the chain runs faster than real time (docs/identification.md)
EXCITE = ["--amplitude", "0.9", "--levels", "0.4,0.7,1.0", "--hold", "1.2", "--chirp", "3", "--validation", "8"]


@pytest.mark.identification_chain
@pytest.mark.xdist_group("processes")
def test_excite_and_identify_recover_a_perturbed_simulator_through_the_real_chain(tmp_path):
    base = load_vehicle(BLUEROV)
    overrides = perturbed_truth(base)
    truth = load_vehicle(BLUEROV, overrides)
    sets = [arg for key, value in overrides.items() for arg in ("--set", f"{key}={value!r}")]
    gcs_port, vehicle_port = free_udp_port(), free_udp_port()
    log = tmp_path / "flight.csv"
    sim = sim_args("bluerov2_heavy", vehicle_port, "--lockstep", "--start-when-armed", "--rate", "25",
                   "--noise", "0,0.002,0.01,0.005", "--seed", "3", *sets)
    bridge = bridge_args("bluerov2_heavy", gcs_port, vehicle_port, "--log", str(log))
    with processes(("sim", sim), ("bridge", bridge), tmp=tmp_path) as procs:
        excite = start("excite", ["-m", "gcs_bridge.cli", "excite", "--vehicle", str(BLUEROV), "--link",
                                  f"udpin:127.0.0.1:{gcs_port}", *EXCITE], tmp_path)
        try:
            code = excite.popen.wait(timeout=180)
        finally:
            excite.stop()
        running = [p.name for p in procs if p.popen.poll() is not None]
    assert code == 0, excite.stderr
    assert "programme complete; disarmed" in excite.stderr and not running
    out = tmp_path / "identified.toml"
    assert gcs_bridge_main(["identify", "--log", str(log), "--vehicle", str(BLUEROV), "--out", str(out),
                            "--holdout", "0.09"]) == 0
    identified = load_vehicle(out)
    rows = []
    for i in range(6):
        for key in (f"added_mass.a{i + 1}{i + 1}", f"damping.linear.d{i + 1}{i + 1}",
                    f"damping.quadratic.d{i + 1}{i + 1}_{'uvwpqr'[i]}"):
            true, got = truth_value(truth, key), truth_value(identified, key)
            rows.append((key, true, got))
            if true:
                assert got == pytest.approx(true, rel=0.10), rows
            else:          # zero in the truth: negligible beside the DOF's quadratic drag at the speeds flown
                speed = 0.9 * float(base.max_twist[i])
                assert abs(got) * speed <= 0.10 * float(truth.D_quadratic[i, i, i]) * speed ** 2, rows
    report = (tmp_path / "identified_identification" / "report.md").read_text()
    assert "Validation on held-out data" in report
    assert (tmp_path / "identified_identification" / "validation.png").stat().st_size > 10_000
