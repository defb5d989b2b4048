"""One operator in control (MAVLink's operator-control microservice, single owner), on the in-memory
pair: a second ground station cannot move the vehicle until it takes control; the owner's link loss
is a GCS-loss failsafe."""

from __future__ import annotations

import pytest

from gcs_bridge.testing import SystemPair
from protocols.mavlink import events as ev
from protocols.mavlink.codec import MavlinkCodec
from protocols.mavlink.enums import GcsControlStatusFlags, MavCmd, MavResult

OWNER, OTHER = 255, 254
REQUEST = MavCmd.REQUEST_OPERATOR_CONTROL


class SecondStation:
    """Another GCS on the same link (its frames carry system id 254)."""

    def __init__(self, pair: SystemPair) -> None:
        self.pair = pair
        self.codec = MavlinkCodec(OTHER, 190)

    def send(self, event: ev.MavlinkEvent) -> None:
        self.pair.gcs.send_raw(self.codec.encode(event))

    def command(self, command: int, *params: float) -> None:
        p = (*params, *(0.0,) * (7 - len(params)))
        self.send(ev.CommandLong(command=command, params=(p[0], p[1], p[2], p[3], p[4], p[5], p[6]),
                                 target_system=1, target_component=1))

    def velocity(self, u: float) -> None:
        self.send(ev.SetPositionTargetLocalNed(time_boot_ms=0, coordinate_frame=12, type_mask=1479,
                                               velocity_m_s=(u, 0.0, 0.0), target_system=1, target_component=1))

    def acks(self, since: float) -> list[tuple[int, int]]:
        return [(e.command, e.result) for t, e in self.pair.gcs.timed(ev.CommandAck, since) if e.target_system == OTHER]


def armed_pair() -> tuple[SystemPair, SecondStation]:
    pair = SystemPair("bluerov2_heavy")
    pair.gcs.arm_when_ready()
    assert pair.bridge_view().operator_system_id == OWNER      # the first station to arm controls the vehicle
    return pair, SecondStation(pair)


def test_a_second_station_cannot_move_the_vehicle_while_another_is_in_control():
    pair, other = armed_pair()
    t = pair.now

    def both(p: SystemPair) -> None:
        p.gcs.velocity(0.3, 0.0, 0.0)
        other.velocity(-0.2)
    pair.run(3.0, every=both, every_s=0.05)
    assert pair.bridge_view().nu_d[0] == pytest.approx(0.3, abs=1e-6)   # only the owner's setpoint acts
    assert pair.truth_twist()[0] == pytest.approx(0.3, abs=0.03)
    assert pair.core.counters.not_in_control >= 55
    texts = [x for x in pair.gcs.texts(t) if "GCS 254 ignored" in x]
    assert 1 <= len(texts) <= 4                                         # told, rate-limited
    other.command(MavCmd.COMPONENT_ARM_DISARM, 0.0)                    # nor disarm it, nor set its mode
    other.command(MavCmd.DO_SET_MODE, 1.0, 4.0, 3.0)
    assert other.acks(t) == [(400, MavResult.NOT_IN_CONTROL), (176, MavResult.NOT_IN_CONTROL)]
    assert pair.bridge_view().armed
    other.send(ev.ParamSet(param_id="MAX_U", value=0.1, param_type=9, target_system=1, target_component=1))
    assert pair.core.settings.max_twist[0] != pytest.approx(0.1)
    echo = pair.gcs.of_type(ev.ParamValue)[-1]
    assert echo.param_id == "MAX_U" and echo.value == pytest.approx(float(pair.core.settings.max_twist[0]))
    other.command(MavCmd.REQUEST_MESSAGE, 148)                         # telemetry requests stay open to all
    assert (512, MavResult.ACCEPTED) in other.acks(t)


def test_takeover_is_refused_and_the_owner_told_until_the_owner_allows_it():
    pair, other = armed_pair()
    t = pair.now
    other.command(REQUEST, 1.0, 0.0, 5.0)
    assert other.acks(t) == [(REQUEST, MavResult.FAILED)]
    (notice,) = [e for e in pair.gcs.of_type(ev.CommandLong, t) if e.command == REQUEST]
    assert notice.target_system == OWNER and notice.params[3] == OTHER and notice.params[2] == 5.0
    pair.gcs.command(REQUEST, 1.0, 1.0)                                # the owner allows takeover
    status = pair.gcs.of_type(ev.ControlStatus)[-1]
    assert status.gcs_main == OWNER and status.flags & GcsControlStatusFlags.TAKEOVER_ALLOWED
    other.command(REQUEST, 1.0, 0.0)
    assert other.acks(t)[-1] == (REQUEST, MavResult.ACCEPTED)
    assert pair.bridge_view().operator_system_id == OTHER
    t = pair.now

    def both(p: SystemPair) -> None:
        p.gcs.velocity(0.3, 0.0, 0.0)
        other.velocity(-0.2)
    pair.run(1.0, every=both, every_s=0.05)
    assert pair.bridge_view().nu_d[0] == pytest.approx(-0.2, abs=1e-6)  # now the second station flies
    pair.gcs.arm()
    assert (400, MavResult.NOT_IN_CONTROL) in pair.gcs.acks(t)


def test_control_is_released_on_disarm_and_streamed_at_1_hz():
    pair, other = armed_pair()
    t = pair.now
    pair.run(2.05)
    statuses = pair.gcs.of_type(ev.ControlStatus, t)
    assert len(statuses) == 2 and all(s.gcs_main == OWNER for s in statuses)
    assert all(s.flags & GcsControlStatusFlags.SYSTEM_MANAGER for s in statuses)
    assert not statuses[-1].flags & GcsControlStatusFlags.TAKEOVER_ALLOWED
    pair.gcs.disarm()
    assert pair.gcs.of_type(ev.ControlStatus)[-1].gcs_main == 0 and pair.bridge_view().operator_system_id == 0
    other.command(REQUEST, 0.0)                                        # releasing what it does not own
    assert other.acks(t)[-1] == (REQUEST, MavResult.NOT_IN_CONTROL)
    other.command(REQUEST, 1.0, 0.0)                                   # nobody in control: granted
    assert other.acks(t)[-1] == (REQUEST, MavResult.ACCEPTED) and pair.bridge_view().operator_system_id == OTHER


def test_losing_the_owners_heartbeat_holds_then_disarms():
    pair = SystemPair("bluerov2_heavy", gcs_heartbeat_period_s=None)
    pair.gcs.arm_when_ready()
    pair.gcs.heartbeat()
    start = pair.now
    pair.run(2.0, every=lambda p: p.gcs.velocity(0.3, 0.0, 0.0), every_s=0.05)   # no heartbeat since start
    assert pair.bridge_view().state.mode.value == "offboard" and pair.bridge_view().armed
    t_hold, _ = pair.run_until(lambda e: isinstance(e, ev.StatusText) and "lost: holding" in e.text, 5.0,
                                  every=lambda p: p.gcs.velocity(0.3, 0.0, 0.0))
    assert 3.0 < t_hold - start <= 3.0 + 0.01
    assert pair.bridge_view().state.mode.value == "hold" and pair.bridge_view().armed
    assert pair.gcs.of_type(ev.ControlStatus)[-1].gcs_main == 0
    pair.run(2.0)
    assert pair.bridge_view().nu_d[0] == 0.0                                 # holds: zero twist
    t_off, _ = pair.run_until(lambda e: isinstance(e, ev.StatusText) and "GCS lost: disarmed" in e.text, 12.0)
    assert t_off - t_hold == pytest.approx(10.0, abs=0.01) and not pair.bridge_view().armed
