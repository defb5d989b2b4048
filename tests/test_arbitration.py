"""gcs_bridge.core.arbitration: MAVLink priority while alive, one zenoh source at a time, sequence ordering;
and the arbiter in front of a real BridgeCore."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gcs_bridge.core.arbitration import SequenceFilter, SetpointArbiter
from gcs_bridge.core.bridge import BridgeCore
from gcs_bridge.model import load_vehicle
from protocols.mavlink import events as ev
from protocols.zenoh_schema import SetpointSource
from tests.conftest import VEHICLES


def test_zenoh_alone_is_accepted():
    a = SetpointArbiter(timeout_s=1.0)
    assert a.active(0.0) == (SetpointSource.NONE, "")
    assert a.offer_zenoh("planner", 0.0).accepted
    assert a.active(0.5) == (SetpointSource.ZENOH, "planner")
    assert a.active(1.5) == (SetpointSource.NONE, "")


def test_mavlink_has_priority_while_alive_then_zenoh_takes_over():
    a = SetpointArbiter(timeout_s=1.0)
    assert a.offer_zenoh("planner", 0.0).accepted
    a.mavlink_setpoint(0.1)                             # the person at the GCS takes over at once
    assert a.active(0.1) == (SetpointSource.MAVLINK, "mavlink")
    d = a.offer_zenoh("planner", 0.2)
    assert not d.accepted and "MAVLink" in d.reason
    assert not a.offer_zenoh("planner", 1.1).accepted   # exactly at the timeout: still alive
    assert a.offer_zenoh("planner", 1.11).accepted      # GCS silent longer than the timeout
    assert a.active(1.2) == (SetpointSource.ZENOH, "planner")
    assert a.stats.zenoh_refused_mavlink == 2 and a.stats.zenoh_accepted == 2


def test_one_zenoh_source_at_a_time():
    a = SetpointArbiter(timeout_s=0.5)
    assert a.offer_zenoh("a", 0.0).accepted
    d = a.offer_zenoh("b", 0.1)
    assert not d.accepted and "'a' holds" in d.reason
    assert a.offer_zenoh("a", 0.4).accepted             # the holder keeps refreshing its claim
    assert not a.offer_zenoh("b", 0.8).accepted
    assert a.offer_zenoh("b", 0.95).accepted            # a silent for > 0.5 s
    assert a.active(1.0) == (SetpointSource.ZENOH, "b")
    assert not a.offer_zenoh("a", 1.0).accepted
    assert a.stats.handovers == 1


def test_timeout_follows_the_parameter():
    a = SetpointArbiter(timeout_s=1.0)
    a.mavlink_setpoint(0.0)
    a.timeout_s = 0.2                                   # SP_TIMEOUT changed by PARAM_SET
    assert a.offer_zenoh("z", 0.3).accepted


def test_sequence_filter_orders_per_source_and_accepts_restarts():
    f = SequenceFilter(restart_after_s=1.0)
    assert f.accept("a", 5, 0.0)
    assert not f.accept("a", 5, 0.01)                   # duplicate
    assert not f.accept("a", 4, 0.02)                   # reordered
    assert f.accept("a", 6, 0.03)
    assert f.accept("b", 0, 0.03)                       # independent sources
    assert f.accept("a", 0, 2.0)                        # silent > 1 s: a restarted sender
    assert f.accept("a", 2**32 - 1, 2.01) is False      # one behind 0 (wrapping): old
    assert f.dropped == 3


def test_sequence_filter_wraps():
    f = SequenceFilter()
    assert f.accept("a", 2**32 - 2, 0.0)
    assert f.accept("a", 2**32 - 1, 0.0)
    assert f.accept("a", 0, 0.0)
    assert f.accept("a", 1, 0.0)


def test_sequence_filter_forgets_the_longest_silent_source():
    f = SequenceFilter(restart_after_s=100.0, max_sources=2)
    f.accept("a", 10, 0.0)
    f.accept("b", 10, 1.0)
    f.accept("c", 10, 2.0)                              # evicts a
    assert f.accept("a", 1, 3.0)                        # a is new again
    assert not f.accept("c", 10, 3.0)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["mav", "z1", "z2"]), st.floats(0, 0.3)), max_size=40))
def test_never_two_sources_alive_in_the_decision(events):
    """Property: at any time at most one zenoh source is accepted while another is alive, and no
    zenoh source is accepted while MAVLink is alive."""
    a = SetpointArbiter(timeout_s=0.5)
    t = 0.0
    last_mav = last_zenoh = -1e9
    holder = None
    for who, dt in events:
        t += dt
        if who == "mav":
            a.mavlink_setpoint(t)
            last_mav = t
            continue
        accepted = a.offer_zenoh(who, t).accepted
        if accepted:
            assert t - last_mav > 0.5
            assert holder in (None, who) or t - last_zenoh > 0.5
            holder, last_zenoh = who, t


def _core_with_telemetry() -> BridgeCore:
    core = BridgeCore(load_vehicle(VEHICLES / "bluerov2_heavy.toml"))
    core.on_vehicle(ev.Odometry(time_usec=10_000, frame_id=1, child_frame_id=12, position_m=(0, 0, 0),
                                q=(1, 0, 0, 0), velocity_m_s=(0, 0, 0), angular_velocity_rad_s=(0, 0, 0)), 0.0)
    core.accept_twist((0.0, 0.0, 0.0, 0.0, 0.0, 0.0), 0.0)     # a live stream, so OFFBOARD may be entered
    core.on_gcs(ev.CommandLong(command=176, params=(1.0, 6.0, 0, 0, 0, 0, 0), target_system=1, target_component=1),
                0.0)
    return core


def test_arbiter_in_front_of_a_core():
    """The recommended wiring: MAVLink setpoints straight to the core (noted when accepted), zenoh ones
    only when the arbiter agrees."""
    core = _core_with_telemetry()
    arbiter = SetpointArbiter(timeout_s=core.settings.setpoint_timeout_s)

    def mavlink(u: float, now: float) -> None:
        out = core.on_gcs(ev.SetPositionTargetLocalNed(time_boot_ms=0, target_system=1, target_component=1,
                                                       coordinate_frame=12, type_mask=1479, position_m=(0, 0, 0),
                                                       velocity_m_s=(u, 0, 0), acceleration_m_s2=(0, 0, 0),
                                                       yaw_rad=0, yaw_rate_rad_s=0), now)
        if out.setpoint_accepted:
            arbiter.mavlink_setpoint(now)

    def zenoh(u: float, now: float) -> bool:
        if arbiter.offer_zenoh("planner", now).accepted:
            core.accept_twist((u, None, None, None, None, None), now)
            return True
        return False

    assert zenoh(0.2, 0.0)
    assert core.view().twist_setpoint_B[0] == 0.2
    mavlink(0.5, 0.1)
    assert not zenoh(0.2, 0.2)
    assert core.view().twist_setpoint_B[0] == 0.5
    core.tick(1.2)                                      # the GCS went silent: the core starts its ramp
    assert core.view().state.setpoint_lost
    assert zenoh(0.3, 1.2)
    # from zero, not the GCS's components
    np.testing.assert_allclose(core.view().twist_setpoint_B, [0.3, 0, 0, 0, 0, 0])
