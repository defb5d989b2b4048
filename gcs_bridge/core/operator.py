"""One operator in control (pure): MAVLink's operator-control microservice in single-owner mode
(development.xml: MAV_CMD_REQUEST_OPERATOR_CONTROL, CONTROL_STATUS, MAV_RESULT_NOT_IN_CONTROL).

Without any request, the first ground station that arms the vehicle or sets its mode owns control. Only
the owner (and components of the vehicle's own system) may then send what changes the vehicle's state —
setpoints, MANUAL_CONTROL, arming and mode commands, PARAM_SET; the others are refused (commands with
NOT_IN_CONTROL, streams dropped and counted). Telemetry requests stay open to every station.

A station asks for control with MAV_CMD_REQUEST_OPERATOR_CONTROL (param 1 = 1, param 2 = whether later
requests from others are granted at once): it gets it when nobody owns the vehicle or the owner allowed
takeover (ACCEPTED), else the request FAILS and the owner is told of it by the same command, as the spec
says. Param 1 = 0 releases. Control is released on disarm, and when the owner's HEARTBEAT has been silent
for ``loss_timeout_s`` — the GCS-loss failsafe, which the bridge turns into HOLD, then disarm.
"""

from __future__ import annotations

from dataclasses import dataclass

from protocols.mavlink import events as ev
from protocols.mavlink.enums import GcsControlStatusFlags, MavCmd, MavResult

#: a GCS silent this long has lost the link (MAVSDK and QGC send their HEARTBEAT at 1 Hz)
GCS_LOSS_TIMEOUT_S = 3.0
#: the spec's default wait for an owner to answer a takeover request, s (param 3, 3..60)
DEFAULT_REQUEST_TIMEOUT_S = 10.0


@dataclass(frozen=True, slots=True)
class Owner:
    system_id: int
    takeover_allowed: bool
    heard_s: float          # the owner's last HEARTBEAT (or the moment it took control)


@dataclass(frozen=True, slots=True)
class RequestOutcome:
    result: MavResult
    notify_owner: ev.CommandLong | None = None   # the request forwarded to the owner, when it must decide
    changed: bool = False                        # the owner or the takeover flag changed


class OperatorControl:
    """Who controls the vehicle; the vehicle's own system id always may."""

    __slots__ = ("loss_timeout_s", "own_system_id", "owner")

    def __init__(self, own_system_id: int, loss_timeout_s: float = GCS_LOSS_TIMEOUT_S) -> None:
        self.own_system_id = own_system_id
        self.loss_timeout_s = loss_timeout_s
        self.owner: Owner | None = None

    def allows(self, system_id: int) -> bool:
        return self.owner is None or system_id in (self.owner.system_id, self.own_system_id)

    def claim(self, system_id: int, now: float) -> bool:
        """Implicit ownership: the first station that arms or sets the mode. True if it took control."""
        if self.owner is not None or system_id == self.own_system_id:
            return False
        self.owner = Owner(system_id, takeover_allowed=False, heard_s=now)
        return True

    def heard(self, system_id: int, now: float) -> None:
        if self.owner is not None and self.owner.system_id == system_id:
            self.owner = Owner(system_id, self.owner.takeover_allowed, now)

    def request(self, system_id: int, params: tuple[float, ...], now: float) -> RequestOutcome:
        """MAV_CMD_REQUEST_OPERATOR_CONTROL from ``system_id`` with params 1..7."""
        action, allow_takeover = params[0], params[1] == 1.0
        owner = self.owner
        if action == 0.0:                                   # release
            if owner is None or owner.system_id != system_id:
                return RequestOutcome(MavResult.NOT_IN_CONTROL)
            self.owner = None
            return RequestOutcome(MavResult.ACCEPTED, changed=True)
        if action != 1.0:
            return RequestOutcome(MavResult.DENIED)
        if owner is None or owner.system_id == system_id or owner.takeover_allowed:
            changed = owner is None or owner != Owner(system_id, allow_takeover, owner.heard_s)
            self.owner = Owner(system_id, allow_takeover, now)
            return RequestOutcome(MavResult.ACCEPTED, changed=changed)
        timeout = params[2] if 3.0 <= params[2] <= 60.0 else DEFAULT_REQUEST_TIMEOUT_S
        notify = ev.CommandLong(command=MavCmd.REQUEST_OPERATOR_CONTROL,
                                params=(1.0, 0.0, timeout, float(system_id), 0.0, 0.0, 0.0),
                                target_system=owner.system_id, target_component=0)
        return RequestOutcome(MavResult.FAILED, notify_owner=notify)

    def release(self) -> bool:
        """Control ends (disarm): True if someone had it."""
        had = self.owner is not None
        self.owner = None
        return had

    def owner_lost(self, now: float) -> bool:
        """Whether the owner's heartbeat has been silent for longer than the loss timeout."""
        return self.owner is not None and now - self.owner.heard_s > self.loss_timeout_s

    def status(self) -> ev.ControlStatus:
        owner = self.owner
        flags = GcsControlStatusFlags.SYSTEM_MANAGER
        if owner is None or owner.takeover_allowed:
            flags |= GcsControlStatusFlags.TAKEOVER_ALLOWED
        return ev.ControlStatus(flags=int(flags), gcs_main=owner.system_id if owner else 0)


__all__ = ["DEFAULT_REQUEST_TIMEOUT_S", "GCS_LOSS_TIMEOUT_S", "OperatorControl", "Owner", "RequestOutcome"]
