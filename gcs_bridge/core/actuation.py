"""From ν and ν_d to actuator commands (pure): controller (law 11) → allocator → thrust curves →
one domain value, `ActuatorCommand`, and the small encoders that put it on a wire.

`ActuatorCommand.channels` holds HIL_CHANNELS normalised commands in [-1, 1] indexed by ESC index
(thruster direction applied); a wrench-box vehicle (no thruster geometry) sends τ_achieved / τ_max per
DOF instead. The output back-end is chosen once, at start: `encoder_for(output, ...)` gives the
HIL_ACTUATOR_CONTROLS encoder (the PX4 simulator convention, and sim-vehicle's), the
MAV_CMD_DO_SET_ACTUATOR encoder (PX4 ≥ 1.14), or none (DroneCAN: the shell's CAN link sends the
commands as esc.RawCommand).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from math import isfinite
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.allocation.allocator import AllocationResult, ThrusterAllocator
from gcs_bridge.control import VelocityController
from gcs_bridge.control.controller import ControllerState
from gcs_bridge.control.rate_filter import first_order_gain
from gcs_bridge.core.assembly import Actuation
from gcs_bridge.core.telemetry import TelemetrySample
from gcs_bridge.model import VehicleParams
from gcs_bridge.model.straight_line import array_of, compile_function, unpack
from gcs_bridge.model.thrust_curve import ThrustCurveSet
from protocols.mavlink import events as ev
from protocols.mavlink.enums import HIL_CHANNELS, MavCmd, MavModeFlag

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: a force far below what a thruster can resolve is "off", not the edge of the deadband (the exact
#: inverse of a curve with a deadband sends any positive force to its edge)
THRUST_RESOLUTION_N = 0.01
#: MAV_CMD_DO_SET_ACTUATOR carries six actuators per command (params 1..6; param 7 = the set index)
ACTUATORS_PER_SET = 6

OUTPUTS = ("hil", "do_set_actuator", "dronecan")

ZERO_CHANNELS = np.zeros(HIL_CHANNELS)
ZERO_CHANNELS.flags.writeable = False

#: a controller state's fields as lists: z, integrating (None: every DOF), setpoint_filtered, setpoint_rate
_StateLists = tuple[list[float], list[bool] | None, list[float] | None, list[float]]


@dataclass(frozen=True, slots=True, eq=False)
class ActuatorCommand:
    """One actuator command: ``channels`` (HIL_CHANNELS,) in [-1, 1] by ESC index, for the telemetry
    sample of ``time_usec`` (a lockstep simulator matches on it)."""

    time_usec: int
    channels: Array
    armed: bool

    @classmethod
    def zero(cls, time_usec: int) -> ActuatorCommand:
        return cls(time_usec, ZERO_CHANNELS, False)

    @classmethod
    def of(cls, time_usec: int, channels: Array, armed: bool) -> ActuatorCommand:
        """The constructor's object without a frozen __init__'s per-field object.__setattr__ (hot path)."""
        out = object.__new__(cls)
        _SET_TIME(out, time_usec)
        _SET_CHANNELS(out, channels)
        _SET_ARMED(out, armed)
        return out


@dataclass(frozen=True, slots=True, eq=False)
class ControlResult:
    """One control step: the law's τ, what the allocator delivered, and the command."""

    tau_cmd: Array
    allocation: AllocationResult
    command: ActuatorCommand
    non_finite: bool           # the command was not finite and zero was sent instead

    @classmethod
    def of(cls, tau_cmd: Array, allocation: AllocationResult, command: ActuatorCommand,
           non_finite: bool) -> ControlResult:
        """The constructor's object without a frozen __init__'s per-field object.__setattr__ (hot path)."""
        out = object.__new__(cls)
        _SET_TAU(out, tau_cmd)
        _SET_ALLOCATION(out, allocation)
        _SET_COMMAND(out, command)
        _SET_NON_FINITE(out, non_finite)
        return out


