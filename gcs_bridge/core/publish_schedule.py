"""When to publish a snapshot at a fixed rate when the chances to publish come with the telemetry (pure;
time is a parameter).

Deadline scheduling: each publish moves the deadline on by exactly one period, so the long-run rate is
the configured one whatever the telemetry rate, as long as telemetry is faster. The old rule, "publish
when ``now - last >= period``", loses the part of a telemetry period by which each publish comes late
(``--zenoh-rate 50`` with 100 Hz telemetry published every 30 ms half of the time: ~40 Hz).

A call counts as on time when it is closer to the deadline than the next call is expected to be
(within half the observed interval between calls before it), so telemetry jitter around a deadline does
not alternate short and long gaps. After a gap of more than one period (telemetry stopped) the schedule
restarts from the next call instead of bursting to catch up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

#: weight of the newest call interval in the running estimate (a few calls to follow a rate change)
INTERVAL_WEIGHT = 0.1


@dataclass
class PublishSchedule:
    """``due(now)`` for every chance to publish; it returns whether to publish now and, if so, counts it."""

    period_s: float
    deadline_s: float | None = None
    call_interval_s: float = math.nan     # running estimate of the time between calls
    _last_call_s: float | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise ValueError(f"publish period must be a positive number of seconds, got {self.period_s!r}")

    def due(self, now: float) -> bool:
        self._observe_call(now)
        deadline = self.deadline_s
        if deadline is None or now - deadline >= self.period_s:   # first call, or after a gap: restart
            self.deadline_s = now + self.period_s
            return True
        if now < deadline - self._early_allowance():
            return False
        self.deadline_s = deadline + self.period_s
        return True

    def _observe_call(self, now: float) -> None:
        last, self._last_call_s = self._last_call_s, now
        if last is None or not now > last:
            return
        interval = now - last
        if interval > self.period_s:              # a gap, not the telemetry rate
            return
        self.call_interval_s = (interval if math.isnan(self.call_interval_s)
                                else self.call_interval_s + INTERVAL_WEIGHT * (interval - self.call_interval_s))

    def _early_allowance(self) -> float:
        """How early a call may be and still take the deadline: half a call interval, at most half a period
        (so a call never takes two deadlines' worth of time)."""
        if math.isnan(self.call_interval_s):
            return 0.0
        return 0.5 * min(self.call_interval_s, self.period_s)


__all__ = ["PublishSchedule"]
