"""Linear-in-parameters least squares for the vehicle model from flight logs (pure).

Filtered-regressor formulation: τ and every regressor column go through one zero-phase low-pass filter
F (Butterworth, forwards and backwards), and ν̇ is the Savitzky–Golay derivative of F[ν]; since F is
linear and time-invariant, F[τ] = F[Y]β holds exactly where τ = Yβ does, while the noise above the
cutoff — the measurement noise the closed loop also feeds into τ — is gone from both sides alike (the
closed-loop bias of an unfiltered fit). Columns are built from the measured ν and attitude before
filtering, so nothing is differentiated raw.

The thrusters' own dynamics (the log holds the wrench commanded, the vehicle feels it after a lag) are a
first-order lag and a delay in half samples, chosen by the smallest weighted residual over a grid.

Each DOF's equation is one block of rows, weighted by the inverse RMS of its residual (two passes), so
forces and moments count alike. Confidence intervals come from the residual variance with the
samples' correlation accounted for (one independent sample per 1/(2 f_c)). A term is *not identified*
when the data leave its share of the force uncertain by more than ``max_uncertainty`` (its 95 % interval
times the RMS of its column, over the RMS of the filtered wrench, in the equation where it matters
most); such terms are fixed at
their base values and the rest refitted. Damping diagonals and added-mass diagonals are bounded below
by zero (an active-set solution of the bounded problem). Terms of DOFs the flight did not move
(velocity RMS below ``min_motion`` of max_twist), and the vertical moment arm without roll or pitch, are
not excited and stay at their base values from the start.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.signal import butter, lfilter, savgol_filter, sosfiltfilt

from gcs_bridge.identification.flight_log import FlightLog
from gcs_bridge.identification.terms import GROUPS, Term, model_terms, rigid_body_wrench, term_column
from gcs_bridge.model import DOF_NAMES, VehicleParams

Array = NDArray[np.float64]


class IdentificationError(ValueError):
    """The logs cannot identify anything (too short, no motion, wrong vehicle); one sentence."""


@dataclass(frozen=True)
class IdentificationOptions:
    cutoff_hz: float = 2.0
    lag_grid_s: tuple[float, ...] = tuple(round(0.01 * k, 3) for k in range(21))
    delay_grid_samples: tuple[float, ...] = (0.0, 0.5, 1.0, 1.5, 2.0)
    max_uncertainty: float = 0.05
    min_segment_s: float = 4.0
    min_motion: float = 0.1        # a DOF is excited when its velocity RMS reaches this share of max_twist


@dataclass(frozen=True)
class Estimate:
    term: Term
    value: float                 # the value the new file gets (the base value when not identified)
    estimate: float              # the least-squares value (nan when fixed from the start)
    ci95: float                  # half-width of the 95 % interval (nan when fixed)
    identified: bool
    note: str                    # why not identified / a bound that is active

    @property
    def change_pct(self) -> float:
        return 100.0 * (self.value - self.term.base) / abs(self.term.base) if self.term.base else math.nan


@dataclass(frozen=True)
class ActuatorModel:
    """The thrusters between the logged wrench and the vehicle: a delay (in samples; a half sample is the
    zero-order hold's own, seen at the sample instants) and a first-order lag."""

    lag_s: float
    delay_samples: float


@dataclass(frozen=True, eq=False)
class Identification:
    params: VehicleParams                  # the base vehicle
    estimates: tuple[Estimate, ...]
    actuator: ActuatorModel
    condition_numbers: dict[str, float]    # per group (column-scaled), and "all"
    sample_period_s: float
    samples: int
    log_names: tuple[str, ...]
    residual_rms: Array                    # (n,) per DOF equation, in N or N m
    lag_residuals: dict[tuple[float, float], float] = field(default_factory=dict)

    def values(self, identified_only: bool = True) -> dict[str, float]:
        return {e.term.key: e.value for e in self.estimates if e.identified or not identified_only}

    def estimate(self, key: str) -> Estimate:
        return next(e for e in self.estimates if e.term.key == key)


# --- signals ----------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class _Segment:
    log: str
    t_s: Array
    nu: Array          # (T, n) measured
    R_NB: Array        # (T, 3, 3)
    tau: Array         # (T, n) delivered, as logged


def segments_of(logs: Sequence[FlightLog], min_length_s: float) -> tuple[list[_Segment], float]:
    """Split logs at gaps in the telemetry; keep stretches of at least ``min_length_s``. Returns them
    and the common sample period."""
    periods = [float(np.median(np.diff(log.t_s))) for log in logs if len(log) > 2]
    if not periods:
        raise IdentificationError("the logs hold no flight (fewer than 3 armed samples)")
    dt = float(np.median(periods))
    if any(abs(p - dt) > 0.05 * dt for p in periods):
        raise IdentificationError(f"the logs have different telemetry periods ({', '.join(f'{p:g}' for p in periods)} "
                                  "s); identify logs of one rate together")
    out: list[_Segment] = []
    for log in logs:
        cuts = np.flatnonzero(np.diff(log.t_s) > 1.5 * dt) + 1
        R = log.R_NB
        for a, b in zip([0, *cuts], [*cuts, len(log)], strict=True):
            if (b - a) * dt >= min_length_s:
                out.append(_Segment(log.name, log.t_s[a:b], log.nu[a:b], R[a:b], log.tau[a:b]))
    if not out:
        raise IdentificationError(f"no stretch of at least {min_length_s:g} s of uninterrupted armed telemetry in "
                                  f"{', '.join(log.name for log in logs)}")
    return out, dt


def actuator_response(tau: Array, dt: float, model: ActuatorModel) -> Array:
    """The mean wrench over each step of a first-order lag (time constant ``lag_s``, started at rest, as
    the simulator's thrusters are after arming) following ``tau`` delayed by ``delay_samples``."""
    whole = math.floor(model.delay_samples)
    fraction = model.delay_samples - whole
    shifted = np.zeros_like(tau)
    shifted[whole:] = tau[: len(tau) - whole] if whole else tau
    target = shifted
    if fraction > 0:     # linear interpolation between this sample and the one before
        before = np.vstack([np.zeros((1, tau.shape[1])), shifted[:-1]])
        target = (1.0 - fraction) * shifted + fraction * before
    if model.lag_s <= 0:
        return target
    decay = math.exp(-dt / model.lag_s)
    weight = model.lag_s / dt * (1.0 - decay)
    end = lfilter([1.0 - decay], [1.0, -decay], target, axis=0)     # lag state at the end of each step
    previous_end = np.vstack([np.zeros((1, tau.shape[1])), end[:-1]])
    out: Array = (1.0 - weight) * target + weight * previous_end
    return out


class _Filter:
    def __init__(self, cutoff_hz: float, dt: float) -> None:
        nyquist = 0.5 / dt
        if not 0 < cutoff_hz < 0.8 * nyquist:
            raise IdentificationError(f"the filter cutoff {cutoff_hz:g} Hz must lie below 0.8 × the Nyquist "
                                      f"frequency of the logs ({0.8 * nyquist:g} Hz)")
        self.sos = butter(4, cutoff_hz / nyquist, output="sos")
        self.dt = dt
        self.edge = max(3, round(1.5 / (cutoff_hz * dt)))        # samples dropped at each end
        self.window = 7

    def __call__(self, x: Array) -> Array:
        out: Array = sosfiltfilt(self.sos, x, axis=0)
        return out

    def derivative(self, x_filtered: Array) -> Array:
        out: Array = savgol_filter(x_filtered, self.window, 3, deriv=1, delta=self.dt, axis=0)
        return out


@dataclass(frozen=True, eq=False)
class _Regression:
    """Filtered, trimmed, stacked: y (T·n,) = X (T·n, p) β with rows grouped by DOF."""

    X: Array           # (T, n, p)
    known: Array       # (T, n) rigid body and fixed terms (without τ)
    tau_raw: list[Array]   # per segment, logged τ (for the actuator grid)
    keep: list[slice]  # per segment, the rows kept after trimming the filter's edges


def _regression(params: VehicleParams, segments: list[_Segment], terms: list[Term], flt: _Filter) -> _Regression:
    sel = list(params.dof_indices)
    Xs, knowns, keeps = [], [], []
    for seg in segments:
        T = len(seg.t_s)
        nu_full = np.zeros((T, 6))
        nu_full[:, sel] = seg.nu
        nu_dot = np.zeros((T, 6))
        nu_dot[:, sel] = flt.derivative(flt(seg.nu))
        cols = []
        for term in terms:
            velocity_part = term_column(term, nu_full, None, seg.R_NB)
            col = flt(velocity_part)
            if term.group == "added mass":
                col = col + term_column(term, np.zeros((T, 6)), nu_dot, seg.R_NB)   # E ν̇ of filtered ν
            cols.append(col[:, sel])
        X = np.stack(cols, axis=-1)                                        # (T, n, p)
        known = flt(rigid_body_wrench(params, nu_full, None)) + rigid_body_wrench(params, np.zeros((T, 6)), nu_dot)
        keep = slice(flt.edge, T - flt.edge)
        Xs.append(X[keep])
        knowns.append(known[keep][:, sel])
        keeps.append(keep)
    return _Regression(np.concatenate(Xs), np.concatenate(knowns), [s.tau for s in segments], keeps)


def _filtered_tau(reg: _Regression, flt: _Filter, model: ActuatorModel) -> Array:
    parts = [flt(actuator_response(tau, flt.dt, model))[keep] for tau, keep in zip(reg.tau_raw, reg.keep, strict=True)]
    return np.concatenate(parts)


def _lower_bound(term: Term) -> float:
    name = term.key.split(".")[-1]
    diagonal = term.group != "restoring" and name[1] == name[2]
    return 0.0 if diagonal and term.group in ("added mass", "linear damping", "quadratic damping") else -np.inf


@dataclass(frozen=True, eq=False)
class _Fit:
    beta: Array
    cov: Array
    weighted_rss: float
    residual_rms: Array       # (n,)


def _normal_equations(X: Array, y: Array, weights: Array) -> tuple[Array, Array, float]:
    """G = AᵀA, h = Aᵀb, bᵀb of the weighted stacked rows A = w·X, b = w·y."""
    Xw = X * weights[None, :, None]
    yw = y * weights[None, :]
    G = np.einsum("tnp,tnq->pq", Xw, Xw)
    h = np.einsum("tnp,tn->p", Xw, yw)
    return G, h, float(np.sum(yw * yw))


def _bounded_solution(G: Array, h: Array, lower: Array) -> Array:
    """argmin ‖Aβ − b‖² subject to β ≥ lower, on the normal equations (active set: variables below their
    bound are held there and the rest re-solved, until none is; p is small)."""
    p = len(h)
    scale = np.sqrt(np.maximum(np.diag(G), 1e-300))
    Gs = G / np.outer(scale, scale)
    hs = h / scale
    lo = lower * scale
    held = np.zeros(p, dtype=bool)
    beta = np.zeros(p)
    for _ in range(p + 1):
        free = ~held
        beta = np.where(held, lo, 0.0)
        rhs = hs[free] - Gs[np.ix_(free, held)] @ lo[held] if held.any() else hs[free]
        beta[free] = np.linalg.lstsq(Gs[np.ix_(free, free)], rhs, rcond=1e-12)[0]
        below = free & (beta < lo - 1e-12)
        if not below.any():
            # release a held variable whose gradient pushes it back inside
            grad = Gs @ beta - hs
            release = held & (grad < -1e-12)
            if not release.any():
                break
            held[np.flatnonzero(release)[0]] = False
            continue
        held[below] = True
    out: Array = beta / scale
    return out


def _solve(X: Array, y: Array, weights: Array, lower: Array, inflation: float, G: Array | None = None) -> _Fit:
    """Weighted bounded least squares over the stacked rows; covariance from the unconstrained normal
    equations with the residual variance, inflated for correlated samples. ``G``: AᵀA when known."""
    T, _n, p = X.shape
    if G is None:
        G = _normal_equations(X, y, weights)[0]
    h = np.einsum("tnp,tn->p", X * weights[None, :, None], y * weights[None, :])
    beta = _bounded_solution(G, h, lower) if p else np.zeros(0)
    resid = y - np.einsum("tnp,p->tn", X, beta)
    wr = resid * weights[None, :]
    rss = float(np.sum(wr * wr))
    s2 = rss / max(1, T * int(np.count_nonzero(weights)) - p)
    cov = np.linalg.pinv(G) * s2 * inflation if p else np.zeros((0, 0))
    return _Fit(beta, cov, rss, np.sqrt(np.mean(resid ** 2, axis=0)))


def _condition(X: Array, weights: Array, idx: list[int]) -> float:
    if not idx:
        return math.nan
    Xw = X[:, :, idx] * weights[None, :, None]
    G = np.einsum("tnp,tnq->pq", Xw, Xw)
    d = np.sqrt(np.diag(G))
    if np.any(d == 0):
        return math.inf
    eig = np.linalg.eigvalsh(G / np.outer(d, d))
    return float(math.sqrt(eig[-1] / eig[0])) if eig[0] > 0 else math.inf


def _reached_dofs(params: VehicleParams, segments: list[_Segment], flt: _Filter, min_motion: float) -> set[str]:
    """DOFs whose filtered velocity RMS reached ``min_motion`` × their max_twist."""
    nu = np.concatenate([flt(seg.nu) for seg in segments])
    rms = np.sqrt(np.mean(nu ** 2, axis=0))
    return {d for d, r, limit in zip(params.dofs, rms, params.max_twist, strict=True) if r >= min_motion * limit}


#: roll or pitch RMS (rad) that makes the vertical moment arm visible in the K and M equations
MIN_TILT_RAD = 0.1


def _unreached(term: Term, reached: set[str], segments: list[_Segment], flt: _Filter) -> str:
    """Why the flight cannot identify ``term`` ("" when it can): a DOF it involves did not move."""
    name = term.key.split(".")[-1]
    if term.dof not in reached:
        return f"not excited: the flight did not move in {term.dof}"
    if term.group == "restoring":
        if term.key != "restoring.lever_z_Nm":
            return ""       # W − B and the horizontal arms act as constant wrenches in the Z, K, M equations
        down = np.concatenate([flt(seg.R_NB[:, 2, :2]) for seg in segments])   # tilt of the down axis
        tilt = float(np.sqrt(np.mean(np.sum(down ** 2, axis=1))))
        return "" if tilt >= MIN_TILT_RAD else f"not excited: roll/pitch RMS {tilt:.2g} rad < {MIN_TILT_RAD:g}"
    involved = {DOF_NAMES[int(name[1]) - 1], DOF_NAMES[int(name[2]) - 1]}
    if term.group.endswith("damping") and len(name) == 5:
        involved.add(name[4])
    missing = sorted(involved - reached, key=DOF_NAMES.index)
    return f"not excited: the flight did not move in {' '.join(missing)}" if missing else ""


def identify(params: VehicleParams, logs: Sequence[FlightLog],
             options: IdentificationOptions | None = None) -> Identification:
    """Estimate the terms of `model_terms(params)` from ``logs`` (see the module docstring)."""
    options = options or IdentificationOptions()
    for log in logs:
        if log.dofs != params.dofs:
            raise IdentificationError(f"{log.name}: logged DOFs {' '.join(log.dofs)} are not the vehicle's "
                                      f"({' '.join(params.dofs)})")
    segments, dt = segments_of(logs, options.min_segment_s)
    flt = _Filter(options.cutoff_hz, dt)
    terms = model_terms(params)
    reg = _regression(params, segments, terms, flt)
    X_all, known = reg.X, reg.known
    T, _n, p = X_all.shape
    inflation = max(1.0, 1.0 / (2.0 * options.cutoff_hz * dt))
    base = np.array([t.base for t in terms])
    lower_all = np.array([_lower_bound(t) for t in terms])
    dof_of_row = [DOF_NAMES[i] for i in params.dof_indices]

    # terms the excitation did not reach are fixed at once: a DOF that did not move, no attitude excursion
    col_rms = np.sqrt(np.mean(X_all ** 2, axis=0))                       # (n, p)
    reached = _reached_dofs(params, segments, flt, options.min_motion)
    notes = [_unreached(term, reached, segments, flt) for term in terms]
    rows_used = np.array([d in reached for d in dof_of_row])   # the equations of DOFs that did not move say nothing
    free = np.array([not notes[j] and bool(np.max(col_rms[rows_used, j], initial=0.0) > 1e-9) for j in range(p)])
    notes = [notes[j] or ("" if free[j] else "not excited (its regressor column is zero)") for j in range(p)]
    if not free.any():
        raise IdentificationError("the logs excite no term: no DOF moved faster than "
                                  f"{100 * options.min_motion:g} % of its max_twist (RMS)")

    gram: dict[tuple[bytes, bytes], Array] = {}

    def fit(model: ActuatorModel, free_mask: NDArray[np.bool_], weights: Array) -> tuple[_Fit, Array]:
        y = _filtered_tau(reg, flt, model) - known
        fixed = ~free_mask
        y_free = y - (np.einsum("tnp,p->tn", X_all[:, :, fixed], base[fixed]) if fixed.any() else 0.0)
        X = X_all[:, :, free_mask]
        key = (free_mask.tobytes(), weights.tobytes())
        if key not in gram:
            Xw = X * weights[None, :, None]
            gram[key] = np.einsum("tnp,tnq->pq", Xw, Xw)
        return _solve(X, y_free, weights, lower_all[free_mask], inflation, gram[key]), y

    tau_f0 = _filtered_tau(reg, flt, ActuatorModel(0.0, 0))
    first_weights = rows_used / np.maximum(np.sqrt(np.mean(tau_f0 ** 2, axis=0)), 1e-9)

    def actuator_grid(free_mask: NDArray[np.bool_]) -> tuple[ActuatorModel, dict[tuple[float, float], float]]:
        residuals = {(lag, d): fit(ActuatorModel(lag, d), free_mask, first_weights)[0].weighted_rss
                     for d in options.delay_grid_samples for lag in options.lag_grid_s}
        lag, delay = min(residuals, key=lambda k: residuals[k])
        return ActuatorModel(lag, delay), residuals

    def prune(actuator: ActuatorModel, free: NDArray[np.bool_], notes: list[str]) -> tuple[_Fit, Array]:
        """Fix the term the data pin down least, refit, until every free term is pinned down."""
        weights = first_weights
        while True:
            first, _y = fit(actuator, free, weights)
            weights = rows_used / np.maximum(first.residual_rms, 1e-9)        # second pass: residual weighting
            result, y = fit(actuator, free, weights)
            free_idx = [int(j) for j in np.flatnonzero(free)]
            sigma = np.sqrt(np.maximum(np.diag(result.cov), 0.0))
            y_rms = np.maximum(np.sqrt(np.mean(y ** 2, axis=0)), 1e-12)
            worst, worst_u, worst_row = -1, 0.0, 0
            for k, j in enumerate(free_idx):
                # the share of the wrench left uncertain, in the equation where the term matters most
                shares = np.where(rows_used, 1.96 * sigma[k] * col_rms[:, j] / y_rms, 0.0)
                row = int(np.argmax(shares))
                if shares[row] > options.max_uncertainty and shares[row] > worst_u:
                    worst, worst_u, worst_row = j, float(shares[row]), row
            if worst < 0:
                return result, weights
            free[worst] = False
            notes[worst] = (f"not identifiable from these logs: ±{100 * worst_u:.0f} % of the "
                            f"{dof_of_row[worst_row]} wrench uncertain")

    # a fit with every term free can be too loose to place the thrusters' lag: place it once with all
    # terms, again with those the first pass kept, and prune from the start with the second
    actuator, lag_residuals = actuator_grid(free)
    kept = free.copy()
    prune(actuator, kept, list(notes))
    actuator, lag_residuals = actuator_grid(kept)
    result, weights = prune(actuator, free, notes)
    free_idx = [int(j) for j in np.flatnonzero(free)]
    sigma = np.sqrt(np.maximum(np.diag(result.cov), 0.0))
    estimates = []
    for j, term in enumerate(terms):
        if free[j]:
            k = free_idx.index(j)
            value = float(result.beta[k])
            note = "at its lower bound 0" if lower_all[j] == 0.0 and value <= 1e-12 else ""
            estimates.append(Estimate(term, value, value, 1.96 * float(sigma[k]), True, note))
        else:
            estimates.append(Estimate(term, term.base, math.nan, math.nan, False, notes[j]))
    groups: dict[str, float] = {}
    for group in GROUPS:
        idx = [j for j in free_idx if terms[j].group == group]
        if idx:
            groups[group] = _condition(X_all, weights, idx)
    groups["all"] = _condition(X_all, weights, free_idx)
    return Identification(params=params, estimates=tuple(estimates), actuator=actuator, condition_numbers=groups,
                          sample_period_s=dt, samples=T, log_names=tuple(dict.fromkeys(s.log for s in segments)),
                          residual_rms=result.residual_rms, lag_residuals=lag_residuals)


__all__ = ["ActuatorModel", "Estimate", "Identification", "IdentificationError", "IdentificationOptions",
           "actuator_response", "identify", "segments_of"]
