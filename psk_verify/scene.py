"""Collision scene in python-fcl: every body, every step, and between steps.

Bodies, frames, case keys and the allowed-contact list: :mod:`psk_verify.bodies`.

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
  GJK/EPA, an overlapping mesh pair gives -1 in FCL, so the depth is taken from
  ``collide``'s deepest contact) only for pairs whose lower bound is below
  ``max(clearance, the step's best distance so far)`` -- pairs that could be the
  nearest or could flag. The ellipsoid part is FCL's ellipsoid primitive
  (exact up to GJK's tolerance, ~1e-6 mm measured), never a tessellation; a
  stock given as ``stock_allowance`` is the part grown by the allowance, so its
  distance is the part's minus the allowance (exact outside it).
* Codes: ``leg_leg:j-k`` (leg pair below 0), ``collision:a-b`` (other pairs below
  0), ``near_miss:a-b`` (0 <= distance < clearance, clearance > 0).

Between steps (the guarantee)
-----------------------------
For the move into step n, every point of a piece moves by at most ``delta``:
platform pieces ``|CL_n - CL_(n-1)| + theta rho`` (theta the rotation angle
between the two platform rotations, rho the piece's bounding radius about
CL); table pieces ``|offset_n - offset_(n-1)|``; a rod ``delta_A + phi rho_rod``
and a housing ``phi rho_housing``, with ``delta_A`` the platform joint's bound and
``phi <= delta_A / (min(d_j) - delta_A)`` the leg direction's turn. Under the
``pose`` interpolation (CL linear, rotation by slerp, offsets linear) these are
true bounds of the path, and a sub-interval of fraction length w moves at most
``w delta``. For a pair at distances ``d0, d1`` at the interval ends (exact, or
the AABB lower bound), the distance inside is ``>= max(d0, d1) - w (delta_a +
delta_b)``; where that is not positive the interval is bisected and the pair
measured at the midpoint (poses from ``motion.between``), until it is proven or a
midpoint is below 0 (``swept:a-b``; ``leg_leg`` pairs too, as ``swept:legj-legk``).

**Guarantee** (pose interpolation): if a move reports no ``swept:`` code, no
checked pair penetrates by more than ``sweep_tolerance_mm`` (1e-3 mm) at any
instant of it. For ``legs`` interpolation the path is the forward kinematics of
linear leg lengths; delta is the chord length of 8 sub-samples of the move, so
the bound is first-order (a chord under-estimates the arc by O(step^2)).
FCL's ``continuousCollide`` is not used (it segfaults in python-fcl 0.7).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import fcl
import numpy as np

from .bodies import BODY_INDEX, BODY_NAMES, LEG_PAIRS, MachineArrays, Piece, SceneGeometry, allowed_pairs, pair_name
from .geometry import segment_distance
from .motion import Motion, PoseSamples
from .rotations import minimal_rotation_from_z, rotation_angle

__all__ = [
    "SceneResult",
    "SceneTiming",
    "Scene",
    "check_scene",
    "eq34_disagreement",
    "export_scene",
    "write_scene",
    "SWEEP_TOLERANCE_MM",
]

SWEEP_TOLERANCE_MM = 1.0e-3
LEG_PAIR_NAMES = tuple(f"{j + 1}-{k + 1}" for j, k in LEG_PAIRS)
_REQ = fcl.DistanceRequest(enable_nearest_points=False, enable_signed_distance=True)
_COLLIDE_REQ = fcl.CollisionRequest(num_max_contacts=64, enable_contact=True)


@dataclass(frozen=True)
class SceneTiming:
    steps_s: float  # end-pose check, wall seconds
    sweep_s: float  # between-step check, wall seconds
    fcl_calls: int  # FCL distance calls at the steps
    sweep_fcl_calls: int  # FCL distance calls between steps
    sweep_samples: int  # intermediate poses evaluated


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

    @property
    def ok(self) -> np.ndarray:
        return np.array([len(r) == 0 for r in self.reasons], bool)

    def column(self, pair: str) -> np.ndarray:
        return self.distance[:, self.pairs.index(pair)]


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
    seg0: np.ndarray  # (k, 12, 3) leg piece axis ends (housings 0..5, rods 6..11)
    seg1: np.ndarray
    leg_len: np.ndarray  # (k, 6)


class Scene:
    """The compiled scene: FCL objects for every piece and the pair table.

    Pieces 0..5 are the leg housings, 6..11 the rods, then ``geometry.pieces``.
    """

    def __init__(self, geometry: SceneGeometry, machine):
        self.geometry = geometry
        self.machine = m = MachineArrays.coerce(machine)
        L = geometry.legs
        self.B = np.asarray(m.base_joints, float)
        self.a_hd = np.asarray(m.platform_joints, float)
        self.cl_hd = np.array([0.0, 0.0, -m.ell])
        self.others = list(geometry.pieces)
        self.piece_body = [f"leg{j + 1}" for j in range(6)] * 2 + [p.body for p in self.others]
        self.piece_is_mesh = np.array([False] * 12 + [p.kind == "mesh" for p in self.others])
        geoms = [fcl.Cylinder(L.radius, L.housing_front + L.housing_back)] * 6 + [fcl.Cylinder(L.radius, L.rod_length)] * 6
        geoms += [_fcl_geometry(p) for p in self.others]
        self.objects = [fcl.CollisionObject(g, fcl.Transform()) for g in geoms]
        self._obj_state = [None] * len(self.objects)
        # local AABBs of the rigid pieces and their bounding radius about CL (platform) for the sweep
        self.frames = [p.frame for p in self.others]
        aabbs = [p.local_aabb() for p in self.others]
        self.loc_c = np.array([c for c, _ in aabbs]).reshape(-1, 3)
        self.loc_h = np.array([h for _, h in aabbs]).reshape(-1, 3)
        self.loc_R = np.array([p.R_local for p in self.others]).reshape(-1, 3, 3)
        self.loc_t = np.array([p.t_local if p.kind != "mesh" else np.zeros(3) for p in self.others]).reshape(-1, 3)
        self.rho_cl = np.linalg.norm(self.loc_c - self.cl_hd, axis=1) + np.linalg.norm(self.loc_h, axis=1)
        self.rho_aj = np.linalg.norm(self.a_hd - self.cl_hd, axis=1)
        self._build_pairs()

    # ---------------------------------------------------------------- pair table
    def _build_pairs(self) -> None:
        g = self.geometry
        allowed = allowed_pairs()
        names = g.body_names
        pieces_of = {n: [i for i, b in enumerate(self.piece_body) if b == n] for n in names}
        virtual_stock = g.stock_allowance is not None and not pieces_of.get("stock")
        pairs, pp_a, pp_b, pp_off, pp_pair = [], [], [], [], []
        for ia, a in enumerate(names):
            for b in names[ia + 1:]:
                if a == b or pair_name(a, b) in allowed:
                    continue
                pa = pieces_of[a]
                pb = pieces_of[b]
                off = 0.0
                if virtual_stock and b == "stock":
                    pb, off = pieces_of["part"], float(g.stock_allowance)
                if virtual_stock and a == "stock":  # pragma: no cover (stock sorts after every body but part)
                    pa, off = pieces_of["part"], float(g.stock_allowance)
                pairs.append(pair_name(a, b))
                for i in pa:
                    for j in pb:
                        pp_a.append(i)
                        pp_b.append(j)
                        pp_off.append(off)
                        pp_pair.append(len(pairs) - 1)
        self.pairs = tuple(pairs)
        self.pp_a = np.array(pp_a, int)
        self.pp_b = np.array(pp_b, int)
        self.pp_off = np.array(pp_off, float)
        self.pp_pair = np.array(pp_pair, int)
        self.pp_legleg = (self.pp_a < 12) & (self.pp_b < 12)
        self.leg_pair_col = np.array([self.pairs.index(f"leg{j + 1}-leg{k + 1}") for j, k in LEG_PAIRS])
        # the four piece pairs (housing/rod x housing/rod) of each leg pair, (15, 4)
        combos = []
        for j, k in LEG_PAIRS:
            combos.append([np.nonzero((self.pp_a == a) & (self.pp_b == b))[0][0]
                           for a, b in ((j, k), (j, k + 6), (j + 6, k), (j + 6, k + 6))])
        self.leg_combo_pp = np.array(combos, int)

    # ---------------------------------------------------------------- transforms
    def transforms(self, poses: PoseSamples) -> _Transforms:
        """Piece transforms, world AABBs and leg axis segments for k poses."""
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
        n = 12 + len(self.others)
        R = np.empty((k, n, 3, 3))
        t = np.empty((k, n, 3))
        lo = np.empty((k, n, 3))
        hi = np.empty((k, n, 3))
        h0 = self.B - L.housing_back * s
        h1 = self.B + L.housing_front * s
        r0 = A - L.rod_length * s
        seg0 = np.concatenate([h0, r0], axis=1)
        seg1 = np.concatenate([h1, A], axis=1)
        R[:, :6] = Rleg
        R[:, 6:12] = Rleg
        t[:, :12] = 0.5 * (seg0 + seg1)
        half = 0.5 * np.abs(seg1 - seg0) + L.radius * np.sqrt(np.clip(1.0 - np.concatenate([s, s], 1) ** 2, 0.0, 1.0))
        lo[:, :12] = t[:, :12] - half
        hi[:, :12] = t[:, :12] + half
        wo = m.workpiece_origin
        for i, fr in enumerate(self.frames):
            c, h = self.loc_c[i], self.loc_h[i]
            q = 12 + i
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
        return _Transforms(R, t, lo, hi, seg0, seg1, d)

    # ---------------------------------------------------------------- distances
    def _set(self, q: int, X: _Transforms, i: int, tag) -> None:
        if self._obj_state[q] != tag:
            self.objects[q].setTransform(fcl.Transform(X.R[i, q], X.t[i, q]))
            self._obj_state[q] = tag

    def fcl_distance(self, qa: int, qb: int, X: _Transforms, i: int, tag) -> float:
        """Signed FCL distance between pieces qa, qb at sample i of X (``tag`` caches transforms)."""
        self._set(qa, X, i, tag)
        self._set(qb, X, i, tag)
        res = fcl.DistanceResult()
        dist = fcl.distance(self.objects[qa], self.objects[qb], _REQ, res)
        if dist <= 0.0 and (self.piece_is_mesh[qa] or self.piece_is_mesh[qb]):
            cr = fcl.CollisionResult()
            if fcl.collide(self.objects[qa], self.objects[qb], _COLLIDE_REQ, cr):
                depth = max((c.penetration_depth for c in cr.contacts), default=0.0)
                return -float(depth) if depth > 0 else -0.0
            return 0.0
        return float(dist)

    def eval_pairs(self, X: _Transforms, sample: np.ndarray, pp: np.ndarray, tag0) -> tuple[np.ndarray, int]:
        """Exact signed distances of piece pairs ``pp`` at samples ``sample`` (arrays (m,)).

        Leg-leg pieces: capsule value when the closest points are interior, else FCL.
        Returns the distances and the number of FCL calls.
        """
        out = np.empty(len(pp))
        calls = 0
        ll = self.pp_legleg[pp]
        if np.any(ll):
            idx = np.nonzero(ll)[0]
            cap, interior = self._capsule(X, sample[idx], pp[idx])
            out[idx] = cap
            need = idx[~interior]
        else:
            need = np.zeros(0, int)
        rest = np.concatenate([np.nonzero(~ll)[0], need])
        order = rest[np.argsort(sample[rest], kind="stable")]
        for r in order:
            i = int(sample[r])
            q = int(pp[r])
            out[r] = self.fcl_distance(int(self.pp_a[q]), int(self.pp_b[q]), X, i, (tag0, i)) - self.pp_off[q]
            calls += 1
        return out, calls

    def _capsule(self, X: _Transforms, sample: np.ndarray, pp: np.ndarray):
        a, b = self.pp_a[pp], self.pp_b[pp]
        d, s, t = segment_distance(X.seg0[sample, a], X.seg1[sample, a], X.seg0[sample, b], X.seg1[sample, b], return_params=True)
        eps = 1e-12
        interior = (s > eps) & (s < 1 - eps) & (t > eps) & (t < 1 - eps)
        return d - self.geometry.legs.diameter, interior

    def aabb_lower_bound(self, X: _Transforms) -> np.ndarray:
        """AABB distance of every piece pair (k, PP) minus the pair's offset: a lower bound."""
        lo, hi = X.lo, X.hi
        gap = np.maximum(lo[:, self.pp_b] - hi[:, self.pp_a], lo[:, self.pp_a] - hi[:, self.pp_b])
        return np.linalg.norm(np.maximum(gap, 0.0), axis=-1) - self.pp_off

    # ---------------------------------------------------------------- displacement bounds
    def displacement_bounds(self, motion: Motion) -> np.ndarray:
        """(N, n_pieces): bound on any point's displacement during the move into each step (row 0 = 0)."""
        st = motion.steps
        N = len(st)
        n = 12 + len(self.others)
        out = np.zeros((N, n))
        if N < 2:
            return out
        if motion.interpolation == "pose":
            dcl = np.linalg.norm(np.diff(st.cl_machine, axis=0), axis=1)
            Rr = np.swapaxes(st.platform2machine[:-1], -1, -2) @ st.platform2machine[1:]
            theta = rotation_angle(Rr)
            doff = np.linalg.norm(np.diff(st.table_offset, axis=0), axis=1)
            dA = dcl[:, None] + theta[:, None] * self.rho_aj
            plat = dcl[:, None] + theta[:, None] * self.rho_cl
        else:
            M = 8
            fr = np.linspace(0.0, 1.0, M + 1)
            steps = np.repeat(np.arange(1, N), M + 1)
            smp = motion.between(steps, np.tile(fr, N - 1))
            cl = smp.cl_machine.reshape(N - 1, M + 1, 3)
            Rs = smp.platform2machine.reshape(N - 1, M + 1, 3, 3)
            dcl = np.linalg.norm(np.diff(cl, axis=1), axis=2).sum(1)
            theta = rotation_angle(np.swapaxes(Rs[:, :-1], -1, -2) @ Rs[:, 1:]).sum(1)
            doff = np.linalg.norm(np.diff(smp.table_offset.reshape(N - 1, M + 1, 3), axis=1), axis=2).sum(1)
            dA = dcl[:, None] + theta[:, None] * self.rho_aj
            plat = dcl[:, None] + theta[:, None] * self.rho_cl
        L = self.geometry.legs
        A = st.platform_joints(self.a_hd)
        d = np.linalg.norm(A - self.B, axis=-1)
        dmin = np.minimum(d[:-1], d[1:]) - dA
        phi = np.where(dmin > 0, dA / np.where(dmin > 0, dmin, 1.0), np.inf)
        rho_h = np.hypot(max(L.housing_front, L.housing_back), L.radius)
        rho_r = np.hypot(L.rod_length, L.radius)
        out[1:, :6] = phi * rho_h
        out[1:, 6:12] = dA + phi * rho_r
        for i, fr in enumerate(self.frames):
            if fr == "platform":
                out[1:, 12 + i] = plat[:, i]
            elif fr == "table":
                out[1:, 12 + i] = doff
        return out


