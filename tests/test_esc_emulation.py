"""The pure ESC parts: the simulator's emulated ESCs and the bridge's ESC health tracker."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_bridge.core.esc_health import EscHealth, EscHealthConfig, StatusVerdict
from protocols.dronecan import (
    HEALTH_ERROR,
    HEALTH_OK,
    DronecanDecoder,
    DronecanPublisher,
    EscStatus,
    NodeStatus,
)
from sim_vehicle.config import ScenarioError
from sim_vehicle.esc_emulation import EmulatedEsc, EscBank, EscFailure, impostor_node_id


def raw(values, node=10, publisher=None):  # type: ignore[no-untyped-def]
    return (publisher or DronecanPublisher(node)).raw_command(values)


def run(bank: EscBank, t0: float, t1: float, dt: float = 0.01, command=None):  # type: ignore[no-untyped-def]
    """Step the bank's clock from t0 to t1, feeding ``command`` (a RawCommand list) every step."""
    pub = DronecanPublisher(10)
    frames_out = []
    t = t0
    while t < t1 - 1e-9:
        if command is not None:
            for f in raw(command, publisher=pub):
                bank.receive(f, t)
        frames_out.extend((t, f) for f in bank.frames_due(t))
        t += dt
    return frames_out


# ------------------------------------------------------------------ emulated ESCs
def test_esc_applies_its_slot_and_stops_after_its_command_timeout():
    bank = EscBank(range(4), cmd_ttl_s=0.2)
    run(bank, 0.0, 0.5, command=[0, 4096, -8191, 8191])
    cmd = bank.actuator_command(0.5)
    assert cmd is not None and cmd.armed
    assert cmd.controls[:4] == pytest.approx([0.0, 4096 / 8191, -1.0, 1.0])
    assert bank.actuator_command(0.49 + 0.15) is not None
    assert bank.actuator_command(0.49 + 0.25) is None           # 200 ms without a command: motors off
    assert bank.stats.timeouts == 4


def test_zero_commands_mean_motors_off_and_a_short_array_leaves_other_escs_alone():
    bank = EscBank(range(4))
    run(bank, 0.0, 0.1, command=[0, 0, 0, 0])
    assert bank.actuator_command(0.1) is None
    run(bank, 0.1, 0.2, command=[8191])                         # only slot 0 present
    cmd = bank.actuator_command(0.2)
    assert cmd is not None and cmd.controls[0] == 1.0 and not cmd.controls[1:].any()


def test_status_at_10_hz_and_node_status_at_1_hz_from_node_20_plus_index():
    bank = EscBank([0, 3])
    out = run(bank, 0.0, 2.0, command=[0, 0, 0, 4096])
    decoder = DronecanDecoder()
    messages = [decoder.feed(f, t) for t, f in out]
    statuses = [m for m in messages if isinstance(m, EscStatus)]
    beats = [m for m in messages if isinstance(m, NodeStatus)]
    assert sum(s.esc_index == 3 for s in statuses) == 20 and sum(s.esc_index == 0 for s in statuses) == 20
    assert len(beats) == 4 and {b.source_node_id for b in beats} == {20, 23}
    s3 = [s for s in statuses if s.esc_index == 3][-1]
    assert s3.source_node_id == 23 and s3.rpm == round(3800 * 4096 / 8191) and s3.power_rating_pct == 50
    assert decoder.stats.dropped == 0


