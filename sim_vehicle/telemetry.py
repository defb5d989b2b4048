"""What the vehicle says about itself: MAVLink telemetry events from the plant state. Pure, no I/O.

ODOMETRY: pose in MAV_FRAME_LOCAL_NED, twist in MAV_FRAME_BODY_FRD (body velocity ν₁ and body rates
ν₂), q = q_NB (w, x, y, z) rotating body into NED, time_usec = simulation time. ATTITUDE: ZYX Euler
angles and body rates. LOCAL_POSITION_NED: p_N and the NED velocity R_NB ν₁. HEARTBEAT: MAV_TYPE from
the vehicle kind, armed bit from the ESC state. Sensor noise is added to a copy of the state; the
truth is never touched. Rates are divided down from the step rate (`RateDivider`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.model.plant import NU, P_N, Q_NB
from protocols.mavlink.enums import (
    MAV_TYPE_BY_KIND,
    MavAutopilot,
    MavEstimatorType,
    MavFrame,
    MavModeFlag,
    MavState,
)
from protocols.mavlink.events import Attitude, Heartbeat, LocalPositionNed, Odometry
from sim_vehicle.config import SensorNoise

Array = NDArray[np.float64]

_COVARIANCE_DIAGONAL = (0, 6, 11, 15, 18, 20)   # diagonal of a 6×6 upper triangle stored row-major
_NAN_COVARIANCE = (math.nan,) + (0.0,) * 20


@dataclass(frozen=True, slots=True, eq=False)
class Measurement:
    """The state as the vehicle's sensors report it: p_N (3, m), q_NB (4, w first), v_B (3, m/s, body FRD),
    w_B (3, rad/s, body FRD)."""

    p_N: Array
    q_NB: Array
    v_B: Array
    w_B: Array


def _quaternion_product(a: Array, b: Array) -> Array:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return np.array([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw])


def euler_zyx(q: Array) -> tuple[float, float, float]:
    """ZYX Euler angles (φ, θ, ψ) of a unit quaternion; scalar ``math`` form of
    `gcs_bridge.model.kinematics.euler_from_quaternion` (equal to it, ~10× cheaper for one quaternion)."""
    n, e1, e2, e3 = q.tolist()
    return euler_zyx_of(n, e1, e2, e3)


def euler_zyx_of(n: float, e1: float, e2: float, e3: float) -> tuple[float, float, float]:
    """`euler_zyx` of the quaternion's four floats."""
    phi = math.atan2(2 * (n * e1 + e2 * e3), 1 - 2 * (e1 * e1 + e2 * e2))
    theta = math.asin(min(1.0, max(-1.0, 2 * (n * e2 - e3 * e1))))
    psi = math.atan2(2 * (n * e3 + e1 * e2), 1 - 2 * (e2 * e2 + e3 * e3))
    return phi, theta, psi


def body_to_ned(q: Array, v_B: Array) -> tuple[float, float, float]:
    """v_N = R_NB(q) v_B (Fossen eq. 2.65), scalar form of `rotation_from_quaternion(q) @ v_B`."""
    n, e1, e2, e3 = q.tolist()
    x, y, z = v_B.tolist()
    return body_to_ned_of(n, e1, e2, e3, x, y, z)


def body_to_ned_of(n: float, e1: float, e2: float, e3: float, x: float, y: float,
                   z: float) -> tuple[float, float, float]:
    """`body_to_ned` of the quaternion's and the body vector's floats."""
    return ((1 - 2 * (e2 * e2 + e3 * e3)) * x + 2 * (e1 * e2 - e3 * n) * y + 2 * (e1 * e3 + e2 * n) * z,
            2 * (e1 * e2 + e3 * n) * x + (1 - 2 * (e1 * e1 + e3 * e3)) * y + 2 * (e2 * e3 - e1 * n) * z,
            2 * (e1 * e3 - e2 * n) * x + 2 * (e2 * e3 + e1 * n) * y + (1 - 2 * (e1 * e1 + e2 * e2)) * z)


def measure(x: Array, noise: SensorNoise | None = None,
            rng: np.random.Generator | None = None) -> Measurement:
    """The measurement of plant state x (13,): exact without noise; with noise, white Gaussian errors
    (attitude as a small random body-frame rotation), drawn from ``rng`` in a fixed order."""
    p, q, nu = x[P_N].copy(), x[Q_NB].copy(), x[NU]
    v, w = nu[:3].copy(), nu[3:].copy()
    if noise is not None and noise.enabled:
        if rng is None:
            raise ValueError("sensor noise needs a random generator")
        e = rng.standard_normal(12)
        p += noise.position_m * e[0:3]
        rot = noise.attitude_rad * e[3:6]
        angle = float(np.linalg.norm(rot))
        if angle > 0:
            dq = np.concatenate(([math.cos(angle / 2)], math.sin(angle / 2) / angle * rot))
            q = _quaternion_product(q, dq)
            q /= np.linalg.norm(q)
        v += noise.velocity_m_s * e[6:9]
        w += noise.angular_rate_rad_s * e[9:12]
    return Measurement(p, q, v, w)


