"""The chatter metric: actuator total variation per second, and the sample-to-sample band.

Both act on normalised actuator commands u (T, channels) ∈ [−1, 1] as the bridge sends them, one row
per control period. A smooth command that follows a smooth profile varies by a few full scales per
minute; a command that oscillates by ±a from one sample to the next adds 2a per sample, i.e. 2a·rate
per second (±0.1 at 500 Hz: 200 /s).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]

#: the bound `make demo` states and tests/test_tuning_chatter.py checks: worst channel, per second
DEMO_CHATTER_BOUND_PER_S = 1.0


def total_variation_per_s(commands: Array, duration_s: float) -> Array:
    """(channels,) Σ_k |u_k − u_k−1| / duration: full scales per second."""
    u = np.asarray(commands, dtype=float)
    tv: Array = np.abs(np.diff(u, axis=0)).sum(axis=0) / duration_s
    return tv


def step_band(commands: Array, percentile: float = 99.0) -> Array:
    """(channels,) the ``percentile`` of |u_k − u_k−1|: how far a command moves in one sample."""
    u = np.asarray(commands, dtype=float)
    band: Array = np.percentile(np.abs(np.diff(u, axis=0)), percentile, axis=0)
    return band


__all__ = ["DEMO_CHATTER_BOUND_PER_S", "step_band", "total_variation_per_s"]
