"""The in-memory system pair itself (`gcs_bridge.testing`): real bytes on both links, one explicit
clock, deterministic, impairable links, the fixtures."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_bridge.testing import LinkImpairment, MemoryLink, SystemPair
from protocols.mavlink import events as ev
from sim_vehicle.config import SimConfig


def test_the_fixture_gives_a_fresh_bluerov2_pair(system_pair, system_pair_factory):
    assert system_pair.now == 0.0 and system_pair.params.name.lower().startswith("bluerov2")
    assert system_pair_factory is SystemPair


def test_every_message_is_encoded_and_decoded_on_both_links(system_pair):
    pair = system_pair
    pair.gcs.arm_when_ready()
    pair.run(1.0, every=lambda p: p.gcs.velocity(0.2, 0.0, 0.0))
    # GCS → bridge and back through the GCS codecs; simulator → bridge and back through the vehicle codecs
    assert pair.bridge_gcs_codec.stats.events == pair.gcs_to_bridge.delivered >= 20
    assert pair.gcs.codec.stats.events > 50 and pair.gcs.codec.stats.frames_encoded == pair.gcs_to_bridge.sent
    assert pair.bridge_vehicle_codec.stats.events >= 100 and pair.sim_codec.stats.events >= 100
    assert pair.sim_encoder.frames_encoded >= 100         # one ODOMETRY per step, packed with the rest
    assert {type(e) for _, e in pair.gcs.events} >= {ev.Heartbeat, ev.Odometry, ev.CommandAck, ev.StatusText,
                                                      ev.ActuatorOutputStatus, ev.SysStatus}
    # float32 on the wire: what the bridge holds is the setpoint as MAVLink carries it
    assert pair.bridge_view().nu_d[0] == pytest.approx(0.2, abs=1e-7) and pair.bridge_view().nu_d[0] != 0.2


def test_the_clock_moves_only_when_told_and_the_ticks_keep_the_service_period():
    pair = SystemPair()
    pair.run(1.0)
    assert pair.now == 1.0 and pair.vehicle.step_index == 101          # steps at 0, 0.01, ..., 1.0
    assert len(pair.gcs.of_type(ev.Heartbeat)) == 2                     # t = 0 and t = 1 s
    assert len(pair.gcs.of_type(ev.ActuatorOutputStatus)) == 11        # 10 Hz: t = 0, 0.1, ..., 1.0
    pair.step(5)
    assert pair.vehicle.step_index == 106 and pair.now == pytest.approx(1.05)


def test_runs_are_deterministic():
    """Two runs of the same impaired session give the same events (speed is `make bench`'s business)."""
    def run() -> list[str]:
        pair = SystemPair("cybership2", vehicle_link=LinkImpairment(delay_s=0.003, loss=0.05, seed=3))
        pair.gcs.arm_when_ready()
        pair.run(10.0, every=lambda p: p.gcs.velocity(0.15, 0.0, 0.0, 0.03))
        return [repr(e) for e in pair.gcs.events]     # repr: ODOMETRY's NaN covariance is never == itself

    first = run()
    assert len(first) > 100 and first == run()


def test_a_slow_vehicle_link_gives_real_time_semantics():
    pair = SystemPair("bluerov2_heavy", vehicle_link=LinkImpairment(delay_s=0.012))
    pair.gcs.arm_when_ready()
    pair.run(6.0, every=lambda p: p.gcs.velocity(0.3, 0.0, 0.0))
    assert pair.unanswered_steps > 500            # each answer arrives after its step: the last command is used
    assert pair.truth_twist()[0] == pytest.approx(0.3, abs=0.02)
    assert pair.vehicle.stats.timeouts == 0       # 12 ms late is well inside the 0.2 s actuator timeout


def test_links_lose_drop_and_go_down():
    link = MemoryLink("x", LinkImpairment(delay_s=0.5, loss=0.0))
    link.send(b"a", 0.0)
    link.drop_next(1)
    link.send(b"b", 0.1)
    link.down = True
    link.send(b"c", 0.2)
    assert link.due(0.49) == [] and link.due(0.5) == [b"a"] and (link.sent, link.dropped) == (3, 2)
    lossy = MemoryLink("y", LinkImpairment(loss=0.5, seed=1))
    for i in range(1000):
        lossy.send(bytes([i % 256]), 0.0)
    assert 400 < lossy.dropped < 600
    with pytest.raises(ValueError, match="loss"):
        LinkImpairment(loss=1.5)


def test_a_lossy_gcs_link_loses_commands_but_not_the_run():
    pair = SystemPair(gcs_link=LinkImpairment(loss=0.3, seed=5))
    pair.gcs.arm_when_ready(timeout_s=5.0)
    pair.run(5.0, every=lambda p: p.gcs.velocity(0.3, 0.0, 0.0))
    assert pair.gcs_to_bridge.dropped > 10 and pair.bridge_to_gcs.dropped > 10
    assert pair.truth_twist()[0] == pytest.approx(0.3, abs=0.02)


def test_a_paused_vehicle_neither_steps_nor_speaks():
    pair = SystemPair(sim=SimConfig(rate_hz=50))
    pair.run(0.5)
    steps = pair.vehicle.step_index
    pair.pause_vehicle()
    pair.run(1.0)
    assert pair.vehicle.step_index == steps
    assert any("telemetry lost" in t for t in pair.gcs.texts())
    pair.resume_vehicle()
    pair.run(0.1)
    assert pair.vehicle.step_index == steps + 6 and np.isclose(pair.vehicle.t_s, (steps + 6) / 50)
