"""The bridge's brain, without I/O: MAVLink events in, MAVLink events and actuator commands out, time
passed in.

`BridgeCore.on_gcs(event, now)` and `on_vehicle(event, now)` take decoded events from the two links and
`tick(now)` runs the timers; each returns an `Outputs`. This module is the façade: addressing and the
GCS allow-list, dispatch by event type, timers. The vehicle's state is `vehicle_state`'s table; the
setpoint stream is `setpoints`', telemetry `telemetry`'s, parameters `parameters`', commands
`commands`', and controller → allocator → channels `actuation`'s. Observers read `view()`.

Conventions: ``now`` is a monotonic time in seconds from the shell's clock. The vehicle's telemetry
timestamp (ODOMETRY.time_usec) is the control clock: the controller's dt is the difference of
successive telemetry timestamps, so a lockstep simulator and a replay see the same control.
"""

from __future__ import annotations

import copy
import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.allocation.allocator import AllocationResult
from gcs_bridge.core import commands as cmd
from gcs_bridge.core import missions
from gcs_bridge.core import vehicle_state as vs
from gcs_bridge.core.actuation import ZERO_CHANNELS, ActuationChain, ActuatorCommand, channels_used, encoder_for
from gcs_bridge.core.assembly import build_vehicle
from gcs_bridge.core.operator import GCS_LOSS_TIMEOUT_S, OperatorControl
from gcs_bridge.core.parameters import PILOT_LOSS_DISARM, PILOT_LOSS_WARN, ParameterService, Settings
from gcs_bridge.core.personality import LOSS_ACTION_DISARM, LOSS_ACTION_STOP, Personality, personality_for
from gcs_bridge.core.reporting import (
    CLOCK_EPS_S,
    StatusTexts,
    autopilot_version,
    elapsed,
    extended_sys_state,
    global_position,
    heartbeat,
    home_position,
    protocol_version,
    sys_status,
)
from gcs_bridge.core.setpoints import SetpointStreamData, unflyable
from gcs_bridge.core.streams import MessageStreams, StreamDefaults
from gcs_bridge.core.telemetry import Rejected, TelemetryReader, TelemetrySample
from gcs_bridge.core.view import BridgeView, Counters
from gcs_bridge.model import VehicleParams
from gcs_bridge.model.geodesy import PX4_SITL_ORIGIN, GeodeticOrigin
from protocols.mavlink import events as ev
from protocols.mavlink.codec import addressed_to_us
from protocols.mavlink.enums import HIL_CHANNELS, MavResult, MavSeverity, MessageId
from protocols.mavlink.ftp import ftp_is_request, ftp_nak
from protocols.mavlink.setpoints import (
    ManualTwist,
    RatesCommand,
    SetpointRejected,
    TwistCommand,
    body_rates_from_attitude_target,
    body_twist_from_position_target,
    twist_from_manual_control,
)

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# messages that steer or configure the vehicle: only from allowed GCS systems
#: PX4 enters OFFBOARD only with a setpoint stream of more than 2 Hz: the last setpoint at most this old
OFFBOARD_PROOF_OF_LIFE_S = 0.5

_CONTROLLING = (ev.SetPositionTargetLocalNed, ev.SetAttitudeTarget, ev.ManualControl, ev.CommandLong,
                ev.CommandInt, ev.ParamSet, ev.SetMode, ev.RequestDataStream)
_TELEMETRY = (ev.Odometry, ev.Attitude, ev.AttitudeQuaternion, ev.LocalPositionNed)
#: SET_MODE is a message, not a command; ArduPilot acknowledges it all the same, with a COMMAND_ACK whose
#: command is the message id (11)
SET_MODE_ACK_COMMAND = 11
_FORWARDED_AS: dict[type[ev.MavlinkEvent], MessageId] = {
    ev.Odometry: MessageId.ODOMETRY, ev.Attitude: MessageId.ATTITUDE,
    ev.AttitudeQuaternion: MessageId.ATTITUDE_QUATERNION, ev.LocalPositionNed: MessageId.LOCAL_POSITION_NED}


@functools.lru_cache(maxsize=64)   # most deadlines (heartbeat, the owner's) repeat from call to call
def _first_reading(since: float, span_s: float, strict: bool) -> float:
    """The first clock reading ``now`` at which ``now - since > span_s`` (``strict``) or ``>= span_s``
    holds, as the float arithmetic of the checks computes it."""
    now = since + span_s
    while now - since < span_s or (strict and now - since == span_s):
        now = math.nextafter(now, math.inf)
    return now


@dataclass(slots=True)
class Outputs:
    """What one call produced: events for the GCS and the vehicle links, the actuator commands decided
    (also when the output back-end is not MAVLink), and whether a setpoint was accepted."""

    to_gcs: list[ev.MavlinkEvent] = field(default_factory=list)
    to_vehicle: list[ev.MavlinkEvent] = field(default_factory=list)
    actuator_commands: list[ActuatorCommand] = field(default_factory=list)
    setpoint_accepted: bool = False

    def extend(self, other: Outputs) -> None:
        self.to_gcs.extend(other.to_gcs)
        self.to_vehicle.extend(other.to_vehicle)
        self.actuator_commands.extend(other.actuator_commands)
        self.setpoint_accepted = self.setpoint_accepted or other.setpoint_accepted


