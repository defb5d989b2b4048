"""The bridge's closed loop as the vehicle sees it, for many vehicles at once (pure numpy, no I/O).

One call simulates B *members* side by side. A member is one gain set × one truth plant × one velocity
profile; the batch axis is the leading axis of every array. Per control period k (t_k = k/rate):

1. the bridge samples the truth state x_k (ν_k and attitude R_k, no noise);
2. ν_d is the latest setpoint that arrived by t_k — the GCS streams the profile at ``setpoint_rate_hz``
   and the bridge holds it, with ν̇_d the filtered difference quotient of successive setpoints (what
   `gcs_bridge.core.setpoints` does); ``setpoint_rate_hz=None`` gives ν_d(t_k) and the profile's exact
   ν̇_d at every period instead (the paper's runs, the offline closed loop);
3. the project's controller (`VelocityController` around the project's law, whose gains broadcast over
   the batch) gives τ_k, the allocator's semantics (`BatchAllocator`: the same redistributed
   pseudo-inverse as `ThrusterAllocator`, or the wrench box) the thruster forces, the thrust curves the
   normalised actuator commands u_k; anti-windup sees the wrench that could not be allocated;
4. the actuators apply u_{k−d} with d = ``delay_samples`` (1: a real-time link, the command of sample k
   lands during step k and is applied from step k+1; 0: lockstep; more: a bridge that answers late),
   through the truth thrust curve and a first-order lag of ``thruster_time_constant_s``, advanced
   exactly per plant sub-step and applied as its mean over the sub-step (as `sim-vehicle` does);
5. the truth plant (eqs. 1–2, quaternion attitude) is integrated with RK4 (`gcs_bridge.model.plant`;
   for the truth plants of `truth_plants` the same RK4 in `BatchPlant`'s state-major form) at
   ``plant_substeps`` sub-steps per control period.

Per member the run accumulates what the tuning objective needs (`LoopStats`): ISE of ν̃, actuator
effort, total variation of the actuator commands (chatter), time at an actuator limit; ``record=True``
also keeps the time series (`LoopTrace`). Truth plants are perturbations of the nominal model
(`PlantCase`: rigid-body inertia, added mass and damping scaled); the controller always keeps the
nominal model. This is the batched simulator API the tuning search and the identification tests use.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.allocation import RANK_RTOL, ThrustCurve
from gcs_bridge.control import Gains, VelocityController
from gcs_bridge.control.law import VelocityLaw
from gcs_bridge.control.rate_filter import first_order_gain
from gcs_bridge.core.actuation import THRUST_RESOLUTION_N
from gcs_bridge.core.assembly import make_controller
from gcs_bridge.model import VehicleModel, VehicleParams
from gcs_bridge.model.batch_plant import BatchPlant
from gcs_bridge.model.effectiveness import effectiveness_matrix
from gcs_bridge.model.plant import NU, Q_NB, STATE_SIZE, attitude_matrix, step_plant
from gcs_bridge.tuning.batch_curves import BatchThrustCurve
from gcs_bridge.tuning.batch_law import BatchLaw

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
#: t -> (ν_d, ν̇_d), each (n,) or (B, n): the velocity profile in the controlled DOFs
Profile = Callable[[float], tuple[Array, Array]]

_SPAN_RTOL = 1e-9        # as the scalar allocator: relative residual for "the free set still spans d"
_MAX_SUBSET_THRUSTERS = 12


@dataclass(frozen=True)
class LoopTiming:
    """How the loop is sampled. Defaults: `sim-vehicle`'s real-time SITL (100 Hz, 50 ms thruster lag)
    driven by the scripted GCS (20 Hz setpoints)."""

    control_rate_hz: float = 100.0
    plant_substeps: int = 2
    delay_samples: int = 1
    thruster_time_constant_s: float = 0.05
    setpoint_rate_hz: float | None = 20.0
    thrust_resolution_N: float = THRUST_RESOLUTION_N   # the bridge sends 0 below this force

    def __post_init__(self) -> None:
        if not self.control_rate_hz > 0 or self.plant_substeps < 1 or self.delay_samples < 0:
            raise ValueError("control_rate_hz > 0, plant_substeps >= 1 and delay_samples >= 0 are required")
        if self.thruster_time_constant_s < 0:
            raise ValueError("thruster_time_constant_s must be >= 0")
        if self.setpoint_rate_hz is not None and not 0 < self.setpoint_rate_hz <= self.control_rate_hz:
            raise ValueError("setpoint_rate_hz must be positive and at most control_rate_hz")

    @property
    def dt_s(self) -> float:
        return 1.0 / self.control_rate_hz


@dataclass(frozen=True)
class PlantCase:
    """A truth plant as a perturbation of the nominal model: M_RB × ``rigid_body_scale`` (the paper's
    Case 2 is 0.5, weight kept), M_A × ``added_mass_scale``, the whole of D(ν) × ``damping_scale``."""

    name: str
    rigid_body_scale: float = 1.0
    added_mass_scale: float = 1.0
    damping_scale: float = 1.0


NOMINAL = PlantCase("nominal")


@dataclass(frozen=True, eq=False)
class _PlantBatch(VehicleModel):
    """A batch of truth plants that differ from ``nominal`` only by the scales of `PlantCase`.

    ν̇ and the RK4 steps are `BatchPlant`'s (gcs_bridge/model/batch_plant.py): shared products with the
    nominal model's terms, each scaled per member, and M⁻¹ per member. The base class holds the batched
    M; tests check `acceleration` against `VehicleModel.acceleration` and `BatchPlant.step` against
    `step_plant` of each case."""

    nominal: VehicleModel | None = None
    scales: Array = field(default_factory=lambda: np.ones((1, 3)))    # (B, 3): s_RB, s_A, s_D
    state_major: BatchPlant = field(init=False, repr=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        assert self.nominal is not None
        object.__setattr__(self, "state_major", BatchPlant(self.nominal, self.scales, self.M_inv))

    def acceleration(self, nu: object, R_NB: object, tau: object) -> Array:
        accel = self.state_major.acceleration(np.asarray(nu, dtype=float).T, np.asarray(R_NB)[:, 2, :].T,
                                              np.asarray(tau, dtype=float).T)
        return np.ascontiguousarray(accel.T)


def truth_plants(nominal: VehicleModel, cases: Sequence[PlantCase]) -> VehicleModel:
    """One batched truth model with one member per case (the leading axis)."""
    b = len(cases)
    scales = np.array([[c.rigid_body_scale, c.added_mass_scale, c.damping_scale] for c in cases], dtype=float)
    zero6, zero666 = np.zeros((6, 6)), np.zeros((6, 6, 6))
    return _PlantBatch(
        name="+".join(c.name for c in cases), dof_indices=nominal.dof_indices,
        M_RB_full=scales[:, 0, None, None] * nominal.M_RB_full, M_A_full=scales[:, 1, None, None] * nominal.M_A_full,
        D_L_full=zero6, D_quadratic_full=zero666, D_cubic_full=zero666,
        weight_N=np.broadcast_to(nominal.weight_N, (b,)).copy(),
        buoyancy_N=np.broadcast_to(nominal.buoyancy_N, (b,)).copy(),
        r_G_m=np.broadcast_to(nominal.r_G_m, (b, 3)).copy(), r_B_m=np.broadcast_to(nominal.r_B_m, (b, 3)).copy(),
        nominal=nominal, scales=scales)


class BatchAllocator:
    """`ThrusterAllocator`'s algorithm (redistributed pseudo-inverse with a ratio test per priority
    group, see gcs_bridge/allocation/allocator.py) over a batch of wrenches (B, n), all thrusters
    healthy. The free-set pseudo-inverses of every thruster subset are computed once, with the same
    weighting and rank cut-off; tests/test_tuning.py checks it against the scalar allocator."""

    def __init__(self, B: Array, force_min_N: Array, force_max_N: Array,
                 priority_groups: Sequence[Sequence[int]], wrench_weights: Array) -> None:
        n, N = B.shape
        if N > _MAX_SUBSET_THRUSTERS:
            raise ValueError(f"the batched allocator handles up to {_MAX_SUBSET_THRUSTERS} thrusters, got {N}")
        self.B, self.lo, self.hi = np.asarray(B, float), np.asarray(force_min_N, float), np.asarray(force_max_N, float)
        sqrt_w = np.sqrt(np.asarray(wrench_weights, float))
        cutoff = RANK_RTOL * np.linalg.norm(sqrt_w[:, None] * self.B, 2)
        cols = ((np.arange(1 << N)[:, None] >> np.arange(N)) & 1).astype(bool)      # subset bits -> columns
        a = sqrt_w[:, None] * (self.B[None] * cols[:, None, :])
        u, s, vt = np.linalg.svd(a, full_matrices=False)
        keep = s > cutoff
        s_inv = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
        P = (np.swapaxes(vt, -1, -2) * s_inv[..., None, :]) @ np.swapaxes(u, -1, -2) * sqrt_w
        self.P_subset = P * cols[:, :, None]                                          # (2^N, N, n)
        self.rank_subset = keep.sum(axis=-1)
        self.all_bits = (1 << N) - 1
        self.P = self.P_subset[self.all_bits]
        self.full_rank = int(self.rank_subset[self.all_bits])
        R = self.B @ self.P
        members = [np.isin(np.arange(n), g).astype(float) for g in priority_groups]
        self.directions = [R * m for m in members]
        self.mid, self.half = (self.lo + self.hi) / 2, (self.hi - self.lo) / 2

    def allocate(self, tau: Array) -> tuple[Array, BoolArray]:
        """Thruster forces (B, N) for wrenches (B, n), and which thrusters sit at a bound."""
        f = tau @ self.P.T
        within = np.abs(f - self.mid) < self.half
        saturated = np.zeros(f.shape, dtype=bool)
        if within.all():          # one pass over all elements before the per-row reduction
            return f, saturated
        inside = within.all(axis=-1)
        rows = np.flatnonzero(~inside)
        f[rows] = self._redistribute(tau[rows])
        f[rows] = np.minimum(np.maximum(f[rows], self.lo), self.hi)
        saturated[rows] = (f[rows] >= self.hi) | (f[rows] <= self.lo)
        return f, saturated

    def _redistribute(self, tau: Array) -> Array:
        m, N = tau.shape[0], self.B.shape[1]
        fs = np.zeros((m, N))
        every = np.arange(m)
        for dir_map in self.directions:
            d = tau @ dir_map.T
            dd = np.einsum("mi,mi->m", d, d)
            done = np.zeros(m)
            free = np.full(m, self.all_bits)
            active = dd != 0.0
            for _ in range(N + 1):
                active &= free != 0
                if not active.any():
                    break
                step = np.einsum("mNn,mn->mN", self.P_subset[free], d)
                deficient = active & (self.rank_subset[free] < self.full_rank)
                if deficient.any():
                    r = step @ self.B.T - d
                    active &= ~(deficient & (np.einsum("mi,mi->m", r, r) > _SPAN_RTOL**2 * dd))
                with np.errstate(divide="ignore", invalid="ignore"):
                    ratio = np.where(step > 0, (self.hi - fs) / step, np.where(step < 0, (self.lo - fs) / step, np.inf))
                j = np.argmin(ratio, axis=1)
                r_min = ratio[every, j]
                remaining = 1.0 - done
                blocked = r_min < remaining
                du = np.where(blocked, r_min, remaining)
                move = active & (du > 0.0)
                fs[move] += du[move, None] * step[move]
                done[move] += du[move]
                freeze = np.flatnonzero(active & blocked)
                jf = j[freeze]
                fs[freeze, jf] = np.where(step[freeze, jf] > 0.0, self.hi[jf], self.lo[jf])
                free[freeze] &= ~(1 << jf)
                active &= blocked
        return fs


class _Actuators:
    """τ (B, n) -> forces, commands and saturation; and commands -> the force the thrusters make."""

    def __init__(self, params: VehicleParams, resolution_N: float) -> None:
        self.box = params.wrench_box_max_abs
        self.resolution_N = resolution_N
        if self.box is not None:
            self.B = None
            self.n_channels = len(self.box)
            return
        thrusters = params.thrusters
        self.B = effectiveness_matrix([t.position_m for t in thrusters], [t.axis for t in thrusters],
                                      params.dof_indices)
        curves = [ThrustCurve.from_table(params.thrust_curves[t.curve].command, params.thrust_curves[t.curve].force_N)
                  for t in thrusters]
        groups: dict[ThrustCurve, list[int]] = {}
        for i, c in enumerate(curves):
            groups.setdefault(c, []).append(i)
        self.curves = [(BatchThrustCurve(c), np.array(ix)) for c, ix in groups.items()]
        self.one_curve = self.curves[0][0] if len(self.curves) == 1 else None   # then no column picking
        self.allocator = BatchAllocator(self.B, np.array([c.force_min_N for c in curves]),
                                        np.array([c.force_max_N for c in curves]), params.priority_groups,
                                        params.wrench_weights)
        self.n_channels = len(thrusters)

    def command(self, tau: Array) -> tuple[Array, Array, BoolArray]:
        """(wrench the allocation delivers, normalised commands, at-a-limit flags)."""
        if self.box is None:
            forces, saturated = self.allocator.allocate(tau)
            achieved = forces @ self.B.T  # type: ignore[union-attr]
            if self.one_curve is not None:
                return achieved, self.one_curve.commands_sent(forces, self.resolution_N), saturated
            commands = np.empty_like(forces)
            for curve, ix in self.curves:
                commands[:, ix] = curve.commands_sent(forces[:, ix], self.resolution_N)
            return achieved, commands, saturated
        achieved = np.minimum(np.maximum(tau, -self.box), self.box)
        return achieved, achieved / self.box, np.abs(achieved) >= self.box

    def force_target(self, commands: Array) -> Array:
        """What the actuators make in steady state for ``commands``: thruster forces, or the wrench box's τ."""
        if self.box is None:
            if self.one_curve is not None:
                return self.one_curve.force_from_command(commands)
            out = np.empty_like(commands)
            for curve, ix in self.curves:
                out[:, ix] = curve.force_from_command(commands[:, ix])
            return out
        return commands * self.box

    def wrench(self, forces: Array) -> Array:
        return forces if self.B is None else forces @ self.B.T

    def wrench_rows(self, forces: Array, out: Array) -> None:
        """`wrench` transposed into ``out`` (n, B), the batched plants' layout."""
        if self.B is None:
            out[...] = forces.T
        else:
            np.matmul(self.B, forces.T, out=out)