# --------------------------------------------------------------------------- entry point
def check_scene(geometry: SceneGeometry, machine, motion: Motion, *, progress=None, sweep: bool = True,
                chunk: int = 4096) -> SceneResult:
    """Check every step of ``motion`` and (``sweep``) every move between steps.

    See the module docstring for the method and the between-step guarantee.
    ``progress(done, total)`` is called after each chunk of steps.
    """
    scene = geometry if isinstance(geometry, Scene) else Scene(geometry, machine)
    g = scene.geometry
    N = motion.n_steps
    PP = len(scene.pp_a)
    P = len(scene.pairs)
    clearance = float(g.clearance)
    t0 = time.perf_counter()
    dval = np.empty((N, PP))
    dexact = np.zeros((N, PP), bool)
    leg_real = np.empty((N, 15))
    leg_cap = np.empty((N, 15))
    calls = 0
    tag = object()
    for c0 in range(0, N, chunk):
        c1 = min(N, c0 + chunk)
        poses = _slice(motion.steps, c0, c1)
        X = scene.transforms(poses)
        k = c1 - c0
        lb = scene.aabb_lower_bound(X)
        # leg-leg: capsule of each housing/rod combination, exact when interior
        combo = scene.leg_combo_pp  # (15, 4)
        flat = combo.reshape(-1)
        smp = np.repeat(np.arange(k), flat.size)
        cap, interior = scene._capsule(X, smp, np.tile(flat, k))
        cap = cap.reshape(k, 15, 4)
        interior = interior.reshape(k, 15, 4)
        exact_int = np.where(interior, cap, np.inf).min(axis=2)  # (k, 15)
        need = (~interior) & (cap < exact_int[..., None])
        real = np.where(interior, cap, np.inf)
        ii, jj, cc = np.nonzero(need)
        if len(ii):
            vals, nc = scene.eval_pairs(X, ii, combo[jj, cc], (tag, c0))
            calls += nc
            real[ii, jj, cc] = vals
        # piece-level values for the legs: capsule lower bound where FCL was not asked
        blk = np.where(np.isfinite(real), real, cap)
        dval[c0:c1] = lb
        dval[c0:c1, flat] = blk.reshape(k, -1)
        dexact[c0:c1, flat] = np.isfinite(real).reshape(k, -1)
        leg_real[c0:c1] = real.min(axis=2)
        A = poses.platform_joints(scene.a_hd)
        s = (A - scene.B) / np.linalg.norm(A - scene.B, axis=-1)[..., None]
        tail = scene.B - g.legs.housing_back * s
        j, kk = LEG_PAIRS[:, 0], LEG_PAIRS[:, 1]
        leg_cap[c0:c1] = segment_distance(tail[:, j], A[:, j], tail[:, kk], A[:, kk]) - g.legs.diameter
        # other pairs: branch and bound per step on the AABB lower bound
        best = leg_real[c0:c1].min(axis=1)
        other = np.nonzero(~scene.pp_legleg)[0]
        lbo = lb[:, other]
        thr0 = np.maximum(np.maximum(clearance, best), 0.0)
        cand_i, cand_j = np.nonzero(lbo < thr0[:, None])
        if len(cand_i):
            order = np.lexsort((lbo[cand_i, cand_j], cand_i))
            for r in order:
                i = int(cand_i[r])
                q = int(other[cand_j[r]])
                if lb[i, q] >= max(clearance, best[i], 0.0):
                    continue
                dq = scene.fcl_distance(int(scene.pp_a[q]), int(scene.pp_b[q]), X, i, (tag, c0, i)) - scene.pp_off[q]
                calls += 1
                dval[c0 + i, q] = dq
                dexact[c0 + i, q] = True
                if dq < best[i]:
                    best[i] = dq
        if progress is not None:
            progress(c1, N)
    steps_s = time.perf_counter() - t0

    # body-pair level
    dist = np.full((N, P), np.inf)
    np.minimum.at(dist.T, scene.pp_pair, dval.T) if N else None
    exact = np.zeros((N, P), bool)
    # a body pair is exact where its minimising piece pair is exact
    for q in range(PP):
        col = scene.pp_pair[q]
        exact[:, col] |= dexact[:, q] & (dval[:, q] <= dist[:, col])
    dist[:, scene.leg_pair_col] = leg_real
    exact[:, scene.leg_pair_col] = True

    t1 = time.perf_counter()
    swept = np.zeros((N, P), bool)
    sweep_calls = sweep_samples = 0
    if sweep and N > 1:
        swept, sweep_calls, sweep_samples = _sweep(scene, motion, dval)
    sweep_s = time.perf_counter() - t1

    reasons = _reasons(scene, dist, exact, swept, clearance)
    imin = np.argmin(dist, axis=1) if P else np.zeros(N, int)
    min_clear = dist[np.arange(N), imin] if P else np.full(N, np.inf)
    return SceneResult(
        pairs=scene.pairs,
        distance=dist,
        exact=exact,
        min_clearance=min_clear,
        min_pair=tuple(scene.pairs[i] for i in imin),
        reasons=reasons,
        leg_leg=leg_real,
        leg_leg_capsule=leg_cap,
        clearance=clearance,
        timing=SceneTiming(steps_s, sweep_s, calls, sweep_calls, sweep_samples),
    )