@dataclass(frozen=True)
class BridgeConfig:
    system_id: int = 1
    component_id: int = 1
    output: str = "hil"                   # "hil" | "do_set_actuator" (PX4 >= 1.14) | "dronecan" (the CAN link)
    floor_rate_hz: float = 50.0           # re-send commands at least this often
    heartbeat_period_s: float = 1.0
    forward_period_s: float = 0.02        # telemetry forwarded to the GCS at <= 50 Hz per message
    actuator_status_period_s: float = 0.1
    statustext_min_interval_s: float = 1.0
    max_control_dt_s: float = 0.1         # longer gaps (a paused sender) integrate as this much
    setpoint_timeout_s: float | None = None   # None: the personality's (PX4 COM_OF_LOSS_T 1 s, ArduSub GUIDED 3 s)
    telemetry_timeout_s: float | None = None  # None: 0.3 s
    gcs_allowed_systems: frozenset[int] | None = None   # None: any GCS; else setpoints/commands/params only from these
    origin: GeodeticOrigin = field(default_factory=lambda: GeodeticOrigin(*PX4_SITL_ORIGIN))   # of the local frame
    gcs_loss_timeout_s: float = GCS_LOSS_TIMEOUT_S   # the owner's HEARTBEAT silent this long: hold
    gcs_loss_disarm_s: float = 10.0                  # ... and disarm this long after (PX4's COM_DL_LOSS_T is 10 s)
    personality: str = "px4"                         # "px4" | "ardusub" (`personality`)


@dataclass(frozen=True, slots=True, eq=False)
class _LastControl:
    tau_cmd: Array
    allocation: AllocationResult


