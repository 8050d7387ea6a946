"""The 3-axis table and the control decision (Tables 2-3): when and where the table moves.

Case 1 (Table 2): the pose at CL_i with the current offset satisfies the
hexapod constraints Sigma-lambda and the table limits Sigma-chi: the hexapod
alone moves and the offset is kept. Case 2: the table moves. Two planners:

``nearest`` (default, SPEC sec. 4)
    offsets persist from step to step; when the current offset fails, pick, on
    the lattice ``offset + dd * (a, b, c)`` (a, b, c integers) strictly inside the
    travel box (eq 35), the feasible offset nearest to the current one
    (Euclidean, mm; ties: larger minimum constraint margin, then lexicographic
    on (dx, dy, dz)); if none is feasible keep the offset and report
    ``orientation``.

    The search is exact: a best-first branch-and-bound over boxes of lattice
    points, ordered by their distance from the current offset. A box is
    discarded only when a *proof* says no point in it is feasible: every
    margin is Lipschitz in the offset (the platform translates with it),

    * stroke: ``| |q| - |q_c| | <= h`` (h = the box's half-diagonal, q = A_j - B_j),
    * leg-leg segment distance: both legs' far ends move by the same vector, so
      the distance changes by at most h,
    * joint cones: the direction of q turns by at most ``asin(h / |q_c|)``,
      when ``|q_c| > h`` (else no bound is used),
    * table travel: the box is clipped to the travel lattice,

    so ``margin(center) + bound < 0`` excludes the whole box. Nothing feasible
    is missed; the search stops when the nearest remaining box is farther than
    the best feasible point found. A cap on the boxes examined
    (``MAX_CELLS``) guards against pathological cases; if it is hit the step
    is reported as if infeasible and the summary says the search was cut short.

``paper``
    Table 3's greedy walk: while the pose fails, step each axis by +-dd so
    that CL moves toward CL0 (the printed table compares z with z_SRB, which
    would move the table without end since CL is always far below the base:
    we compare with CL0's z, SPEC sec. 4); stop when feasible, when every axis
    is within dd/2 of CL0, or when the travel ends. If the walk fails the
    offset is kept. ``orientation`` is then added only if the exact search
    proves that no offset inside the travel would do.

Feasibility is Sigma-lambda (strokes, cones, true leg-leg distance by the
capsule model) and Sigma-chi (travel). Conditioning is checked afterwards on
the chosen pose (``singular``) and is not part of the planner's decision.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .constraints import cone_angles, leg_margins, leg_pair_distances_components, travel_margin
from .program import evaluate_program
from .hexapod import Machine, platform_rotation
from ..tolerances import Tolerances

__all__ = ["Table", "Plan", "plan_offsets", "feasible_offsets", "nearest_feasible_offset", "cones_disjoint", "MAX_CELLS", "MAX_LATTICE_STEPS",
           "FeasibleOffsets", "DEFAULT_CLEAR_OFFSET_TRIES"]

MAX_CELLS = 400_000
MAX_LATTICE_STEPS = 100_000
"""Most increments ``dd`` an axis's travel may hold (``(max - min) / dd``). The exact
search refines boxes down to single lattice points, so its work grows with this
count (timings in docs/decisions.md, issue 18). A finer lattice is refused naming
``machine.table.increment`` instead of running for minutes."""
CHUNK = 2048

CASE_HEXAPOD = 1  # Table 2, case 1: the hexapod alone moves
CASE_TABLE = 2  # case 2: the table moved before this step
CASE_INFEASIBLE = 0  # no feasible offset (or the paper walk failed)


@dataclass(frozen=True)
class Table:
    travel: np.ndarray  # (3, 2) mm, [[dx_min, dx_max], [dy..], [dz..]] (eq 35, strict)
    increment: np.ndarray  # (3,) mm, dd per table step (Table 3)
    planner: str = "nearest"  # "nearest" | "paper"
    collision_aware: bool = False  # choose offsets clear in the scene too (issue 15; needs "nearest" and the scene).
    # A bare Table is the kinematic planner; a case file's default is true with "nearest" (io.tables.read_table_planning)
    clear_offset_tries: int = 64  # feasible offsets a step tests against the scene (DEFAULT_CLEAR_OFFSET_TRIES)
    collision_aware_explicit: bool = False  # the case file set collision_aware (a note when it cannot apply)


@dataclass(frozen=True)
class Plan:
    offsets: np.ndarray  # (N, 3) table offsets (dx, dy, dz) per step
    case: np.ndarray  # (N,) int: 1 hexapod only, 2 table moved, 0 infeasible
    orientation: np.ndarray  # (N,) bool: no offset inside the travel makes the step feasible
    moves: int  # number of table moves
    searches: int  # number of searches run
    cells: int  # boxes examined by the exact search, all steps
    truncated: int  # steps whose search hit MAX_CELLS
    # collision-aware planning (``plan_offsets(..., is_clear=...)``; zeros / False without it)
    clear_tries: np.ndarray | None = None  # (N,) int: feasible offsets tested against the scene at the step
    no_clear: np.ndarray | None = None  # (N,) bool: every feasible offset tried collides (``no_clear_offset``)
    clear_exhausted: np.ndarray | None = None  # (N,) bool: ... and that is proven (all feasible offsets tried, or ``clear_invariant``)
    clear_invariant: np.ndarray | None = None  # (N,) bool: proven by a collision no offset changes (``is_clear`` said -1)
    clear_moves: int = 0  # table moves made for the scene alone (the kinematics accepted the offset)


def margins_at(machine: Machine, R: np.ndarray, cl: np.ndarray, h: np.ndarray | float = 0.0):
    """Upper bounds of every margin over balls of radius h around CL positions.

    R (3, 3) one orientation; cl (K, 3) CL positions in H0. Returns
    (ub (K,): the smallest upper bound; < 0 proves every point of the ball
    infeasible; at h = 0 it is >= 0 exactly when the point is feasible, with
    the strict leg-leg test folded in; exact_min_mm (K,): the min margin in mm
    at the centres, as :meth:`LegConstraints.min_margin_mm`, valid where
    ub >= 0). Component-wise for speed; the 15 leg-pair distances, which cost
    more than the rest together, only for the balls that strokes and cones
    leave alive (elsewhere ub < 0 already and exact is not used).
    """
    h = np.broadcast_to(np.asarray(h, float), cl.shape[:1])[:, None]
    off = machine.platform_joints @ R.T + machine.ell * R[:, 2] - machine.base_joints  # (6, 3)
    qx = cl[:, 0:1] + off[:, 0]
    qy = cl[:, 1:2] + off[:, 1]
    qz = cl[:, 2:3] + off[:, 2]
    pm = machine.platform_mount_axes @ R.T  # R s_cj^DD (eq 30), one orientation
    k = leg_margins(machine, (qx, qy, qz), (pm[:, 0], pm[:, 1], pm[:, 2]))  # the constraint kernel
    d, stroke, cb, cp = k.d, k.stroke, k.base_margin, k.platform_margin
    with np.errstate(divide="ignore", invalid="ignore"):
        cone_slack = np.where(d > h, np.arcsin(np.minimum(h / d, 1.0)), np.inf)
    ub = np.minimum(np.minimum(_row_min(stroke + h), _row_min(cb + cone_slack)), _row_min(cp + cone_slack))
    exact = np.minimum(np.minimum(_row_min(stroke), _row_min(cb * d)), _row_min(cp * d))
    live = np.nonzero(ub >= 0)[0]
    if live.size:
        seg = leg_pair_distances_components(machine.base_joints, qx[live], qy[live], qz[live]) - machine.leg_diameter
        seg_min = _row_min(seg)
        hl = h[live, 0]
        # leg-leg is strict (eq 33: h > D_c): at a single point, zero clearance fails
        ub[live] = np.where((hl == 0) & (seg_min <= 0), -1.0, np.minimum(ub[live], seg_min + hl))
        exact[live] = np.minimum(exact[live], seg_min)
    return ub, exact


def _row_min(a: np.ndarray) -> np.ndarray:
    """``a.min(axis=1)``; from 128 rows on column by column: numpy's reduction along a
    short trailing axis is slow on many rows, the plain call is faster on few
    (timings in docs/decisions.md). Same values either way."""
    if a.shape[0] < 128:
        return a.min(axis=1)
    out = a[:, 0].copy()
    for i in range(1, a.shape[1]):
        np.minimum(out, a[:, i], out=out)
    return out


def _lattice_bounds(off_c: np.ndarray, table: Table) -> tuple[np.ndarray, np.ndarray]:
    """Integer index ranges [k_lo, k_hi] (inclusive) with off_c + dd*k strictly inside travel."""
    inc = table.increment
    lo = (table.travel[:, 0] - off_c) / inc
    hi = (table.travel[:, 1] - off_c) / inc
    rl, rh = np.round(lo), np.round(hi)
    k_lo = np.where(np.abs(lo - rl) < 1e-9, rl + 1, np.floor(lo) + 1)
    k_hi = np.where(np.abs(hi - rh) < 1e-9, rh - 1, np.ceil(hi) - 1)
    return k_lo.astype(np.int64), k_hi.astype(np.int64)


def nearest_feasible_offset(
    machine: Machine,
    table: Table,
    R: np.ndarray,
    cl_at_zero: np.ndarray,
    off_c: np.ndarray,
    *,
    batch: int = 8,
    max_batch: int = 512,
    max_cells: int = MAX_CELLS,
) -> tuple[np.ndarray | None, int, bool]:
    """The nearest feasible lattice offset to ``off_c`` for one step (see module docstring).

    ``R`` is the step's platform rotation, ``cl_at_zero`` its CL in H0 at zero
    offset. Returns (offset or None, boxes examined, truncated).

    Boxes are taken nearest first in batches of ``batch``, doubled every 16
    rounds up to ``max_batch``: most moves are one or a few lattice steps, so a
    small first batch examines few boxes, and the growth keeps long searches fast.
    Boxes are split along every long axis at once (:func:`_split`). Batching and
    splitting change which boxes are examined, never the answer (tested; the
    measurements are in docs/decisions.md).
    """
    inc = table.increment
    k_lo, k_hi = _lattice_bounds(off_c, table)
    if np.any(k_lo > k_hi):
        return None, 0, False
    los = k_lo[None, :].copy()
    his = k_hi[None, :].copy()
    best = None  # (dist, -margin, dx, dy, dz)
    cells = 0
    rounds = 0
    while len(los):
        gap = np.maximum(np.maximum(los, -his), 0) * inc
        lb = np.sqrt((gap * gap).sum(1))
        if best is not None:
            keep = lb <= best[0] + 1e-9
            los, his, lb = los[keep], his[keep], lb[keep]
            if not len(los):
                break
        if cells >= max_cells:
            return (None if best is None else np.array(best[2:])), cells, True
        k = min(min(batch << (rounds // 16), max_batch), len(los))
        rounds += 1
        sel = _k_nearest(lb, k)
        rest = np.ones(len(los), bool)
        rest[sel] = False
        lo, hi = los[sel], his[sel]
        los, his = los[rest], his[rest]
        cells += len(lo)
        center = 0.5 * (lo + hi) * inc + off_c
        half = 0.5 * np.sqrt((((hi - lo) * inc) ** 2).sum(1))
        ub, exact = margins_at(machine, R, cl_at_zero + center, half)
        alive = ub >= 0
        single = np.all(lo == hi, axis=1)
        # single lattice points: exact test
        pts = alive & single
        if np.any(pts):
            off = center[pts]
            dist = np.sqrt((((off - off_c)) ** 2).sum(1))
            marg = exact[pts]
            for dd, mm, o in zip(dist, marg, off):
                key = (float(dd), -float(mm), float(o[0]), float(o[1]), float(o[2]))
                if best is None or key[0] < best[0] - 1e-9 or (abs(key[0] - best[0]) <= 1e-9 and key[1:] < best[1:]):
                    best = key
        split = alive & ~single
        if np.any(split):
            lo, hi = lo[split], hi[split]
            lo, hi = _split(lo, hi, inc)
            los = np.concatenate([los, lo])
            his = np.concatenate([his, hi])
    return (None if best is None else np.array(best[2:])), cells, False


DEFAULT_CLEAR_OFFSET_TRIES = 64
"""Feasible offsets a collision-aware step tests against the scene before it gives up
(``[machine.table] clear_offset_tries``)."""


class FeasibleOffsets:
    """Every feasible lattice offset of one step, nearest to ``off_c`` first (an iterator).

    The same exact branch-and-bound as :func:`nearest_feasible_offset` (the same
    proofs discard a box), but it does not stop at the nearest: a feasible point
    found is held until no box left could hold a nearer one (or one as near with a
    better tie-break), then yielded. The order is the search's key: distance from
    ``off_c`` (mm; equal within 1e-9), larger minimum constraint margin, then
    ``(dx, dy, dz)``; so the first offset is :func:`nearest_feasible_offset`'s
    answer (tested), and the sequence is every feasible offset inside the travel,
    each once (tested against brute force). Lazy: a caller that stops after k
    offsets pays only for the boxes those needed.

    After the iteration: ``exhausted`` (every feasible offset was yielded: a caller
    that rejected them all has a proof that none will do), ``truncated`` (the
    search hit ``max_cells``: the offsets not yielded are unknown), ``cells``.
    """

    def __init__(self, machine: Machine, table: Table, R: np.ndarray, cl_at_zero: np.ndarray, off_c: np.ndarray, *,
                 batch: int = 8, max_batch: int = 512, max_cells: int = MAX_CELLS):
        self.machine, self.table, self.R = machine, table, R
        self.cl_at_zero = np.asarray(cl_at_zero, float)
        self.off_c = np.asarray(off_c, float)
        self.batch, self.max_batch, self.max_cells = batch, max_batch, max_cells
        self.cells = 0
        self.exhausted = False
        self.truncated = False

    def __iter__(self):
        inc = self.table.increment
        off_c = self.off_c
        k_lo, k_hi = _lattice_bounds(off_c, self.table)
        if np.any(k_lo > k_hi):
            self.exhausted = True
            return
        los, his = k_lo[None, :].copy(), k_hi[None, :].copy()
        pending: list[tuple[float, float, float, float, float]] = []
        rounds = 0
        while True:
            if len(los):
                gap = np.maximum(np.maximum(los, -his), 0) * inc
                lb = np.sqrt((gap * gap).sum(1))
                floor = float(lb.min())
            else:
                lb, floor = np.zeros(0), np.inf
            if pending:
                # a held point is final once no box could hold one nearer or tied with it
                ready = [p for p in pending if p[0] < floor - 1e-9]
                if ready:
                    pending = [p for p in pending if not p[0] < floor - 1e-9]
                    for key in _in_search_order(ready):
                        yield np.array(key[2:])
            if not len(los):
                self.exhausted = True
                return
            if self.cells >= self.max_cells:
                self.truncated = True
                return
            k = min(min(self.batch << (rounds // 16), self.max_batch), len(los))
            rounds += 1
            sel = _k_nearest(lb, k)
            rest = np.ones(len(los), bool)
            rest[sel] = False
            lo, hi = los[sel], his[sel]
            los, his = los[rest], his[rest]
            self.cells += len(lo)
            center = 0.5 * (lo + hi) * inc + off_c
            half = 0.5 * np.sqrt((((hi - lo) * inc) ** 2).sum(1))
            ub, exact = margins_at(self.machine, self.R, self.cl_at_zero + center, half)
            alive = ub >= 0
            single = np.all(lo == hi, axis=1)
            pts = alive & single
            if np.any(pts):
                off = center[pts]
                dist = np.sqrt(((off - off_c) ** 2).sum(1))
                for dd, mm, o in zip(dist, exact[pts], off):
                    pending.append((float(dd), -float(mm), float(o[0]), float(o[1]), float(o[2])))
            split = alive & ~single
            if np.any(split):
                lo, hi = _split(lo[split], hi[split], inc)
                los = np.concatenate([los, lo])
                his = np.concatenate([his, hi])


def _in_search_order(keys: list) -> list:
    """``keys`` (dist, -margin, dx, dy, dz) in :func:`nearest_feasible_offset`'s order:
    by distance, distances within 1e-9 of a run's first counted equal and ordered by
    the rest of the key."""
    keys = sorted(keys)
    out, i = [], 0
    while i < len(keys):
        j = i + 1
        while j < len(keys) and keys[j][0] - keys[i][0] <= 1e-9:
            j += 1
        out += sorted(keys[i:j], key=lambda q: q[1:])
        i = j
    return out


def _k_nearest(lb: np.ndarray, k: int) -> np.ndarray:
    """Indices of the ``k`` smallest bounds, ties taken in index order.

    Not ``argpartition`` alone: which of several equal bounds it picks depends on the
    CPU's SIMD kernel, and with it the boxes examined (never the answer), so the work
    counters differed between machines. Not a full sort either: O(n) like the partition."""
    if k >= len(lb):
        return np.arange(len(lb))
    kth = np.partition(lb, k - 1)[k - 1]
    less = np.flatnonzero(lb < kth)
    return np.concatenate([less, np.flatnonzero(lb == kth)[: k - len(less)]])


def _split(lo: np.ndarray, hi: np.ndarray, inc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Halve each box along every axis at least half as long as its longest (2 to 8
    children): the search reaches single lattice points in about a third of the
    rounds that halving the longest axis alone takes."""
    ext = (hi - lo) * inc
    cut = (ext >= 0.5 * ext.max(axis=1, keepdims=True)) & (hi > lo)
    for a in range(3):
        c = cut[:, a]
        if not c.any():
            continue
        mid = (lo[c, a] + hi[c, a]) // 2
        lo2, hi1 = lo[c].copy(), hi[c].copy()
        hi1[:, a] = mid
        lo2[:, a] = mid + 1
        lo = np.concatenate([lo[~c], lo[c], lo2])
        hi = np.concatenate([hi[~c], hi1, hi[c]])
        cut = np.concatenate([cut[~c], cut[c], cut[c]])
    return lo, hi


