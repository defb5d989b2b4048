"""The zenoh payloads of one bridge, built from its `BridgeView` (pure: no zenoh, no clock).

`Snapshotter.snapshot(view, now, ...)` returns the five messages of `gcs_bridge/<vehicle>/{state,
setpoint, wrench, actuators, status}` for one publish; all five carry the same ``seq`` (one per
snapshot), so a consumer can join them. `config_document(core, name)` is the config queryable's answer.

What each field is taken from: ``time_usec`` the last telemetry's time (0 before any); ν the last
telemetry; η position the last position the vehicle sent (NaN until one, see `ZenohLink.observe_vehicle`)
and the attitude of the last telemetry; ν_d ``view.nu_d``; the wrench and thruster forces the last
control step while armed with live telemetry, else zeros (the core sends zero thrust then);
commands the channels last sent (``view.channels`` at each thruster's ESC index).
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.core.arbitration import SetpointArbiter
from gcs_bridge.core.bridge import BridgeCore
from gcs_bridge.core.vehicle_state import Mode, SetpointStream, TelemetryLink
from gcs_bridge.core.view import BridgeView
from gcs_bridge.model import VehicleParams
from protocols import zenoh_schema as zs

_MODES = {Mode.MANUAL: zs.Mode.MANUAL, Mode.POSITION: zs.Mode.POSITION, Mode.OFFBOARD: zs.Mode.OFFBOARD,
          Mode.HOLD: zs.Mode.HOLD}
_CONTROLLERS = {"transformed": zs.Controller.TRANSFORMED, "classical": zs.Controller.CLASSICAL}
_NAN6: zs.Vec6 = (math.nan,) * 6
_ZERO6: zs.Vec6 = (0.0,) * 6
_NAN = math.nan


def euler_zyx_from_rotation(R: NDArray[np.float64]) -> tuple[float, float, float]:
    """ZYX Euler angles (φ, θ, ψ) of R_NB = Rz(ψ) Ry(θ) Rx(φ) (Fossen eq. 2.18); θ clipped at ±π/2."""
    r = R.tolist()
    return (math.atan2(r[2][1], r[2][2]), math.asin(max(-1.0, min(1.0, -r[2][0]))), math.atan2(r[1][0], r[0][0]))


def quaternion_from_rotation(R: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z), w ≥ 0, of a rotation matrix (Shepperd's method)."""
    (a, b, c), (d, e, f), (g, h, i) = R.tolist()
    trace = a + e + i
    if trace > 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = (0.25 * s, (h - f) / s, (c - g) / s, (d - b) / s)
    elif a > e and a > i:
        s = 2.0 * math.sqrt(1.0 + a - e - i)
        q = ((h - f) / s, 0.25 * s, (b + d) / s, (c + g) / s)
    elif e > i:
        s = 2.0 * math.sqrt(1.0 + e - a - i)
        q = ((c - g) / s, (b + d) / s, 0.25 * s, (f + h) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + i - a - e)
        q = ((d - b) / s, (c + g) / s, (f + h) / s, 0.25 * s)
    return q if q[0] >= 0 else (-q[0], -q[1], -q[2], -q[3])


@dataclass(frozen=True, slots=True)
class Snapshot:
    """The five payloads of one publish, decoded (for tests and tools; publishing uses the bytes)."""

    state: zs.State
    setpoint: zs.Setpoint
    wrench: zs.Wrench
    actuators: zs.Actuators
    status: zs.Status


