"""Emulated DroneCAN ESCs (Sapog-like): RawCommand in, esc.Status and NodeStatus out. Pure, no I/O.

Each ESC takes slot ``esc_index`` of every RawCommand as its command (``raw / 8191``; a unidirectional
ESC clamps negative values to 0), stops its motor when no command came for ``cmd_ttl_s`` (Sapog's
``cmd_ttl_ms``, 200 ms), publishes esc.Status every ``status_period_s`` (10 Hz) and NodeStatus every
``node_status_period_s`` (1 Hz) from node ``node_id_base + esc_index``. It can be made to fail from a
time on (``EscFailure``, until an optional end time):

* ``silent``: the ESC drops off the bus (power lost): no frames, motor stopped;
* ``freeze``: the firmware hangs: no frames, the motor holds the last command whatever comes next;
* ``errors``: the motor stalls (no thrust) while Status keeps coming with a rising ``error_count``,
  rpm 0, and NodeStatus health ERROR;
* ``stuck``: the output stage hangs but the telemetry task lives: the motor holds the last command and
  Status keeps coming with that rpm, error_count unchanged, health OK (only plausibility finds it);
* ``impostor``: the ESC drops off the bus (as ``silent``) and another node (``IMPOSTOR_NODE_OFFSET`` +
  node id) sends healthy-looking Status for its slot, rpm following the command;
* ``duplicate``: the ESC keeps working and a second ESC configured with the same index (node
  ``IMPOSTOR_NODE_OFFSET`` + node id) reports too: two nodes claim one slot.

:class:`EscBank` holds the vehicle's ESCs: feed it frames, ask it for the actuator command the
thrusters run on (:class:`~sim_vehicle.thrusters.ActuatorCommand`, 16 channels by ESC index, "armed"
while any motor is commanded) and for the frames due. Time ``now_s`` is the simulator's clock.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from protocols.dronecan import (
    HEALTH_ERROR,
    HEALTH_OK,
    RAW_COMMAND,
    CanFrame,
    DecoderStats,
    DronecanDecoder,
    DronecanPublisher,
    EscStatus,
    NodeStatus,
    RawCommand,
    normalised_from_raw,
)
from protocols.mavlink.enums import HIL_CHANNELS
from sim_vehicle.config import ScenarioError
from sim_vehicle.thrusters import ActuatorCommand

ESC_NODE_ID_BASE = 20            # ESC k is node 20 + k
FAILURE_MODES = ("silent", "freeze", "errors", "stuck", "impostor", "duplicate")
IMPOSTOR_NODE_OFFSET = 50        # the impostor / duplicate of ESC node n is node n + 50 (wrapped into 1..127)
# a T200-like motor at 16 V, for plausible telemetry only (the thrust comes from the truth curve)
MAX_RPM = 3800.0
MAX_CURRENT_A = 20.0
BUS_VOLTAGE_V = 16.0
AMBIENT_K = 293.15


def impostor_node_id(node_id: int) -> int:
    return (node_id + IMPOSTOR_NODE_OFFSET - 1) % 127 + 1


@dataclass(frozen=True, slots=True)
class EscFailure:
    """ESC ``esc_index`` fails in ``mode`` from ``time_s`` (until ``until_s``, None = for good)."""

    esc_index: int
    time_s: float
    mode: str
    until_s: float | None = None

    def __post_init__(self) -> None:
        if self.mode not in FAILURE_MODES:
            raise ScenarioError(f"ESC failure mode {self.mode!r} must be one of {', '.join(FAILURE_MODES)}")
        if self.until_s is not None and not self.until_s > self.time_s:
            raise ScenarioError(f"ESC failure end {self.until_s:g} s must be after its start {self.time_s:g} s")

    @classmethod
    def parse(cls, text: str) -> EscFailure:
        """``IDX@T:MODE`` or ``IDX@T-T2:MODE``, e.g. ``0@8:silent``, ``3@5-9:errors``."""
        idx, at, rest = text.partition("@")
        when, colon, mode = rest.partition(":")
        start, dash, end = when.partition("-")
        try:
            index, t0 = int(idx), float(start)
            t1 = float(end) if dash else None
        except ValueError:
            index, t0, t1 = -1, math.nan, None
        if (not at or not colon or index < 0 or not math.isfinite(t0) or t0 < 0
                or (t1 is not None and not math.isfinite(t1))):
            raise ScenarioError(f"ESC failure {text!r} must look like IDX@T:MODE or IDX@T-T2:MODE "
                                f"(ESC index >= 0, sim time in s, mode {'|'.join(FAILURE_MODES)})")
        return cls(index, t0, mode, t1)

    def active(self, now_s: float) -> bool:
        return self.time_s <= now_s and (self.until_s is None or now_s < self.until_s)


class EmulatedEsc:
    """One ESC; see the module docstring."""

    def __init__(self, esc_index: int, *, node_id: int, cmd_ttl_s: float = 0.2, reversible: bool = True,
                 failures: Sequence[EscFailure] = (), status_period_s: float = 0.1,
                 node_status_period_s: float = 1.0, phase_s: float = 0.0) -> None:
        self.esc_index = esc_index
        self.node_id = node_id
        self.cmd_ttl_s = cmd_ttl_s
        self.reversible = reversible
        self.failures = tuple(f for f in failures if f.esc_index == esc_index)
        self.publisher = DronecanPublisher(node_id)
        self.impostor = DronecanPublisher(impostor_node_id(node_id))
        self._status_period_s = status_period_s
        self._node_status_period_s = node_status_period_s
        self._next_status_s = phase_s
        self._next_node_status_s = phase_s
        self._command = 0.0
        self._command_s: float | None = None
        self._frozen: float | None = None
        self._timed_out = True
        self.error_count = 0
        self.commands = 0
        self.timeouts = 0

    def failure(self, now_s: float) -> str | None:
        f = self._failure(now_s)
        return None if f is None else f.mode

    def _failure(self, now_s: float) -> EscFailure | None:
        for f in self.failures:
            if f.active(now_s):
                return f
        return None

    def command(self, raw: int, now_s: float) -> None:
        """A RawCommand slot value for this ESC arrived."""
        u = normalised_from_raw(raw)
        self._command = u if self.reversible else max(u, 0.0)
        self._command_s = now_s
        self.commands += 1

    def output(self, now_s: float) -> float:
        """The normalised command the motor runs on now."""
        failure = self._failure(now_s)
        mode = None if failure is None else failure.mode
        if mode not in ("freeze", "stuck"):
            self._frozen = None
        if failure is not None and failure.mode in ("freeze", "stuck"):
            if self._frozen is None:   # what the motor ran on when the firmware hung (no command is heard since)
                was_live = self._command_s is not None and failure.time_s - self._command_s <= self.cmd_ttl_s
                self._frozen = self._command if was_live else 0.0
            return self._frozen
        live = self._live_command(now_s)
        return 0.0 if mode in ("silent", "errors", "impostor") else live

    def _live_command(self, now_s: float) -> float:
        live = self._command_s is not None and now_s - self._command_s <= self.cmd_ttl_s
        if not live and not self._timed_out and self._command_s is not None:
            self.timeouts += 1
        self._timed_out = not live
        return self._command if live else 0.0

    def frames_due(self, now_s: float) -> list[CanFrame]:
        """esc.Status / NodeStatus frames due at ``now_s`` (none of its own while silent or frozen)."""
        out: list[CanFrame] = []
        mode = self.failure(now_s)
        if mode == "impostor":
            if now_s >= self._next_status_s:       # the impostor keeps the ESC's Status schedule
                self._next_status_s = max(self._next_status_s + self._status_period_s, now_s)
                out.extend(self.impostor.esc_status(self._status(self._live_command(now_s))))
            self._next_node_status_s = max(self._next_node_status_s, now_s)
            return out
        if mode in ("silent", "freeze"):
            self._next_status_s = max(self._next_status_s, now_s)
            self._next_node_status_s = max(self._next_node_status_s, now_s)
            return out
        if now_s >= self._next_status_s:
            self._next_status_s = max(self._next_status_s + self._status_period_s, now_s)
            if mode == "errors":
                self.error_count += 1
            status = self._status(self.output(now_s))
            out.extend(self.publisher.esc_status(status))
            if mode == "duplicate":
                out.extend(self.impostor.esc_status(status))
        if now_s >= self._next_node_status_s:
            self._next_node_status_s = max(self._next_node_status_s + self._node_status_period_s, now_s)
            out.extend(self.publisher.node_status(NodeStatus(
                uptime_s=int(now_s), health=HEALTH_ERROR if mode == "errors" else HEALTH_OK)))
        return out


    def _status(self, u: float) -> EscStatus:
        return EscStatus(esc_index=self.esc_index, error_count=self.error_count, voltage_V=BUS_VOLTAGE_V,
                         current_A=MAX_CURRENT_A * abs(u) ** 1.5, temperature_K=AMBIENT_K + 15.0 * abs(u),
                         rpm=round(MAX_RPM * u), power_rating_pct=round(100 * abs(u)))


@dataclass
class EscBankStats:
    frames_in: int = 0
    raw_commands: int = 0
    frames_out: int = 0
    decoder: DecoderStats | None = None
    timeouts: int = 0

    def summary(self) -> str:
        dropped = self.decoder.dropped if self.decoder else 0
        return (f"CAN: {self.raw_commands} RawCommands in {self.frames_in} frames ({dropped} dropped), "
                f"{self.frames_out} frames out, {self.timeouts} ESC command timeouts")


class EscBank:
    """The ESCs of one vehicle (one per ESC slot its thrusters use)."""

    def __init__(self, esc_indices: Iterable[int], *, cmd_ttl_s: float = 0.2,
                 failures: Sequence[EscFailure] = (), node_id_base: int = ESC_NODE_ID_BASE,
                 reversible: bool = True, status_period_s: float = 0.1, node_status_period_s: float = 1.0) -> None:
        indices = sorted(set(esc_indices))
        if not indices:
            raise ScenarioError("CAN ESC emulation needs a vehicle with thrusters")
        if indices[-1] >= HIL_CHANNELS:
            raise ScenarioError(f"ESC index {indices[-1]} is beyond the simulator's {HIL_CHANNELS} channels")
        if node_id_base + indices[-1] > 127:
            raise ScenarioError(f"ESC node ids {node_id_base}..{node_id_base + indices[-1]} exceed 127")
        for f in failures:
            if f.esc_index not in indices:
                raise ScenarioError(f"ESC failure {f.esc_index}: the vehicle has ESCs {indices}")
        n = len(indices)
        self.escs = [EmulatedEsc(k, node_id=node_id_base + k, cmd_ttl_s=cmd_ttl_s, reversible=reversible,
                                 failures=failures, status_period_s=status_period_s,
                                 node_status_period_s=node_status_period_s, phase_s=status_period_s * i / n)
                     for i, k in enumerate(indices)]
        self._decoder = DronecanDecoder(accept=(RAW_COMMAND,))
        self.stats = EscBankStats(decoder=self._decoder.stats)
        self.last_command: RawCommand | None = None

    def receive(self, frame: CanFrame, now_s: float) -> None:
        """A frame seen on the bus; RawCommands reach every ESC whose slot they carry."""
        self.stats.frames_in += 1
        message = self._decoder.feed(frame, now_s)
        if not isinstance(message, RawCommand):
            return
        self.stats.raw_commands += 1
        self.last_command = message
        for esc in self.escs:
            # a silent ESC has no power and a frozen one hangs; a stalled one still hears (and does not turn);
            # a stuck one ignores new commands; an impostor hears them (its rpm follows them)
            if esc.esc_index < len(message.cmd) and esc.failure(now_s) in (None, "errors", "impostor", "duplicate"):
                esc.command(message.cmd[esc.esc_index], now_s)

    def actuator_command(self, now_s: float) -> ActuatorCommand | None:
        """The ESC outputs on their channels; None (motors off) when no motor is commanded."""
        controls = np.zeros(HIL_CHANNELS)
        for esc in self.escs:
            controls[esc.esc_index] = esc.output(now_s)
        self.stats.timeouts = sum(e.timeouts for e in self.escs)
        if not controls.any():
            return None
        controls.setflags(write=False)
        return ActuatorCommand(controls, True)

    def frames_due(self, now_s: float) -> list[CanFrame]:
        out: list[CanFrame] = []
        for esc in self.escs:
            out.extend(esc.frames_due(now_s))
        self.stats.frames_out += len(out)
        return out


__all__ = ["ESC_NODE_ID_BASE", "FAILURE_MODES", "IMPOSTOR_NODE_OFFSET", "EmulatedEsc", "EscBank", "EscBankStats",
           "EscFailure", "impostor_node_id"]
