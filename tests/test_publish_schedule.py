"""gcs_bridge.core.publish_schedule: the zenoh publish rate is the configured one when telemetry is
faster (deadline scheduling), with even spacing, under jitter, and no burst after a telemetry gap."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_bridge.core.publish_schedule import PublishSchedule


def publish_times(rate_hz: float, telemetry_hz: float, seconds: float = 20.0, jitter_s: float = 0.0,
                  seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    schedule = PublishSchedule(1.0 / rate_hz)
    arrivals = np.arange(0.0, seconds, 1.0 / telemetry_hz)
    arrivals = np.sort(arrivals + rng.uniform(-jitter_s, jitter_s, arrivals.size))
    return np.asarray([t for t in arrivals if schedule.due(float(t))])


@pytest.mark.parametrize(("rate_hz", "telemetry_hz"), [(25, 100), (50, 100), (100, 200), (50, 200), (30, 100),
                                                         (100, 250)])
@pytest.mark.parametrize("jitter_s", [0.0, 0.001, 0.003])
def test_rate_is_the_configured_one_within_one_percent(rate_hz: float, telemetry_hz: float,
                                                       jitter_s: float) -> None:
    times = publish_times(rate_hz, telemetry_hz, jitter_s=jitter_s)
    measured = (times.size - 1) / (times[-1] - times[0])
    assert measured == pytest.approx(rate_hz, rel=0.01)


@pytest.mark.parametrize(("rate_hz", "telemetry_hz"), [(25, 100), (50, 100), (100, 200)])
def test_spacing_is_even_when_the_period_is_a_multiple_of_the_telemetry_period(rate_hz: float,
                                                                               telemetry_hz: float) -> None:
    # the old rule (now - last >= period) spaced 100 Hz publishes 20/30 ms apart at 100 Hz telemetry
    gaps = np.diff(publish_times(rate_hz, telemetry_hz, jitter_s=0.001))
    assert np.max(np.abs(gaps - 1.0 / rate_hz)) < 0.0025


def test_the_old_rule_would_fail_these_tests() -> None:
    """The reference the tests above guard against: now - last >= period, under 1 ms jitter."""
    rng = np.random.default_rng(1)
    arrivals = np.sort(np.arange(0.0, 20.0, 0.01) + rng.uniform(-0.001, 0.001, 2000))
    last, times = -1e9, []
    for t in arrivals:
        if t - last >= 0.02:
            last = t
            times.append(t)
    assert (len(times) - 1) / (times[-1] - times[0]) < 0.9 * 50


def test_slower_telemetry_publishes_every_sample() -> None:
    times = publish_times(100, 40, seconds=5.0)
    assert times.size == pytest.approx(200, abs=1)


def test_after_a_gap_the_schedule_restarts_without_a_burst() -> None:
    schedule = PublishSchedule(0.02)
    t = 0.0
    for _ in range(100):                 # 1 s at 100 Hz telemetry
        schedule.due(t)
        t += 0.01
    t += 2.0                             # telemetry stops for 2 s
    published = []
    for _ in range(10):
        published.append(schedule.due(t))
        t += 0.01
    assert published == [True, False] * 5


def test_a_bad_period_is_refused() -> None:
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="positive"):
            PublishSchedule(bad)
