"""ESC emulation: HIL_ACTUATOR_CONTROLS channels -> thruster forces -> body wrench τ. Pure, no I/O.

Thrust vehicles: thruster i takes ``controls[esc_index_i] · direction_i`` as its normalised command,
the *truth* thrust curve gives the steady force, a first-order lag (time constant T) the force
actually produced, and τ = B f with B the effectiveness matrix over the vehicle's DOFs.
Wrench-box vehicles (no thrusters, e.g. the AS500 airship): τ_i = controls[i] · max_abs_i for the
i < n DOFs, through the same lag.

Zero thrust (at once, no spin-down) when disarmed, when the command has timed out (the caller passes
``None``), and for a failed thruster from its failure time. τ is held over a step (zero-order hold); the
value returned is the exact mean of the lagged force over the step, so the plant gets the right impulse.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.model.effectiveness import effectiveness_matrix
from gcs_bridge.model.straight_line import array_of, compile_function, unpack
from gcs_bridge.model.thrust_curve import ThrustCurve, ThrustCurveSet
from gcs_bridge.model.vehicle_file import ThrustCurveTable, ThrusterParams, VehicleParams
from protocols.mavlink.enums import HIL_CHANNELS, MavModeFlag
from sim_vehicle.config import ScenarioError, SimConfig, ThrusterFailure

Array = NDArray[np.float64]



@dataclass(frozen=True, slots=True, eq=False)
class ActuatorCommand:
    """One HIL_ACTUATOR_CONTROLS as the ESCs see it: 16 finite channels in [-1, 1] and the armed bit.

    ``clamped`` / ``non_finite`` count the channels that were outside [-1, 1] / NaN or ±Inf (-> 0).
    """

    controls: Array
    armed: bool
    clamped: int = 0
    non_finite: int = 0


_SAFETY_ARMED = int(MavModeFlag.SAFETY_ARMED)   # an int: IntFlag's own & is a Python-level call
_pack_channels = struct.Struct(f"<{HIL_CHANNELS}d").pack


def actuator_command(controls: Sequence[float], mode: int) -> ActuatorCommand:
    """Sanitise raw channels: NaN/±Inf -> 0 (counted), outside [-1, 1] -> clamped (counted), missing
    channels -> 0, extra channels dropped. ``mode`` carries MAV_MODE_FLAG_SAFETY_ARMED (128) when armed."""
    armed = bool(int(mode) & _SAFETY_ARMED)
    values = tuple(controls)[:HIL_CHANNELS]
    # the usual case: 16 finite channels in [-1, 1] (a NaN or ±Inf makes the sum non-finite)
    if (len(values) == HIL_CHANNELS and math.isfinite(sum(values))
            and min(values) >= -1.0 and max(values) <= 1.0):
        return ActuatorCommand(np.frombuffer(_pack_channels(*values)), armed)   # read-only: a view of bytes
    raw = np.zeros(HIL_CHANNELS)
    raw[: len(values)] = np.asarray(values, dtype=float)
    bad = ~np.isfinite(raw)
    raw[bad] = 0.0
    outside = np.abs(raw) > 1.0
    np.clip(raw, -1.0, 1.0, out=raw)
    raw.setflags(write=False)
    return ActuatorCommand(raw, armed, int(outside.sum()), int(bad.sum()))


@dataclass(frozen=True, slots=True, eq=False)
class ActuationOutput:
    """What one step of the actuators delivered: τ (n,) over the DOFs, and each thruster's force (N,),
    both the means over the step; ``armed`` is the armed state the step ran with."""

    tau: Array
    forces_N: Array
    armed: bool


class FirstOrderLag:
    """ẏ = (y_cmd − y)/T, advanced exactly for a y_cmd held over dt. T = 0: y follows y_cmd at once."""

    __slots__ = ("_decay", "_mean_weight", "value")

    def __init__(self, size: int, time_constant_s: float, dt_s: float) -> None:
        if time_constant_s > 0:
            self._decay = math.exp(-dt_s / time_constant_s)
            self._mean_weight = time_constant_s / dt_s * (1.0 - self._decay)   # (1/dt)∫ e^(-t/T) dt
        else:
            self._decay = self._mean_weight = 0.0
        self.value = np.zeros(size)

    def step(self, target: Array) -> Array:
        """Advance one step towards ``target``; returns the mean of y over the step."""
        gap = self.value - target
        mean = target + self._mean_weight * gap
        self.value = target + self._decay * gap
        return mean

    def step_list(self, target: list[float]) -> list[float]:
        """`step` on a list (the same operations per element); ``value`` stays an array."""
        decay, weight = self._decay, self._mean_weight
        gaps = [v - t for v, t in zip(self.value.tolist(), target, strict=True)]
        self.value = np.array([t + decay * g for t, g in zip(target, gaps, strict=True)])
        return [t + weight * g for t, g in zip(target, gaps, strict=True)]

    @property
    def decay_and_mean_weight(self) -> tuple[float, float]:
        """The per-step factors: the gap to the target decays by the first, its mean by the second."""
        return self._decay, self._mean_weight

    def reset(self) -> None:
        self.value = np.zeros_like(self.value)


class ThrusterBank:
    """The vehicle's thrusters with their ESC channels, truth curves, lag and failures."""

    def __init__(self, thrusters: Sequence[ThrusterParams], curves: Mapping[str, ThrustCurveTable],
                 dof_indices: Sequence[int], *, time_constant_s: float, dt_s: float,
                 failures: Sequence[ThrusterFailure] = ()) -> None:
        if not thrusters:
            raise ScenarioError("a thruster bank needs at least one thruster")
        for t in thrusters:
            if t.esc_index >= HIL_CHANNELS:
                raise ScenarioError(f"thruster {t.name} has esc_index {t.esc_index}, but "
                                    f"HIL_ACTUATOR_CONTROLS carries only {HIL_CHANNELS} channels")
        for f in failures:
            if not 0 <= f.index < len(thrusters):
                raise ScenarioError(f"thruster failure index {f.index} is out of range: the vehicle has "
                                    f"{len(thrusters)} thrusters (0..{len(thrusters) - 1})")
        self.names = tuple(t.name for t in thrusters)
        self.B = effectiveness_matrix([t.position_m for t in thrusters], [t.axis for t in thrusters],
                                      dof_indices)
        self.esc_index = np.array([t.esc_index for t in thrusters])
        self.direction = np.array([float(t.direction) for t in thrusters])
        self._channel_map = [(int(t.esc_index), float(t.direction)) for t in thrusters]
        self.curves = ThrustCurveSet([ThrustCurve.from_table(curves[t.curve].command, curves[t.curve].force_N)
                                      for t in thrusters])
        self._lag = FirstOrderLag(len(thrusters), time_constant_s, dt_s)
        self._step_code = _straight_line_step(self.curves, self._channel_map, self._lag)
        self._failures = tuple(sorted(failures, key=lambda f: f.time_s))
        self._failures_applied = 0          # failures are in time order and a thruster never recovers
        self.healthy = np.ones(len(thrusters), dtype=bool)
        self._healthy_list = [True] * len(thrusters)
        self._failed: list[int] = []
        self._values = [0.0] * len(thrusters)      # the lagged forces now, as the compiled step takes them
        self._command: ActuatorCommand | None = None
        self._controls: list[float] = []

    @property
    def n_thrusters(self) -> int:
        return len(self.names)

    @property
    def forces_N(self) -> Array:
        """The lagged forces now (end of the last step)."""
        return np.array(self._values)

    def thruster_commands(self, command: ActuatorCommand) -> Array:
        """(N,) normalised command of each thruster: its ESC channel times its direction."""
        commands: Array = command.controls[self.esc_index] * self.direction
        return commands

    def step(self, command: ActuatorCommand | None, t_s: float) -> ActuationOutput:
        """One step from sim time t_s under ``command`` (None: timed out or never received)."""
        failures = self._failures
        while self._failures_applied < len(failures) and failures[self._failures_applied].time_s <= t_s:
            index = failures[self._failures_applied].index
            self.healthy[index] = self._healthy_list[index] = False
            self._failed = [i for i, ok in enumerate(self._healthy_list) if not ok]
            self._failures_applied += 1
        if command is None or not command.armed:
            self._values = [0.0] * len(self._values)
            return ActuationOutput(np.zeros(self.B.shape[0]), np.zeros(self.n_thrusters), False)
        if command is not self._command:            # a command is frozen: its channels as a list once
            self._command, self._controls = command, command.controls.tolist()
        # compiled scalar code for one vehicle's N thrusters: the same operations as the array form
        mean_l, values = self._step_code(self._controls, self._values, self._healthy_list)
        for i in self._failed:
            mean_l[i] = values[i] = 0.0
        self._values = values
        mean = array_of(mean_l)
        return ActuationOutput(self.B @ mean, mean, True)


