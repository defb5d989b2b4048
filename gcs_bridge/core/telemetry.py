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

from gcs_bridge.model.kinematics import rotation_from_quaternion, rotation_zyx
from protocols.mavlink import events as ev
from protocols.mavlink.codec import non_finite_fields
from protocols.mavlink.enums import MavFrame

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


class Rejected(Enum):
    """A telemetry event with non-finite or impossible values: dropped and counted."""

    INVALID = "invalid"


class TelemetryReader:
    """Turns telemetry events into samples; remembers the last attitude for the fallback."""

    __slots__ = ("_attitude", "_odometry_seen", "_reduce")

    def __init__(self, reduce: Reduce) -> None:
        self._reduce = reduce
        self._attitude: tuple[Array, Array] | None = None   # (R_NB, body rates) of the last ATTITUDE*
        self._odometry_seen = False

    def read(self, event: ev.Odometry | ev.Attitude | ev.AttitudeQuaternion | ev.LocalPositionNed,
             now: float) -> TelemetrySample | Rejected | None:
        """A sample, ``Rejected.INVALID``, or None (valid, but no sample: an attitude kept for later,
        a LOCAL_POSITION_NED while ODOMETRY drives the loop)."""
        if isinstance(event, ev.Odometry):
            return self._odometry(event, now)
        if non_finite_fields(event):
            return Rejected.INVALID
        if isinstance(event, ev.LocalPositionNed):
            if self._attitude is None or self._odometry_seen:
                return None
            R, rates = self._attitude
            v_N = np.asarray(event.velocity_m_s, dtype=float)
            return TelemetrySample(event.time_boot_ms * 1000, self._reduce(np.concatenate([R.T @ v_N, rates])), R,
                                   now, v_N, np.asarray(event.position_m, dtype=float))
        if isinstance(event, ev.Attitude):
            R = rotation_zyx(event.roll_rad, event.pitch_rad, event.yaw_rad)
        else:
            q = np.asarray(event.q, dtype=float)
            R = rotation_from_quaternion(q / max(float(np.linalg.norm(q)), 1e-9))
        self._attitude = (R, np.asarray(event.body_rates_rad_s, dtype=float))
        return None

    def _odometry(self, event: ev.Odometry, now: float) -> TelemetrySample | Rejected:
        # the codec already drops events with non-finite fields; this guards in-process callers
        if not (math.isfinite(sum(event.q)) and math.isfinite(sum(event.velocity_m_s))
                and math.isfinite(sum(event.angular_velocity_rad_s))):
            return Rejected.INVALID
        q = np.asarray(event.q, dtype=float)
        norm = float(np.linalg.norm(q))
        if not 0.5 < norm < 2.0:
            return Rejected.INVALID
        R = rotation_from_quaternion(q / norm)
        v = np.asarray(event.velocity_m_s, dtype=float)
        if event.child_frame_id in _BODY_FRAMES:
            v_B, v_N = v, R @ v
        else:
            v_B, v_N = R.T @ v, v
        self._odometry_seen = True
        nu_full = np.concatenate([v_B, np.asarray(event.angular_velocity_rad_s, dtype=float)])
        p = event.position_m
        p_N = np.asarray(p, dtype=float) if event.frame_id == MavFrame.LOCAL_NED and math.isfinite(sum(p)) else None
        return TelemetrySample(event.time_usec, self._reduce(nu_full), R, now, v_N, p_N)


__all__ = ["Rejected", "TelemetryReader", "TelemetrySample"]
