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
finite for every piece, however long the move (the old whole-move
``phi = dA / (min d - dA)`` was infinite once a move was longer than a leg, so
nothing was ever proven: issue 19 item 2). For a pair at (lower-bounded) distances
``d0, d1`` at a piece's ends, the distance inside is ``>= max(d0 - bound_0, d1 -
bound_1)``; where that is not positive and the bounds exceed ``sweep_mm`` the piece
is halved and the pair measured at the midpoint (poses from ``motion.between``),
until it is proven or a midpoint is below 0 (``swept:a-b``; ``leg_leg`` pairs too,
as ``swept:legj-legk``). The work is capped (``Tolerances.sweep_items_per_move``,
``sweep_items_total``): a pair still open at a cap is ``unproven:a-b`` (failing,
with a note in ``SceneResult.notes``), never clear.

**Guarantee** (pose interpolation): if a move reports no ``swept:`` or
``unproven:`` code, no checked pair penetrates by more than ``sweep_tolerance_mm``
(1e-3 mm) at any instant of it. For ``legs`` interpolation the path is the forward
kinematics of linear leg lengths; the rates are the fastest of 8 chords of the move
times 8, so the bound is first-order (a chord under-estimates the arc by O(step^2)).
FCL's ``continuousCollide`` is not used (it segfaults in python-fcl 0.7).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import fcl
import numpy as np

from .bodies import BODY_INDEX, BODY_NAMES, LEG_PAIRS, MachineArrays, Piece, SceneGeometry, allowed_pairs, pair_name
from ..geometry.segments import segment_distance
from ..kinematics.motion import Motion, PoseSamples
from .penetration import Solid, contained, mtd_bounds
from ..geometry.rotations import minimal_rotation_from_z, rotation_angle
from ..tolerances import DEFAULT_TOLERANCES, Tolerances

__all__ = [
    "SceneResult",
    "SceneTiming",
    "SweepWork",
    "Scene",
    "check_scene",
    "eq34_disagreement",
    "eq34_disagreement_masks",
    "export_scene",
    "write_scene",
    "SWEEP_TOLERANCE_MM",
]

SWEEP_TOLERANCE_MM = DEFAULT_TOLERANCES.sweep_mm
GJK_MARGIN_MM = DEFAULT_TOLERANCES.gjk_margin_mm
LEG_PAIR_NAMES = tuple(f"{j + 1}-{k + 1}" for j, k in LEG_PAIRS)
LEGS_MODEL_PIECES = 8
"""Legs interpolation: pieces per move whose chords estimate the speeds (first order)."""
SWEEP_CHUNK = 4096
"""Frontier items evaluated at once (bounds the poses' transforms held in memory)."""
_REQ = fcl.DistanceRequest(enable_nearest_points=False, enable_signed_distance=True)


@dataclass(frozen=True)
class SceneTiming:
    steps_s: float  # end-pose check, wall seconds
    sweep_s: float  # between-step check, wall seconds
    fcl_calls: int  # FCL distance calls at the steps
    sweep_fcl_calls: int  # FCL distance calls between steps
    sweep_samples: int  # intermediate poses evaluated


@dataclass(frozen=True)
class SweepWork:
    """What the between-step proof did, and where it stopped (deterministic counts)."""

    items: int  # (sub-interval midpoint, body pair) distance evaluations
    samples: int  # intermediate poses evaluated
    fcl_calls: int
    items_per_move_cap: int
    items_total_cap: int
    unproven_moves: tuple[int, ...] = ()  # steps whose move into them has an unproven pair
    total_cap_reached: bool = False

    def summary(self) -> dict:
        return {"items": self.items, "samples": self.samples, "items_per_move_cap": self.items_per_move_cap,
                "items_total_cap": self.items_total_cap, "unproven_moves": len(self.unproven_moves),
                "first_unproven_step": self.unproven_moves[0] if self.unproven_moves else None,
                "total_cap_reached": self.total_cap_reached}

    def note(self) -> str | None:
        if not self.unproven_moves:
            return None
        k = len(self.unproven_moves)
        why = ("the program's cap was reached" if self.total_cap_reached else "the per-move cap was reached")
        return (f"between-step collision proof not finished on {k} move(s) (first: into step {self.unproven_moves[0]}): "
                f"{why} (sweep_items_per_move = {self.items_per_move_cap}, sweep_items_total = {self.items_total_cap} "
                f"distance evaluations); their open pairs are reported unproven:<a>-<b>, not clear")


@dataclass(frozen=True)
class SceneResult:
    """Per-step scene verdict. Distances mm, signed (negative = penetration)."""

    pairs: tuple[str, ...]  # the checked body pairs (P), SPEC 8 order
    distance: np.ndarray  # (N, P): exact where ``exact``, else a lower bound (AABB)
    exact: np.ndarray  # (N, P) bool
    min_clearance: np.ndarray  # (N,) smallest distance of any checked pair
    min_pair: tuple[str, ...]  # (N,) the pair holding it
    reasons: tuple[tuple[str, ...], ...]  # (N,) codes per step, sorted
    leg_leg: np.ndarray  # (N, 15) real strut shape, pairs LEG_PAIR_NAMES
    leg_leg_capsule: np.ndarray  # (N, 15) capsule lower bound of the whole strut
    leg_pairs: tuple[str, ...] = LEG_PAIR_NAMES
    clearance: float = 1.0
    timing: SceneTiming | None = None
    eq34: dict | None = None  # eq34_disagreement(...) when check_scene got the core's eq 34 values
    legs: str = ""  # the leg model used, for the report
    mesh_depth: dict | None = None  # penetration depths of mesh pieces: how many, how many exact, widest bracket
    unproven: np.ndarray | None = None  # (N, P) bool: the between-step proof stopped at its work cap
    sweep: SweepWork | None = None
    notes: tuple[str, ...] = ()  # for summary.json ``notes`` (e.g. moves left unproven)

    @property
    def ok(self) -> np.ndarray:
        return np.array([len(r) == 0 for r in self.reasons], bool)

    def column(self, pair: str) -> np.ndarray:
        return self.distance[:, self.pairs.index(pair)]

    def summary(self) -> dict:
        """JSON-ready digest for summary.json (``scene`` key)."""
        N = len(self.reasons)
        out: dict = {"pairs_checked": len(self.pairs), "clearance_mm": self.clearance, "legs": self.legs,
                     "gjk_margin_mm": GJK_MARGIN_MM, "sweep_tolerance_mm": SWEEP_TOLERANCE_MM}
        if N and np.any(np.isfinite(self.min_clearance)):
            i = int(np.nanargmin(self.min_clearance))
            out["min_clearance"] = {"value": float(self.min_clearance[i]), "step": i, "pair": self.min_pair[i]}
            n, c = np.unravel_index(int(np.nanargmin(self.leg_leg)), self.leg_leg.shape)
            out["leg_leg_min"] = {"value": float(self.leg_leg[n, c]), "step": int(n), "pair": self.leg_pairs[c],
                                  "capsule": float(self.leg_leg_capsule[n, c])}
            n, c = np.unravel_index(int(np.nanargmin(self.leg_leg_capsule)), self.leg_leg_capsule.shape)
            out["leg_leg_capsule_min"] = {"value": float(self.leg_leg_capsule[n, c]), "step": int(n), "pair": self.leg_pairs[c]}
        counts: dict[str, int] = {}
        for rs in self.reasons:
            for code in rs:
                counts[code] = counts.get(code, 0) + 1
        out["failures"] = dict(sorted(counts.items()))
        if self.timing is not None:
            t = self.timing
            out["timing"] = {"steps_s": t.steps_s, "sweep_s": t.sweep_s, "fcl_calls": t.fcl_calls,
                             "sweep_fcl_calls": t.sweep_fcl_calls, "sweep_samples": t.sweep_samples}
        if self.eq34 is not None:
            out["eq34_vs_true"] = self.eq34
        if self.mesh_depth is not None:
            out["mesh_depth"] = self.mesh_depth
        if self.sweep is not None:
            out["sweep"] = self.sweep.summary()
        return out