def _slice(st: PoseSamples, a: int, b: int) -> PoseSamples:
    return PoseSamples(st.platform2machine[a:b], st.platform_origin[a:b], st.table_offset[a:b],
                       st.cl_machine[a:b], st.cl_workpiece[a:b], st.axis[a:b])


def _reasons(scene: Scene, dist, exact, swept, clearance) -> tuple[tuple[str, ...], ...]:
    codes = []
    for j, name in enumerate(scene.pairs):
        a, b = name.split("-")
        if a.startswith("leg") and b.startswith("leg"):
            hit = f"leg_leg:{a[3:]}-{b[3:]}"
        else:
            hit = f"collision:{name}"
        codes.append((hit, f"near_miss:{name}", f"swept:{name}"))
    out = []
    coll = exact & (dist < 0)
    near = exact & (dist >= 0) & (dist < clearance) if clearance > 0 else np.zeros_like(coll)
    sw = swept & ~coll
    for n in range(dist.shape[0]):
        r = [codes[j][0] for j in np.nonzero(coll[n])[0]]
        r += [codes[j][1] for j in np.nonzero(near[n])[0]]
        r += [codes[j][2] for j in np.nonzero(sw[n])[0]]
        out.append(tuple(sorted(r)))
    return tuple(out)


def _sweep(scene: Scene, motion: Motion, dval: np.ndarray):
    """Conservative advancement over every move; returns swept (N, P) bool and counters."""
    N, PP = dval.shape
    P = len(scene.pairs)
    delta = scene.displacement_bounds(motion)  # (N, n_pieces)
    dd = delta[:, scene.pp_a] + delta[:, scene.pp_b]  # (N, PP) pair bound for the whole move
    d0 = dval[:-1]
    d1 = dval[1:]
    ends_ok = (d0 >= 0) & (d1 >= 0)
    unsafe = ends_ok & (np.maximum(d0, d1) - dd[1:] <= 0)
    swept = np.zeros((N, P), bool)
    n_idx, q_idx = np.nonzero(unsafe)
    n_idx = n_idx + 1
    # intervals: (step, piece pair, s0, s1, d_s0, d_s1)
    s0 = np.zeros(len(n_idx))
    s1 = np.ones(len(n_idx))
    da = dval[n_idx - 1, q_idx]
    db = dval[n_idx, q_idx]
    calls = samples = 0
    tag = object()
    level = 0
    while len(n_idx):
        level += 1
        mid = 0.5 * (s0 + s1)
        # one pose per distinct (step, mid)
        key = np.stack([n_idx, mid], 1)
        uniq, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        poses = motion.between(uniq[:, 0].astype(int), uniq[:, 1])
        X = scene.transforms(poses)
        samples += len(uniq)
        dm, c = scene.eval_pairs(X, inv, q_idx, (tag, level))
        calls += c
        hit = dm < 0
        if np.any(hit):
            swept[n_idx[hit], scene.pp_pair[q_idx[hit]]] = True
        w = 0.5 * (s1 - s0)
        bound = w * dd[n_idx, q_idx]
        left_unsafe = ~hit & (np.maximum(da, dm) - bound <= 0) & (bound > SWEEP_TOLERANCE_MM)
        right_unsafe = ~hit & (np.maximum(dm, db) - bound <= 0) & (bound > SWEEP_TOLERANCE_MM)
        # a pair already found swept at a step needs no more work there
        done = swept[n_idx, scene.pp_pair[q_idx]]
        left_unsafe &= ~done
        right_unsafe &= ~done
        n_idx, q_idx, s0, s1, da, db = (
            np.concatenate([n_idx[left_unsafe], n_idx[right_unsafe]]),
            np.concatenate([q_idx[left_unsafe], q_idx[right_unsafe]]),
            np.concatenate([s0[left_unsafe], mid[right_unsafe]]),
            np.concatenate([mid[left_unsafe], s1[right_unsafe]]),
            np.concatenate([da[left_unsafe], dm[right_unsafe]]),
            np.concatenate([dm[left_unsafe], db[right_unsafe]]),
        )
        if level > 60:  # pragma: no cover (bound shrinks by 2 per level)
            break
    return swept, calls, samples


