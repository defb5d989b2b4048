"""The first-order filter behind every ν̇_d estimate: D(s) = s/(1 + s/ω_c), ω_c = 2π·cut-off.

Discretised exactly for an input held over the interval: one update ``y += α (x − y)`` with
α = 1 − e^(−ω_c·dt). The controller filters ν_d with it at the control period; the bridge filters the
difference quotient of successive setpoints with it at their arrival interval.
"""

from __future__ import annotations

import math


def first_order_gain(cutoff_hz: float, dt_s: float) -> float:
    """α = 1 − exp(−2π·cutoff·dt) ∈ [0, 1) for dt ≥ 0."""
    return -math.expm1(-2.0 * math.pi * cutoff_hz * dt_s)


__all__ = ["first_order_gain"]