# --------------------------------------------------------------------------- pieces
def _fcl_geometry(p: Piece):
    if p.kind == "cylinder":
        return fcl.Cylinder(*p.dims)
    if p.kind == "box":
        return fcl.Box(*p.dims)
    if p.kind == "sphere":
        return fcl.Sphere(p.dims[0])
    if p.kind == "ellipsoid":
        return fcl.Ellipsoid(*p.dims)
    if p.kind == "mesh":
        m = fcl.BVHModel()
        V = np.asarray(p.mesh.vertices, float)
        F = np.asarray(p.mesh.faces, np.int64)
        m.beginModel(len(V), len(F))
        m.addSubModel(V, F)
        m.endModel()
        return m
    raise ValueError(p.kind)  # pragma: no cover


@dataclass
class _Transforms:
    R: np.ndarray  # (k, n_pieces, 3, 3)
    t: np.ndarray  # (k, n_pieces, 3)
    lo: np.ndarray  # (k, n_pieces, 3)
    hi: np.ndarray
    seg0: np.ndarray  # (k, nL, 3) leg stage axis ends
    seg1: np.ndarray
    A: np.ndarray  # (k, 6, 3) platform joints in H0
    leg_len: np.ndarray  # (k, 6)


class Scene:
    """The compiled scene: FCL objects for every piece and the pair table.

    Pieces ``i * 6 + j`` (i < stages) are the stages of leg j, then ``geometry.pieces``.
    """

    def __init__(self, geometry: SceneGeometry, machine):
        self.geometry = geometry
        self.machine = m = MachineArrays.coerce(machine)
        L = geometry.legs
        self.B = np.asarray(m.base_joints, float)
        self.a_hd = np.asarray(m.platform_joints, float)
        self.cl_hd = np.array([0.0, 0.0, -m.ell])
        self.others = list(geometry.pieces)
        self.nL = nL = 6 * L.stages
        self.piece_body = [f"leg{j + 1}" for i in range(L.stages) for j in range(6)] + [p.body for p in self.others]
        self.piece_is_mesh = np.array([False] * nL + [p.kind == "mesh" for p in self.others])
        stage = fcl.Cylinder(L.radius, L.stage_length)
        # one cylinder per leg, resized to the leg's length, for leg-leg distances (the stages' union)
        self.leg_whole_geom = [fcl.Cylinder(L.radius, L.stage_length) for _ in range(6)]
        self.leg_whole = [fcl.CollisionObject(c, fcl.Transform()) for c in self.leg_whole_geom]
        self._leg_state = [None] * 6
        geoms = [stage] * nL + [_fcl_geometry(p) for p in self.others]
        self.objects = [fcl.CollisionObject(g, fcl.Transform()) for g in geoms]
        # the same shapes for penetration depth (psk_verify.scene.penetration): own FCL objects,
        # convex pieces of a mesh built on first need
        self.solids = [Solid("cylinder", (L.radius, L.stage_length), geometry=stage) for _ in range(nL)] + [
            Solid(p.kind, p.dims, p.mesh, geometry=gm) for p, gm in zip(self.others, geoms[nL:])]
        self.depth_log: list = []  # DepthBounds of every mesh penetration measured
        self._obj_state = [None] * len(self.objects)
        self.frames = [p.frame for p in self.others]
        aabbs = [p.local_aabb() for p in self.others]
        self.loc_c = np.array([c for c, _ in aabbs]).reshape(-1, 3)
        self.loc_h = np.array([h for _, h in aabbs]).reshape(-1, 3)
        self.loc_R = np.array([p.R_local for p in self.others]).reshape(-1, 3, 3)
        self.loc_t = np.array([p.t_local if p.kind != "mesh" else np.zeros(3) for p in self.others]).reshape(-1, 3)
        # bounding radius of each rigid piece about CL, and of each platform joint (for the sweep)
        self.rho_cl = np.linalg.norm(self.loc_c - self.cl_hd, axis=1) + np.linalg.norm(self.loc_h, axis=1)
        self.rho_aj = np.linalg.norm(self.a_hd - self.cl_hd, axis=1)
        self._build_pairs()

    # ---------------------------------------------------------------- pair table
    def _build_pairs(self) -> None:
        g = self.geometry
        allowed = allowed_pairs()
        names = g.body_names
        self.body_names = names
        pieces_of = {n: [i for i, b in enumerate(self.piece_body) if b == n] for n in names}
        virtual_stock = g.stock_allowance is not None and not pieces_of.get("stock")
        pairs, pair_a, pair_b, pp_a, pp_b, pp_off, pp_pair = [], [], [], [], [], [], []
        for ia, a in enumerate(names):
            for b in names[ia + 1:]:
                if pair_name(a, b) in allowed:
                    continue
                pa, pb, off = pieces_of[a], pieces_of[b], 0.0
                if virtual_stock and b == "stock":
                    pb, off = pieces_of["part"], float(g.stock_allowance)
                pairs.append(pair_name(a, b))
                pair_a.append(names.index(a))
                pair_b.append(names.index(b))
                for i in pa:
                    for j in pb:
                        pp_a.append(i)
                        pp_b.append(j)
                        pp_off.append(off)
                        pp_pair.append(len(pairs) - 1)
        self.pairs = tuple(pairs)
        self.pair_a = np.array(pair_a, int)  # body index (into body_names) of each pair
        self.pair_b = np.array(pair_b, int)
        self.pp_a = np.array(pp_a, int)
        self.pp_b = np.array(pp_b, int)
        self.pp_off = np.array(pp_off, float)
        self.pp_pair = np.array(pp_pair, int)
        self.pp_legleg = (self.pp_a < self.nL) & (self.pp_b < self.nL)
        self.leg_pair_col = np.array([self.pairs.index(f"leg{j + 1}-leg{k + 1}") for j, k in LEG_PAIRS])
        self.pair_is_leg = np.zeros(len(pairs), bool)
        self.pair_is_leg[self.leg_pair_col] = True
        self.pair_leg_index = np.full(len(pairs), -1)
        self.pair_leg_index[self.leg_pair_col] = np.arange(15)
        # stage-pair piece pairs of each leg pair, (15, stages^2)
        self.leg_combo_pp = np.array([np.nonzero(self.pp_pair == c)[0] for c in self.leg_pair_col], int)
        # non-leg-leg piece pairs of each body pair
        self.pair_pp = [np.nonzero((self.pp_pair == c) & ~self.pp_legleg)[0] for c in range(len(pairs))]
        self.body_pieces = [np.array(pieces_of[n], int) for n in names]
        self.body_leg = np.array([int(n[3:]) - 1 if n.startswith("leg") else -1 for n in names], int)  # leg of a body, or -1

    # ---------------------------------------------------------------- transforms
    def transforms(self, poses: PoseSamples) -> _Transforms:
        """Piece transforms, world AABBs and leg stage segments for k poses."""
        g, m = self.geometry, self.machine
        L = g.legs
        k = len(poses)
        Rp = np.asarray(poses.platform2machine, float)
        p = np.asarray(poses.platform_origin, float)
        off = np.asarray(poses.table_offset, float)
        A = poses.platform_joints(self.a_hd)  # (k, 6, 3)
        v = A - self.B
        d = np.linalg.norm(v, axis=-1)
        s = v / d[..., None]
        Rleg = minimal_rotation_from_z(-s)  # cylinder axis z along B - A (never -z: legs point down)
        nL = self.nL
        n = nL + len(self.others)
        R = np.empty((k, n, 3, 3))
        t = np.empty((k, n, 3))
        lo = np.empty((k, n, 3))
        hi = np.empty((k, n, 3))
        st = L.starts(d)  # (k, 6, stages)
        seg0 = (self.B[None, :, None, :] + st[..., None] * s[:, :, None, :]).transpose(0, 2, 1, 3).reshape(k, nL, 3)
        ss = np.tile(s, (1, L.stages, 1))  # (k, nL, 3), stage i leg j at i * 6 + j
        seg1 = seg0 + L.stage_length * ss
        R[:, :nL] = np.tile(Rleg, (1, L.stages, 1, 1))
        t[:, :nL] = 0.5 * (seg0 + seg1)
        half = 0.5 * np.abs(seg1 - seg0) + L.radius * np.sqrt(np.clip(1.0 - ss ** 2, 0.0, 1.0))
        lo[:, :nL] = t[:, :nL] - half
        hi[:, :nL] = t[:, :nL] + half
        wo = m.workpiece_origin
        for i, fr in enumerate(self.frames):
            c, h = self.loc_c[i], self.loc_h[i]
            q = nL + i
            if fr == "platform":
                R[:, q] = Rp @ self.loc_R[i]
                t[:, q] = p + Rp @ self.loc_t[i]
                cw = p + Rp @ c
                hw = np.abs(Rp) @ h
            elif fr == "table":
                R[:, q] = self.loc_R[i]
                t[:, q] = self.loc_t[i] + wo + off
                cw = c + wo + off
                hw = np.broadcast_to(h, (k, 3))
            else:
                R[:, q] = self.loc_R[i]
                t[:, q] = self.loc_t[i]
                cw = np.broadcast_to(c, (k, 3))
                hw = np.broadcast_to(h, (k, 3))
            lo[:, q] = cw - hw
            hi[:, q] = cw + hw
        return _Transforms(R, t, lo, hi, seg0, seg1, A, d)

    # ---------------------------------------------------------------- distances
    def _set(self, q: int, X: _Transforms, i: int, tag) -> None:
        if self._obj_state[q] != tag:
            self.objects[q].setTransform(fcl.Transform(X.R[i, q], X.t[i, q]))
            self._obj_state[q] = tag

    def fcl_distance(self, qa: int, qb: int, X: _Transforms, i: int, tag, raw: bool = False) -> float:
        """Signed FCL distance between pieces qa, qb at sample i of X (``tag`` caches transforms).

        Minus ``GJK_MARGIN_MM`` (unless ``raw``), so that it is a lower bound. FCL
        returns -1 for an overlapping mesh pair even with signed distance
        requested, and a positive surface distance when one solid lies inside
        the other; for a mesh pair the overlap is therefore judged on the solids
        (:func:`psk_verify.scene.penetration.contained`) and its depth is the upper
        bound of the minimum translation distance (:func:`psk_verify.scene.penetration.mtd_bounds`).
        """
        return self._fcl(qa, qb, X, i, tag) - (0.0 if raw else GJK_MARGIN_MM)

    def _fcl_many(self, qa: np.ndarray, qb: np.ndarray, X: _Transforms, sample: np.ndarray, tag) -> np.ndarray:
        """``fcl_distance`` for many (piece a, piece b, sample) triples, sorted by sample
        so that each piece's transform is set once per sample."""
        order = np.argsort(sample, kind="stable")
        out = np.empty(len(qa))
        dist = fcl.distance
        objs = self.objects
        state = self._obj_state
        mesh = self.piece_is_mesh
        R, t = X.R, X.t
        for r, a, b, i in zip(order.tolist(), qa[order].tolist(), qb[order].tolist(), sample[order].tolist()):
            key = (tag, i)
            if state[a] != key:
                objs[a].setTransform(fcl.Transform(R[i, a], t[i, a]))
                state[a] = key
            if state[b] != key:
                objs[b].setTransform(fcl.Transform(R[i, b], t[i, b]))
                state[b] = key
            if mesh[a] or mesh[b]:
                out[r] = self._fcl(a, b, X, i, key)
            else:
                out[r] = dist(objs[a], objs[b], _REQ, fcl.DistanceResult())
        return out - GJK_MARGIN_MM

    def _fcl(self, qa: int, qb: int, X: _Transforms, i: int, tag) -> float:
        self._set(qa, X, i, tag)
        self._set(qb, X, i, tag)
        res = fcl.DistanceResult()
        dist = fcl.distance(self.objects[qa], self.objects[qb], _REQ, res)
        if not (self.piece_is_mesh[qa] or self.piece_is_mesh[qb]):
            return float(dist)
        sa, sb = self.solids[qa], self.solids[qb]
        if dist > 0.0:
            sa.place(X.R[i, qa], X.t[i, qa], parts=False)
            sb.place(X.R[i, qb], X.t[i, qb], parts=False)
            if not contained(sa, sb):
                return float(dist)
        sa.place(X.R[i, qa], X.t[i, qa])
        sb.place(X.R[i, qb], X.t[i, qb])
        bounds = mtd_bounds(sa, sb)
        self.depth_log.append(bounds)
        return -bounds.upper

    def _capsule(self, X: _Transforms, sample: np.ndarray, pp: np.ndarray):
        """Capsule distance of leg stage piece pairs and whether both closest points are interior."""
        a, b = self.pp_a[pp], self.pp_b[pp]
        d, s, t = segment_distance(X.seg0[sample, a], X.seg1[sample, a], X.seg0[sample, b], X.seg1[sample, b], return_params=True)
        return d - self.geometry.legs.diameter, _interior(s, t)

    def leg_capsule(self, X: _Transforms, sample: np.ndarray, legpair: np.ndarray):
        """Capsule distance of the whole legs ``[B, A]`` (lower bound) and the interior flag."""
        j, k = LEG_PAIRS[legpair, 0], LEG_PAIRS[legpair, 1]
        d, s, t = segment_distance(self.B[j], X.A[sample, j], self.B[k], X.A[sample, k], return_params=True)
        return d - self.geometry.legs.diameter, _interior(s, t)

    def leg_real(self, X: _Transforms, sample: np.ndarray, legpair: np.ndarray, tag) -> tuple[np.ndarray, int]:
        """Real strut distance of leg pairs at samples (arrays (m,)); returns values and FCL calls.

        The stages' union is the flat-ended cylinder from B_j to A_j, so the real
        distance is that of two such cylinders: the exact capsule value where the
        whole-leg closest points are interior (they lie on both cylinders' sides),
        else one FCL call on two cylinders sized to the legs' lengths (minus the
        GJK margin, never below the capsule, which is an exact lower bound).
        """
        cap, inter = self.leg_capsule(X, sample, legpair)
        out = cap.copy()
        sub = np.nonzero(~inter)[0]
        if not len(sub):
            return out, 0
        j, k = LEG_PAIRS[legpair[sub], 0], LEG_PAIRS[legpair[sub], 1]
        smp = sample[sub]
        order = np.argsort(smp, kind="stable")
        objs, state, geoms = self.leg_whole, self._leg_state, self.leg_whole_geom
        R, d, A, B = X.R, X.leg_len, X.A, self.B
        dist = fcl.distance
        vals = np.empty(len(sub))
        u, v = A[smp, j] - B[j], A[smp, k] - B[k]
        sin = np.linalg.norm(np.cross(u, v), axis=1) / (d[smp, j] * d[smp, k])
        par = (sin <= 1e-4).tolist()
        for r, a, b, i in zip(order.tolist(), j[order].tolist(), k[order].tolist(), smp[order].tolist()):
            if par[r]:  # FCL's GJK misreads coaxial cylinders (43.1 for 31.0 mm, measured)
                vals[r] = self._parallel(a, b, X, i)
                continue
            key = (tag, i)
            for q in (a, b):
                if state[q] != key:
                    geoms[q].lz = float(d[i, q])
                    objs[q].setTransform(fcl.Transform(R[i, q], 0.5 * (A[i, q] + B[q])))
                    state[q] = key
            vals[r] = dist(objs[a], objs[b], _REQ, fcl.DistanceResult()) - GJK_MARGIN_MM
        out[sub] = np.maximum(vals, cap[sub])
        return out, len(sub)

    def _parallel(self, a: int, b: int, X: _Transforms, i: int):
        """Whole-leg cylinders with (nearly) parallel axes: the exact formula, since
        FCL's GJK misreads coaxial cylinders (43.1 for 31.0 mm, measured)."""
        u = X.A[i, a] - self.B[a]
        v = X.A[i, b] - self.B[b]
        return _parallel_cylinders(self.B[a], u, self.B[b], v, self.geometry.legs.radius, self.geometry.legs.radius)

    def aabb_lower_bound(self, X: _Transforms, sample=None, pp=None) -> np.ndarray:
        """AABB distance of piece pairs minus the pair's offset: a lower bound.

        ``pp`` alone: those piece pairs at every pose, (k, len(pp)); with ``sample``
        too: element-wise (m,)."""
        if sample is None:
            a, b = self.pp_a[pp], self.pp_b[pp]
            lo_a, hi_a, lo_b, hi_b = X.lo[:, a], X.hi[:, a], X.lo[:, b], X.hi[:, b]
        else:
            a, b = self.pp_a[pp], self.pp_b[pp]
            lo_a, hi_a, lo_b, hi_b = X.lo[sample, a], X.hi[sample, a], X.lo[sample, b], X.hi[sample, b]
        g = np.maximum(np.maximum(lo_b - hi_a, lo_a - hi_b), 0.0)
        return np.sqrt(np.einsum("...k,...k->...", g, g)) - self.pp_off[pp]

    def pair_values(self, X: _Transforms, sample: np.ndarray, pair: np.ndarray, need: np.ndarray, tag):
        """Body-pair distances at samples, exact where they matter.

        For every item (sample, pair) returns a lower bound of the distance that
        is exact whenever the distance is below ``need`` (a threshold per item);
        above it only the bound is guaranteed. Returns (values, FCL calls).
        """
        out = np.full(len(pair), np.inf)
        calls = 0
        leg = self.pair_is_leg[pair]
        if np.any(leg):
            li = np.nonzero(leg)[0]
            cap, _ = self.leg_capsule(X, sample[li], self.pair_leg_index[pair[li]])
            out[li] = cap
            low = li[cap < need[li]]
            if len(low):
                v, c = self.leg_real(X, sample[low], self.pair_leg_index[pair[low]], tag)
                out[low] = v
                calls += c
        oi = np.nonzero(~leg)[0]
        if len(oi):
            counts = np.array([len(self.pair_pp[p]) for p in pair[oi]])
            item = np.repeat(oi, counts)
            pp = np.concatenate([self.pair_pp[p] for p in pair[oi]]) if len(oi) else np.zeros(0, int)
            lb = self.aabb_lower_bound(X, sample[item], pp)
            np.minimum.at(out, item, lb)
            # FCL where the AABB bound does not already clear the need, nearest first
            exact = np.full(len(pair), np.inf)
            asked = np.zeros(len(lb), bool)
            cand = np.nonzero(lb < need[item])[0]
            for r in cand[np.lexsort((lb[cand], item[cand]))]:
                it = item[r]
                if lb[r] >= min(exact[it], need[it]):
                    continue
                q = pp[r]
                i = int(sample[it])
                exact[it] = min(exact[it], self.fcl_distance(int(self.pp_a[q]), int(self.pp_b[q]), X, i, (tag, i)) - self.pp_off[q])
                asked[r] = True
                calls += 1
            # value = min(exact of the asked pieces, AABB bound of the others): a lower
            # bound, exact when below the need (a skipped piece had lb >= min(exact, need))
            rest = np.full(len(pair), np.inf)
            np.minimum.at(rest, item[~asked], lb[~asked])
            got = np.isfinite(exact)
            out[got] = np.minimum(exact[got], rest[got])
        return out, calls

    def distances(self, poses: PoseSamples, pairs=None) -> np.ndarray:
        """Exact signed distances (k, len(pairs)) of body pairs (names; default all) at k poses."""
        names = self.pairs if pairs is None else tuple(pairs)
        cols = np.array([self.pairs.index(n) for n in names], int)
        X = self.transforms(poses)
        k = len(poses)
        smp = np.repeat(np.arange(k), len(cols))
        pr = np.tile(cols, k)
        v, _ = self.pair_values(X, smp, pr, np.full(len(pr), np.inf), object())
        return v.reshape(k, len(cols))

    # ---------------------------------------------------------------- displacement bounds
    def speeds(self, motion: Motion) -> tuple[np.ndarray, np.ndarray]:
        """Path-length rates of the move into each step (row 0 = 0), per unit of the move's fraction.

        Returns ``(v_body (N, n_bodies), v_joint (N, 6))``: ``v_body`` bounds how far
        any point of a rigid body travels during a fraction w of the move (``w
        v_body``; 0 for legs and fixed bodies), ``v_joint`` the same for the six
        platform joints A_j (legs are bounded from it in :meth:`interval_bounds`).
        Pose model (CL linear, slerp, offsets linear): the speeds are constant and
        these are exact bounds, ``|dCL| + theta rho`` (rho the radius about CL) and
        ``|d offset|``. Legs model: the move is cut into 8 pieces and the fastest
        piece's chord times 8 is used (first order: a chord under-estimates an arc).
        """
        st = motion.steps
        N = len(st)
        nb = len(self.body_names)
        vb = np.zeros((N, nb))
        va = np.zeros((N, 6))
        if N < 2:
            return vb, va
        if motion.interpolation == "pose":
            dcl = np.linalg.norm(np.diff(st.cl_machine, axis=0), axis=1)
            theta = rotation_angle(np.swapaxes(st.platform2machine[:-1], -1, -2) @ st.platform2machine[1:])
            doff = np.linalg.norm(np.diff(st.table_offset, axis=0), axis=1)
        else:
            M = LEGS_MODEL_PIECES
            fr = np.linspace(0.0, 1.0, M + 1)
            smp = motion.between(np.repeat(np.arange(1, N), M + 1), np.tile(fr, N - 1))
            cl = smp.cl_machine.reshape(N - 1, M + 1, 3)
            Rs = smp.platform2machine.reshape(N - 1, M + 1, 3, 3)
            dcl = M * np.linalg.norm(np.diff(cl, axis=1), axis=2).max(1)
            theta = M * rotation_angle(np.swapaxes(Rs[:, :-1], -1, -2) @ Rs[:, 1:]).max(1)
            doff = M * np.linalg.norm(np.diff(smp.table_offset.reshape(N - 1, M + 1, 3), axis=1), axis=2).max(1)
        va[1:] = dcl[:, None] + theta[:, None] * self.rho_aj
        names = self.body_names
        for b, name in enumerate(names):
            if name.startswith("leg"):
                continue
            pieces = self.body_pieces[b] - self.nL
            if len(pieces) == 0:  # virtual stock moves with the part
                pieces = self.body_pieces[names.index("part")] - self.nL
            fr = self.frames[pieces[0]]
            if fr == "platform":
                vb[1:, b] = dcl + theta * self.rho_cl[pieces].max()
            elif fr == "table":
                vb[1:, b] = doff
        return vb, va

    def interval_bounds(self, body: np.ndarray, w: np.ndarray, v_body: np.ndarray, v_joint: np.ndarray,
                        d_end: np.ndarray, d_other: np.ndarray) -> np.ndarray:
        """Bound on any point's displacement of ``body`` from one end of a piece of a move.

        Vectorised over items: ``body`` (m,) body indices, ``w`` (m,) the piece's
        fraction of its move, ``v_body`` / ``v_joint`` (m,) the move's rates of the body
        (rigid) or of its leg's platform joint (:meth:`speeds`), ``d_end`` / ``d_other``
        (m,) the leg's length at this end and at the other end of the piece
        (ignored for rigid bodies).

        Rigid bodies: ``w v_body``. A leg j is a set of coaxial cylinders along
        ``s = (A_j - B_j)/|A_j - B_j|``: its stages slide by at most the change of the
        length, ``<= |dA| <= w v_joint``, and every point y (about B_j, ``|y| <= rho =
        hypot(max(d_end, stage_length - d_end), radius)``) turns with s by
        ``|s' - s| |y|`` (the minimal rotation s -> s'). The turn is bounded three
        ways and the smallest is used, so the bound is finite for **any** move:
        ``|s' - s| <= 2``; ``<= 2 |dA| / d_end`` (``|a/|a| - b/|b|| <= 2|a - b|/|a|``);
        and by the arc ``<= |dA| / l_min`` while the leg stays longer than
        ``l_min = (d_end + d_other - w v_joint) / 2`` on the piece (> 0). The old
        whole-move arc bound alone (phi = dA / (min d - dA)) was infinite as soon as a
        move was longer than a leg (issue 19 item 2).
        """
        w = np.asarray(w, float)
        out = w * np.asarray(v_body, float)
        leg = self.body_leg[body] >= 0
        if np.any(leg):
            L = self.geometry.legs
            dA = w[leg] * v_joint[leg]
            de, do = d_end[leg], d_other[leg]
            with np.errstate(divide="ignore", invalid="ignore"):
                lmin = 0.5 * (de + do - dA)
                arc = np.where(lmin > 0, dA / np.where(lmin > 0, lmin, 1.0), np.inf)
                chord = np.where(de > 0, 2.0 * dA / np.where(de > 0, de, 1.0), np.inf)
            turn = np.minimum(np.minimum(arc, chord), 2.0)
            rho = np.hypot(np.maximum(de, L.stage_length - de), L.radius)
            out[leg] = dA + turn * rho
        return out

    def displacement_bounds(self, motion: Motion) -> np.ndarray:
        """(N, n_bodies): bound on any point's displacement during the whole move into each
        step from either of its ends (row 0 = 0); finite for any move (:meth:`interval_bounds`)."""
        st = motion.steps
        N = len(st)
        vb, va = self.speeds(motion)
        out = np.zeros_like(vb)
        if N < 2:
            return out
        d = np.linalg.norm(st.platform_joints(self.a_hd) - self.B, axis=-1)
        nb = len(self.body_names)
        body = np.tile(np.arange(nb), N - 1)
        j = np.maximum(self.body_leg[body], 0)
        n = np.repeat(np.arange(1, N), nb)
        v_b, v_j = vb[n, body], va[n, j]
        d0, d1 = d[n - 1, j], d[n, j]
        one = np.ones(len(body))
        b0 = self.interval_bounds(body, one, v_b, v_j, d0, d1)
        b1 = self.interval_bounds(body, one, v_b, v_j, d1, d0)
        out[1:] = np.maximum(b0, b1).reshape(N - 1, nb)
        return out


