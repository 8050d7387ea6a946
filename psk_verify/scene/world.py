"""The compiled collision world: every body as python-fcl objects, posed for many steps at once.

:class:`Scene` builds the fcl geometry of each piece once (legs as stages, the platform's
bodies, the table's, the part), the table of checked pairs, and answers, for arrays of poses:
transforms and AABBs (numpy, all steps at once), leg-leg distances (exact capsule distance
first, fcl only where the closest point is at a segment end), the other pairs' signed
distances minus the record's ``gjk_margin_mm`` (so they are lower bounds), penetration depths of mesh
pairs (:mod:`psk_verify.scene.penetration`), and the rates and interval bounds the
between-step proof needs (:meth:`Scene.speeds`, :meth:`Scene.interval_bounds`). What to
check and how to report it is :mod:`psk_verify.scene.check`'s.
"""
from __future__ import annotations
from dataclasses import dataclass
import fcl
import numpy as np
from .bodies import MachineArrays, Piece, SceneGeometry, allowed_pairs
from ..vocabulary import LEG_PAIR_J, LEG_PAIR_K, LEG_PAIRS, pair_name
from ..geometry.segments import segment_distance
from ..kinematics.motion import Motion, PoseSamples, rpy_rate_bound
from .penetration import Solid, contained, mtd_bounds
from ..geometry.rotations import minimal_rotation_from_z, rotation_angle
from .results import LEGS_MODEL_PIECES
from ..tolerances import Tolerances

