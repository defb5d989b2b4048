"""The discrete velocity controller: law (11) plus its integral state, setpoint differentiation and
anti-windup, with all state passed in and returned (nothing is mutated), so a run can be replayed.

One control period is two calls, because anti-windup needs the allocator's answer::

    step = controller.compute(state, nu, R_NB, nu_d, nu_d_dot, dt)   # τ with the current z
    result = allocator.allocate(step.law.tau)
    state = controller.advance(state, step, result.wrench_unallocated, dt)

z is the integral of ν̃ (eq. 12), integrated with forward Euler at the control period.

Anti-windup (``"conditional"``, conditional integration): a DOF stops integrating while the allocator
could not deliver its wrench *and* integrating would push τ further in the undelivered direction, i.e.
while sign(Δτ_i) = sign((∂τ/∂z · ν̃)_i) with Δτ the unallocated wrench. It resumes as soon as either
changes. Integrating a saturated DOF only grows a z that must later be unwound through the error (the
classic wind-up overshoot); freezing it keeps s = ν̃ + Λz honest. ``"none"`` integrates always.

ν̇_d: the setpoint source's feed-forward when it gives one, else the derivative of ν_d through a
first-order filter of `rate_filter`, D(s) = s/(1 + s/ω_c), ω_c = 2π·cut-off, discretised exactly for a held input.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.control.law import LawOutput, VelocityLaw
from gcs_bridge.control.rate_filter import first_order_gain
from gcs_bridge.model.straight_line import array_of, compile_function, unpack

Array = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

ANTI_WINDUP_MODES = ("conditional", "none")


@dataclass(frozen=True, eq=False)
class ControllerState:
    """Controller memory between periods; reduced-DOF vectors (..., n)."""

    z: Array                       # ∫ ν̃ dt (eq. 12)
    integrating: BoolArray         # DOFs whose integrator runs (anti-windup)
    setpoint_filtered: Array | None  # low-pass state of ν_d for its derivative; None before the first sample
    setpoint_rate: Array           # last ν̇_d estimate (held when dt <= 0)

    @classmethod
    def of(cls, z: Array, integrating: BoolArray, setpoint_filtered: Array | None,
           setpoint_rate: Array) -> ControllerState:
        """The constructor's object without a frozen __init__'s per-field object.__setattr__ (hot path)."""
        out = object.__new__(cls)
        out.__dict__.update(z=z, integrating=integrating, setpoint_filtered=setpoint_filtered,
                            setpoint_rate=setpoint_rate)
        return out


@dataclass(frozen=True, eq=False)
class ControlStep:
    """What `compute` produced: the law's output and the filter state to commit in `advance`."""

    law: LawOutput
    nu_d_dot: Array
    setpoint_filtered: Array

    @classmethod
    def of(cls, law: LawOutput, nu_d_dot: Array, setpoint_filtered: Array) -> ControlStep:
        """The constructor's object without a frozen __init__'s per-field object.__setattr__ (hot path)."""
        out = object.__new__(cls)
        out.__dict__.update(law=law, nu_d_dot=nu_d_dot, setpoint_filtered=setpoint_filtered)
        return out