def feasible_offsets(machine: Machine, table: Table, axis: np.ndarray, cl_machine: np.ndarray, offsets: np.ndarray, tol: Tolerances,
                     twist: np.ndarray | None = None) -> np.ndarray:
    """Sigma-lambda and Sigma-chi at N poses (unit tool axes (N,3), CL in H0 incl. offsets;
    ``twist`` (N,) rad per pose, else the machine's)."""
    k = evaluate_program(machine, cl_machine, axis, tol, conditioning=False, twist=twist)
    return k.poses.reachable & k.legs.hexapod_ok() & (travel_margin(offsets, table.travel) > 0).all(axis=1)


def plan_offsets(
    machine: Machine,
    table: Table,
    cl_at_zero: np.ndarray,
    axis: np.ndarray,
    tol: Tolerances,
    progress: Callable[[int], None] | None = None,
    *,
    is_clear: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
    clear_tries: int = DEFAULT_CLEAR_OFFSET_TRIES,
    twist: np.ndarray | None = None,
) -> Plan:
    """Table offsets for every step (N,) by the table's planner.

    ``cl_at_zero``: CL in H0 at zero table offset (CL_P + workpiece_origin).
    Unreachable steps (t = -t0) keep the offset and are neither searched nor
    marked ``orientation`` (they get ``unreachable``).

    ``is_clear(steps (k,) int, offsets (k, 3)) -> (k,)``, given by a layer that has the
    collision scene (this one imports no fcl): 1 (or True) clear, 0 colliding, -1
    colliding through bodies whose relative pose no table offset changes (a proof for
    every offset). The ``nearest`` planner then takes the nearest feasible offset whose
    pose is also clear at the step, trying at most ``clear_tries`` feasible offsets per
    step (:func:`_plan_offsets_clear`).
    ``twist`` (N,) rad: a per-step twist about the tool axis instead of the
    machine's constant one (:mod:`psk_verify.kinematics.twist`).
    """
    n = len(cl_at_zero)
    if twist is not None:
        R_all, reachable = platform_rotation(axis, np.asarray(twist, float), tol=tol)
    else:
        R_all, reachable = platform_rotation(axis, machine.twist, tol=tol)
    if is_clear is not None:
        if table.planner != "nearest":
            raise ValueError(f"collision-aware offsets need the nearest planner, not {table.planner!r}")
        return _plan_offsets_clear(machine, table, cl_at_zero, tol, progress, is_clear, int(clear_tries), R_all, reachable, twist)
    hopeless = np.zeros(n, bool)
    hopeless[reachable] = cones_disjoint(machine, R_all[reachable])
    offsets = np.zeros((n, 3))
    case = np.full(n, CASE_HEXAPOD, dtype=np.int8)
    orient = np.zeros(n, bool)
    off = np.zeros(3)
    moves = searches = cells_total = truncated = 0
    i = 0
    chunk = 16  # grows while steps keep passing, shrinks after a table move
    while i < n:
        j_end = min(n, i + chunk)
        idx = np.arange(i, j_end)
        ok = np.ones(len(idx), bool)
        rr = reachable[idx]
        if np.any(rr):
            ok[rr] = feasible_offsets(machine, table, R_all[idx[rr], :, 2], cl_at_zero[idx[rr]] + off, np.broadcast_to(off, (int(rr.sum()), 3)), tol,
                                      None if twist is None else twist[idx[rr]])
        bad = np.nonzero(~ok)[0]
        if not len(bad):
            offsets[idx] = off
            i = j_end
            chunk = min(CHUNK, 2 * chunk)
            if progress:
                progress(i)
            continue
        j = idx[bad[0]]
        offsets[i:j] = off
        if hopeless[j]:
            new, cells, trunc = None, 0, False
        else:
            new, cells, trunc = _decide(machine, table, R_all[j], cl_at_zero[j], off, machine.cl0, tol,
                                        None if twist is None else float(twist[j]))
            searches += 1
        cells_total += cells
        truncated += int(trunc)
        if new is not None:
            if not np.array_equal(new, off):
                moves += 1
            off = new
            case[j] = CASE_TABLE
        else:
            case[j] = CASE_INFEASIBLE
            if hopeless[j]:
                orient[j] = True
            elif table.planner == "nearest":
                orient[j] = not trunc
            else:
                found, c2, t2 = nearest_feasible_offset(machine, table, R_all[j], cl_at_zero[j], off)
                cells_total += c2
                truncated += int(t2)
                orient[j] = found is None and not t2
        offsets[j] = off
        i = j + 1
        chunk = 16
        if progress:
            progress(i)
    return Plan(offsets, case, orient, moves, searches, cells_total, truncated)


