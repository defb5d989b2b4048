"""Pure interpretation of GCS setpoints as body-frame demands (DESIGN.md §5).

Body FRD axes throughout; ``R_NB`` rotates body vectors into NED (v_N = R_NB v_B). Bad setpoints from
the wire come back as :class:`SetpointRejected` with a reason, never as an exception; a malformed
``R_NB`` or limit vector is our bug and raises ValueError.

Frames of SET_POSITION_TARGET_LOCAL_NED (84) velocity/acceleration:

- BODY_FRD (12), BODY_NED (8), BODY_OFFSET_NED (9): the body axes, no rotation. This is PX4's reading
  and the spec's ("BODY_NED: same as BODY_FRD for velocity/acceleration"). ArduSub instead rotates these
  frames by yaw only (a heading frame, level with the horizon); ask for that with LOCAL_FRD.
- LOCAL_NED (1), LOCAL_OFFSET_NED (7): NED; rotated with the full attitude, v_B = R_NBᵀ v_N.
- LOCAL_FRD (20): read as the spec's "forward axis aligned to the front of the vehicle in the
  horizontal plane": the heading frame H = R_z(ψ) with ψ the current yaw, v_B = R_NBᵀ R_z(ψ) v_H.
  (PX4's ODOMETRY uses LOCAL_FRD for an earth-fixed frame of arbitrary heading; that reading needs an
  offset we do not have.) Ill-defined at pitch ±90°.
- Any other frame is rejected.

A rotated vector needs all three components: a partially ignored vector in LOCAL_* is rejected. In body
frames an ignored component is returned as None. Position and absolute yaw are not velocity demands:
they are validated when used but not returned (absolute yaw is passed through as ``yaw_rad``).
The acceleration feed-forward of a rotated frame is R_NBᵀ a_N; the −ω×v_B term of the body derivative
is left to the caller, which knows ω.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from protocols.mavlink.enums import (
    AttitudeTargetTypemask,
    ManualControlExtension,
    MavFrame,
    PositionTargetTypemask,
)
from protocols.mavlink.events import ManualControl, SetAttitudeTarget, SetPositionTargetLocalNed

OptVec3 = tuple[float | None, float | None, float | None]

_BODY_FRAMES = frozenset({MavFrame.BODY_FRD, MavFrame.BODY_NED, MavFrame.BODY_OFFSET_NED})
_NED_FRAMES = frozenset({MavFrame.LOCAL_NED, MavFrame.LOCAL_OFFSET_NED})
_HEADING_FRAMES = frozenset({MavFrame.LOCAL_FRD})
_INT16_MAX = 32767  # MANUAL_CONTROL: "axis invalid"
_P = PositionTargetTypemask
_A = AttitudeTargetTypemask


@dataclass(frozen=True, slots=True, kw_only=True)
class SetpointRejected:
    """The setpoint cannot be followed; ``reason`` is one sentence for a log line or STATUSTEXT."""

    reason: str


@dataclass(frozen=True, slots=True, kw_only=True)
class TwistCommand:
    """Body-frame velocity demand from SET_POSITION_TARGET_LOCAL_NED.

    ``linear_m_s_B`` (u, v, w) and ``linear_accel_m_s2_B`` (feed-forward ν̇_d) are None when ignored as a
    whole; single components are None when ignored in a body frame. ``yaw_rate_rad_s`` is r (taken as
    the body yaw rate; equal to ψ̇ when level). ``yaw_rad`` is an absolute yaw demand if one was sent.
    """

    linear_m_s_B: OptVec3 | None
    yaw_rate_rad_s: float | None
    linear_accel_m_s2_B: OptVec3 | None
    coordinate_frame: int
    yaw_rad: float | None = None


@dataclass(frozen=True, slots=True, kw_only=True)
class RatesCommand:
    """Body angular-rate demand (p, q, r) from SET_ATTITUDE_TARGET; ignored rates are None.

    ``thrust`` is the collective thrust 0..1 (-1..1 reversible) or None; ``q`` the normalised attitude
    (w, x, y, z) when the attitude bit was clear (not followed by a velocity controller).
    """

    body_rates_rad_s: OptVec3
    thrust: float | None
    q: tuple[float, float, float, float] | None = None


@dataclass(frozen=True, slots=True, kw_only=True)
class ManualTwist:
    """Joystick demand ν_B = (u, v, w, p, q, r) in m/s and rad/s; None = axis invalid or not sent."""

    nu_B: tuple[float | None, float | None, float | None, float | None, float | None, float | None]
    buttons: int  #: buttons | buttons2 << 16


#: np.allclose(RᵀR, I, atol=1e-3) is |RᵀR − I| ≤ atol + rtol·|I| elementwise (rtol 1e-5): written out, a
#: fifth of its cost on the setpoint path
_EYE3 = np.eye(3)
_ORTHONORMAL_TOL = 1e-3 + 1e-5 * _EYE3


def _rotation(R_NB: np.ndarray) -> np.ndarray:
    R = np.asarray(R_NB, dtype=float)
    if R.shape != (3, 3) or not np.isfinite(R).all() or not (np.abs(R.T @ R - _EYE3) <= _ORTHONORMAL_TOL).all():
        raise ValueError(f"R_NB must be a finite 3x3 rotation matrix, got {R_NB!r}")
    return R


def _heading(R: np.ndarray) -> np.ndarray:
    """R_z(ψ) with ψ the ZYX yaw of R_NB: the level frame that faces where the body faces."""
    psi = math.atan2(R[1, 0], R[0, 0])
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _masked(vector: Sequence[float], used: Sequence[bool]) -> OptVec3:
    """A 3-vector with its ignored components replaced by None."""
    x, y, z = (float(v) if u else None for v, u in zip(vector, used, strict=True))
    return x, y, z


def _to_body(frame: int, vector: Sequence[float], used: Sequence[bool], R: np.ndarray,
             what: str) -> OptVec3 | SetpointRejected | None:
    if not any(used):
        return None
    if frame in _BODY_FRAMES:
        return _masked(vector, used)
    if not all(used):
        return SetpointRejected(reason=f"{what} with ignored components cannot be rotated from frame "
                                       f"{frame} into body axes")
    v = np.asarray(vector, dtype=float)
    rotated = R.T @ v if frame in _NED_FRAMES else R.T @ (_heading(R) @ v)
    return (float(rotated[0]), float(rotated[1]), float(rotated[2]))


def body_twist_from_position_target(msg: SetPositionTargetLocalNed,
                                    R_NB: np.ndarray) -> TwistCommand | SetpointRejected:
    """Interpret SET_POSITION_TARGET_LOCAL_NED as a body velocity (+ yaw rate, + acceleration feed-forward).

    type_mask bits (set = ignore): x/y/z 1,2,4; vx/vy/vz 8,16,32; ax/ay/az 64,128,256; 512 FORCE_SET (af*
    are forces: not supported, ignored); 1024 yaw; 2048 yaw rate. MAVSDK: frame 8, mask 1479 (velocity +
    yaw rate); MAVProxy ``velocity``: frame 8, mask 4039 (velocity only).
    Rejected: unknown frame, a used field that is NaN/Inf, neither velocity nor yaw rate in use
    ("not a velocity setpoint"), a partially ignored vector in a rotated frame.
    """
    R = _rotation(R_NB)
    frame = msg.coordinate_frame
    if frame not in _BODY_FRAMES | _NED_FRAMES | _HEADING_FRAMES:
        return SetpointRejected(reason=f"coordinate_frame {frame} is not supported for velocity setpoints")
    mask = msg.type_mask
    force = bool(mask & _P.FORCE_SET)
    pos_used = [not mask & (_P.X_IGNORE << i) for i in range(3)]
    vel_used = [not mask & (_P.VX_IGNORE << i) for i in range(3)]
    acc_used = [not force and not mask & (_P.AX_IGNORE << i) for i in range(3)]
    yaw_used = not mask & _P.YAW_IGNORE
    yaw_rate_used = not mask & _P.YAW_RATE_IGNORE

    values = (*msg.position_m, *msg.velocity_m_s, *msg.acceleration_m_s2, msg.yaw_rad, msg.yaw_rate_rad_s)
    if not math.isfinite(sum(values)):   # the rare case pays for the names (finite sum: every value finite)
        checks = [(f"position_m[{i}]", msg.position_m[i], pos_used[i]) for i in range(3)]
        checks += [(f"velocity_m_s[{i}]", msg.velocity_m_s[i], vel_used[i]) for i in range(3)]
        checks += [(f"acceleration_m_s2[{i}]", msg.acceleration_m_s2[i], acc_used[i]) for i in range(3)]
        checks += [("yaw_rad", msg.yaw_rad, yaw_used), ("yaw_rate_rad_s", msg.yaw_rate_rad_s, yaw_rate_used)]
        for name, value, used in checks:
            if used and not math.isfinite(value):
                return SetpointRejected(reason=f"{name} is {value} but not ignored by type_mask {mask}")
    if not any(vel_used) and not yaw_rate_used:
        return SetpointRejected(reason=f"not a velocity setpoint: type_mask {mask} ignores velocity and yaw rate")

    linear = _to_body(frame, msg.velocity_m_s, vel_used, R, "velocity")
    if isinstance(linear, SetpointRejected):
        return linear
    accel = _to_body(frame, msg.acceleration_m_s2, acc_used, R, "acceleration")
    if isinstance(accel, SetpointRejected):
        return accel
    return TwistCommand(linear_m_s_B=linear, yaw_rate_rad_s=float(msg.yaw_rate_rad_s) if yaw_rate_used else None,
                        linear_accel_m_s2_B=accel, coordinate_frame=frame,
                        yaw_rad=float(msg.yaw_rad) if yaw_used else None)


def body_rates_from_attitude_target(msg: SetAttitudeTarget) -> RatesCommand | SetpointRejected:
    """Interpret SET_ATTITUDE_TARGET as body rates (p, q, r) [+ thrust].

    type_mask bits (set = ignore): 1, 2, 4 roll/pitch/yaw rate; 64 throttle; 128 attitude. With bit 128
    set the quaternion is not looked at (MAVSDK ``set_attitude_rate`` sends mask 128, q = [0,0,0,0]).
    Rejected: all rates ignored (an attitude-only setpoint), a used field NaN/Inf, a used q of ~zero norm.
    """
    mask = msg.type_mask
    rate_used = [not mask & (_A.BODY_ROLL_RATE_IGNORE << i) for i in range(3)]
    thrust_used = not mask & _A.THROTTLE_IGNORE
    attitude_used = not mask & _A.ATTITUDE_IGNORE
    for i in range(3):
        if rate_used[i] and not math.isfinite(msg.body_rates_rad_s[i]):
            return SetpointRejected(reason=f"body_rates_rad_s[{i}] is {msg.body_rates_rad_s[i]} but not ignored")
    if thrust_used and not math.isfinite(msg.thrust):
        return SetpointRejected(reason=f"thrust is {msg.thrust} but not ignored")
    if not any(rate_used):
        return SetpointRejected(reason=f"not a body-rate setpoint: type_mask {mask} ignores all body rates")
    q: tuple[float, float, float, float] | None = None
    if attitude_used:
        norm = math.sqrt(sum(c * c for c in msg.q)) if all(math.isfinite(c) for c in msg.q) else math.nan
        if not norm > 1e-6:
            return SetpointRejected(reason=f"attitude q {msg.q} is not a usable quaternion but not ignored")
        q = (msg.q[0] / norm, msg.q[1] / norm, msg.q[2] / norm, msg.q[3] / norm)
    rates = _masked(msg.body_rates_rad_s, rate_used)
    return RatesCommand(body_rates_rad_s=rates, thrust=float(msg.thrust) if thrust_used else None, q=q)


def _axis(raw: int, *, centered_at_500: bool = False) -> float | None:
    if raw == _INT16_MAX:
        return None
    normalised = (raw - 500) / 500.0 if centered_at_500 else raw / 1000.0
    return min(1.0, max(-1.0, normalised))


def twist_from_manual_control(msg: ManualControl, max_twist_6: Sequence[float], *,
                              z_centered_at_500: bool = False) -> ManualTwist:
    """Scale MANUAL_CONTROL (69) axes to a body twist: ±1000 → ±max, clamped; INT16_MAX → None.

    Mapping (ν order u, v, w, p, q, r): x → u (forward +), y → v (right +), z → w with the sign flipped
    (z is thrust, up positive; w is down positive), t → p (roll, extension bit 1), s → q (pitch,
    extension bit 0), r → r (yaw right +; PX4 and ArduSub read r > 0 as clockwise seen from above).
    s/t are None unless their ``enabled_extensions`` bit is set.

    ``z``: the spec says -1000..1000 (0 neutral; ``z_centered_at_500=False``). ArduSub and QGC's
    submarine joystick send 0..1000 with 500 neutral (``z_centered_at_500=True``).
    """
    limits = [float(m) for m in max_twist_6]
    if len(limits) != 6 or not all(math.isfinite(m) and m >= 0.0 for m in limits):
        raise ValueError(f"max_twist_6 must be 6 finite non-negative numbers, got {max_twist_6!r}")

    def scaled(normalised: float | None, limit: float, sign: float = 1.0) -> float | None:
        return None if normalised is None else sign * normalised * limit

    ext = msg.enabled_extensions
    roll = _axis(msg.t) if ext & ManualControlExtension.ROLL_T else None
    pitch = _axis(msg.s) if ext & ManualControlExtension.PITCH_S else None
    nu = (scaled(_axis(msg.x), limits[0]), scaled(_axis(msg.y), limits[1]),
          scaled(_axis(msg.z, centered_at_500=z_centered_at_500), limits[2], -1.0),
          scaled(roll, limits[3]), scaled(pitch, limits[4]), scaled(_axis(msg.r), limits[5]))
    return ManualTwist(nu_B=nu, buttons=(msg.buttons & 0xFFFF) | ((msg.buttons2 & 0xFFFF) << 16))