def _parallel_cylinders(p1, u1, p2, u2, r1, r2, sin_tol: float = 1e-4):
    """Distance of flat-ended cylinders ``p + [0, 1] u`` (radius r) with nearly parallel
    axes, or None when the axes are not parallel within ``sin_tol``.

    Exact for parallel axes: axial gap g of the two intervals and radial gap
    ``rho - r1 - r2`` give ``hypot(g, radial)`` (both positive), ``g`` (radial <= 0),
    ``radial`` (g = 0), the larger of the two negatives when overlapping. For
    a tilt theta the result is lowered by ``theta (|u2| + 2 r2)`` so that it stays
    a lower bound.
    """
    L1 = float(np.linalg.norm(u1))
    L2 = float(np.linalg.norm(u2))
    e = u1 / L1
    sin = float(np.linalg.norm(np.cross(e, u2 / L2)))
    if sin > sin_tol:
        return None
    w = p2 - p1
    a0, a1 = sorted((float(w @ e), float((w + u2) @ e)))
    gap = max(a0 - L1, -a1, 0.0)  # axial gap between [0, L1] and [a0, a1]
    pen_ax = -min(L1 - a0, a1)  # negative overlap depth along the axis when overlapping
    radial_vec = w - (w @ e) * e
    radial = float(np.linalg.norm(radial_vec)) - r1 - r2
    if gap > 0:
        d = float(np.hypot(gap, radial)) if radial > 0 else gap
    elif radial > 0:
        d = radial
    else:
        d = max(radial, pen_ax)
    return d - np.arcsin(min(sin, 1.0)) * (L2 + 2 * r2)