class Snapshotter:
    """Builds the payloads of one core; keeps the snapshot sequence number."""

    def __init__(self, params: VehicleParams) -> None:
        self.dof_indices = tuple(params.dof_indices)
        self.full = len(self.dof_indices) == 6
        self.dof_mask = sum(1 << i for i in self.dof_indices)
        self.esc_indices = [t.esc_index for t in params.thrusters]
        self.n_thrusters = len(self.esc_indices)
        if self.n_thrusters > zs.MAX_THRUSTERS:
            raise ValueError(f"{params.path}: {self.n_thrusters} thrusters; the zenoh schema carries at most "
                             f"{zs.MAX_THRUSTERS}")
        self._counters = operator.attrgetter(*zs.COUNTER_NAMES)
        self._healthy: NDArray[np.bool_] | None = None
        self._failed = 0
        self.seq = 0

    def _full(self, reduced: NDArray[np.float64], fill: float = _NAN) -> zs.Vec6:
        """A reduced-DOF vector on the six axes, ``fill`` where the vehicle has no DOF."""
        values: list[float] = reduced.tolist()
        if not self.full:
            out = [fill] * 6
            for i, v in zip(self.dof_indices, values, strict=True):
                out[i] = v
            values = out
        u, v, w, p, q, r = values
        return (u, v, w, p, q, r)

    @staticmethod
    def _mask(flags: NDArray[np.bool_]) -> int:
        return sum(1 << i for i, f in enumerate(flags.tolist()) if f)

    def encoded(self, view: BridgeView, now: float, arbiter: SetpointArbiter | None = None,
                position_m_N: tuple[float, float, float] | None = None,
                signing_counters: tuple[int, int, int] = (0, 0, 0),
                can_counters: tuple[int, ...] = (0, 0, 0, 0, 0),
                zenoh_commands: tuple[int, ...] = (0, 0, 0, 0),
                last_rejection: str = "") -> tuple[bytes, bytes, bytes, bytes, bytes]:
        """The five payloads (BRIDGE_TOPICS order: state, setpoint, wrench, actuators, status) of
        ``view`` at ``now`` (the shell's clock, as given to the core), encoded. ``can_counters``: the
        DroneCAN output's counters (``zenoh_schema.CAN_COUNTER_NAMES`` order), kept by the shell.
        ``zenoh_commands``/``last_rejection``: what became of the zenoh commands
        (``ZENOH_COMMAND_COUNTER_NAMES`` order) and why the last one was refused, kept by the zenoh link."""
        seq = self.seq
        self.seq = (seq + 1) & 0xFFFFFFFF
        tel = view.telemetry
        lost = view.state.telemetry is TelemetryLink.LOST
        mask = self.dof_mask
        time_usec = tel.time_usec if tel is not None else 0
        # --- state
        if tel is not None:
            R = tel.R_NB
            nu = self._full(tel.nu)
            euler = euler_zyx_from_rotation(R)
            q = quaternion_from_rotation(R)
        else:
            nu, euler, q = _NAN6, (_NAN,) * 3, (_NAN,) * 4
        pos = position_m_N if position_m_N is not None else (_NAN, _NAN, _NAN)
        state = zs.pack_state(seq, time_usec, mask, nu, (*pos, *euler), q)
        # --- setpoint
        setpoint_s = view.setpoint_received_s
        stream_lost = view.state.setpoint_lost
        if arbiter is not None:
            source, source_id = arbiter.active(now)
        else:
            source = zs.SetpointSource.OTHER if view.state.setpoint is SetpointStream.LIVE else zs.SetpointSource.NONE
            source_id = ""
        setpoint = zs.pack_setpoint(seq, time_usec, mask, source, source_id,
                                    zs.SetpointFlags.STREAM_LOST if stream_lost else 0, self._full(view.nu_d))
        # --- wrench and actuators: what is delivered now
        alloc = view.allocation if view.delivering else None
        if alloc is not None and view.tau_cmd is not None:
            wrench = zs.pack_wrench(seq, time_usec, mask, self._full(view.tau_cmd, 0.0),
                                    self._full(alloc.wrench_achieved, 0.0), self._full(alloc.wrench_unallocated, 0.0))
        else:
            wrench = zs.pack_wrench(seq, time_usec, mask, _ZERO6, _ZERO6, _ZERO6)
        n = self.n_thrusters
        channels = view.channels.tolist()
        commands = [channels[i] for i in self.esc_indices]
        if alloc is not None and alloc.forces_N.shape == (n,):
            forces = alloc.forces_N.tolist()
            saturated = self._mask(alloc.saturated)
        else:
            forces, saturated = [0.0] * n, 0
        healthy = view.healthy
        if healthy is not self._healthy:           # the core replaces the array on a change
            self._healthy, self._failed = healthy, self._mask(~healthy)
        failed = self._failed
        actuators = zs.pack_actuators(seq, time_usec, commands, forces, saturated, failed)
        # --- status
        failsafe = 0
        if tel is None:
            failsafe |= zs.Failsafe.NO_TELEMETRY_YET
        if lost:
            failsafe |= zs.Failsafe.TELEMETRY_LOST
        if stream_lost:
            failsafe |= zs.Failsafe.SETPOINT_LOST
        if failed:
            failsafe |= zs.Failsafe.THRUSTER_FAILED
            if view.unreachable_dofs:
                failsafe |= zs.Failsafe.DOF_UNREACHABLE
        link = zs.LinkFlags.VEHICLE if tel is not None and not lost else 0
        if arbiter is not None:
            link |= zs.LinkFlags.MAVLINK_SETPOINTS if arbiter.mavlink_alive(now) else 0
            link |= zs.LinkFlags.ZENOH_SETPOINTS if arbiter.zenoh_alive(now) else 0
        status = zs.pack_status(
            seq, time_usec, view.armed, _MODES[view.state.mode], failsafe, link, source,
            _CONTROLLERS.get(view.settings.controller, zs.Controller.TRANSFORMED), n, failed,
            now - tel.received_s if tel is not None else _NAN,
            now - setpoint_s if setpoint_s is not None else _NAN,
            self._counters(view.counters), signing_counters, can_counters, zenoh_commands, last_rejection)
        return state, setpoint, wrench, actuators, status

    def snapshot(self, view: BridgeView, now: float, arbiter: SetpointArbiter | None = None,
                 position_m_N: tuple[float, float, float] | None = None) -> Snapshot:
        """`encoded`, decoded: what a subscriber will see."""
        state, setpoint, wrench, actuators, status = (zs.decode(b) for b in
                                                      self.encoded(view, now, arbiter, position_m_N))
        assert isinstance(state, zs.State) and isinstance(setpoint, zs.Setpoint) and isinstance(wrench, zs.Wrench)
        assert isinstance(actuators, zs.Actuators) and isinstance(status, zs.Status)
        return Snapshot(state, setpoint, wrench, actuators, status)


