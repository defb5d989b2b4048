"""The simulated vehicle as one pure step machine: commands in, telemetry and truth out. No I/O.

The node feeds it decoded HIL_ACTUATOR_CONTROLS with ``receive(event, now_s)``, asks for the telemetry of
the current step with ``telemetry()`` and advances it with ``step(now_s)``. ``now_s`` is the clock
the command timeout is measured on: the simulation time in lockstep, the event-loop clock in real time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from gcs_bridge.model import VehicleParams
from protocols.mavlink.enums import MAV_TYPE_BY_KIND
from protocols.mavlink.events import HilActuatorControls, MavlinkEvent
from sim_vehicle.config import SimConfig
from sim_vehicle.telemetry import (
    RateDivider,
    attitude_of,
    heartbeat,
    local_position_ned_of,
    measured_values,
    odometry_of,
    time_usec_of_step,
)
from sim_vehicle.telemetry_frames import TelemetryEncoder
from sim_vehicle.thrusters import ActuationOutput, ActuatorCommand, actuation_for, actuator_command
from sim_vehicle.truth_log import TruthLogFormat
from sim_vehicle.truth_plant import TruthPlant, truth_model

Array = NDArray[np.float64]


class PlantDiverged(ArithmeticError):
    """The integration produced a non-finite state (step too long for the dynamics, absurd parameters)."""


@dataclass
class CommandStats:
    received: int = 0
    clamped_channels: int = 0
    non_finite_channels: int = 0
    timeouts: int = 0        # transitions from a live command to "timed out"


@dataclass(frozen=True, slots=True, eq=False)
class StepRecord:
    """Step k: its time, the state at t_k, and what the actuators applied over [t_k, t_k+dt)."""

    step_index: int
    t_s: float
    x: Array
    output: ActuationOutput


#: what a step carries: HEARTBEAT, ODOMETRY, ATTITUDE + LOCAL_POSITION_NED due, and the step's
#: `measured_values` (None when neither ODOMETRY nor ATTITUDE is due)
_DueMessages = tuple[bool, bool, bool, list[float] | None]


class SimulatedVehicle:
    """Plant + actuators + telemetry of one vehicle with truth parameters (see the package docstring)."""

    def __init__(self, params: VehicleParams, config: SimConfig, x0: ArrayLike | None = None) -> None:
        self.params = params
        self.config = config
        self.plant = TruthPlant(truth_model(params, config.mass_scale), config.dt_s, x0)
        self.actuation = actuation_for(params, config)
        self.truth_format = TruthLogFormat(self.actuation.names, params.dof_indices)
        self._rng = np.random.default_rng(config.seed)
        self._odometry = RateDivider(config.odometry_rate_hz, config.rate_hz)
        self._attitude = RateDivider(config.attitude_position_rate_hz, config.rate_hz)
        self._heartbeat = RateDivider(min(config.heartbeat_rate_hz, config.rate_hz), config.rate_hz)
        self._command: ActuatorCommand | None = None
        self._command_time_s = 0.0
        self._timed_out = True
        self._telemetry_cache: tuple[int, list[MavlinkEvent]] | None = None
        self._measured_cache: tuple[int, _DueMessages] | None = None
        self.mav_type = MAV_TYPE_BY_KIND[params.kind]     #: HEARTBEAT.type
        self.armed = False
        self.stats = CommandStats()

    # --- time ------------------------------------------------------------------------------------

    @property
    def step_index(self) -> int:
        return self.plant.step_index

    @property
    def t_s(self) -> float:
        return self.plant.t_s

    @property
    def time_usec(self) -> int:
        """Simulation time of the current step in µs (ODOMETRY.time_usec)."""
        return time_usec_of_step(self.step_index, self.config.rate_hz)

    def odometry_due(self) -> bool:
        """Whether the current step's telemetry carries ODOMETRY (lockstep waits only on those steps)."""
        return self._odometry.due(self.step_index)

    # --- commands --------------------------------------------------------------------------------

    def receive(self, event: HilActuatorControls, now_s: float) -> None:
        """A HIL_ACTUATOR_CONTROLS arrived at ``now_s``; it is the command from now on."""
        command = actuator_command(event.controls, event.mode)
        self.stats.received += 1
        self.stats.clamped_channels += command.clamped
        self.stats.non_finite_channels += command.non_finite
        self._command, self._command_time_s = command, now_s

    def apply_command(self, command: ActuatorCommand | None, now_s: float) -> None:
        """A command from another source (the emulated CAN ESCs, which keep their own timeouts): the
        command from now on; None = motors off."""
        self._command, self._command_time_s = command, now_s

    def active_command(self, now_s: float) -> ActuatorCommand | None:
        """The last command, or None if there is none or it is older than the actuator timeout."""
        live = self._command is not None and now_s - self._command_time_s <= self.config.actuator_timeout_s
        if not live and not self._timed_out and self._command is not None:
            self.stats.timeouts += 1
        self._timed_out = not live
        return self._command if live else None

    # --- telemetry -------------------------------------------------------------------------------

    def heartbeat(self) -> MavlinkEvent:
        return heartbeat(self.params.kind, self.armed)

    def _due_messages(self) -> _DueMessages:
        """Which messages the current step carries and the measurement they report (noise drawn here,
        once per step: the events and the frames of a step report the same draw)."""
        k = self.step_index
        cache = self._measured_cache
        if cache is not None and cache[0] == k:
            return cache[1]
        odometry_due, attitude_due = self._odometry.due(k), self._attitude.due(k)
        values = (measured_values(self.plant.x, self.config.noise, self._rng) if odometry_due or attitude_due
                  else None)
        due = (self._heartbeat.due(k), odometry_due, attitude_due, values)
        self._measured_cache = (k, due)
        return due

    def telemetry(self) -> list[MavlinkEvent]:
        """The messages due at the current step (noise drawn once per step; repeated calls within a step
        return the same events, so re-sending does not change the noise sequence)."""
        k = self.step_index
        if self._telemetry_cache is not None and self._telemetry_cache[0] == k:
            return self._telemetry_cache[1]
        heartbeat_due, odometry_due, attitude_due, values = self._due_messages()
        events: list[MavlinkEvent] = []
        if heartbeat_due:
            events.append(self.heartbeat())
        if values is not None:
            time_usec = self.time_usec
            if odometry_due:
                events.append(odometry_of(values, time_usec, self.config.noise))
            if attitude_due:
                events.append(attitude_of(values, time_usec // 1000))
                events.append(local_position_ned_of(values, time_usec // 1000))
        self._telemetry_cache = (k, events)
        return events

    def telemetry_datagram(self, encoder: TelemetryEncoder) -> bytes:
        """The frames of `telemetry` as one datagram (b"" when nothing is due), packed by ``encoder``
        without building the events: the bytes ``encoder``'s codec twin would give for `telemetry`."""
        heartbeat_due, odometry_due, attitude_due, values = self._due_messages()
        frames = encoder.heartbeat(self.mav_type, self.armed) if heartbeat_due else b""
        if values is not None:
            time_usec = self.time_usec
            if odometry_due:
                frames += encoder.odometry(values, time_usec)
            if attitude_due:
                frames += encoder.attitude(values, time_usec // 1000)
                frames += encoder.local_position_ned(values, time_usec // 1000)
        return frames

    # --- stepping --------------------------------------------------------------------------------

    def step(self, now_s: float) -> StepRecord:
        """Advance one step under the active command (checked against the timeout at ``now_s``).
        Raises PlantDiverged if the new state is not finite (the state stays at the last finite one)."""
        plant = self.plant
        k, t, x = plant.step_index, plant.step_index * plant.dt_s, plant.x
        output = self.actuation.step(self.active_command(now_s), t)
        self.armed = output.armed
        x_next = plant.step_list(output.tau.tolist())
        # a finite sum proves every value finite; an overflowing sum goes to the exact check
        if not math.isfinite(sum(x_next)) and not all(map(math.isfinite, x_next)):
            plant.x, plant.step_index = x, k
            raise PlantDiverged(f"the plant state became non-finite in the step from t = {t:.6f} s "
                                f"(try a higher --rate)")
        return StepRecord(k, t, x, output)

    def truth_row(self, record: StepRecord) -> str:
        return self.truth_format.row(record.t_s, record.x, record.output.tau, record.output.forces_N,
                                     record.output.armed)