def _interior(s, t, eps: float = 1e-9):
    return (s > eps) & (s < 1 - eps) & (t > eps) & (t < 1 - eps)


# --------------------------------------------------------------------------- entry point
def check_scene(geometry: SceneGeometry, machine, motion: Motion, *, progress=None, sweep: bool = True,
                chunk: int = 4096, eq34_signed: np.ndarray | None = None,
                tolerances: Tolerances = DEFAULT_TOLERANCES) -> SceneResult:
    """Check every step of ``motion`` and (``sweep``) every move between steps.

    ``eq34_signed`` (N, 3), the core's literal eq 34 values for pairs (1,2), (3,4),
    (5,6): when given, ``result.eq34`` holds :func:`eq34_disagreement`.

    ``geometry`` may be a compiled :class:`Scene` (reuse it across calls).
    See the module docstring for the method and the between-step guarantee.
    ``progress(done, total)`` is called after each chunk of steps.
    ``tolerances``: ``sweep_mm`` and the proof's work caps ``sweep_items_per_move``,
    ``sweep_items_total`` (a move left open at a cap is ``unproven:<a>-<b>``, with a note).
    """
    scene = geometry if isinstance(geometry, Scene) else Scene(geometry, machine)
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
                        motion._legs_to_poses, motion._leg_lengths)
    P = len(scene.pairs)
    clearance = float(g.clearance)
    scene.depth_log = []
    t0 = time.perf_counter()
    dist = np.empty((N, P))
    exact = np.zeros((N, P), bool)
    leg_cap = np.empty((N, 15))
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
        X = scene.transforms(_slice(motion.steps, c0, c1))
        k = c1 - c0
        # legs: all 15 pairs, real shape
        smp = np.repeat(np.arange(k), 15)
        lp = np.tile(allp, k)
        cap, _ = scene.leg_capsule(X, smp, lp)
        leg_cap[c0:c1] = cap.reshape(k, 15)
        real, nc = scene.leg_real(X, smp, lp, (tag, c0))
        calls += nc
        dist[c0:c1, scene.leg_pair_col] = real.reshape(k, 15)
        exact[c0:c1, scene.leg_pair_col] = True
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
        # body pair = min over its piece pairs (FCL where asked, else the AABB bound);
        # exact where the minimum is an asked value no unasked bound undercuts
        vb = np.minimum.reduceat(val, starts, axis=1)
        un = np.minimum.reduceat(np.where(asked, np.inf, val), starts, axis=1)
        ex = np.minimum.reduceat(np.where(asked, val, np.inf), starts, axis=1)
        dist[c0:c1, nonleg] = vb
        exact[c0:c1, nonleg] = np.isfinite(ex) & (ex <= un)
        if progress is not None:
            progress(c1, N)
    steps_s = time.perf_counter() - t0

    t1 = time.perf_counter()
    swept = np.zeros((N, P), bool)
    unproven = np.zeros((N, P), bool)
    work = None
    if sweep and N > 1:
        swept, unproven, work = _sweep(scene, motion, dist, tolerances)
    sweep_s = time.perf_counter() - t1

    if np.any(bad):
        dist[bad] = np.nan
        exact[bad] = False
        swept[bad] = False
        swept[np.r_[False, bad[:-1]]] = False  # the move out of a pose-less step is not judged either
        unproven[bad] = False
        unproven[np.r_[False, bad[:-1]]] = False
        if work is not None:
            work = replace(work, unproven_moves=tuple(int(i) for i in np.nonzero(unproven.any(axis=1))[0]))
        leg_cap[bad] = np.nan
    reasons = _reasons(scene, dist, exact, swept, clearance, unproven)
    imin = np.argmin(np.nan_to_num(dist, nan=np.inf), axis=1) if P else np.zeros(N, int)
    min_clear = dist[np.arange(N), imin] if P else np.full(N, np.inf)
    return SceneResult(
        pairs=scene.pairs,
        distance=dist,
        exact=exact,
        min_clearance=min_clear,
        min_pair=tuple(scene.pairs[i] for i in imin),
        reasons=reasons,
        leg_leg=dist[:, scene.leg_pair_col].copy(),
        leg_leg_capsule=leg_cap,
        clearance=clearance,
        timing=SceneTiming(steps_s, sweep_s, calls, work.fcl_calls if work else 0, work.samples if work else 0),
        eq34=None if eq34_signed is None else eq34_disagreement(eq34_signed, dist[:, scene.leg_pair_col], g.legs.diameter),
        legs=f"telescopic strut, {g.legs.stages} stages of {g.legs.stage_length:g} mm, diameter {g.legs.diameter:g} mm",
        mesh_depth=_mesh_depth_summary(scene) if np.any(scene.piece_is_mesh) else None,
        unproven=unproven,
        sweep=work,
        notes=() if work is None or work.note() is None else (work.note(),),
    )


