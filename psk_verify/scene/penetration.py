"""Penetration depth (minimum translation distance) of pieces that may be meshes.

The scene's signed distance is negative by the **minimum translation distance**
(MTD, the penetration depth): the length of the shortest translation of one
piece after which the two no longer overlap. Between two convex shapes FCL's
EPA (``enable_signed_distance``) gives it; measured against an independent
minimisation of the Minkowski support function (``docs/decisions.md``) it is
exact to 4e-7 mm for box, cylinder, sphere and capsule against convex meshes
(``fcl.Convex``), and reads low (never deep) on curved shapes. A triangle mesh
(``BVHModel``) has no such answer: FCL returns -1 when surfaces cross, and its
triangle contacts measure nothing of the solid (issue 19: -152...-176 mm
where the depth is 26.80; -63 and -160 mm for a platform 5 and 8 mm into a
block, measured), and a solid wholly inside a mesh reads as apart. So a mesh piece is also held as convex pieces
(:mod:`psk_verify.scene.convex`), and for two overlapping pieces A, B:

* **lower bound** ``D_low = max_ij MTD(A_i, B_j)`` over the convex pieces: any
  translation that frees B from A frees every B_j from every A_i, so the true
  MTD is at least the deepest piece pair's (the *minimum* over pieces is no
  bound of anything). Valid whenever the pieces lie inside the solids, also
  when they do not cover them.
* **upper bound** ``D_up``: the length of a translation that is *checked* to
  free the solids: the deepest pair's own MTD vector first (when it frees all
  pieces, ``D_up = D_low`` and the value is exact: ``certified``), else the
  MTD of the two convex hulls (separating the hulls separates the solids) or
  a push-out path (the deepest pair's MTD vector added until nothing overlaps,
  which finds the diagonal way out of a corner pocket), improved by bisection
  along the deepest pairs', the hulls' and the push-out directions, each step
  checked by a clear test (all piece pairs apart by GJK when the
  decompositions are exact; else FCL's triangle test plus a point-in-solid test).

``D_low <= MTD <= D_up``, equal for convex pieces. The scene reports ``-D_up``
(a lower bound of the signed distance, as every scene distance is) and counts
in ``summary.json`` (``scene.mesh_depth``) how many were certified exact and the
widest bracket ``D_up - D_low`` otherwise.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import fcl
import numpy as np

from .convex import ConvexDecomposition, convex_decomposition, winding_inside
from ..tolerances import DEFAULT_TOLERANCES, Tolerances

__all__ = ["Solid", "DepthBounds", "mtd_bounds", "contained", "convex_geometry", "CERTIFY_MM", "BRACKET_MM"]

CERTIFY_MM = DEFAULT_TOLERANCES.depth_certify_mm
"""The default record's ``depth_certify_mm`` (documented value only: :func:`mtd_bounds` reads the record it is given)."""
BRACKET_MM = DEFAULT_TOLERANCES.depth_bracket_mm
"""The default record's ``depth_bracket_mm`` (documented value only, as ``CERTIFY_MM``)."""
_REQ = fcl.DistanceRequest(enable_nearest_points=True, enable_signed_distance=True)
_COLLIDE = fcl.CollisionRequest()


def convex_geometry(V: np.ndarray) -> "fcl.Convex":
    """``fcl.Convex`` of the convex hull of points V (faces as FCL wants them: count, indices...)."""
    from scipy.spatial import ConvexHull

    V = np.asarray(V, float)
    h = ConvexHull(V)
    idx = np.unique(h.simplices)
    remap = np.full(len(V), -1)
    remap[idx] = np.arange(len(idx))
    F = remap[h.simplices]
    # orient every face outward (FCL's Convex expects counter-clockwise seen from outside)
    P = V[idx]
    c = P.mean(axis=0)
    nrm = np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]])
    flip = np.einsum("ij,ij->i", nrm, P[F[:, 0]] - c) < 0
    F[flip] = F[flip][:, ::-1]
    faces = np.hstack([np.full((len(F), 1), 3), F]).ravel()
    return fcl.Convex(P, len(F), faces)


@dataclass(frozen=True)
class DepthBounds:
    """``lower <= MTD <= upper`` (mm, >= 0); ``certified``: upper is the deepest pair's own MTD, checked."""

    lower: float
    upper: float
    certified: bool


