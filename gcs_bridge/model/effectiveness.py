"""Thruster effectiveness (configuration) matrix.

Body frame FRD, origin at the body reference point CO; wrench order is Fossen's [X, Y, Z, K, M, N].
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["effectiveness_matrix"]


def effectiveness_matrix(positions_m: ArrayLike, axes: ArrayLike,
                         dof_indices: Iterable[int] = range(6)) -> NDArray[np.float64]:
    """Map thruster forces to the body wrench: ``tau = B @ f``.

    Args:
        positions_m: (N, 3) thrust application points in the body frame, m.
        axes: (N, 3) unit directions of positive thrust in the body frame.
        dof_indices: rows to keep, indices into [X, Y, Z, K, M, N]; e.g. ``(0, 1, 5)`` for a
            surge-sway-yaw model.

    Returns:
        B, shape (len(dof_indices), N). Column i is ``[e_i; r_i x e_i]`` (force in N per N, moment
        about CO in N·m per N) restricted to ``dof_indices``.

    Raises:
        ValueError: wrong shapes, non-finite values, an axis that is not unit length (tolerance 1e-6),
            or a DOF index outside 0..5 / repeated.
    """
    r = np.asarray(positions_m, dtype=float)
    e = np.asarray(axes, dtype=float)
    if r.ndim != 2 or r.shape[1] != 3 or e.shape != r.shape:
        raise ValueError(f"positions_m and axes must both have shape (N, 3); got {r.shape} and {e.shape}.")
    if not (np.isfinite(r).all() and np.isfinite(e).all()):
        raise ValueError("positions_m and axes must be finite.")
    if not np.allclose(np.linalg.norm(e, axis=1), 1.0, rtol=0.0, atol=1e-6):
        raise ValueError("every thruster axis must be a unit vector (normalise it when loading).")
    rows = tuple(int(i) for i in dof_indices)
    if len(rows) == 0 or len(set(rows)) != len(rows) or not all(0 <= i < 6 for i in rows):
        raise ValueError(f"dof_indices must be distinct indices in 0..5; got {rows}.")
    full = np.vstack((e.T, np.cross(r, e).T))  # (6, N)
    return full[list(rows), :]
