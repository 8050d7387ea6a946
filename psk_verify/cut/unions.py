"""The union of the swept pieces in worker processes, and the stock minus it.

Tubes (:mod:`psk_verify.cut.sweep`) and flute hulls are unioned in path order in worker
processes started from a small fork server (:func:`psk_verify.parallel.worker_pool`;
:class:`UnionJob`, :func:`start_sweep_unions`, :func:`submit_flute_hulls`), each run as a balanced tree of partial unions (neighbours, which overlap, meet first); the parent
subtracts each run's union from the stock (:func:`finish_manifold_cut`) while its own core
ran the z-map meanwhile. The capsule form (:func:`manifold_cut`: hull of the cutter at both
ends of each move) is the reference the tubes are tested against. Union and difference are
order-independent, so the split changes only rounding (:func:`mesh_precision_mm` bounds
manifold3d's own). Every Manifold built or evaluated here is status-checked: a bad tube or a
worker's result that is no solid raises ``ManifoldError`` rather than dropping out.
"""
from __future__ import annotations
import math
import multiprocessing as mp
import time
from dataclasses import dataclass
import numpy as np
import manifold3d as m3d
from ..geometry.rotations import minimal_rotation_from_z
from . import sweep
from ..errors import checked_manifold
from ..parallel import worker_pool
from .polytopes import convex_hull, manifold_from_mesh

__all__ = ['start_sweep_unions', 'submit_flute_hulls', 'manifold_cut', 'start_capsule_unions', 'finish_manifold_cut', 'mesh_precision_mm']


# ----------------------------------------------------------------------------- manifold cut
def _arrays(man: m3d.Manifold) -> dict:
    """Plain (picklable) arrays of a Manifold, with its runs of original ids.

    float32 (manifold3d 3.5's ``Mesh64`` constructor rejects every array we give
    it), owning copies (its constructor rejects numpy views): a coordinate
    of 100 mm is kept to 7.6e-6 mm.
    """
    me = man.to_mesh()
    return {
        "v": np.array(np.asarray(me.vert_properties, np.float32)[:, :3], order="C", copy=True),
        "f": np.array(me.tri_verts, np.uint32, order="C", copy=True),
        "run_index": np.array(me.run_index, np.uint32, order="C", copy=True),
        "run_id": np.array(me.run_original_id, np.uint32, order="C", copy=True),
    }


def _from_arrays(a: dict, what: str = "a union worker's result") -> m3d.Manifold:
    """The Manifold of :func:`_arrays`' output (a worker's union, rebuilt in the parent), checked."""
    return manifold_from_mesh(a["v"], a["f"], what, run_index=a["run_index"], run_original_id=a["run_id"])


FLOAT32_UNIT_ROUNDOFF = 2.0**-24
"""Relative rounding error of one float32 coordinate (half an ulp): manifold3d's ``Mesh``
carries float32 vertices, and every mesh handed to or taken from it here is one."""


def mesh_precision_mm(man: m3d.Manifold, booleans: int = 1, roundings: int = 1) -> float:
    """How far manifold3d's own arithmetic may have moved a surface of ``man`` (mm).

    Two sources, both from the library, neither from our faceting:

    * **epsilon** of each boolean: Manifold treats features within epsilon as
      coincident and collapses edges whose removal moves the surface by less
      (its results are epsilon-valid). manifold3d >= 4 derives it from the
      operand's immediate bounding box, ``get_precision()`` (relative: float
      epsilon for a Manifold made from a float32 ``Mesh``) times the box's scale
      (largest absolute coordinate); 3.x kept an absolute ``get_tolerance()``
      with a history (manifold PR #1836 removed it). ``booleans``: how many
      booleans a surface went through (a tree union's depth plus the subtraction).
    * **float32 storage**: each round trip through a float32 ``Mesh`` rounds
      every coordinate by at most ``FLOAT32_UNIT_ROUNDOFF`` times its size, a
      point by ``sqrt(3)`` times that. ``roundings``: how many round trips.

    At 16 mm both are ~2e-6 mm: far below the chord budget, but a test
    that bounds a manifold number by an analytic one must allow for them.
    """
    if man.is_empty():
        return 0.0
    scale = float(np.max(np.abs(np.asarray(man.bounding_box(), float))))
    if hasattr(man, "get_precision"):  # manifold3d >= 4: relative precision
        eps = float(man.get_precision()) * scale
    else:  # manifold3d 3.x: absolute tolerance
        eps = float(man.get_tolerance())
    return booleans * eps + roundings * math.sqrt(3.0) * FLOAT32_UNIT_ROUNDOFF * scale