def test_failure_modes():
    failures = [EscFailure(0, 1.0, "silent"), EscFailure(1, 1.0, "freeze"), EscFailure(2, 1.0, "errors", 2.0)]
    bank = EscBank(range(3), failures=failures)
    before = run(bank, 0.0, 1.0, command=[4096, 4096, 4096])
    after = run(bank, 1.0, 2.0, command=[8191, 8191, 8191])
    cmd = bank.actuator_command(1.99)
    assert cmd is not None
    assert cmd.controls[0] == 0.0                               # silent: off the bus, motor off
    assert cmd.controls[1] == pytest.approx(4096 / 8191)        # freeze: holds the command it had
    assert cmd.controls[2] == 0.0                               # errors: stalled
    decoder = DronecanDecoder()
    senders_after = {m.source_node_id for t, f in after if (m := decoder.feed(f, t)) is not None}
    assert senders_after == {22}                                # only the erroring ESC still talks
    decoder = DronecanDecoder()
    err = [m for t, f in after if isinstance(m := decoder.feed(f, t), EscStatus)]
    assert [s.error_count for s in err] == list(range(1, 11)) and all(s.rpm == 0 for s in err)
    health = [m.health for t, f in after if isinstance(m := decoder.feed(f, t), NodeStatus)]
    assert health == [] or set(health) == {HEALTH_ERROR}
    run(bank, 2.0, 2.5, command=[8191, 8191, 8191])
    cmd = bank.actuator_command(2.5)
    assert cmd is not None and cmd.controls[2] == 1.0            # the error episode ended
    assert cmd.controls[1] == pytest.approx(4096 / 8191)         # still frozen
    del before


def test_unidirectional_esc_clamps_reverse():
    esc = EmulatedEsc(0, node_id=20, reversible=False)
    esc.command(-4000, 0.0)
    assert esc.output(0.0) == 0.0


def test_failure_flag_parsing():
    assert EscFailure.parse("3@5.5:errors") == EscFailure(3, 5.5, "errors")
    assert EscFailure.parse("0@2-4:freeze") == EscFailure(0, 2.0, "freeze", 4.0)
    for bad in ("3@5", "x@1:silent", "1@-1:silent", "1@2:melt", "1@4-3:silent", "1:silent"):
        with pytest.raises(ScenarioError):
            EscFailure.parse(bad)
    with pytest.raises(ScenarioError):
        EscBank([0, 1], failures=[EscFailure(5, 1.0, "silent")])


# ------------------------------------------------------------------ the bridge's ESC health
def status(k: int, errors: int = 0) -> EscStatus:
    return EscStatus(esc_index=k, error_count=errors, source_node_id=20 + k)


def test_health_silence_errors_node_health_and_restore():
    h = EscHealth(3, EscHealthConfig(silence_timeout_s=1.2, silence_periods=0, error_window_s=1.0, restore_hold_s=0.5),
                  start_s=0.0)
    changes = []
    t = 0.0
    while t < 6.0:
        if t < 2.0 or t > 4.0:
            h.on_status(status(0), t)                            # ESC 0: silent from 2 s to 4 s
        h.on_status(status(1, errors=5 if t < 4.0 else 6), t)    # ESC 1: one new error at 4 s
        if t < 0.5:
            h.on_status(status(2), t)
        changes.extend((round(t, 2), c.esc_index, c.healthy) for c in h.update(t))
        t += 0.05
    assert (3.2, 0, False) in changes                            # last heard at 1.95 s, + 1.2 s
    back = [t for t, k, ok in changes if k == 0 and ok]
    assert len(back) == 1 and 4.5 <= back[0] <= 4.65             # heard again at 4.05 s, + 0.5 s hold
    assert changes == sorted(changes)
    kinds = [(k, ok) for _, k, ok in changes]
    assert kinds.count((0, False)) == 1 and kinds.count((0, True)) == 1
    assert (1, False) in kinds and (1, True) in kinds
    assert (2, False) in kinds and (2, True) not in kinds        # silent for good
    assert h.healthy.tolist() == [True, True, False]
    assert h.thruster_mask((2, 0, 1, 2)).tolist() == [False, True, True, False]


def test_error_count_reset_is_not_an_error_and_never_heard_fails_after_the_timeout():
    h = EscHealth(2, start_s=10.0)
    h.on_status(status(0, errors=9), 10.1)
    h.on_status(status(0, errors=0), 10.2)                      # the motor restarted
    assert h.update(10.3) == []
    changes = h.update(11.3)
    assert [(c.esc_index, c.healthy, c.reason) for c in changes] == [(1, False, "never reported")]


