"""The PARAM microservice (pure): the bridge's parameters — controller gains per DOF for both laws, the
controller choice, limits, timeouts, thrusters declared failed — validated, answered and applied by
rebuilding the controllers (`ParameterService`, the only place the bridge's controllers are built).

Names are ≤ 16 characters (PARAM_VALUE.param_id): ``TR_KD_U`` = transformed law's k_D for u,
``CL_LAM_R`` = classical Λ for r, ``MAX_U`` = setpoint limit for u, ``CTL_TYPE`` 0 = transformed,
1 = classical. All are sent as MAV_MavParamType.REAL32. The ArduSub personality adds the ArduSub
parameters that mean the same here: FRAME_CONFIG (read-only, the vehicle file's ``ardusub_frame``),
FS_PILOT_INPUT and FS_PILOT_TIMEOUT (the pilot's MANUAL_CONTROL stream: its timeout and what its loss
does — 0 and 1 ramp to zero twist, 1 with a warning, 2 disarms).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.control import Gains, VelocityController
from gcs_bridge.core.assembly import check_gains, make_controller
from gcs_bridge.core.personality import LOSS_ACTION_HOLD, LOSS_ACTION_STOP, Personality
from gcs_bridge.model import DOF_NAMES, VehicleModel, VehicleParams
from gcs_bridge.model.vehicle_file import ARDUSUB_FRAMES, GainSet
from protocols.mavlink import events as ev
from protocols.mavlink.enums import MavParamType

Array = NDArray[np.float64]
GainArrays = dict[str, Array]     # {"k_D", "k_I", "Lambda"} -> (n,)
CONTROLLER_CODES = {"transformed": 0, "classical": 1}
#: FS_PILOT_INPUT (ArduSub): what a lost MANUAL_CONTROL stream does after its ramp to zero twist
PILOT_LOSS_SILENT, PILOT_LOSS_WARN, PILOT_LOSS_DISARM = 0, 1, 2
GAIN_KEYS = (("KD", "k_D"), ("KI", "k_I"), ("LAM", "Lambda"))
LAW_PREFIX = {"transformed": "TR", "classical": "CL"}


@dataclass(frozen=True, slots=True)
class ParamSpec:
    name: str
    minimum: float
    maximum: float
    integer: bool = False
    description: str = ""
    read_only: bool = False

    def check(self, value: float) -> str | None:
        """None if ``value`` is acceptable, else the reason (one phrase)."""
        if self.read_only:
            return f"read-only ({self.description})"
        if not math.isfinite(value):
            return "not a finite number"
        if self.integer and value != round(value):
            return "must be an integer"
        if not self.minimum <= value <= self.maximum:
            return f"out of range [{self.minimum:g}, {self.maximum:g}]"
        return None


@dataclass(frozen=True, slots=True)
class Settings:
    """Everything the parameters control, as plain values the core reads each step."""

    controller: str                       # "transformed" | "classical"
    gains: dict[str, GainArrays]          # law -> {"k_D","k_I","Lambda"} -> (n,)
    max_twist: Array                      # (n,)
    setpoint_timeout_s: float
    setpoint_ramp_s: float
    telemetry_timeout_s: float
    anti_windup: bool
    failed_thrusters: int = 0             # bitmask by thruster index (vehicle-file order): declared failed
    setpoint_loss_action: int = LOSS_ACTION_HOLD
    pilot_timeout_s: float | None = None  # the MANUAL_CONTROL stream's own timeout (ArduSub); None: setpoint's
    pilot_loss_action: int | None = None  # FS_PILOT_INPUT (ArduSub); None: as the setpoint stream
    frame_config: int | None = None       # ArduSub FRAME_CONFIG (read-only); None: not an ArduSub parameter set


class ParameterTable:
    """Ordered parameter list over a `Settings`; ``set`` validates and returns the new Settings.

    ``validate_gains(law, k_D, k_I, Lambda)`` (given by the caller) may veto a gain change with a reason,
    e.g. the paper's k_D* > 0 condition.
    """

    def __init__(self, settings: Settings, dofs: tuple[str, ...],
                 validate_gains: Callable[[str, GainArrays], str | None], n_thrusters: int = 0) -> None:
        self.settings = settings
        self.dofs = dofs
        self._validate_gains = validate_gains
        specs = [ParamSpec("CTL_TYPE", 0, 1, True, "0 transformed law (paper), 1 classical")]
        for law in settings.gains:
            for short, _ in GAIN_KEYS:
                for dof in dofs:
                    specs.append(ParamSpec(f"{LAW_PREFIX[law]}_{short}_{dof.upper()}", 1e-6, 1e6))
        specs += [ParamSpec(f"MAX_{dof.upper()}", 1e-3, 100.0, description="setpoint limit, m/s or rad/s")
                  for dof in dofs]
        specs += [ParamSpec("SP_TIMEOUT", 0.05, 10.0, description="setpoint stream timeout, s"),
                  ParamSpec("SP_RAMP", 0.0, 10.0, description="ramp of ν_d to zero after it, s"),
                  ParamSpec("TLM_TIMEOUT", 0.02, 5.0, description="telemetry timeout -> zero thrust, s"),
                  ParamSpec("AW_ENABLE", 0, 1, True, "1 conditional anti-windup, 0 off"),
                  ParamSpec("SP_LOSS_ACT", LOSS_ACTION_HOLD, LOSS_ACTION_STOP, True,
                            "after a lost offboard stream's ramp: 0 hold, 1 disarm, 2 stop in the mode")]
        if settings.frame_config is not None:
            specs.append(ParamSpec("FRAME_CONFIG", 0, len(ARDUSUB_FRAMES) - 1, True,
                                   "the vehicle file's ardusub_frame", read_only=True))
        if settings.pilot_loss_action is not None:
            specs.append(ParamSpec("FS_PILOT_INPUT", PILOT_LOSS_SILENT, PILOT_LOSS_DISARM, True,
                                   "pilot input lost: 0 and 1 zero twist (1 warns), 2 disarm"))
        if settings.pilot_timeout_s is not None:
            specs.append(ParamSpec("FS_PILOT_TIMEOUT", 0.1, 3.0, description="pilot input timeout, s"))
        if n_thrusters:
            specs.append(ParamSpec("THR_FAILED", 0, 2 ** n_thrusters - 1, True,
                                   "bitmask of thrusters declared failed (vehicle-file order)"))
        self.specs = specs
        self._index = {s.name: i for i, s in enumerate(specs)}

    def __len__(self) -> int:
        return len(self.specs)

    def index_of(self, name: str) -> int | None:
        return self._index.get(name)

    def value(self, name: str) -> float:
        s = self.settings
        if name == "CTL_TYPE":
            return float(CONTROLLER_CODES[s.controller])
        if name == "SP_TIMEOUT":
            return s.setpoint_timeout_s
        if name == "SP_RAMP":
            return s.setpoint_ramp_s
        if name == "TLM_TIMEOUT":
            return s.telemetry_timeout_s
        if name == "AW_ENABLE":
            return 1.0 if s.anti_windup else 0.0
        if name == "SP_LOSS_ACT":
            return float(s.setpoint_loss_action)
        if name == "THR_FAILED":
            return float(s.failed_thrusters)
        if name == "FRAME_CONFIG":
            return float(s.frame_config or 0)
        if name == "FS_PILOT_INPUT":
            return float(s.pilot_loss_action or 0)
        if name == "FS_PILOT_TIMEOUT":
            return float(s.pilot_timeout_s or 0.0)
        if name.startswith("MAX_"):
            return float(s.max_twist[self.dofs.index(name[4:].lower())])
        prefix, short, dof = name.split("_")
        law = next(k for k, v in LAW_PREFIX.items() if v == prefix)
        key = dict(GAIN_KEYS)[short]
        return float(s.gains[law][key][self.dofs.index(dof.lower())])

    def items(self) -> list[tuple[str, float]]:
        return [(spec.name, self.value(spec.name)) for spec in self.specs]

    def set(self, name: str, value: float) -> str | None:
        """Apply one change. Returns None on success, else the reason it was refused (nothing changes)."""
        i = self._index.get(name)
        if i is None:
            return "no such parameter"
        reason = self.specs[i].check(value)
        if reason:
            return reason
        s = self.settings
        changes: dict[str, Any] = {}
        if name == "CTL_TYPE":
            law = next(k for k, v in CONTROLLER_CODES.items() if v == int(value))
            if law not in s.gains:
                return f"the vehicle file gives no {law} gains"
            changes["controller"] = law
        elif name == "SP_TIMEOUT":
            changes["setpoint_timeout_s"] = value
        elif name == "SP_RAMP":
            changes["setpoint_ramp_s"] = value
        elif name == "TLM_TIMEOUT":
            changes["telemetry_timeout_s"] = value
        elif name == "AW_ENABLE":
            changes["anti_windup"] = bool(int(value))
        elif name == "SP_LOSS_ACT":
            changes["setpoint_loss_action"] = int(value)
        elif name == "THR_FAILED":
            changes["failed_thrusters"] = int(value)
        elif name == "FS_PILOT_INPUT":
            changes["pilot_loss_action"] = int(value)
        elif name == "FS_PILOT_TIMEOUT":
            changes["pilot_timeout_s"] = value
        elif name.startswith("MAX_"):
            twist = s.max_twist.copy()
            twist[self.dofs.index(name[4:].lower())] = value
            changes["max_twist"] = twist
        else:
            prefix, short, dof = name.split("_")
            law = next(k for k, v in LAW_PREFIX.items() if v == prefix)
            gains = {k: v.copy() for k, v in s.gains[law].items()}
            gains[dict(GAIN_KEYS)[short]][self.dofs.index(dof.lower())] = value
            veto = self._validate_gains(law, gains)
            if veto:
                return veto
            changes["gains"] = {**s.gains, law: gains}
        self.settings = replace(s, **changes)
        return None


def dof_names(indices: tuple[int, ...]) -> tuple[str, ...]:
    return tuple(DOF_NAMES[i] for i in indices)


@dataclass(frozen=True, slots=True)
class ParamChange:
    """The outcome of one PARAM_SET: the echo (the value now in force), or why it was refused."""

    echo: ev.ParamValue | None
    refused: str | None = None
    controller_changed: bool = False      # another law is in control: its integral state starts at zero
    failed_thrusters: int | None = None   # THR_FAILED was set to this mask


class ParameterService:
    """The parameter table of one vehicle and the controllers built from it."""

    def __init__(self, params: VehicleParams, model: VehicleModel, personality: Personality, *,
                 setpoint_timeout_s: float | None, telemetry_timeout_s: float, n_thrusters: int) -> None:
        self.params = params
        self.model = model
        ardusub = personality.family == "ArduSub"
        settings = Settings(
            controller=params.controller_default,
            gains={k: {"k_D": g.k_D.copy(), "k_I": g.k_I.copy(), "Lambda": g.Lambda.copy()}
                   for k, g in params.gains.items()},
            max_twist=params.max_twist.copy(),
            setpoint_timeout_s=setpoint_timeout_s or personality.setpoint_timeout_s,
            setpoint_ramp_s=1.0,
            telemetry_timeout_s=telemetry_timeout_s,
            anti_windup=params.anti_windup == "conditional",
            setpoint_loss_action=personality.loss_action,
            # ArduSub's defaults: FS_PILOT_INPUT 1 (warn), FS_PILOT_TIMEOUT 3 s
            pilot_timeout_s=3.0 if ardusub else None,
            pilot_loss_action=PILOT_LOSS_WARN if ardusub else None,
            frame_config=ARDUSUB_FRAMES.index(params.ardusub_frame) if ardusub else None,
        )
        self.table = ParameterTable(settings, params.dofs, self._veto_gains, n_thrusters=n_thrusters)
        self.controllers: dict[str, VelocityController] = {}
        self._build_controllers()

    @property
    def settings(self) -> Settings:
        return self.table.settings

    @property
    def controller(self) -> VelocityController:
        return self.controllers[self.settings.controller]

    def _build_controllers(self) -> None:
        s = self.settings
        anti_windup = "conditional" if s.anti_windup else "none"
        self.controllers = {law: make_controller(law, self.model, Gains(g["k_D"], g["k_I"], g["Lambda"]),
                                                 self.params, anti_windup)
                            for law, g in s.gains.items()}

    def _veto_gains(self, law: str, gains: GainArrays) -> str | None:
        """The gains must make a valid law and satisfy the paper's k_D* > 0 condition (eq. 22)."""
        try:
            Gains(gains["k_D"], gains["k_I"], gains["Lambda"])
            probe = replace(self.params, gains={**self.params.gains,
                                                law: GainSet(gains["k_D"], gains["k_I"], gains["Lambda"])})
            check_gains(probe, self.model)
        except ValueError as exc:
            return str(exc).split(": ")[-1]
        return None

    def value(self, index: int) -> ev.ParamValue:
        name, value = self.table.items()[index]
        return ev.ParamValue(param_id=name, value=value, param_type=MavParamType.REAL32,
                             param_count=len(self.table), param_index=index)

    def request_list(self) -> list[ev.ParamValue]:
        return [self.value(i) for i in range(len(self.table))]

    def request_read(self, event: ev.ParamRequestRead) -> list[ev.ParamValue]:
        index = event.param_index if event.param_index >= 0 else self.table.index_of(event.param_id)
        if index is None or not 0 <= index < len(self.table):
            return []
        return [self.value(index)]

    def set(self, event: ev.ParamSet) -> ParamChange:
        index = self.table.index_of(event.param_id)
        if index is None:
            return ParamChange(None, refused="no such parameter")
        before = self.settings.controller
        reason = self.table.set(event.param_id, float(event.value))
        if reason is None:
            self._build_controllers()
        failed = self.settings.failed_thrusters if event.param_id == "THR_FAILED" and reason is None else None
        return ParamChange(self.value(index), refused=reason,
                           controller_changed=self.settings.controller != before, failed_thrusters=failed)
