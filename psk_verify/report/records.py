"""records: split from model.py (issue 12). TODO: say what this module is and why."""
from __future__ import annotations
import math
from typing import Any
import numpy as np

__all__ = ['THIN_ABOVE', 'THIN_COLUMNS', 'CHART_DECIMALS', 'MESH_FACES', 'any_columns', 'ROW_BLOCK']
THIN_ABOVE = 4000  # steps; shorter series are kept whole
THIN_COLUMNS = 1200  # M4 columns: pixel-exact up to this chart width
CHART_DECIMALS = 3
MESH_FACES = 6000  # per body / machined part, after decimation
PART_MESH_FACES = 20000



ROW_BLOCK = 65536
"""Steps taken at a time where a report record reduces an (N, k) table: the temporaries are
one block's, not N rows' (docs/decisions.md, outmem)."""


# ----------------------------------------------------------------------------- helpers
def any_columns(flags: np.ndarray, cols, block: int = ROW_BLOCK) -> np.ndarray:
    """(N,) bool: any of the columns ``cols`` of the (N, k) table ``flags`` is set, taken
    ``block`` rows at a time (``flags[:, cols]`` would copy N x len(cols) first)."""
    flags = np.asarray(flags)
    cols = list(cols)
    n = flags.shape[0]
    out = np.zeros(n, bool)
    if not cols:
        return out
    b = max(1, int(block))
    for a in range(0, n, b):
        out[a:a + b] = flags[a:a + b][:, cols].any(axis=1)
    return out


def round_nested(a: Any, nd: int = CHART_DECIMALS) -> Any:
    """Round to ``nd`` decimals as nested lists; NaN/inf -> None; -0.0 -> 0.0."""
    a = np.asarray(a, float)
    r = np.round(a, nd) + 0.0
    out = r.tolist()
    if np.isfinite(r).all():
        return out
    mask = ~np.isfinite(r)
    flat = r.ravel().tolist()
    for i in np.flatnonzero(mask.ravel()):
        flat[i] = None
    return np.asarray(flat, dtype=object).reshape(r.shape).tolist()


def round_finite(x: Any, nd: int = 6) -> float | None:
    """A scalar rounded to ``nd`` decimals for the report's JSON; NaN/inf -> None; -0.0 -> 0.0."""
    x = float(x)
    if not math.isfinite(x):
        return None
    return round(x, nd) + 0.0


def json_safe(x: Any) -> Any:
    """JSON-safe copy: numpy scalars/arrays to Python, NaN/inf to None, tuples to lists."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, np.ndarray):
        return json_safe(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return round_finite(x, 9)
    if x is None or isinstance(x, str):
        return x
    return str(x)


_TIME_KEYS = frozenset({"timing", "timings", "timings_s", "seconds", "run"})


def without_times(x: Any) -> Any:
    """A copy without wall-clock figures (keys ``timing``, ``timings``, ``seconds``,
    ``run`` or ending in ``_s``): the report is byte-identical across identical runs."""
    if isinstance(x, dict):
        return {k: without_times(v) for k, v in x.items() if not (k in _TIME_KEYS or str(k).endswith("_s"))}
    if isinstance(x, list):
        return [without_times(v) for v in x]
    return x