@dataclass(frozen=True, eq=False)
class LoopStats:
    """Per-member sums over a run (all (B,) or (B, n)): the raw material of the tuning objective."""

    duration_s: float
    ise: Array                 # (B, n) ∫ ν̃_i² dt
    effort: Array              # (B,) ∫ mean_j u_j² dt over the actuator channels (normalised commands)
    wrench_sq: Array           # (B, n) ∫ τ_i² dt (delivered by the allocation)
    total_variation: Array     # (B, channels) Σ_k |u_j,k − u_j,k−1|
    saturated_s: Array         # (B,) time during which some actuator is at a limit
    finite: BoolArray          # (B,) the run stayed finite

    @property
    def chatter_per_s(self) -> Array:
        """(B,) actuator total variation per second, mean over the channels (full scales per second)."""
        tv: Array = self.total_variation.mean(axis=-1) / self.duration_s
        return tv

    @property
    def max_chatter_per_s(self) -> Array:
        """(B,) the same for the worst channel."""
        tv: Array = self.total_variation.max(axis=-1) / self.duration_s
        return tv

    @property
    def rms_error(self) -> Array:
        rms: Array = np.sqrt(self.ise / self.duration_s)
        return rms

    @property
    def rms_wrench(self) -> Array:
        rms: Array = np.sqrt(self.wrench_sq / self.duration_s)
        return rms


