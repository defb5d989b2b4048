"""Which ESCs are working, from their DroneCAN esc.Status and NodeStatus. Pure: time is a parameter.

**Identity.** Each RawCommand slot is bound to one node: given (vehicle file / CLI), or learned from the
first esc.Status for the slot and then pinned. Status for a bound slot from another node is ignored and
counted (``foreign``); if the bound node is alive at the same time, two nodes claim the slot: a
configuration fault that keeps the slot failed until the bridge restarts.

An ESC is *failed* while any of these holds (``EscChange.kind`` in brackets):

* [``silent``] no esc.Status for ``silence_periods`` of its own observed Status period (the mean interval
  of its last ten Statuses), at least ``silence_floor_s``, at most ``silence_timeout_s`` (also the limit before a
  period is known); [``never``] not heard within ``silence_timeout_s`` of the tracker's start;
* [``errors``] its ``error_count`` rose within the last ``error_window_s`` (the count is cumulative and
  resets when the motor restarts, so a drop is a new baseline, not an error);
* [``implausible``] over Statuses spanning ``implausible_hold_s``, while commanded at least
  ``plausible_min_command``: rpm of the wrong sign, or below ``rpm_low_fraction`` of what the ESC's
  own rpm per command (learned while plausible) predicts (before that is learned: rpm 0);
* [``frozen``] the same non-zero rpm in Statuses spanning ``freeze_hold_s`` after the command moved by
  ``freeze_min_change`` or more from what it was when the rpm last changed (a measured rpm is never
  exactly constant while the command moves; a motor at rest may be, inside its deadband);
* [``node_health``] its node reports NodeStatus health ERROR or CRITICAL;
* [``conflict``] two nodes claim the slot (latched).

It is *restored* once none holds for ``restore_hold_s`` without a break (no flapping on one late frame).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from numpy.typing import NDArray

from protocols.dronecan import HEALTH_ERROR, EscStatus, NodeStatus

NODE_OFFLINE_S = 3.0       # NodeStatus OFFLINE_TIMEOUT_MS: an old health report no longer counts
PERIOD_SAMPLES = 9         # Status intervals the period is the mean of
MIN_PERIOD_SAMPLES = 3     # intervals needed before the period replaces silence_timeout_s
GAIN_SMOOTHING = 0.1       # weight of a new rpm-per-command sample


@dataclass(frozen=True, slots=True)
class EscHealthConfig:
    silence_timeout_s: float = 1.2         # ceiling, and the limit while the period is not yet known
    silence_periods: float = 3.0           # 0: no period tracking, silence_timeout_s alone
    silence_floor_s: float = 0.15
    error_window_s: float = 1.0
    restore_hold_s: float = 0.5
    plausible_min_command: float = 0.15    # 0: no rpm plausibility or freeze checks
    implausible_hold_s: float = 0.25
    rpm_low_fraction: float = 0.25
    freeze_hold_s: float = 0.2
    freeze_min_change: float = 0.03

    def __post_init__(self) -> None:
        for name in ("silence_timeout_s", "silence_floor_s", "error_window_s", "restore_hold_s",
                     "implausible_hold_s", "freeze_hold_s", "freeze_min_change"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be positive, got {value}")
        for name in ("silence_periods", "plausible_min_command", "rpm_low_fraction"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be zero or positive, got {value}")


class StatusVerdict(Enum):
    """What `EscHealth.on_status` made of one esc.Status."""

    ACCEPTED = "accepted"
    BOUND = "bound"              # accepted, and the slot was learned-and-pinned to its node just now
    FOREIGN = "foreign"          # from a node other than the slot's: ignored
    CONFLICT = "conflict"        # foreign while the bound node is alive: the slot is failed for good
    UNKNOWN_SLOT = "unknown slot"  # an esc_index we do not drive: ignored


@dataclass(frozen=True, slots=True)
class EscChange:
    """ESC ``esc_index`` became healthy / failed; ``kind`` one word (see the module docstring),
    ``reason`` a few words for a person."""

    esc_index: int
    healthy: bool
    reason: str
    kind: str = ""


@dataclass
class EscState:
    esc_index: int
    healthy: bool = True
    node_id: int | None = None         # the bound node
    pinned: bool = False               # bound by configuration (not learned)
    status: EscStatus | None = None
    last_status_s: float | None = None
    arrivals: deque[float] = field(default_factory=lambda: deque(maxlen=PERIOD_SAMPLES + 1))
    period_s: float | None = None
    node_health: int = 0
    node_health_s: float | None = None
    error_base: int | None = None
    error_rise_s: float | None = None
    implausible_since_s: float | None = None
    implausible_text: str = ""
    rpm_per_command: float | None = None
    command_at_rpm_change: float = 0.0     # the command when the rpm last changed
    frozen_since_s: float | None = None    # the first Status with the same rpm after the command moved
    conflict_node: int | None = None
    foreign: int = 0                   # Status for this slot from another node
    last_foreign_node: int | None = None
    ok_since_s: float | None = None
    reason: str = ""
    kind: str = ""
    statuses: int = 0


class EscHealth:
    """Health of ESCs 0..n_esc-1 (the RawCommand slots). ``node_ids[k]``: the node slot k is bound to
    (None or missing: learned from the first Status)."""

    def __init__(self, n_esc: int, config: EscHealthConfig | None = None, start_s: float = 0.0,
                 node_ids: Sequence[int | None] = ()) -> None:
        self.config = config or EscHealthConfig()
        self.escs = [EscState(i) for i in range(n_esc)]
        for e, node in zip(self.escs, node_ids, strict=False):
            e.node_id, e.pinned = node, node is not None
        self._start_s = start_s
        self.unknown_slot_status = 0     # Status with an esc_index we do not drive
        self.foreign_status = 0          # Status for a bound slot from another node
        self.conflicts = 0
        self._command = np.zeros(n_esc)

    # ------------------------------------------------------------------ inputs
    def on_command(self, commands: Sequence[float], now_s: float) -> None:
        """The normalised command now sent to each slot (what the motor should run on; 0 while disarmed)."""
        del now_s   # the command applies from now until the next one
        n = len(self.escs)
        self._command = np.clip(np.nan_to_num(np.asarray(commands[:n], dtype=float)), -1.0, 1.0)

    def silence_limit_s(self, e: EscState) -> float:
        c = self.config
        if c.silence_periods <= 0 or e.period_s is None:
            return c.silence_timeout_s
        return min(max(c.silence_periods * e.period_s, c.silence_floor_s), c.silence_timeout_s)

    def on_status(self, status: EscStatus, now_s: float) -> StatusVerdict:
        if not 0 <= status.esc_index < len(self.escs):
            self.unknown_slot_status += 1
            return StatusVerdict.UNKNOWN_SLOT
        e = self.escs[status.esc_index]
        verdict = StatusVerdict.ACCEPTED
        if e.node_id is None:
            e.node_id, verdict = status.source_node_id, StatusVerdict.BOUND
        elif status.source_node_id != e.node_id:
            self.foreign_status += 1
            e.foreign += 1
            e.last_foreign_node = status.source_node_id
            alive = e.last_status_s is not None and now_s - e.last_status_s <= self.silence_limit_s(e)
            if alive and e.conflict_node is None:
                e.conflict_node = status.source_node_id
                self.conflicts += 1
                return StatusVerdict.CONFLICT
            return StatusVerdict.FOREIGN
        if e.last_status_s is not None and now_s - e.last_status_s > self.silence_limit_s(e):
            e.arrivals.clear()                    # back from a silence: the gap is not its period
        e.arrivals.append(now_s)
        if len(e.arrivals) > MIN_PERIOD_SAMPLES:
            # the mean interval over the window: Statuses delivered in bursts (a stalled loop) do not
            # shorten it, as a median of intervals would
            e.period_s = (e.arrivals[-1] - e.arrivals[0]) / (len(e.arrivals) - 1)
        if e.error_base is not None and status.error_count > e.error_base:
            e.error_rise_s = now_s
        e.error_base = status.error_count
        self._check_rpm(e, status, now_s)
        e.status, e.last_status_s = status, now_s
        e.statuses += 1
        return verdict

    def _check_rpm(self, e: EscState, status: EscStatus, now_s: float) -> None:
        """Plausibility of this Status's rpm against the command now sent; judged on Status evidence only
        (a fault needs Statuses spanning the hold time), so a late Status is silence, not implausibility."""
        c = self.config
        if c.plausible_min_command <= 0:
            return
        command = float(self._command[e.esc_index])
        rpm = status.rpm
        if e.status is None or rpm != e.status.rpm:
            e.command_at_rpm_change, e.frozen_since_s = command, None
        elif (e.frozen_since_s is None and rpm != 0             # a motor at rest is the implausibility check's
              and abs(command - e.command_at_rpm_change) >= c.freeze_min_change):
            e.frozen_since_s = now_s
        problem = ""
        if abs(command) >= c.plausible_min_command:
            ratio = rpm / command
            if ratio < 0:
                problem = f"rpm {rpm} against command {command:+.2f}"
            elif rpm == 0:
                problem = f"rpm 0 at command {command:+.2f}"
            elif e.rpm_per_command is not None and ratio < c.rpm_low_fraction * e.rpm_per_command:
                problem = f"rpm {rpm} low for command {command:+.2f}"
            elif e.frozen_since_s is None:
                gain = e.rpm_per_command
                e.rpm_per_command = ratio if gain is None else gain + GAIN_SMOOTHING * (ratio - gain)
        if not problem:
            e.implausible_since_s = None
        elif e.implausible_since_s is None:
            e.implausible_since_s = now_s
        e.implausible_text = problem

    def on_node_status(self, status: NodeStatus, now_s: float) -> None:
        for e in self.escs:
            if e.node_id is not None and e.node_id == status.source_node_id:
                e.node_health, e.node_health_s = status.health, now_s

    # ------------------------------------------------------------------ evaluation
    def _fault(self, e: EscState, now_s: float) -> tuple[str, str]:
        """(kind, reason) of the first fault that holds, or ("", "")."""
        c = self.config
        if e.conflict_node is not None:
            return "conflict", f"nodes {e.node_id} and {e.conflict_node} claim it"
        if e.last_status_s is None:
            if now_s - self._start_s > c.silence_timeout_s:
                return "never", "never reported"
        else:
            limit = self.silence_limit_s(e)
            if now_s - e.last_status_s > limit:
                return "silent", f"silent > {limit:.2f} s"
        if e.error_rise_s is not None and now_s - e.error_rise_s <= c.error_window_s:
            return "errors", f"error_count rising ({e.error_base})"
        if e.node_health >= HEALTH_ERROR and e.node_health_s is not None and now_s - e.node_health_s < NODE_OFFLINE_S:
            return "node_health", "node health " + ("ERROR" if e.node_health == HEALTH_ERROR else "CRITICAL")
        last = e.last_status_s
        since = e.implausible_since_s
        if since is not None and last is not None and last - since >= c.implausible_hold_s:
            return "implausible", e.implausible_text
        if (e.frozen_since_s is not None and last is not None and e.status is not None
                and last - e.frozen_since_s >= c.freeze_hold_s):
            return "frozen", f"rpm frozen at {e.status.rpm} as command moved"
        return "", ""

    def update(self, now_s: float) -> list[EscChange]:
        """Re-evaluate every ESC at ``now_s``; the transitions since the last call."""
        changes = []
        for e in self.escs:
            kind, fault = self._fault(e, now_s)
            if fault:
                e.ok_since_s = None
                if e.healthy:
                    e.healthy, e.reason, e.kind = False, fault, kind
                    changes.append(EscChange(e.esc_index, False, fault, kind))
            elif not e.healthy:
                if e.ok_since_s is None:
                    e.ok_since_s = now_s
                if now_s - e.ok_since_s >= self.config.restore_hold_s:
                    e.healthy, e.reason, e.kind = True, "", ""
                    changes.append(EscChange(e.esc_index, True, "reporting again", "ok"))
        return changes

    @property
    def healthy(self) -> NDArray[np.bool_]:
        return np.array([e.healthy for e in self.escs], dtype=bool)

    def thruster_mask(self, esc_of_thruster: tuple[int, ...]) -> NDArray[np.bool_]:
        """Per thruster (vehicle-file order): whether the ESC in its slot is healthy."""
        h = self.healthy
        return np.array([bool(h[k]) if k < len(h) else False for k in esc_of_thruster], dtype=bool)
