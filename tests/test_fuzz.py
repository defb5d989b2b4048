"""≥ 10⁴ hostile MAVLink frames at the bridge: it stays up, every actuator command stays finite and within
[−1, 1], and the valid setpoints interleaved with the garbage are still obeyed. The 10⁴ run in memory
(through the bridge's codec into the core, with the simulated vehicle answering, on a
`gcs_bridge.testing.SystemPair`); a shorter run at a `gcs-bridge run` process checks the UDP shell."""

from __future__ import annotations

import pytest

from protocols.mavlink.codec import MavlinkCodec
from tests.fuzz_harness import run_fuzz, run_fuzz_in_memory
from tools.fuzz_mavlink import frames


def test_the_generator_is_hostile_and_reproducible():
    a, b = list(frames(3, 400)), list(frames(3, 400))
    assert a == b and list(frames(4, 50)) != a[:50]
    codec = MavlinkCodec(1, 1)
    for data in a:
        codec.feed(data, 0.0)
    stats = codec.stats
    assert stats.non_finite > 20 and stats.bad_crc + stats.bad_prefix + stats.truncated + stats.bad_frame > 20
    assert stats.frames_ok > 100


def test_bridge_survives_ten_thousand_fuzzed_frames():
    result = run_fuzz_in_memory(10_000, seed=11)
    assert result.frames_sent == 10_000
    assert result.core_exceptions == 0, result.notes
    assert result.bridge_alive, result.notes
    assert result.bad_commands == 0
    assert result.commands_seen > 100
    assert result.phases >= 4 and result.obeyed_phases == result.phases, result.notes
    # the garbage reached the bridge's decoder and was refused there, and the rest reached the core
    assert result.rejected_by_codec > 1000 and result.non_finite_dropped > 1000, result
    assert result.events_to_core > 2000, result


@pytest.mark.slow   # no timing claim (each phase waits up to 2 s for the backlog): outside the processes group
def test_the_running_bridge_survives_fuzzed_datagrams_over_udp(tmp_path):
    result = run_fuzz(2_000, seed=11, tmp=tmp_path, phase_frames=1000)
    assert result.frames_sent == 2_000
    assert result.bridge_alive, result.notes
    assert result.bad_commands == 0
    assert result.commands_seen > 30
    assert result.phases == 2 and result.obeyed_phases == result.phases, result.notes
