"""The pure ESC parts: the simulator's emulated ESCs and the bridge's ESC health tracker."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_bridge.core.esc_health import EscHealth, EscHealthConfig
from protocols.dronecan import (
    HEALTH_ERROR,
    HEALTH_OK,
    DronecanDecoder,
    DronecanPublisher,
    EscStatus,
    NodeStatus,
)
from sim_vehicle.config import ScenarioError
from sim_vehicle.esc_emulation import EmulatedEsc, EscBank, EscFailure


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
    h = EscHealth(3, EscHealthConfig(silence_timeout_s=1.2, error_window_s=1.0, restore_hold_s=0.5), start_s=0.0)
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
