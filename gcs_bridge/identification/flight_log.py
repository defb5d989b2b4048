"""The bridge's step log (``gcs-bridge run --log FILE``) as identification reads it. Pure: text in, arrays out.

One row per actuator command the bridge sent; the columns are listed in docs/identification.md. What
identification needs from a row: the telemetry time (``time_usec``, the control clock, which is the
simulation time under ``sim-vehicle --lockstep``), the armed bit, the measured twist ν (``nu_*``), the
attitude quaternion q_NB (``q_w``..``q_z``), the setpoint ν_d (``nu_d_*``) and the wrench the thrusters
deliver for the channels sent (``tau_delivered_*``: the channels through the vehicle file's thrust
curves and effectiveness matrix, before the thrusters' own lag).

`DeliveredWrench` computes that last column for the writer, so the writer and the reader share one
definition.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.model import DOF_NAMES, WRENCH_NAMES, VehicleParams
from gcs_bridge.model.effectiveness import effectiveness_matrix
from gcs_bridge.model.kinematics import euler_from_quaternion, quaternion_from_euler, rotation_from_quaternion
from gcs_bridge.model.thrust_curve import ThrustCurve, ThrustCurveSet

Array = NDArray[np.float64]

QUATERNION_COLUMNS = ("q_w", "q_x", "q_y", "q_z")
EULER_COLUMNS = ("roll_rad", "pitch_rad", "yaw_rad")


class FlightLogError(ValueError):
    """A log that identification cannot use; the message names the log and what is wrong."""


def delivered_columns(dofs: Sequence[str]) -> list[str]:
    return [f"tau_delivered_{WRENCH_NAMES[DOF_NAMES.index(d)]}" for d in dofs]


def identification_columns(dofs: Sequence[str]) -> list[str]:
    """The columns the step log carries for identification (after its original ones)."""
    return [*delivered_columns(dofs), *QUATERNION_COLUMNS, *EULER_COLUMNS]


def quaternion_from_rotation(R_NB: Array) -> Array:
    """q_NB (4,), scalar first and ≥ 0, of a rotation matrix (through its ZYX Euler angles, which
    `quaternion_from_euler` turns back into the same rotation for every attitude)."""
    phi = math.atan2(R_NB[2, 1], R_NB[2, 2])
    theta = math.asin(max(-1.0, min(1.0, -R_NB[2, 0])))
    psi = math.atan2(R_NB[1, 0], R_NB[0, 0])
    return quaternion_from_euler(phi, theta, psi)


class DeliveredWrench:
    """τ the thrusters make for the channels sent: B · f(command) with the vehicle file's curves (a
    wrench box: channel × max_abs per DOF). Failed thrusters (``healthy`` False) make nothing."""

    def __init__(self, params: VehicleParams) -> None:
        self._n = len(params.dofs)
        self._box = params.wrench_box_max_abs
        if params.thrusters:
            self._B: Array | None = effectiveness_matrix([t.position_m for t in params.thrusters],
                                                         [t.axis for t in params.thrusters], params.dof_indices)
            table = params.thrust_curves
            self._curves: ThrustCurveSet | None = ThrustCurveSet(
                [ThrustCurve.from_table(table[t.curve].command, table[t.curve].force_N) for t in params.thrusters])
            self._esc = np.array([t.esc_index for t in params.thrusters])
            self._direction = np.array([float(t.direction) for t in params.thrusters])
        else:
            self._B = self._curves = None

    def of(self, channels: Array, armed: bool, healthy: NDArray[np.bool_] | None = None) -> Array:
        if not armed:
            return np.zeros(self._n)
        if self._B is None or self._curves is None:
            assert self._box is not None
            return np.asarray(channels[: self._n], dtype=float) * self._box
        forces = self._curves.force_from_command(channels[self._esc] * self._direction)
        if healthy is not None:
            forces = np.where(healthy, forces, 0.0)
        return np.asarray(self._B @ forces, dtype=float)


@dataclass(frozen=True, eq=False)
class FlightLog:
    """The armed samples of one log, one per telemetry time, in time order.

    ``t_s`` (T,) telemetry time; ``nu`` (T, n) measured twist; ``nu_d`` (T, n) setpoint; ``tau`` (T, n)
    delivered wrench; ``q_NB`` (T, 4); ``R_NB`` (T, 3, 3); all over ``dofs``.
    """

    name: str
    dofs: tuple[str, ...]
    t_s: Array
    nu: Array
    nu_d: Array
    tau: Array
    q_NB: Array

    @property
    def R_NB(self) -> Array:
        return rotation_from_quaternion(self.q_NB)

    @property
    def euler_rad(self) -> Array:
        return euler_from_quaternion(self.q_NB)

    def __len__(self) -> int:
        return len(self.t_s)

    def window(self, start: int, stop: int, name: str | None = None) -> FlightLog:
        return FlightLog(name or self.name, self.dofs, self.t_s[start:stop], self.nu[start:stop],
                         self.nu_d[start:stop], self.tau[start:stop], self.q_NB[start:stop])


def parse_flight_log(text: str | Iterable[str], name: str, dofs: Sequence[str]) -> FlightLog:
    """Read a step log (CSV text) for a vehicle with ``dofs``; keep armed rows, one per telemetry time.
    Raises FlightLogError (naming the log, the row or the missing column) for anything else."""
    lines = io.StringIO(text) if isinstance(text, str) else text
    try:
        return _parse(csv.reader(lines), name, dofs)
    except csv.Error as exc:
        raise FlightLogError(f"{name}: is not a CSV step log ({exc})") from None


def _parse(reader: Iterator[list[str]], name: str, dofs: Sequence[str]) -> FlightLog:
    header = next(reader, None)
    if not header:
        raise FlightLogError(f"{name}: is empty (no header line)")
    nu_cols = [f"nu_{d}" for d in dofs]
    nu_d_cols = [f"nu_d_{d}" for d in dofs]
    tau_cols = delivered_columns(dofs)
    needed = ["time_usec", "armed", *nu_cols, *nu_d_cols, *tau_cols, *QUATERNION_COLUMNS]
    index = {c: i for i, c in enumerate(header)}
    missing = [c for c in needed if c not in index]
    if missing:
        hint = (" (a log of a bridge without identification columns, or of another vehicle)"
                if any(c in missing for c in tau_cols) else "")
        raise FlightLogError(f"{name}: has no column {missing[0]}{hint}"
                             + (f"; also missing: {', '.join(missing[1:])}" if len(missing) > 1 else ""))
    columns = [index[c] for c in needed]
    rows: list[list[float]] = []
    last_usec = -1
    for line_no, row in enumerate(reader, start=2):
        if not row:
            continue
        try:
            values = [float(row[i]) for i in columns]
        except (IndexError, ValueError):
            raise FlightLogError(f"{name}: line {line_no} is not a row of numbers with {len(header)} "
                                 "columns") from None
        if not all(math.isfinite(v) for v in values):
            raise FlightLogError(f"{name}: line {line_no} holds a non-finite number")
        usec = int(values[0])
        if values[1] != 1.0 or usec <= last_usec:
            continue   # disarmed, or a re-sent command for telemetry already logged
        last_usec = usec
        rows.append(values)
    if len(rows) < 2:
        raise FlightLogError(f"{name}: has {len(rows)} armed samples; identification needs a flight")
    data = np.array(rows)
    n = len(dofs)
    q = data[:, 2 + 3 * n:2 + 3 * n + 4]
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    return FlightLog(name=name, dofs=tuple(dofs), t_s=data[:, 0] * 1e-6, nu=data[:, 2:2 + n],
                     nu_d=data[:, 2 + n:2 + 2 * n], tau=data[:, 2 + 2 * n:2 + 3 * n], q_NB=q)


__all__ = ["EULER_COLUMNS", "QUATERNION_COLUMNS", "DeliveredWrench", "FlightLog", "FlightLogError",
           "delivered_columns", "identification_columns", "parse_flight_log", "quaternion_from_rotation"]