def axis_rotations(axes: np.ndarray) -> np.ndarray:
    """Minimal rotations e_z -> axis; the antipodal axis (never cut: `unreachable`) gets a half turn about x."""
    M = minimal_rotation_from_z(axes)
    bad = ~np.isfinite(M).all(axis=(1, 2))
    M[bad] = np.diag([1.0, -1.0, -1.0])
    return M


STATUS_NOTE = """Where the status is checked: every Manifold built from a mesh (tubes, hulls, worker
results) right after construction, and each union's and the cut's final result just before its
mesh is taken; never an intermediate boolean. Measured on manifold3d 4.0.0: calling ``status()``
on an evaluated partial union changes the triangles of the next boolean made from it (a chain of
57 tube unions: 140,972 triangles instead of 140,878, volume equal to 5e-9 relative), so a check
there would change the cut's numbers; on a result whose mesh is then read it changes nothing.
A boolean of valid operands is valid, and the leaves are all checked, so nothing goes unchecked.
A flute hull cut by its clip plane is not checked on its own (a plane cut of a valid hull is
valid or empty, and an empty piece is meant to add nothing)."""


class _TreeUnion:
    """Union of manifolds pushed in path order, merged as a balanced binary tree.

    A stack of partial unions by level, as in a bottom-up merge sort:
    neighbours along the path, which overlap, meet first, every level is
    evaluated so the lazy tree stays small, and only O(log n) partial unions
    are alive at once (cheaper than unioning fixed batches and then all batch
    unions at once: docs/decisions.md).
    """

    def __init__(self, batch: int = 1):
        self.batch = batch
        self.pending: list[m3d.Manifold] = []
        self.stack: list[tuple[int, m3d.Manifold]] = []

    def _push(self, u: m3d.Manifold, level: int = 0) -> None:
        while self.stack and self.stack[-1][0] == level:
            u = self.stack.pop()[1] + u
            u.num_tri()
            level += 1
        self.stack.append((level, u))

    def add(self, m: m3d.Manifold) -> None:
        if m.is_empty():
            return
        self.pending.append(m)
        if len(self.pending) >= self.batch:
            self.flush()

    def flush(self) -> None:
        if self.pending:
            u = m3d.Manifold.batch_boolean(self.pending, m3d.OpType.Add) if len(self.pending) > 1 else self.pending[0]
            u.num_tri()
            self._push(u)
            self.pending = []

    def result(self) -> m3d.Manifold | None:
        """The union, status-checked once at the end (see :data:`STATUS_NOTE`)."""
        self.flush()
        if not self.stack:
            return None
        U = self.stack.pop()[1]
        while self.stack:
            U = self.stack.pop()[1] + U
            U.num_tri()
        return checked_manifold(U, "a union of swept pieces")


def _union_out(U: m3d.Manifold | None, skipped: int, t0: float) -> dict:
    if U is None:
        return {"empty": True, "skipped": skipped, "seconds": time.perf_counter() - t0, **_process_peak()}
    out = _arrays(U)
    out.update(empty=False, skipped=skipped, seconds=time.perf_counter() - t0, **_process_peak())
    return out


def _union_capsules(args) -> dict:
    """Worker: the union of the swept cutters ``k`` (hull of the two posed, clipped cutters), as arrays.

    The reference sweep (:func:`manifold_cut`). Cutter corners above
    ``clip_z[k]`` are dropped (the stock never reaches there). Consecutive
    capsules are unioned ``batch`` at a time, then as a tree (:class:`_TreeUnion`).
    """
    c0, c1, a0, a1, scale, clip_z, cutter, batch = args
    t0 = time.perf_counter()
    skipped = 0
    tree = _TreeUnion(batch)
    block = 256  # capsules posed at once (vectorized), then hulled one by one
    for s in range(0, len(c0), block):
        sl = slice(s, min(s + block, len(c0)))
        Q = np.concatenate([posed_corners(c0[sl], a0[sl], scale[sl], cutter), posed_corners(c1[sl], a1[sl], scale[sl], cutter)], axis=1)
        for k in range(len(Q)):
            q = Q[k][Q[k, :, 2] <= clip_z[s + k]]
            if len(q) < 4:
                skipped += 1
                continue
            tree.add(convex_hull(q))
    return _union_out(tree.result(), skipped, t0)


