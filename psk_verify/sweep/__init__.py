"""Variant sweeps: a base case, the keys to vary, every variant verified (serially or on Dask).

``psk-verify sweep SWEEP.toml`` (README "Sweeps"). The sweep file is read by
:mod:`psk_verify.io.sweepfile`; :mod:`.run` runs the variants and writes the folder;
:mod:`.table` is sweep.csv / sweep.parquet; :mod:`.page` is sweep.html. The top layer:
it runs :func:`psk_verify.verify.verify`, like the CLI and the pytest plugin.

Public names are re-exported lazily (PEP 562), as in the other subpackages.
"""
from ..lazy import lazy_exports

_EXPORTS = {
    'EXECUTORS': 'run',
    'SWEEP_FILES': 'run',
    'VariantOutcome': 'run',
    'VariantTask': 'run',
    'prepare': 'run',
    'run_sweep': 'run',
    'run_variant': 'run',
    'METRICS': 'table',
    'reason_kinds': 'table',
    'render_page': 'page',
}

__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
