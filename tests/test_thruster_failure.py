"""Each of the BlueROV2 Heavy's 8 thrusters failed in turn mid-run (the simulator zeroes it, the bridge
is told through the THR_FAILED parameter): re-allocation keeps 6-DOF tracking within 3x the nominal
RMS error. In memory (`gcs_bridge.testing.SystemPair`): the same MAVLink bytes as over UDP, the
simulator's clock instead of the wall clock."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_bridge.testing import SystemPair
from protocols.mavlink import events as ev
from sim_vehicle.config import SimConfig, ThrusterFailure

SETPOINT = (0.25, 0.1, 0.1, 0.15)        # u, v, w, r  (p = q = 0 held)
FAIL_AT_S, SETTLE_S, END_S = 4.0, 4.0, 14.0      # RMS over the 6 s after settling (ODOMETRY at 33-50 Hz)
TARGET = np.array([SETPOINT[0], SETPOINT[1], SETPOINT[2], 0.0, 0.0, SETPOINT[3]])


def _errors(pair: SystemPair, t0: float, t1: float) -> list[np.ndarray]:
    """ODOMETRY as the GCS saw it minus the target, for simulation times in (t0, t1)."""
    return [np.array([*o.velocity_m_s, *o.angular_velocity_rad_s]) - TARGET
            for o in pair.gcs.of_type(ev.Odometry) if t0 < o.time_usec / 1e6 < t1]


def _run(failed: int | None) -> tuple[float, SystemPair]:
    failures = (ThrusterFailure(failed, FAIL_AT_S),) if failed is not None else ()
    pair = SystemPair("bluerov2_heavy", sim=SimConfig(rate_hz=100, failures=failures))
    pair.gcs.arm_when_ready()
    armed_at = pair.vehicle.t_s            # failure times are simulation times, as with --start-when-armed
    pair.run(FAIL_AT_S - armed_at, every=lambda p: p.gcs.velocity(*SETPOINT))
    if failed is not None:
        pair.gcs.param_set("THR_FAILED", float(1 << failed))
    pair.run(END_S - pair.vehicle.t_s, every=lambda p: p.gcs.velocity(*SETPOINT))
    errors = _errors(pair, FAIL_AT_S + SETTLE_S, END_S + 1.0)
    assert len(errors) >= 150
    assert pair.unanswered_steps == 0
    return float(np.sqrt(np.mean(np.square(errors)))), pair


@pytest.fixture(scope="module")
def nominal() -> float:
    rms, _ = _run(None)
    return rms


@pytest.mark.parametrize("failed", range(8), ids=[f"T{i + 1}" for i in range(8)])
def test_each_single_thruster_failure_is_allocated_around(failed, nominal):
    rms, pair = _run(failed)
    print(f"nominal RMS {nominal:.5f}; T{failed + 1} failed: {rms:.5f}")
    assert any("thrusters out" in t for t in pair.gcs.texts())
    echo = [e for e in pair.gcs.of_type(ev.ParamValue) if e.param_id == "THR_FAILED"]
    assert echo and echo[-1].value == float(1 << failed)
    # the failed thruster gives nothing in the simulator, and the bridge no longer commands it
    assert pair.last_record is not None and pair.last_record.output.forces_N[failed] == 0.0
    assert not pair.bridge_view().healthy[failed] and pair.bridge_view().healthy.sum() == 7
    # the failure was felt (a transient of centimetres per second) ...
    assert max(np.abs(e).max() for e in _errors(pair, FAIL_AT_S, FAIL_AT_S + 1.0)) > 0.01
    # ... and allocated around: the nominal error is numerical noise (~1e-5 m/s without sensor noise);
    # 3x is taken of a 5 mm/s floor (2 % of the setpoint), and in memory it settles far below 1 mm/s
    assert rms <= 3.0 * max(nominal, 0.005), (nominal, rms)
    assert rms < 1e-3, rms