def posed_corners(c: np.ndarray, axes: np.ndarray, scale: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Corners (V, 3) in the tool frame posed at centres ``c`` (k, 3) with ``axes`` (k, 3), scaled: (k, V, 3)."""
    return c[:, None, :] + scale[:, None, None] * (corners @ np.swapaxes(axis_rotations(axes), 1, 2))


def _union_sweep(args) -> dict:
    """Worker: the union of the ball's tube pieces and the flutes' swept hulls, in path order, as arrays.

    ``items``: ``("tube", (Q, start_cap))`` (polyline, :func:`psk_verify.cut.sweep.tube_mesh` with
    ``spec``) or ``("hull", (corners, normal, offset))`` (convex hull of posed
    corners cut to ``normal . x <= offset``, :func:`flute_items`).
    """
    items, spec, batch = args
    t0 = time.perf_counter()
    tree = _TreeUnion(batch)
    err = 0.0
    for kind, data in items:
        if kind == "tube":
            Q, start_cap = data
            V, F = sweep.tube_mesh(Q, spec, start_cap)
            err = max(err, sweep.tube_error(Q, V, spec))
            tree.add(manifold_from_mesh(V, F, "a tube piece of %d ball centres starting at (%.6g, %.6g, %.6g)" % (len(Q), *Q[0])))
        else:
            corners, normal, offset = data
            # manifold3d keeps the side where normal . x >= offset
            tree.add(convex_hull(corners).trim_by_plane(list(-normal), -offset))
    out = _union_out(tree.result(), 0, t0)
    out["tube_error"] = err
    return out


def _process_peak() -> dict:
    """This process's id, peak resident set (MB, Linux ``ru_maxrss`` is in KiB) and CPU seconds so far."""
    import os
    import resource

    ru = resource.getrusage(resource.RUSAGE_SELF)
    return {"pid": os.getpid(), "peak_rss_mb": ru.ru_maxrss / 1024, "cpu_s": ru.ru_utime + ru.ru_stime}


@dataclass(frozen=True)
class ManifoldCut:
    """Result of :func:`manifold_cut`."""

    manifold: m3d.Manifold
    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3)
    cut_face: np.ndarray  # (F,) bool: the face was made by the tool
    volume_before: float
    volume_after: float
    n_pieces: int  # swept pieces unioned: capsules, or tube pieces and flute hulls
    workers: int
    skipped: int  # capsules that reach no stock
    seconds: float
    worker_peak_rss_mb: tuple[float, ...] = ()  # per worker process (empty when run in-process)
    tube_error_mm: float = 0.0  # the tubes' chord error (psk_verify.cut.sweep.tube_error), 0 for capsules
    worker_cpu_s: float = 0.0  # CPU of the worker processes (0 in-process): not in the parent's RUSAGE_CHILDREN,
    # since the fork server, not the parent, reaps them


class UnionJob:
    """Unions under way: in worker processes, or done in-process (one worker).

    More runs can be handed over with :meth:`submit` until :meth:`result`
    collects every run's output, in submission order. In a daemonic process (which
    may not fork children: a Dask worker by default) the runs are done in-process,
    split as they would have been for the workers, so the result is the same.
    """

    def __init__(self, jobs: list, workers: int, fn=None):
        self.fn = _union_capsules if fn is None else fn
        self.t0 = time.perf_counter()
        self.pool = None
        self.pending: list = []
        self.outs: list[dict] | None = None
        self.done: list[dict] = []
        self.workers = workers
        self.split = workers > 1 and len(jobs) > 1  # runs split for workers (in-process when daemonic)
        if self.split and not mp.current_process().daemon:
            # forked from the small fork server, not from this (possibly large) process: a
            # worker's resident set is its own work; workers end quietly on Ctrl-C / SIGTERM
            # (issue 18). A daemonic process (a Dask worker under its nanny's default) may not
            # have children: there the same runs are unioned in-process, so the numbers are the same
            self.pool = worker_pool(workers)
        self.submit(jobs)

    def submit(self, jobs: list) -> None:
        if self.pool is not None:
            self.pending.append(self.pool.map_async(self.fn, jobs, chunksize=1))
        else:
            self.done += [self.fn(j) for j in jobs]

    def result(self) -> list[dict]:
        if self.outs is None:
            if self.pool is None:
                self.outs = self.done
            else:
                try:
                    self.outs = [o for p in self.pending for o in p.get()]
                    self.pool.close()
                except BaseException:
                    self.pool.terminate()
                    raise
                finally:
                    self.pool.join()
        return self.outs

    def abort(self) -> None:
        """Stop the workers (the caller failed before collecting)."""
        if self.pool is not None and self.outs is None:
            self.pool.terminate()
            self.pool.join()