def _mesh_depth_summary(scene: Scene) -> dict:
    """How the penetration depths of mesh pieces were bounded (``psk_verify.scene.penetration``)."""
    log = scene.depth_log
    gaps = [b.upper - b.lower for b in log if not b.certified]
    return {"measured": len(log), "certified": sum(b.certified for b in log),
            "max_bracket_mm": max(gaps) if gaps else 0.0,
            "reported": "upper bound of the minimum translation distance (-D_up)"}


def _slice(st: PoseSamples, a: int, b: int) -> PoseSamples:
    return PoseSamples(st.platform2machine[a:b], st.platform_origin[a:b], st.table_offset[a:b],
                       st.cl_machine[a:b], st.cl_workpiece[a:b], st.axis[a:b])


def _reasons(scene: Scene, dist, exact, swept, clearance, unproven=None) -> tuple[tuple[str, ...], ...]:
    codes = []
    for name in scene.pairs:
        a, b = name.split("-")
        hit = f"leg_leg:{a[3:]}-{b[3:]}" if a.startswith("leg") and b.startswith("leg") else f"collision:{name}"
        codes.append((hit, f"near_miss:{name}", f"swept:{name}", f"unproven:{name}"))
    coll = exact & (dist < 0)
    near = exact & (dist >= 0) & (dist < clearance) if clearance > 0 else np.zeros_like(coll)
    sw = swept & ~coll
    un = np.zeros_like(coll) if unproven is None else unproven & ~coll & ~swept
    out = []
    for n in range(dist.shape[0]):
        r = [codes[j][0] for j in np.nonzero(coll[n])[0]]
        r += [codes[j][1] for j in np.nonzero(near[n])[0]]
        r += [codes[j][2] for j in np.nonzero(sw[n])[0]]
        r += [codes[j][3] for j in np.nonzero(un[n])[0]]
        out.append(tuple(sorted(r)))
    return tuple(out)