def test_node_health_error_fails_the_esc():
    h = EscHealth(1, start_s=0.0)
    h.on_status(status(0), 0.0)
    h.on_node_status(NodeStatus(uptime_s=1, health=HEALTH_ERROR, source_node_id=20), 0.1)
    assert [c.healthy for c in h.update(0.2)] == [False]
    for t in np.arange(0.3, 1.2, 0.1):
        h.on_status(status(0), t)
        h.on_node_status(NodeStatus(uptime_s=1, health=HEALTH_OK, source_node_id=20), t)
        h.update(t)
    assert h.healthy.tolist() == [True]


def test_stuck_impostor_and_duplicate_emulation():
    failures = [EscFailure(0, 1.0, "stuck"), EscFailure(1, 1.0, "impostor"), EscFailure(2, 1.0, "duplicate")]
    bank = EscBank(range(3), failures=failures)
    run(bank, 0.0, 1.0, command=[4096, 4096, 4096])
    after = run(bank, 1.0, 2.0, command=[-8191, 8191, 8191])
    decoder = DronecanDecoder()
    statuses = [m for t, f in after if isinstance(m := decoder.feed(f, t), EscStatus)]
    stuck = [m for m in statuses if m.esc_index == 0]
    assert len(stuck) == 10 and {m.rpm for m in stuck} == {round(3800 * 4096 / 8191)}   # still talks, rpm held
    assert {m.source_node_id for m in statuses if m.esc_index == 1} == {impostor_node_id(21)} == {71}
    assert all(m.rpm == 3800 for m in statuses if m.esc_index == 1)     # the impostor's rpm follows the command
    assert sorted({m.source_node_id for m in statuses if m.esc_index == 2}) == [22, 72]
    cmd = bank.actuator_command(1.99)
    assert cmd is not None
    assert cmd.controls[:3] == pytest.approx([4096 / 8191, 0.0, 1.0])    # held; off the bus; working


# ------------------------------------------------------------------ identity
def test_a_learned_node_is_pinned_and_status_from_another_node_is_ignored():
    """The issue's case: ESC 0 goes silent and another node sends Status for slot 0: it stays failed."""
    h = EscHealth(1, start_s=0.0)
    t, kinds = 0.0, []
    assert h.on_status(status(0), 0.0) is StatusVerdict.BOUND
    while t < 3.0:
        t = round(t + 0.1, 3)
        if t < 1.0:
            assert h.on_status(status(0), t) is StatusVerdict.ACCEPTED
        elif t > 1.5:
            imp = EscStatus(esc_index=0, source_node_id=99)
            assert h.on_status(imp, t) is StatusVerdict.FOREIGN
        kinds.extend((c.healthy, c.kind) for c in h.update(t))
    assert kinds == [(False, "silent")]                         # never restored by the impostor
    assert h.escs[0].node_id == 20 and h.escs[0].foreign == 15 and h.foreign_status == 15


def test_a_configured_node_makes_any_other_node_foreign_from_the_start():
    h = EscHealth(2, start_s=0.0, node_ids=(30, None))
    assert h.on_status(EscStatus(esc_index=0, source_node_id=20), 0.0) is StatusVerdict.FOREIGN
    assert h.on_status(EscStatus(esc_index=0, source_node_id=30), 0.0) is StatusVerdict.ACCEPTED
    assert h.on_status(EscStatus(esc_index=1, source_node_id=21), 0.0) is StatusVerdict.BOUND
    assert h.on_status(EscStatus(esc_index=7, source_node_id=27), 0.0) is StatusVerdict.UNKNOWN_SLOT
    assert (h.escs[0].node_id, h.escs[1].node_id, h.unknown_slot_status) == (30, 21, 1)