@dataclass(frozen=True, eq=False)
class LoopTrace:
    """Time series of a run (``record=True``): T control periods × B members."""

    t: Array            # (T,)
    nu_d: Array         # (T, B, n)
    nu: Array           # (T, B, n)
    tau_cmd: Array      # (T, B, n) the law's τ
    tau: Array          # (T, B, n) the wrench the allocation delivered for it
    commands: Array     # (T, B, channels) normalised actuator commands sent

    @property
    def nu_error(self) -> Array:
        err: Array = self.nu_d - self.nu
        return err


@dataclass(frozen=True, eq=False)
class LoopResult:
    stats: LoopStats
    trace: LoopTrace | None


def batched_law_controller(kind: str, params: VehicleParams, model: VehicleModel, k_D: Array, k_I: Array,
                           Lambda: Array) -> VelocityController:
    """The project's controller for law ``kind`` with one gain set per member (B, n): the law's arrays
    broadcast over the leading axis (K_D = Φᵀ k_D Φ per member for the transformed law), evaluated
    through `BatchLaw`'s shared products."""
    controller = make_controller(kind, model, Gains(np.asarray(k_D, float), np.asarray(k_I, float),
                                                    np.asarray(Lambda, float)), params)
    return controller.with_law(BatchLaw.of(controller.law))


