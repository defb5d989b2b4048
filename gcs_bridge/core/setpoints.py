"""The setpoint stream (pure): intake and clamping, ν̇_d from the stream, and the ramp after its loss.

Setpoints arrive as partial body twists (MAVLink SET_POSITION_TARGET_LOCAL_NED, SET_ATTITUDE_TARGET,
MANUAL_CONTROL, a zenoh command) over the full 6-DOF twist [u, v, w, p, q, r] (body FRD); the
controlled DOFs are selected from it at the end. What the mask says is what a message means: a
SET_POSITION_TARGET_LOCAL_NED owns u, v, w and r, a SET_ATTITUDE_TARGET owns p and q, and each sets a
component it owns but its type_mask ignores to zero — an ignored component is never a stale one from an
earlier message. SET_ATTITUDE_TARGET's yaw rate, when used, sets r too; ignored, it leaves r to the
velocity stream. The other components keep their values, so a velocity stream and a body-rate stream
combine (MAVSDK's and the scripted GCS's way of sending all six).
MANUAL_CONTROL and zenoh commands set the axes they carry. What the bridge cannot fly — an absolute
yaw, an attitude target — is refused with the reason (`unflyable`), never dropped in silence.

ν̇_d is the stream's own derivative: per component, the difference of successive setpoints over the
interval between the arrivals that set it, through the first-order filter of
`gcs_bridge.control.rate_filter`, held between arrivals. Per component, because a velocity stream and a
body-rate stream arrive as two messages: a shared interval would give p and q no rate whenever their
message follows the velocity one closely (they were not set in the long interval, and the short one is
one setpoint split in two).
The interval is measured on the vehicle's clock when the caller gives one (the bridge does once
telemetry flows), so that a lockstep simulator running faster or slower than real time gets the
same ν̇_d as in real time; arrivals stamped on different clocks give no rate.
Differentiating the held ν_d at the control rate would turn every 20 Hz step into a pulse that M ν̇_d
passes straight to the thrusters. A GCS's acceleration feed-forward, when it sends one, replaces the
linear part.

Whether the stream is live, ramping or stopped is the vehicle state's (`vehicle_state.SetpointStream`);
this module keeps the numbers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.control.rate_filter import first_order_gain
from gcs_bridge.core.vehicle_state import SetpointStream
from protocols.mavlink.setpoints import ManualTwist, RatesCommand, TwistCommand

Array = NDArray[np.float64]
Reduce = Callable[[Array], Array]   # full 6-DOF vector -> the controlled DOFs

#: arrivals setting a component closer than this are one setpoint sent twice, not a rate
MIN_RATE_INTERVAL_S = 1e-3
#: a component unset for longer than this many of its own intervals is held, and its rate is zero
STALE_RATE_INTERVALS = 2.0

_ZERO6 = np.zeros(6)
_ZERO6.flags.writeable = False


#: the components of the 6-DOF twist each mask-carrying message owns (ignored ones are set to zero)
TWIST_COMPONENTS = (0, 1, 2, 5)    # SET_POSITION_TARGET_LOCAL_NED: vx, vy, vz, yaw_rate
RATE_COMPONENTS = (3, 4)           # SET_ATTITUDE_TARGET: body roll and pitch rates (its yaw rate: r when used)


def unflyable(cmd: TwistCommand | RatesCommand | ManualTwist) -> str | None:
    """Why a velocity controller cannot follow ``cmd`` as sent, or None. (SET_ATTITUDE_TARGET's thrust,
    which MAVSDK always sends, has no meaning for a fully actuated vehicle and is not looked at.)"""
    if isinstance(cmd, TwistCommand) and cmd.yaw_rad is not None:
        return "absolute yaw is not flown: set YAW_IGNORE (1024), send yaw_rate"
    if isinstance(cmd, RatesCommand) and cmd.q is not None:
        return "attitude targets are not flown: set ATTITUDE_IGNORE (128), send body rates"
    return None


@dataclass(frozen=True, slots=True)
class Intake:
    """What one accepted setpoint did."""

    clamped: bool          # some component was beyond its MAX_* limit and was clamped


class SetpointStreamData:
    """The numbers of the setpoint stream; the caller says which `SetpointStream` state it is in."""

    __slots__ = ("_derivative_cutoff_hz", "_reduce", "_reduced", "feed_forward", "lost_at_s", "rate_clock",
                 "rate_intervals_s", "rate_stamps_s", "received_s", "twist", "twist_at_loss", "twist_rate")

    def __init__(self, reduce: Reduce, derivative_cutoff_hz: float) -> None:
        self._reduce = reduce
        self._derivative_cutoff_hz = derivative_cutoff_hz
        self.twist: Array = _ZERO6                # the commanded 6-DOF body twist
        self.twist_rate: Array = _ZERO6           # its filtered derivative
        self.feed_forward: Array | None = None    # the GCS's ν̇_d (controlled DOFs), when it sent one
        self.received_s: float | None = None      # arrival of the latest setpoint (shell clock)
        self.rate_clock: bool | None = None       # the stamps below are on the vehicle's clock (else the shell's)
        self.rate_stamps_s = np.full(6, np.nan)   # per component: when a setpoint last set it, for ν̇_d
        self.rate_intervals_s = np.full(6, np.nan)   # per component: the interval its rate was last taken over
        self.lost_at_s: float | None = None       # when the stream was declared lost
        self.twist_at_loss: Array = _ZERO6
        # the last (6-DOF vector, its controlled DOFs) per held vector: the twist and its rate change at the
        # setpoint rate, but are read at every control step
        self._reduced: dict[str, tuple[Array, Array]] = {}

    def accept(self, cmd: TwistCommand | RatesCommand | ManualTwist, limit: Array, stream: SetpointStream,
               now: float, vehicle_clock_s: float | None = None) -> Intake:
        """Merge one setpoint into the twist (``limit``: 6-DOF MAX_* values; ``stream``: the state
        before this setpoint; ``vehicle_clock_s``: its arrival on the vehicle's clock, if known)."""
        live = stream is SetpointStream.LIVE
        twist = self.twist.copy() if live else np.zeros(6)
        feed_forward: Array | None = None
        owned: list[int]
        if isinstance(cmd, TwistCommand):
            u, v, w = cmd.linear_m_s_B or (None, None, None)
            owned = list(TWIST_COMPONENTS)
            for i, value in zip(TWIST_COMPONENTS, (u, v, w, cmd.yaw_rate_rad_s), strict=True):
                twist[i] = 0.0 if value is None else value
            if cmd.linear_accel_m_s2_B is not None:
                feed_forward = np.zeros(6)
                feed_forward[:3] = [a or 0.0 for a in cmd.linear_accel_m_s2_B]
        elif isinstance(cmd, ManualTwist):
            owned = [i for i, value in enumerate(cmd.nu_B) if value is not None]
            for i in owned:
                twist[i] = cmd.nu_B[i]
        else:
            p, q, r = cmd.body_rates_rad_s
            owned = list(RATE_COMPONENTS)
            for i, value in zip(RATE_COMPONENTS, (p, q), strict=True):
                twist[i] = 0.0 if value is None else value
            if r is not None:
                twist[5] = r
                owned.append(5)
        clamped = np.clip(twist, -limit, limit)
        self._update_rate(clamped, owned, live, vehicle_clock_s is not None,
                          vehicle_clock_s if vehicle_clock_s is not None else now)
        self.twist = clamped
        if feed_forward is not None:
            feed_forward[3:] = self.twist_rate[3:]
            self.feed_forward = self._reduce(feed_forward)
        else:
            self.feed_forward = None
        self.received_s = now
        self.lost_at_s = None
        return Intake(clamped=bool(np.any(clamped != twist)))

    def _update_rate(self, clamped: Array, owned: list[int], live: bool, on_vehicle_clock: bool,
                     stamp_s: float) -> None:
        """ν̇_d of the components this setpoint set, each over the interval since a setpoint last set it on
        the same clock. The others are held while their own stream is on time (two streams interleave) and
        zeroed once a component has gone unset for more than `STALE_RATE_INTERVALS` of its own interval:
        its value is then held, and a held value has no rate. A new stream starts without a rate; a change
        of clock holds the rate and measures no interval across it."""
        if not live:
            self.twist_rate = _ZERO6
        if not live or self.rate_clock != on_vehicle_clock:
            self.rate_stamps_s = np.full(6, np.nan)
            self.rate_intervals_s = np.full(6, np.nan)
            self.rate_clock = on_vehicle_clock
        rate = self.twist_rate.copy()
        for i in range(6):
            gap = stamp_s - self.rate_stamps_s[i]          # nan when the component has no earlier stamp
            if i not in owned:
                if gap > STALE_RATE_INTERVALS * self.rate_intervals_s[i]:
                    rate[i] = 0.0
                continue
            if gap > MIN_RATE_INTERVAL_S:
                alpha = first_order_gain(self._derivative_cutoff_hz, gap)
                rate[i] += alpha * ((clamped[i] - self.twist[i]) / gap - rate[i])
                self.rate_intervals_s[i] = gap
            self.rate_stamps_s[i] = stamp_s
        self.twist_rate = rate

    def expired(self, now: float, timeout_s: float) -> bool:
        return self.received_s is not None and now - self.received_s > timeout_s

    def lose(self, timeout_s: float) -> None:
        """The stream is lost: ramp from the last twist, as of the moment the timeout ran out."""
        assert self.received_s is not None
        self.lost_at_s = self.received_s + timeout_s
        self.twist_at_loss = self.twist
        self.clear()

    def clear(self) -> None:
        """Zero twist and rates (loss, HOLD)."""
        self.twist = _ZERO6
        self.twist_rate = _ZERO6
        self.feed_forward = None

    def ramp_factor(self, now: float, ramp_s: float) -> float:
        """1 → 0 over ``ramp_s`` after the loss."""
        if self.lost_at_s is None or ramp_s <= 0:
            return 0.0
        return max(0.0, 1.0 - (now - self.lost_at_s) / ramp_s)

    def nu_d(self, stream: SetpointStream, now: float, ramp_s: float) -> Array:
        """ν_d for the controlled DOFs: the latest setpoint, held between setpoints (extrapolating along
        ν̇_d would overshoot every step command), ramped to zero after a loss."""
        if stream is SetpointStream.LIVE:
            return self._held_reduced("twist", self.twist)
        if stream is SetpointStream.RAMPING:
            return self._reduce(self.twist_at_loss * self.ramp_factor(now, ramp_s))
        return self._reduce(_ZERO6)

    def nu_d_dot(self, stream: SetpointStream, ramp_s: float) -> Array:
        """ν̇_d for the controlled DOFs: the GCS's feed-forward when it sent one, else the stream's rate."""
        if stream is SetpointStream.LIVE:
            return self.feed_forward if self.feed_forward is not None else self._held_reduced("rate", self.twist_rate)
        if stream is SetpointStream.RAMPING and ramp_s > 0:
            return self._reduce(-self.twist_at_loss / ramp_s)
        return self._reduce(_ZERO6)

    def _held_reduced(self, name: str, full: Array) -> Array:
        """``reduce(full)`` for a held vector, computed once per vector (read-only: it is handed out again)."""
        cached = self._reduced.get(name)
        if cached is not None and cached[0] is full:
            return cached[1]
        reduced = self._reduce(full)
        reduced.flags.writeable = False
        self._reduced[name] = (full, reduced)
        return reduced


__all__ = ["MIN_RATE_INTERVAL_S", "RATE_COMPONENTS", "STALE_RATE_INTERVALS", "TWIST_COMPONENTS", "Intake",
           "SetpointStreamData", "unflyable"]