class Solid:
    """One piece's shape for penetration queries, placed by :meth:`place` (world = R local + t).

    ``kind`` and ``dims`` as :class:`psk_verify.scene.bodies.Piece` (``cylinder`` radius and
    length along z, centred; ``box`` full sizes; ``sphere``; ``ellipsoid`` semi-axes;
    ``mesh`` with ``mesh`` a closed trimesh). ``geometry``: the FCL geometry of the
    piece (shared, never moved here). ``reflex_angle``: the tolerance record's, for a mesh's
    convex decomposition (:func:`~psk_verify.scene.convex.convex_decomposition`).
    """

    def __init__(self, kind: str, dims=(), mesh=None, geometry=None, *, reflex_angle: float):
        self.kind = kind
        self.reflex_angle = float(reflex_angle)
        self.dims = tuple(float(x) for x in dims)
        self.mesh = mesh
        self.geometry = geometry
        self.R = np.eye(3)
        self.t = np.zeros(3)
        if kind == "mesh":
            self.V = np.asarray(mesh.vertices, float)
            self.F = np.asarray(mesh.faces, np.int64)
            self.lo, self.hi = self.V.min(axis=0), self.V.max(axis=0)
            self.bvh = fcl.CollisionObject(geometry, fcl.Transform())
        else:
            self.bvh = fcl.CollisionObject(geometry, fcl.Transform())

    # ------------------------------------------------------------ decomposition (lazy)
    @cached_property
    def decomposition(self) -> ConvexDecomposition | None:
        return convex_decomposition(self.mesh, reflex_angle=self.reflex_angle) if self.kind == "mesh" else None

    @cached_property
    def parts(self) -> list:
        if self.kind != "mesh":
            return [self.bvh]
        return [fcl.CollisionObject(convex_geometry(P), fcl.Transform()) for P in self.decomposition.parts]

    @cached_property
    def hull(self):
        if self.kind != "mesh":
            return self.bvh
        return fcl.CollisionObject(convex_geometry(self.decomposition.hull), fcl.Transform())

    @property
    def exact(self) -> bool:
        return self.kind != "mesh" or self.decomposition.exact

    @property
    def convex(self) -> bool:
        return self.kind != "mesh" or self.decomposition.convex

    # ------------------------------------------------------------ placement
    def place(self, R: np.ndarray, t: np.ndarray, *, parts: bool = True) -> None:
        self.R = np.asarray(R, float)
        self.t = np.asarray(t, float)
        T = fcl.Transform(self.R, self.t)
        self.bvh.setTransform(T)
        if parts and self.kind == "mesh":
            for o in self.parts:
                o.setTransform(T)
            self.hull.setTransform(T)

    # ------------------------------------------------------------ queries (world frame)
    def support(self, n: np.ndarray) -> float:
        """``max_{x in solid} n . x`` (world; for a mesh: of its vertices, i.e. of its hull)."""
        u = self.R.T @ n
        k, d = self.kind, self.dims
        if k == "mesh":
            h = float(np.max(self.hull_points @ u))
        elif k == "cylinder":
            h = d[0] * float(np.hypot(u[0], u[1])) + 0.5 * d[1] * abs(float(u[2]))
        elif k == "box":
            h = 0.5 * float(np.abs(u) @ np.asarray(d))
        elif k == "sphere":
            h = d[0] * float(np.linalg.norm(u))
        elif k == "ellipsoid":
            h = float(np.linalg.norm(np.asarray(d) * u))
        else:  # pragma: no cover
            raise ValueError(k)
        return float(n @ self.t) + h

    @cached_property
    def hull_points(self) -> np.ndarray:
        """A mesh's convex-hull vertices (its own coordinates): what its AABB and support need."""
        from scipy.spatial import ConvexHull

        return self.V[ConvexHull(self.V).vertices]

    def aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """The exact world AABB (lo, hi) of the placed solid."""
        k, d, R = self.kind, self.dims, self.R
        if k == "mesh":
            W = self.hull_points @ R.T + self.t
            return W.min(axis=0), W.max(axis=0)
        if k == "cylinder":
            a = R[:, 2]
            h = 0.5 * d[1] * np.abs(a) + d[0] * np.sqrt(np.clip(1.0 - a * a, 0.0, 1.0))
        elif k == "box":
            h = np.abs(R) @ (0.5 * np.asarray(d))
        elif k == "sphere":
            h = np.full(3, d[0])
        else:  # ellipsoid: support in direction e_i is |diag(d) R^T e_i|
            h = np.linalg.norm(R * np.asarray(d), axis=1)
        return self.t - h, self.t + h

    def point(self) -> np.ndarray:
        """A point of the solid (world): a mesh's first vertex, a primitive's centre."""
        return self.R @ self.V[0] + self.t if self.kind == "mesh" else self.t.copy()

    def contains(self, p: np.ndarray) -> bool:
        """Whether world point ``p`` is inside the solid (boundary counts as inside)."""
        x = self.R.T @ (np.asarray(p, float) - self.t)
        k, d = self.kind, self.dims
        if k == "mesh":
            if np.any(x < self.lo) or np.any(x > self.hi):
                return False
            dec = self.decomposition
            return dec.inside(x, 1e-9) if dec.exact else winding_inside(self.V, self.F, x)
        if k == "cylinder":
            return bool(x[0] ** 2 + x[1] ** 2 <= d[0] ** 2 and abs(x[2]) <= 0.5 * d[1])
        if k == "box":
            return bool(np.all(np.abs(x) <= 0.5 * np.asarray(d)))
        if k == "sphere":
            return bool(x @ x <= d[0] ** 2)
        if k == "ellipsoid":
            return bool(np.sum((x / np.asarray(d)) ** 2) <= 1.0)
        raise ValueError(k)  # pragma: no cover