def _sweep_runs(items: list, spec, n_jobs: int, batch: int) -> list:
    """``items`` ``(path position, item, triangles)`` sorted along the path, cut into ``n_jobs``
    contiguous runs of about equal triangle counts: the worker arguments of :func:`_union_sweep`."""
    items = sorted(items, key=lambda it: it[0])
    if not items:
        return []
    weight = np.cumsum([it[2] for it in items])
    cuts = np.searchsorted(weight, np.linspace(0, weight[-1], n_jobs + 1)[1:-1]) if n_jobs > 1 else []
    bounds = [0] + [int(x) + 1 for x in cuts] + [len(items)]
    return [([it[1] for it in items[a:b]], spec, batch) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


def start_sweep_unions(ball_pts: np.ndarray, pieces: list[tuple[int, int]], spec, ball_pos: np.ndarray,
                       flute_pos: list[int] = (), flute_hulls: list = (), *, workers: int | None = None,
                       batch: int = 4, jobs_per_worker: int = 2, min_parallel: int = 50_000) -> UnionJob:
    """Start the union of the ball's tube pieces (and flute hulls) in worker processes and return at once.

    ``pieces``: ``(first, last)`` into ``ball_pts`` (:func:`psk_verify.cut.sweep.split_pieces`),
    ``ball_pos``: each ball point's index on the path. The tubes are split
    into ``workers * jobs_per_worker`` contiguous runs of about equal triangle
    counts (with at least ``min_parallel`` triangles in all; else one run, here).
    Flute hulls (:func:`flute_items`) given here or later to
    :func:`submit_flute_hulls` are unioned in runs of their own. Union is
    commutative and associative: the split changes only rounding.
    """
    # a piece that starts where the previous one ended closes with a flat ring (tube_mesh)
    items = [(int(ball_pos[s]), ("tube", (ball_pts[s:e + 1], k == 0 or pieces[k - 1][1] != s)),
              2 * spec.sides * (e - s + 2 * spec.cap_steps)) for k, (s, e) in enumerate(pieces)]
    total = sum(it[2] for it in items)
    if workers is None:
        workers = max(1, min(mp.cpu_count(), 8))
    if total < min_parallel:
        workers = 1
    job = UnionJob(_sweep_runs(items, spec, 1 if workers == 1 else workers * jobs_per_worker, batch), workers,
                    _union_sweep)
    job.n_pieces = len(items)
    job.sweep_args = (spec, batch, jobs_per_worker)
    submit_flute_hulls(job, flute_pos, flute_hulls)
    return job


def submit_flute_hulls(job: UnionJob, flute_pos, flute_hulls) -> None:
    """Hand the flutes' hulls (:func:`flute_items`; ``flute_pos``: their path positions) to ``job``."""
    if not len(flute_hulls):
        return
    spec, batch, per = job.sweep_args
    items = [(int(p), ("hull", q), 2 * len(q[0])) for p, q in zip(flute_pos, flute_hulls)]
    n_jobs = 1 if not job.split or len(items) < 64 else job.workers * per
    job.submit(_sweep_runs(items, spec, n_jobs, batch))
    job.n_pieces += len(items)


def start_capsule_unions(c0: np.ndarray, c1: np.ndarray, cutter: np.ndarray, *,
                         axes0: np.ndarray | None = None, axes1: np.ndarray | None = None,
                         scale: np.ndarray | None = None, clip_z: np.ndarray | None = None,
                         workers: int | None = None, batch: int = 4, min_parallel: int = 200,
                         jobs_per_worker: int = 2) -> UnionJob:
    """Start the unions of :func:`manifold_cut` (arguments as there) and return at once.

    With more than one worker and at least ``min_parallel`` capsules, the
    capsules are split into ``workers * jobs_per_worker`` contiguous runs
    handed to a pool of worker processes (several runs per worker even out
    their loads); the caller keeps its core busy meanwhile (``simulate_cut``
    runs the z-map there) and collects with :func:`finish_manifold_cut`.
    """
    c0 = np.asarray(c0, float)
    c1 = np.asarray(c1, float)
    K = len(c0)
    ez = np.tile([0.0, 0.0, 1.0], (K, 1))
    a0 = ez if axes0 is None else np.asarray(axes0, float)
    a1 = ez if axes1 is None else np.asarray(axes1, float)
    sc = np.ones(K) if scale is None else np.asarray(scale, float)
    cz = np.full(K, np.inf) if clip_z is None else np.asarray(clip_z, float)
    if workers is None:
        workers = max(1, min(mp.cpu_count(), 8))
    if K < min_parallel:
        workers = 1
    n_jobs = 1 if workers == 1 else workers * jobs_per_worker
    bounds = np.linspace(0, K, n_jobs + 1).astype(int)
    jobs = [(c0[a:b], c1[a:b], a0[a:b], a1[a:b], sc[a:b], cz[a:b], cutter, batch)
            for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
    job = UnionJob(jobs, workers)
    job.n_pieces = K
    return job


def finish_manifold_cut(stock: m3d.Manifold, job: UnionJob) -> ManifoldCut:
    """Wait for the unions of ``job`` and subtract them from ``stock`` one run's union at a time.

    One at a time, so that only one run's union is alive in the parent besides the
    result: a single ``batch_boolean`` of all of them peaks at about twice the
    memory for the same time (docs/decisions.md)."""
    stock = stock.as_original() if stock.original_id() < 0 else stock
    stock_id = stock.original_id()
    outs = job.result()
    result = stock
    for o in outs:  # one run's union at a time: its arrays and Manifold are dropped once subtracted
        if not o["empty"]:
            u = _from_arrays(o)
            for key in ("v", "f", "run_index", "run_id"):
                o.pop(key)
            result = result - u
            result.num_tri()
            del u
    ra = _arrays(checked_manifold(result, "the stock minus the swept pieces"))
    v = ra["v"].astype(np.float64)
    f = ra["f"].astype(np.int64)
    run_index = ra["run_index"].astype(np.int64)
    run_id = ra["run_id"].astype(np.int64)
    tri_id = np.repeat(run_id, np.diff(run_index) // 3)
    cut_face = tri_id != stock_id
    peaks, cpu = {}, {}
    if job.pool is not None:
        for o in outs:
            peaks[o["pid"]] = max(peaks.get(o["pid"], 0.0), o["peak_rss_mb"])
            cpu[o["pid"]] = max(cpu.get(o["pid"], 0.0), o["cpu_s"])
    return ManifoldCut(result, v, f, cut_face, float(stock.volume()), float(result.volume()), job.n_pieces,
                       job.workers, sum(o["skipped"] for o in outs), time.perf_counter() - job.t0,
                       tuple(sorted(peaks.values())), max((o.get("tube_error", 0.0) for o in outs), default=0.0),
                       float(sum(cpu.values())))


def manifold_cut(stock: m3d.Manifold, c0: np.ndarray, c1: np.ndarray, cutter: np.ndarray, *,
                 axes0: np.ndarray | None = None, axes1: np.ndarray | None = None, scale: np.ndarray | None = None,
                 clip_z: np.ndarray | None = None, workers: int | None = None, batch: int = 4,
                 min_parallel: int = 200) -> ManifoldCut:
    """Subtract the swept cutters ``hull(cutter at (c0[k], axes0[k]), cutter at (c1[k], axes1[k]))``.

    ``cutter``: corners of the cutter polytope in the tool frame (CL at the
    origin, axis +z), scaled about CL by ``scale[k]`` (default 1); axes default
    to +z. ``clip_z[k]`` (default +inf): corners above it are dropped — pass the
    highest the stock reaches under the capsule plus one polytope edge, so
    that every face that reaches the stock keeps its corners (the swept part
    that remains is unchanged where there is stock).

    The capsules are split into contiguous runs, unioned in worker processes
    (default all cores, when there are at least ``min_parallel``), ``batch`` at
    a time and then as a tree (:func:`_union_capsules`); the parent subtracts the runs' unions from the stock
    one at a time (:func:`finish_manifold_cut`). Union is commutative and associative, so the
    split changes nothing but rounding. :func:`start_capsule_unions` and
    :func:`finish_manifold_cut` are the two halves, for callers that work
    while the unions run. The stock is cut whole, not in tiles (tiles cut in
    different processes do not meet exactly after the float32 round trip);
    other designs tried are in docs/decisions.md.
    """
    job = start_capsule_unions(c0, c1, cutter, axes0=axes0, axes1=axes1, scale=scale, clip_z=clip_z,
                               workers=workers, batch=batch, min_parallel=min_parallel)
    return finish_manifold_cut(stock, job)
