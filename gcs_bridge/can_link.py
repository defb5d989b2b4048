"""The CAN output: DroneCAN esc.RawCommand out, esc.Status / NodeStatus in, over any python-can bus.

``CanLink`` is an asyncio component with two helper threads, so the control loop never waits on the bus:

* the *sender* thread owns the bus: it opens it (and re-opens it after a loss), takes the newest command
  from a one-slot mailbox, encodes it (``protocols.dronecan``) and sends its frames with a short timeout,
  at most ``max_rate_hz`` transfers a second (a newer command replaces one not yet sent: "coalesced"),
  and publishes the bridge's own NodeStatus every second;
* the *receiver* thread blocks in ``bus.recv`` and hands batches of frames to the event loop
  (``call_soon_threadsafe``), where they are decoded and fed to :class:`~gcs_bridge.core.esc_health.EscHealth`.

``send_commands(commands_16, armed, now)`` only copies the values into the mailbox; it never blocks.
While disarmed the command is all zeros. A send that fails (full buffer, bus-off, a broken socketcand
connection) is counted and reported through ``on_report`` (the service turns it into STATUSTEXT); the
next command is tried as usual, and a bus that keeps failing is closed and re-opened every
``reopen_period_s``. A command older than ``stale_command_s`` is never sent late after an outage.
ESC health changes call ``on_health(mask)`` with one bool per thruster (vehicle-file order). Each slot is
bound to one node (``esc_node_ids``, or learned from its first Status): Status from another node is ignored,
counted and reported; two nodes claiming a slot fail it for good (``EscHealth``).

Counters a person needs while flying (garbage frames, foreign Status, late and failed sends, foreign
RawCommands) go to the GCS as one short STATUSTEXT per ``summary_period_s`` when any grew, and to the zenoh
Status (``zenoh_counters``). A send slower than ``send_timeout_s`` is counted as late.

Why not the ``dronecan`` package's node: its python-can driver flushes the TX buffer after every send
(NotImplementedError on virtual/socketcand) and passes ms where python-can wants s (DESIGN.md §5).
Why not ``can.Notifier``: tearing a reader down on a bus loss joins its thread (it would block the loop).
The bus itself comes from ``gcs_bridge.transports.can_bus`` (shared with the simulator): frame conversion,
``open_bus``, and for socketcand its own client, which sends with a timeout and raises on a closed
connection instead of spinning (python-can's stock client does neither).
"""

from __future__ import annotations

import asyncio
import contextlib
import errno
import math
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import can
import numpy as np
from numpy.typing import NDArray

from gcs_bridge.core.esc_health import EscChange, EscHealth, EscHealthConfig, StatusVerdict
from gcs_bridge.transports.can_bus import (
    CanBusSpec,
    CanConfigError,
    frame_from_message,
    message_from_frame,
    open_bus,
    parse_can_bus,
)
from protocols.dronecan import (
    ESC_STATUS,
    HEALTH_OK,
    HEALTH_WARNING,
    NODE_STATUS,
    RAW_COMMAND,
    RAW_COMMAND_MAX_ESCS,
    CanFrame,
    DecoderStats,
    DronecanDecoder,
    DronecanPublisher,
    EscStatus,
    NodeStatus,
    Priorities,
    RawCommand,
    raw_command_values,
)
from protocols.mavlink.enums import MavSeverity

__all__ = ["CanBusSpec", "CanConfigError", "CanLink", "CanLinkConfig", "CanLinkStats", "parse_can_bus"]


