"""Validation on held-out data (pure): the model simulated under the logged wrench, against the measured ν.

ν̇ = M⁻¹(τ − C(ν)ν − D(ν)ν − g) (`VehicleModel.acceleration`) is integrated by RK4 from the measured ν
at the start of each held-out stretch, with τ the logged wrench through the identified actuator lag and
delay and g at the measured attitude (velocity is simulated, attitude is not: an open-loop attitude
would drift and carry the restoring terms away with it). Fit per DOF is 100 (1 − ‖ν − ν̂‖ / ‖ν − mean ν‖)
(MATLAB ``compare``'s NRMSE fit); NRMSE is ‖ν − ν̂‖ / ‖ν − mean ν‖.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.signal import savgol_filter

from gcs_bridge.identification.estimator import ActuatorModel, actuator_response, segments_of
from gcs_bridge.identification.flight_log import FlightLog
from gcs_bridge.model import VehicleModel
from gcs_bridge.model.batch_plant import BatchPlant

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class SimulatedStretch:
    log: str
    t_s: Array
    measured: Array      # (T, n)
    predicted: Array     # (T, n)

    @property
    def nrmse(self) -> Array:
        err = np.linalg.norm(self.measured - self.predicted, axis=0)
        spread = np.linalg.norm(self.measured - self.measured.mean(axis=0), axis=0)
        out: Array = err / np.maximum(spread, 1e-12)
        return out

    @property
    def fit_pct(self) -> Array:
        out: Array = 100.0 * (1.0 - self.nrmse)
        return out


def _start_velocity(nu_measured: Array) -> Array:
    """ν̂₀: the measured ν at the start, smoothed (a quadratic Savitzky–Golay fit over up to 11 samples)."""
    window = min(len(nu_measured) - (1 - len(nu_measured) % 2), 11)
    start = savgol_filter(nu_measured[:window], window, 2, axis=0)[0] if window >= 5 else nu_measured[0]
    return np.array(start, dtype=float)


def simulate_velocity(model: VehicleModel, stretch_t: Array, nu_measured: Array, R_NB: Array, tau: Array) -> Array:
    """ν̂ (T, n) from ν̂₀ = the smoothed measured ν at the start, τ (T, n) held over each sample."""
    dt = float(np.median(np.diff(stretch_t)))
    out = np.empty_like(nu_measured)
    nu = _start_velocity(nu_measured)
    for k in range(len(stretch_t)):
        out[k] = nu
        R, u = R_NB[k], tau[k]

        def f(x: Array, R: Array = R, u: Array = u) -> Array:
            return model.acceleration(x, R, u)

        k1 = f(nu)
        k2 = f(nu + 0.5 * dt * k1)
        k3 = f(nu + 0.5 * dt * k2)
        k4 = f(nu + dt * k3)
        nu = nu + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        if not np.all(np.isfinite(nu)):
            out[k + 1:] = np.nan
            break
    return out


def simulate_velocities(model: VehicleModel, stretches: Sequence[tuple[Array, Array, Array, Array]]) -> list[Array]:
    """`simulate_velocity` of every stretch (t_s, ν measured, R_NB, τ), all integrated together as the
    members of one `BatchPlant` (padded to the longest). A member past its end, or gone non-finite, is no
    longer advanced (its ν is reset to zero each step and not recorded); its output is NaN after the
    break, as there."""
    b = len(stretches)
    if b == 0:
        return []
    n = model.n_dof
    lengths = np.array([len(t) for t, _, _, _ in stretches])
    steps = int(lengths.max())
    dt = np.array([float(np.median(np.diff(t))) for t, _, _, _ in stretches])
    tau = np.zeros((steps, n, b))
    down = np.zeros((steps, 3, b))
    down[:, 2, :] = 1.0
    for m, (_, _, R_NB, tau_m) in enumerate(stretches):
        tau[:len(tau_m), :, m] = tau_m
        down[:len(R_NB), :, m] = R_NB[:, 2, :]
    nu = np.stack([_start_velocity(nu_m) for _, nu_m, _, _ in stretches], axis=1)
    predicted = np.empty((steps, n, b))
    broken_after = lengths.copy()            # the first sample that is NaN
    live = np.ones(b, dtype=bool)
    last_steps = {int(length) - 1 for length in lengths}
    all_live = True
    plant = BatchPlant.copies(model, b)
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(steps):
            predicted[k] = nu
            plant.velocity_step(nu, down[k], tau[k], dt, out=nu)
            if not np.isfinite(nu).all():
                broke = live & ~np.all(np.isfinite(nu), axis=0)
                broken_after[broke] = k + 1
                live &= ~broke
                all_live = False
            if k in last_steps:
                live &= k + 1 < lengths
                all_live = False
            if not all_live:
                nu[:, ~live] = 0.0
    out = []
    for m, (_, nu_m, _, _) in enumerate(stretches):
        member = np.array(predicted[:lengths[m], :, m], dtype=nu_m.dtype)
        member[broken_after[m]:] = np.nan
        out.append(member)
    return out


def validate(model: VehicleModel, logs: Sequence[FlightLog], actuator: ActuatorModel,
             min_length_s: float = 4.0, *, batched: bool = True) -> list[SimulatedStretch]:
    """Every stretch of ``logs`` simulated: as one batch, or (``batched=False``, the reference) one
    `simulate_velocity` per stretch."""
    segments, dt = segments_of(logs, min_length_s)
    stretches = [(seg.t_s, seg.nu, seg.R_NB, actuator_response(seg.tau, dt, actuator)) for seg in segments]
    predicted = simulate_velocities(model, stretches) if batched else [simulate_velocity(model, *s) for s in stretches]
    return [SimulatedStretch(seg.log, seg.t_s, seg.nu, nu_hat) for seg, nu_hat in zip(segments, predicted, strict=True)]


def fit_summary(stretches: Sequence[SimulatedStretch]) -> tuple[Array, Array]:
    """(NRMSE, fit %) per DOF over all stretches together."""
    measured = np.concatenate([s.measured for s in stretches])
    predicted = np.concatenate([s.predicted for s in stretches])
    err = np.linalg.norm(measured - predicted, axis=0)
    spread = np.linalg.norm(measured - measured.mean(axis=0), axis=0)
    nrmse = err / np.maximum(spread, 1e-12)
    return nrmse, 100.0 * (1.0 - nrmse)


def split_holdout(log: FlightLog, fraction: float) -> tuple[FlightLog, FlightLog | None]:
    """(estimation part, held-out part): the last ``fraction`` of the log's duration is held out."""
    if fraction <= 0:
        return log, None
    t_cut = log.t_s[0] + (1.0 - fraction) * (log.t_s[-1] - log.t_s[0])
    k = int(np.searchsorted(log.t_s, t_cut))
    return log.window(0, k), log.window(k, len(log), f"{log.name} (held out)")


__all__ = ["SimulatedStretch", "fit_summary", "simulate_velocities", "simulate_velocity", "split_holdout", "validate"]
