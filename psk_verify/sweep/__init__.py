"""Variant sweeps: a base case, the keys to vary, every variant verified (serially or on Dask).

``psk-verify sweep SWEEP.toml`` (README "Sweeps"). The sweep file is read by
:mod:`psk_verify.io.sweepfile`; :mod:`.run` runs the variants and writes the folder;
:mod:`.table` is sweep.csv / sweep.parquet; :mod:`.page` is sweep.html. The top layer:
it runs :func:`psk_verify.verify.verify`, like the CLI and the pytest plugin.
"""
from __future__ import annotations

from .run import EXECUTORS, SWEEP_FILES, VariantOutcome, VariantTask, prepare, run_sweep, run_variant

__all__ = ["run_sweep", "run_variant", "prepare", "VariantTask", "VariantOutcome", "SWEEP_FILES", "EXECUTORS"]
