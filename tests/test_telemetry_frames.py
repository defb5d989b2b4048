"""The simulator's telemetry frames (`sim_vehicle.telemetry_frames.TelemetryEncoder`, what the node and the
in-memory pair send) are pymavlink's bytes for the events of `SimulatedVehicle.telemetry`: random states,
with and without noise, zero fields trimmed, heartbeats armed and disarmed, the sequence number wrapping."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_bridge.model import load_vehicle
from gcs_bridge.model.plant import initial_state
from protocols.mavlink import events as ev
from protocols.mavlink.codec import MavlinkCodec
from sim_vehicle.config import SensorNoise, SimConfig
from sim_vehicle.simulator import SimulatedVehicle
from sim_vehicle.telemetry import heartbeat, measured_values, odometry_of
from sim_vehicle.telemetry_frames import TelemetryEncoder
from tests.conftest import VEHICLES

NOISY = SensorNoise(0.01, 0.002, 0.01, 0.003)


def _pymavlink(system_id: int, component_id: int) -> MavlinkCodec:
    return MavlinkCodec(system_id, component_id, fast_path=False)    # every frame through pymavlink


@pytest.mark.parametrize("noise", [SensorNoise(), NOISY], ids=["exact", "noisy"])
@pytest.mark.parametrize("name", ["bluerov2_heavy", "as500"])
def test_each_step_datagram_is_pymavlinks_encoding_of_the_steps_events(name, noise):
    params = load_vehicle(VEHICLES / f"{name}.toml")
    config = SimConfig(noise=noise, seed=5, heartbeat_rate_hz=20.0)
    rng = np.random.default_rng(2)
    vehicle = SimulatedVehicle(params, config, initial_state((1.0, -2.0, 0.5), (0.2, -0.1, 2.0),
                                                             rng.normal(0, 0.3, 6)))
    encoder, reference = TelemetryEncoder(config.system_id, 1, noise), _pymavlink(config.system_id, 1)
    controls = tuple(float(c) for c in rng.uniform(-0.6, 0.6, 16))
    vehicle.receive(ev.HilActuatorControls(time_usec=0, controls=controls, mode=128, flags=0), 0.0)
    kinds = set()
    for _ in range(300):                       # > 256 frames: the sequence number wraps
        datagram = vehicle.telemetry_datagram(encoder)
        events = vehicle.telemetry()           # the same step's events: the same noise draw
        assert datagram == b"".join(reference.encode(e) for e in events)
        assert encoder.next_seq == reference.next_seq
        kinds.update(type(e).__name__ for e in events)
        vehicle.step(vehicle.t_s)
    assert kinds == {"Heartbeat", "Odometry", "Attitude", "LocalPositionNed"}
    assert encoder.frames_encoded == reference.stats.frames_encoded > 256


def test_frames_with_zero_fields_are_trimmed_as_pymavlink_trims_them():
    encoder, reference = TelemetryEncoder(7, 1), _pymavlink(7, 1)
    at_rest = measured_values(initial_state())            # all zeros but q_w = 1
    for values, time_usec in ((at_rest, 0), (at_rest, 10_000), ([0.0] * 13, 0), ([-0.0] * 13, 5)):
        assert encoder.attitude(values, time_usec // 1000) == reference.encode(
            ev.Attitude(time_boot_ms=time_usec // 1000, roll_rad=0.0, pitch_rad=0.0, yaw_rad=0.0,
                        body_rates_rad_s=(values[10], values[11], values[12])))
        assert encoder.odometry(values, time_usec) == reference.encode(odometry_of(values, time_usec))
    for armed in (False, True):
        for mav_type, kind in ((12, "rov"), (7, "airship")):
            assert encoder.heartbeat(mav_type, armed) == reference.encode(heartbeat(kind, armed))


def test_odometry_keeps_its_length_whatever_zeros_the_state_ends_in():
    """The covariances and the estimator type end the payload, so a state ending in zeros is not trimmed."""
    noise = SensorNoise(0.0, 0.0, 0.0, 0.1)
    encoder, reference = TelemetryEncoder(1, 1, noise), _pymavlink(1, 1)
    rng = np.random.default_rng(9)
    for k in range(14):
        values = [float(v) for v in rng.normal(size=13)]
        values[k:] = [0.0] * (13 - k)
        assert encoder.odometry(values, k) == reference.encode(odometry_of(values, k, noise))


def test_encoder_refuses_ids_out_of_range():
    for bad in (0, 256, 1.0):
        with pytest.raises(ValueError):
            TelemetryEncoder(bad, 1)  # type: ignore[arg-type]


def test_a_non_finite_state_still_encodes_as_pymavlink_does():
    """The plant never reports one (a diverged step raises first), but the frames do not hide it."""
    encoder, reference = TelemetryEncoder(1, 1), _pymavlink(1, 1)
    values = [math.nan] + [0.5] * 12
    assert encoder.odometry(values, 3) == reference.encode(odometry_of(values, 3))
