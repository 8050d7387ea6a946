"""Blocks of independent rows on both cores, with threads.

numpy releases the GIL inside its element-wise loops and LAPACK calls, so two
threads working on cache-sized blocks of a batch run nearly twice as fast as one
on the 2-core target machine, without the copying (and the fork) of processes.
Every row is computed independently of the blocking, so neither the block size
nor the number of threads changes a value: results are bit-identical to a
single-threaded run (tested).
"""
from __future__ import annotations

import contextlib
import os
import signal
from concurrent.futures import ThreadPoolExecutor
from typing import Callable

__all__ = ["default_threads", "for_blocks", "forking_quietly", "quiet_worker"]

_STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, n))


@contextlib.contextmanager
def forking_quietly():
    """Block SIGINT/SIGTERM/SIGHUP in this thread while worker processes are forked,
    so that none reaches a child before :func:`quiet_worker` has set its handlers
    (a child inherits the parent's handlers, which raise). Signals that arrive
    meanwhile are delivered to the parent when the block ends."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, _STOP_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def quiet_worker() -> None:
    """Initializer of the cut's worker processes: a worker ends quietly.

    Ctrl-C reaches the whole process group: the worker ignores SIGINT and leaves it
    to the parent, which stops the pool; SIGTERM (the pool's own ``terminate``, or
    a ``kill`` of the group) and SIGHUP end it at once by their default action,
    without a Python traceback (about 50 lines of them per interrupted run before).
    Then the signals blocked by :func:`forking_quietly` are let through."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for s in _STOP_SIGNALS:
        if s != signal.SIGINT:
            signal.signal(s, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, _STOP_SIGNALS)

_POOL: ThreadPoolExecutor | None = None
_POOL_SIZE = 0


MAX_THREADS = 256
"""Most threads ``PSK_VERIFY_THREADS`` may ask for: the blocks are rounded up to a
multiple of the threads, so 100,000 threads made 100,000 blocks of a few rows
(issue 18); no machine this runs on has more cores."""


def threads_from_environment() -> int | None:
    """``PSK_VERIFY_THREADS`` as an integer in 1..MAX_THREADS, None when unset or empty.

    Anything else (0, -1, "abc", 100000) raises :class:`InputError` naming the
    variable: exit 2 before any work, never a silent default.
    """
    from .errors import InputError

    env = os.environ.get("PSK_VERIFY_THREADS", "").strip()
    if not env:
        return None
    if not (env.isascii() and env.isdigit() and 1 <= int(env) <= MAX_THREADS):
        shown = env if len(env) <= 20 else env[:17] + "..."
        raise InputError("environment", "PSK_VERIFY_THREADS", f"expected an integer from 1 to {MAX_THREADS} (or unset: every core), got {shown!r}")
    return int(env)


def default_threads() -> int:
    """The cores this process may run on (``PSK_VERIFY_THREADS`` overrides; at least 1)."""
    env = threads_from_environment()
    if env is not None:
        return env
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # pragma: no cover - not Linux
        return max(1, os.cpu_count() or 1)


def _forget_pool_in_child() -> None:
    """A forked child (the cut's worker processes) inherits the pool object but not
    its threads: submitting to it would wait forever. The child makes its own."""
    global _POOL, _POOL_SIZE
    _POOL, _POOL_SIZE = None, 0


os.register_at_fork(after_in_child=_forget_pool_in_child)


def _pool(threads: int) -> ThreadPoolExecutor:
    global _POOL, _POOL_SIZE
    if _POOL is None or _POOL_SIZE != threads:
        if _POOL is not None:
            _POOL.shutdown(wait=True)
        _POOL = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="psk-block")
        _POOL_SIZE = threads
    return _POOL


def for_blocks(fn: Callable[[int, int], None], n: int, block: int, threads: int | None = None) -> None:
    """Call ``fn(a, b)`` for row ranges ``[a, b)`` covering ``range(n)``, each at most ``block`` rows.

    ``fn`` writes its rows into preallocated outputs (disjoint slices, so no
    locking). With more than one block and thread, the blocks run on a shared
    thread pool, their number rounded up to a multiple of the threads so that
    every thread gets as many rows (10^4 rows in blocks of 2,048 were 5 blocks,
    3 on one thread); an exception in any block is raised here.
    """
    threads = default_threads() if threads is None else max(1, int(threads))
    block = max(1, int(block))
    count = -(-n // block)
    if threads > 1 and count > 1 and count % threads:
        count += threads - count % threads
        block = -(-n // count)
    starts = range(0, n, block)
    if threads == 1 or len(starts) <= 1:
        for a in starts:
            fn(a, min(a + block, n))
        return
    futures = [_pool(threads).submit(fn, a, min(a + block, n)) for a in starts]
    try:
        for f in futures:
            f.result()
    except BaseException:  # an error or Ctrl-C: blocks not yet started are dropped, not run
        for f in futures:
            f.cancel()
        raise
