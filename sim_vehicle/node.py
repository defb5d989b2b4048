"""The asyncio shell of the simulator: one UDP link, the MAVLink codec, the clock, the truth-log file.

Real time: step k runs at t0 + k·dt on the event-loop clock with the last actuator command received
(timed out after ``actuator_timeout_s`` on that clock); the telemetry of step k goes out just before.

Lockstep: the telemetry of step k goes out (ODOMETRY time_usec = k·dt) and the node waits; the datagram
callback that delivers the HIL_ACTUATOR_CONTROLS with exactly that time_usec applies it, steps the plant
and sends step k+1's telemetry, all in one callback (no task switch per step). Steps without ODOMETRY
(a telemetry rate below the step rate) advance at once under the last command. While waiting, the
current telemetry (and a HEARTBEAT) is re-sent every ``lockstep_resend_s`` so a bridge that starts
later, or a lost datagram, does not stall the run.
"""

from __future__ import annotations

import asyncio
import contextlib
import signal
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, TextIO

from gcs_bridge.transports.udp import LinkError, LinkSpec, LinkStats, UdpLink
from protocols.mavlink import HilActuatorControls, MavlinkCodec, MavlinkStats
from protocols.mavlink.enums import MavComponent, MavModeFlag
from sim_vehicle.lockstep import LockstepGate, LockstepStats
from sim_vehicle.simulator import CommandStats, PlantDiverged, SimulatedVehicle
from sim_vehicle.telemetry_frames import TelemetryEncoder

if TYPE_CHECKING:
    from sim_vehicle.can_host import EscCanNode
    from sim_vehicle.esc_emulation import EscBankStats
    from sim_vehicle.truth_zenoh import TruthPublisher

REALTIME_MAX_LAG_S = 0.5         # further behind than this: give up catching up, count an overrun


@dataclass
class RunSummary:
    steps: int = 0
    sim_time_s: float = 0.0
    wall_s: float = 0.0              # from the first step to the end (lockstep: from the first answer)
    busy_s: float = 0.0              # of which in the simulator's own work (decode, step, log, encode, send)
    overruns: int = 0                # real time: times the loop fell more than REALTIME_MAX_LAG_S behind
    stopped_by_signal: bool = False
    lockstep: LockstepStats | None = None
    commands: CommandStats = field(default_factory=CommandStats)
    codec: MavlinkStats | None = None
    link: LinkStats | None = None
    can: EscBankStats | None = None

    @property
    def steps_per_s(self) -> float:
        return self.steps / self.wall_s if self.wall_s > 0 else 0.0

    @property
    def busy_us_per_step(self) -> float:
        return 1e6 * self.busy_s / self.steps if self.steps else 0.0


