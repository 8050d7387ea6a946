"""The block thread pool: every block runs once, errors surface, forked children work."""
from __future__ import annotations

import multiprocessing as mp

import numpy as np
import pytest

from psk_verify.parallel import default_threads, for_blocks


def test_every_row_once_for_any_block_and_threads():
    for n, block, threads in ((0, 5, 2), (1, 5, 2), (17, 5, 2), (17, 17, 2), (1000, 7, 3), (10, 3, 1)):
        hits = np.zeros(n, int)

        def fn(a, b):
            hits[a:b] += 1

        for_blocks(fn, n, block, threads)
        assert (hits == 1).all(), (n, block, threads)


def test_an_error_in_a_block_is_raised():
    def fn(a, b):
        if a >= 20:
            raise ValueError(f"block {a}")

    with pytest.raises(ValueError, match="block 20"):
        for_blocks(fn, 100, 10, 2)


def test_threads_from_the_environment(monkeypatch):
    monkeypatch.setenv("PSK_VERIFY_THREADS", "3")
    assert default_threads() == 3
    monkeypatch.setenv("PSK_VERIFY_THREADS", "")
    assert default_threads() >= 1
    from psk_verify.errors import InputError

    for bad in ("zero", "0", "-1", "257", "100000"):  # refused, never a silent default (issue 18)
        monkeypatch.setenv("PSK_VERIFY_THREADS", bad)
        with pytest.raises(InputError, match="PSK_VERIFY_THREADS"):
            default_threads()


def _child_sum(n):
    out = np.zeros(n)

    def fn(a, b):
        out[a:b] = np.arange(a, b)

    for_blocks(fn, n, 10, 2)
    return float(out.sum())


def test_a_forked_child_gets_its_own_pool():
    """The pool's threads do not survive fork: without the at-fork reset the child hangs."""
    for_blocks(lambda a, b: None, 100, 10, 2)  # the parent's pool exists
    with mp.get_context("fork").Pool(1) as pool:
        res = pool.apply_async(_child_sum, (100,))
        assert res.get(timeout=60) == float(sum(range(100)))


def test_blocks_are_evened_out_between_threads():
    sizes = []
    for_blocks(lambda a, b: sizes.append(b - a), 10_000, 2048, 2)
    assert sorted(sizes) == [1665] + [1667] * 5  # 6 blocks, 3 a thread: 5 blocks of <= 2048 left one thread 3 of them
    sizes.clear()
    for_blocks(lambda a, b: sizes.append(b - a), 10_000, 2048, 1)
    assert sorted(sizes) == [1808] + [2048] * 4
