"""Sweeps: many points of one task (track, diagnose, identify-train-track) over parameter
paths, run on Dask, one row per point in a Parquet dataset. See the README's "Sweeps"."""