def contained(a: Solid, b: Solid) -> bool:
    """One solid inside the other, given that their surfaces do not meet (placed solids).

    Then either holds for all points or none: one point of each is tested, after the
    necessary condition that the inner one's AABB lies in the outer one's."""
    lo_a, hi_a = a.aabb()
    lo_b, hi_b = b.aabb()
    if np.all(lo_b >= lo_a) and np.all(hi_b <= hi_a) and a.contains(b.point()):
        return True
    return bool(np.all(lo_a >= lo_b) and np.all(hi_a <= hi_b) and b.contains(a.point()))


def _pair_mtd(oa, ob):
    """(depth >= 0, unit direction to move ob) of two convex FCL objects; depth 0 when apart."""
    r = fcl.DistanceResult()
    d = fcl.distance(oa, ob, _REQ, r)
    if d >= 0:
        return 0.0, None
    v = np.asarray(r.nearest_points[0], float) - np.asarray(r.nearest_points[1], float)
    nv = float(np.linalg.norm(v))
    return -float(d), (v / nv if nv > 1e-12 else None)


def _clear(a: Solid, b: Solid, Rb, tb, shift, certify: float) -> bool:
    """Whether b moved by ``shift`` is free of a, overlaps up to ``certify`` mm aside (b is left placed there)."""
    b.place(Rb, tb + shift)
    if a.exact and b.exact:
        for pa in a.parts:
            for pb in b.parts:  # GJK's boolean first: EPA (the depth) only where they touch
                if fcl.collide(pa, pb, _COLLIDE, fcl.CollisionResult()) and \
                        fcl.distance(pa, pb, _REQ, fcl.DistanceResult()) < -certify:
                    return False
        return True
    if fcl.collide(a.bvh, b.bvh, _COLLIDE, fcl.CollisionResult()):
        return False
    return not contained(a, b)


def _push_out(a: Solid, b: Solid, Rb, tb, certify: float, steps: int = 8):
    """A translation freeing b, built by adding the deepest piece pair's MTD vector until
    nothing overlaps (checked by :func:`_clear`), or None after ``steps`` pushes."""
    t = np.zeros(3)
    for _ in range(steps):
        b.place(Rb, tb + t)
        best = (0.0, None)
        for pa in a.parts:
            for pb in b.parts:
                D, n = _pair_mtd(pa, pb)
                if D > best[0]:
                    best = (D, n)
        if best[1] is None or best[0] <= certify:
            break
        t = t + (best[0] + certify) * best[1]
    if not np.any(t) or not _clear(a, b, Rb, tb, t, certify):
        return None
    return t


def mtd_bounds(a: Solid, b: Solid, *, tolerances: Tolerances, max_directions: int = 3) -> DepthBounds:
    """Bounds of the penetration depth of two placed solids (module docstring).

    ``tolerances``: ``depth_certify_mm`` (the overlap a certified free placement may keep)
    and ``depth_bracket_mm`` (the width a bisection stops at).

    ``a`` and ``b`` must be placed (:meth:`Solid.place`); ``b`` is placed back where it was.
    """
    certify, bracket = float(tolerances.depth_certify_mm), float(tolerances.depth_bracket_mm)
    Rb, tb = b.R.copy(), b.t.copy()
    cands = []
    for pa in a.parts:
        for pb in b.parts:
            D, n = _pair_mtd(pa, pb)
            if D > 0:
                cands.append((D, n))
    cands.sort(key=lambda c: -c[0])
    lower = cands[0][0] if cands else 0.0
    if a.convex and b.convex:
        return DepthBounds(lower, lower, True)
    try:
        if cands and cands[0][1] is not None:
            D, n = cands[0]
            if _clear(a, b, Rb, tb, (D + certify) * n, certify):
                return DepthBounds(lower, D + certify, True)
        elif not cands and _clear(a, b, Rb, tb, np.zeros(3), certify):
            return DepthBounds(0.0, 0.0, True)  # touching
        b.place(Rb, tb)
        Dh, nh = _pair_mtd(a.hull, b.hull)
        upper = Dh
        dirs = [n for _, n in cands[:max_directions] if n is not None]
        if nh is not None:
            dirs.append(nh)
        push = _push_out(a, b, Rb, tb, certify)  # a path out of a pocket: one piece's MTD after another's
        if push is not None:
            L = float(np.linalg.norm(push))
            upper = min(upper, L)
            dirs.append(push / L)
        for n in dirs:
            b.place(Rb, tb)
            hi = a.support(n) + b.support(-n)  # planes apart along n: certainly free
            lo = lower
            if hi <= lo:
                upper = min(upper, hi)
                continue
            for _ in range(64):
                if hi - lo <= bracket:
                    break
                mid = 0.5 * (lo + hi)
                if _clear(a, b, Rb, tb, mid * n, certify):
                    hi = mid
                else:
                    lo = mid
            upper = min(upper, hi)
        return DepthBounds(lower, max(upper, lower), False)
    finally:
        b.place(Rb, tb)