def _straight_line_step(curves: ThrustCurveSet, channel_map: Sequence[tuple[int, float]],
                        lag: FirstOrderLag) -> Callable[[list[float], list[float], list[bool]],
                                                        tuple[list[float], list[float]]]:
    """`ThrusterBank.step`'s arithmetic as compiled straight-line code: ``(controls, lag value, healthy)
    -> (mean force over the step, lag value after it)``, each thruster's channel times its direction
    through its truth curve (0 if failed), then `FirstOrderLag.step_list`; the same operations."""
    n = len(channel_map)
    commands, targets, values = ([f"{p}{k}" for k in range(n)] for p in ("c", "t", "v"))
    body = [unpack([f"u{i}" for i in range(HIL_CHANNELS)], "controls"), unpack(values, "value"),
            unpack([f"ok{k}" for k in range(n)], "healthy")]
    # times ±1 is exact: a sign, or nothing
    body += [f"{commands[k]} = " + (f"u{esc}" if direction == 1.0 else f"-u{esc}" if direction == -1.0
                                    else f"u{esc} * {direction!r}") for k, (esc, direction) in enumerate(channel_map)]
    body += curves.straight_line_forces(commands, targets)
    body += [f"{targets[k]} = {targets[k]} if ok{k} else 0.0" for k in range(n)]
    body += [f"g{k} = {values[k]} - {targets[k]}" for k in range(n)]
    decay, weight = lag.decay_and_mean_weight
    body.append(f"return [{', '.join(f'{t} + {weight!r} * g{k}' for k, t in enumerate(targets))}], "
                f"[{', '.join(f'{t} + {decay!r} * g{k}' for k, t in enumerate(targets))}]")
    step: Callable[[list[float], list[float], list[bool]], tuple[list[float], list[float]]] = compile_function(
        "thruster_bank_step", ["controls", "value", "healthy"], body)
    return step


