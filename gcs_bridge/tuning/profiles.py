"""Velocity profiles for tuning and its held-out checks, sized to a vehicle's setpoint limits (max_twist).

Each profile is a function t -> (ν_d, ν̇_d) over the controlled DOFs. A *mixed* profile is what the search
trains on: its first half holds random twists (every DOF at once, uniform in ±``fraction``·max_twist,
a new one every ``hold_s``: the step responses and their couplings), its second half a sum of three
sines per DOF with random phases (smooth tracking). Seeds make them reproducible; the held-out profiles
of the tests and the report use seeds the search never saw.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.paper.runs import desired_velocity

Array = NDArray[np.float64]

#: periods (s) of the multisine part, longest first
SINE_PERIODS_S = (12.0, 5.0, 2.5)


@dataclass(frozen=True, eq=False)
class MixedProfile:
    """Random held twists for ``duration_s / 2``, then a multisine (see the module docstring)."""

    max_twist: Array
    seed: int
    duration_s: float = 12.0
    fraction: float = 0.5
    hold_s: float = 2.0
    steps: Array = field(init=False, repr=False)       # (holds, n) the held twists
    phases: Array = field(init=False, repr=False)      # (sines, n)
    amplitude: Array = field(init=False, repr=False)   # (n,) of each sine

    def __post_init__(self) -> None:
        rng = np.random.default_rng(self.seed)
        n = len(self.max_twist)
        holds = max(1, int(np.ceil(self.duration_s / 2 / self.hold_s)))
        amplitude = self.fraction * np.asarray(self.max_twist, dtype=float)
        object.__setattr__(self, "steps", rng.uniform(-1.0, 1.0, (holds, n)) * amplitude)
        # three sines per DOF whose amplitudes sum to the same fraction of max_twist
        object.__setattr__(self, "phases", rng.uniform(0.0, 2 * np.pi, (len(SINE_PERIODS_S), n)))
        object.__setattr__(self, "amplitude", amplitude / len(SINE_PERIODS_S))

    def __call__(self, t: float) -> tuple[Array, Array]:
        half = self.duration_s / 2
        if t < half:
            i = min(int(t // self.hold_s), len(self.steps) - 1)
            return self.steps[i], np.zeros(self.steps.shape[1])
        since = t - half
        nu_d = np.zeros(self.steps.shape[1])
        nu_d_dot = np.zeros(self.steps.shape[1])
        for period, phase in zip(SINE_PERIODS_S, self.phases, strict=True):
            w = 2 * np.pi / period
            nu_d = nu_d + self.amplitude * np.sin(w * since + phase)
            nu_d_dot = nu_d_dot + self.amplitude * w * np.cos(w * since + phase)
        return nu_d, nu_d_dot


@dataclass(frozen=True)
class PaperProfile:
    """The paper's eq. (27) over the first ``duration_s`` (6-DOF vehicles only)."""

    duration_s: float = 60.0

    def __call__(self, t: float) -> tuple[Array, Array]:
        return desired_velocity(t)


@dataclass(frozen=True, eq=False)
class ProfileSet:
    """Several profiles side by side: member j follows profile j % len(profiles) (the batch is ordered
    so that the profile index runs fastest)."""

    profiles: tuple[MixedProfile | PaperProfile, ...]
    repeat: int = 1

    def __call__(self, t: float) -> tuple[Array, Array]:
        values = [p(t) for p in self.profiles]
        nu_d = np.stack([v[0] for v in values])
        nu_d_dot = np.stack([v[1] for v in values])
        return np.tile(nu_d, (self.repeat, 1)), np.tile(nu_d_dot, (self.repeat, 1))


__all__ = ["SINE_PERIODS_S", "MixedProfile", "PaperProfile", "ProfileSet"]
