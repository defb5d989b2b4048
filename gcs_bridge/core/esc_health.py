"""Which ESCs are working, from their DroneCAN esc.Status and NodeStatus. Pure: time is a parameter.

An ESC is *failed* while any of these holds:

* silent: no esc.Status for longer than ``silence_timeout_s`` (1.2 s, PX4's ESC telemetry timeout), or
  never heard within that time of the tracker's start;
* errors: its ``error_count`` rose within the last ``error_window_s`` (the count is cumulative and resets
  when the motor restarts, so a drop is a new baseline, not an error);
* its node reports NodeStatus health ERROR or CRITICAL (the node is learned from the Status frames).

It is *restored* once none holds for ``restore_hold_s`` without a break (no flapping on one late frame).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from protocols.dronecan import HEALTH_ERROR, EscStatus, NodeStatus

NODE_OFFLINE_S = 3.0     # NodeStatus OFFLINE_TIMEOUT_MS: an old health report no longer counts


@dataclass(frozen=True, slots=True)
class EscHealthConfig:
    silence_timeout_s: float = 1.2
    error_window_s: float = 1.0
    restore_hold_s: float = 0.5

    def __post_init__(self) -> None:
        for name in ("silence_timeout_s", "error_window_s", "restore_hold_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")


@dataclass(frozen=True, slots=True)
class EscChange:
    """ESC ``esc_index`` became healthy / failed; ``reason`` is a few words for a person."""

    esc_index: int
    healthy: bool
    reason: str


@dataclass
class EscState:
    esc_index: int
    healthy: bool = True
    status: EscStatus | None = None
    last_status_s: float | None = None
    node_id: int | None = None
    node_health: int = 0
    node_health_s: float | None = None
    error_base: int | None = None
    error_rise_s: float | None = None
    ok_since_s: float | None = None
    reason: str = ""
    statuses: int = 0


class EscHealth:
    """Health of ESCs 0..n_esc-1 (the RawCommand slots)."""

    def __init__(self, n_esc: int, config: EscHealthConfig | None = None, start_s: float = 0.0) -> None:
        self.config = config or EscHealthConfig()
        self.escs = [EscState(i) for i in range(n_esc)]
        self._start_s = start_s
        self.foreign_status = 0          # Status with an esc_index we do not drive

    def on_status(self, status: EscStatus, now_s: float) -> None:
        if not 0 <= status.esc_index < len(self.escs):
            self.foreign_status += 1
            return
        e = self.escs[status.esc_index]
        if e.error_base is not None and status.error_count > e.error_base:
            e.error_rise_s = now_s
        e.error_base = status.error_count
        e.status, e.last_status_s, e.node_id = status, now_s, status.source_node_id
        e.statuses += 1

    def on_node_status(self, status: NodeStatus, now_s: float) -> None:
        for e in self.escs:
            if e.node_id is not None and e.node_id == status.source_node_id:
                e.node_health, e.node_health_s = status.health, now_s

    def _fault(self, e: EscState, now_s: float) -> str:
        c = self.config
        if e.last_status_s is None:
            if now_s - self._start_s > c.silence_timeout_s:
                return "never reported"
        elif now_s - e.last_status_s > c.silence_timeout_s:
            return f"silent > {c.silence_timeout_s:g} s"
        if e.error_rise_s is not None and now_s - e.error_rise_s <= c.error_window_s:
            return f"errors ({e.error_base})"
        if e.node_health >= HEALTH_ERROR and e.node_health_s is not None and now_s - e.node_health_s < NODE_OFFLINE_S:
            return "node health " + ("ERROR" if e.node_health == HEALTH_ERROR else "CRITICAL")
        return ""

    def update(self, now_s: float) -> list[EscChange]:
        """Re-evaluate every ESC at ``now_s``; the transitions since the last call."""
        changes = []
        for e in self.escs:
            fault = self._fault(e, now_s)
            if fault:
                e.ok_since_s = None
                if e.healthy:
                    e.healthy, e.reason = False, fault
                    changes.append(EscChange(e.esc_index, False, fault))
            elif not e.healthy:
                if e.ok_since_s is None:
                    e.ok_since_s = now_s
                if now_s - e.ok_since_s >= self.config.restore_hold_s:
                    e.healthy, e.reason = True, ""
                    changes.append(EscChange(e.esc_index, True, "reporting again"))
        return changes

    @property
    def healthy(self) -> NDArray[np.bool_]:
        return np.array([e.healthy for e in self.escs], dtype=bool)

    def thruster_mask(self, esc_of_thruster: tuple[int, ...]) -> NDArray[np.bool_]:
        """Per thruster (vehicle-file order): whether the ESC in its slot is healthy."""
        h = self.healthy
        return np.array([bool(h[k]) if k < len(h) else False for k in esc_of_thruster], dtype=bool)
