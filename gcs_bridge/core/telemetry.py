"""Vehicle telemetry events → one telemetry sample for the controller (pure).

ODOMETRY carries the whole state and is preferred. Without it, ATTITUDE or ATTITUDE_QUATERNION
(attitude, body rates) joined with the next LOCAL_POSITION_NED (NED velocity) make a sample: the
fallback drives the loop only while no ODOMETRY has been seen, so a vehicle sending both is not
controlled twice per period. The telemetry timestamp (ODOMETRY.time_usec, else time_boot_ms) is the
control clock.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from protocols.mavlink import events as ev
from protocols.mavlink.codec import non_finite_fields
from protocols.mavlink.enums import MavFrame
from protocols.mavlink.fast_path import surely_finite

Array = NDArray[np.float64]
Reduce = Callable[[Array], Array]

#: ODOMETRY.child_frame_id values whose velocity is in body axes (BODY_NED/BODY_OFFSET_NED are body axes
#: in PX4's reading; DESIGN.md §5); any other frame is taken as NED and rotated into the body
_BODY_FRAMES = (MavFrame.BODY_FRD, MavFrame.BODY_NED, MavFrame.BODY_OFFSET_NED)


@dataclass(frozen=True, slots=True, eq=False)
class TelemetrySample:
    """One sample: ``nu`` (controlled DOFs, body FRD, SI), ``R_NB`` (3, 3) body → NED, ``v_N`` (3,) the
    linear velocity in NED, ``p_N`` (3,) the position in the local NED frame when the vehicle sent one."""

    time_usec: int
    nu: Array
    R_NB: Array
    received_s: float       # arrival, on the shell's clock
    v_N: Array
    p_N: Array | None


def rotation_from_unit_quaternion(n: float, e1: float, e2: float, e3: float) -> Array:
    """`gcs_bridge.model.kinematics.rotation_from_quaternion` for one quaternion, in scalar arithmetic:
    the same operations in the same order (equal to the last bit), without numpy's per-element cost."""
    # one flat list reshaped: numpy builds it faster than from nested lists
    return np.array([1 - 2 * (e2 * e2 + e3 * e3), 2 * (e1 * e2 - e3 * n), 2 * (e1 * e3 + e2 * n),
                     2 * (e1 * e2 + e3 * n), 1 - 2 * (e1 * e1 + e3 * e3), 2 * (e2 * e3 - e1 * n),
                     2 * (e1 * e3 - e2 * n), 2 * (e2 * e3 + e1 * n), 1 - 2 * (e1 * e1 + e2 * e2)]).reshape(3, 3)


def rotation_from_euler_zyx(phi: float, theta: float, psi: float) -> Array:
    """`gcs_bridge.model.kinematics.rotation_zyx` for one attitude, in scalar arithmetic (the same
    operations in the same order; ``math`` and numpy share the C library's sin and cos)."""
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    return np.array([[cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth],
                     [spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi],
                     [-sth, cth * sphi, cth * cphi]])


def _norm(q: Array) -> float:
    """``np.linalg.norm`` of a vector, as it computes it (sqrt of the BLAS dot): the same bits, cheaper."""
    return math.sqrt(q.dot(q))


class Rejected(Enum):
    """A telemetry event with non-finite or impossible values: dropped and counted."""

    INVALID = "invalid"


class TelemetryReader:
    """Turns telemetry events into samples; remembers the last attitude for the fallback."""

    __slots__ = ("_all_dofs", "_attitude", "_odometry_seen", "_reduce")

    def __init__(self, reduce: Reduce, *, all_dofs: bool = False) -> None:
        """``all_dofs``: ``reduce`` keeps all six DOFs in order (a copy), so a fresh 6-vector is used as it is."""
        self._reduce = reduce
        self._all_dofs = all_dofs
        self._attitude: tuple[Array, Array] | None = None   # (R_NB, body rates) of the last ATTITUDE*
        self._odometry_seen = False

    def read(self, event: ev.Odometry | ev.Attitude | ev.AttitudeQuaternion | ev.LocalPositionNed,
             now: float) -> TelemetrySample | Rejected | None:
        """A sample, ``Rejected.INVALID``, or None (valid, but no sample: an attitude kept for later,
        a LOCAL_POSITION_NED while ODOMETRY drives the loop)."""
        if isinstance(event, ev.Odometry):
            return self._odometry(event, now)
        if not surely_finite(event) and non_finite_fields(event):
            return Rejected.INVALID
        if isinstance(event, ev.LocalPositionNed):
            if self._attitude is None or self._odometry_seen:
                return None
            R, rates = self._attitude
            v_N = np.asarray(event.velocity_m_s, dtype=float)
            return TelemetrySample(event.time_boot_ms * 1000, self._reduce(np.concatenate([R.T @ v_N, rates])), R,
                                   now, v_N, np.asarray(event.position_m, dtype=float))
        if self._odometry_seen:
            return None     # the fallback never drives again once ODOMETRY has: nothing to keep
        if isinstance(event, ev.Attitude):
            R = rotation_from_euler_zyx(float(event.roll_rad), float(event.pitch_rad), float(event.yaw_rad))
        else:
            q = np.asarray(event.q, dtype=float)
            norm = max(_norm(q), 1e-9)
            n, e1, e2, e3 = q.tolist()
            R = rotation_from_unit_quaternion(n / norm, e1 / norm, e2 / norm, e3 / norm)
        self._attitude = (R, np.asarray(event.body_rates_rad_s, dtype=float))
        return None

    def _odometry(self, event: ev.Odometry, now: float) -> TelemetrySample | Rejected:
        # the codec already drops events with non-finite fields; this guards in-process callers
        isfinite = math.isfinite
        velocity, rates = event.velocity_m_s, event.angular_velocity_rad_s
        if not (isfinite(sum(event.q)) and isfinite(sum(velocity)) and isfinite(sum(rates))):
            return Rejected.INVALID
        q = np.asarray(event.q, dtype=float)
        norm = _norm(q)
        if not 0.5 < norm < 2.0:
            return Rejected.INVALID
        n, e1, e2, e3 = q.tolist()
        R = rotation_from_unit_quaternion(n / norm, e1 / norm, e2 / norm, e3 / norm)
        if event.child_frame_id in _BODY_FRAMES:
            nu_full = np.array((*velocity, *rates), dtype=float)
            v_N = R @ nu_full[:3]
        else:
            v_N = np.asarray(velocity, dtype=float)
            nu_full = np.concatenate([R.T @ v_N, np.asarray(rates, dtype=float)])
        self._odometry_seen = True
        p = event.position_m
        p_N = np.asarray(p, dtype=float) if event.frame_id == MavFrame.LOCAL_NED and isfinite(sum(p)) else None
        return TelemetrySample(event.time_usec, nu_full if self._all_dofs else self._reduce(nu_full), R, now, v_N, p_N)


__all__ = ["Rejected", "TelemetryReader", "TelemetrySample"]
