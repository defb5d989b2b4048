"""A frozen snapshot of one bridge for observers — zenoh payloads, the step log, the service, tests —
so that nothing outside the core reads its internals. Arrays in a view are never written afterwards
(the core replaces its arrays, it does not mutate them) and are shared, not copied.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.allocation.allocator import AllocationResult
from gcs_bridge.core.parameters import Settings
from gcs_bridge.core.telemetry import TelemetrySample
from gcs_bridge.core.vehicle_state import VehicleState

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


@dataclass(slots=True)
class Counters:
    """What the core dropped, clamped, refused or did, since start (a view holds a copy)."""

    setpoints_accepted: int = 0
    setpoints_rejected: int = 0
    setpoints_clamped: int = 0
    setpoints_ignored_in_mode: int = 0   # a setpoint for another mode (offboard ones outside OFFBOARD, …)
    not_in_control: int = 0          # state-changing messages from a GCS that does not control the vehicle
    foreign_target: int = 0
    non_finite_telemetry: int = 0
    control_steps: int = 0
    duplicate_telemetry: int = 0
    commands_zeroed_nonfinite: int = 0
    telemetry_timeouts: int = 0
    setpoint_timeouts: int = 0
    foreign_source: int = 0          # controlling messages from a system not on the GCS allow-list


@dataclass(frozen=True, slots=True, eq=False)
class BridgeView:
    """The bridge as of its last call.

    ``telemetry``: the last sample (None before any). ``nu_d``: ν_d of the last control period
    (controlled DOFs). ``tau_cmd`` / ``tau_achieved`` / ``allocation``: the last *armed* control step
    (None before one). ``channels``: the actuator channels last sent (HIL_CHANNELS,), zero while
    disarmed. ``setpoint_received_s``: arrival of the last setpoint on the shell's clock (None before
    any). ``twist_setpoint_B``: the setpoint as merged so far, before the next control period
    selects and ramps it. ``healthy``: per thruster (vehicle-file order); ``unreachable_dofs``: reduced-DOF indices the
    healthy thrusters cannot produce.
    """

    state: VehicleState
    settings: Settings
    counters: Counters
    telemetry: TelemetrySample | None
    nu_d: Array
    tau_cmd: Array | None
    tau_achieved: Array | None
    allocation: AllocationResult | None
    channels: Array
    setpoint_received_s: float | None
    twist_setpoint_B: Array     # (6,) the commanded body twist [u v w p q r] (zero while the stream is lost)
    healthy: BoolArray
    unreachable_dofs: tuple[int, ...]
    integral_z: Array           # the controller's integral state z = ∫ ν̃ dt (eq. 12), controlled DOFs
    operator_system_id: int     # the GCS in control (operator-control microservice), 0 = nobody

    @property
    def armed(self) -> bool:
        return self.state.armed

    @property
    def delivering(self) -> bool:
        """Armed with live telemetry: the last control step is what the thrusters are doing."""
        return self.state.armed and self.state.telemetry_live and self.allocation is not None


__all__ = ["BridgeView", "Counters"]
