"""Blocks of independent rows on both cores, with threads; the cut's worker processes.

numpy releases the GIL inside its element-wise loops and LAPACK calls, so two
threads working on cache-sized blocks of a batch run nearly twice as fast as one
on the 2-core target machine, without the copying (and the fork) of processes.
Every row is computed independently of the blocking, so neither the block size
nor the number of threads changes a value: results are bit-identical to a
single-threaded run (tested).

The cut's unions run in processes (manifold3d holds the GIL): :func:`worker_pool`
starts them from a small fork server, not from the pipeline's (large) process.
"""
from __future__ import annotations

import contextlib
import io
import multiprocessing as mp
import os
import signal
import sys
from concurrent.futures import ThreadPoolExecutor
from multiprocessing import context as _mp_context, forkserver as _forkserver, resource_tracker, spawn as _spawn
from multiprocessing import util as _mp_util
from typing import Callable

__all__ = ["default_threads", "for_blocks", "forking_quietly", "quiet_worker", "worker_pool"]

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


# ----------------------------------------------------------------------------- worker processes
WORKER_PRELOAD = ("numpy", "manifold3d")
"""Modules the fork server imports once, so that a worker starts with them loaded (~0.23 s
per worker otherwise). Third-party only: in Python 3.11 the server ignores the parent's
``sys.path`` when it preloads (it gets it only in each worker, after the fork), so a
psk_verify preloaded there could be another copy than the parent's (the editable install
instead of a worktree on ``PYTHONPATH``); the workers import psk_verify themselves (~0.08 s)."""

try:
    from multiprocessing import popen_forkserver as _popen_forkserver
except ImportError:  # pragma: no cover - no fd passing (not Linux/macOS): fork as before
    _popen_forkserver = None


LAUNCH_COPIED_FROM = ((3, 11), (3, 12), (3, 13))
"""The Pythons whose ``popen_forkserver.Popen._launch`` :class:`_Popen` repeats (identical in
all three). On any other the workers come from the stdlib's fork server as it is (its
workers then import the parent's main script, as they do under spawn: a user's script
needs the ``if __name__ == "__main__":`` guard there)."""

if _popen_forkserver is not None and sys.version_info[:2] not in LAUNCH_COPIED_FROM:  # pragma: no cover
    _WORKER_CONTEXT = mp.get_context("forkserver")
elif _popen_forkserver is not None:
    class _Popen(_popen_forkserver.Popen):
        """The fork server's Popen, without the parent's ``__main__`` in what the worker prepares.

        multiprocessing's spawn and forkserver workers import the parent's main script
        (as ``__mp_main__``) before they run anything: under the ``pytest`` or
        ``psk-verify`` console scripts that is an import of pytest or the CLI per worker,
        and a user's script without an ``if __name__ == "__main__":`` guard would run
        its whole verification again in every worker. The cut's workers run only
        functions of psk_verify, found by module name, so the main module is left out;
        the rest is ``popen_forkserver.Popen._launch`` as in Python 3.11-3.13."""

        def _launch(self, process_obj):
            prep_data = _spawn.get_preparation_data(process_obj._name)
            prep_data.pop("init_main_from_name", None)
            prep_data.pop("init_main_from_path", None)
            buf = io.BytesIO()
            _mp_context.set_spawning_popen(self)
            try:
                _mp_context.reduction.dump(prep_data, buf)
                _mp_context.reduction.dump(process_obj, buf)
            finally:
                _mp_context.set_spawning_popen(None)
            self.sentinel, w = _forkserver.connect_to_new_process(self._fds)
            _parent_w = os.dup(w)
            self.finalizer = _mp_util.Finalize(self, _mp_util.close_fds, (_parent_w, self.sentinel))
            with open(w, "wb", closefd=True) as f:
                f.write(buf.getbuffer())
            self.pid = _forkserver.read_signed(self.sentinel)

    class _Process(_mp_context.ForkServerProcess):
        @staticmethod
        def _Popen(process_obj):
            return _Popen(process_obj)

    class _WorkerContext(_mp_context.ForkServerContext):
        Process = _Process

    _WORKER_CONTEXT = _WorkerContext()


def worker_pool(workers: int) -> mp.pool.Pool:
    """A ``multiprocessing`` pool of ``workers`` processes for the cut's unions (issue 13).

    The workers are forked from multiprocessing's fork server, a small process
    (Python with :data:`WORKER_PRELOAD` imported, ~60 MB) started at the first
    pool and reused by every later one, so a worker's resident set is its own
    work, not a copy-on-write image of the pipeline that has grown to gigabytes
    by the time the cut starts (forked from it, each worker's RSS began at the
    parent's ~2.8 GB at 10^6 steps). The job's arguments are pickled either way.

    Issue 18's behaviour is kept: the server and multiprocessing's resource tracker
    (which the server's pools need for their semaphores) are started with
    SIGINT/SIGTERM/SIGHUP blocked (:func:`forking_quietly`; a signal mask survives
    fork and exec), so neither dies of a Ctrl-C, a group SIGTERM or a hang-up meant
    for the run (each leaves when the last process that uses it ends; a tracker
    killed by SIGHUP made the parent print its "died unexpectedly" warnings), and
    every worker is born with them blocked until :func:`quiet_worker` has set its
    handlers. Starting the tracker unblocks SIGINT/SIGTERM in the calling thread,
    hence the second block.
    """
    if _popen_forkserver is None:  # pragma: no cover
        with forking_quietly():
            return mp.get_context("fork").Pool(workers, initializer=quiet_worker)
    with forking_quietly():
        resource_tracker.ensure_running()
        with forking_quietly():
            if _forkserver._forkserver._forkserver_pid is None:
                _forkserver.set_forkserver_preload(list(WORKER_PRELOAD))
            _forkserver.ensure_running()
            return _WORKER_CONTEXT.Pool(workers, initializer=quiet_worker)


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
