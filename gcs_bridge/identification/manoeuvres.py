"""Identification manoeuvres (pure): a programme of body-twist setpoints, per DOF, sized from the
vehicle file's limits.

Each DOF in turn flies

* **steps with a static offset**: ±L·v for each level L (v = ``amplitude`` × the DOF's ``max_twist``),
  each held ``hold_s``. Holding several speeds separates linear from quadratic damping (a zero-mean
  signal cannot), and each reversal is a hard acceleration for the added mass. Every +L is followed by
  −L, so the vehicle ends the DOF near the position and attitude it started from;
* **a chirp about an offset**: o ± a·sin(2π(f₀t + (f₁−f₀)t²/2T)), first about +o then about −o, for
  the inertia over a band of frequencies;
* a rest at zero.

Then, for validation on data the estimate has not seen, all DOFs at once: a sum of sines per DOF with
seeded random phases (`validation_s`; the default identification holds out the end of the log, which is
this part). ``validation_only`` flies that part alone: a held-out tracking profile. Time is the
programme's own, from 0 at its start.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.model import DOF_NAMES, VehicleParams

Array = NDArray[np.float64]


class ProgrammeError(ValueError):
    """An excitation programme that cannot be flown (one sentence)."""


@dataclass(frozen=True)
class ExcitationPlan:
    amplitude: float = 0.8                     # fraction of max_twist at the highest step level
    levels: tuple[float, ...] = (0.35, 0.7, 1.0)
    hold_s: float = 2.5
    chirp_s: float = 8.0
    chirp_hz: tuple[float, float] = (0.1, 1.0)
    chirp_offset: float = 0.55                 # of v
    chirp_amplitude: float = 0.4               # of v
    rest_s: float = 1.0
    validation_s: float = 30.0
    validation_amplitude: float = 0.5          # of v, the peak of each DOF's sum of sines
    seed: int = 0
    dofs: tuple[str, ...] | None = None        # None: every controlled DOF
    validation_only: bool = False              # only the all-DOF multisine (a held-out tracking profile)

    def __post_init__(self) -> None:
        if not 0 < self.amplitude <= 1:
            raise ProgrammeError(f"amplitude must be in (0, 1] of max_twist, got {self.amplitude:g}")
        if not self.levels or any(not 0 < level <= 1 for level in self.levels):
            raise ProgrammeError(f"step levels must be in (0, 1], got {self.levels}")
        for name in ("hold_s", "chirp_s", "rest_s", "validation_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ProgrammeError(f"{name.removesuffix('_s')} must be >= 0 s, got {value:g}")
        if self.hold_s <= 0:
            raise ProgrammeError("hold must be > 0 s")
        f0, f1 = self.chirp_hz
        if not 0 < f0 <= f1:
            raise ProgrammeError(f"chirp frequencies must satisfy 0 < f0 <= f1, got {f0:g}, {f1:g}")
        if self.chirp_offset + self.chirp_amplitude > 1.0:
            raise ProgrammeError("chirp offset + amplitude must stay within the step amplitude (<= 1)")
        if self.validation_only and self.validation_s <= 0:
            raise ProgrammeError("a validation-only programme needs a validation manoeuvre longer than 0 s")


@dataclass(frozen=True)
class Segment:
    label: str        # "u steps", "u chirp", "validation", ...
    dof: str | None
    start_s: float
    end_s: float


Waveform = Callable[[float], Array]   # local time -> full 6-DOF twist


@dataclass(frozen=True, eq=False)
class Programme:
    segments: tuple[Segment, ...]
    _waveforms: tuple[Waveform, ...] = field(repr=False)

    @property
    def duration_s(self) -> float:
        return self.segments[-1].end_s if self.segments else 0.0

    @property
    def validation_start_s(self) -> float | None:
        return next((s.start_s for s in self.segments if s.label == "validation"), None)

    def twist(self, t_s: float) -> Array:
        """The 6-DOF body twist [u v w p q r] to command at programme time ``t_s`` (zero outside)."""
        for segment, waveform in zip(self.segments, self._waveforms, strict=True):
            if segment.start_s <= t_s < segment.end_s:
                return waveform(t_s - segment.start_s)
        return np.zeros(6)


def _axis(index: int, value: float) -> Array:
    out = np.zeros(6)
    out[index] = value
    return out


def build_programme(params: VehicleParams, plan: ExcitationPlan | None = None) -> Programme:
    """The programme for this vehicle: its controlled DOFs (or ``plan.dofs``) at its ``max_twist``."""
    plan = plan or ExcitationPlan()
    dofs = plan.dofs if plan.dofs is not None else params.dofs
    unknown = [d for d in dofs if d not in params.dofs]
    if unknown:
        raise ProgrammeError(f"{params.name} does not control {unknown[0]} (its DOFs: {' '.join(params.dofs)})")
    segments: list[Segment] = []
    waveforms: list[Waveform] = []
    t = 0.0

    def add(label: str, dof: str | None, length: float, waveform: Waveform) -> None:
        nonlocal t
        if length > 0:
            segments.append(Segment(label, dof, t, t + length))
            waveforms.append(waveform)
            t += length

    for dof in () if plan.validation_only else dofs:
        i = DOF_NAMES.index(dof)
        v = plan.amplitude * float(params.max_twist[params.dofs.index(dof)])
        values = [sign * level * v for level in plan.levels for sign in (1.0, -1.0)]
        hold = plan.hold_s

        def steps(s: float, i: int = i, values: list[float] = values, hold: float = hold) -> Array:
            return _axis(i, values[min(int(s // hold), len(values) - 1)])

        add(f"{dof} steps", dof, hold * len(values), steps)
        f0, f1 = plan.chirp_hz
        half = plan.chirp_s / 2
        offset, amp = plan.chirp_offset * v, plan.chirp_amplitude * v

        def chirp(s: float, i: int = i, half: float = half, offset: float = offset, amp: float = amp,
                  f0: float = f0, f1: float = f1) -> Array:
            local = s % half if half > 0 else 0.0
            phase = 2 * math.pi * (f0 * local + (f1 - f0) * local * local / (2 * half))
            return _axis(i, (offset if s < half else -offset) + amp * math.sin(phase))

        add(f"{dof} chirp", dof, plan.chirp_s, chirp)
        add("rest", None, plan.rest_s, lambda s: np.zeros(6))

    if plan.validation_s > 0:
        rng = np.random.default_rng(plan.seed)
        freqs = np.array([0.07, 0.13, 0.23, 0.37, 0.53])
        phases = rng.uniform(0, 2 * math.pi, (6, len(freqs)))
        peaks = np.zeros(6)
        for dof in dofs:
            peaks[DOF_NAMES.index(dof)] = plan.validation_amplitude * plan.amplitude * float(
                params.max_twist[params.dofs.index(dof)])
        ramp = min(1.0, plan.validation_s / 4)

        def multisine(s: float, length: float = plan.validation_s) -> Array:
            window = min(1.0, s / ramp, (length - s) / ramp)
            raw = np.sin(2 * math.pi * freqs * s + phases).sum(axis=1) / len(freqs) * 2.0
            out: Array = peaks * window * np.clip(raw, -1.0, 1.0)
            return out

        add("validation", None, plan.validation_s, multisine)
    add("rest", None, plan.rest_s, lambda s: np.zeros(6))
    return Programme(tuple(segments), tuple(waveforms))


__all__ = ["ExcitationPlan", "Programme", "ProgrammeError", "Segment", "build_programme"]
