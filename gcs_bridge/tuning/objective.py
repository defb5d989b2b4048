"""The tuning objective: how well a gain set flies the sampled loop over a set of perturbed plants.

For one gain set θ, every truth plant c of the cases and every profile p is flown with
`simulate_loop`, and

    J(θ) = mean over (c, p) of  w_e·E + w_u·U + w_tv·V + w_s·S + w_st·Q

    E = (1/T) ∫ mean_i (ν̃_i / ν_max,i)² dt      tracking: ISE of ν̃, each DOF scaled by its setpoint limit
    U = (1/T) ∫ mean_j u_j² dt                   effort: squared normalised actuator commands u_j ∈ [−1, 1]
    V = (1/T) Σ_k mean_j |u_j,k − u_j,k−1|       chatter: actuator total variation per second
    S = (1/T) · time with some actuator at a limit
    Q = max(0, t_s/t_target − 1) + max(0, 1 − ζ/ζ_target)   settling, of plant c (settling.py)

with t_s the 2 % settling time of the slowest mode and ζ the worst damping ratio of the loop's error
dynamics linearised about rest, sampled, with the command delay and the thruster lag; the weights of
`Weights` and the targets of `SettlingTarget` (docs/tuning.md). A run that leaves the finite numbers, a
gain set the vehicle file would refuse (the paper's k_D* > 0, eq. 22) and one whose linearised loop is
unstable on a plant of the cases score `DIVERGED`.
The controller always keeps the nominal model; only the truth plant changes between the cases.
Pure: no clocks, no files.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.core.assembly import check_gains
from gcs_bridge.model import VehicleFileError, VehicleModel, VehicleParams
from gcs_bridge.model.vehicle_file import GainSet
from gcs_bridge.tuning.profiles import MixedProfile, PaperProfile, ProfileSet
from gcs_bridge.tuning.sampled_loop import (
    NOMINAL,
    LoopStats,
    LoopTiming,
    PlantCase,
    batched_law_controller,
    simulate_loop,
    truth_plants,
)
from gcs_bridge.tuning.settling import settling

Array = NDArray[np.float64]

DIVERGED = 1e6

#: the robust set (the paper's Case 2 and ± 30 % damping around the nominal plant)
CASES = {
    "nominal": NOMINAL,
    "inertia0.5": PlantCase("inertia0.5", rigid_body_scale=0.5),
    "damping0.7": PlantCase("damping0.7", damping_scale=0.7),
    "damping1.3": PlantCase("damping1.3", damping_scale=1.3),
}


@dataclass(frozen=True)
class Weights:
    """Weights of the five terms of J (module docstring)."""

    error: float = 1.0
    effort: float = 0.05
    chatter: float = 0.01
    saturation: float = 0.05
    settling: float = 0.05


@dataclass(frozen=True)
class SettlingTarget:
    """The settling term's targets: the slowest mode at 2 % within ``time_s``, every mode damped at least
    ``damping_ratio`` (module docstring)."""

    time_s: float = 5.0
    damping_ratio: float = 0.6

    def __post_init__(self) -> None:
        if not (self.time_s > 0 and 0 < self.damping_ratio <= 1):
            raise ValueError("the settling target needs time_s > 0 and 0 < damping_ratio <= 1")

    def penalty(self, settling_time_s: Array, damping_ratio: Array) -> Array:
        """Q per gain set and case: the relative shortfall of each target, zero when both are met."""
        with np.errstate(invalid="ignore"):
            slow = np.maximum(0.0, np.asarray(settling_time_s, float) / self.time_s - 1.0)
        out: Array = slow + np.maximum(0.0, 1.0 - np.asarray(damping_ratio, float) / self.damping_ratio)
        return out


@dataclass(frozen=True, eq=False)
class Terms:
    """The objective and its five terms per gain set (G,), each the mean over cases and profiles; the
    settling time and damping ratio of the worst case."""

    total: Array
    error: Array
    effort: Array
    chatter: Array
    saturation: Array
    settling: Array
    settling_time_s: Array     # (G,) the slowest case's 2 % settling time (linearised loop), s
    damping_ratio: Array       # (G,) the worst damping ratio over the cases
    finite: NDArray[np.bool_]
    error_by_case: Array      # (G, C) E of each case, mean over the profiles
    effort_by_case: Array     # (G, C)
    chatter_by_case: Array    # (G, C)


@dataclass(frozen=True, eq=False)
class TuningProblem:
    """One vehicle, one law, its cases and training profiles: gain sets in, `Terms` out."""

    params: VehicleParams
    law: str
    cases: tuple[PlantCase, ...]
    profiles: tuple[MixedProfile | PaperProfile, ...]
    duration_s: float
    timing: LoopTiming = field(default_factory=LoopTiming)
    weights: Weights = field(default_factory=Weights)
    settling_target: SettlingTarget = field(default_factory=SettlingTarget)
    model: VehicleModel = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.law not in self.params.gains and self.law not in ("transformed", "classical"):
            raise ValueError(f"unknown law {self.law!r}")
        object.__setattr__(self, "model", self.params.model())

    @property
    def n_dof(self) -> int:
        return len(self.params.dofs)

    def with_profiles(self, profiles: Sequence[MixedProfile | PaperProfile]) -> TuningProblem:
        return TuningProblem(self.params, self.law, self.cases, tuple(profiles), self.duration_s, self.timing,
                             self.weights, self.settling_target)

    def run(self, k_D: Array, k_I: Array, Lambda: Array) -> LoopStats:
        """Fly every gain set (G, n) on every case and profile: G·C·P members, the profile index running
        fastest, then the case, then the gain set."""
        g, c, p = k_D.shape[0], len(self.cases), len(self.profiles)
        per_gain = c * p

        def each(a: Array) -> Array:
            return np.repeat(np.asarray(a, float), per_gain, axis=0)

        controller = batched_law_controller(self.law, self.params, self.model, each(k_D), each(k_I), each(Lambda))
        member_cases = [self.cases[(j // p) % c] for j in range(g * per_gain)]
        plant = truth_plants(self.model, member_cases)
        profile = ProfileSet(self.profiles, repeat=g * c)
        return simulate_loop(self.params, controller, plant, profile, duration_s=self.duration_s,
                             timing=self.timing).stats

    def admissible(self, k_D: Array, k_I: Array, Lambda: Array) -> NDArray[np.bool_]:
        """(G,) gain sets the vehicle file would take: the paper's k_D* > 0 (`check_gains`, eq. 22)."""
        ok = np.ones(k_D.shape[0], dtype=bool)
        for j in range(k_D.shape[0]):
            probe = replace(self.params, gains={self.law: GainSet(k_D[j], k_I[j], Lambda[j])})
            try:
                check_gains(probe, self.model)
            except VehicleFileError:
                ok[j] = False
        return ok

    def terms(self, k_D: Array, k_I: Array, Lambda: Array) -> Terms:
        """J and its terms for gain sets (G, n); a set the vehicle file would refuse scores DIVERGED."""
        stats = self.run(k_D, k_I, Lambda)
        g = k_D.shape[0]
        admissible_sets = self.admissible(k_D, k_I, Lambda)
        linear = settling(self.law, self.model, k_D, k_I, Lambda, self.cases, self.timing)   # (G, C)
        settle_case = self.settling_target.penalty(linear.settling_time_s, linear.damping_ratio)
        scale = np.asarray(self.params.max_twist, dtype=float)
        T = stats.duration_s
        per_member = {
            "error": np.mean(stats.ise / scale**2, axis=-1) / T,
            "effort": stats.effort / T,
            "chatter": stats.chatter_per_s,
            "saturation": stats.saturated_s / T,
            "settling": np.repeat(settle_case.reshape(-1), len(self.profiles)),
        }
        w = self.weights
        total_member = (w.error * per_member["error"] + w.effort * per_member["effort"]
                        + w.chatter * per_member["chatter"] + w.saturation * per_member["saturation"]
                        + w.settling * per_member["settling"])
        admissible = np.repeat(admissible_sets, len(self.cases) * len(self.profiles))
        stable = np.repeat(linear.stable.reshape(-1), len(self.profiles))
        finite_member = stats.finite & np.isfinite(total_member) & admissible & stable
        total_member = np.where(finite_member, total_member, DIVERGED)

        def mean(a: Array) -> Array:
            out: Array = np.where(finite_member, a, np.nan).reshape(g, -1).mean(axis=1)
            return out

        def by_case(a: Array) -> Array:
            out: Array = np.where(finite_member, a, np.nan).reshape(g, len(self.cases), -1).mean(axis=2)
            return out

        finite = finite_member.reshape(g, -1).all(axis=1)
        return Terms(total=total_member.reshape(g, -1).mean(axis=1), error=mean(per_member["error"]),
                     effort=mean(per_member["effort"]), chatter=mean(per_member["chatter"]),
                     saturation=mean(per_member["saturation"]), settling=mean(per_member["settling"]),
                     settling_time_s=linear.settling_time_s.max(axis=1), damping_ratio=linear.damping_ratio.min(axis=1),
                     finite=finite,
                     error_by_case=by_case(per_member["error"]), effort_by_case=by_case(per_member["effort"]),
                     chatter_by_case=by_case(per_member["chatter"]))


def training_profiles(params: VehicleParams, count: int = 1, *, first_seed: int = 0,
                      duration_s: float = 12.0, fraction: float = 0.5) -> tuple[MixedProfile, ...]:
    """``count`` mixed profiles with consecutive seeds, up to ``fraction`` of the vehicle's max_twist."""
    return tuple(MixedProfile(np.asarray(params.max_twist, float), seed, duration_s, fraction)
                 for seed in range(first_seed, first_seed + count))


__all__ = ["CASES", "DIVERGED", "SettlingTarget", "Terms", "TuningProblem", "Weights", "training_profiles"]
