"""gcs_bridge.core.setpoints: merging partial setpoints, clamping, ν̇_d from the stream, the loss ramp."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_bridge.core.setpoints import SetpointStreamData
from gcs_bridge.core.vehicle_state import SetpointStream
from protocols.mavlink.enums import MavFrame
from protocols.mavlink.setpoints import ManualTwist, RatesCommand, TwistCommand

LIVE, NONE, RAMPING = SetpointStream.LIVE, SetpointStream.NONE, SetpointStream.RAMPING
LIMIT = np.array([1.0, 1.0, 1.0, 2.0, 2.0, 2.0])
CUTOFF_HZ = 5.0


def stream() -> SetpointStreamData:
    return SetpointStreamData(lambda full: full[[0, 1, 5]], CUTOFF_HZ)   # a 3-DOF u, v, r vessel


def velocity(u: float, v: float = 0.0, r: float | None = None,
             accel: tuple[float | None, float | None, float | None] | None = None) -> TwistCommand:
    return TwistCommand(linear_m_s_B=(u, v, None), yaw_rate_rad_s=r, linear_accel_m_s2_B=accel,
                        coordinate_frame=MavFrame.BODY_FRD)


def test_partial_setpoints_merge_and_a_new_stream_starts_from_zero():
    s = stream()
    s.accept(velocity(0.3, 0.1), LIMIT, NONE, 0.0)
    s.accept(RatesCommand(body_rates_rad_s=(None, None, 0.5), thrust=None), LIMIT, LIVE, 0.0005)
    np.testing.assert_allclose(s.twist, [0.3, 0.1, 0, 0, 0, 0.5])
    s.accept(ManualTwist(nu_B=(None, -0.2, None, None, None, None), buttons=0), LIMIT, NONE, 0.5)
    np.testing.assert_allclose(s.twist, [0, -0.2, 0, 0, 0, 0])     # not LIVE before: the old components are gone


def test_components_beyond_the_limit_are_clamped_and_reported():
    s = stream()
    assert s.accept(velocity(1.5, -0.2), LIMIT, NONE, 0.0).clamped
    np.testing.assert_allclose(s.nu_d(LIVE, 0.0, 1.0), [1.0, -0.2, 0.0])
    assert not s.accept(velocity(0.9), LIMIT, LIVE, 0.05).clamped


def test_the_rate_is_the_filtered_difference_quotient_held_between_arrivals():
    s = stream()
    s.accept(velocity(0.0), LIMIT, NONE, 0.0)
    s.accept(velocity(0.1), LIMIT, LIVE, 0.05)
    alpha = 1.0 - math.exp(-2.0 * math.pi * CUTOFF_HZ * 0.05)
    np.testing.assert_allclose(s.nu_d_dot(LIVE, 1.0), [alpha * 0.1 / 0.05, 0.0, 0.0])
    s.accept(velocity(0.1), LIMIT, LIVE, 0.0502)                    # 0.2 ms later: the same setpoint split in two
    np.testing.assert_allclose(s.nu_d_dot(LIVE, 1.0), [alpha * 0.1 / 0.05, 0.0, 0.0])


def test_a_feed_forward_replaces_the_linear_rate_and_keeps_the_angular_one():
    s = stream()
    s.accept(velocity(0.0, r=0.0), LIMIT, NONE, 0.0)
    s.accept(velocity(0.0, r=0.2, accel=(0.4, None, None)), LIMIT, LIVE, 0.1)
    rate = s.nu_d_dot(LIVE, 1.0)
    assert rate[0] == pytest.approx(0.4) and rate[1] == 0.0 and rate[2] > 0.0
    s.accept(velocity(0.0, r=0.2), LIMIT, LIVE, 0.2)                # no acceleration: back to the stream's rate
    assert s.nu_d_dot(LIVE, 1.0)[0] == 0.0


def test_after_a_loss_nu_d_ramps_from_the_last_twist_and_its_rate_is_the_ramps():
    s = stream()
    s.accept(velocity(0.4, 0.2), LIMIT, NONE, 0.0)
    assert s.expired(1.01, 1.0) and not s.expired(0.99, 1.0)
    s.lose(1.0)
    assert s.lost_at_s == 1.0 and np.all(s.twist == 0)
    np.testing.assert_allclose(s.nu_d(RAMPING, 1.5, 1.0), [0.2, 0.1, 0.0])
    np.testing.assert_allclose(s.nu_d_dot(RAMPING, 1.0), [-0.4, -0.2, 0.0])
    assert s.ramp_factor(2.0, 1.0) == 0.0 and s.ramp_factor(1.25, 1.0) == pytest.approx(0.75)
    np.testing.assert_allclose(s.nu_d(SetpointStream.STOPPED, 2.5, 1.0), 0.0)
    assert s.ramp_factor(1.0, 0.0) == 0.0                            # no ramp: zero at once


def test_a_component_the_mask_ignores_is_zero_not_the_last_value_sent():
    s = stream()
    s.accept(velocity(0.3, r=0.4), LIMIT, NONE, 0.0)                # MAVSDK: mask 1479, yaw rate in use
    s.accept(velocity(0.3, r=None), LIMIT, LIVE, 0.05)              # MAVProxy: mask 4039, yaw rate ignored
    np.testing.assert_allclose(s.twist, [0.3, 0, 0, 0, 0, 0])
    s.accept(RatesCommand(body_rates_rad_s=(0.1, 0.2, 0.3), thrust=0.5), LIMIT, LIVE, 0.1)
    s.accept(RatesCommand(body_rates_rad_s=(None, 0.2, 0.3), thrust=None), LIMIT, LIVE, 0.15)
    np.testing.assert_allclose(s.twist, [0.3, 0, 0, 0, 0.2, 0.3])   # p ignored: zero; u from the velocity stream
    s.accept(velocity(0.3, r=0.25), LIMIT, LIVE, 0.2)
    s.accept(RatesCommand(body_rates_rad_s=(0.1, 0.0, None), thrust=None), LIMIT, LIVE, 0.25)
    np.testing.assert_allclose(s.twist, [0.3, 0, 0, 0.1, 0, 0.25])  # a rates stream ignoring yaw leaves r alone


def test_what_a_velocity_controller_cannot_fly_is_named():
    from gcs_bridge.core.setpoints import unflyable

    yaw = TwistCommand(linear_m_s_B=(0.3, 0.0, 0.0), yaw_rate_rad_s=None, linear_accel_m_s2_B=None,
                       coordinate_frame=MavFrame.BODY_FRD, yaw_rad=1.0)
    assert "absolute yaw" in (unflyable(yaw) or "")
    attitude = RatesCommand(body_rates_rad_s=(0.0, 0.0, 0.1), thrust=0.5, q=(1.0, 0.0, 0.0, 0.0))
    assert "attitude" in (unflyable(attitude) or "")
    assert unflyable(velocity(0.3, r=0.1)) is None
    assert unflyable(RatesCommand(body_rates_rad_s=(0.0, 0.0, 0.1), thrust=0.5)) is None   # MAVSDK's thrust


def test_on_the_vehicle_clock_the_rate_uses_its_interval_and_mixed_clocks_give_none():
    s = stream()
    s.accept(velocity(0.0), LIMIT, NONE, 100.0, vehicle_clock_s=7.0)
    s.accept(velocity(0.1), LIMIT, LIVE, 100.005, vehicle_clock_s=7.05)    # 10x faster than real time
    alpha = 1.0 - math.exp(-2.0 * math.pi * CUTOFF_HZ * 0.05)
    np.testing.assert_allclose(s.nu_d_dot(LIVE, 1.0), [alpha * 0.1 / 0.05, 0.0, 0.0])
    s.accept(velocity(0.3), LIMIT, LIVE, 100.010)                          # the shell's clock: no common interval
    np.testing.assert_allclose(s.nu_d_dot(LIVE, 1.0), [alpha * 0.1 / 0.05, 0.0, 0.0])


def rates(p: float, q: float) -> RatesCommand:
    return RatesCommand(body_rates_rad_s=(p, q, None), thrust=None)


def test_a_velocity_stream_and_a_body_rate_stream_each_get_their_own_rate():
    """MAVSDK's and excite's way: SET_POSITION_TARGET then SET_ATTITUDE_TARGET 0.2 ms after it, every 50 ms.
    The rates stream's components are differentiated over their own 50 ms, not lost in the 0.2 ms."""
    s = SetpointStreamData(lambda full: full, CUTOFF_HZ)
    alpha = 1.0 - math.exp(-2.0 * math.pi * CUTOFF_HZ * 0.05)
    s.accept(velocity(0.0), LIMIT, NONE, 0.0)
    s.accept(rates(0.0, 0.0), LIMIT, LIVE, 0.0002)
    s.accept(velocity(0.1), LIMIT, LIVE, 0.05)
    s.accept(rates(0.2, -0.1), LIMIT, LIVE, 0.0502)
    np.testing.assert_allclose(s.nu_d_dot(LIVE, 1.0), alpha * np.array([0.1, 0, 0, 0.2, -0.1, 0]) / 0.05)
    s.accept(velocity(0.1), LIMIT, LIVE, 0.1)        # the velocity message leaves the rates' rate alone
    expected_p = alpha * 0.2 / 0.05
    assert s.nu_d_dot(LIVE, 1.0)[3] == pytest.approx(expected_p)
    assert s.nu_d_dot(LIVE, 1.0)[0] == pytest.approx(alpha * 0.1 / 0.05 * (1.0 - alpha))
    s.accept(velocity(0.1), LIMIT, LIVE, 0.15)       # rates stream silent for 0.0998 s < 2 x 0.05: held
    assert s.nu_d_dot(LIVE, 1.0)[3] == pytest.approx(expected_p)
    s.accept(velocity(0.1), LIMIT, LIVE, 0.2)        # 0.1498 s > 2 x its 0.05 s: p is held, so no rate
    np.testing.assert_allclose(s.nu_d_dot(LIVE, 1.0)[3:5], 0.0)
    np.testing.assert_allclose(s.twist[3:5], [0.2, -0.1])