class WrenchBox:
    """Actuation without thrusters: channel i commands τ_i = controls[i] · max_abs_i (same lag)."""

    names: tuple[str, ...] = ()

    def __init__(self, max_abs: Array, *, time_constant_s: float, dt_s: float) -> None:
        self.max_abs = np.asarray(max_abs, dtype=float)
        if self.max_abs.size > HIL_CHANNELS:
            raise ScenarioError(f"a wrench box of {self.max_abs.size} DOFs does not fit "
                                f"{HIL_CHANNELS} channels")
        self._lag = FirstOrderLag(self.max_abs.size, time_constant_s, dt_s)

    @property
    def n_thrusters(self) -> int:
        return 0

    def step(self, command: ActuatorCommand | None, t_s: float) -> ActuationOutput:
        if command is None or not command.armed:
            self._lag.reset()
            return ActuationOutput(np.zeros(self.max_abs.size), np.zeros(0), False)
        tau = self._lag.step(command.controls[: self.max_abs.size] * self.max_abs)
        return ActuationOutput(tau, np.zeros(0), True)


Actuation = ThrusterBank | WrenchBox


def actuation_for(params: VehicleParams, config: SimConfig) -> Actuation:
    """The vehicle's actuators (thrusters or wrench box) with the scenario's lag and failures."""
    if params.thrusters:
        return ThrusterBank(params.thrusters, params.thrust_curves, params.dof_indices,
                            time_constant_s=config.thruster_time_constant_s, dt_s=config.dt_s,
                            failures=config.failures)
    if config.failures:
        raise ScenarioError(f"{params.name} has no thrusters (a wrench box), so no thruster can fail")
    assert params.wrench_box_max_abs is not None
    return WrenchBox(params.wrench_box_max_abs, time_constant_s=config.thruster_time_constant_s,
                     dt_s=config.dt_s)
