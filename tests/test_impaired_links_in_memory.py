"""Velocity tracking over impaired links, in memory: with 30 % loss plus duplication and 50 ms jitter
(which reorders) on both directions of both links, the RMS tracking error stays within 2x the clean
run's. The same claim as tests/test_impaired_links.py (which runs the UDP proxy between processes),
on `gcs_bridge.testing.SystemPair`: the simulator's clock, so the comparison is exact and repeatable."""

from __future__ import annotations

import numpy as np

from gcs_bridge.testing import LinkImpairment, SystemPair

IMPAIRED = LinkImpairment(loss=0.3, duplicate=0.05, jitter_s=0.05, seed=3)
PROFILE = [(0.0, (0.3, 0.1, 0.0, 0.2)), (5.0, (-0.2, 0.0, 0.1, -0.1))]   # (start s, (u, v, w, r))
DURATION_S = 10.0
UVWR = [0, 1, 2, 5]


def _run(impairment: LinkImpairment | None) -> tuple[float, SystemPair]:
    pair = SystemPair("bluerov2_heavy", gcs_link=impairment, vehicle_link=impairment)
    pair.gcs.arm_when_ready(timeout_s=10.0)
    start = pair.now
    errors: list[np.ndarray] = []
    calls = [0]

    def each_step(p: SystemPair) -> None:
        t = p.now - start
        if calls[0] % 5 == 0:                               # setpoints at 20 Hz
            u, v, w, r = next(sp for t0, sp in reversed(PROFILE) if t >= t0)
            p.gcs.velocity(u, v, w, r)
        calls[0] += 1
        view = p.bridge_view()
        if view.armed:                                      # ν_d as the bridge holds it against the truth
            errors.append(np.asarray(view.nu_d)[UVWR] - p.truth_twist()[UVWR])

    pair.run(DURATION_S, every=each_step, every_s=pair.dt_s)
    assert len(errors) > 500, len(errors)
    return float(np.sqrt(np.mean(np.square(errors)))), pair


def test_tracking_over_lossy_jittery_links_stays_within_twice_the_clean_error():
    clean, _ = _run(None)
    impaired, pair = _run(IMPAIRED)
    for link in (pair.vehicle_to_bridge, pair.bridge_to_vehicle, pair.gcs_to_bridge, pair.bridge_to_gcs):
        assert 0.2 < link.dropped / link.sent < 0.4, (link.name, link.dropped, link.sent)   # ~30 % lost
        assert link.duplicated > 0, link.name
    assert pair.unanswered_steps > 100                      # late and lost answers: the last command held
    assert pair.core.counters.duplicate_telemetry > 0       # duplicated or reordered ODOMETRY, integrated as dt = 0
    assert clean > 0.0
    print(f"RMS tracking error: clean {clean:.4f}, impaired {impaired:.4f} ({impaired / clean:.2f}x)")
    assert impaired <= 2.0 * clean, f"RMS error clean {clean:.4f}, impaired {impaired:.4f}"