def config_document(core: BridgeCore, vehicle_name: str) -> dict[str, Any]:
    """What `gcs_bridge/<vehicle>/config` answers: vehicle file, gains, limits, timeouts, parameters."""
    params, s = core.params, core.settings
    dofs = list(core.dofs)

    def per_dof(values: NDArray[np.float64]) -> dict[str, float]:
        return dict(zip(dofs, (float(v) for v in values), strict=True))

    return {
        "vehicle": vehicle_name,
        "vehicle_file": str(params.path),
        "vehicle_file_name": params.name,
        "kind": params.kind,
        "dofs": dofs,
        "payload_schema_version": zs.SCHEMA_VERSION,
        "system_id": core.config.system_id,
        "controller": s.controller,
        "gains": {law: {key: per_dof(values) for key, values in g.items()} for law, g in s.gains.items()},
        "max_twist": per_dof(s.max_twist),
        "setpoint_timeout_s": s.setpoint_timeout_s,
        "setpoint_ramp_s": s.setpoint_ramp_s,
        "telemetry_timeout_s": s.telemetry_timeout_s,
        "anti_windup": s.anti_windup,
        "thrusters": [{"name": t.name, "esc_index": t.esc_index, "direction": t.direction} for t in params.thrusters],
        "parameters": dict(core.parameters.table.items()),
    }


__all__ = ["Snapshot", "Snapshotter", "config_document", "euler_zyx_from_rotation", "quaternion_from_rotation"]
