"""The batched truth plants, kept importable under the tuning package: they live in
`gcs_bridge.model.batch_plant` so that identification's validation (which may import the model only)
integrates through the same dynamics."""

from __future__ import annotations

from gcs_bridge.model.batch_plant import (
    BandedStack,
    BatchPlant,
    RowProducts,
    coriolis_weights,
    drag_weights,
    row_product_runs,
)

__all__ = ["BandedStack", "BatchPlant", "RowProducts", "coriolis_weights", "drag_weights", "row_product_runs"]
