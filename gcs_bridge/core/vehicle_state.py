"""The vehicle's state, as one literal transition table (pure).

The state has four independent parts, each an enum: whether the thrusters may be driven (`Arming`),
the flight mode the GCS chose (`Mode`), the vehicle link (`TelemetryLink`) and the setpoint stream
(`SetpointStream`). A `Trigger` is something that happened — a command, a sample, a timeout — and
`TRANSITIONS` says, row by row, what it does to each part. A row may carry a `Guard` on another part
(arming needs live telemetry) and may be a *refusal*: the trigger is answered but nothing changes.
A trigger that no row names for a part leaves that part as it is.

`apply(state, trigger)` returns the new state and the names of the rows that fired; the bridge reacts
to those names (reset the integrator, zero the thrusters, tell the GCS) and to nothing else.
`markdown_table()` draws the table for docs/vehicle-state.md; a test keeps the two equal.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from enum import StrEnum


class Arming(StrEnum):
    DISARMED = "disarmed"    # zero thrust; the state after start and after any failsafe that disarms
    ARMED = "armed"          # the controller drives the thrusters


class Mode(StrEnum):
    """PX4 main modes a GCS may select, and what they mean here: OFFBOARD follows the setpoint stream
    (SET_POSITION_TARGET_LOCAL_NED, SET_ATTITUDE_TARGET, zenoh); MANUAL and POSITION follow the pilot's
    MANUAL_CONTROL (as velocity commands); HOLD — PX4's AUTO.LOITER — holds zero twist."""

    MANUAL = "manual"
    POSITION = "position"
    OFFBOARD = "offboard"
    HOLD = "hold"


class TelemetryLink(StrEnum):
    WAITING = "waiting"      # no telemetry since start
    LIVE = "live"
    LOST = "lost"            # silent for longer than TLM_TIMEOUT


class SetpointStream(StrEnum):
    NONE = "none"            # no setpoint since start: ν_d = 0
    LIVE = "live"            # ν_d = the latest setpoint, held between arrivals
    RAMPING = "ramping"      # silent for longer than SP_TIMEOUT: ν_d ramps to zero over SP_RAMP
    STOPPED = "stopped"      # the ramp has ended: ν_d = 0 until a new stream starts


class Trigger(StrEnum):
    ARM = "arm"
    DISARM = "disarm"
    MODE_MANUAL = "mode_manual"
    MODE_POSITION = "mode_position"
    MODE_OFFBOARD = "mode_offboard"
    MODE_HOLD = "mode_hold"
    TELEMETRY = "telemetry"                    # a valid telemetry sample arrived
    TELEMETRY_TIMEOUT = "telemetry_timeout"
    MODE_OFFBOARD_NO_STREAM = "mode_offboard_no_stream"   # OFFBOARD asked for without a live setpoint stream
    SETPOINT = "setpoint"                      # a valid setpoint arrived (offboard: MAVLink or zenoh)
    MANUAL_INPUT = "manual_input"              # a valid MANUAL_CONTROL arrived
    SETPOINT_TIMEOUT = "setpoint_timeout"
    RAMP_END = "ramp_end"                      # the setpoint-loss ramp reached zero (loss action: hold)
    RAMP_END_DISARM = "ramp_end_disarm"        # the same with the loss action "disarm" (SP_LOSS_ACT 1)
    RAMP_END_STOP = "ramp_end_stop"            # the same with the loss action "stop" (SP_LOSS_ACT 2, ArduSub's
                                               # GUIDED: zero twist, the mode stays)
    SHUTDOWN = "shutdown"                      # the bridge is stopping


class Part(StrEnum):
    ARMING = "arming"
    MODE = "mode"
    TELEMETRY = "telemetry"
    SETPOINT = "setpoint"


class Guard(StrEnum):
    """Conditions on another part of the state."""

    TELEMETRY_LIVE = "telemetry live"
    TELEMETRY_NOT_LIVE = "telemetry not live"
    OFFBOARD = "mode is offboard"
    NOT_OFFBOARD = "mode is not offboard"
    PILOTED = "mode is manual or position"
    NOT_PILOTED = "mode is neither manual nor position"
    RAMPING = "setpoint stream ramping"


State = Arming | Mode | TelemetryLink | SetpointStream


@dataclass(frozen=True, slots=True)
class VehicleState:
    arming: Arming = Arming.DISARMED
    mode: Mode = Mode.POSITION
    telemetry: TelemetryLink = TelemetryLink.WAITING
    setpoint: SetpointStream = SetpointStream.NONE

    @property
    def armed(self) -> bool:
        return self.arming is Arming.ARMED

    @property
    def telemetry_live(self) -> bool:
        return self.telemetry is TelemetryLink.LIVE

    @property
    def setpoint_lost(self) -> bool:
        return self.setpoint in (SetpointStream.RAMPING, SetpointStream.STOPPED)

    def part(self, part: Part) -> State:
        value: State = getattr(self, part.value)
        return value


