"""The block thread pool: every block runs once, errors surface, forked children work.
The cut's worker processes (worker_pool): small, quiet, without the parent's main module."""
from __future__ import annotations

import multiprocessing as mp
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from psk_verify.parallel import default_threads, for_blocks, forking_quietly, quiet_worker, worker_pool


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


# ----------------------------------------------------------------------------- worker processes
def _status(pid: int | str = "self") -> dict[str, str]:
    out = {}
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        key, _, value = line.partition(":")
        out[key] = value.strip()
    return out


def _worker_status() -> dict[str, str]:
    """Run in a worker: its /proc status."""
    return _status()


def _mask_has(hex_mask: str, sig: int) -> bool:
    return bool(int(hex_mask, 16) >> (int(sig) - 1) & 1)


def _rss_mb(st: dict[str, str]) -> float:
    return int(st["VmRSS"].split()[0]) / 1024


def test_the_cut_workers_do_not_carry_the_parent_memory():
    """A worker of worker_pool is the size of its own work: the parent holds 400 MB more than
    it does. The control is the former pool, forked from the parent: its worker's resident
    set counts those 400 MB (shared copy-on-write pages), so the measure can tell them apart."""
    ballast = np.ones(400 * 2**20 // 8)  # touched: resident in the parent
    parent = _rss_mb(_status())
    assert parent > 400 and ballast[-1] == 1.0
    pool = worker_pool(2)
    try:
        small = pool.starmap(_worker_status, [()] * 2, chunksize=1)
    finally:
        pool.close()
        pool.join()
    with forking_quietly():
        forked = mp.get_context("fork").Pool(1, initializer=quiet_worker)
    try:
        big = forked.apply(_worker_status)
    finally:
        forked.close()
        forked.join()
    assert _rss_mb(big) > 400  # the control: a forked worker carries the parent's pages
    assert all(_rss_mb(st) < 150 for st in small), [_rss_mb(st) for st in small]
    assert all(int(st["PPid"]) != os.getpid() for st in small)  # children of the fork server


def test_the_fork_server_and_the_workers_hold_the_stop_signals():
    """Issue 18: the fork server and the resource tracker never die of SIGINT/SIGTERM/SIGHUP
    (blocked or ignored: they end with the last process that uses them), and a worker, born with
    them blocked, ignores SIGINT (the parent stops the pool) and dies of SIGTERM/SIGHUP by
    the default action once quiet_worker has run."""
    from multiprocessing import forkserver, resource_tracker

    pool = worker_pool(2)
    try:
        st = pool.apply(_worker_status)
    finally:
        pool.close()
        pool.join()
    stops = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    for helper in (forkserver._forkserver._forkserver_pid, resource_tracker._resource_tracker._pid):
        st_h = _status(helper)  # the tracker ignores SIGINT/SIGTERM itself and unblocks them
        held = [_mask_has(st_h["SigBlk"], s) or _mask_has(st_h["SigIgn"], s) for s in stops]
        assert all(held), (helper, st_h["SigBlk"], st_h["SigIgn"])
    assert not any(_mask_has(st["SigBlk"], s) for s in stops), st["SigBlk"]
    assert _mask_has(st["SigIgn"], signal.SIGINT)
    assert not _mask_has(st["SigIgn"], signal.SIGTERM) and not _mask_has(st["SigIgn"], signal.SIGHUP)


@pytest.mark.skipif(sys.version_info[:2] not in __import__("psk_verify.parallel").parallel.LAUNCH_COPIED_FROM,
                    reason="the worker Popen without the parent's main is used only on the Pythons it was copied from")
def test_a_script_without_a_main_guard_runs_once(tmp_path):
    """multiprocessing's forkserver workers import the parent's main script first: a script
    with no ``if __name__ == "__main__":`` would run again in every worker (under the
    stdlib's Popen each worker appends its line and fails to start a pool of its own).
    worker_pool leaves the main module out: the script's top level runs once."""
    log = tmp_path / "runs.txt"
    script = tmp_path / "unguarded.py"
    script.write_text(
        "import os, sys\n"
        f"open({str(log)!r}, 'a').write(str(os.getpid()) + '\\n')\n"
        "from psk_verify.parallel import worker_pool\n"
        "pool = worker_pool(2)\n"
        "pids = set(pool.starmap(os.getpid, [()] * 4, chunksize=1))\n"
        "pool.close(); pool.join()\n"
        "print(len(pids))\n")
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parent.parent))
    r = subprocess.run([sys.executable, str(script)], env=env, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert 1 <= int(r.stdout) <= 2 and r.stderr == ""
    assert len(log.read_text().split()) == 1, log.read_text()
