"""Piecewise-linear thruster curves: normalised command (-1..1) <-> thrust force (N)."""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass, field
from math import isfinite
from typing import Any, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["ThrustCurve", "ThrustCurveSet"]

Array = NDArray[np.float64]
ArrayInput = NDArray[Any] | Sequence[float]  # what the array overloads accept; a 0-d array still gives a float


def _finite_input(x: ArrayLike, name: str) -> Array:
    a = np.asarray(x, dtype=float)
    if not np.isfinite(a).all():
        raise ValueError(f"{name} must be finite; got {x!r}.")
    return a


def _out(x: Array) -> float | Array:
    return float(x) if x.ndim == 0 else x


_Table = tuple[list[float], list[float], list[float]]  # xp, fp, slopes of one piecewise-linear branch


def _table(xp: Array, fp: Array) -> _Table:
    x, f = xp.tolist(), fp.tolist()
    return x, f, [(f[j + 1] - f[j]) / (x[j + 1] - x[j]) for j in range(len(x) - 1)]


def _interp(x: float, table: _Table) -> float:
    """np.interp(x, xp, fp) for one float, case by case as numpy's arr_interp computes it (so the result
    is the same double): clamped at the ends, exact at the table points, else slope·(x − xp_j) + fp_j."""
    xp, fp, slopes = table
    if x <= xp[0]:
        return fp[0]
    if x >= xp[-1]:
        return fp[-1]
    j = bisect_right(xp, x) - 1
    if xp[j] == x:
        return fp[j]
    return slopes[j] * (x - xp[j]) + fp[j]


def _interp_lines(x: str, out: str, table: _Table, indent: str) -> list[str]:
    """`_interp` of the float named ``x`` into ``out`` as source lines with the table as literals:
    bisect_right(xp, x) - 1 is the first j with x < xp[j + 1], found by comparing in order."""
    xp, fp, slopes = table
    lines = [f"if {x} <= {xp[0]!r}:", f"    {out} = {fp[0]!r}", f"elif {x} >= {xp[-1]!r}:", f"    {out} = {fp[-1]!r}"]
    for j in range(len(xp) - 1):
        lines += [f"elif {x} < {xp[j + 1]!r}:",
                  f"    {out} = {fp[j]!r} if {x} == {xp[j]!r} else {slopes[j]!r} * ({x} - {xp[j]!r}) + {fp[j]!r}"]
    return [indent + line for line in lines]


