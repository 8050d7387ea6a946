"""Collision scene in python-fcl: every body, every step, and between steps.

Bodies, frames, case keys and the allowed-contact list: :mod:`psk_verify.scene.bodies`.

Per step (:func:`check_scene`)
------------------------------
* All piece transforms and world AABBs are computed for all steps at once (numpy).
* Leg-leg, all 15 pairs, real strut shape: for each of the four housing/rod
  combinations the exact capsule distance ``segment_distance - leg_diameter``
  (Ericson) is a lower bound of the flat-ended cylinders' distance, and equal
  to it when both closest points are interior to the segments (then the
  capsule's closest points lie on the cylinders' sides). FCL (GJK, signed) is
  asked only for combinations whose closest point is at a segment end and
  whose capsule value could still be the minimum. ``leg_leg_capsule`` is the
  capsule of the whole strut axis ``[B_j - housing_back s_j, A_j]``: the lower
  bound of the real shape (with ``housing_back = 0`` it is the kinematic core's
  capsule ``[B_j, A_j]``).
* Every other pair that is not an allowed contact: AABB distance first (a
  lower bound), FCL signed distance (``enable_signed_distance``; primitives use
  GJK/EPA; a mesh pair that overlaps -- FCL gives -1 -- or lies one inside the
  other -- FCL gives the positive surface distance -- is measured on the mesh's
  convex pieces, :mod:`psk_verify.scene.penetration`: the value is minus an upper
  bound of the minimum translation distance, exact for convex meshes) only for
  pairs whose lower bound is below
  ``max(clearance, the step's best distance so far)`` or is 0 (overlapping boxes)
  -- pairs that could be the nearest or could flag (a bound of 0 is never skipped:
  with ``clearance = 0`` a second collision at the same step must be reported). The ellipsoid part is FCL's ellipsoid primitive
  (exact up to GJK's tolerance, ~1e-6 mm measured), never a tessellation; a
  stock given as ``stock_allowance`` is the part grown by the allowance, so its
  distance is the part's minus the allowance (exact outside it).
* Codes: ``leg_leg:j-k`` (leg pair below 0), ``collision:a-b`` (other pairs below
  0), ``near_miss:a-b`` (0 <= distance < clearance, clearance > 0).

Between steps (the guarantee)
-----------------------------
For the move into step n the rates per unit fraction are: platform pieces
``|CL_n - CL_(n-1)| + theta rho`` (theta the rotation angle between the two
platform rotations, rho the piece's bounding radius about CL), table pieces
``|offset_n - offset_(n-1)|``, platform joints ``|dCL| + theta |A_j - CL|``
(:meth:`Scene.speeds`). Under the ``pose`` interpolation (CL linear, rotation by
slerp, offsets linear) a piece of fraction w moves a rigid body by at most ``w
rate``. A leg is bounded per piece from the leg lengths at the piece's ends
(:meth:`Scene.interval_bounds`): slide ``<= w v_A`` plus a turn of its direction
``|ds| <= min(2, 2 w v_A / d_end, w v_A / l_min)`` times its radius about B_j --
finite for every piece, however long the move (an arc bound alone is infinite
once a move is longer than a leg: issue 19 item 2). For a pair at (lower-bounded) distances
``d0, d1`` at a piece's ends, the distance inside is ``>= max(d0 - bound_0, d1 -
bound_1)``; where that is not positive and the bounds exceed ``sweep_mm`` the piece
is halved and the pair measured at the midpoint (poses from ``motion.between``),
until it is proven or a midpoint is below 0 (``swept:a-b``; ``leg_leg`` pairs too,
as ``swept:legj-legk``). The work is capped (``Tolerances.sweep_items_per_move``,
``sweep_items_total``): a pair still open at a cap is ``unproven:a-b`` (failing,
with a note in ``SceneResult.notes``), never clear.

**Guarantee** (pose and rpy interpolation; for rpy the rotation rate is the bound of
:func:`~psk_verify.kinematics.motion.rpy_rate_bound`): if a move reports no ``swept:`` or
``unproven:`` code, no checked pair penetrates by more than ``sweep_tolerance_mm``
(1e-3 mm) at any instant of it. For ``legs`` interpolation the path is the forward
kinematics of linear leg lengths; the rates are the fastest of 8 chords of the move
times 8, so the bound is first-order (a chord under-estimates the arc by O(step^2)).
FCL's ``continuousCollide`` is not used (it segfaults in python-fcl 0.7).
"""
from __future__ import annotations
import time
from dataclasses import replace
import numpy as np
from .bodies import SceneGeometry
from ..kinematics.motion import Motion, PoseSamples
from ..reasons import ReasonTable, pair_codes
from ..tolerances import Tolerances
from .results import PairEntries, SceneResult, SceneTables, SceneTiming, pair_index_dtype
from .sweep_proof import SweepProof, slice_poses
from .world import Scene
from ..vocabulary import EQ34_PAIR_NAMES, LEG_PAIR_NAMES