class VelocityController:
    """Law (11) with integral state, ν̇_d estimation and anti-windup; pure."""

    def __init__(self, law: VelocityLaw, *, derivative_cutoff_hz: float = 5.0,
                 anti_windup: str = "conditional", unallocated_tolerance: float = 1e-6) -> None:
        if anti_windup not in ANTI_WINDUP_MODES:
            raise ValueError(f"anti_windup must be one of {ANTI_WINDUP_MODES}, got {anti_windup!r}")
        if not (math.isfinite(derivative_cutoff_hz) and derivative_cutoff_hz > 0):
            raise ValueError("derivative_cutoff_hz must be finite and positive")
        self.law = law
        self.derivative_cutoff_hz = derivative_cutoff_hz
        self.anti_windup = anti_windup
        self.unallocated_tolerance = unallocated_tolerance
        self._masks: dict[tuple[int, ...], BoolArray] = {}
        self._mask_code: tuple[float, Callable[..., list[bool] | None]] | None = None

    @property
    def n_dof(self) -> int:
        return self.law.model.n_dof

    def _all_true(self, shape: tuple[int, ...]) -> BoolArray:
        """A shared read-only all-True mask (states are never mutated, so one array serves all)."""
        cached = self._masks.get(shape)
        if cached is None:
            cached = np.ones(shape, dtype=bool)
            cached.flags.writeable = False
            self._masks[shape] = cached
        return cached

    def initial_state(self, batch_shape: tuple[int, ...] = ()) -> ControllerState:
        """Zero integral, all integrators running, no setpoint seen yet."""
        shape = (*batch_shape, self.n_dof)
        return ControllerState(z=np.zeros(shape), integrating=np.ones(shape, dtype=bool),
                               setpoint_filtered=None, setpoint_rate=np.zeros(shape))

    def with_law(self, law: VelocityLaw) -> VelocityController:
        """The same controller settings around another law (gains changed live, controller swapped)."""
        return VelocityController(law, derivative_cutoff_hz=self.derivative_cutoff_hz,
                                  anti_windup=self.anti_windup, unallocated_tolerance=self.unallocated_tolerance)

    def compute(self, state: ControllerState, nu: Array, R_NB: Array, nu_d: Array,
                nu_d_dot: Array | None, dt: float) -> ControlStep:
        """τ for this period. ``nu_d_dot`` None means: estimate it from the ν_d stream. dt (s) is the time
        since the previous call; dt <= 0 (a repeated or backward timestamp) holds the last estimate."""
        if self.law.scalar_wrench is not None and nu.ndim == 1 and np.ndim(nu_d) == 1 and state.z.ndim == 1:
            return self._compute_one(state, nu, R_NB, nu_d, nu_d_dot, dt)
        filtered = state.setpoint_filtered
        if nu_d_dot is None:
            if filtered is None:
                filtered, rate = np.array(nu_d, dtype=float), np.zeros_like(nu_d, dtype=float)
            elif dt > 0:
                alpha = first_order_gain(self.derivative_cutoff_hz, dt)
                new_filtered = filtered + alpha * (nu_d - filtered)
                rate = (new_filtered - filtered) / dt
                filtered = new_filtered
            else:
                rate = state.setpoint_rate
            nu_d_dot = rate
        else:
            filtered = np.array(nu_d, dtype=float)
        z_dot = (nu_d - nu) * state.integrating
        law_out = self.law.wrench(nu, R_NB, nu_d, nu_d_dot, state.z, z_dot)
        return ControlStep(law=law_out, nu_d_dot=np.asarray(nu_d_dot, dtype=float), setpoint_filtered=filtered)

    def _compute_one(self, state: ControllerState, nu: Array, R_NB: Array, nu_d: Array,
                     nu_d_dot: Array | None, dt: float) -> ControlStep:
        """`compute` for one vehicle in scalar code (the same operations in the same order), with one
        conversion to numpy at the end."""
        nu_l = nu.tolist()
        filtered = state.setpoint_filtered
        flat = self.compute_lists(
            nu_l, np.asarray(nu_d, dtype=float).tolist(), None if nu_d_dot is None else
            np.asarray(nu_d_dot, dtype=float).tolist(), state.z.tolist(), state.integrating.tolist(),
            None if filtered is None else filtered.tolist(), state.setpoint_rate.tolist(), R_NB[2].tolist(), dt)
        n = len(nu_l)
        out = array_of(flat[:7 * n])
        law_out = LawOutput.of(out[:n], nu, out[n:2 * n], out[2 * n:3 * n], out[3 * n:4 * n], out[4 * n:5 * n])
        return ControlStep.of(law_out, out[5 * n:6 * n], out[6 * n:])

    def compute_lists(self, nu: list[float], nu_d: list[float], nu_d_dot: list[float] | None, z: list[float],
                      integrating: list[bool], filtered: list[float] | None, last_rate: list[float],
                      down: list[float], dt: float) -> list[float]:
        """`compute` and `advance`'s integration for one vehicle on lists (the state's fields as lists,
        ``down`` = R_NB[2, :]): [τ, ν̃, s, ν_r, ν̇_r, ν̇_d, setpoint filter, z after the period] flattened
        (`VelocityLaw.scalar_period`). Needs a one-vehicle law."""
        period = self.law.scalar_period
        assert period is not None
        alpha = first_order_gain(self.derivative_cutoff_hz, dt) if nu_d_dot is None and filtered is not None \
            and dt > 0 else 0.0
        return period(nu, nu_d, nu_d_dot, filtered, last_rate, alpha, dt, z, integrating, down, max(dt, 0.0))

    def integration_mask(self, step: ControlStep, unallocated: Array | None) -> BoolArray:
        """Which DOFs integrate given the wrench the allocator could not deliver (see module docstring)."""
        nu_error = step.law.nu_error
        if self.anti_windup == "none" or unallocated is None:
            return self._all_true(nu_error.shape)
        if self.law.scalar_integral_push is not None and nu_error.ndim == 1 and unallocated.ndim == 1:
            return self._mask_one(step, unallocated)
        short = np.abs(unallocated) > self.unallocated_tolerance * (1.0 + np.abs(step.law.tau))
        if not short.any():
            return self._all_true(nu_error.shape)
        tau_push = self.law.integral_push(step.law.nu, nu_error)
        pushes_further: BoolArray = np.sign(unallocated) == np.sign(tau_push)
        return ~(short & pushes_further)

    def _mask_one(self, step: ControlStep, unallocated: Array) -> BoolArray:
        """`integration_mask` for one vehicle in scalar code (the same comparisons)."""
        mask = self.mask_lists(step.law.nu.tolist(), step.law.nu_error.tolist(), step.law.tau.tolist(),
                               unallocated.tolist())
        return self._all_true(step.law.nu_error.shape) if mask is None else np.array(mask)

    def mask_lists(self, nu: list[float], nu_error: list[float], tau: list[float],
                   unallocated: list[float] | None) -> list[bool] | None:
        """`integration_mask` for one vehicle on lists; None means every DOF integrates."""
        if self.anti_windup == "none" or unallocated is None:
            return None
        push_of = self.law.scalar_integral_push
        assert push_of is not None
        code, tol = self._mask_code, self.unallocated_tolerance
        if code is None or code[0] != tol:
            code = self._mask_code = (tol, _straight_line_mask(len(tau), tol))
        return code[1](unallocated, tau, nu, nu_error, push_of)

    def all_integrating(self, n: int) -> BoolArray:
        """The shared read-only mask of a state whose every DOF integrates."""
        return self._all_true((n,))

    @staticmethod
    def integrate_lists(z: list[float], nu_error: list[float], integrating: list[bool], dt: float) -> list[float]:
        """`advance`'s integration of z for one vehicle on lists (the same operations)."""
        h = max(dt, 0.0)
        return [zi + h * e * i for zi, e, i in zip(z, nu_error, integrating, strict=True)]

    def advance(self, state: ControllerState, step: ControlStep, unallocated: Array | None,
                dt: float) -> ControllerState:
        """Commit one period: integrate z over dt with the mask `compute` used (so z advances by exactly
        the ż that entered ν̇_r), then decide from this period's allocation which DOFs integrate next."""
        if state.z.ndim == 1:   # one vehicle: scalar code, the same operations in the same order
            z = np.array(self.integrate_lists(state.z.tolist(), step.law.nu_error.tolist(),
                                              state.integrating.tolist(), dt))
        else:
            z = state.z + max(dt, 0.0) * step.law.nu_error * state.integrating
        integrating = self.integration_mask(step, unallocated)
        return ControllerState.of(z, integrating, step.setpoint_filtered, step.nu_d_dot)