@dataclass(frozen=True, slots=True, eq=False)
class ThrustCurve:
    """One thruster's static curve, from a table.

    command: (K,) strictly increasing normalised commands, from -1 to 1.
    force_N: (K,) monotone non-decreasing thrust, N; contains 0; a flat run of zeros is the deadband.

    Both directions are piecewise-linear through the table points and exact at them. Where the curve is
    flat (deadband, plateaus) the inverse picks the table command nearest to 0 (least effort). Inputs
    beyond the table are clamped; non-finite inputs raise ValueError. Scalars in, floats out; arrays in,
    arrays of the same shape out. Equality and hashing go by the table values.
    """

    command: Array
    force_N: Array
    _zero_command: float = field(init=False, repr=False)
    _pos: tuple[Array, Array] = field(init=False, repr=False)  # (forces >= 0, commands)
    _neg: tuple[Array, Array] = field(init=False, repr=False)  # (forces <= 0, commands)

    def __post_init__(self) -> None:
        c = np.array(self.command, dtype=float)
        fo = np.array(self.force_N, dtype=float)
        if c.ndim != 1 or c.shape != fo.shape or c.size < 2:
            raise ValueError("command and force_N must be 1-D tables of the same length, at least 2 points.")
        if not (np.isfinite(c).all() and np.isfinite(fo).all()):
            raise ValueError("command and force_N must be finite.")
        if (np.diff(c) <= 0).any():
            raise ValueError("command must be strictly increasing.")
        if c[0] != -1.0 or c[-1] != 1.0:
            raise ValueError(f"command must run from -1 to 1; got {c[0]} .. {c[-1]}.")
        if (np.diff(fo) < 0).any():
            raise ValueError("force_N must be monotone non-decreasing in the command.")
        zeros = np.flatnonzero(fo == 0.0)
        if zeros.size == 0:
            raise ValueError("force_N must contain a 0 N point (the zero crossing or the deadband).")
        for a in (c, fo):
            a.setflags(write=False)
        i0, i1 = int(zeros[0]), int(zeros[-1])  # contiguous by monotonicity
        # Inverse branches with one command per force level: nearest to zero wins on flat runs.
        pf, pi = np.unique(fo[i1:], return_index=True)  # first occurrence = smallest command
        nf = fo[: i0 + 1]
        keep = np.append(nf[1:] != nf[:-1], True)  # last occurrence = command nearest zero
        set_ = object.__setattr__
        set_(self, "command", c)
        set_(self, "force_N", fo)
        set_(self, "_zero_command", float(min(max(0.0, c[i0]), c[i1])))
        set_(self, "_pos", (pf, c[i1:][pi]))
        set_(self, "_neg", (nf[keep], c[: i0 + 1][keep]))

    @classmethod
    def from_table(cls, command: ArrayLike, force_N: ArrayLike) -> ThrustCurve:
        """Build from a (command, force_N) table; raises ValueError with the reason if it is invalid."""
        return cls(np.asarray(command, dtype=float), np.asarray(force_N, dtype=float))

    @property
    def force_min_N(self) -> float:
        return float(self.force_N[0])

    @property
    def force_max_N(self) -> float:
        return float(self.force_N[-1])

    @overload
    def force_from_command(self, command: float) -> float: ...
    @overload
    def force_from_command(self, command: ArrayInput) -> Array: ...

    def force_from_command(self, command: float | ArrayInput) -> float | Array:
        """Thrust (N) for normalised command(s); commands are clamped to [-1, 1]."""
        c = _finite_input(command, "command")
        return _out(np.interp(c, self.command, self.force_N))  # np.interp clamps at the table ends

    @overload
    def command_from_force(self, force_N: float) -> float: ...
    @overload
    def command_from_force(self, force_N: ArrayInput) -> Array: ...

    def command_from_force(self, force_N: float | ArrayInput) -> float | Array:
        """Normalised command(s) for thrust(s) in N; forces are clamped to [force_min_N, force_max_N].

        0 N maps to command 0 if it lies in the deadband, else to the deadband edge nearest 0. A positive
        force is interpolated on the branch above the deadband, a negative one on the branch below.
        """
        fo = np.minimum(np.maximum(_finite_input(force_N, "force_N"), self.force_N[0]), self.force_N[-1])
        out = np.where(fo > 0, np.interp(fo, *self._pos), np.interp(fo, *self._neg))
        return _out(np.where(fo == 0, self._zero_command, out))

    def scalar_tables(self) -> tuple[_Table, tuple[float, float, float, _Table, _Table]]:
        """The curve as lists for scalar evaluation: the forward table (command -> force), and for the
        inverse the force bounds, the command for 0 N and the two branch tables (force -> command)."""
        return (_table(self.command, self.force_N),
                (self.force_min_N, self.force_max_N, self._zero_command, _table(*self._pos), _table(*self._neg)))

    def _key(self) -> tuple[bytes, bytes]:
        return self.command.tobytes(), self.force_N.tobytes()

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ThrustCurve) and self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())


