"""Gain tuning: the batched sampled-loop simulator, the tuning objective over perturbed plants, and the
differential-evolution search behind `gcs-bridge tune`. Pure: no files, no clocks (the CLI injects both)."""