def test_two_nodes_claiming_one_slot_is_a_fault_that_stays():
    h = EscHealth(1, start_s=0.0)
    changes = []
    for k in range(40):
        t = k * 0.1
        h.on_status(status(0), t)
        if 10 <= k < 15:
            verdict = h.on_status(EscStatus(esc_index=0, source_node_id=70), t + 0.01)
            assert verdict is (StatusVerdict.CONFLICT if k == 10 else StatusVerdict.FOREIGN)
        changes.extend(h.update(t + 0.02))
    assert [(c.healthy, c.kind, c.reason) for c in changes] == [(False, "conflict", "nodes 20 and 70 claim it")]
    assert not h.healthy[0] and h.conflicts == 1


# ------------------------------------------------------------------ silence against the ESC's own period
@pytest.mark.parametrize(("period_s", "limit_s"), [(0.1, 0.3), (0.02, 0.15), (0.5, 1.2)])
def test_silence_is_measured_in_missed_periods_with_a_floor_and_a_ceiling(period_s, limit_s):
    h = EscHealth(1, EscHealthConfig(silence_periods=3.0, silence_floor_s=0.15, silence_timeout_s=1.2))
    t = 0.0
    for _ in range(20):
        h.on_status(status(0), t)
        assert h.update(t) == []
        t += period_s
    last = t - period_s
    assert h.silence_limit_s(h.escs[0]) == pytest.approx(limit_s)
    assert h.update(last + limit_s - 1e-6) == []
    assert [c.kind for c in h.update(last + limit_s + 1e-6)] == ["silent"]


def test_before_the_period_is_known_the_ceiling_applies():
    h = EscHealth(1, EscHealthConfig(silence_timeout_s=1.2))
    h.on_status(status(0), 0.0)
    h.on_status(status(0), 0.1)                                 # one interval: not yet a period
    assert h.update(1.2) == [] and [c.kind for c in h.update(1.31)] == ["silent"]