def simulate_loop(params: VehicleParams, controller: VelocityController, plant: VehicleModel, profile: Profile,
                  *, duration_s: float, timing: LoopTiming | None = None, record: bool = False) -> LoopResult:
    """Run the sampled loop for B members (see the module docstring).

    ``controller``'s law may carry batched gains (B, n) and ``plant`` batched truth parameters (B, ...);
    each must have batch size B or none. ``profile`` gives ν_d (n,) or (B, n). The run starts at rest,
    level, with zero integral state, and lasts ``duration_s`` (rounded to whole control periods).
    """
    timing = timing or LoopTiming()
    law: VelocityLaw = controller.law
    n = law.model.n_dof
    dt = timing.dt_s
    steps = max(1, round(duration_s / dt))
    batch = _batch_size(law, plant, profile)
    sub_dt = dt / timing.plant_substeps
    tc = timing.thruster_time_constant_s
    decay = float(np.exp(-sub_dt / tc)) if tc > 0 else 0.0
    mean_weight = tc / sub_dt * (1.0 - decay) if tc > 0 else 0.0

    act = _Actuators(params, timing.thrust_resolution_N)
    state_major = plant.state_major if isinstance(plant, _PlantBatch) else None
    x_rows = np.zeros((STATE_SIZE, batch))      # state-major: the batched plants' own layout
    x_rows[Q_NB.start] = 1.0
    x = x_rows.T
    attitude_rows = np.empty((9, batch))
    tau_rows = np.empty((n, batch))
    state = controller.initial_state((batch,))
    lag = np.zeros((batch, act.n_channels if act.B is None else act.B.shape[1]))
    gap, mean = np.empty_like(lag), np.empty_like(lag)
    in_flight = [np.zeros((batch, act.n_channels)) for _ in range(timing.delay_samples)]   # oldest first
    previous = np.zeros((batch, act.n_channels))        # the command sent last period (for the variation)
    limit = np.asarray(params.max_twist, dtype=float)
    sp_period = None if timing.setpoint_rate_hz is None else 1.0 / timing.setpoint_rate_hz
    sp_value = sp_rate = np.zeros((batch, n))
    next_arrival, last_arrival = 0, None
    alpha_sp = 0.0 if sp_period is None else first_order_gain(params.derivative_cutoff_hz, sp_period)

    ise = np.zeros((batch, n))
    wrench_sq = np.zeros((batch, n))
    effort = np.zeros(batch)
    tv = np.zeros((batch, act.n_channels))
    sat_s = np.zeros(batch)
    err, square = np.empty((batch, n)), np.empty((batch, n))
    every_member = np.ones(batch, dtype=bool)    # never written: finite_rows is replaced, not updated
    change = np.empty((batch, act.n_channels))
    rec: dict[str, list[Array]] = {k: [] for k in ("nu_d", "nu", "tau_cmd", "tau", "commands")} if record else {}

    for k in range(steps):
        t = k * dt
        nu = law.model.reduce(x[:, NU])
        if state_major is None:
            R_NB = attitude_matrix(x)
        else:
            R_NB = state_major.attitude_rows(x_rows, attitude_rows).T.reshape(batch, 3, 3)
        if sp_period is None:
            nu_d, nu_d_dot = (np.broadcast_to(a, (batch, n)) for a in profile(t))
        else:
            while next_arrival * sp_period <= t + 1e-9 * dt:  # every setpoint sent by t_k has arrived
                value = np.clip(np.broadcast_to(profile(next_arrival * sp_period)[0], (batch, n)), -limit, limit)
                if last_arrival is not None:
                    sp_rate = sp_rate + alpha_sp * ((value - sp_value) / sp_period - sp_rate)
                sp_value, last_arrival = value, next_arrival
                next_arrival += 1
            nu_d, nu_d_dot = sp_value, sp_rate
        step = controller.compute(state, nu, R_NB, nu_d, nu_d_dot, dt)
        tau_cmd = step.law.tau
        finite = np.isfinite(tau_cmd)
        finite_rows: BoolArray = every_member if finite.all() else np.asarray(finite.all(axis=-1))
        if not finite_rows.all():
            tau_cmd = np.where(finite_rows[:, None], tau_cmd, 0.0)
        achieved, commands, saturated = act.command(tau_cmd)
        state = controller.advance(state, step, tau_cmd - achieved, dt)

        np.subtract(nu_d, nu, out=err)           # the sums below in the order of ``ise += err * err * dt``
        np.multiply(err, err, out=square)
        square *= dt
        ise += square
        np.multiply(achieved, achieved, out=square)
        square *= dt
        wrench_sq += square
        effort += np.mean(commands * commands, axis=-1) * dt
        np.subtract(commands, previous, out=change)
        np.abs(change, out=change)
        tv += change
        if saturated.any():       # else the sum gains exact zeros
            sat_s += saturated.any(axis=-1) * dt
        previous = commands
        if record:
            for key, value in (("nu_d", nu_d), ("nu", nu), ("tau_cmd", tau_cmd), ("tau", achieved),
                               ("commands", commands)):
                rec[key].append(np.array(value))

        in_flight.append(commands)
        applied = in_flight.pop(0)           # the command the actuators hold this period
        target = act.force_target(applied)
        for _ in range(timing.plant_substeps):
            np.subtract(lag, target, out=gap)    # mean = target + w·gap, lag = target + decay·gap
            np.multiply(gap, mean_weight, out=mean)
            mean += target
            np.multiply(gap, decay, out=lag)
            lag += target
            if state_major is None:
                x = step_plant(plant, x, act.wrench(mean), sub_dt)
            else:
                act.wrench_rows(mean, tau_rows)
                state_major.step(x_rows, tau_rows, sub_dt, out=x_rows)
        bad = ~np.isfinite(x).all(axis=-1) if state_major is None else ~np.isfinite(x_rows).all(axis=0)
        if bad.any():          # a diverged member is frozen at rest and reported as not finite
            finite_rows = finite_rows & ~bad
            x[bad] = 0.0
            x[bad, Q_NB.start] = 1.0
        if not finite_rows.all():
            ise[~finite_rows] = np.inf

    stats = LoopStats(duration_s=steps * dt, ise=ise, effort=effort, wrench_sq=wrench_sq, total_variation=tv,
                      saturated_s=sat_s, finite=np.asarray(np.isfinite(ise).all(axis=-1)))
    trace = None
    if record:
        trace = LoopTrace(t=np.arange(steps, dtype=float) * dt, **{k: np.array(v) for k, v in rec.items()})
    return LoopResult(stats=stats, trace=trace)


def _batch_size(law: VelocityLaw, plant: VehicleModel, profile: Profile) -> int:
    sizes = {law.gains.k_D.shape[0] if law.gains.k_D.ndim == 2 else 1,
             plant.M.shape[0] if plant.M.ndim == 3 else 1,
             np.atleast_2d(profile(0.0)[0]).shape[0]}
    sizes.discard(1)
    if len(sizes) > 1:
        raise ValueError(f"gains, plants and profile disagree on the batch size: {sorted(sizes)}")
    return sizes.pop() if sizes else 1


__all__ = ["NOMINAL", "BatchAllocator", "LoopResult", "LoopStats", "LoopTiming", "LoopTrace", "PlantCase",
           "Profile", "batched_law_controller", "simulate_loop", "truth_plants"]