def _sweep(scene: Scene, motion: Motion, dist: np.ndarray, tol=DEFAULT_TOLERANCES):
    """Conservative advancement over every move, within the work caps of ``tol``.

    Returns ``(swept, unproven, work)``: (N, P) bool each and a :class:`SweepWork`.
    An item is a piece ``[s0, s1]`` of the move into step n and a body pair c, with
    lower bounds ``da, db`` of the pair's distance at its ends. It is settled when
    ``da - bound_0 > 0`` or ``db - bound_1 > 0`` (``bound_e``: both bodies'
    :meth:`Scene.interval_bounds` from that end: proven clear), when ``min(bound_0,
    bound_1) <= sweep_mm`` (no penetration deeper than that), or when the midpoint
    distance is negative (``swept``); otherwise it is halved. Each piece is bounded
    from its own end poses (leg lengths there), so the bounds are finite for every
    piece and shrink with it: the halving ends for any move. Items are evaluated
    level by level in move order; before a level, a move whose items would pass
    ``sweep_items_per_move``, and every move beyond ``sweep_items_total``, stop: their
    open pairs are ``unproven`` (reported, never clear).
    """
    N, P = dist.shape
    empty = np.zeros((N, P), bool)
    cap_move, cap_total = int(tol.sweep_items_per_move), int(tol.sweep_items_total)
    if N < 2 or P == 0:
        return empty, empty.copy(), SweepWork(0, 0, 0, cap_move, cap_total)
    st = motion.steps
    vb, va = scene.speeds(motion)
    dlen = np.linalg.norm(st.platform_joints(scene.a_hd) - scene.B, axis=-1)  # (N, 6)
    pa, pb = scene.pair_a, scene.pair_b
    ja, jb = np.maximum(scene.body_leg[pa], 0), np.maximum(scene.body_leg[pb], 0)  # leg index (0 for rigid: unused)
    tol_mm = float(tol.sweep_mm)

    def bound(n, c, w, la_e, la_o, lb_e, lb_o):
        return (scene.interval_bounds(pa[c], w, vb[n, pa[c]], va[n, ja[c]], la_e, la_o)
                + scene.interval_bounds(pb[c], w, vb[n, pb[c]], va[n, jb[c]], lb_e, lb_o))

    def settled(da, db, b0, b1):
        return (da - b0 > 0) | (db - b1 > 0) | (np.minimum(b0, b1) <= tol_mm)

    # level 0: the whole move, in blocks of moves (bounded temporaries)
    parts = []
    block = max(1, 65536 // P)
    for n0 in range(1, N, block):
        n1 = min(N, n0 + block)
        n = np.repeat(np.arange(n0, n1), P)
        c = np.tile(np.arange(P), n1 - n0)
        da, db = dist[n - 1, c], dist[n, c]
        ok = (da >= 0) & (db >= 0)  # an end below 0 is already reported at that step
        n, c, da, db = n[ok], c[ok], da[ok], db[ok]
        la0, la1, lb0, lb1 = dlen[n - 1, ja[c]], dlen[n, ja[c]], dlen[n - 1, jb[c]], dlen[n, jb[c]]
        w = np.ones(len(n))
        open_ = ~settled(da, db, bound(n, c, w, la0, la1, lb0, lb1), bound(n, c, w, la1, la0, lb1, lb0))
        parts.append((n[open_], c[open_], np.zeros(int(open_.sum())), np.ones(int(open_.sum())),
                      da[open_], db[open_], la0[open_], la1[open_], lb0[open_], lb1[open_]))
    items = [np.concatenate(x) for x in zip(*parts)]
    swept = empty
    unproven = empty.copy()
    used = np.zeros(N, np.int64)
    total = calls = samples = 0
    total_hit = False
    tag = object()
    level = 0
    while len(items[0]):
        n = items[0]
        order = np.lexsort((items[2], items[1], n))
        items = [x[order] for x in items]
        n, c = items[0], items[1]
        # work caps, decided per move before the level (deterministic)
        cnt = np.bincount(n, minlength=N)
        stop = used + cnt > cap_move
        moves = np.nonzero((cnt > 0) & ~stop)[0]
        over = moves[total + np.cumsum(cnt[moves]) > cap_total]
        if len(over):
            total_hit = True
            stop[over] = True
        if level >= 64:  # cannot happen with finite bounds (each level halves them); a last guard
            stop[:] = True
        drop = stop[n]
        if np.any(drop):
            unproven[n[drop], c[drop]] = True
            items = [x[~drop] for x in items]
        n = items[0]
        if not len(n):
            break
        level += 1
        used += np.bincount(n, minlength=N)
        total += len(n)
        nxt = []
        for k0 in range(0, len(n), SWEEP_CHUNK):
            n, c, s0, s1, da, db, la0, la1, lb0, lb1 = (x[k0:k0 + SWEEP_CHUNK] for x in items)
            mid = 0.5 * (s0 + s1)
            wh = 0.5 * (s1 - s0)
            uniq, inv = np.unique(np.stack([n, mid], 1), axis=0, return_inverse=True)
            inv = inv.reshape(-1)
            X = scene.transforms(motion.between(uniq[:, 0].astype(int), uniq[:, 1]))
            samples += len(uniq)
            lam, lbm = X.leg_len[inv, ja[c]], X.leg_len[inv, jb[c]]
            bl0 = bound(n, c, wh, la0, lam, lb0, lbm)  # left piece [s0, mid], from s0
            bl1 = bound(n, c, wh, lam, la0, lbm, lb0)  # ... from mid
            br0 = bound(n, c, wh, lam, la1, lbm, lb1)  # right piece [mid, s1], from mid
            br1 = bound(n, c, wh, la1, lam, lb1, lbm)  # ... from s1
            # the midpoint value must be exact below the bounds that use it
            need = np.maximum(np.nan_to_num(np.maximum(bl1, br0), nan=np.inf), 0.0) + 1e-12
            dm, nc = scene.pair_values(X, inv, c, need, (tag, level, k0))
            calls += nc
            hit = dm < 0
            swept[n[hit], c[hit]] = True
            left = ~hit & ~settled(da, dm, bl0, bl1)
            right = ~hit & ~settled(dm, db, br0, br1)
            nxt.append((n[left], c[left], s0[left], mid[left], da[left], dm[left], la0[left], lam[left], lb0[left], lbm[left]))
            nxt.append((n[right], c[right], mid[right], s1[right], dm[right], db[right], lam[right], la1[right], lbm[right], lb1[right]))
        items = [np.concatenate(x) for x in zip(*nxt)]
        if len(items[0]):  # a pair found swept needs no more work on its move
            keep = ~swept[items[0], items[1]]
            items = [x[keep] for x in items]
    unproven &= ~swept
    moves = tuple(int(i) for i in np.nonzero(unproven.any(axis=1))[0])
    return swept, unproven, SweepWork(total, samples, calls, cap_move, cap_total, moves, total_hit)


# --------------------------------------------------------------------------- eq 34 vs true
EQ34_PAIRS = ("1-2", "3-4", "5-6")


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
    for col, name in enumerate(EQ34_PAIRS):
        eok[:, LEG_PAIR_NAMES.index(name)] = h[:, col] > leg_diameter
    return measured & tok & ~eok, measured & ~tok & eok


def eq34_disagreement(eq34_h: np.ndarray, leg_leg: np.ndarray, leg_diameter: float) -> dict:
    """The digest of :func:`eq34_disagreement_masks` for summary.json's ``scene.eq34_vs_true``.

    Sized by the pairs, never by the steps (issue 17: the former one row per step and
    pair was 5.6 MB of the paper case's summary.json). Keys:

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
        e = h[:, EQ34_PAIRS.index(name)] if name in EQ34_PAIRS else None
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


# --------------------------------------------------------------------------- export
def export_scene(geometry: SceneGeometry, machine, pose: PoseSamples, index: int = 0):
    """A ``trimesh.Scene`` of every body at pose ``index`` of ``pose`` (one node per body)."""
    import trimesh

    scene = Scene(geometry, machine) if not isinstance(geometry, Scene) else geometry
    g = scene.geometry
    X = scene.transforms(_slice(pose, index, index + 1))
    out = trimesh.Scene()
    colours = {"leg": [90, 110, 200, 255], "base": [150, 150, 150, 255], "platform": [170, 170, 170, 255],
               "spindle": [200, 140, 60, 255], "holder": [220, 190, 60, 255], "shank": [120, 120, 120, 255],
               "ball": [220, 60, 60, 255], "table": [100, 100, 100, 255], "fixture": [60, 160, 90, 255],
               "stock": [200, 200, 230, 120], "part": [80, 170, 220, 255]}
    L = g.legs
    bodies: dict[str, list] = {}
    for q in range(scene.nL):
        m = trimesh.creation.cylinder(radius=L.radius, height=L.stage_length, sections=32)
        bodies.setdefault(scene.piece_body[q], []).append((m, X.R[0, q], X.t[0, q]))
    for i, p in enumerate(scene.others):
        m = p.trimesh(own_frame=True)
        bodies.setdefault(p.body, []).append((m, X.R[0, scene.nL + i], X.t[0, scene.nL + i]))
    if g.stock_allowance is not None and g.piece("part") is not None and g.piece("part").kind == "ellipsoid":
        axes = np.asarray(g.piece("part").dims) + g.stock_allowance  # display only (not the exact offset)
        m = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
        m.apply_scale(axes)
        q = scene.nL + [p.body for p in scene.others].index("part")
        bodies["stock"] = [(m, X.R[0, q], X.t[0, q])]
    for name in BODY_NAMES:
        for k, (m, R, t) in enumerate(bodies.get(name, [])):
            mm = m.copy()
            mm.apply_transform(_T(R, t))
            key = "leg" if name.startswith("leg") else name
            mm.visual.face_colors = colours[key]
            out.add_geometry(mm, geom_name=f"{name}" if k == 0 else f"{name}_{k}", node_name=f"{name}_{k}")
    return out


def _T(R, t):
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def write_scene(scene, path) -> None:
    """Write a ``trimesh.Scene`` as ``.glb`` (bodies as named nodes) or ``.stl`` (one mesh)."""
    import trimesh
    from pathlib import Path

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".glb":
        data = scene.export(file_type="glb")
    elif suffix == ".stl":
        mesh = scene.to_geometry() if hasattr(scene, "to_geometry") else trimesh.util.concatenate(list(scene.dump()))
        data = mesh.export(file_type="stl")
    else:
        raise ValueError(f"unsupported scene format {suffix!r} (use .glb or .stl)")
    import os
    import tempfile

    # a unique sibling, removed whatever fails: no ``.part`` is ever left behind
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".part", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        mask = os.umask(0o022)
        os.umask(mask)
        os.chmod(tmp, 0o666 & ~mask)  # mkstemp makes it 0600; an exported scene is for reading
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