def _straight_line_mask(n: int, tol: float) -> Callable[..., list[bool] | None]:
    """`VelocityController.mask_lists` as compiled straight-line code, ``f(unallocated, τ, ν, ν̃, push)``
    with the tolerance as a literal: the same comparisons, np.sign(a) == np.sign(b) written out for
    floats (NaN equals nothing), ``push`` (the law's scalar integral push) called only when a DOF falls
    short."""
    u, t, sh, p = ([f"{x}{i}" for i in range(n)] for x in ("u", "t", "sh", "p"))
    one = "," if n == 1 else ""
    body = [unpack(u, "unallocated"), unpack(t, "tau")]
    body += [f"{sh[i]} = abs({u[i]}) > {tol!r} * (1.0 + abs({t[i]}))" for i in range(n)]
    body += [f"if not ({' or '.join(sh)}):", "    return None", f"{', '.join(p)}{one} = push(nu, nu_error)"]
    same = [f"({u[i]} == {u[i]} and {p[i]} == {p[i]} and ({u[i]} > 0) - ({u[i]} < 0) == ({p[i]} > 0) - ({p[i]} < 0))"
            for i in range(n)]
    body.append(f"return [{', '.join(f'not ({sh[i]} and {same[i]})' for i in range(n))}]")
    mask: Callable[..., list[bool] | None] = compile_function(
        "integration_mask", ["unallocated", "tau", "nu", "nu_error", "push"], body)
    return mask