@dataclass(frozen=True, slots=True)
class Transition:
    """One row: on ``trigger``, the ``part`` in one of ``sources`` becomes ``target`` if ``guard`` holds.
    A ``refused`` row answers the trigger without changing anything (the bridge tells the GCS why)."""

    name: str
    trigger: Trigger
    part: Part
    sources: tuple[State, ...]
    target: State
    guard: Guard | None = None
    refused: bool = False


_ALL_MODES = tuple(Mode)
_NOT_OFFBOARD_MODES = (Mode.MANUAL, Mode.POSITION, Mode.HOLD)
_LOST = (SetpointStream.RAMPING, SetpointStream.STOPPED)

TRANSITIONS: tuple[Transition, ...] = (
    # arming
    Transition("armed", Trigger.ARM, Part.ARMING, (Arming.DISARMED,), Arming.ARMED, Guard.TELEMETRY_LIVE),
    Transition("arm_refused_no_telemetry", Trigger.ARM, Part.ARMING, (Arming.DISARMED,), Arming.DISARMED,
               Guard.TELEMETRY_NOT_LIVE, refused=True),
    Transition("disarmed", Trigger.DISARM, Part.ARMING, (Arming.ARMED,), Arming.DISARMED),
    Transition("disarmed_telemetry_lost", Trigger.TELEMETRY_TIMEOUT, Part.ARMING, (Arming.ARMED,),
               Arming.DISARMED),
    Transition("disarmed_shutdown", Trigger.SHUTDOWN, Part.ARMING, (Arming.ARMED,), Arming.DISARMED),
    Transition("disarmed_offboard_lost", Trigger.RAMP_END_DISARM, Part.ARMING, (Arming.ARMED,), Arming.DISARMED,
               Guard.RAMPING),
    # modes: any may be entered from any other; OFFBOARD only with a live setpoint stream (PX4: > 2 Hz
    # before the switch); a lost offboard stream ends, after its ramp, in HOLD (or disarmed, or stopped in
    # OFFBOARD)
    Transition("mode_manual", Trigger.MODE_MANUAL, Part.MODE, _ALL_MODES, Mode.MANUAL),
    Transition("mode_position", Trigger.MODE_POSITION, Part.MODE, _ALL_MODES, Mode.POSITION),
    Transition("mode_offboard", Trigger.MODE_OFFBOARD, Part.MODE, _ALL_MODES, Mode.OFFBOARD),
    Transition("offboard_refused_no_stream", Trigger.MODE_OFFBOARD_NO_STREAM, Part.MODE, _NOT_OFFBOARD_MODES,
               Mode.OFFBOARD, refused=True),
    Transition("mode_hold", Trigger.MODE_HOLD, Part.MODE, _ALL_MODES, Mode.HOLD),
    Transition("offboard_lost_hold", Trigger.RAMP_END, Part.MODE, (Mode.OFFBOARD,), Mode.HOLD, Guard.RAMPING),
    # the vehicle link
    Transition("telemetry_first", Trigger.TELEMETRY, Part.TELEMETRY, (TelemetryLink.WAITING,), TelemetryLink.LIVE),
    Transition("telemetry_lost", Trigger.TELEMETRY_TIMEOUT, Part.TELEMETRY, (TelemetryLink.LIVE,),
               TelemetryLink.LOST),
    Transition("telemetry_back", Trigger.TELEMETRY, Part.TELEMETRY, (TelemetryLink.LOST,), TelemetryLink.LIVE),
    # the setpoint stream: offboard setpoints act only in OFFBOARD, the pilot's input only in MANUAL and
    # POSITION; anything else is refused (counted, told once). A mode change to another kind of input starts
    # from zero, never from the other kind's last value.
    Transition("setpoint_first", Trigger.SETPOINT, Part.SETPOINT, (SetpointStream.NONE,), SetpointStream.LIVE,
               Guard.OFFBOARD),
    Transition("setpoint_back", Trigger.SETPOINT, Part.SETPOINT, _LOST, SetpointStream.LIVE, Guard.OFFBOARD),
    Transition("setpoint_refused_outside_offboard", Trigger.SETPOINT, Part.SETPOINT, tuple(SetpointStream),
               SetpointStream.NONE, Guard.NOT_OFFBOARD, refused=True),
    Transition("manual_first", Trigger.MANUAL_INPUT, Part.SETPOINT, (SetpointStream.NONE,), SetpointStream.LIVE,
               Guard.PILOTED),
    Transition("manual_back", Trigger.MANUAL_INPUT, Part.SETPOINT, _LOST, SetpointStream.LIVE, Guard.PILOTED),
    Transition("manual_refused_outside_piloted_modes", Trigger.MANUAL_INPUT, Part.SETPOINT, tuple(SetpointStream),
               SetpointStream.NONE, Guard.NOT_PILOTED, refused=True),
    Transition("setpoint_lost", Trigger.SETPOINT_TIMEOUT, Part.SETPOINT, (SetpointStream.LIVE,),
               SetpointStream.RAMPING),
    Transition("ramp_ended", Trigger.RAMP_END, Part.SETPOINT, (SetpointStream.RAMPING,), SetpointStream.STOPPED),
    Transition("ramp_ended_disarming", Trigger.RAMP_END_DISARM, Part.SETPOINT, (SetpointStream.RAMPING,),
               SetpointStream.STOPPED),
    Transition("ramp_ended_stopped", Trigger.RAMP_END_STOP, Part.SETPOINT, (SetpointStream.RAMPING,),
               SetpointStream.STOPPED),
    Transition("setpoint_cleared_for_hold", Trigger.MODE_HOLD, Part.SETPOINT, tuple(SetpointStream),
               SetpointStream.NONE),
    Transition("setpoint_cleared_for_offboard", Trigger.MODE_OFFBOARD, Part.SETPOINT, tuple(SetpointStream),
               SetpointStream.NONE, Guard.NOT_OFFBOARD),
    Transition("setpoint_cleared_for_manual", Trigger.MODE_MANUAL, Part.SETPOINT, tuple(SetpointStream),
               SetpointStream.NONE, Guard.OFFBOARD),
    Transition("setpoint_cleared_for_position", Trigger.MODE_POSITION, Part.SETPOINT, tuple(SetpointStream),
               SetpointStream.NONE, Guard.OFFBOARD),
)


