"""Lockstep matching (pure): the simulator advances step k only on the answer to step k's telemetry.

The simulator sends ODOMETRY with time_usec = t_k and waits for the HIL_ACTUATOR_CONTROLS whose
time_usec equals it. Earlier timestamps are stale (answers to re-sent telemetry, late duplicates) and
later ones cannot be answers yet: both are ignored and counted. While it waits it asks for the current
telemetry to be re-sent every ``resend_period_s`` of the caller's clock, so a bridge that starts later
(or a lost datagram) does not stall the run. With a pace period the step an answer allows is released
no sooner than that period after the previous one, so the run goes no faster than a chosen multiple of
real time: a ground station outside the lockstep then has that long to put its setpoints in place for
the step they belong to. The clock is a parameter; nothing here reads one.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocols.mavlink.events import HilActuatorControls


@dataclass
class LockstepStats:
    matched: int = 0
    stale: int = 0        # time_usec before the awaited one
    early: int = 0        # time_usec after the awaited one
    unexpected: int = 0   # arrived while nothing was awaited
    resends: int = 0


class LockstepGate:
    """Holds the timestamp being waited for and takes the one answer that matches it."""

    __slots__ = ("_last_send_s", "_released_s", "awaited_usec", "pace_period_s", "resend_period_s", "stats")

    def __init__(self, resend_period_s: float = 0.2, pace_period_s: float = 0.0) -> None:
        self.resend_period_s = resend_period_s
        self.pace_period_s = pace_period_s
        self.awaited_usec: int | None = None
        self._last_send_s = 0.0
        self._released_s: float | None = None
        self.stats = LockstepStats()

    @property
    def waiting(self) -> bool:
        return self.awaited_usec is not None

    def expect(self, time_usec: int, now_s: float) -> None:
        """Telemetry with ``time_usec`` has just been sent at ``now_s``: wait for its answer."""
        self.awaited_usec = time_usec
        self._last_send_s = now_s

    def offer(self, event: HilActuatorControls) -> bool:
        """True if ``event`` answers the awaited telemetry (the wait then ends); False otherwise."""
        awaited = self.awaited_usec
        if awaited is None:
            self.stats.unexpected += 1
            return False
        if event.time_usec == awaited:
            self.awaited_usec = None
            self.stats.matched += 1
            return True
        if event.time_usec < awaited:
            self.stats.stale += 1
        else:
            self.stats.early += 1
        return False

    def release_s(self, now_s: float) -> float:
        """When the step that an answer matched at ``now_s`` may run: now, or a pace period after the
        previous release if that is later. A stall is not caught up: a late answer is released at once and
        the pace counts on from it."""
        released = now_s if self._released_s is None else max(now_s, self._released_s + self.pace_period_s)
        self._released_s = released
        return released

    def resend_due(self, now_s: float) -> bool:
        """True (and the resend timer restarted) if a resend period has passed since the last send."""
        if self.awaited_usec is None or now_s - self._last_send_s < self.resend_period_s:
            return False
        self._last_send_s = now_s
        self.stats.resends += 1
        return True
