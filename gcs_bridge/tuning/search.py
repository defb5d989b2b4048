"""Differential evolution over the gains k_D, k_I, Λ per DOF, on a log scale, vectorised over the
batched simulator: scipy.optimize.differential_evolution with ``vectorized=True`` (hence
``updating="deferred"``), seeded, the starting gains placed in the first population.

The search space is the same for both laws once the law's units are taken out: k_D is a bandwidth in
rad/s for the transformed law (K_D = Φᵀk_DΦ) and that bandwidth times M_ii for the classical one
(K_D = k_D); k_I (in ν coordinates in both laws) is M_ii times [1e-3, 1e2] s⁻²; Λ is in [1e-2, 10] s⁻¹.
The bandwidth reaches up to a third of the control rate. Bounds are widened to contain the starting
gains. Pure: the caller's ``progress`` sees each generation (and can time it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import differential_evolution

from gcs_bridge.model.vehicle_file import GainSet
from gcs_bridge.tuning.objective import Terms, TuningProblem

Array = NDArray[np.float64]
#: (generation, generations, best J so far) after every generation (generation 0: the first population)
Progress = Callable[[int, int, float], None]

BANDWIDTH_MIN_RAD_S = 0.05
INTEGRAL_RANGE_S2 = (1e-3, 1e2)
LAMBDA_RANGE_S = (1e-2, 10.0)


@dataclass(frozen=True, eq=False)
class SearchSpace:
    """log10 bounds (3n,) of [k_D, k_I, Λ] for one law of one vehicle."""

    law: str
    lower: Array
    upper: Array

    @property
    def n_dof(self) -> int:
        return len(self.lower) // 3

    def gains(self, x: Array) -> tuple[Array, Array, Array]:
        """Gain arrays (G, n) from log10 points (G, 3n)."""
        values: Array = np.power(10.0, np.atleast_2d(np.asarray(x, dtype=float)))
        n = self.n_dof
        return values[:, :n], values[:, n:2 * n], values[:, 2 * n:]

    def point(self, gains: GainSet) -> Array:
        """log10 point (3n,) of a gain set."""
        point: Array = np.log10(np.concatenate([gains.k_D, gains.k_I, gains.Lambda]))
        return point


def search_space(problem: TuningProblem, start: GainSet | None = None) -> SearchSpace:
    m_ii = np.diag(problem.model.M)
    bandwidth = np.array([BANDWIDTH_MIN_RAD_S, problem.timing.control_rate_hz / 3.0])
    k_d = bandwidth[:, None] * (m_ii if problem.law == "classical" else np.ones_like(m_ii))
    k_i = np.array(INTEGRAL_RANGE_S2)[:, None] * m_ii
    lam = np.array(LAMBDA_RANGE_S)[:, None] * np.ones_like(m_ii)
    lower = np.log10(np.concatenate([k_d[0], k_i[0], lam[0]]))
    upper = np.log10(np.concatenate([k_d[1], k_i[1], lam[1]]))
    if start is not None:
        p = SearchSpace(problem.law, lower, upper).point(start)
        lower, upper = np.minimum(lower, p), np.maximum(upper, p)
    return SearchSpace(problem.law, lower, upper)


@dataclass(frozen=True, eq=False)
class TuningResult:
    law: str
    gains: GainSet
    start: GainSet
    best_terms: Terms          # (1,) at the tuned gains, training profiles
    start_terms: Terms         # (1,) at the starting gains, training profiles
    convergence: Array         # (generations + 1,) best J after each generation
    evaluations: int           # gain sets flown
    generations: int
    history: Array             # (evaluations, 1 + 3C): J, then E, U, V of each case, for every gain set flown


#: spread (decades, standard deviation) of the first population around the starting gains
INITIAL_SPREAD_DECADES = 0.4


def initial_population(space: SearchSpace, start: Array, size: int, seed: int) -> Array:
    """(size, 3n) log-gains: the starting point, then points scattered around it (normal, σ =
    INITIAL_SPREAD_DECADES per gain) and clipped to the box. Starting near a sensible design rather than
    anywhere in a box spanning three to four decades is what makes a small budget useful."""
    rng = np.random.default_rng(seed)
    spread = rng.normal(0.0, INITIAL_SPREAD_DECADES, (size - 1, len(start)))
    population: Array = np.vstack([start, np.clip(start + spread, space.lower, space.upper)])
    return population


def tune(problem: TuningProblem, start: GainSet, *, generations: int, popsize: int = 3, seed: int = 0,
         progress: Progress | None = None) -> TuningResult:
    """Minimise J over the log-gains with differential evolution; ``popsize`` × 3n gain sets per
    generation. Deterministic for a given seed."""
    space = search_space(problem, start)
    x_start = space.point(start)
    best_curve: list[float] = []
    history: list[Array] = []

    def objective(x: Array) -> Array:           # x: (3n, S), scipy's vectorised layout
        k_D, k_I, Lambda = space.gains(x.T)
        terms = problem.terms(k_D, k_I, Lambda)
        history.append(np.column_stack([terms.total, terms.error_by_case, terms.effort_by_case,
                                        terms.chatter_by_case]))
        return terms.total

    def after_generation(intermediate_result: object) -> None:
        best = float(getattr(intermediate_result, "fun"))  # noqa: B009 - scipy's OptimizeResult, untyped
        best_curve.append(best)
        if progress is not None:
            progress(len(best_curve) - 1, generations, best)

    first = objective(np.atleast_2d(x_start).T)
    best_curve.append(float(first[0]))
    if progress is not None:
        progress(0, generations, best_curve[0])
    result = differential_evolution(
        objective, list(zip(space.lower, space.upper, strict=True)), maxiter=generations, popsize=popsize,
        seed=seed, vectorized=True, updating="deferred", polish=False, tol=0.0, atol=0.0,
        init=initial_population(space, x_start, max(5, popsize * len(x_start)), seed), mutation=(0.5, 1.0),
        recombination=0.7, callback=after_generation)
    k_D, k_I, Lambda = space.gains(result.x)
    tuned = GainSet(k_D[0], k_I[0], Lambda[0])
    return TuningResult(law=problem.law, gains=tuned, start=start,
                        best_terms=problem.terms(k_D, k_I, Lambda),
                        start_terms=problem.terms(*(a[None] for a in (start.k_D, start.k_I, start.Lambda))),
                        convergence=np.array(best_curve), evaluations=sum(len(h) for h in history),
                        generations=len(best_curve) - 1, history=np.concatenate(history))


def rounded(gains: GainSet, digits: int = 3) -> GainSet:
    """Gains rounded to ``digits`` significant digits (what the vehicle file and the PARAMs carry)."""
    def r(a: Array) -> Array:
        out: Array = np.array([float(f"{v:.{digits}g}") for v in a])
        return out
    return GainSet(r(gains.k_D), r(gains.k_I), r(gains.Lambda))


__all__ = ["INITIAL_SPREAD_DECADES", "Progress", "SearchSpace", "TuningResult", "rounded", "search_space", "tune"]
