"""Thruster commands ⇄ esc.RawCommand values: which array slot drives which thruster, and the scale.

The bridge's normalised command of a thruster is u ∈ [-1, 1] (the inverse thrust curve's output; the
vehicle file's ``direction`` sign already applied). RawCommand slot ``esc_index`` carries it as int14:

* reversible ESC: ``round(8191·u)`` (ArduPilot with CAN_Dx_UC_ESC_RV, PX4 reversible outputs);
* unidirectional ESC: ``round(8191·u)`` with u clamped at 0 (the DSDL: "ESCs which do not allow reverse
  rotation shall clamp negative commands to zero").

An ESC turns the value back with ``raw / 8191`` (Sapog), so the round trip is exact to 1/8191.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from protocols.dronecan.messages import INT14_MAX, RAW_COMMAND_MAX_ESCS


def raw_from_normalised(u: float, reversible: bool = True) -> int:
    """int14 RawCommand value of a normalised command; NaN/±Inf give 0 (stop)."""
    if not math.isfinite(u):
        return 0
    low = -1.0 if reversible else 0.0
    return round(INT14_MAX * min(max(u, low), 1.0))


def normalised_from_raw(raw: int) -> float:
    """What an ESC makes of a RawCommand value: raw / 8191, clamped to [-1, 1] (-8192 -> -1)."""
    return max(-1.0, min(1.0, raw / INT14_MAX))


def raw_command_values(commands: Sequence[float], n_esc: int,
                       reversible: bool | Sequence[bool] = True) -> tuple[int, ...]:
    """The RawCommand array for ESC slots 0..n_esc-1 from per-slot normalised commands (e.g. the
    bridge's 16 channels); ``reversible`` per slot or for all."""
    if not 1 <= n_esc <= RAW_COMMAND_MAX_ESCS or n_esc > len(commands):
        raise ValueError(f"n_esc must be 1..{min(RAW_COMMAND_MAX_ESCS, len(commands))}, got {n_esc}")
    rev = [reversible] * n_esc if isinstance(reversible, bool) else list(reversible)
    if len(rev) < n_esc:
        raise ValueError(f"reversible has {len(rev)} entries for {n_esc} ESCs")
    return tuple(raw_from_normalised(float(commands[i]), rev[i]) for i in range(n_esc))


def slots_from_thrusters(u_thrusters: Sequence[float], esc_index: Sequence[int], direction: Sequence[int],
                         n_slots: int | None = None) -> list[float]:
    """Per-slot normalised commands from per-thruster ones: slot ``esc_index[i]`` gets
    ``direction[i] · u_thrusters[i]``; slots no thruster uses stay 0."""
    if not len(u_thrusters) == len(esc_index) == len(direction):
        raise ValueError("u_thrusters, esc_index and direction must have the same length")
    n = n_slots if n_slots is not None else (max(esc_index) + 1 if esc_index else 0)
    if len(set(esc_index)) != len(esc_index) or any(not 0 <= k < n for k in esc_index):
        raise ValueError(f"esc_index must be distinct slots in 0..{n - 1}, got {list(esc_index)}")
    slots = [0.0] * n
    for u, k, d in zip(u_thrusters, esc_index, direction, strict=True):
        slots[k] = float(d) * float(u)
    return slots


def thrusters_from_slots(slots: Sequence[float], esc_index: Sequence[int], direction: Sequence[int]) -> list[float]:
    """The inverse of :func:`slots_from_thrusters` (what each thruster gets from the slot array)."""
    return [float(d) * (float(slots[k]) if k < len(slots) else 0.0)
            for k, d in zip(esc_index, direction, strict=True)]