def _holds(guard: Guard | None, state: VehicleState) -> bool:
    if guard is None:
        return True
    if guard is Guard.TELEMETRY_LIVE:
        return state.telemetry_live
    if guard is Guard.TELEMETRY_NOT_LIVE:
        return not state.telemetry_live
    if guard is Guard.OFFBOARD:
        return state.mode is Mode.OFFBOARD
    if guard is Guard.NOT_OFFBOARD:
        return state.mode is not Mode.OFFBOARD
    if guard is Guard.RAMPING:
        return state.setpoint is SetpointStream.RAMPING
    piloted = state.mode in (Mode.MANUAL, Mode.POSITION)
    return piloted if guard is Guard.PILOTED else not piloted


_BY_TRIGGER: dict[Trigger, tuple[Transition, ...]] = {
    trigger: tuple(row for row in TRANSITIONS if row.trigger is trigger) for trigger in Trigger
}


@dataclass(frozen=True, slots=True)
class Step:
    """The result of one trigger: the new state, the rows that fired, and the refusal if one fired."""

    state: VehicleState
    fired: tuple[str, ...]
    refused: str | None = None

    def __contains__(self, name: object) -> bool:
        return name in self.fired


@functools.cache   # pure and over a finite domain (96 states x 16 triggers); every telemetry sample fires one
def apply(state: VehicleState, trigger: Trigger) -> Step:
    """Fire ``trigger``: at most one row per part (guards are judged on the state *before* the trigger)."""
    arming, mode, telemetry, setpoint = state.arming, state.mode, state.telemetry, state.setpoint
    done: set[Part] = set()
    fired: list[str] = []
    refused: str | None = None
    for row in _BY_TRIGGER[trigger]:
        if row.part in done or state.part(row.part) not in row.sources or not _holds(row.guard, state):
            continue
        done.add(row.part)
        fired.append(row.name)
        if row.refused:
            refused = row.name
            continue
        target = row.target
        if isinstance(target, Arming):
            arming = target
        elif isinstance(target, Mode):
            mode = target
        elif isinstance(target, TelemetryLink):
            telemetry = target
        else:
            setpoint = target
    if not fired:
        return Step(state, ())
    return Step(VehicleState(arming, mode, telemetry, setpoint), tuple(fired), refused)


def markdown_table() -> str:
    """The table as Markdown, one row per transition (docs/vehicle-state.md)."""
    lines = ["| transition | trigger | part | from | to | guard |", "|---|---|---|---|---|---|"]
    for row in TRANSITIONS:
        sources = ", ".join(s.value for s in row.sources)
        target = "(refused, unchanged)" if row.refused else row.target.value
        lines.append(f"| `{row.name}` | {row.trigger.value} | {row.part.value} | {sources} | {target} | "
                     f"{row.guard.value if row.guard else ''} |")
    return "\n".join(lines) + "\n"


__all__ = ["TRANSITIONS", "Arming", "Guard", "Mode", "Part", "SetpointStream", "Step", "TelemetryLink",
           "Transition", "Trigger", "VehicleState", "apply", "markdown_table"]
