"""The real chain: `sim-vehicle` whose truth differs from the nominal file (damping × 1.5, added mass
× 0.7 via --set) with telemetry noise, `gcs-bridge run --log`, and `gcs-bridge excite` as the GCS; then
`gcs-bridge identify` on the bridge's log recovers every diagonal added-mass and damping term."""

from __future__ import annotations

import pytest

from gcs_bridge.model import load_vehicle
from tests.identification_flight import BLUEROV, identified_file, perturbed_flight
from tests.test_identification import truth_value


@pytest.mark.identification_chain
@pytest.mark.xdist_group("processes")
def test_excite_and_identify_recover_a_perturbed_simulator_through_the_real_chain(tmp_path_factory):
    flight = perturbed_flight(tmp_path_factory.mktemp("perturbed_flight"))
    assert flight.excite_code == 0, flight.excite_stderr
    assert "programme complete; disarmed" in flight.excite_stderr and not flight.stopped_early
    base, truth = load_vehicle(BLUEROV), flight.truth
    identified = load_vehicle(identified_file(flight))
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
    report = (flight.directory / "identified_identification" / "report.md").read_text()
    assert "Validation on held-out data" in report
    assert (flight.directory / "identified_identification" / "validation.png").stat().st_size > 10_000