__all__ = ['Scene']
_REQ = fcl.DistanceRequest(enable_nearest_points=False, enable_signed_distance=True)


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
    ``tolerances``: the record its distances are judged with (``gjk_margin_mm`` taken off every
    FCL distance; ``depth_certify_mm``, ``depth_bracket_mm``, ``reflex_angle`` for mesh depths).
    """

    TOLERANCE_FIELDS = ("gjk_margin_mm", "depth_certify_mm", "depth_bracket_mm", "reflex_angle")
    """The fields of the record a compiled scene's answers depend on."""

    def __init__(self, geometry: SceneGeometry, machine, *, tolerances: Tolerances):
        self.geometry = geometry
        self.tolerances = tolerances
        self.gjk_margin_mm = float(tolerances.gjk_margin_mm)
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
        ra = tolerances.reflex_angle
        self.solids = [Solid("cylinder", (L.radius, L.stage_length), geometry=stage, reflex_angle=ra) for _ in range(nL)] + [
            Solid(p.kind, p.dims, p.mesh, geometry=gm, reflex_angle=ra) for p, gm in zip(self.others, geoms[nL:])]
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

        Minus the record's ``gjk_margin_mm`` (unless ``raw``), so that it is a lower bound. FCL
        returns -1 for an overlapping mesh pair even with signed distance
        requested, and a positive surface distance when one solid lies inside
        the other; for a mesh pair the overlap is therefore judged on the solids
        (:func:`psk_verify.scene.penetration.contained`) and its depth is the upper
        bound of the minimum translation distance (:func:`psk_verify.scene.penetration.mtd_bounds`).
        """
        return self._fcl(qa, qb, X, i, tag) - (0.0 if raw else self.gjk_margin_mm)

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
        return out - self.gjk_margin_mm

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
        bounds = mtd_bounds(sa, sb, tolerances=self.tolerances)
        self.depth_log.append(bounds)
        return -bounds.upper

    def _capsule(self, X: _Transforms, sample: np.ndarray, pp: np.ndarray):
        """Capsule distance of leg stage piece pairs and whether both closest points are interior."""
        a, b = self.pp_a[pp], self.pp_b[pp]
        d, s, t = segment_distance(X.seg0[sample, a], X.seg1[sample, a], X.seg0[sample, b], X.seg1[sample, b], return_params=True)
        return d - self.geometry.legs.diameter, _interior(s, t)

    def leg_capsule(self, X: _Transforms, sample: np.ndarray, legpair: np.ndarray):
        """Capsule distance of the whole legs ``[B, A]`` (lower bound) and the interior flag."""
        j, k = LEG_PAIR_J[legpair], LEG_PAIR_K[legpair]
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
        j, k = LEG_PAIR_J[legpair[sub]], LEG_PAIR_K[legpair[sub]]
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
            vals[r] = dist(objs[a], objs[b], _REQ, fcl.DistanceResult()) - self.gjk_margin_mm
        out[sub] = np.maximum(vals, cap[sub])
        return out, len(sub)

    def _parallel(self, a: int, b: int, X: _Transforms, i: int):
        """Whole-leg cylinders with (nearly) parallel axes: the exact formula, since
        FCL's GJK misreads coaxial cylinders (43.1 for 31.0 mm, measured)."""
        u = X.A[i, a] - self.B[a]
        v = X.A[i, b] - self.B[b]
        return parallel_cylinders(self.B[a], u, self.B[b], v, self.geometry.legs.radius, self.geometry.legs.radius)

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
        ``|d offset|``. RPY model (CL and offsets linear, A, B, C linear): the same with
        theta the bound on the angular speed (:func:`~psk_verify.kinematics.motion.rpy_rate_bound`),
        also exact bounds. Legs model: the move is cut into 8 pieces and the fastest
        piece's chord times 8 is used (first order: a chord under-estimates an arc).
        """
        st = motion.steps
        N = len(st)
        vb = np.zeros((N, len(self.body_names)))
        va = np.zeros((N, 6))
        if N >= 2:
            vb[1:], va[1:] = self.move_speeds(motion, np.arange(1, N))
        return vb, va

    def move_speeds(self, motion: Motion, moves: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`speeds` of the moves into steps ``moves`` (each >= 1) only: ``(v_body (m,
        n_bodies), v_joint (m, 6))``, the same values row for row (each move's rates depend on
        its two end steps alone), so the between-step proof can take the program chunk by chunk."""
        st = motion.steps
        n = np.asarray(moves, int).reshape(-1)
        m = len(n)
        vb = np.zeros((m, len(self.body_names)))
        va = np.zeros((m, 6))
        if m == 0:
            return vb, va
        if np.any(n < 1):
            raise ValueError("move_speeds: step 0 has no move into it")
        if motion.interpolation == "pose":
            dcl = np.linalg.norm(st.cl_machine[n] - st.cl_machine[n - 1], axis=1)
            theta = rotation_angle(np.swapaxes(st.platform2machine[n - 1], -1, -2) @ st.platform2machine[n])
            doff = np.linalg.norm(st.table_offset[n] - st.table_offset[n - 1], axis=1)
        elif motion.interpolation == "rpy":  # CL and offsets linear; |omega| bounded (Motion.rotation_rate_bound)
            dcl = np.linalg.norm(st.cl_machine[n] - st.cl_machine[n - 1], axis=1)
            rpy = motion.rpy
            theta = rpy_rate_bound(rpy[n - 1], rpy[n])
            doff = np.linalg.norm(st.table_offset[n] - st.table_offset[n - 1], axis=1)
        else:
            M = LEGS_MODEL_PIECES
            fr = np.linspace(0.0, 1.0, M + 1)
            smp = motion.between(np.repeat(n, M + 1), np.tile(fr, m))
            cl = smp.cl_machine.reshape(m, M + 1, 3)
            Rs = smp.platform2machine.reshape(m, M + 1, 3, 3)
            dcl = M * np.linalg.norm(np.diff(cl, axis=1), axis=2).max(1)
            theta = M * rotation_angle(np.swapaxes(Rs[:, :-1], -1, -2) @ Rs[:, 1:]).max(1)
            doff = M * np.linalg.norm(np.diff(smp.table_offset.reshape(m, M + 1, 3), axis=1), axis=2).max(1)
        va[:] = dcl[:, None] + theta[:, None] * self.rho_aj
        names = self.body_names
        for b, name in enumerate(names):
            if name.startswith("leg"):
                continue
            pieces = self.body_pieces[b] - self.nL
            if len(pieces) == 0:  # virtual stock moves with the part
                pieces = self.body_pieces[names.index("part")] - self.nL
            fr = self.frames[pieces[0]]
            if fr == "platform":
                vb[:, b] = dcl + theta * self.rho_cl[pieces].max()
            elif fr == "table":
                vb[:, b] = doff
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
        ``l_min = (d_end + d_other - w v_joint) / 2`` on the piece (> 0). The first two
        keep the bound finite where the arc bound is not (a move longer than the leg:
        issue 19 item 2).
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


def parallel_cylinders(p1, u1, p2, u2, r1, r2, sin_tol: float = 1e-4):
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