def test_status_in_pairs_does_not_raise_a_silence_alarm():
    """Status at 10 Hz delivered in pairs (the loop stalled for one period, again and again): the period
    stays 0.1 s, so the 0.2 s gaps are within 3 periods (a median of the intervals, ~0 s, would give the
    0.15 s floor and an alarm every gap)."""
    h = EscHealth(1)
    rng = np.random.default_rng(1)
    alarms, limits = 0, set()
    for k in range(2000):
        t = (k // 2) * 0.2 + 0.003 * (k % 2) + float(rng.uniform(0, 0.01))
        h.on_status(status(0), t)
        alarms += len(h.update(t)) + len(h.update(t + 0.1)) + len(h.update(t + 0.19))
        if k > 20:
            limits.add(round(h.silence_limit_s(h.escs[0]), 2))
    assert alarms == 0 and max(limits) <= 0.35 and min(limits) >= 0.25, limits


def test_the_period_starts_afresh_after_a_silence():
    h = EscHealth(1)
    for k in range(20):
        h.on_status(status(0), k * 0.1)
    for k in range(4):                                         # back 5 s later
        h.on_status(status(0), 7.0 + k * 0.1)
    assert h.escs[0].period_s == pytest.approx(0.1)


# ------------------------------------------------------------------ plausibility
def _feed(h: EscHealth, t0: float, t1: float, command: float, rpm_of, period=0.1, errors=0):  # type: ignore[no-untyped-def]
    changes = []
    t = t0
    while t < t1 - 1e-9:
        h.on_command([command], t)
        h.on_status(EscStatus(esc_index=0, rpm=rpm_of(command), error_count=errors, source_node_id=20), t)
        changes.extend(h.update(t + 0.001))
        t = round(t + period, 6)
    return changes


def test_a_healthy_esc_following_a_changing_command_raises_nothing():
    h = EscHealth(1)
    changes = []
    for k in range(400):                                       # 40 s of a command sweeping -1..1
        u = float(np.sin(k * 0.05))
        changes += _feed(h, k * 0.1, k * 0.1 + 0.1, u, lambda c: round(3800 * c))
    assert changes == [] and h.escs[0].rpm_per_command == pytest.approx(3800, rel=0.01)


def test_rpm_frozen_while_the_command_moves_is_found_and_named():
    h = EscHealth(1)
    assert _feed(h, 0.0, 1.0, 0.4, lambda c: round(3800 * c)) == []
    changes = _feed(h, 1.0, 1.4, 0.6, lambda c: 1520)          # the rpm stays at 0.4's
    assert [(c.kind, c.reason) for c in changes] == [("frozen", "rpm frozen at 1520 as command moved")]


def test_constant_command_and_constant_rpm_is_not_frozen():
    h = EscHealth(1)
    assert _feed(h, 0.0, 30.0, 0.4, lambda c: 1520) == []


@pytest.mark.parametrize(("rpm_of", "reason"), [
    (lambda c: -round(3800 * c), "rpm -1900 against command +0.50"),
    (lambda c: 0, "rpm 0 at command +0.50"),
    (lambda c: 300, "rpm 300 low for command +0.50"),
])
def test_rpm_of_the_wrong_sign_or_magnitude_is_implausible(rpm_of, reason):
    h = EscHealth(1)
    assert _feed(h, 0.0, 1.0, 0.3, lambda c: round(3800 * c)) == []     # learns ~3800 rpm per unit command
    changes = _feed(h, 1.0, 1.5, 0.5, rpm_of)
    assert [(c.kind, c.reason) for c in changes] == [("implausible", reason)]
    assert [c.healthy for c in _feed(h, 1.5, 2.5, 0.5, lambda c: round(3800 * c))] == [True]


def test_a_transient_lag_after_a_command_step_is_not_implausible():
    h = EscHealth(1)
    assert _feed(h, 0.0, 1.0, 0.5, lambda c: round(3800 * c)) == []
    assert _feed(h, 1.0, 1.1, -0.5, lambda c: 1900) == []       # one Status still shows the old direction
    assert _feed(h, 1.1, 3.0, -0.5, lambda c: round(3800 * c)) == []


def test_error_count_rising_is_named():
    h = EscHealth(1)
    assert _feed(h, 0.0, 1.0, 0.0, lambda c: 0, errors=3) == []
    assert [(c.kind, c.reason) for c in _feed(h, 1.0, 1.1, 0.0, lambda c: 0, errors=4)] == [
        ("errors", "error_count rising (4)")]


# ------------------------------------------------------------------ every emulated fault, detected and named
# an impostor that starts talking before the real ESC's silence is noticed is a second claimant: the slot
# fails for good (either way it stays failed); a stalled ESC's NodeStatus ERROR may come before its Status
DETECTED_AS = {"silent": {"silent"}, "freeze": {"silent"}, "errors": {"errors", "node_health"},
               "stuck": {"frozen"}, "impostor": {"conflict"}, "duplicate": {"conflict"}}


@pytest.mark.parametrize("mode", sorted(DETECTED_AS))
def test_each_emulated_fault_is_detected_and_named_within_half_a_second(mode):
    """The emulated ESCs and the tracker on one explicit clock; a sweeping command (as under control)."""
    bank = EscBank(range(2), failures=[EscFailure(0, 3.0, mode)])
    h = EscHealth(2, start_s=0.0)
    pub, decoder = DronecanPublisher(10), DronecanDecoder()
    changes = []
    for k in range(1000):                                       # 5 s in 5 ms steps
        t = k * 0.005
        u = 0.6 * float(np.sin(2.0 * t))
        h.on_command([u, u], t)
        for f in pub.raw_command([round(8191 * u)] * 2):
            bank.receive(f, t)
        for f in bank.frames_due(t):
            m = decoder.feed(f, t)
            if isinstance(m, EscStatus):
                h.on_status(m, t)
            elif isinstance(m, NodeStatus):
                h.on_node_status(m, t)
        if k % 4 == 0:
            changes.extend((t, c) for c in h.update(t))
    failed = [(t, c.esc_index, c.kind) for t, c in changes if not c.healthy]
    assert len(failed) == 1 and failed[0][1] == 0 and failed[0][2] in DETECTED_AS[mode], failed
    assert 3.0 <= failed[0][0] <= 3.5
