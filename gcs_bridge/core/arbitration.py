"""Who may set the velocity setpoint when both a MAVLink GCS and zenoh senders stream one (pure; time
is a parameter).

Policy (docs/zenoh.md "Arbitration"):

1. A MAVLink GCS has priority while its setpoint stream is alive (an accepted MAVLink setpoint within
   ``timeout_s``): the person at the GCS or joystick overrides automation. MAVLink setpoints are never
   gated; zenoh setpoints are refused while MAVLink is alive.
2. Otherwise one zenoh source at a time: the first source to send holds the setpoint while its own
   stream is alive; another source is refused until the holder has been silent for ``timeout_s``.
   Two planners never interleave commands.
3. ``timeout_s`` should be the core's setpoint timeout (``core.settings.setpoint_timeout_s``, the
   SP_TIMEOUT parameter), so a hand-over happens exactly when the core has started its ramp to zero
   and the new source starts from zero twist, not from the old source's held components.

`SequenceFilter` drops duplicated and reordered zenoh commands per source before arbitration.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from protocols.zenoh_schema import SetpointSource

_HALF = 1 << 31
_MOD = 1 << 32


@dataclass(frozen=True, slots=True)
class Decision:
    accepted: bool
    reason: str = ""     # why it was refused (one phrase), "" when accepted


@dataclass
class ArbiterStats:
    mavlink: int = 0
    zenoh_accepted: int = 0
    zenoh_refused_mavlink: int = 0      # refused: a MAVLink stream was alive
    zenoh_refused_other: int = 0        # refused: another zenoh source held the setpoint
    handovers: int = 0                  # the zenoh holder changed


@dataclass
class SetpointArbiter:
    """See the module docstring. Call `mavlink_setpoint(now)` for every MAVLink setpoint the core
    accepted, and `offer_zenoh(source_id, now)` before handing a zenoh twist to the core."""

    timeout_s: float = 1.0
    stats: ArbiterStats = field(default_factory=ArbiterStats)
    _mavlink_s: float | None = None
    _zenoh_owner: str | None = None
    _zenoh_s: float | None = None

    def _alive(self, last: float | None, now: float) -> bool:
        return last is not None and now - last <= self.timeout_s

    def mavlink_setpoint(self, now: float) -> None:
        """An accepted MAVLink setpoint arrived at ``now``."""
        self._mavlink_s = now
        self.stats.mavlink += 1

    def offer_zenoh(self, source_id: str, now: float) -> Decision:
        """Whether a zenoh setpoint from ``source_id`` at ``now`` may go to the core."""
        if self._alive(self._mavlink_s, now):
            self.stats.zenoh_refused_mavlink += 1
            return Decision(False, "a MAVLink GCS is streaming setpoints")
        if self._zenoh_owner not in (None, source_id) and self._alive(self._zenoh_s, now):
            self.stats.zenoh_refused_other += 1
            return Decision(False, f"zenoh source {self._zenoh_owner!r} holds the setpoint")
        if self._zenoh_owner is not None and self._zenoh_owner != source_id:
            self.stats.handovers += 1
        self._zenoh_owner, self._zenoh_s = source_id, now
        self.stats.zenoh_accepted += 1
        return Decision(True)

    def mavlink_alive(self, now: float) -> bool:
        return self._alive(self._mavlink_s, now)

    def zenoh_alive(self, now: float) -> bool:
        return self._alive(self._zenoh_s, now)

    def active(self, now: float) -> tuple[SetpointSource, str]:
        """The source whose stream is in force at ``now`` and its id ("mavlink", the zenoh source id),
        or (NONE, "") when no stream is alive (the core is ramping to zero or never had a setpoint)."""
        if self.mavlink_alive(now):
            return SetpointSource.MAVLINK, "mavlink"
        if self.zenoh_alive(now) and self._zenoh_owner is not None:
            return SetpointSource.ZENOH, self._zenoh_owner
        return SetpointSource.NONE, ""


@dataclass
class SequenceFilter:
    """Per-source ordering of u32 sequence numbers (wrapping): a message is accepted if its sequence is
    newer than the last accepted one from the same source (within half the sequence space), or if the
    source has been silent for longer than ``restart_after_s`` (a restarted sender starts anywhere).
    At most ``max_sources`` sources are remembered (the longest silent is forgotten first)."""

    restart_after_s: float = 1.0
    max_sources: int = 64
    dropped: int = 0
    _last: dict[str, tuple[int, float]] = field(default_factory=dict)

    def accept(self, source_id: str, seq: int, now: float) -> bool:
        last = self._last.get(source_id)
        if last is not None and now - last[1] <= self.restart_after_s:
            ahead = (seq - last[0]) % _MOD
            if ahead == 0 or ahead >= _HALF:
                self.dropped += 1
                return False
        elif last is None and len(self._last) >= self.max_sources:
            del self._last[min(self._last, key=lambda s: self._last[s][1])]
        self._last[source_id] = (seq % _MOD, now)
        return True


__all__ = ["ArbiterStats", "Decision", "SequenceFilter", "SetpointArbiter"]
