"""The bridge's brain, without I/O: MAVLink events in, MAVLink events out, time passed in.

`BridgeCore.on_gcs(event, now)` and `on_vehicle(event, now)` take decoded events from the two links and
`tick(now)` runs the timers; each returns an `Outputs` with the events to send to the GCS and to the
vehicle. The asyncio shell (`gcs_bridge.service`) only moves bytes and calls these.

Conventions: ``now`` is a monotonic time in seconds from the shell's clock. The vehicle's telemetry
timestamp (ODOMETRY.time_usec) is the control clock: the controller's dt is the difference of
successive telemetry timestamps, so a lockstep simulator and a replay see the same control.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.control import Gains, VelocityController, make_law
from gcs_bridge.model import VehicleParams
from gcs_bridge.model.kinematics import rotation_from_quaternion, rotation_zyx
from gcs_bridge.core.parameters import PARAM_TYPE_REAL32, ParameterTable, Settings
from gcs_bridge.core.assembly import VehicleSetup, build_vehicle, check_gains
from protocols.mavlink import events as ev
from protocols.mavlink.codec import addressed_to_us, non_finite_fields
from protocols.mavlink.ftp import ftp_nak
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

# MAVLink constants used here (common.xml)
MAV_AUTOPILOT_PX4 = 12
MAV_TYPE = {"rov": 12, "surface_vessel": 11, "airship": 7, "hovercraft": 10}  # SUBMARINE, SURFACE_BOAT, AIRSHIP, GROUND_ROVER
MAV_MODE_FLAG_SAFETY_ARMED = 128
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_STATE_STANDBY, MAV_STATE_ACTIVE, MAV_STATE_CRITICAL = 3, 4, 5
MAV_RESULT_ACCEPTED, MAV_RESULT_TEMPORARILY_REJECTED, MAV_RESULT_DENIED = 0, 1, 2
MAV_RESULT_UNSUPPORTED, MAV_RESULT_FAILED = 3, 4
MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_DO_SET_MODE = 400, 176
MAV_CMD_REQUEST_MESSAGE, MAV_CMD_SET_MESSAGE_INTERVAL = 512, 511
MAV_CMD_GET_HOME_POSITION, MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 410, 520
MAV_CMD_DO_SET_ACTUATOR = 187
MSG_AUTOPILOT_VERSION, MSG_HOME_POSITION = 148, 242
MAV_SEVERITY_CRITICAL, MAV_SEVERITY_WARNING, MAV_SEVERITY_NOTICE, MAV_SEVERITY_INFO = 2, 4, 5, 6
MAV_FRAME_LOCAL_NED, MAV_FRAME_BODY_FRD = 1, 12
MAV_PROTOCOL_CAPABILITY_MAVLINK2 = 1 << 13
# PX4 custom_mode: main mode in bits 16..23 (MAVSDK decodes flight_mode from it)
PX4_MAIN_MODE = {"manual": 1, "position": 3, "offboard": 6}
PX4_MODE_NAMES = {v: k for k, v in PX4_MAIN_MODE.items()}
THRUST_RESOLUTION_N = 0.01


# messages that steer or configure the vehicle: only from allowed GCS systems
_CONTROLLING = (ev.SetPositionTargetLocalNed, ev.SetAttitudeTarget, ev.ManualControl, ev.CommandLong,
                ev.CommandInt, ev.ParamSet)


@dataclass
class Outputs:
    """Events to send as the result of one call."""

    to_gcs: list[ev.MavlinkEvent] = field(default_factory=list)
    to_vehicle: list[ev.MavlinkEvent] = field(default_factory=list)

    def extend(self, other: Outputs) -> None:
        self.to_gcs.extend(other.to_gcs)
        self.to_vehicle.extend(other.to_vehicle)


@dataclass(frozen=True)
class BridgeConfig:
    system_id: int = 1
    component_id: int = 1
    output: str = "hil"                   # "hil" (HIL_ACTUATOR_CONTROLS) | "do_set_actuator" (PX4 >= 1.14)
    floor_rate_hz: float = 50.0           # re-send commands at least this often
    heartbeat_period_s: float = 1.0
    forward_period_s: float = 0.02        # telemetry forwarded to the GCS at <= 50 Hz per message
    actuator_status_period_s: float = 0.1
    statustext_min_interval_s: float = 1.0
    max_control_dt_s: float = 0.1         # longer gaps (a paused sender) integrate as this much
    setpoint_timeout_s: float | None = None   # None: from the parameters' defaults below
    telemetry_timeout_s: float | None = None
    gcs_allowed_systems: frozenset[int] | None = None   # None: any GCS; else setpoints/commands/params only from these


@dataclass
class Counters:
    setpoints_accepted: int = 0
    setpoints_rejected: int = 0
    setpoints_clamped: int = 0
    foreign_target: int = 0
    non_finite_telemetry: int = 0
    control_steps: int = 0
    duplicate_telemetry: int = 0
    commands_zeroed_nonfinite: int = 0
    telemetry_timeouts: int = 0
    setpoint_timeouts: int = 0
    foreign_source: int = 0          # controlling messages from a system not on the GCS allow-list


@dataclass
class _Telemetry:
    time_usec: int
    nu: Array            # reduced DOFs, body
    R_NB: Array
    received_s: float


class BridgeCore:
    """State machine of one bridge (one vehicle); pure. See the module docstring."""

    def __init__(self, params: VehicleParams, config: BridgeConfig | None = None) -> None:
        self.params = params
        self.config = config or BridgeConfig()
        self.setup: VehicleSetup = build_vehicle(params)
        self.counters = Counters()
        n = self.setup.model.n_dof
        self.n_dof = n
        self.dofs = params.dofs
        settings = Settings(
            controller=params.controller_default,
            gains={k: {"k_D": g.k_D.copy(), "k_I": g.k_I.copy(), "Lambda": g.Lambda.copy()}
                   for k, g in params.gains.items()},
            max_twist=params.max_twist.copy(),
            setpoint_timeout_s=self.config.setpoint_timeout_s or 1.0,
            setpoint_ramp_s=1.0,
            telemetry_timeout_s=self.config.telemetry_timeout_s or 0.3,
            anti_windup=params.anti_windup == "conditional",
        )
        self.param_table = ParameterTable(settings, self.dofs, self._veto_gains,
                                          n_thrusters=self.setup.actuation.n_thrusters)
        self._controllers: dict[str, VelocityController] = {}
        self._rebuild_controllers()
        self.armed = False                 # a restarted bridge comes up disarmed
        self.mode = "position"
        self._ctrl_state = self.controller.initial_state()
        self._telemetry: _Telemetry | None = None
        self._fallback_attitude: tuple[int, Array, Array] | None = None   # (time_ms, R_NB, body rates)
        self._odometry_seen = False    # ATTITUDE + LOCAL_POSITION_NED drive the loop only without ODOMETRY
        # setpoint: full 6-DOF body twist components with the time each was last set (nan = never)
        self._twist_cmd = np.zeros(6)
        self._setpoint_s: float | None = None
        self._setpoint_lost_at: float | None = None
        self._twist_at_loss = np.zeros(6)
        self._nu_d_dot_ff: Array | None = None
        self._twist_rate = np.zeros(6)          # d/dt of the setpoint stream, filtered (see _accept_setpoint)
        self._ramping = False
        self._last_commands = np.zeros(16)
        self._last_command_s: float | None = None
        self._last_command_armed = False
        self._last_heartbeat_s: float | None = None
        self._last_forward_s: dict[str, float] = {}
        self._last_status_s = -math.inf
        self._statustext_s: dict[str, float] = {}
        self._telemetry_lost = False
        self.last_tau = np.zeros(n)
        self.last_tau_cmd = np.zeros(n)
        self.last_allocation = None
        self.last_nu_d = np.zeros(n)
        self.healthy = np.ones(self.setup.actuation.n_thrusters, dtype=bool)
        self._channels_used = (max(t.esc_index for t in params.thrusters) + 1) if params.thrusters else n

    # ---------------------------------------------------------------- parameters and controllers
    def _veto_gains(self, law: str, gains: dict[str, Array]) -> str | None:
        try:
            Gains(gains["k_D"], gains["k_I"], gains["Lambda"])
            probe = _with_gains(self.params, law, gains)
            check_gains(probe, self.setup.model)
        except ValueError as exc:
            return str(exc).split(": ")[-1]
        return None

    def _rebuild_controllers(self) -> None:
        s = self.param_table.settings
        aw = "conditional" if s.anti_windup else "none"
        self._controllers = {
            law: VelocityController(make_law(law, self.setup.model, Gains(g["k_D"], g["k_I"], g["Lambda"])),
                                    derivative_cutoff_hz=self.params.derivative_cutoff_hz, anti_windup=aw)
            for law, g in s.gains.items()
        }

    @property
    def settings(self) -> Settings:
        return self.param_table.settings

    @property
    def controller(self) -> VelocityController:
        return self._controllers[self.settings.controller]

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
        if isinstance(event, ev.SetPositionTargetLocalNed):
            R = self._telemetry.R_NB if self._telemetry else np.eye(3)
            self._accept_setpoint(body_twist_from_position_target(event, R), now, out)
        elif isinstance(event, ev.SetAttitudeTarget):
            self._accept_setpoint(body_rates_from_attitude_target(event), now, out)
        elif isinstance(event, ev.ManualControl):
            self._accept_setpoint(twist_from_manual_control(event, self._max_twist_full()), now, out)
        elif isinstance(event, ev.CommandLong):
            out.to_gcs.extend(self._command(event.command, event.params, now, out))
        elif isinstance(event, ev.CommandInt):
            out.to_gcs.extend(self._command(event.command, (*event.params, float(event.x), float(event.y),
                                                            event.z), now, out))
        elif isinstance(event, ev.ParamRequestList):
            out.to_gcs.extend(self._param_value(i) for i in range(len(self.param_table)))
        elif isinstance(event, ev.ParamRequestRead):
            i = event.param_index if event.param_index >= 0 else self.param_table.index_of(event.param_id)
            if i is not None and 0 <= i < len(self.param_table):
                out.to_gcs.append(self._param_value(i))
        elif isinstance(event, ev.ParamSet):
            self._param_set(event, now, out)
        elif isinstance(event, ev.FileTransferProtocol):
            out.to_gcs.append(ftp_nak(event))
        return out

    def _max_twist_full(self) -> tuple[float, ...]:
        full = np.zeros(6)
        full[list(self.params.dof_indices)] = self.settings.max_twist
        return tuple(full)

    def _accept_setpoint(self, cmd: TwistCommand | RatesCommand | ManualTwist | SetpointRejected, now: float,
                         out: Outputs) -> None:
        if isinstance(cmd, SetpointRejected):
            self.counters.setpoints_rejected += 1
            self._statustext(out, now, "setpoint_rejected", MAV_SEVERITY_WARNING, f"setpoint rejected: {cmd.reason}")
            return
        twist = self._twist_cmd if self._setpoint_lost_at is None else np.zeros(6)
        twist = twist.copy()
        ff = None
        if isinstance(cmd, TwistCommand):
            for i, value in enumerate(cmd.linear_m_s_B or (None, None, None)):
                if value is not None:
                    twist[i] = value
            if cmd.yaw_rate_rad_s is not None:
                twist[5] = cmd.yaw_rate_rad_s
            if cmd.linear_accel_m_s2_B is not None:
                ff = np.zeros(6)
                ff[:3] = [a or 0.0 for a in cmd.linear_accel_m_s2_B]
        elif isinstance(cmd, ManualTwist):
            for i, value in enumerate(cmd.nu_B):
                if value is not None:
                    twist[i] = value
        else:
            for i, value in enumerate(cmd.body_rates_rad_s):
                if value is not None:
                    twist[3 + i] = value
        limit = np.asarray(self._max_twist_full())
        clamped = np.clip(twist, -limit, limit)
        if np.any(clamped != twist):
            self.counters.setpoints_clamped += 1
            self._statustext(out, now, "setpoint_clamped", MAV_SEVERITY_NOTICE, "setpoint clamped to MAX_* limits")
        # ν̇_d from the stream itself: the filtered difference of successive setpoints over their arrival
        # interval, held between arrivals (differentiating the held ν_d at the control rate would turn
        # every 20 Hz step into a pulse that M ν̇_d passes straight to the thrusters).
        if self._setpoint_s is not None and self._setpoint_lost_at is None and now - self._setpoint_s > 1e-3:
            gap = now - self._setpoint_s
            alpha = -math.expm1(-2.0 * math.pi * self.params.derivative_cutoff_hz * gap)
            self._twist_rate = self._twist_rate + alpha * ((clamped - self._twist_cmd) / gap - self._twist_rate)
        elif self._setpoint_s is None or self._setpoint_lost_at is not None:
            self._twist_rate = np.zeros(6)
        self._twist_cmd = clamped
        if ff is not None:
            ff[3:] = self._twist_rate[3:]
        self._nu_d_dot_ff = None if ff is None else self.setup.model.reduce(ff)
        self._setpoint_s = now
        if self._setpoint_lost_at is not None:
            self._setpoint_lost_at = None
            self._statustext(out, now, "setpoint_back", MAV_SEVERITY_INFO, "setpoint stream back", force=True)
        self.counters.setpoints_accepted += 1

    def _command(self, command: int, p: tuple[float, ...], now: float, out: Outputs) -> list[ev.MavlinkEvent]:
        def ack(result: int) -> list[ev.MavlinkEvent]:
            return [ev.CommandAck(command=command, result=result)]

        if command == MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                if self._telemetry is None or self._telemetry_lost:
                    self._statustext(out, now, "arm", MAV_SEVERITY_WARNING, "arming refused: no vehicle telemetry",
                                     force=True)
                    return ack(MAV_RESULT_TEMPORARILY_REJECTED)
                if not self.armed:
                    self._ctrl_state = self.controller.initial_state()
                    self.armed = True
                    self._statustext(out, now, "arm", MAV_SEVERITY_INFO, "armed", force=True)
                return ack(MAV_RESULT_ACCEPTED)
            if p[0] == 0.0:
                self._disarm(now, out, "disarmed")
                return ack(MAV_RESULT_ACCEPTED)
            return ack(MAV_RESULT_DENIED)
        if command == MAV_CMD_DO_SET_MODE:
            main = int(p[1]) if math.isfinite(p[1]) else -1
            if main in PX4_MODE_NAMES:
                self.mode = PX4_MODE_NAMES[main]
                return ack(MAV_RESULT_ACCEPTED)
            if main in (4,):   # PX4 AUTO (MAVSDK's offboard.stop → AUTO.LOITER): hold position = zero twist
                self.mode = "hold"
                self._twist_cmd = np.zeros(6)
                return ack(MAV_RESULT_ACCEPTED)
            return ack(MAV_RESULT_UNSUPPORTED)
        if command in (MAV_CMD_REQUEST_MESSAGE, MAV_CMD_GET_HOME_POSITION, MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            wanted = int(p[0]) if command == MAV_CMD_REQUEST_MESSAGE and math.isfinite(p[0]) else (
                MSG_HOME_POSITION if command == MAV_CMD_GET_HOME_POSITION else MSG_AUTOPILOT_VERSION)
            if wanted == MSG_HOME_POSITION:
                out.to_gcs.append(ev.HomePosition())
            elif wanted == MSG_AUTOPILOT_VERSION:
                out.to_gcs.append(ev.AutopilotVersion(capabilities=MAV_PROTOCOL_CAPABILITY_MAVLINK2))
            else:
                return ack(MAV_RESULT_UNSUPPORTED)
            return ack(MAV_RESULT_ACCEPTED)
        if command == MAV_CMD_SET_MESSAGE_INTERVAL:
            return ack(MAV_RESULT_ACCEPTED)
        return ack(MAV_RESULT_UNSUPPORTED)

    def _disarm(self, now: float, out: Outputs, reason: str) -> None:
        was = self.armed
        self.armed = False
        self._ctrl_state = self.controller.initial_state()
        out.to_vehicle.extend(self._actuator_events(np.zeros(16), self._telemetry.time_usec if self._telemetry else 0))
        self._last_commands = np.zeros(16)
        if was:
            self._statustext(out, now, "arm", MAV_SEVERITY_INFO, reason, force=True)

    def _param_value(self, index: int) -> ev.ParamValue:
        name, value = self.param_table.items()[index]
        return ev.ParamValue(param_id=name, value=value, param_type=PARAM_TYPE_REAL32,
                             param_count=len(self.param_table), param_index=index)

    def _param_set(self, event: ev.ParamSet, now: float, out: Outputs) -> None:
        index = self.param_table.index_of(event.param_id)
        if index is None:
            self._statustext(out, now, "param", MAV_SEVERITY_WARNING, f"no parameter {event.param_id}", force=True)
            return
        before = self.settings.controller
        reason = self.param_table.set(event.param_id, float(event.value))
        if reason:
            self._statustext(out, now, "param", MAV_SEVERITY_WARNING,
                             f"{event.param_id} refused: {reason}", force=True)
        else:
            self._rebuild_controllers()
            if self.settings.controller != before:
                self._ctrl_state = self.controller.initial_state()   # no bump from another law's z
            if event.param_id == "THR_FAILED":   # a thruster declared failed by the operator
                mask = self.settings.failed_thrusters
                healthy = np.array([not (mask >> i) & 1 for i in range(len(self.healthy))], dtype=bool)
                out.extend(self.set_thruster_health(healthy, now))
        out.to_gcs.append(self._param_value(index))   # the echo carries the value now in force

    # ---------------------------------------------------------------- vehicle side
    def on_vehicle(self, event: ev.MavlinkEvent, now: float) -> Outputs:
        out = Outputs()
        if isinstance(event, ev.Odometry):
            # the codec already dropped events with non-finite fields; this guards in-process callers
            if not (math.isfinite(sum(event.q)) and math.isfinite(sum(event.velocity_m_s))
                    and math.isfinite(sum(event.angular_velocity_rad_s))):
                self.counters.non_finite_telemetry += 1
                return out
            q = np.asarray(event.q, dtype=float)
            norm = float(np.linalg.norm(q))
            if not 0.5 < norm < 2.0:
                self.counters.non_finite_telemetry += 1
                return out
            R = rotation_from_quaternion(q / norm)
            v = np.asarray(event.velocity_m_s, dtype=float)
            if event.child_frame_id not in (MAV_FRAME_BODY_FRD, 8, 9):   # velocity given in NED
                v = R.T @ v
            nu_full = np.concatenate([v, np.asarray(event.angular_velocity_rad_s, dtype=float)])
            self._odometry_seen = True
            out.extend(self._control(_Telemetry(event.time_usec, self.setup.model.reduce(nu_full), R, now), now))
            self._forward(out, "odometry", event, now)
        elif isinstance(event, ev.Attitude | ev.AttitudeQuaternion):
            if non_finite_fields(event):
                self.counters.non_finite_telemetry += 1
                return out
            if isinstance(event, ev.Attitude):
                R = rotation_zyx(event.roll_rad, event.pitch_rad, event.yaw_rad)
            else:
                q = np.asarray(event.q, dtype=float)
                R = rotation_from_quaternion(q / max(float(np.linalg.norm(q)), 1e-9))
            self._fallback_attitude = (event.time_boot_ms, R, np.asarray(event.body_rates_rad_s, dtype=float))
            self._forward(out, "attitude", event, now)
        elif isinstance(event, ev.LocalPositionNed):
            if non_finite_fields(event):
                self.counters.non_finite_telemetry += 1
                return out
            self._forward(out, "local_position", event, now)
            if self._fallback_attitude is not None and not self._odometry_seen:
                _, R, rates = self._fallback_attitude
                v_B = R.T @ np.asarray(event.velocity_m_s, dtype=float)
                nu_full = np.concatenate([v_B, rates])
                out.extend(self._control(_Telemetry(event.time_boot_ms * 1000, self.setup.model.reduce(nu_full),
                                                    R, now), now))
        return out

    def _control(self, tel: _Telemetry, now: float) -> Outputs:
        out = Outputs()
        prev = self._telemetry
        dt = 0.0 if prev is None else (tel.time_usec - prev.time_usec) * 1e-6
        if prev is not None and dt <= 0:
            self.counters.duplicate_telemetry += 1
        dt = min(max(dt, 0.0), self.config.max_control_dt_s)
        self._telemetry = tel
        if self._telemetry_lost:
            self._telemetry_lost = False
            self._ctrl_state = self.controller.initial_state()   # resume without a wound-up z
            self._statustext(out, now, "telemetry", MAV_SEVERITY_INFO, "vehicle telemetry back", force=True)
        self._check_setpoint_loss(now, out)
        nu_d = self._setpoint(now)
        self.last_nu_d = nu_d
        commands = np.zeros(16)
        if self.armed:
            ctl = self.controller
            step = ctl.compute(self._ctrl_state, tel.nu, tel.R_NB, nu_d, self._setpoint_rate(), dt)
            result = self.setup.actuation.allocator.allocate(step.law.tau)
            self._ctrl_state = ctl.advance(self._ctrl_state, step, result.wrench_unallocated, dt)
            commands = self._commands_from(result)
            self.last_tau = result.wrench_achieved
            self.last_allocation = result
            self.last_tau_cmd = step.law.tau
            self.counters.control_steps += 1
        out.to_vehicle.extend(self._actuator_events(commands, tel.time_usec))
        self._last_commands = commands
        self._last_command_s = now
        self._last_command_armed = self.armed
        return out

    def _commands_from(self, result) -> Array:  # type: ignore[no-untyped-def]
        commands = np.zeros(16)
        act = self.setup.actuation
        if act.curves is None:
            values = result.wrench_achieved / self.params.wrench_box_max_abs
            commands[: len(values)] = values
        else:
            # a force far below what a thruster can resolve is "off", not the edge of the deadband
            # (the exact inverse of a curve with a deadband sends any positive force to its edge)
            forces = np.where(np.abs(result.forces_N) < THRUST_RESOLUTION_N, 0.0, result.forces_N)
            normalised = act.curves.command_from_force(forces)
            for thruster, u in zip(self.params.thrusters, normalised, strict=True):
                commands[thruster.esc_index] = thruster.direction * u
        if not np.all(np.isfinite(commands)):
            self.counters.commands_zeroed_nonfinite += 1
            return np.zeros(16)
        return np.clip(commands, -1.0, 1.0)

    def _actuator_events(self, commands: Array, time_usec: int) -> list[ev.MavlinkEvent]:
        mode = MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0
        if self.config.output == "do_set_actuator":
            # six actuators per command; param 7 is the set index (set 1 = actuators 7..12)
            sets = -(-self._channels_used // 6)
            return [ev.CommandLong(command=MAV_CMD_DO_SET_ACTUATOR,
                                   params=(*map(float, commands[6 * k: 6 * k + 6]), float(k)),
                                   target_system=1, target_component=1) for k in range(sets)]
        return [ev.HilActuatorControls(time_usec=int(time_usec), controls=tuple(float(c) for c in commands),
                                       mode=mode, flags=0)]

    def _setpoint_rate(self) -> Array:
        """ν̇_d: the GCS's acceleration feed-forward when it sent one, else the stream's derivative."""
        if self._nu_d_dot_ff is not None:
            return self._nu_d_dot_ff
        if self._setpoint_lost_at is not None:
            ramp = self.settings.setpoint_ramp_s
            if self._ramping and ramp > 0:
                return self.setup.model.reduce(-self._twist_at_loss / ramp)
            return np.zeros(self.n_dof)
        return self.setup.model.reduce(self._twist_rate)

    def _check_setpoint_loss(self, now: float, out: Outputs) -> None:
        """Detect the end of the setpoint stream (whichever of tick or a control step sees it first)."""
        s = self.settings
        if self._setpoint_s is None or self._setpoint_lost_at is not None or \
                now - self._setpoint_s <= s.setpoint_timeout_s:
            return
        self._setpoint_lost_at = self._setpoint_s + s.setpoint_timeout_s
        self._twist_at_loss = self._twist_cmd.copy()
        self._twist_cmd = np.zeros(6)
        self._twist_rate = np.zeros(6)
        self._nu_d_dot_ff = None
        self.counters.setpoint_timeouts += 1
        self._statustext(out, now, "setpoint_lost", MAV_SEVERITY_WARNING,
                         "setpoint stream lost: ramping to zero twist", force=True)

    def _setpoint(self, now: float) -> Array:
        """ν_d for the controlled DOFs: the latest setpoint, ramped to zero after the stream is lost."""
        s = self.settings
        if self._setpoint_s is None:
            return np.zeros(self.n_dof)
        if self._setpoint_lost_at is not None:
            ramp = s.setpoint_ramp_s
            k = 0.0 if ramp <= 0 else max(0.0, 1.0 - (now - self._setpoint_lost_at) / ramp)
            self._ramping = k > 0.0
            return self.setup.model.reduce(self._twist_at_loss * k)
        # held between setpoints: extrapolating along ν̇_d would overshoot every step command
        return self.setup.model.reduce(self._twist_cmd)

    def _forward(self, out: Outputs, key: str, event: ev.MavlinkEvent, now: float) -> None:
        last = self._last_forward_s.get(key)
        if last is None or now - last >= self.config.forward_period_s:
            self._last_forward_s[key] = now
            out.to_gcs.append(event)

    # ---------------------------------------------------------------- timers
    def tick(self, now: float) -> Outputs:
        """Heartbeat, status, failsafes and the command floor; call it often (≥ the floor rate)."""
        out = Outputs()
        s = self.settings
        self._check_setpoint_loss(now, out)
        tel = self._telemetry
        if tel is not None and not self._telemetry_lost and now - tel.received_s > s.telemetry_timeout_s:
            self._telemetry_lost = True
            self.counters.telemetry_timeouts += 1
            # zero at once and disarm: a vehicle that comes back (a rebooted autopilot, a restarted
            # simulator) gets thrust again only after the operator arms it again
            was_armed = self.armed
            self.armed = False
            self._ctrl_state = self.controller.initial_state()
            self._last_commands = np.zeros(16)
            out.to_vehicle.extend(self._actuator_events(np.zeros(16), tel.time_usec))
            self._last_command_s = now
            self._statustext(out, now, "telemetry", MAV_SEVERITY_CRITICAL,
                             "vehicle telemetry lost: thrusters zeroed" + (", disarmed" if was_armed else ""),
                             force=True)
        floor = 1.0 / self.config.floor_rate_hz
        if tel is not None and self._last_command_s is not None and now - self._last_command_s >= floor:
            # re-send the last answer as it was; after arming, wait for the next telemetry to compute one
            # (a stale disarmed answer marked armed would race a lockstep simulator's step)
            if not self.armed or self._telemetry_lost:
                out.to_vehicle.extend(self._actuator_events(np.zeros(16), tel.time_usec))
                self._last_command_s = now
            elif self._last_command_armed:
                out.to_vehicle.extend(self._actuator_events(self._last_commands, tel.time_usec))
                self._last_command_s = now
        if self._last_heartbeat_s is None or now - self._last_heartbeat_s >= self.config.heartbeat_period_s:
            self._last_heartbeat_s = now
            out.to_gcs.append(self.heartbeat())
            out.to_gcs.append(ev.SysStatus())
        if now - self._last_status_s >= self.config.actuator_status_period_s:
            self._last_status_s = now
            out.to_gcs.append(ev.ActuatorOutputStatus(
                time_usec=tel.time_usec if tel else 0, active=16,
                actuator=tuple(float(c) for c in self._last_commands) + (0.0,) * 16))
        return out

    # ---------------------------------------------------------------- hooks for other links (CAN, zenoh)
    def set_thruster_health(self, healthy: Array, now: float) -> Outputs:
        """Re-allocate around failed thrusters (ESC feedback, a failure parameter); tells the GCS which
        thrusters are out and which DOFs can no longer be held."""
        out = Outputs()
        healthy = np.asarray(healthy, dtype=bool)
        act = self.setup.actuation
        if act.curves is None or healthy.shape != self.healthy.shape or np.array_equal(healthy, self.healthy):
            return out
        self.healthy = healthy.copy()
        allocator = act.allocator.with_health(healthy)
        from dataclasses import replace as _replace

        self.setup = _replace(self.setup, actuation=_replace(act, allocator=allocator))
        failed = [t.name for t, ok in zip(self.params.thrusters, healthy, strict=True) if not ok]
        lost = [self.dofs[i] for i in allocator.unreachable_dofs]
        self._statustext(out, now, "health", MAV_SEVERITY_WARNING, f"thrusters out: {', '.join(failed) or 'none'}",
                         force=True)
        if lost:
            self._statustext(out, now, "health_dofs", MAV_SEVERITY_CRITICAL, f"cannot hold DOF {' '.join(lost)}",
                             force=True)
        return out

    def accept_twist(self, twist: tuple[float | None, ...], now: float) -> Outputs:
        """A body-twist setpoint from another source (u, v, w, p, q, r; None = not set), with the same
        validation, clamping, timeout and ramp as a MAVLink setpoint."""
        out = Outputs()
        if len(twist) != 6 or any(v is not None and not math.isfinite(v) for v in twist):
            self._accept_setpoint(SetpointRejected(reason="non-finite or malformed twist"), now, out)
        else:
            self._accept_setpoint(ManualTwist(nu_B=tuple(twist), buttons=0), now, out)  # type: ignore[arg-type]
        return out

    def heartbeat(self) -> ev.Heartbeat:
        failsafe = self._telemetry_lost
        status = MAV_STATE_CRITICAL if failsafe else (MAV_STATE_ACTIVE if self.armed else MAV_STATE_STANDBY)
        main = PX4_MAIN_MODE.get(self.mode, 4)
        return ev.Heartbeat(type=MAV_TYPE[self.params.kind], autopilot=MAV_AUTOPILOT_PX4,
                            base_mode=MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0),
                            custom_mode=main << 16, system_status=status)

    def shutdown(self) -> Outputs:
        """Zero thrust before exit (Ctrl-C, SIGTERM)."""
        out = Outputs()
        self.armed = False
        out.to_vehicle.extend(self._actuator_events(np.zeros(16), self._telemetry.time_usec if self._telemetry else 0))
        out.to_gcs.append(ev.StatusText(severity=MAV_SEVERITY_NOTICE, text="bridge stopping: thrusters zeroed"))
        return out

    def _statustext(self, out: Outputs, now: float, key: str, severity: int, text: str, force: bool = False) -> None:
        last = self._statustext_s.get(key, -math.inf)
        if force or now - last >= self.config.statustext_min_interval_s:
            self._statustext_s[key] = now
            out.to_gcs.append(ev.StatusText(severity=severity, text=text[:50]))


def _with_gains(params: VehicleParams, law: str, gains: dict[str, Array]) -> VehicleParams:
    from dataclasses import replace

    from gcs_bridge.model.vehicle_file import GainSet

    new = dict(params.gains)
    new[law] = GainSet(gains["k_D"], gains["k_I"], gains["Lambda"])
    return replace(params, gains=new)


__all__ = ["BridgeConfig", "BridgeCore", "Counters", "Outputs"]
