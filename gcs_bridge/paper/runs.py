"""The paper's simulations (§4) as one vectorised closed loop: plant (eqs. 1–2, RK4) + law (11).

Eight runs: {proposed, classical} × {Case 1 nominal, Case 2 rigid-body mass and inertia halved in the
plant} × {no actuator limits, the printed wrench limits with anti-windup}. The controller always keeps
the nominal parameters. Pure: no files, no clocks; progress is reported through a callback.

Discretisation: the controller runs at the integration step dt and holds τ over the step (zero-order
hold), as the bridge does; the plant is integrated with RK4 at dt. `convergence_check` reruns at dt/2.
Initial conditions (not given in the paper): ν(0) = 0, η(0) = 0, z(0) = 0.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.control import Gains, StackedVelocityLaw, VelocityController, make_law
from gcs_bridge.model import DOF_NAMES, VehicleModel, VehicleParams
from gcs_bridge.model.kinematics import euler_from_quaternion
from gcs_bridge.model.plant import NU, P_N, Q_NB, STATE_SIZE, attitude_matrix, step_plant

Array = NDArray[np.float64]

# The printed values that as500.toml replaces by assumptions A2 and A3 (docs/paper-reproduction.md).
AS_PRINTED_OVERRIDES = {"restoring.buoyancy_N": 120.17, "restoring.r_B_m": [0.0, 0.0, 0.0]}

# The paper's gains, eqs. (28)–(33). The reproduction runs with these, applied as vehicle-file overrides,
# whatever gains as500.toml holds (`gcs-bridge tune` may replace the file's).
PRINTED_GAIN_OVERRIDES = {
    "controller.transformed.k_D": [20.0, 20.0, 20.0, 80.0, 80.0, 80.0],        # (28)
    "controller.transformed.k_I": [50.0, 50.0, 50.0, 45.0, 45.0, 45.0],        # (29)
    "controller.transformed.Lambda": [0.9, 0.9, 0.9, 0.2, 0.2, 0.2],           # (30)
    "controller.classical.k_D": [159.0, 159.0, 159.0, 107.0, 107.0, 107.0],    # (31)
    "controller.classical.k_I": [104.0, 104.0, 104.0, 168.0, 168.0, 168.0],    # (32)
    "controller.classical.Lambda": [0.03, 0.03, 0.03, 1.83, 1.83, 1.83],       # (33)
}

ERROR_THRESHOLD = 0.05      # |ν̃_i| band for the settling time (m/s or rad/s), as the paper's figures read
METRICS_AFTER_S = 20.0


def desired_velocity(t: float) -> tuple[Array, Array]:
    """ν_d(t) of eq. (27) and its exact derivative ν̇_d(t) (the feed-forward)."""
    w1, w3, w6 = np.pi / 20, np.pi / 25, np.pi / 15
    nu_d = np.array([np.sin(w1 * t) + 2.0, 0.0, np.sin(w3 * t), 0.0, 0.0, 0.1 * np.cos(w6 * t)])
    nu_d_dot = np.array([w1 * np.cos(w1 * t), 0.0, w3 * np.cos(w3 * t), 0.0, 0.0, -0.1 * w6 * np.sin(w6 * t)])
    return nu_d, nu_d_dot


@dataclass(frozen=True)
class RunSpec:
    controller: str   # "transformed" (proposed) or "classical"
    case: int         # 1 nominal plant, 2 rigid-body mass and inertia halved
    limited: bool     # printed wrench limits applied (with anti-windup)

    @property
    def name(self) -> str:
        who = "proposed" if self.controller == "transformed" else "classical"
        return f"case{self.case}_{who}_{'limited' if self.limited else 'unlimited'}"


PAPER_RUNS = tuple(RunSpec(c, case, lim) for lim in (False, True) for case in (1, 2)
                   for c in ("transformed", "classical"))


@dataclass(frozen=True, eq=False)
class RunResult:
    spec: RunSpec
    t: Array            # (T,)
    nu_d: Array         # (T, 6)
    nu: Array           # (T, 6)
    tau: Array          # (T, 6) applied (after limits)
    tau_cmd: Array      # (T, 6) commanded by the law
    z: Array            # (T, 6)
    euler: Array        # (T, 3) φ, θ, ψ
    p_N: Array          # (T, 3)
    tau_variation: Array | None = None   # (6,) Σ_k |τ_k − τ_k−1| over every control step (not only the recorded)

    @property
    def nu_error(self) -> Array:
        return self.nu_d - self.nu


@dataclass(frozen=True)
class RunMetrics:
    name: str
    window_start_s: float              # errors are measured from here on
    rms_error: tuple[float, ...]       # per DOF, after window_start_s
    max_error: tuple[float, ...]       # per DOF, after window_start_s
    settle_time_s: tuple[float, ...]   # per DOF: time after which |ν̃_i| < ERROR_THRESHOLD for good (nan: never)
    peak_tau: tuple[float, ...]
    rms_tau: tuple[float, ...]
    chatter_per_s: tuple[float, ...]   # per DOF: total variation of τ_i/τ_max,i (the actuator channel) per second


def simulate(params: VehicleParams, runs: Sequence[RunSpec] = PAPER_RUNS, *, duration_s: float = 60.0,
             dt: float = 1e-3, record_every: int = 10, case2_scale: float = 0.5, case2_scales_weight: bool = False,
             progress: Callable[[float], None] | None = None) -> list[RunResult]:
    """Run all ``runs`` in one batch. Returns samples every ``record_every`` steps."""
    nominal = params.model()
    plant_case = {1: nominal, 2: nominal.with_rigid_body_scaled(case2_scale, scale_weight=case2_scales_weight)}
    plant = VehicleModel.stack([plant_case[r.case] for r in runs])
    laws = [make_law(r.controller, nominal, Gains(**vars(params.gains[r.controller]))) for r in runs]
    controller = VelocityController(StackedVelocityLaw.of(laws), derivative_cutoff_hz=params.derivative_cutoff_hz,
                                    anti_windup=params.anti_windup)
    batch = len(runs)
    box = params.wrench_box_max_abs
    if box is None:
        raise ValueError(f"{params.path}: the paper's runs need a [wrench_box] vehicle")
    limit = np.where(np.array([r.limited for r in runs])[:, None], box, np.inf)

    x = np.zeros((batch, STATE_SIZE))
    x[:, Q_NB.start] = 1.0
    state = controller.initial_state((batch,))
    steps = round(duration_s / dt)
    n_rec = steps // record_every + 1
    rec = {k: np.zeros((n_rec, batch, 6)) for k in ("nu_d", "nu", "tau", "tau_cmd", "z")}
    rec_t = np.zeros(n_rec)
    rec_euler, rec_p = np.zeros((n_rec, batch, 3)), np.zeros((n_rec, batch, 3))
    report_every = max(steps // 100, 1)
    variation = np.zeros((batch, 6))
    tau_previous = np.zeros((batch, 6))

    for k in range(steps + 1):
        t = k * dt
        nu = x[:, NU]
        R_NB = attitude_matrix(x)
        nu_d, nu_d_dot = desired_velocity(t)
        step = controller.compute(state, nu, R_NB, nu_d, nu_d_dot, dt)
        tau_cmd = step.law.tau
        tau = np.minimum(np.maximum(tau_cmd, -limit), limit)
        if k > 0:
            variation += np.abs(tau - tau_previous)
        tau_previous = tau
        if k % record_every == 0:
            i = k // record_every
            rec_t[i] = t
            rec["nu_d"][i], rec["nu"][i], rec["tau"][i], rec["tau_cmd"][i] = nu_d, nu, tau, tau_cmd
            rec["z"][i] = state.z
            rec_euler[i] = euler_from_quaternion(x[:, Q_NB])
            rec_p[i] = x[:, P_N]
        if k == steps:
            break
        state = controller.advance(state, step, tau_cmd - tau, dt)
        x = step_plant(plant, x, tau, dt)
        if progress is not None and k % report_every == 0:
            progress(k / steps)
    if progress is not None:
        progress(1.0)
    return [
        RunResult(spec=r, t=rec_t, nu_d=rec["nu_d"][:, j], nu=rec["nu"][:, j], tau=rec["tau"][:, j],
                  tau_cmd=rec["tau_cmd"][:, j], z=rec["z"][:, j], euler=rec_euler[:, j], p_N=rec_p[:, j],
                  tau_variation=variation[j])
        for j, r in enumerate(runs)
    ]


def metrics(result: RunResult, after_s: float = METRICS_AFTER_S, threshold: float = ERROR_THRESHOLD,
            tau_max: Array | None = None) -> RunMetrics:
    """The per-run table of the reproduction (docs/paper-reproduction.md). Runs shorter than ``after_s``
    are measured over their second half. Chatter is Σ|Δ(τ_i/τ_max,i)| over the recorded samples per
    second, over every control step when the run kept it (τ_max: the wrench box; 1 when not given)."""
    err = np.abs(result.nu_error)
    variation = (result.tau_variation if result.tau_variation is not None
                 else np.abs(np.diff(result.tau, axis=0)).sum(axis=0))
    if result.t[-1] <= after_s:
        after_s = float(result.t[-1]) / 2
    late = result.t >= after_s
    settle = []
    for i in range(6):
        outside = np.nonzero(err[:, i] >= threshold)[0]
        if outside.size == 0:
            settle.append(0.0)
        elif outside[-1] == len(result.t) - 1:
            settle.append(float("nan"))
        else:
            settle.append(float(result.t[outside[-1] + 1]))
    return RunMetrics(
        name=result.spec.name,
        window_start_s=after_s,
        rms_error=tuple(np.sqrt(np.mean(err[late] ** 2, axis=0)).tolist()),
        max_error=tuple(err[late].max(axis=0).tolist()),
        settle_time_s=tuple(settle),
        peak_tau=tuple(np.abs(result.tau).max(axis=0).tolist()),
        rms_tau=tuple(np.sqrt(np.mean(result.tau ** 2, axis=0)).tolist()),
        chatter_per_s=tuple((variation / (1.0 if tau_max is None else tau_max)
                             / max(float(result.t[-1] - result.t[0]), 1e-12)).tolist()),
    )


def convergence_check(params: VehicleParams, runs: Sequence[RunSpec] = PAPER_RUNS, *, duration_s: float = 60.0,
                      dt: float = 1e-3) -> float:
    """Largest |ν(t)| difference between steps dt and dt/2 over all runs, DOFs and common samples."""
    coarse = simulate(params, runs, duration_s=duration_s, dt=dt, record_every=10)
    fine = simulate(params, runs, duration_s=duration_s, dt=dt / 2, record_every=20)
    return max(float(np.abs(a.nu - b.nu).max()) for a, b in zip(coarse, fine, strict=True))


__all__ = [
    "AS_PRINTED_OVERRIDES",
    "DOF_NAMES",
    "PAPER_RUNS",
    "PRINTED_GAIN_OVERRIDES",
    "RunMetrics",
    "RunResult",
    "RunSpec",
    "convergence_check",
    "desired_velocity",
    "metrics",
    "simulate",
]
