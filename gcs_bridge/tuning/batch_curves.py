"""`ThrustCurve` over batches of thrusters' forces and commands, with fewer numpy calls (pure numpy).

The batched loop calls the curves twice per period on (B, N) arrays. `ThrustCurve` checks its input for
non-finite values and interpolates the inverse on both branches before choosing one; here the loop's
inputs are finite by construction (it zeroes non-finite wrenches) and the two inverse branches are one
table (the branch below the deadband, then the one above, the 0 N point twice), so the inverse is one
`np.interp`. Per element numpy's interpolation evaluates the same segment formula on the same table
points, so the results are the curve's own doubles (tests/test_tuning.py checks equality).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.allocation import ThrustCurve

Array = NDArray[np.float64]


class BatchThrustCurve:
    """One `ThrustCurve`'s `force_from_command` and `command_from_force` for arrays of any shape."""

    def __init__(self, curve: ThrustCurve) -> None:
        (command, force, _), (force_min, force_max, zero_command, above, below) = curve.scalar_tables()
        self.command, self.force_N = np.array(command), np.array(force)
        self.force_min_N, self.force_max_N, self.zero_command = force_min, force_max, zero_command
        self._inverse_force = np.array(below[0] + above[0])
        self._inverse_command = np.array(below[1] + above[1])
        # np.interp holds the end values beyond the table: when the table spans exactly the force range
        # that is the clamp, and clamping then makes 0 N only from 0 N unless a bound is 0 N
        self._interp_clamps = bool(self._inverse_force[0] == force_min and self._inverse_force[-1] == force_max
                                   and force_min != 0.0 and force_max != 0.0)

    def force_from_command(self, commands: Array) -> Array:
        """Thrust (N) for normalised commands (np.interp clamps at the table ends)."""
        out: Array = np.interp(commands, self.command, self.force_N)
        return out

    def command_from_force(self, forces: Array) -> Array:
        """Normalised commands for thrusts (N): clamped to the curve's range, 0 N to the zero command."""
        clamped = np.minimum(np.maximum(forces, self.force_min_N), self.force_max_N)
        with np.errstate(divide="ignore", invalid="ignore"):      # the 0 N point twice: a zero-width segment
            out: Array = np.interp(clamped, self._inverse_force, self._inverse_command)
        out[clamped == 0.0] = self.zero_command
        return out

    def commands_sent(self, forces: Array, resolution_N: float) -> Array:
        """`command_from_force` of the forces the bridge sends: those below ``resolution_N`` in magnitude
        as 0 N (`ActuationChain`'s rule), in fewer passes over the array when the table allows."""
        if not self._interp_clamps:
            return self.command_from_force(np.where(np.abs(forces) < resolution_N, 0.0, forces))
        with np.errstate(divide="ignore", invalid="ignore"):
            out: Array = np.interp(forces, self._inverse_force, self._inverse_command)
        zero = np.abs(forces) < resolution_N if resolution_N > 0.0 else forces == 0.0
        np.putmask(out, zero, self.zero_command)
        return out


__all__ = ["BatchThrustCurve"]