__all__ = ['check_scene', 'eq34_disagreement', 'eq34_disagreement_masks', 'SCENE_CHUNK_STEPS']
__all__ += ['clear_status', 'offset_invariant_pairs', 'CLEAR', 'BLOCKED', 'BLOCKED_INVARIANT', 'CLEAR_BAND_MM']  # issue 15


# --------------------------------------------------------------------------- entry point
SCENE_CHUNK_STEPS = 1024
"""Steps :func:`check_scene` measures at once. Its temporaries (the AABB bounds of every piece
pair, ~40 KB per step on the paper machine's 88 pairs) follow the chunk, not the program:
4,096 steps held ~160 MB at once (measured, 32k-step program), 1,024 a quarter of that, for
the same values (every step is measured on its own: ``tests/test_stream.py``). The chunk's
(k, P) distances, exactness and codes, and level 0 of the between-step proof, are made and
used here too: nothing (N, P) is held (measured at 28,408 steps: 54 MB peak inside the check
at 1,024 steps a chunk, 19 MB at 256; 167 B/step kept)."""


def _compiled(geometry, machine, tolerances: Tolerances, caller: str) -> Scene:
    """``geometry`` compiled (a :class:`Scene` is reused as it is); a compiled one must have been
    built with the same :attr:`Scene.TOLERANCE_FIELDS` (else ``ValueError``: its distances would be
    judged with another margin than the one asked for)."""
    if isinstance(geometry, Scene):
        differ = [k for k in Scene.TOLERANCE_FIELDS if getattr(geometry.tolerances, k) != getattr(tolerances, k)]
        if differ:
            raise ValueError(f"{caller}: the compiled Scene was built with other {', '.join(differ)}")
        return geometry
    return Scene(geometry, machine, tolerances=tolerances)