class VehicleNode:
    """Runs one `SimulatedVehicle` on one link until its duration is simulated or it is stopped."""

    def __init__(self, vehicle: SimulatedVehicle, link: LinkSpec, truth_log: TextIO | None = None,
                 can: EscCanNode | None = None, truth_zenoh: TruthPublisher | None = None, *,
                 install_signal_handlers: bool = True) -> None:
        """``can``: the thrusters take their commands from emulated DroneCAN ESCs on this bus (real time
        only; HIL_ACTUATOR_CONTROLS is then ignored). ``install_signal_handlers=False``: SIGINT/SIGTERM are
        the caller's (several nodes in one loop)."""
        if can is not None and vehicle.config.lockstep:
            raise ValueError("CAN ESC emulation runs in real time only")
        self.vehicle = vehicle
        self.can = can
        self.link_spec = link
        self.truth_log = truth_log
        self.truth_zenoh = truth_zenoh   # a started TruthPublisher, or None (ground truth on zenoh)
        self.config = vehicle.config
        self.codec = MavlinkCodec(self.config.system_id, MavComponent.AUTOPILOT1)   # decodes the commands
        self.encoder = TelemetryEncoder(self.config.system_id, MavComponent.AUTOPILOT1, self.config.noise)
        self.gate = LockstepGate(self.config.lockstep_resend_s, self.config.lockstep_pace_s)
        self.summary = RunSummary()
        self._link: UdpLink | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._finished: asyncio.Event | None = None
        self._stopping = False
        self._t_first_s: float | None = None
        self._error: PlantDiverged | None = None
        self._t_last_s = 0.0
        self._signals = install_signal_handlers

    # --- lifecycle -------------------------------------------------------------------------------

    def stop(self, by_signal: bool = False) -> None:
        """End the run after the current step (safe to call from a signal handler)."""
        self._stopping = True
        self.summary.stopped_by_signal |= by_signal
        if self._finished is not None:
            self._finished.set()

    async def run(self, on_open: Callable[[], None] | None = None) -> RunSummary:
        """Run to the end; raises LinkError (one sentence) if the link cannot be opened and PlantDiverged
        if the integration blew up. ``on_open`` is called once the link is up."""
        loop = self._loop = asyncio.get_running_loop()
        self._finished = asyncio.Event()
        self._install_signal_handlers(loop)
        try:
            self._link = await UdpLink.open(self.link_spec, self._on_datagram)
        except OSError as exc:
            self._remove_signal_handlers(loop)
            raise LinkError(f"cannot open the link {self.link_spec} ({exc.strerror or exc})") from None
        if self.can is not None:
            try:
                await self.can.start()
            except OSError as exc:
                self._link.close()
                self._remove_signal_handlers(loop)
                raise LinkError(f"cannot open the CAN bus {self.can.spec} ({exc.strerror or exc})") from None
        if on_open is not None:
            on_open()
        if self.truth_log is not None:
            self.truth_log.write(self.vehicle.truth_format.header())
        try:
            if self.config.lockstep:
                resender = asyncio.create_task(self._resend_while_waiting())
                self._send_and_wait()
                await self._finished.wait()
                resender.cancel()
                with contextlib.suppress(asyncio.CancelledError):
                    await resender
            else:
                await self._run_real_time()
        finally:
            self._link.close()
            if self.can is not None:
                await self.can.close()
            self._remove_signal_handlers(loop)
            if self.truth_log is not None:
                self.truth_log.flush()
        if self._error is not None:
            raise self._error
        s = self.summary
        s.sim_time_s = self.vehicle.t_s
        s.wall_s = 0.0 if self._t_first_s is None else self._t_last_s - self._t_first_s
        s.lockstep = self.gate.stats if self.config.lockstep else None
        s.commands = self.vehicle.stats
        s.codec = self.codec.stats
        s.link = self._link.stats
        s.can = self.can.bank.stats if self.can is not None else None
        return s

    def _install_signal_handlers(self, loop: asyncio.AbstractEventLoop) -> None:
        if not self._signals:
            return
        for sig in (signal.SIGINT, signal.SIGTERM):
            # not the main thread / platform
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.add_signal_handler(sig, self.stop, True)

    def _remove_signal_handlers(self, loop: asyncio.AbstractEventLoop) -> None:
        if not self._signals:
            return
        for sig in (signal.SIGINT, signal.SIGTERM):
            with contextlib.suppress(NotImplementedError, RuntimeError, ValueError):
                loop.remove_signal_handler(sig)

    # --- wire ------------------------------------------------------------------------------------

    def _send_telemetry(self, with_heartbeat: bool = False) -> None:
        """All messages of the current step in one datagram (as ArduPilot's UDP links pack them),
        after a HEARTBEAT if asked for."""
        vehicle = self.vehicle
        data = vehicle.telemetry_datagram(self.encoder)
        if with_heartbeat:
            data = self.encoder.heartbeat(vehicle.mav_type, vehicle.armed) + data
        if data and self._link is not None:
            self._link.send(data)

    def _on_datagram(self, data: bytes) -> None:
        assert self._loop is not None
        now = self._loop.time()
        busy_from = time.perf_counter()
        for event in self.codec.feed(data, now):
            if not isinstance(event, HilActuatorControls) or self._stopping or self.can is not None:
                continue
            if not self.config.lockstep:
                self.vehicle.receive(event, now)
            elif (self.config.start_when_armed and self.vehicle.step_index == 0
                  and not event.mode & MavModeFlag.SAFETY_ARMED):
                continue   # a reproducible run starts at the first armed answer, whenever the GCS arms
            elif self.gate.offer(event):
                if self._t_first_s is None:
                    self._t_first_s = now
                self.vehicle.receive(event, self.vehicle.t_s)
                delay = self.gate.release_s(now) - now
                if delay > 0:
                    self._loop.call_later(delay, self._advance_unless_stopping)
                else:
                    self._advance_lockstep()
        self.summary.busy_s += time.perf_counter() - busy_from

    def _loop_time(self) -> float:
        """The event-loop clock (run() sets the loop before anything steps)."""
        assert self._loop is not None
        return self._loop.time()

    def _finished_steps(self) -> bool:
        steps = self.config.steps
        return self._stopping or (steps is not None and self.vehicle.step_index >= steps)

    def _step(self) -> None:
        vehicle = self.vehicle
        now = vehicle.t_s if self.config.lockstep else self._loop_time()
        try:
            record = vehicle.step(now)
        except PlantDiverged as exc:
            self._error = exc
            self.stop()
            return
        self.summary.steps += 1
        if self.truth_log is not None:
            self.truth_log.write(vehicle.truth_row(record))
        if self.truth_zenoh is not None:
            self.truth_zenoh.publish(record)

    # --- lockstep --------------------------------------------------------------------------------

    def _send_and_wait(self) -> bool:
        """Send the current step's telemetry; True if it carries ODOMETRY (now awaited)."""
        vehicle = self.vehicle
        self._send_telemetry()
        if vehicle.odometry_due():
            self.gate.expect(vehicle.time_usec, self._loop_time())
            return True
        return False

    def _advance_lockstep(self) -> None:
        """The awaited answer is in: step, and keep stepping until the next ODOMETRY is out."""
        while True:
            self._step()
            self._t_last_s = self._loop_time()
            if self._finished_steps():
                assert self._finished is not None      # set by run() before the first step
                self._finished.set()
                return
            if self._send_and_wait():
                return

    def _advance_unless_stopping(self) -> None:
        """A paced step's release (the run may have ended while it waited)."""
        if not self._stopping:
            self._advance_lockstep()

    async def _resend_while_waiting(self) -> None:
        loop = self._loop
        assert loop is not None
        while True:
            await asyncio.sleep(self.config.lockstep_resend_s / 4)
            if self.gate.resend_due(loop.time()):
                self._send_telemetry(with_heartbeat=True)

    # --- real time -------------------------------------------------------------------------------

    async def _run_real_time(self) -> None:
        loop = self._loop
        assert loop is not None
        dt = self.config.dt_s
        t0 = loop.time()
        self._t_first_s = t0
        k0 = 0   # step index t0 refers to (moves on an overrun)
        while not self._finished_steps():
            k = self.vehicle.step_index
            delay = t0 + (k - k0) * dt - loop.time()
            if delay > 0:
                await asyncio.sleep(delay)
            else:
                if delay < -REALTIME_MAX_LAG_S:
                    self.summary.overruns += 1
                    t0, k0 = loop.time(), k
                await asyncio.sleep(0)   # let datagrams in while catching up
            if self._stopping:
                break
            busy_from = time.perf_counter()
            if self.can is not None:
                self.vehicle.apply_command(self.can.actuator_command(), loop.time())
            self._send_telemetry()
            self._step()
            self._t_last_s = loop.time()
            self.summary.busy_s += time.perf_counter() - busy_from
