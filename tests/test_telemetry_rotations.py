"""The telemetry reader's scalar rotations are the model's numpy ones to the last bit (the control numbers
must not move when the arithmetic moves out of numpy), and the reader gives the samples it always gave."""

from __future__ import annotations

import numpy as np

from gcs_bridge.core.telemetry import TelemetryReader, rotation_from_euler_zyx, rotation_from_unit_quaternion
from gcs_bridge.model.kinematics import rotation_from_quaternion, rotation_zyx
from protocols.mavlink import events as ev
from protocols.mavlink.enums import MavFrame


def test_scalar_rotations_equal_the_numpy_ones_bit_for_bit():
    rng = np.random.default_rng(7)
    for q in rng.normal(size=(3000, 4)):
        q = q / np.linalg.norm(q)
        assert np.array_equal(rotation_from_unit_quaternion(*q.tolist()), rotation_from_quaternion(q))
    for angles in rng.uniform(-4.0, 4.0, size=(3000, 3)):
        assert np.array_equal(rotation_from_euler_zyx(*angles.tolist()), rotation_zyx(*angles))


def _reference_odometry_sample(event: ev.Odometry) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ODOMETRY -> (R_NB, ν, v_N) as the reader computed it with numpy before (the reference)."""
    q = np.asarray(event.q, dtype=float)
    R = rotation_from_quaternion(q / float(np.linalg.norm(q)))
    v = np.asarray(event.velocity_m_s, dtype=float)
    if event.child_frame_id == MavFrame.BODY_FRD:
        v_B, v_N = v, R @ v
    else:
        v_B, v_N = R.T @ v, v
    return R, np.concatenate([v_B, np.asarray(event.angular_velocity_rad_s, dtype=float)]), v_N


def test_odometry_and_attitude_samples_are_the_numpy_ones():
    rng = np.random.default_rng(8)
    reader = TelemetryReader(lambda nu: nu)
    for k in range(500):
        q = rng.normal(size=4)
        q = q / np.linalg.norm(q) * rng.uniform(0.6, 1.6)       # not quite unit: the reader normalises
        frame = (MavFrame.BODY_FRD, MavFrame.LOCAL_NED)[k % 2]
        event = ev.Odometry(time_usec=k, frame_id=MavFrame.LOCAL_NED, child_frame_id=frame, position_m=(0.0, 0.0, 0.0),
                            q=tuple(q.tolist()), velocity_m_s=tuple(rng.normal(size=3).tolist()),
                            angular_velocity_rad_s=tuple(rng.normal(size=3).tolist()))
        sample = reader.read(event, 0.0)
        R, nu, v_N = _reference_odometry_sample(event)
        assert np.array_equal(sample.R_NB, R) and np.array_equal(sample.nu, nu) and np.array_equal(sample.v_N, v_N)
    fallback = TelemetryReader(lambda nu: nu)
    angles = rng.uniform(-3.0, 3.0, size=3).tolist()
    rates = tuple(rng.normal(size=3).tolist())
    assert fallback.read(ev.Attitude(time_boot_ms=1, roll_rad=angles[0], pitch_rad=angles[1], yaw_rad=angles[2],
                                     body_rates_rad_s=rates), 0.0) is None
    v_N = tuple(rng.normal(size=3).tolist())
    sample = fallback.read(ev.LocalPositionNed(time_boot_ms=1, position_m=(1.0, 2.0, 3.0), velocity_m_s=v_N), 0.0)
    R = rotation_zyx(*angles)
    assert np.array_equal(sample.R_NB, R)
    assert np.array_equal(sample.nu, np.concatenate([R.T @ np.asarray(v_N), np.asarray(rates)]))