class ThrustCurveSet:
    """One curve per thruster, applied to (N,) vectors.

    One vehicle's N thrusters are evaluated in scalar code, thruster by thruster: for N ~ 8 that is
    several times faster than the ~10 small numpy calls of the array form, and gives the same doubles.
    """

    __slots__ = ("_forward", "_inverse", "curves", "force_max_N", "force_min_N")

    def __init__(self, curves: Sequence[ThrustCurve]) -> None:
        self.curves = tuple(curves)
        if not self.curves or not all(isinstance(c, ThrustCurve) for c in self.curves):
            raise ValueError("ThrustCurveSet needs a non-empty sequence of ThrustCurve.")
        self.force_min_N = np.array([c.force_min_N for c in self.curves])
        self.force_max_N = np.array([c.force_max_N for c in self.curves])
        self.force_min_N.setflags(write=False)
        self.force_max_N.setflags(write=False)
        # scalar tables per thruster for the one-vector hot path (see `_interp`)
        self._forward = [c.scalar_tables()[0] for c in self.curves]
        self._inverse = [c.scalar_tables()[1] for c in self.curves]

    def __len__(self) -> int:
        return len(self.curves)

    def _scalars(self, x: ArrayLike, name: str) -> list[float]:
        values = np.asarray(x, dtype=float)
        if values.shape != (len(self.curves),):
            raise ValueError(f"expected shape ({len(self.curves)},); got {values.shape}.")
        listed: list[float] = values.tolist()
        if not all(isfinite(v) for v in listed):
            raise ValueError(f"{name} must be finite; got {x!r}.")
        return listed

    def force_from_command(self, commands: ArrayLike) -> Array:
        """(N,) thrust, N, for (N,) normalised commands (`ThrustCurve.force_from_command` per thruster,
        in scalar code: the same doubles as np.interp, without its per-call overhead)."""
        return np.array(self.force_from_command_list(self._scalars(commands, "command")))

    def force_from_command_list(self, commands: list[float]) -> list[float]:
        """`force_from_command` on a list of N finite floats (not checked), for scalar hot paths."""
        return [_interp(c, table) for c, table in zip(commands, self._forward, strict=True)]

    def command_from_force(self, forces_N: ArrayLike) -> Array:
        """(N,) normalised commands for (N,) thrusts, N (`ThrustCurve.command_from_force` per thruster,
        in scalar code: the same doubles)."""
        return np.array(self.command_from_force_list(self._scalars(forces_N, "force_N")))

    def straight_line_forces(self, commands: Sequence[str], forces: Sequence[str]) -> list[str]:
        """Source lines setting ``forces[k]`` to `force_from_command` of the finite float named
        ``commands[k]`` (`_interp` on the forward table, written out as in `straight_line_commands`)."""
        lines = []
        for c, f, table in zip(commands, forces, self._forward, strict=True):
            lines += _interp_lines(c, f, table, "")
        return lines

    def straight_line_commands(self, forces: Sequence[str], commands: Sequence[str]) -> list[str]:
        """Source lines (for `gcs_bridge.model.straight_line`) setting ``commands[k]`` to
        `command_from_force` of the finite float named ``forces[k]``: the same clamp, branch and
        interpolation as `_interp`, its table search written as a chain of comparisons with the table
        values as literals (so the same doubles)."""
        lines = []
        for f, c, (lo, hi, zero, pos, neg) in zip(forces, commands, self._inverse, strict=True):
            lines += [f"if {f} < {lo!r}:", f"    {f} = {lo!r}", f"elif {f} > {hi!r}:", f"    {f} = {hi!r}",
                      f"if {f} > 0:", *_interp_lines(f, c, pos, "    "), f"elif {f} < 0:",
                      *_interp_lines(f, c, neg, "    "), "else:", f"    {c} = {zero!r}"]
        return lines

    def command_from_force_list(self, forces_N: list[float]) -> list[float]:
        """`command_from_force` on a list of N finite floats (not checked), for scalar hot paths."""
        out = []
        for f, (lo, hi, zero, pos, neg) in zip(forces_N, self._inverse, strict=True):
            f = lo if f < lo else hi if f > hi else f
            out.append(_interp(f, pos) if f > 0 else _interp(f, neg) if f < 0 else zero)
        return out