def _plan_offsets_clear(machine, table, cl_at_zero, tol, progress, is_clear, clear_tries, R_all, reachable, twist) -> Plan:
    """:func:`plan_offsets` with the collision scene: the ``nearest`` planner's rule with
    "feasible" read as "kinematically feasible and clear in the scene at the step".

    A step whose current offset is feasible and clear keeps it (Table 2, case 1).
    Otherwise the feasible offsets come in the exact search's order
    (:class:`FeasibleOffsets`) and ``is_clear`` judges them in small batches; the
    first clear one is taken. Where none of the first ``clear_tries`` is clear (or
    there are no more), the step takes the offset the kinematics alone would have
    taken (the nearest feasible, possibly the current one) and is marked
    ``no_clear``; ``clear_exhausted`` says the offsets tried were all the feasible
    ones, or that ``is_clear`` answered -1 (a collision between bodies that all move
    with the offset, e.g. platform and table: the platform follows CL, which follows
    the table, so their relative pose is the offset's invariant); the search stops
    there. ``orientation`` keeps its meaning and its proof: no feasible offset at all.

    Steps are judged in chunks at the current offset (16, doubled while they pass, back
    to 16 after a step that needs a decision). A -1 at the current, kinematically
    feasible offset needs none: the step keeps the offset (``no_clear``, proven,
    ``clear_tries`` 1) and the chunk goes on, so a run of such steps costs one
    ``is_clear`` call per chunk, not per step. The answers do not depend on the
    chunks: offsets change only at a step that needs a decision, and every step before
    it is judged at the offset it keeps (tested against a one-step-at-a-time
    reference).
    """
    n = len(cl_at_zero)
    hopeless = np.zeros(n, bool)
    hopeless[reachable] = cones_disjoint(machine, R_all[reachable])
    offsets = np.zeros((n, 3))
    case = np.full(n, CASE_HEXAPOD, dtype=np.int8)
    orient = np.zeros(n, bool)
    tries = np.zeros(n, np.int64)
    no_clear = np.zeros(n, bool)
    exhausted = np.zeros(n, bool)
    invariant = np.zeros(n, bool)
    off = np.zeros(3)
    moves = searches = cells_total = truncated = clear_moves = 0
    i = 0
    chunk = 16
    while i < n:
        j_end = min(n, i + chunk)
        idx = np.arange(i, j_end)
        ok = np.ones(len(idx), bool)
        kin = np.ones(len(idx), bool)
        status = np.ones(len(idx), np.int64)
        rr = reachable[idx]
        if np.any(rr):
            kin[rr] = feasible_offsets(machine, table, R_all[idx[rr], :, 2], cl_at_zero[idx[rr]] + off,
                                       np.broadcast_to(off, (int(rr.sum()), 3)), tol, None if twist is None else twist[idx[rr]])
            ok = kin.copy()
            first_bad = np.nonzero(~kin)[0]
            test = np.nonzero(rr & kin)[0]
            if len(first_bad):  # the steps after the first infeasible one are judged again after it
                test = test[test < first_bad[0]]
            if len(test):
                status[test] = np.asarray(is_clear(idx[test], np.broadcast_to(off, (len(test), 3))), np.int64)
                ok[test] = status[test] != 0  # -1: no offset can clear it, the step keeps the offset (below)
        bad = np.nonzero(~ok)[0]
        upto = len(idx) if not len(bad) else bad[0]
        kept = idx[:upto][status[:upto] < 0]  # offset-invariant collisions at a feasible offset: no search
        tries[kept] = 1
        no_clear[kept] = exhausted[kept] = invariant[kept] = True
        if not len(bad):
            offsets[idx] = off
            i = j_end
            chunk = min(CHUNK, 2 * chunk)
            if progress:
                progress(i)
            continue
        j = idx[bad[0]]
        offsets[i:j] = off
        if hopeless[j]:
            case[j] = CASE_INFEASIBLE
            orient[j] = True
        else:
            searches += 1
            cand = FeasibleOffsets(machine, table, R_all[j], cl_at_zero[j], off)
            first, chosen, tried, proof = None, None, 0, False
            current_collides = bool(kin[bad[0]])  # the current offset was feasible and judged: it collides
            batch: list[np.ndarray] = []
            it = iter(cand)
            rounds = -1
            while chosen is None and not proof and tried < clear_tries:
                rounds += 1
                batch = []
                while len(batch) < min(1 << min(rounds, 3), clear_tries - tried):  # 1, 2, 4, 8...: most steps settle on the first
                    o = next(it, None)
                    if o is None:
                        break
                    if first is None:
                        first = o
                    if current_collides and np.array_equal(o, off):
                        tried += 1  # already judged above
                        continue
                    batch.append(o)
                if not batch:
                    break
                tried += len(batch)
                st = np.asarray(is_clear(np.full(len(batch), j), np.array(batch)), np.int64)
                stop = np.nonzero(st != 0)[0]
                if len(stop):
                    tried -= len(batch) - stop[0] - 1  # the offsets after it were not needed
                    if st[stop[0]] > 0:
                        chosen = batch[stop[0]]
                    else:
                        proof = True
            cells_total += cand.cells
            truncated += int(cand.truncated and chosen is None and first is None)
            tries[j] = tried
            new = chosen
            if chosen is None:
                no_clear[j] = first is not None
                exhausted[j] = first is not None and (proof or (cand.exhausted and tried >= 1))
                invariant[j] = proof
                new = first
            if new is not None:
                if not np.array_equal(new, off):
                    moves += 1
                    if chosen is not None and current_collides:
                        clear_moves += 1
                    case[j] = CASE_TABLE
                off = new
            else:
                case[j] = CASE_INFEASIBLE
                orient[j] = not cand.truncated
        offsets[j] = off
        i = j + 1
        chunk = 16
        if progress:
            progress(i)
    return Plan(offsets, case, orient, moves, searches, cells_total, truncated,
                clear_tries=tries, no_clear=no_clear, clear_exhausted=exhausted, clear_moves=clear_moves,
                clear_invariant=invariant)


