"""summary.json's reductions taken in blocks of rows (outmem): the same step, column and value
as the whole (N, k) table at once (numpy's argmin/argmax: first in row-major order, NaN first)."""
from __future__ import annotations

import numpy as np
import pytest

from psk_verify.report.records import any_columns
from psk_verify.report.summary import masked_extreme


@pytest.mark.parametrize("block", [1, 7, 1000, 10**9])
@pytest.mark.parametrize("arg, fill", [(np.argmin, np.inf), (np.argmax, -np.inf)])
@pytest.mark.parametrize("nan", [False, True])
def test_masked_extreme_is_numpy_on_the_whole_table(block, arg, fill, nan):
    rng = np.random.default_rng(block % 97 + nan)
    for trial in range(20):
        n, k = int(rng.integers(1, 3000)), int(rng.integers(1, 16))
        v = np.round(rng.normal(size=(n, k)), 1)  # ties: the first one is kept
        rows = rng.random(n) < 0.8
        if nan and trial % 2:
            v[rng.integers(0, n, 3), rng.integers(0, k, 3)] = np.nan
        whole = np.where(rows[:, None], v, fill)
        i, j = np.unravel_index(arg(whole), whole.shape)
        gi, gj, gv = masked_extreme(v, rows, fill, arg, block=block)
        assert (gi, gj) == (int(i), int(j))
        assert gv == whole[i, j] or (np.isnan(gv) and np.isnan(whole[i, j]))


@pytest.mark.parametrize("block", [1, 7, 1000, 10**9])
def test_any_columns_is_the_fancy_index(block):
    rng = np.random.default_rng(block % 101)
    flags = rng.random((2345, 30)) < 0.02
    for cols in ([], [3], [0, 5, 29], list(range(30))):
        want = flags[:, cols].any(axis=1) if cols else np.zeros(len(flags), bool)
        assert np.array_equal(any_columns(flags, cols, block=block), want)


def _worst_abs_whole(values, name, labels):
    """The whole-table form (as summary.py had it before outmem)."""
    v = np.abs(np.asarray(values, float))
    if v.size == 0 or not np.any(~np.isnan(v)):
        return None
    v = np.where(np.isnan(v), -1.0, v)
    i, j = np.unravel_index(np.argmax(v), v.shape)
    return {"value": float(v[i, j]), "step": int(i), name: labels[j]}


@pytest.mark.parametrize("block", [1, 7, 1000])
def test_worst_abs_and_nanmax_in_blocks(block, monkeypatch):
    from psk_verify.report import summary as S

    rng = np.random.default_rng(block)
    monkeypatch.setattr(S, "ROW_BLOCK", block)
    for trial in range(15):
        n = int(rng.integers(0, 2500))
        v = np.round(rng.normal(size=(n, 6)), 1)
        if trial % 3 == 1 and n:
            v[rng.random(v.shape) < 0.3] = np.nan
            v[int(rng.integers(0, n)), 2] = -np.inf  # inf kept (a move of no time)
        if trial % 3 == 2:
            v[:] = np.nan
        legs = list(range(1, 7))
        assert S._worst_abs(v, "leg", legs) == _worst_abs_whole(v, "leg", legs)
        fin = v[np.isfinite(v)]
        assert S._nanmax(v, block=block) == (float(fin.max()) if fin.size else 0.0)
