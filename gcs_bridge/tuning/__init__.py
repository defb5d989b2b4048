"""Gain tuning: the batched sampled-loop simulator, the tuning objective over perturbed plants, and the
differential-evolution search behind `gcs-bridge tune` (docs/tuning.md).

The simulator is the public API other tools build on (identification's validation, the comparison of
the laws)::

    from gcs_bridge.tuning import LoopTiming, PlantCase, batched_law_controller, simulate_loop, truth_plants

    controller = batched_law_controller("transformed", params, model, k_D, k_I, Lambda)   # gains (B, n)
    plants = truth_plants(model, [PlantCase("heavy", damping_scale=1.3)] * B)            # or one model
    result = simulate_loop(params, controller, plants, profile, duration_s=10.0, timing=LoopTiming())
    result.stats.rms_error, result.stats.chatter_per_s                                    # (B, n), (B,)

`sampled_loop`, `objective`, `search`, `profiles` and `chatter` are pure (no clocks, no files);
`command` (the CLI) and `report` (the files) are the shell.
"""

from gcs_bridge.tuning.sampled_loop import (
    NOMINAL,
    BatchAllocator,
    LoopResult,
    LoopStats,
    LoopTiming,
    LoopTrace,
    PlantCase,
    batched_law_controller,
    simulate_loop,
    truth_plants,
)

__all__ = ["NOMINAL", "BatchAllocator", "LoopResult", "LoopStats", "LoopTiming", "LoopTrace", "PlantCase",
           "batched_law_controller", "simulate_loop", "truth_plants"]