def check_scene(geometry: SceneGeometry, machine, motion: Motion, *, progress=None, sweep: bool = True,
                chunk: int = SCENE_CHUNK_STEPS, eq34_signed: np.ndarray | None = None,
                tolerances: Tolerances, keep_tables: bool = False) -> SceneResult:
    """Check every step of ``motion`` and (``sweep``) every move between steps.

    ``eq34_signed`` (N, 3), the core's literal eq 34 values for pairs (1,2), (3,4),
    (5,6): when given, ``result.eq34`` holds :func:`eq34_disagreement`.

    ``geometry`` may be a compiled :class:`Scene` (reuse it across calls).
    See the module docstring for the method and the between-step guarantee.
    ``progress(done, total)`` is called after each chunk of steps.
    ``tolerances`` (required: the case's record): ``sweep_mm`` and the proof's work caps
    ``sweep_items_per_move``, ``sweep_items_total`` (a move left open at a cap is
    ``unproven:<a>-<b>``, with a note); ``gjk_margin_mm``, ``depth_certify_mm``,
    ``depth_bracket_mm``, ``reflex_angle`` through the :class:`Scene`. A compiled scene must
    have been built with the same values of those four (else ``ValueError``: its distances
    would be judged with another margin than the one asked for).

    Memory: everything per (step, pair) is made and used ``chunk`` steps at a time (the
    distances, their exactness, level 0 of the between-step proof, the codes); the result
    keeps per step only the minimum clearance and its pair, the 15 leg-leg distances and
    the reason table, plus the distances where a pair carries a code
    (:class:`~psk_verify.scene.results.SceneResult`). ``keep_tables=True`` also keeps the
    full (N, P) ``distance``, ``exact``, ``unproven`` and (N, 15) ``leg_leg_capsule``
    (``result.tables``: for tests that compare every pair with an independent computation;
    ~1 KB per step on the paper machine). The values are the same either way and for any
    ``chunk``.
    """
    scene = _compiled(geometry, machine, tolerances, "check_scene")
    g = scene.geometry
    N = motion.n_steps
    st = motion.steps
    bad = ~(np.isfinite(st.platform2machine).all(axis=(1, 2)) & np.isfinite(st.platform_origin).all(axis=1)
            & np.isfinite(st.table_offset).all(axis=1))
    if np.any(bad):  # steps without a pose (the core flags them): measured nowhere, reported NaN
        good = np.nonzero(~bad)[0]
        if not len(good):
            raise ValueError("no step has a finite pose")
        fill = good[np.clip(np.searchsorted(good, np.arange(N)), 0, len(good) - 1)]
        src = np.where(bad, fill, np.arange(N))
        st = PoseSamples(st.platform2machine[src], st.platform_origin[src], st.table_offset[src],
                         st.cl_machine[src], st.cl_workpiece[src], st.axis[src])
        motion = Motion(st, motion.ell, motion.workpiece_origin, motion.interpolation,
                        motion.legs_to_poses, motion.leg_lengths)
    P = len(scene.pairs)
    chunk = max(1, int(chunk))
    clearance = float(g.clearance)
    scene.depth_log = []
    t0 = time.perf_counter()
    # kept per step
    min_clear = np.empty(N)
    imin = np.zeros(N, pair_index_dtype(P))
    leg_leg = np.empty((N, 15))
    # kept per pair: the minimum over the measured steps; the capsule bound's minima
    pair_min = np.full(P, np.inf)
    pair_min_step = np.zeros(P, np.int64)
    cap_best = _Argmin()
    leg_best = _Argmin()
    # sparse: the (step, pair) entries carrying an at-step code
    found: dict[str, list] = {"collision": [], "near_miss": []}
    at_step: list = []  # (keys, values) of those entries
    tables = None
    if keep_tables:
        tables = SceneTables(np.empty((N, P)), np.zeros((N, P), bool), np.zeros((N, P), bool), np.empty((N, 15)))
    proof = SweepProof(scene, motion, tolerances) if sweep and N > 1 else None
    calls = 0
    tag = object()
    allp = np.arange(15)
    nonleg = np.nonzero(~scene.pair_is_leg)[0]
    other = np.nonzero(~scene.pp_legleg)[0]  # non-leg-leg piece pairs
    other_pair = scene.pp_pair[other]  # non-decreasing (the pair table is built pair by pair)
    starts = np.r_[0, np.nonzero(np.diff(other_pair))[0] + 1]
    assert np.array_equal(other_pair[starts], nonleg)
    for c0 in range(0, N, chunk):
        c1 = min(N, c0 + chunk)
        X = scene.transforms(slice_poses(motion.steps, c0, c1))
        k = c1 - c0
        dist = np.empty((k, P))
        exact = np.zeros((k, P), bool)
        # legs: all 15 pairs, real shape
        smp = np.repeat(np.arange(k), 15)
        lp = np.tile(allp, k)
        cap, _ = scene.leg_capsule(X, smp, lp)
        cap = cap.reshape(k, 15)
        real, nc = scene.leg_real(X, smp, lp, (tag, c0))
        calls += nc
        dist[:, scene.leg_pair_col] = real.reshape(k, 15)
        exact[:, scene.leg_pair_col] = True
        # every other pair: AABB bound per piece pair, FCL where it could be the nearest or flag
        best = real.reshape(k, 15).min(axis=1)
        lbo = scene.aabb_lower_bound(X, pp=other)  # (k, non-leg-leg piece pairs)
        thr = np.maximum(np.maximum(clearance, best), 0.0)
        # a bound of 0 (overlapping boxes) can hide a collision even when clearance = 0
        ci, cj = np.nonzero((lbo < thr[:, None]) | (lbo <= 0.0))
        val = lbo.copy()
        asked = np.zeros_like(lbo, bool)
        if len(ci):
            order = np.lexsort((lbo[ci, cj], ci))
            ci, cj = ci[order], cj[order]
            qa, qb, off = scene.pp_a[other].tolist(), scene.pp_b[other].tolist(), scene.pp_off[other].tolist()
            lbl = lbo[ci, cj].tolist()
            bestl = best.tolist()
            for i, j, l in zip(ci.tolist(), cj.tolist(), lbl):
                if l >= max(clearance, bestl[i], 0.0) and l > 0.0:
                    continue
                v = scene.fcl_distance(qa[j], qb[j], X, i, ((tag, c0), i)) - off[j]
                calls += 1
                val[i, j] = v
                asked[i, j] = True
                if v < bestl[i]:
                    bestl[i] = v
        del X, lbo
        # body pair = min over its piece pairs (FCL where asked, else the AABB bound);
        # exact where the minimum is an asked value no unasked bound undercuts
        vb = np.minimum.reduceat(val, starts, axis=1)
        un = np.minimum.reduceat(np.where(asked, np.inf, val), starts, axis=1)
        ex = np.minimum.reduceat(np.where(asked, val, np.inf), starts, axis=1)
        dist[:, nonleg] = vb
        exact[:, nonleg] = np.isfinite(ex) & (ex <= un)
        del val, asked, vb, un, ex
        if proof is not None:  # level 0 of the between-step proof: on the values as measured
            proof.add(c0, dist, exact)
        badc = bad[c0:c1]
        if np.any(badc):
            dist[badc] = np.nan
            exact[badc] = False
            cap[badc] = np.nan
        _keep_chunk(c0, dist, exact, cap, clearance, scene, min_clear, imin, leg_leg, pair_min, pair_min_step,
                    cap_best, leg_best, found, at_step, tables)
        if progress is not None:
            progress(c1, N)
    steps_s = time.perf_counter() - t0

    t1 = time.perf_counter()
    work = None
    none = np.zeros(0, np.int64)
    swept = unproven = none
    ends = (none, np.zeros(0), np.zeros(0, bool))
    if proof is not None:
        swept, unproven, work = proof.finish()
        ends = proof.ends()
    sweep_s = time.perf_counter() - t1

    if np.any(bad) and P:
        # neither a pose-less step nor the move out of one is judged
        judged = ~(bad | np.r_[False, bad[:-1]])
        swept = swept[judged[swept // P]]
        unproven = unproven[judged[unproven // P]]
        if work is not None:
            work = replace(work, unproven_moves=tuple(int(i) for i in np.unique(unproven // P)))
    coll = _concat(found["collision"])
    sw = np.setdiff1d(swept, coll)
    un = np.setdiff1d(np.setdiff1d(unproven, coll), swept)
    reasons = _reason_table(scene.pairs, N, {"collision": coll, "near_miss": _concat(found["near_miss"]),
                                             "swept": sw, "unproven": un})
    flagged = _flagged(P, at_step, np.union1d(sw, un), ends)
    if tables is not None and P:
        tables.unproven.reshape(-1)[unproven] = True
    leg_caps = None if cap_best.step is None else (cap_best.value, cap_best.step, cap_best.col)
    leg_min = None if leg_best.step is None else (leg_best.value, leg_best.step, leg_best.col, leg_best.extra)
    return SceneResult(
        pairs=scene.pairs,
        min_clearance=min_clear,
        min_pair_index=imin,
        reasons=reasons,
        leg_leg=leg_leg,
        flagged=flagged,
        pair_min=np.where(np.isfinite(pair_min), pair_min, np.nan),
        pair_min_step=pair_min_step,
        leg_leg_capsule_min=leg_caps,
        leg_leg_min=leg_min,
        clearance=clearance,
        timing=SceneTiming(steps_s, sweep_s, calls, work.fcl_calls if work else 0, work.samples if work else 0),
        eq34=None if eq34_signed is None else eq34_disagreement(eq34_signed, leg_leg, g.legs.diameter),
        legs=f"telescopic strut, {g.legs.stages} stages of {g.legs.stage_length:g} mm, diameter {g.legs.diameter:g} mm",
        mesh_depth=_mesh_depth_summary(scene) if np.any(scene.piece_is_mesh) else None,
        sweep=work,
        notes=() if work is None or work.note() is None else (work.note(),),
        gjk_margin_mm=float(tolerances.gjk_margin_mm),
        sweep_tolerance_mm=float(tolerances.sweep_mm),
        tables=tables,
    )


class _Argmin:
    """The first (step, column) of the smallest finite value seen, over chunks in step order
    (what ``np.nanargmin`` of the whole (N, C) table gives), with a value read there."""

    def __init__(self):
        self.value = np.inf
        self.step = self.col = None
        self.extra = None

    def update(self, c0: int, table: np.ndarray, extra: np.ndarray | None = None) -> None:
        t = np.where(np.isnan(table), np.inf, table)
        if not t.size:
            return
        flat = int(np.argmin(t))
        n, c = divmod(flat, t.shape[1])
        v = t[n, c]
        if np.isfinite(v) and (self.step is None or v < self.value):
            self.value, self.step, self.col = float(table[n, c]), c0 + n, c
            self.extra = None if extra is None else float(extra[n, c])


def _keep_chunk(c0, dist, exact, cap, clearance, scene, min_clear, imin, leg_leg, pair_min, pair_min_step,
                cap_best, leg_best, found, at_step, tables) -> None:
    """What the result keeps of one chunk's (k, P) tables (pose-less steps already NaN)."""
    k, P = dist.shape
    c1 = c0 + k
    ll = dist[:, scene.leg_pair_col]
    leg_leg[c0:c1] = ll
    cap_best.update(c0, cap)
    leg_best.update(c0, ll, cap)
    if P:
        d = np.nan_to_num(dist, nan=np.inf)
        i = np.argmin(d, axis=1)
        imin[c0:c1] = i
        min_clear[c0:c1] = dist[np.arange(k), i]
        # per pair minimum over the steps (the first step holding it)
        j = np.argmin(d, axis=0)
        v = d[j, np.arange(P)]
        better = v < pair_min
        pair_min[better] = v[better]
        pair_min_step[better] = c0 + j[better]
        # at-step codes: collision (leg_leg for two legs) below 0, near_miss below the clearance
        with np.errstate(invalid="ignore"):
            coll = exact & (dist < 0)
            near = exact & (dist >= 0) & (dist < clearance) if clearance > 0 else np.zeros_like(coll)
        for kind, mask in (("collision", coll), ("near_miss", near)):
            n, c = np.nonzero(mask)
            if len(n):
                found[kind].append((c0 + n) * P + c)
        n, c = np.nonzero(coll | near)
        if len(n):
            at_step.append(((c0 + n) * P + c, dist[n, c]))
    else:
        min_clear[c0:c1] = np.inf
    if tables is not None:
        tables.distance[c0:c1] = dist
        tables.exact[c0:c1] = exact
        tables.leg_leg_capsule[c0:c1] = cap


def _concat(parts: list) -> np.ndarray:
    return np.concatenate(parts).astype(np.int64) if parts else np.zeros(0, np.int64)


def _reason_table(pairs: tuple[str, ...], N: int, keys: dict[str, np.ndarray]) -> ReasonTable:
    """The scene's reason table (the codes that occur, sorted) from the sparse keys
    ``step * P + pair`` of each kind: ``collision`` (``leg_leg:j-k`` for two legs) where the
    exact distance is below 0, ``near_miss`` where it is below the clearance, ``swept`` (a
    move into the step penetrates, no collision at it) and ``unproven`` (the proof stopped at
    its cap, neither of the others)."""
    P = len(pairs)
    columns = {}
    for kind, k in keys.items():
        if not len(k):
            continue
        names = pair_codes(kind, pairs)
        steps, cols = np.divmod(k, P)
        for c in np.unique(cols):
            col = np.zeros(N, bool)
            col[steps[cols == c]] = True
            columns[names[c]] = col
    return ReasonTable.occurred(columns, steps=N)


def _flagged(P: int, at_step: list, between: np.ndarray, ends) -> PairEntries:
    """The distances of the (step, pair) entries carrying a code: the at-step ones as
    measured, the between-step ones (``swept``, ``unproven``) at their move's end step from
    the proof's record of its open items (exact there as measured)."""
    keys = _concat([k for k, _ in at_step])
    vals = np.concatenate([v for _, v in at_step]) if at_step else np.zeros(0)
    ex = np.ones(len(keys), bool)
    extra = np.setdiff1d(between, keys)
    if len(extra):
        ek, ev, ee = ends
        pos = np.searchsorted(ek, extra)
        assert np.all(ek[pos] == extra), "a between-step entry the proof did not open"
        keys = np.r_[keys, extra]
        vals = np.r_[vals, ev[pos]]
        ex = np.r_[ex, ee[pos]]
    order = np.argsort(keys, kind="stable")
    keys, vals, ex = keys[order], vals[order], ex[order]
    steps, cols = np.divmod(keys, max(P, 1))
    return PairEntries(steps.astype(np.int64), cols.astype(pair_index_dtype(P)), vals, ex)


# --------------------------------------------------------------------------- clear or not, per step
CLEAR, BLOCKED, BLOCKED_INVARIANT = 1, 0, -1
""":func:`clear_status`'s answers: no collision and no near miss at the step; some; some
through a pair the caller named offset-invariant (the collision-aware planner's proof)."""

CLEAR_BAND_MM = 1.0
"""How far above the clearance a piece pair's AABB bound may lie and still be measured by
:func:`clear_status`. :func:`check_scene` flags a pair only where an FCL value it asked
for is below the clearance; a piece whose AABB bound is at least ``clearance +
CLEAR_BAND_MM`` could only give such a value if FCL reported a distance
``CLEAR_BAND_MM - gjk_margin_mm`` (0.998 mm) below the true one, which is at least the
AABB bound (GJK's error on these primitives: 7.5e-5 mm measured, LIBRARY-NOTES), so it is
not measured. A piece inside the band is measured, and when its value is below the
clearance the step is judged by check_scene's own procedure (see :func:`clear_status`)."""


def offset_invariant_pairs(scene: Scene) -> tuple[str, ...]:
    """The checked body pairs of a compiled scene whose distance no table offset changes:
    both bodies have pieces and every piece is platform-borne (``platform`` frame: they
    follow CL, which follows the offset, turned by t and the twist alone) or table-borne
    (``table`` frame). Legs (whose shape changes with the offset), the fixed base and a
    stock without pieces of its own are in none of them (that stock is the part grown by
    the allowance, moved by the offset too, but not claimed here)."""
    frames: dict[str, set] = {}
    for p in scene.geometry.pieces:
        frames.setdefault(p.body, set()).add(p.frame)
    rigid = {b for b, fr in frames.items() if fr <= {"platform", "table"}}
    return tuple(pr for pr in scene.pairs if all(b in rigid for b in pr.split("-")))


def clear_status(geometry: SceneGeometry, machine, poses: PoseSamples, *, tolerances: Tolerances,
                 invariant=(), band_mm: float = CLEAR_BAND_MM, chunk: int = SCENE_CHUNK_STEPS) -> np.ndarray:
    """Per pose (k,) int8: :data:`CLEAR` (1) where ``check_scene(..., sweep=False)`` would
    report no code at the step, :data:`BLOCKED_INVARIANT` (-1) where it would report a
    ``collision``/``near_miss`` of a pair in ``invariant`` (body-pair names), else
    :data:`BLOCKED` (0) -- the same answer, without building its distance table and
    reason table and without measuring pairs that cannot flag (the collision-aware table
    planner asks this for many candidate offsets, issue 15; measured in
    docs/decisions.md).

    Why it is the same answer: check_scene flags a body pair exactly where one of its
    piece pairs was measured (FCL, minus ``gjk_margin_mm`` and the stock allowance) below
    the clearance C (collision below 0, near miss below C; with C = 0 only collisions), and
    a leg pair where its real-shape distance is below C. It measures every piece pair
    whose AABB bound is below C or not positive, and one with a larger bound only when
    the bound is below the step's smallest distance found so far. Here, per step:

    1. piece pairs of ``invariant`` pairs with an AABB bound below C or not positive,
       nearest bound first: measured; the first below C answers -1;
    2. leg pairs whose capsule distance (a lower bound of the real shape, the same
       numbers) is below C: the real-shape distance; below C answers 0; then the other
       piece pairs with a bound below C or not positive: the first below C answers 0;
    3. piece pairs with a bound in ``[C, C + band_mm)`` (invariant ones before step 2):
       measured; where one is below C, check_scene's flag depends on the order it
       measured in, and the step is judged by check_scene's own procedure (every leg
       pair's real distance, then the piece pairs in its order, skipping as it skips);
    4. else 1. Piece pairs bounded at ``C + band_mm`` or more are not measured
       (:data:`CLEAR_BAND_MM` says why they cannot flag).

    A pose that is not finite is 1, as check_scene (which measures it nowhere and
    reports no code). ``geometry`` may be a compiled :class:`Scene` (reuse it across
    calls; the same tolerance fields as check_scene's must match). Tested equal to
    check_scene's reasons on the paper cases at their offsets and shifted ones
    (``tests/test_clear_status.py``).
    """
    scene = _compiled(geometry, machine, tolerances, "clear_status")
    names = set(invariant)
    unknown = names - set(scene.pairs)
    if unknown:
        raise ValueError(f"clear_status: {sorted(unknown)} are not checked pairs of the scene")
    n = len(poses)
    out = np.full(n, CLEAR, np.int8)
    finite = (np.isfinite(poses.platform2machine).all(axis=(1, 2)) & np.isfinite(poses.platform_origin).all(axis=1)
              & np.isfinite(poses.table_offset).all(axis=1))
    good = np.flatnonzero(finite)
    if not len(good) or not len(scene.pairs):
        return out
    if not finite.all():
        poses = PoseSamples(*(np.asarray(a)[good] for a in (poses.platform2machine, poses.platform_origin,
                                                             poses.table_offset, poses.cl_machine, poses.cl_workpiece,
                                                             poses.axis)))
    C = float(scene.geometry.clearance)
    hi = C + float(band_mm)
    inv_pair = np.array([p in names for p in scene.pairs], bool)
    other = np.nonzero(~scene.pp_legleg)[0]  # the same piece pairs, in the same order, as check_scene's
    pair_of = scene.pp_pair[other]
    inv_col = inv_pair[pair_of]
    qa, qb, off = scene.pp_a[other].tolist(), scene.pp_b[other].tolist(), scene.pp_off[other].tolist()
    allp = np.arange(15)
    depth_log, scene.depth_log = scene.depth_log, []
    tag = object()
    try:
        for c0 in range(0, len(good), chunk):
            c1 = min(len(good), c0 + chunk)
            X = scene.transforms(slice_poses(poses, c0, c1))
            k = c1 - c0
            cap, _ = scene.leg_capsule(X, np.repeat(np.arange(k), 15), np.tile(allp, k))
            cap = cap.reshape(k, 15)
            lbo = scene.aabb_lower_bound(X, pp=other)  # (k, non-leg-leg piece pairs)
            must = (lbo < C) | (lbo <= 0.0)
            band = ~must & (lbo < hi)
            legs = cap < C
            busy = np.flatnonzero(must.any(axis=1) | band.any(axis=1) | legs.any(axis=1))
            for i in busy.tolist():
                key = ((tag, c0), i)

                def value(j: int) -> float:
                    return scene.fcl_distance(qa[j], qb[j], X, i, key) - off[j]

                def by_bound(mask) -> list:
                    cols = np.flatnonzero(mask)
                    return cols[np.argsort(lbo[i, cols], kind="stable")].tolist()

                status = None
                for j in by_bound(must[i] & inv_col):
                    if value(j) < C:
                        status = BLOCKED_INVARIANT
                        break
                if status is None and any(value(j) < C for j in by_bound(band[i] & inv_col)):
                    status = _check_scene_status(scene, X, i, key, lbo[i], qa, qb, off, inv_pair)
                if status is None and legs[i].any():
                    lp = np.flatnonzero(legs[i])
                    real, _ = scene.leg_real(X, np.full(len(lp), i), lp, (tag, c0))
                    if (real < C).any():
                        status = BLOCKED
                if status is None and any(value(j) < C for j in by_bound(must[i] & ~inv_col)):
                    status = BLOCKED
                if status is None and any(value(j) < C for j in by_bound(band[i] & ~inv_col)):
                    status = _check_scene_status(scene, X, i, key, lbo[i], qa, qb, off, inv_pair)
                out[good[c0 + i]] = CLEAR if status is None else status
    finally:
        scene.depth_log = depth_log
    return out


def _check_scene_status(scene: Scene, X, i: int, key, lb: np.ndarray, qa, qb, off, inv_pair: np.ndarray) -> int:
    """:func:`clear_status`'s answer at sample ``i`` of ``X`` by check_scene's own per-step
    procedure: every leg pair's real-shape distance (their minimum starts the step's
    best), then the non-leg-leg piece pairs in its order (bound, then column), each
    measured unless its bound is positive and at least ``max(C, best so far, 0)``; a
    pair flags where a measured value is below the clearance C."""
    C = float(scene.geometry.clearance)
    real, _ = scene.leg_real(X, np.full(15, i), np.arange(15), key[0])
    flagged = np.zeros(len(scene.pairs), bool)
    flagged[scene.leg_pair_col[real < C]] = True
    best = float(real.min())
    thr = max(C, best, 0.0)
    cols = np.flatnonzero((lb < thr) | (lb <= 0.0))
    pair_of = scene.pp_pair[np.nonzero(~scene.pp_legleg)[0]]
    for j in cols[np.argsort(lb[cols], kind="stable")].tolist():
        bound = float(lb[j])
        if bound >= max(C, best, 0.0) and bound > 0.0:
            continue
        v = scene.fcl_distance(qa[j], qb[j], X, i, key) - off[j]
        best = min(best, v)
        if v < C:
            flagged[pair_of[j]] = True
    if (flagged & inv_pair).any():
        return BLOCKED_INVARIANT
    return BLOCKED if flagged.any() else CLEAR


def _mesh_depth_summary(scene: Scene) -> dict:
    """How the penetration depths of mesh pieces were bounded (``psk_verify.scene.penetration``)."""
    log = scene.depth_log
    gaps = [b.upper - b.lower for b in log if not b.certified]
    return {"measured": len(log), "certified": sum(b.certified for b in log),
            "max_bracket_mm": max(gaps) if gaps else 0.0,
            "reported": "upper bound of the minimum translation distance (-D_up)"}


# --------------------------------------------------------------------------- eq 34 vs true
def eq34_disagreement_masks(eq34_h: np.ndarray, leg_leg: np.ndarray, leg_diameter: float) -> tuple[np.ndarray, np.ndarray]:
    """Where the paper's eq 34 and the true leg-leg distance disagree, per step and pair.

    Parameters
    ----------
    eq34_h : (N, 3) the literal signed eq 34 value h for pairs (1,2), (3,4), (5,6), mm
        (the kinematic core's); its verdict is ``h > leg_diameter``.
    leg_leg : (N, 15) true (real-shape) leg distances, surface to surface, pairs
        in :data:`LEG_PAIR_NAMES` order; the true verdict is ``distance >= 0``.

    Returns ``(eq34_only, true_only)``, two (N, 15) bool arrays: eq 34 fails where
    the legs are clear (only eq 34's three pairs can hold it), and the legs collide
    where eq 34 passes or does not look (its other twelve pairs). A step whose true
    distance is not finite (no pose: never measured) disagrees nowhere.
    """
    h = np.asarray(eq34_h, float)
    true = np.asarray(leg_leg, float)
    measured = np.isfinite(true)
    tok = true >= 0
    eok = np.ones(true.shape, bool)  # eq 34 does not look at the other pairs
    for col, name in enumerate(EQ34_PAIR_NAMES):
        eok[:, LEG_PAIR_NAMES.index(name)] = h[:, col] > leg_diameter
    return measured & tok & ~eok, measured & ~tok & eok


def eq34_disagreement(eq34_h: np.ndarray, leg_leg: np.ndarray, leg_diameter: float) -> dict:
    """The digest of :func:`eq34_disagreement_masks` for summary.json's ``scene.eq34_vs_true``.

    Sized by the pairs, never by the steps, so summary.json stays small on long
    programs (issue 17). Keys:

    ``counts``  (step, pair) disagreements per kind, ``eq34_only`` (eq 34 fails, the
                legs are clear) and ``true_only`` (the legs collide, eq 34 passes or
                does not look at the pair);
    ``steps``   steps with at least one disagreement of each kind;
    ``pairs``   per pair with any disagreement (``"j-k"``, :data:`LEG_PAIR_NAMES` order),
                per kind: ``count``, ``first_step``, ``last_step`` and ``worst`` -- for
                ``eq34_only`` the step where h is smallest (eq 34 most wrong), for
                ``true_only`` the step where the true distance is smallest (the
                deepest collision eq 34 misses); each with ``eq34_h`` (null for the
                pairs eq 34 never checks) and ``true_mm``; ties: the first step.

    The per-step values stay in program.csv: ``eq34_h12``, ``eq34_h34``, ``eq34_h56``
    beside the true ``leg_leg_12``, ``leg_leg_34``, ``leg_leg_56``; collisions of the
    other pairs are their ``leg_leg:<j>-<k>`` reason codes.
    """
    h = np.asarray(eq34_h, float)
    true = np.asarray(leg_leg, float)
    masks = dict(zip(("eq34_only", "true_only"), eq34_disagreement_masks(h, true, leg_diameter)))
    pairs: dict[str, dict] = {}
    for c, name in enumerate(LEG_PAIR_NAMES):
        e = h[:, EQ34_PAIR_NAMES.index(name)] if name in EQ34_PAIR_NAMES else None
        for kind, mask in masks.items():
            idx = np.flatnonzero(mask[:, c])
            if not len(idx):
                continue
            key = e if kind == "eq34_only" else true[:, c]
            n = int(idx[np.argmin(key[idx])])  # argmin: the first of equal values
            pairs.setdefault(name, {})[kind] = {
                "count": int(len(idx)),
                "first_step": int(idx[0]),
                "last_step": int(idx[-1]),
                "worst": {"step": n, "eq34_h": None if e is None else float(e[n]), "true_mm": float(true[n, c])},
            }
    return {
        "counts": {k: int(m.sum()) for k, m in masks.items()},
        "steps": {k: int(m.any(axis=1).sum()) for k, m in masks.items()},
        "pairs": pairs,
        "per_step": "program.csv: eq34_h12, eq34_h34, eq34_h56 beside leg_leg_12, leg_leg_34, leg_leg_56; the other pairs' collisions are leg_leg:<j>-<k> reason codes",
    }