# --------------------------------------------------------------------------- eq 34 vs true
EQ34_PAIRS = ("1-2", "3-4", "5-6")


def eq34_disagreement(eq34_h: np.ndarray, leg_leg: np.ndarray, leg_diameter: float) -> dict:
    """Where the paper's eq 34 and the true leg-leg distance disagree.

    Parameters
    ----------
    eq34_h : (N, 3) the literal signed eq 34 value h for pairs (1,2), (3,4), (5,6), mm
        (the kinematic core's); its verdict is ``h > leg_diameter``.
    leg_leg : (N, 15) true (real-shape) leg distances, surface to surface, pairs
        in :data:`LEG_PAIR_NAMES` order; the true verdict is ``distance >= 0``.

    Returns a JSON-ready dict: ``rows`` (one per step and pair that disagree:
    ``step``, ``pair``, ``eq34_h`` (null for the pairs eq 34 never checks),
    ``eq34_ok``, ``true_mm``, ``true_ok``, ``kind`` = ``"eq34_only"`` (eq 34 fails,
    the legs are clear) or ``"true_only"`` (the legs collide, eq 34 passes or does
    not look)), and ``counts`` per kind.
    """
    h = np.asarray(eq34_h, float)
    true = np.asarray(leg_leg, float)
    rows = []
    for c, name in enumerate(LEG_PAIR_NAMES):
        tok = true[:, c] >= 0
        if name in EQ34_PAIRS:
            e = h[:, EQ34_PAIRS.index(name)]
            eok = e > leg_diameter
        else:
            e = None
            eok = np.ones(len(true), bool)  # eq 34 does not look at this pair
        for n in np.nonzero(eok != tok)[0]:
            rows.append({
                "step": int(n),
                "pair": name,
                "eq34_h": None if e is None else float(e[n]),
                "eq34_ok": None if e is None else bool(eok[n]),
                "true_mm": float(true[n, c]),
                "true_ok": bool(tok[n]),
                "kind": "eq34_only" if tok[n] else "true_only",
            })
    rows.sort(key=lambda r: (r["step"], LEG_PAIR_NAMES.index(r["pair"])))
    counts = {"eq34_only": sum(r["kind"] == "eq34_only" for r in rows), "true_only": sum(r["kind"] == "true_only" for r in rows)}
    return {"rows": rows, "counts": counts}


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
    for q in range(12):
        length = L.housing_front + L.housing_back if q < 6 else L.rod_length
        m = trimesh.creation.cylinder(radius=L.radius, height=length, sections=32)
        bodies.setdefault(scene.piece_body[q], []).append((m, X.R[0, q], X.t[0, q]))
    for i, p in enumerate(scene.others):
        m = p.trimesh(own_frame=True)
        bodies.setdefault(p.body, []).append((m, X.R[0, 12 + i], X.t[0, 12 + i]))
    if g.stock_allowance is not None and g.piece("part") is not None and g.piece("part").kind == "ellipsoid":
        axes = np.asarray(g.piece("part").dims) + g.stock_allowance  # display only (not the exact offset)
        m = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
        m.apply_scale(axes)
        q = 12 + [p.body for p in scene.others].index("part")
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
        data = trimesh.util.concatenate(list(scene.dump())).export(file_type="stl")
    else:
        raise ValueError(f"unsupported scene format {suffix!r} (use .glb or .stl)")
    tmp = path.with_name(path.name + ".part")
    tmp.write_bytes(data)
    tmp.replace(path)