class BridgeCore:
    """One bridge (one vehicle); pure. See the module docstring."""

    def __init__(self, params: VehicleParams, config: BridgeConfig | None = None) -> None:
        self.params = params
        self.config = config or BridgeConfig()
        setup = build_vehicle(params)      # validates the whole file; the core keeps only what it runs
        model = setup.model
        self.n_dof = model.n_dof
        self.dofs = params.dofs
        self.counters = Counters()
        self.personality: Personality = personality_for(self.config.personality, params.kind)
        self.state = vs.VehicleState(mode=self.personality.initial_mode)   # a restarted bridge comes up disarmed
        self.parameters = ParameterService(
            params, model, self.personality, setpoint_timeout_s=self.config.setpoint_timeout_s,
            telemetry_timeout_s=self.config.telemetry_timeout_s or 0.3,
            n_thrusters=setup.actuation.n_thrusters)
        self.actuation = ActuationChain(params, setup.actuation, self.parameters.controller)
        self._encoder = encoder_for(self.config.output, channels_used(params, self.n_dof))
        self._setpoints = SetpointStreamData(model.reduce, params.derivative_cutoff_hz)
        self._telemetry_reader = TelemetryReader(model.reduce, all_dofs=tuple(model.dof_indices) == tuple(range(6)))
        self._statustexts = StatusTexts(self.config.statustext_min_interval_s)
        self._streams = MessageStreams(StreamDefaults(
            telemetry_period_s=self.config.forward_period_s, sys_status_period_s=self.config.heartbeat_period_s,
            actuator_status_period_s=self.config.actuator_status_period_s))
        self._telemetry: TelemetrySample | None = None
        self._telemetry_interval_s: float | None = None   # between the latest two samples, vehicle clock
        self._nu_d: Array = np.zeros(self.n_dof)
        self._last_control: _LastControl | None = None
        self._last_command: ActuatorCommand | None = None    # what was last sent, and when
        self._last_command_s: float | None = None
        self._last_heartbeat_s: float | None = None
        self._floor_span_s = 1.0 / self.config.floor_rate_hz - CLOCK_EPS_S   # the command floor's re-send period
        self._max_twist_full = self._full_limits()
        self.operator = OperatorControl(self.config.system_id, self.config.gcs_loss_timeout_s)
        self._gcs_lost_s: float | None = None       # when the owner's link was lost (GCS-loss failsafe running)
        self._offboard_setpoint_s: float | None = None   # the last valid offboard setpoint, acted on or not

    # ---------------------------------------------------------------- observers
    @property
    def settings(self) -> Settings:
        return self.parameters.settings

    @property
    def armed(self) -> bool:
        return self.state.armed

    def view(self) -> BridgeView:
        last = self._last_control
        command = self._last_command
        return BridgeView(
            state=self.state, settings=self.settings, counters=copy.copy(self.counters), telemetry=self._telemetry,
            nu_d=self._nu_d, tau_cmd=last.tau_cmd if last else None,
            tau_achieved=last.allocation.wrench_achieved if last else None,
            allocation=last.allocation if last else None,
            channels=command.channels if command is not None else ZERO_CHANNELS,
            setpoint_received_s=self._setpoints.received_s,
            twist_setpoint_B=self._setpoints.twist, healthy=self.actuation.healthy,
            unreachable_dofs=self.actuation.unreachable_dofs, integral_z=self.actuation.controller_state.z,
            operator_system_id=self.operator.owner.system_id if self.operator.owner else 0)

    def heartbeat(self) -> ev.Heartbeat:
        return heartbeat(self.state, self.personality)

    # ---------------------------------------------------------------- state changes
    def _fire(self, trigger: vs.Trigger, now: float, out: Outputs) -> vs.Step:
        """Apply one trigger to the state table and carry out what its transitions mean."""
        step = vs.apply(self.state, trigger)
        self.state = step.state
        for name in step.fired:
            self._on_transition(name, step, now, out)
        return step

    def _on_transition(self, name: str, step: vs.Step, now: float, out: Outputs) -> None:
        reaction = self.REACTIONS.get(name)
        if reaction is not None:
            reaction(self, step, now, out)

    def _armed(self, step: vs.Step, now: float, out: Outputs) -> None:
        self.actuation.reset(self.parameters.controller)
        out.to_gcs.extend(self._statustexts.text(now, "arm", MavSeverity.INFO, "armed", force=True))

    def _arm_refused(self, step: vs.Step, now: float, out: Outputs) -> None:
        out.to_gcs.extend(self._statustexts.text(now, "arm", MavSeverity.WARNING,
                                                 "arming refused: no vehicle telemetry", force=True))

    def _disarmed(self, step: vs.Step, now: float, out: Outputs) -> None:
        self.actuation.reset(self.parameters.controller)
        self._release_control(out)
        self._send_zero(now, out)
        if "disarmed" in step:
            out.to_gcs.extend(self._statustexts.text(now, "arm", MavSeverity.INFO, "disarmed", force=True))

    def _disarmed_telemetry_lost(self, step: vs.Step, now: float, out: Outputs) -> None:
        self.actuation.reset(self.parameters.controller)    # the zero goes out with "telemetry_lost"
        self._release_control(out)

    def _release_control(self, out: Outputs) -> None:
        """Control ends with the vehicle disarmed; so does a GCS-loss failsafe."""
        self._gcs_lost_s = None
        if self.operator.release():
            out.to_gcs.append(self.operator.status())

    def _telemetry_lost(self, step: vs.Step, now: float, out: Outputs) -> None:
        # zero at once; the arming row disarms too: a vehicle that comes back (a rebooted autopilot, a
        # restarted simulator) gets thrust again only after the operator arms it again
        self.counters.telemetry_timeouts += 1
        self._send_zero(now, out)
        text = "vehicle telemetry lost: thrusters zeroed"
        if "disarmed_telemetry_lost" in step:
            text += ", disarmed"
        out.to_gcs.extend(self._statustexts.text(now, "telemetry", MavSeverity.CRITICAL, text, force=True))

    def _telemetry_back(self, step: vs.Step, now: float, out: Outputs) -> None:
        self.actuation.reset(self.parameters.controller)    # resume without a wound-up z
        out.to_gcs.extend(self._statustexts.text(now, "telemetry", MavSeverity.INFO, "vehicle telemetry back",
                                                 force=True))

    def _setpoint_lost(self, step: vs.Step, now: float, out: Outputs) -> None:
        self.counters.setpoint_timeouts += 1
        self._setpoints.lose(self._stream_timeout_s())
        s = self.settings
        if self._piloted and s.pilot_loss_action is not None and s.pilot_loss_action < PILOT_LOSS_WARN:
            return                                  # FS_PILOT_INPUT 0: no warning
        what = "pilot input" if self._piloted else "setpoint stream"
        out.to_gcs.extend(self._statustexts.text(now, "setpoint_lost", MavSeverity.WARNING,
                                                 f"{what} lost: ramping to zero twist", force=True))

    def _setpoint_back(self, step: vs.Step, now: float, out: Outputs) -> None:
        out.to_gcs.extend(self._statustexts.text(now, "setpoint_back", MavSeverity.INFO, "setpoint stream back",
                                                 force=True))

    def _setpoint_cleared(self, step: vs.Step, now: float, out: Outputs) -> None:
        self._setpoints.clear()

    def _offboard_refused(self, step: vs.Step, now: float, out: Outputs) -> None:
        out.to_gcs.extend(self._statustexts.text(now, "offboard", MavSeverity.WARNING,
                                                 "offboard refused: stream setpoints (> 2 Hz) first", force=True))

    def _offboard_lost_hold(self, step: vs.Step, now: float, out: Outputs) -> None:
        out.to_gcs.extend(self._statustexts.text(now, "setpoint_lost", MavSeverity.WARNING,
                                                 f"setpoint stream lost: holding (mode "
                                                 f"{self.personality.mode_name(vs.Mode.HOLD)})", force=True))

    def _disarmed_offboard_lost(self, step: vs.Step, now: float, out: Outputs) -> None:
        self._disarmed(step, now, out)
        why = "pilot input lost: disarmed (FS_PILOT_INPUT 2)" if self._piloted and \
            self.settings.pilot_loss_action is not None else "setpoint stream lost: disarmed (SP_LOSS_ACT 1)"
        out.to_gcs.extend(self._statustexts.text(now, "setpoint_lost", MavSeverity.WARNING, why, force=True))

    def _stopped_in_mode(self, step: vs.Step, now: float, out: Outputs) -> None:
        if self._piloted:            # the pilot's stream: told when it was lost (FS_PILOT_INPUT)
            return
        out.to_gcs.extend(self._statustexts.text(
            now, "setpoint_lost", MavSeverity.WARNING,
            f"stream lost: stopped, staying in {self.personality.mode_name(self.state.mode)}", force=True))

    #: what each transition of the state table means for the bridge (rows not named here change only the
    #: state: the modes, the first telemetry and setpoint, the end of the ramp; a refused setpoint is
    #: answered where it is offered)
    REACTIONS: ClassVar[dict[str, Callable[[BridgeCore, vs.Step, float, Outputs], None]]] = {
        "armed": _armed,
        "arm_refused_no_telemetry": _arm_refused,
        "disarmed": _disarmed,
        "disarmed_shutdown": _disarmed,
        "disarmed_telemetry_lost": _disarmed_telemetry_lost,
        "telemetry_lost": _telemetry_lost,
        "telemetry_back": _telemetry_back,
        "setpoint_lost": _setpoint_lost,
        "setpoint_back": _setpoint_back,
        "setpoint_cleared_for_hold": _setpoint_cleared,
        "setpoint_cleared_for_offboard": _setpoint_cleared,
        "setpoint_cleared_for_manual": _setpoint_cleared,
        "setpoint_cleared_for_position": _setpoint_cleared,
        "offboard_refused_no_stream": _offboard_refused,
        "offboard_lost_hold": _offboard_lost_hold,
        "disarmed_offboard_lost": _disarmed_offboard_lost,
        "ramp_ended_stopped": _stopped_in_mode,
    }

    def _send_zero(self, now: float, out: Outputs) -> None:
        tel = self._telemetry
        self._emit(ActuatorCommand.zero(tel.time_usec if tel else 0), now, out)

    def _emit(self, command: ActuatorCommand, now: float, out: Outputs) -> None:
        out.actuator_commands.append(command)
        out.to_vehicle.extend(self._encoder.encode(command))
        self._last_command = command
        self._last_command_s = now

    # ---------------------------------------------------------------- GCS side
    def on_gcs(self, event: ev.MavlinkEvent, now: float) -> Outputs:
        out = Outputs()
        if not addressed_to_us(event, self.config.system_id, self.config.component_id):
            self.counters.foreign_target += 1
            return out
        allowed = self.config.gcs_allowed_systems
        if allowed is not None and event.source_system not in allowed and isinstance(event, _CONTROLLING):
            self.counters.foreign_source += 1
            return out
        if isinstance(event, ev.Heartbeat):
            self.operator.heard(event.source_system, now)
            return out
        if not self.operator.allows(event.source_system) and self._changes_state(event):
            self._refuse_not_in_control(event, now, out)
            return out
        if isinstance(event, ev.SetPositionTargetLocalNed):
            R = self._telemetry.R_NB if self._telemetry else np.eye(3)
            self._offer_setpoint(body_twist_from_position_target(event, R), now, out)
        elif isinstance(event, ev.SetAttitudeTarget):
            self._offer_setpoint(body_rates_from_attitude_target(event), now, out)
        elif isinstance(event, ev.ManualControl):
            twist = twist_from_manual_control(event, tuple(self._max_twist_full.tolist()),
                                              z_centered_at_500=self.personality.throttle_centred_at_500)
            self._offer_setpoint(twist, now, out, manual=True)
        elif isinstance(event, ev.CommandLong):
            self._command(event.command, event.params, (event.source_system, event.source_component), now, out)
        elif isinstance(event, ev.CommandInt):
            self._command(event.command, (*event.params, float(event.x), float(event.y), event.z),
                          (event.source_system, event.source_component), now, out)
        elif isinstance(event, ev.SetMode):
            self._set_mode_message(event, now, out)
        elif isinstance(event, ev.RequestDataStream):
            if self.personality.ardupilot:       # PX4 does not implement it
                self._streams.request_data_stream(event.req_stream_id, event.req_message_rate,
                                                  bool(event.start_stop))
        elif isinstance(event, ev.ParamRequestList):
            out.to_gcs.extend(self.parameters.request_list())
        elif isinstance(event, ev.ParamRequestRead):
            out.to_gcs.extend(self.parameters.request_read(event))
        elif isinstance(event, ev.ParamSet):
            self._param_set(event, now, out)
        elif isinstance(event, ev.MissionRequestList | ev.MissionCount | ev.MissionClearAll):
            out.to_gcs.append(missions.answer(event))
        elif isinstance(event, ev.Timesync) and event.tc1_ns == 0:   # a request: answer with our clock
            out.to_gcs.append(ev.Timesync(tc1_ns=round(now * 1e9), ts1_ns=event.ts1_ns))
        elif isinstance(event, ev.FileTransferProtocol) and ftp_is_request(event):
            out.to_gcs.append(ftp_nak(event))     # no MAVLink-FTP here; a stray ACK/NAK is not answered
        return out

    def _offboard_stream_alive(self, now: float) -> bool:
        """PX4 enters OFFBOARD only while setpoints stream (> 2 Hz): the last one at most 0.5 s old."""
        last = self._offboard_setpoint_s
        return last is not None and now - last <= OFFBOARD_PROOF_OF_LIFE_S

    def _changes_state(self, event: ev.MavlinkEvent) -> bool:
        """Whether only the GCS in control may send ``event`` (telemetry requests are open to all)."""
        if isinstance(event, ev.CommandLong | ev.CommandInt):
            request = cmd.interpret(event.command, (*event.params, 0.0, 0.0, 0.0)[:7], self.personality)
            return isinstance(request, cmd.STATE_CHANGING)
        return isinstance(event, ev.SetPositionTargetLocalNed | ev.SetAttitudeTarget | ev.ManualControl | ev.ParamSet
                          | ev.SetMode)

    def _refuse_not_in_control(self, event: ev.MavlinkEvent, now: float, out: Outputs) -> None:
        self.counters.not_in_control += 1
        owner = self.operator.owner.system_id if self.operator.owner else 0
        if isinstance(event, ev.CommandLong | ev.CommandInt):
            out.to_gcs.append(ev.CommandAck(command=event.command, result=MavResult.NOT_IN_CONTROL,
                                            target_system=event.source_system,
                                            target_component=event.source_component))
        elif isinstance(event, ev.SetMode) and self.personality.ardupilot:
            out.to_gcs.append(ev.CommandAck(command=SET_MODE_ACK_COMMAND, result=MavResult.NOT_IN_CONTROL,
                                            target_system=event.source_system,
                                            target_component=event.source_component))
        elif isinstance(event, ev.ParamSet):            # the echo tells a parameter editor the value in force
            out.to_gcs.extend(self.parameters.request_read(ev.ParamRequestRead(param_id=event.param_id,
                                                                                param_index=-1)))
        out.to_gcs.extend(self._statustexts.text(now, f"not_in_control_{event.source_system}", MavSeverity.WARNING,
                                                 f"GCS {event.source_system} ignored: GCS {owner} is in control"))

    def accept_twist(self, twist: tuple[float | None, ...], now: float) -> Outputs:
        """A body-twist setpoint from another source (u, v, w, p, q, r; None = not set), with the same
        validation, clamping, timeout and ramp as a MAVLink setpoint."""
        out = Outputs()
        if len(twist) != 6 or any(v is not None and not math.isfinite(v) for v in twist):
            self._offer_setpoint(SetpointRejected(reason="non-finite or malformed twist"), now, out)
        else:
            self._offer_setpoint(ManualTwist(nu_B=twist, buttons=0), now, out)
        return out

    def _full_limits(self) -> Array:
        full = np.zeros(6)
        full[list(self.params.dof_indices)] = self.settings.max_twist
        return full

    def _offer_setpoint(self, setpoint: TwistCommand | RatesCommand | ManualTwist | SetpointRejected, now: float,
                        out: Outputs, *, manual: bool = False) -> None:
        """One setpoint: an offboard one (MAVLink velocity or rates, zenoh) or the pilot's (``manual``)."""
        say = self._statustexts.text
        reason = unflyable(setpoint) if not isinstance(setpoint, SetpointRejected) else None
        if reason is not None:
            setpoint = SetpointRejected(reason=reason)
        if isinstance(setpoint, SetpointRejected):
            self.counters.setpoints_rejected += 1
            out.to_gcs.extend(say(now, "setpoint_rejected", MavSeverity.WARNING,
                                  f"setpoint rejected: {setpoint.reason}"))
            return
        if not manual:
            self._offboard_setpoint_s = now            # proof of life for a switch to OFFBOARD
        stream_before = self.state.setpoint
        step = self._fire(vs.Trigger.MANUAL_INPUT if manual else vs.Trigger.SETPOINT, now, out)
        if step.refused:
            self.counters.setpoints_ignored_in_mode += 1
            name = self.personality.mode_name
            text = (f"manual control ignored in {name(self.state.mode)}: {name(vs.Mode.MANUAL)} or "
                    f"{name(vs.Mode.POSITION)} follow it" if manual
                    else f"setpoint ignored in {name(self.state.mode)}: only {self._offboard_name} follows setpoints")
            out.to_gcs.extend(say(now, f"ignored_{manual}", MavSeverity.NOTICE, text))
            return
        intake = self._setpoints.accept(setpoint, self._max_twist_full, stream_before, now, self._vehicle_clock_s(now))
        if intake.clamped:
            self.counters.setpoints_clamped += 1
            out.to_gcs.extend(say(now, "setpoint_clamped", MavSeverity.NOTICE, "setpoint clamped to MAX_* limits"))
        self.counters.setpoints_accepted += 1
        out.setpoint_accepted = True

    def _command(self, command: int, params: tuple[float, ...], sender: tuple[int, int], now: float,
                 out: Outputs) -> None:
        """Carry out one command; the messages it asked for go out before its one COMMAND_ACK."""
        request = cmd.interpret(command, params, self.personality)
        result = MavResult.ACCEPTED
        if isinstance(request, cmd.Arm):
            if self._fire(vs.Trigger.ARM, now, out).refused:
                result = MavResult.TEMPORARILY_REJECTED
        elif isinstance(request, cmd.Disarm):
            if "disarmed" not in self._fire(vs.Trigger.DISARM, now, out):
                self._send_zero(now, out)      # already disarmed: zero once more all the same
        elif isinstance(request, cmd.SetMode):
            result = self._enter_mode(request.mode, now, out)
        elif isinstance(request, cmd.RequestMessage):
            if request.message_id == MessageId.HOME_POSITION:
                out.to_gcs.append(home_position(self.config.origin))
            elif request.message_id == MessageId.AUTOPILOT_VERSION:
                out.to_gcs.append(autopilot_version(self.params.name, self.config.system_id, self.personality))
            elif request.message_id == MessageId.PROTOCOL_VERSION:
                out.to_gcs.append(protocol_version())
            else:
                result = MavResult.UNSUPPORTED
        elif isinstance(request, cmd.SetMessageInterval):
            result = self._streams.set_interval(request.message_id, request.interval_us)
        elif isinstance(request, cmd.OperatorControlRequest):
            outcome = self.operator.request(sender[0], request.params, now)
            result = outcome.result
            if outcome.notify_owner is not None:
                out.to_gcs.append(outcome.notify_owner)
            if outcome.changed:
                self._gcs_lost_s = None
                out.to_gcs.append(self.operator.status())
        elif isinstance(request, cmd.Unsupported):
            result = MavResult.DENIED if request.invalid_argument else MavResult.UNSUPPORTED
        # the first station to arm the vehicle or set its mode controls it
        claims = result == MavResult.ACCEPTED and (isinstance(request, cmd.SetMode) or
                                                   (isinstance(request, cmd.Arm) and self.state.armed))
        if claims:
            self._claim(sender[0], now, out)
        # addressed to the sender, as the spec says (several stations may share the link)
        out.to_gcs.append(ev.CommandAck(command=command, result=result, target_system=sender[0],
                                        target_component=sender[1]))

    def _claim(self, system_id: int, now: float, out: Outputs) -> None:
        if self.operator.claim(system_id, now):
            self._gcs_lost_s = None
            out.to_gcs.append(self.operator.status())

    @property
    def _offboard_name(self) -> str:
        return self.personality.mode_name(vs.Mode.OFFBOARD) if vs.Mode.OFFBOARD in self.personality.modes \
            else "OFFBOARD (PX4 personality)"

    def _enter_mode(self, mode: vs.Mode, now: float, out: Outputs) -> MavResult:
        trigger = cmd.MODE_TRIGGER[mode]
        if trigger is vs.Trigger.MODE_OFFBOARD and self.personality.offboard_needs_stream and \
                not self._offboard_stream_alive(now):
            trigger = vs.Trigger.MODE_OFFBOARD_NO_STREAM
        return MavResult.TEMPORARILY_REJECTED if self._fire(trigger, now, out).refused else MavResult.ACCEPTED

    def _set_mode_message(self, event: ev.SetMode, now: float, out: Outputs) -> None:
        """SET_MODE: as DO_SET_MODE; only ArduPilot answers it (with an ACK for "command" 11)."""
        custom = event.custom_mode
        if self.personality.ardupilot:
            request = cmd.set_mode(event.base_mode, custom, 0, self.personality)
        else:                          # PX4 packs main and sub mode into custom_mode
            request = cmd.set_mode(event.base_mode, (custom >> 16) & 0xFF, (custom >> 24) & 0xFF, self.personality)
        result = self._enter_mode(request.mode, now, out) if isinstance(request, cmd.SetMode) else \
            MavResult.UNSUPPORTED
        if result == MavResult.ACCEPTED:
            self._claim(event.source_system, now, out)
        if self.personality.ardupilot:
            out.to_gcs.append(ev.CommandAck(command=SET_MODE_ACK_COMMAND, result=result,
                                            target_system=event.source_system,
                                            target_component=event.source_component))

    def _param_set(self, event: ev.ParamSet, now: float, out: Outputs) -> None:
        change = self.parameters.set(event)
        say = self._statustexts.text
        if change.echo is None:
            out.to_gcs.extend(say(now, "param", MavSeverity.WARNING, f"no parameter {event.param_id}", force=True))
            return
        if change.refused:
            out.to_gcs.extend(say(now, "param", MavSeverity.WARNING, f"{event.param_id} refused: {change.refused}",
                                  force=True))
        else:
            self._max_twist_full = self._full_limits()
            if change.controller_changed:
                self.actuation.reset(self.parameters.controller)   # no bump from another law's z
            if change.failed_thrusters is not None:   # thrusters declared failed by the operator
                mask = change.failed_thrusters
                healthy = np.array([not (mask >> i) & 1 for i in range(len(self.actuation.healthy))], dtype=bool)
                out.extend(self.set_thruster_health(healthy, now))
        out.to_gcs.append(change.echo)   # the echo carries the value now in force

    # ---------------------------------------------------------------- vehicle side
    def _vehicle_clock_s(self, now: float) -> float | None:
        """``now`` on the vehicle's clock: the latest sample's time plus what has passed since it arrived,
        at most one telemetry interval (a lockstep simulator's clock does not run while it waits); None
        until the vehicle's time has been seen to advance."""
        tel, interval = self._telemetry, self._telemetry_interval_s
        if tel is None or interval is None:
            return None
        since = min(max(now - tel.received_s, 0.0), interval)
        return tel.time_usec * 1e-6 + since

    def on_vehicle(self, event: ev.MavlinkEvent, now: float) -> Outputs:
        out = Outputs()
        if isinstance(event, ev.BatteryStatus):       # passed on as the vehicle sent it
            self._forward(MessageId.BATTERY_STATUS, event, now, out)
            return out
        if not isinstance(event, _TELEMETRY):
            return out
        sample = self._telemetry_reader.read(event, now)
        if sample is Rejected.INVALID:
            self.counters.non_finite_telemetry += 1
            return out
        message_id = _FORWARDED_AS[type(event)]
        if isinstance(event, ev.LocalPositionNed):
            self._forward(message_id, event, now, out)
        if isinstance(sample, TelemetrySample):
            self._control(sample, now, out)
            if sample.p_N is not None and self._streams.due(MessageId.GLOBAL_POSITION_INT, now):
                out.to_gcs.append(global_position(sample, sample.p_N, self.config.origin))
        if not isinstance(event, ev.LocalPositionNed):
            self._forward(message_id, event, now, out)
        return out

    def _forward(self, message_id: MessageId, event: ev.MavlinkEvent, now: float, out: Outputs) -> None:
        if self._streams.due(message_id, now):
            out.to_gcs.append(event)

    def _control(self, sample: TelemetrySample, now: float, out: Outputs) -> None:
        prev = self._telemetry
        dt = 0.0 if prev is None else (sample.time_usec - prev.time_usec) * 1e-6
        if prev is not None and dt <= 0:
            self.counters.duplicate_telemetry += 1
        elif prev is not None:
            self._telemetry_interval_s = min(dt, self.config.max_control_dt_s)
        dt = min(max(dt, 0.0), self.config.max_control_dt_s)
        self._telemetry = sample
        self._fire(vs.Trigger.TELEMETRY, now, out)
        self._check_setpoint_loss(now, out)
        s = self.settings
        nu_d = self._setpoints.nu_d(self.state.setpoint, now, s.setpoint_ramp_s)
        if self.state.setpoint is vs.SetpointStream.RAMPING and \
                self._setpoints.ramp_factor(now, s.setpoint_ramp_s) == 0.0:
            self._fire(self._ramp_end_trigger(), now, out)
        self._nu_d = nu_d
        if not self.state.armed:
            self._emit(ActuatorCommand.zero(sample.time_usec), now, out)
            return
        nu_d_dot = self._setpoints.nu_d_dot(self.state.setpoint, s.setpoint_ramp_s)
        result = self.actuation.step(self.parameters.controller, sample, nu_d, nu_d_dot, dt)
        if result.non_finite:
            self.counters.commands_zeroed_nonfinite += 1
        self._last_control = _LastControl(result.tau_cmd, result.allocation)
        self.counters.control_steps += 1
        self._emit(result.command, now, out)

    @property
    def _piloted(self) -> bool:
        """The stream in force is the pilot's MANUAL_CONTROL (only the piloted modes take it)."""
        return self.state.mode in (vs.Mode.MANUAL, vs.Mode.POSITION)

    def _stream_timeout_s(self) -> float:
        s = self.settings
        return s.pilot_timeout_s if self._piloted and s.pilot_timeout_s is not None else s.setpoint_timeout_s

    def _ramp_end_trigger(self) -> vs.Trigger:
        """What the end of a lost stream's ramp does: the pilot's stream by FS_PILOT_INPUT (ArduSub),
        otherwise by SP_LOSS_ACT."""
        s = self.settings
        if self._piloted and s.pilot_loss_action is not None:
            return vs.Trigger.RAMP_END_DISARM if s.pilot_loss_action == PILOT_LOSS_DISARM else vs.Trigger.RAMP_END_STOP
        if s.setpoint_loss_action == LOSS_ACTION_DISARM:
            return vs.Trigger.RAMP_END_DISARM
        return vs.Trigger.RAMP_END_STOP if s.setpoint_loss_action == LOSS_ACTION_STOP else vs.Trigger.RAMP_END

    def _check_setpoint_loss(self, now: float, out: Outputs) -> None:
        """The end of the setpoint stream, whichever of tick or a control step sees it first."""
        if self.state.setpoint is vs.SetpointStream.LIVE and self._setpoints.expired(now, self._stream_timeout_s()):
            self._fire(vs.Trigger.SETPOINT_TIMEOUT, now, out)

    # ---------------------------------------------------------------- timers
    def tick(self, now: float) -> Outputs:
        """Heartbeat, status, failsafes and the command floor; call it often (≥ the floor rate)."""
        out = Outputs()
        self._check_setpoint_loss(now, out)
        tel = self._telemetry
        if tel is not None and self.state.telemetry_live and now - tel.received_s > self.settings.telemetry_timeout_s:
            self._fire(vs.Trigger.TELEMETRY_TIMEOUT, now, out)
        floor = 1.0 / self.config.floor_rate_hz
        last = self._last_command
        if tel is not None and last is not None and elapsed(now, self._last_command_s, floor):
            # re-send the last answer as it was; after arming, wait for the next telemetry to compute one
            # (a stale disarmed answer marked armed would race a lockstep simulator's step)
            if not self.state.armed or not self.state.telemetry_live:
                self._emit(ActuatorCommand.zero(tel.time_usec), now, out)
            elif last.armed:
                self._emit(last, now, out)
        if elapsed(now, self._last_heartbeat_s, self.config.heartbeat_period_s):
            self._last_heartbeat_s = now
            out.to_gcs.append(self.heartbeat())
        if self._streams.due(MessageId.SYS_STATUS, now):
            out.to_gcs.append(sys_status(self.state, thrusters_healthy=bool(self.actuation.healthy.all())))
        self._check_gcs_loss(now, out)
        if self._streams.due(MessageId.CONTROL_STATUS, now):
            out.to_gcs.append(self.operator.status())
        if self._streams.due(MessageId.EXTENDED_SYS_STATE, now):
            out.to_gcs.append(extended_sys_state(self.state))
        if self._streams.due(MessageId.ACTUATOR_OUTPUT_STATUS, now):
            channels = last.channels.tolist() if last is not None else [0.0] * HIL_CHANNELS
            out.to_gcs.append(ev.ActuatorOutputStatus(time_usec=tel.time_usec if tel else 0, active=HIL_CHANNELS,
                                                      actuator=(*channels, *([0.0] * HIL_CHANNELS))))
        return out

    #: the streams `tick` sends (the telemetry streams go out with the telemetry)
    _TICK_STREAMS = (MessageId.SYS_STATUS, MessageId.CONTROL_STATUS, MessageId.EXTENDED_SYS_STATE,
                     MessageId.ACTUATOR_OUTPUT_STATUS)

    def next_tick_s(self) -> float:
        """The earliest time at which `tick` has something to do, as things stand (inf: nothing until the
        next event; a time already past: at once). A shell that ticks then, and asks again after every
        event and tick, sends every heartbeat, status message, failsafe and command-floor re-send when it is
        due, without ticking in between; a tick before this time finds nothing to do."""
        state, s = self.state, self.settings
        # each deadline is the first reading at or after ``since + span`` (`_first_reading`), so a candidate
        # whose plain sum is not earlier than the earliest so far cannot win and is not refined; the floor,
        # usually the earliest, goes first
        due = math.inf
        tel, last = self._telemetry, self._last_command
        if tel is not None:
            live = state.telemetry_live
            since = self._last_command_s
            if last is not None and since is not None and (not state.armed or not live or last.armed):
                due = _first_reading(since, self._floor_span_s, False)
            if live:
                since, span = tel.received_s, s.telemetry_timeout_s
                if since + span < due:
                    due = min(due, _first_reading(since, span, True))
        received = self._setpoints.received_s
        if state.setpoint is vs.SetpointStream.LIVE and received is not None:    # `expired`: strictly later
            span = self._stream_timeout_s()
            if received + span < due:
                due = min(due, _first_reading(received, span, True))
        since = self._last_heartbeat_s
        if since is None:
            return -math.inf
        span = self.config.heartbeat_period_s - CLOCK_EPS_S
        if since + span < due:
            due = min(due, _first_reading(since, span, False))
        due = min(due, self._streams.earliest_due_s(self._TICK_STREAMS))
        owner = self.operator.owner
        if owner is not None:
            since, span = owner.heard_s, self.operator.loss_timeout_s
            if since + span < due:
                due = min(due, _first_reading(since, span, True))
        elif self._gcs_lost_s is not None:
            since, span = self._gcs_lost_s, self.config.gcs_loss_disarm_s
            if since + span < due:
                due = min(due, _first_reading(since, span, False))
        return due

    def _check_gcs_loss(self, now: float, out: Outputs) -> None:
        """GCS-loss failsafe: the owner's heartbeat is silent — hold at once, disarm after a while unless a
        station takes control again."""
        say = self._statustexts.text
        owner = self.operator.owner
        if owner is not None and self.operator.owner_lost(now):
            self.operator.release()
            out.to_gcs.append(self.operator.status())
            if self.state.armed:
                self._gcs_lost_s = now
                self._fire(vs.Trigger.MODE_HOLD, now, out)
                out.to_gcs.extend(say(now, "gcs_lost", MavSeverity.CRITICAL,
                                      f"GCS {owner.system_id} lost: holding, disarm in "
                                      f"{self.config.gcs_loss_disarm_s:g} s", force=True))
        lost = self._gcs_lost_s
        if lost is not None and self.operator.owner is None and now - lost >= self.config.gcs_loss_disarm_s:
            self._fire(vs.Trigger.DISARM, now, out)
            out.to_gcs.extend(say(now, "gcs_lost", MavSeverity.CRITICAL, "GCS lost: disarmed", force=True))

    # ---------------------------------------------------------------- hooks for other links (CAN, zenoh)
    def set_thruster_health(self, healthy: BoolArray, now: float) -> Outputs:
        """Re-allocate around failed thrusters (ESC feedback, a failure parameter); tells the GCS which
        thrusters are out and which DOFs can no longer be held."""
        out = Outputs()
        if not self.actuation.set_health(healthy):
            return out
        failed = [t.name for t, ok in zip(self.params.thrusters, self.actuation.healthy, strict=True) if not ok]
        lost = [self.dofs[i] for i in self.actuation.unreachable_dofs]
        say = self._statustexts.text
        out.to_gcs.extend(say(now, "health", MavSeverity.WARNING, f"thrusters out: {', '.join(failed) or 'none'}",
                              force=True))
        if lost:
            out.to_gcs.extend(say(now, "health_dofs", MavSeverity.CRITICAL, f"cannot hold DOF {' '.join(lost)}",
                                  force=True))
        return out

    def shutdown(self, now: float = 0.0) -> Outputs:
        """Zero thrust before exit (Ctrl-C, SIGTERM)."""
        out = Outputs()
        self._fire(vs.Trigger.SHUTDOWN, now, out)
        if not out.actuator_commands:
            self._send_zero(now, out)
        out.to_gcs.append(ev.StatusText(severity=MavSeverity.NOTICE, text="bridge stopping: thrusters zeroed"))
        return out


__all__ = ["BridgeConfig", "BridgeCore", "Outputs"]