def cones_disjoint(machine: Machine, R: np.ndarray) -> np.ndarray:
    """Steps that no position can make feasible, by the joint cones alone (N,) bool.

    Leg j's direction must lie in the base cone (axis s_cj, half-angle
    gamma_CD) and in the platform cone (axis R s_cj^DD, half-angle gamma_DD);
    when the two axes are more than gamma_CD + gamma_DD apart the cones share
    no direction, whatever the platform's position: a proof of ``orientation``
    that costs no search.
    """
    pm = np.einsum("nij,kj->nki", R, machine.platform_mount_axes)
    return (cone_angles(pm, machine.base_mount_axes) > machine.base_cone + machine.platform_cone).any(axis=1)


def _decide(machine, table, R, cl_at_zero, off, cl0, tol, twist=None):
    if table.planner == "nearest":
        return nearest_feasible_offset(machine, table, R, cl_at_zero, off)
    return _paper_walk(machine, table, R, cl_at_zero, off, cl0, tol, twist), 0, False


def _paper_walk(machine: Machine, table: Table, R: np.ndarray, cl_at_zero: np.ndarray, off: np.ndarray, cl0: np.ndarray, tol: Tolerances,
                twist: float | None = None) -> np.ndarray | None:
    """Table 3's walk (z compared with CL0, not S_RB). Evaluated as one batch, with the
    case's tolerance record (``unit_axis``, ``antipodal``, ``parallel``) like every other
    feasibility test of the plan."""
    inc = table.increment
    path = [off.copy()]
    cur = off.copy()
    limit = int(np.ceil(((table.travel[:, 1] - table.travel[:, 0]) / inc).sum())) + 3
    for _ in range(limit):
        delta = cl_at_zero + cur - cl0
        step = np.where(delta > 0.5 * inc, -inc, np.where(delta < -0.5 * inc, inc, 0.0))
        nxt = cur + step
        inside = (nxt > table.travel[:, 0]) & (nxt < table.travel[:, 1])
        step = np.where(inside, step, 0.0)
        if not np.any(step):
            break
        cur = cur + step
        path.append(cur.copy())
    path = np.array(path)
    k = len(path)
    ok = feasible_offsets(machine, table, np.broadcast_to(R[:, 2], (k, 3)), cl_at_zero + path, path, tol,
                          None if twist is None else np.full(k, twist))
    hit = np.nonzero(ok)[0]
    return None if not len(hit) else path[hit[0]]