@dataclass(frozen=True, slots=True)
class CanLinkConfig:
    """``n_esc`` RawCommand slots; ``esc_of_thruster[i]`` the slot of thruster i (vehicle-file order);
    ``reversible`` per slot (None: all); ``esc_feedback`` False: no health tracking (ESCs that do not
    publish esc.Status)."""

    bus: CanBusSpec
    n_esc: int
    esc_of_thruster: tuple[int, ...]
    node_id: int = 10
    reversible: tuple[bool, ...] | None = None
    max_rate_hz: float = 200.0
    priorities: Priorities = field(default_factory=Priorities)
    esc_feedback: bool = True
    health: EscHealthConfig = field(default_factory=EscHealthConfig)
    send_timeout_s: float = 0.002            # per frame (ArduPilot's RawCommand TX timeout is 2 ms)
    stale_command_s: float = 0.25
    reopen_period_s: float = 1.0
    reopen_after_failures: int = 200         # consecutive failed transfers before the bus is re-opened
    node_status_period_s: float = 1.0
    health_period_s: float = 0.02
    report_min_interval_s: float = 5.0
    summary_period_s: float = 30.0           # the CAN counters' STATUSTEXT, when any grew
    esc_node_ids: tuple[int | None, ...] = ()   # the node each slot is bound to (None / missing: learned)

    def __post_init__(self) -> None:
        if not 1 <= self.n_esc <= RAW_COMMAND_MAX_ESCS:
            raise CanConfigError(f"a RawCommand drives 1..{RAW_COMMAND_MAX_ESCS} ESCs, the vehicle needs {self.n_esc}")
        if any(not 0 <= k < self.n_esc for k in self.esc_of_thruster):
            raise CanConfigError(f"thruster ESC slots {list(self.esc_of_thruster)} must be in 0..{self.n_esc - 1}")
        if not 1 <= self.node_id <= 127:
            raise CanConfigError(f"--can-node-id must be between 1 and 127, got {self.node_id}")
        if not (math.isfinite(self.max_rate_hz) and 1.0 <= self.max_rate_hz <= 2000.0):
            raise CanConfigError(f"--can-rate must be between 1 and 2000 Hz, got {self.max_rate_hz:g}")
        if self.reversible is not None and len(self.reversible) != self.n_esc:
            raise CanConfigError(f"reversible has {len(self.reversible)} entries for {self.n_esc} ESCs")
        if len(self.esc_node_ids) > self.n_esc:
            raise CanConfigError(f"{len(self.esc_node_ids)} ESC node ids for {self.n_esc} ESC slots")
        bound = [n for n in self.esc_node_ids if n is not None]
        for node in bound:
            if not 1 <= node <= 127 or node == self.node_id:
                raise CanConfigError(f"ESC node id {node} must be 1..127 and not the bridge's {self.node_id}")
        if len(set(bound)) != len(bound):
            raise CanConfigError(f"ESC node ids {bound} name one node for two slots")


@dataclass
class CanLinkStats:
    commands_in: int = 0             # send_commands calls
    transfers_sent: int = 0          # RawCommand transfers that went out whole
    commands_coalesced: int = 0      # replaced by a newer command before they could be sent
    commands_stale: int = 0          # dropped: older than stale_command_s when the bus could take them
    frames_sent: int = 0
    send_failures: int = 0           # failed transfers (the rest of a failed transfer is not sent)
    failures_by_kind: dict[str, int] = field(default_factory=dict)
    max_send_s: float = 0.0          # longest single bus.send
    late_sends: int = 0              # frames whose bus.send took longer than send_timeout_s
    node_status_sent: int = 0
    bus_opens: int = 0
    bus_open_failures: int = 0
    bus_losses: int = 0
    rx_frames: int = 0
    rx_error_frames: int = 0
    rx_other: int = 0                # remote frames
    foreign_raw_commands: int = 0    # RawCommands from another node: two masters on one bus
    foreign_status: int = 0          # esc.Status for a bound slot from another node (ignored)
    unknown_slot_status: int = 0     # esc.Status for a slot we do not drive (ignored)
    esc_conflicts: int = 0           # slots claimed by two nodes (failed for good)
    esc_failures: int = 0
    esc_recoveries: int = 0
    decoder: DecoderStats | None = None

    @property
    def garbage(self) -> int:
        """Received frames and transfers that were not usable: decoder drops, error and remote frames."""
        return (self.decoder.dropped if self.decoder else 0) + self.rx_error_frames + self.rx_other

    def summary(self) -> str:
        kinds = ", ".join(f"{k} {v}" for k, v in sorted(self.failures_by_kind.items())) or "none"
        dec = self.decoder
        dropped = dec.dropped if dec else 0
        return (f"CAN: {self.transfers_sent} RawCommands ({self.frames_sent} frames, {self.commands_coalesced} "
                f"coalesced, {self.commands_stale} stale), {self.send_failures} failed sends ({kinds}), "
                f"max send {self.max_send_s * 1e3:.2f} ms ({self.late_sends} late), {self.bus_opens} opens, "
                f"{self.bus_losses} losses; rx {self.rx_frames} frames, {dropped} dropped, {self.rx_error_frames} "
                f"error frames; Status from foreign nodes {self.foreign_status}, for unknown slots "
                f"{self.unknown_slot_status}; ESC failures {self.esc_failures}, recoveries {self.esc_recoveries}, "
                f"conflicts {self.esc_conflicts}; foreign RawCommands {self.foreign_raw_commands}")