# the slots' own setters, which a frozen dataclass's __setattr__ does not block
_SET_TIME, _SET_CHANNELS, _SET_ARMED = (vars(ActuatorCommand)[f].__set__ for f in ("time_usec", "channels", "armed"))
_SET_TAU, _SET_ALLOCATION, _SET_COMMAND, _SET_NON_FINITE = (
    vars(ControlResult)[f].__set__ for f in ("tau_cmd", "allocation", "command", "non_finite"))


class ActuatorEncoder(Protocol):
    def encode(self, command: ActuatorCommand) -> list[ev.MavlinkEvent]: ...


class HilEncoder:
    """HIL_ACTUATOR_CONTROLS with the armed flag in ``mode``."""

    def encode(self, command: ActuatorCommand) -> list[ev.MavlinkEvent]:
        return [ev.HilActuatorControls(time_usec=int(command.time_usec), controls=tuple(command.channels.tolist()),
                                       mode=MavModeFlag.SAFETY_ARMED if command.armed else 0, flags=0)]


class DoSetActuatorEncoder:
    """MAV_CMD_DO_SET_ACTUATOR, one COMMAND_LONG per set of six actuators in use."""

    def __init__(self, channels_used: int, target_system: int = 1, target_component: int = 1) -> None:
        self.sets = -(-channels_used // ACTUATORS_PER_SET)
        self.target = (target_system, target_component)

    def encode(self, command: ActuatorCommand) -> list[ev.MavlinkEvent]:
        values = command.channels.tolist()
        return [ev.CommandLong(command=MavCmd.DO_SET_ACTUATOR,
                               params=(*values[ACTUATORS_PER_SET * k: ACTUATORS_PER_SET * (k + 1)], float(k)),
                               target_system=self.target[0], target_component=self.target[1])
                for k in range(self.sets)]


class NoMavlinkEncoder:
    """DroneCAN output: nothing goes to the vehicle's MAVLink link."""

    def encode(self, command: ActuatorCommand) -> list[ev.MavlinkEvent]:
        return []


def encoder_for(output: str, channels_used: int) -> ActuatorEncoder:
    if output == "hil":
        return HilEncoder()
    if output == "do_set_actuator":
        return DoSetActuatorEncoder(channels_used)
    if output == "dronecan":
        return NoMavlinkEncoder()
    raise ValueError(f"output must be one of {OUTPUTS}, got {output!r}")


def _straight_line_channels(curves: ThrustCurveSet, esc_index: list[int],
                            direction: list[float]) -> Callable[[list[float]], list[float]]:
    """`ActuationChain._channels` for one vehicle's thruster forces (finite) as compiled straight-line
    code: forces below THRUST_RESOLUTION_N to 0, the inverse thrust curves, the direction, the ESC order,
    the clip to [-1, 1]; the same operations as the array form."""
    n = len(esc_index)
    forces, commands = [f"f{k}" for k in range(n)], [f"c{k}" for k in range(n)]
    body = [unpack(forces, "forces")]
    body += [f"{f} = 0.0 if abs({f}) < {THRUST_RESOLUTION_N!r} else {f}" for f in forces]
    body += curves.straight_line_commands(forces, commands)
    out = ["0.0"] * HIL_CHANNELS
    for k, (esc, d) in enumerate(zip(esc_index, direction, strict=True)):
        body.append(f"h{k} = {d!r} * {commands[k]}")
        out[esc] = f"(-1.0 if h{k} < -1.0 else 1.0 if h{k} > 1.0 else h{k})"
    body.append(f"return [{', '.join(out)}]")
    channels: Callable[[list[float]], list[float]] = compile_function("channels_of_forces", ["forces"], body)
    return channels


def channels_used(params: VehicleParams, n_dof: int) -> int:
    """How many output channels carry a command: the highest ESC index + 1 (or one per DOF)."""
    return (max(t.esc_index for t in params.thrusters) + 1) if params.thrusters else n_dof


class ActuationChain:
    """Controller state, allocator (with the thrusters' health) and thrust curves of one vehicle.

    ``fused=False`` runs every step as the separate `compute`, `allocate`, `advance` and curve calls (the
    reference the fused one-vehicle step is tested against)."""

    def __init__(self, params: VehicleParams, actuation: Actuation, controller: VelocityController, *,
                 fused: bool = True) -> None:
        self.params = params
        self.fused = fused
        self.actuation = actuation
        self.healthy: BoolArray = np.ones(actuation.n_thrusters, dtype=bool)
        self._esc_index = np.array([t.esc_index for t in params.thrusters], dtype=int)
        self._direction = np.array([t.direction for t in params.thrusters], dtype=float)
        self._esc_index_l: list[int] = self._esc_index.tolist()
        self._direction_l: list[float] = self._direction.tolist()
        # The controller state is kept either as a ControllerState or, after a fused step, as its fields'
        # lists (the next step reads those; the arrays are made only when someone asks for the state).
        self._state: ControllerState | None = controller.initial_state()
        self._state_lists: _StateLists | None = None
        self._all_integrating: BoolArray | None = None
        # the controller and actuation `fusable` last accepted
        self._fused_with: tuple[VelocityController | None, Actuation | None] = (None, None)
        self._filter_gain: tuple[float, float, float] = (math.nan, math.nan, 0.0)  # cut-off, dt, α
        self._channels_of = None if actuation.curves is None else _straight_line_channels(
            actuation.curves, self._esc_index_l, self._direction_l)

    @property
    def controller_state(self) -> ControllerState:
        state = self._state
        if state is None:
            assert self._state_lists is not None and self._all_integrating is not None
            z, integrating, filtered, rate = self._state_lists
            n = len(z)
            packed = array_of(z + rate) if filtered is None else array_of(z + rate + filtered)
            state = self._state = ControllerState.of(
                packed[:n], self._all_integrating if integrating is None else np.array(integrating),
                None if filtered is None else packed[2 * n:], packed[n:2 * n])
        return state

    @controller_state.setter
    def controller_state(self, state: ControllerState) -> None:
        self._state, self._state_lists = state, None

    def reset(self, controller: VelocityController) -> None:
        """Forget the integral state (arming, a failsafe, another law)."""
        self.controller_state = controller.initial_state()

    def step(self, controller: VelocityController, sample: TelemetrySample, nu_d: Array, nu_d_dot: Array,
             dt: float) -> ControlResult:
        """One control period, armed: τ from the law, allocated, turned into channels."""
        fused_controller, fused_actuation = self._fused_with
        if self.fused and sample.nu.ndim == 1 and nu_d.ndim == 1 and (
                self._state_lists is not None or self.controller_state.z.ndim == 1) and (
                (controller is fused_controller and self.actuation is fused_actuation) or self.fusable(controller)):
            self._fused_with = (controller, self.actuation)
            return self._step_one(controller, sample, nu_d, nu_d_dot, dt)
        state = self.controller_state
        step = controller.compute(state, sample.nu, sample.R_NB, nu_d, nu_d_dot, dt)
        result = self.actuation.allocator.allocate(step.law.tau)
        self.controller_state = controller.advance(state, step, result.wrench_unallocated, dt)
        channels = self._channels(result)
        finite = bool(np.all(np.isfinite(channels)))
        channels = np.clip(channels, -1.0, 1.0) if finite else ZERO_CHANNELS
        return ControlResult(step.law.tau, result, ActuatorCommand(sample.time_usec, channels, True),
                             non_finite=not finite)

    def fusable(self, controller: VelocityController) -> bool:
        """Whether `step` can run as one fused scalar step: one vehicle with straight-line law code,
        thruster geometry with curves and the thruster allocator."""
        law = controller.law
        return (law.scalar_period is not None and law.scalar_integral_push is not None
                and self.actuation.curves is not None and isinstance(self.actuation.allocator, ThrusterAllocator)
                and self.controller_state.z.ndim == 1)

    def _step_one(self, controller: VelocityController, sample: TelemetrySample, nu_d: Array,
                  nu_d_dot: Array | None, dt: float) -> ControlResult:
        """`step` for one vehicle fused: `compute` → `allocate` → `advance` → thrust curves on Python
        floats, the same operations in the same order as the separate calls (the allocator's products to
        rounding); arrays only for what leaves the step (τ and the channels; the allocation's and the
        controller state's on access)."""
        lists = self._state_lists
        if lists is None:
            state = self.controller_state
            filtered = state.setpoint_filtered
            lists = (state.z.tolist(), None if state.integrating.all() else state.integrating.tolist(),
                     None if filtered is None else filtered.tolist(), state.setpoint_rate.tolist())
        z, integrating, filtered_l, last_rate = lists
        nu_l = sample.nu.tolist()
        n = len(nu_l)
        period = controller.law.scalar_period
        assert period is not None
        if nu_d_dot is None and filtered_l is not None and dt > 0:
            cutoff, gain_dt, alpha = self._filter_gain
            if cutoff != controller.derivative_cutoff_hz or gain_dt != dt:
                alpha = first_order_gain(controller.derivative_cutoff_hz, dt)
                self._filter_gain = (controller.derivative_cutoff_hz, dt, alpha)
        else:
            alpha = 0.0
        flat = period(nu_l, nu_d.tolist(), None if nu_d_dot is None else nu_d_dot.tolist(), filtered_l, last_rate,
                      alpha, dt, z, [True] * n if integrating is None else integrating, sample.R_NB[2].tolist(),
                      max(dt, 0.0))
        tau_l, nu_error = flat[:n], flat[n:2 * n]
        allocator = self.actuation.allocator
        assert isinstance(allocator, ThrusterAllocator)
        result, forces, unallocated = allocator.allocate_lists(tau_l)
        mask = controller.mask_lists(nu_l, nu_error, tau_l, unallocated)
        if self._all_integrating is None:
            self._all_integrating = controller.all_integrating(n)
        self._state, self._state_lists = None, (flat[7 * n:], mask, flat[6 * n:7 * n], flat[5 * n:6 * n])

        if not isfinite(sum(forces)):
            assert self.actuation.curves is not None
            self.actuation.curves.command_from_force(np.array(forces))   # raises as the array form does
        assert self._channels_of is not None
        channels = self._channels_of(forces)
        finite = isfinite(sum(channels))   # a sum of commands in [-1, 1] is finite iff each one is
        out = array_of(channels) if finite else ZERO_CHANNELS
        return ControlResult.of(array_of(tau_l), result, ActuatorCommand.of(sample.time_usec, out, True), not finite)

    def _channels(self, result: AllocationResult) -> Array:
        channels = np.zeros(HIL_CHANNELS)
        curves = self.actuation.curves
        if curves is None:
            assert self.params.wrench_box_max_abs is not None
            values = result.wrench_achieved / self.params.wrench_box_max_abs
            channels[: len(values)] = values
        else:
            forces = np.where(np.abs(result.forces_N) < THRUST_RESOLUTION_N, 0.0, result.forces_N)
            channels[self._esc_index] = self._direction * curves.command_from_force(forces)
        return channels

    def set_health(self, healthy: BoolArray) -> bool:
        """Re-allocate around failed thrusters; False when nothing changed (or no thruster geometry)."""
        healthy = np.asarray(healthy, dtype=bool)
        allocator = self.actuation.allocator
        if not isinstance(allocator, ThrusterAllocator) or healthy.shape != self.healthy.shape or \
                np.array_equal(healthy, self.healthy):
            return False
        self.healthy = healthy.copy()
        self.actuation = replace(self.actuation, allocator=allocator.with_health(healthy))
        return True

    @property
    def unreachable_dofs(self) -> tuple[int, ...]:
        return self.actuation.allocator.unreachable_dofs


__all__ = ["OUTPUTS", "THRUST_RESOLUTION_N", "ZERO_CHANNELS", "ActuationChain", "ActuatorCommand", "ActuatorEncoder",
           "ControlResult", "DoSetActuatorEncoder", "HilEncoder", "NoMavlinkEncoder", "channels_used",
           "encoder_for"]