def measured_values(x: Array, noise: SensorNoise | None = None,
                    rng: np.random.Generator | None = None) -> list[float]:
    """`measure` as 13 floats in the state's order, [p_N (3), q_NB (4), v_B (3), w_B (3)]: without noise the
    state itself (no copies, no draws), with noise the same draws and arithmetic as `measure`."""
    if noise is None or not noise.enabled:
        values: list[float] = x.tolist()
        return values
    m = measure(x, noise, rng)
    return [*m.p_N.tolist(), *m.q_NB.tolist(), *m.v_B.tolist(), *m.w_B.tolist()]


def _covariance(stds: tuple[float, ...]) -> tuple[float, ...]:
    out = [0.0] * 21
    for i, s in zip(_COVARIANCE_DIAGONAL, stds, strict=True):
        out[i] = s * s
    return tuple(out)


def covariances(noise: SensorNoise | None) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """ODOMETRY's pose and velocity covariances for the sensor noise (unknown without)."""
    if noise is not None and noise.enabled:
        return (_covariance((noise.position_m,) * 3 + (noise.attitude_rad,) * 3),
                _covariance((noise.velocity_m_s,) * 3 + (noise.angular_rate_rad_s,) * 3))
    return _NAN_COVARIANCE, _NAN_COVARIANCE


def odometry(m: Measurement, time_usec: int, noise: SensorNoise | None = None) -> Odometry:
    """ODOMETRY (331): LOCAL_NED pose, BODY_FRD twist; covariances from the noise (unknown without)."""
    return odometry_of([*m.p_N.tolist(), *m.q_NB.tolist(), *m.v_B.tolist(), *m.w_B.tolist()], time_usec, noise)


def odometry_of(values: list[float], time_usec: int, noise: SensorNoise | None = None) -> Odometry:
    """`odometry` of the 13 measured values of `measured_values`."""
    pose_cov, vel_cov = covariances(noise)
    return Odometry(time_usec=time_usec, frame_id=MavFrame.LOCAL_NED, child_frame_id=MavFrame.BODY_FRD,
                    position_m=(values[0], values[1], values[2]), q=(values[3], values[4], values[5], values[6]),
                    velocity_m_s=(values[7], values[8], values[9]),
                    angular_velocity_rad_s=(values[10], values[11], values[12]),
                    pose_covariance=pose_cov, velocity_covariance=vel_cov,
                    estimator_type=MavEstimatorType.AUTOPILOT)


def attitude(m: Measurement, time_boot_ms: int) -> Attitude:
    """ATTITUDE (30): ZYX Euler angles of body w.r.t. NED, body rates."""
    roll, pitch, yaw = euler_zyx(m.q_NB)
    return Attitude(time_boot_ms=time_boot_ms, roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw,
                    body_rates_rad_s=tuple(m.w_B.tolist()))


def attitude_of(values: list[float], time_boot_ms: int) -> Attitude:
    """`attitude` of the 13 measured values of `measured_values`."""
    roll, pitch, yaw = euler_zyx_of(values[3], values[4], values[5], values[6])
    return Attitude(time_boot_ms=time_boot_ms, roll_rad=roll, pitch_rad=pitch, yaw_rad=yaw,
                    body_rates_rad_s=(values[10], values[11], values[12]))


def local_position_ned(m: Measurement, time_boot_ms: int) -> LocalPositionNed:
    """LOCAL_POSITION_NED (32): p_N and the velocity in NED, v_N = R_NB v_B."""
    return LocalPositionNed(time_boot_ms=time_boot_ms, position_m=tuple(m.p_N.tolist()),
                            velocity_m_s=body_to_ned(m.q_NB, m.v_B))


def local_position_ned_of(values: list[float], time_boot_ms: int) -> LocalPositionNed:
    """`local_position_ned` of the 13 measured values of `measured_values`."""
    return LocalPositionNed(time_boot_ms=time_boot_ms, position_m=(values[0], values[1], values[2]),
                            velocity_m_s=body_to_ned_of(*values[3:10]))


def heartbeat(kind: str, armed: bool) -> Heartbeat:
    """HEARTBEAT (0) of a vehicle of ``kind`` (rov, surface_vessel, airship, hovercraft)."""
    return Heartbeat(type=MAV_TYPE_BY_KIND[kind], autopilot=MavAutopilot.GENERIC,
                     base_mode=MavModeFlag.SAFETY_ARMED if armed else 0, custom_mode=0,
                     system_status=MavState.ACTIVE if armed else MavState.STANDBY)


class RateDivider:
    """Which steps of a step_rate loop carry a message at ``rate`` (≤ step_rate): step 0, and every step
    where ⌊k·rate/step_rate⌋ advances. Exactly every step when the rates are equal."""

    __slots__ = ("_ratio",)

    def __init__(self, rate_hz: float, step_rate_hz: float) -> None:
        if not 0 < rate_hz <= step_rate_hz:
            raise ValueError(f"rate {rate_hz} must be in (0, {step_rate_hz}]")
        self._ratio = rate_hz / step_rate_hz

    def due(self, k: int) -> bool:
        if k == 0 or self._ratio == 1.0:
            return True
        return math.floor(k * self._ratio + 1e-9) != math.floor((k - 1) * self._ratio + 1e-9)


def time_usec_of_step(k: int, rate_hz: float) -> int:
    """Simulation time of step k in integer µs (the ODOMETRY timestamp lockstep answers must echo)."""
    return round(k * 1_000_000 / rate_hz)
