"""The bridge's MAVLink parameters: controller gains per DOF for both laws, the controller choice,
limits and timeouts — validated, and applied by rebuilding the affected pieces (pure).

Names are ≤ 16 characters (PARAM_VALUE.param_id): ``TR_KD_U`` = transformed law's k_D for u,
``CL_LAM_R`` = classical Λ for r, ``MAX_U`` = setpoint limit for u, ``CTL_TYPE`` 0 = transformed,
1 = classical. All are sent as MAV_PARAM_TYPE_REAL32.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gcs_bridge.model import DOF_NAMES

PARAM_TYPE_REAL32 = 9
CONTROLLER_CODES = {"transformed": 0, "classical": 1}
GAIN_KEYS = (("KD", "k_D"), ("KI", "k_I"), ("LAM", "Lambda"))
LAW_PREFIX = {"transformed": "TR", "classical": "CL"}


@dataclass(frozen=True, slots=True)
class ParamSpec:
    name: str
    minimum: float
    maximum: float
    integer: bool = False
    description: str = ""

    def check(self, value: float) -> str | None:
        """None if ``value`` is acceptable, else the reason (one phrase)."""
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
    gains: dict[str, dict[str, np.ndarray]]  # law -> {"k_D","k_I","Lambda"} -> (n,)
    max_twist: np.ndarray                 # (n,)
    setpoint_timeout_s: float
    setpoint_ramp_s: float
    telemetry_timeout_s: float
    anti_windup: bool
    failed_thrusters: int = 0             # bitmask by thruster index (vehicle-file order): declared failed


class ParameterTable:
    """Ordered parameter list over a `Settings`; ``set`` validates and returns the new Settings.

    ``validate_gains(law, k_D, k_I, Lambda)`` (given by the caller) may veto a gain change with a reason,
    e.g. the paper's k_D* > 0 condition.
    """

    def __init__(self, settings: Settings, dofs: tuple[str, ...],
                 validate_gains: Callable[[str, dict[str, np.ndarray]], str | None], n_thrusters: int = 0) -> None:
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
                  ParamSpec("AW_ENABLE", 0, 1, True, "1 conditional anti-windup, 0 off")]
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
        if name == "THR_FAILED":
            return float(s.failed_thrusters)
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
        changes: dict[str, object] = {}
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
        elif name == "THR_FAILED":
            changes["failed_thrusters"] = int(value)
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
        from dataclasses import replace

        self.settings = replace(s, **changes)  # type: ignore[arg-type]
        return None


def dof_names(indices: tuple[int, ...]) -> tuple[str, ...]:
    return tuple(DOF_NAMES[i] for i in indices)