def _failure_kind(exc: BaseException) -> str:
    """bus-off | buffer full | connection (a socket error: the bus is re-opened at once) | error."""
    if isinstance(exc, OSError) and not isinstance(exc, can.CanError):
        return "connection"          # socketcand: broken pipe, reset, a send that timed out half-way
    code = getattr(exc, "error_code", None)
    text = str(exc).lower()
    if code in (errno.ENETDOWN, errno.ENETUNREACH) or any(w in text for w in ("bus-off", "bus off", "network is down")):
        return "bus-off"
    if code in (errno.ENOBUFS, errno.EAGAIN) or "buffer" in text or "timed out" in text:
        return "buffer full"
    return "error"


class _Session:
    """One opened bus and its receiver thread."""

    __slots__ = ("bus", "closed", "rx_thread")

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.closed = False
        self.rx_thread: threading.Thread | None = None


class CanLink:
    """See the module docstring. ``clock`` is the monotonic clock the sender thread paces itself on."""

    def __init__(self, config: CanLinkConfig, *, on_health: Callable[[NDArray[np.bool_]], None] | None = None,
                 on_report: Callable[[int, str], None] | None = None,
                 bus_factory: Callable[[], can.BusABC] | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.config = config
        self._on_health = on_health
        self._on_report = on_report
        self._bus_factory = bus_factory or (lambda: open_bus(config.bus))
        self._clock = clock
        self.stats = CanLinkStats()
        self._publisher = DronecanPublisher(config.node_id, config.priorities)
        self._decoder = DronecanDecoder(accept=(ESC_STATUS, NODE_STATUS, RAW_COMMAND))
        self.stats.decoder = self._decoder.stats
        self._reversible: bool | tuple[bool, ...] = config.reversible if config.reversible is not None else True
        self.health = EscHealth(config.n_esc, config.health, 0.0, config.esc_node_ids)
        self._slot_floor = tuple(-1.0 if r else 0.0 for r in
                                 (config.reversible if config.reversible is not None else (True,) * config.n_esc))
        self._cv = threading.Condition()
        # (normalised commands per slot, None = disarmed; time queued)
        self._pending: tuple[tuple[float, ...] | None, float] | None = None
        self._closing = False
        self._session: _Session | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._tx_thread: threading.Thread | None = None
        self._health_task: asyncio.Task[None] | None = None
        self._summary_task: asyncio.Task[None] | None = None
        self._summarised: tuple[int, ...] = (0,) * 5
        self._started_s = 0.0
        self._failing_since_report: int = 0
        self._last_report_s: dict[str, float] = {}
        self._was_lost = False
        self._reopen_at = 0.0
        self._last_status: dict[int, EscStatus] = {}
        self.last_values: tuple[int, ...] = (0,) * config.n_esc

    # ------------------------------------------------------------------ lifecycle (event loop)
    async def start(self) -> None:
        """Start the threads and the health timer; the bus opens in the background (and re-opens)."""
        self._loop = asyncio.get_running_loop()
        self._started_s = self._clock()
        self.health = EscHealth(self.config.n_esc, self.config.health, self._loop.time(), self.config.esc_node_ids)
        self._tx_thread = threading.Thread(target=self._tx_main, name="can-link-tx", daemon=True)
        self._tx_thread.start()
        if self.config.esc_feedback:
            self._health_task = asyncio.create_task(self._health_main())
        self._summary_task = asyncio.create_task(self._summary_main())

    async def close(self, flush_timeout_s: float = 0.3) -> None:
        """Send what is pending (the shutdown's zero command), stop the threads, close the bus."""
        with self._cv:
            self._closing = True
            self._cv.notify_all()
        for task in (self._health_task, self._summary_task):
            if task is not None:
                task.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await task
        thread = self._tx_thread
        if thread is not None:
            end = time.monotonic() + flush_timeout_s + 0.2
            while thread.is_alive() and time.monotonic() < end:
                await asyncio.sleep(0.005)
        session = self._session
        if session is not None:
            await asyncio.get_running_loop().run_in_executor(None, self._shutdown_session, session)

    @property
    def bus_open(self) -> bool:
        return self._session is not None

    # ------------------------------------------------------------------ commands (event loop, never blocks)
    def send_commands(self, commands_16: Sequence[float], armed: bool, now: float) -> None:
        """Queue the newest actuator command (normalised, per ESC slot); all zeros while disarmed."""
        n = self.config.n_esc
        if len(commands_16) < n:
            raise ValueError(f"{len(commands_16)} commands for {n} ESC slots")
        values = tuple(commands_16[:n]) if armed else None     # mapped to int14 in the sender thread
        # what each motor should run on (a unidirectional ESC clamps reverse to 0), for the rpm checks;
        # pacing uses the sender's clock
        self.health.on_command([0.0] * n if values is None else
                               [max(float(v), lo) for v, lo in zip(values, self._slot_floor, strict=True)], now)
        queued = self._clock()
        with self._cv:
            self.stats.commands_in += 1
            if self._pending is not None:
                self.stats.commands_coalesced += 1
            self._pending = (values, queued)
            self._cv.notify()

    # ------------------------------------------------------------------ sender thread
    def _tx_main(self) -> None:
        cfg = self.config
        min_interval = 1.0 / cfg.max_rate_hz
        last_raw_s = -math.inf
        next_status_s = self._clock()
        self._reopen_at = self._clock()
        consecutive_failures = 0
        while True:
            job: tuple[tuple[float, ...] | None, float] | None = None
            status_due = False
            with self._cv:
                while True:
                    now = self._clock()
                    if self._closing and (self._pending is None or self._session is None):
                        return
                    if self._session is None:
                        if now >= self._reopen_at:
                            break
                        self._cv.wait(self._reopen_at - now)
                        continue
                    waits = [next_status_s - now]
                    if self._pending is not None:
                        waits.append(last_raw_s + min_interval - now)
                    if min(waits) <= 0:
                        if self._pending is not None and last_raw_s + min_interval <= now:
                            job, self._pending = self._pending, None
                        status_due = now >= next_status_s
                        break
                    self._cv.wait(min(waits))
            session = self._session
            if session is None:
                self._open_session()
                self._reopen_at = self._clock() + cfg.reopen_period_s
                continue
            if status_due:
                next_status_s = now + cfg.node_status_period_s
                uptime = int(now - self._started_s)
                own_health = HEALTH_OK if bool(self.health.healthy.all()) else HEALTH_WARNING
                frames = self._publisher.node_status(NodeStatus(uptime_s=uptime, health=own_health))
                if self._send_transfer(session, frames) is None:
                    self.stats.node_status_sent += 1
            if job is None:
                continue
            commands, queued_s = job
            if now - queued_s > cfg.stale_command_s:
                self.stats.commands_stale += 1
                continue
            values = (0,) * cfg.n_esc if commands is None else raw_command_values(commands, cfg.n_esc,
                                                                                   self._reversible)
            last_raw_s = now
            error = self._send_transfer(session, self._publisher.raw_command(values))
            if error is None:
                self.stats.transfers_sent += 1
                self.last_values = values
                if consecutive_failures:
                    self._report_from_thread("send_ok", MavSeverity.INFO,
                                             f"CAN sends OK again after {consecutive_failures} failures", force=True)
                consecutive_failures = 0
                continue
            consecutive_failures += 1
            kind = _failure_kind(error)
            self._report_from_thread("send_fail", MavSeverity.WARNING, f"CAN send failing ({kind})",
                                     force=consecutive_failures == 1)
            if kind == "connection" or consecutive_failures >= cfg.reopen_after_failures:
                self._lose_session(session, f"{kind}: {error}")
                consecutive_failures = 0

    def _send_transfer(self, session: _Session, frames: tuple[CanFrame, ...]) -> BaseException | None:
        """Send the frames of one transfer; the error that stopped it, or None."""
        bus, timeout, stats = session.bus, self.config.send_timeout_s, self.stats
        for frame in frames:
            msg = message_from_frame(frame)
            t0 = time.perf_counter()
            try:
                bus.send(msg, timeout=timeout)
            except Exception as exc:  # noqa: BLE001 - any bus error is counted, never raised into the loop
                stats.send_failures += 1
                kind = _failure_kind(exc)
                stats.failures_by_kind[kind] = stats.failures_by_kind.get(kind, 0) + 1
                return exc
            finally:
                took = time.perf_counter() - t0
                stats.max_send_s = max(stats.max_send_s, took)
                if took > timeout:
                    stats.late_sends += 1
            stats.frames_sent += 1
        return None

    def _open_session(self) -> None:
        try:
            bus = self._bus_factory()
        except Exception as exc:  # noqa: BLE001 - a missing adapter / server is retried, not fatal
            self.stats.bus_open_failures += 1
            self._report_from_thread("open", MavSeverity.WARNING, f"CAN bus {self.config.bus} not open",
                                     detail=str(exc), force=self.stats.bus_open_failures == 1)
            return
        session = _Session(bus)
        session.rx_thread = threading.Thread(target=self._rx_main, args=(session,), name="can-link-rx", daemon=True)
        with self._cv:
            self._session = session
        self.stats.bus_opens += 1
        session.rx_thread.start()
        if self._was_lost or self.stats.bus_open_failures:
            self._report_from_thread("open_ok", MavSeverity.INFO, "CAN bus open again", force=True)
        self._was_lost = False

    def _lose_session(self, session: _Session, why: str) -> None:
        with self._cv:
            if self._session is not session:
                return
            self._session = None
        self.stats.bus_losses += 1
        self._was_lost = True
        self._reopen_at = self._clock() + self.config.reopen_period_s
        self._report_from_thread("lost", MavSeverity.CRITICAL, "CAN bus lost: re-opening", detail=why, force=True)
        self._shutdown_session(session)

    @staticmethod
    def _shutdown_session(session: _Session) -> None:
        session.closed = True
        with contextlib.suppress(Exception):
            session.bus.shutdown()

    # ------------------------------------------------------------------ receiver thread
    def _rx_main(self, session: _Session) -> None:
        bus = session.bus
        while not session.closed:
            try:
                msg = bus.recv(0.1)
                if msg is None:
                    continue
                batch = [msg]
                while len(batch) < 64:
                    more = bus.recv(0.0)
                    if more is None:
                        break
                    batch.append(more)
            except Exception as exc:  # noqa: BLE001
                if not session.closed:
                    self._lose_session(session, f"receive: {exc}")
                return
            self._call_in_loop(self._on_messages, batch)

    # ------------------------------------------------------------------ event loop side
    def _call_in_loop(self, fn: Callable[..., None], *args: Any) -> None:
        loop = self._loop
        if loop is None or loop.is_closed():
            return
        with contextlib.suppress(RuntimeError):   # the loop is shutting down
            loop.call_soon_threadsafe(fn, *args)

    def _on_messages(self, batch: list[can.Message]) -> None:
        assert self._loop is not None
        self.receive_messages(batch, self._loop.time())

    def receive_messages(self, batch: Sequence[can.Message], now: float) -> None:
        """Decode frames received from the bus at ``now`` (event-loop time) and feed the ESC health. The
        receiver thread's batches come here through the loop; a test may call it with its own clock."""
        stats, decoder, health = self.stats, self._decoder, self.health
        for msg in batch:
            frame = frame_from_message(msg)
            if frame is None:
                if msg.is_error_frame:
                    stats.rx_error_frames += 1
                else:
                    stats.rx_other += 1             # a remote frame
                continue
            stats.rx_frames += 1
            message = decoder.feed(frame, now)
            if isinstance(message, EscStatus):
                verdict = health.on_status(message, now)
                if verdict in (StatusVerdict.ACCEPTED, StatusVerdict.BOUND):
                    self._last_status[message.esc_index] = message
                    if verdict is StatusVerdict.BOUND:
                        print(f"gcs-bridge: ESC {message.esc_index} is node {message.source_node_id} "
                              "(learned from its first Status, now pinned)", file=sys.stderr)
                else:
                    self._on_foreign_status(message, verdict, now)
            elif isinstance(message, NodeStatus):
                health.on_node_status(message, now)
            elif isinstance(message, RawCommand) and message.source_node_id != self.config.node_id:
                stats.foreign_raw_commands += 1
                if stats.foreign_raw_commands == 1:
                    self._report(MavSeverity.CRITICAL, f"node {message.source_node_id} also sends RawCommand")

    def _on_foreign_status(self, message: EscStatus, verdict: StatusVerdict, now: float) -> None:
        stats, k, node = self.stats, message.esc_index, message.source_node_id
        if verdict is StatusVerdict.UNKNOWN_SLOT:
            stats.unknown_slot_status += 1
            return
        stats.foreign_status += 1
        bound = self.health.escs[k].node_id
        if verdict is StatusVerdict.CONFLICT:
            stats.esc_conflicts += 1
            self._report(MavSeverity.CRITICAL, f"ESC {k}: nodes {bound} and {node} both claim it")
            return
        key = f"foreign {k}"
        if now - self._last_report_s.get(key, -math.inf) >= self.config.report_min_interval_s:
            self._last_report_s[key] = now
            self._report(MavSeverity.WARNING, f"ESC {k}: node {node} Status ignored (ESC is {bound})")

    def zenoh_counters(self) -> tuple[int, int, int, int, int]:
        """``protocols.zenoh_schema.CAN_COUNTER_NAMES`` order: garbage, foreign Status, late sends, failed
        sends, foreign RawCommands."""
        s = self.stats
        return (s.garbage, s.foreign_status, s.late_sends, s.send_failures, s.foreign_raw_commands)

    def summary_text(self) -> str | None:
        """The periodic GCS summary: the counters that grew since the last one (bad: garbage received, foreign:
        Status from another node, late / fail: sends, rival: RawCommands from another node), or None."""
        now_counts = self.zenoh_counters()
        grown = [b - a for a, b in zip(self._summarised, now_counts, strict=True)]
        if not any(grown):
            return None
        self._summarised = now_counts
        labels = ("bad", "foreign", "late", "fail", "rival")   # short: STATUSTEXT holds 50 characters
        return (f"CAN {self.config.summary_period_s:g}s: "
                + ", ".join(f"{n} {label}" for n, label in zip(grown, labels, strict=True) if n))

    async def _summary_main(self) -> None:
        while True:
            await asyncio.sleep(self.config.summary_period_s)
            text = self.summary_text()
            if text is not None:
                self._report(MavSeverity.WARNING, text)

    async def _health_main(self) -> None:
        assert self._loop is not None
        while True:
            await asyncio.sleep(self.config.health_period_s)
            self.check_health(self._loop.time())

    def check_health(self, now: float) -> list[EscChange]:
        """Re-evaluate the ESCs; on a change report it and call ``on_health`` with the thruster mask."""
        changes = self.health.update(now)
        if not changes:
            return changes
        for c in changes:
            if c.healthy:
                self.stats.esc_recoveries += 1
                self._report(MavSeverity.INFO, f"ESC {c.esc_index} back: {c.reason}")
            else:
                self.stats.esc_failures += 1
                self._report(MavSeverity.CRITICAL, f"ESC {c.esc_index} failed: {c.reason}")
        if self._on_health is not None:
            self._on_health(self.health.thruster_mask(self.config.esc_of_thruster))
        return changes

    def esc_status(self, esc_index: int) -> EscStatus | None:
        """The last esc.Status of an ESC slot."""
        return self._last_status.get(esc_index)

    # ------------------------------------------------------------------ reports
    def _report(self, severity: MavSeverity, text: str) -> None:
        if self._on_report is not None:
            self._on_report(severity, text)
        else:
            print(f"gcs-bridge: {text}", file=sys.stderr)

    def _report_from_thread(self, key: str, severity: MavSeverity, text: str, *, detail: str = "",
                            force: bool = False) -> None:
        now = self._clock()
        if not force and now - self._last_report_s.get(key, -math.inf) < self.config.report_min_interval_s:
            return
        self._last_report_s[key] = now
        if detail:
            print(f"gcs-bridge: {text} ({detail})", file=sys.stderr)
        self._call_in_loop(self._report, severity, text)
