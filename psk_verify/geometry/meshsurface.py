"""A design surface given as a closed triangle mesh: :class:`MeshSurface` (issue 13).

A CAD part comes as a mesh (STL/OBJ/PLY, read in :mod:`psk_verify.io.meshes`); here it is
plain arrays, numpy only. The design solid is the region the closed, consistently wound
mesh bounds; the design surface is its boundary. Every query the cut, the deviation and
the report make of a :class:`~psk_verify.geometry.surface.Surface` is answered exactly for
that solid, with the convention of :mod:`psk_verify.geometry.surface`: the signed
distance is negative inside the material, positive outside.

Distance
    The exact point-triangle distance (C. Ericson, *Real-Time Collision Detection*,
    2005, section 5.1.5: Voronoi regions of the vertices, edges and face), evaluated only
    on candidate triangles found by a bounding-volume hierarchy: a balanced binary tree
    of axis-aligned boxes over the triangles (median splits along the longest axis,
    :data:`LEAF_SIZE` triangles a leaf), walked breadth-first for all query points at
    once. At each level a (point, node) pair is dropped when the box's distance to the
    point exceeds an upper bound ``U`` of the point's distance to the mesh (the distance
    to a triangle centroid of a node already visited: a point of the mesh). The nearest
    triangle's nodes have box distances at most the true distance, which is at most
    ``U``, so they are never dropped: the minimum over the surviving triangles is the
    exact minimum over all of them (a proof, not a heuristic; the tests compare with brute
    force over every triangle).
Sign
    By angle-weighted pseudonormals (J. A. Baerentzen, H. Aanaes, "Signed distance
    computation using the angle weighted pseudonormal", IEEE TVCG 11(3), 2005): the sign of
    ``(p - c) . N`` where ``c`` is the closest point and ``N`` the pseudonormal of the
    feature ``c`` lies on: the face normal inside a face, the sum of the two face normals on
    an edge, the angle-weighted sum of the incident face normals at a vertex. Their
    theorem makes the sign correct at edges and vertices, where a face normal alone fails.
Normal
    The gradient of the signed distance, ``sign * (p - c) / |p - c|`` (the outward normal of
    the surface at ``c`` wherever it is defined, as the analytic surfaces return); for a
    point on the surface (``|p - c|`` below :data:`ON_SURFACE_REL` of the mesh size) the unit
    pseudonormal of the feature.
Heights
    :meth:`MeshSurface.height` is the top of the solid over plan points: the largest z of
    the triangles whose plan projection holds the point (a plan grid of triangle lists).

Throughput (points per second, cut-like queries): docs/decisions.md, "Mesh design
surfaces". Zero-area faces are left out of the search: their points lie on their edges,
which a closed mesh shares with the neighbouring faces (refused when a neighbour is also of
zero area); their normals take no part in the pseudonormals.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from .surface import SolidMesh, Surface

__all__ = ["MeshSurface", "MESH_KIND", "closest_points_on_triangles", "LEAF_SIZE"]

MESH_KIND = "mesh"
LEAF_SIZE = 8
"""Triangles per leaf of the hierarchy (measured: docs/decisions.md)."""
ON_SURFACE_REL = 1e-12
"""A query point closer than this times the mesh's bounding diagonal is on the surface: its
normal is the feature's pseudonormal rather than the direction ``p - c``."""
_BLOCK = 8192  # query points per block: bounded temporaries
_SEED_STRIDE = 16
CONVEX_ULPS = 8.0
"""Edge convexity tolerance in float32 spacings (2^-24 relative) at the largest coordinate:
a convex STL part (float32 vertices) has edges concave by up to ~5e-6 mm at 50 mm."""


def closest_points_on_triangles(p, a, b, c):
    """Closest points of triangles ``(a, b, c)`` to points ``p`` (all (n, 3)), pairwise.

    Ericson's Voronoi-region method (RTCD 5.1.5), vectorized. Returns ``(closest (n, 3),
    feature (n,) int)``, feature 0 the face interior, 1, 2, 3 the edges ab, bc, ca, 4, 5, 6
    the vertices a, b, c. Triangles must have positive area (zero-area ones are not
    searched: see the module docstring).
    """
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    in_a = (d1 <= 0) & (d2 <= 0)
    in_b = (d3 >= 0) & (d4 <= d3)
    in_ab = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
    in_c = (d6 >= 0) & (d5 <= d6)
    in_ac = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
    in_bc = (va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)
    # the same priority as Ericson's early returns
    feature = np.select([in_a, in_b, in_ab, in_c, in_ac, in_bc], [4, 5, 1, 6, 3, 2], 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        den = 1.0 / (va + vb + vc)
        v_in, w_in = vb * den, vc * den
    # barycentric (v, w) on (b - a, c - a) per region
    v = np.select([feature == 4, feature == 5, feature == 1, feature == 6, feature == 3, feature == 2],
                  [0.0, 1.0, t_ab, 0.0, 0.0, 1.0 - t_bc], v_in)
    w = np.select([feature == 4, feature == 5, feature == 1, feature == 6, feature == 3, feature == 2],
                  [0.0, 0.0, 0.0, 1.0, t_ac, t_bc], w_in)
    return a + v[:, None] * ab + w[:, None] * ac, feature


def _aabb_dist2(p, lo, hi):
    q = np.maximum(np.maximum(lo - p, p - hi), 0.0)
    return np.einsum("ij,ij->i", q, q)


@dataclass(frozen=True, eq=False)
class MeshSurface(Surface):
    """The design solid bounded by a closed, outward-wound triangle mesh (frame P, mm).

    ``vertices`` (n, 3) and ``faces`` (m, 3): the mesh as read (the reader,
    :func:`psk_verify.io.tables.read_surface`, has checked it is watertight, consistently
    wound and of positive volume). A mesh has no parametrization: the raster methods
    (``evaluate``, ``section_*``) raise ``NotImplementedError`` and a case with a mesh
    surface takes its toolpath from a CL file. ``convex`` is computed on first use
    (:meth:`_is_convex`: every edge convex and one connected surface): when True the solid
    is a convex polytope, its distance outside is convex, and the gouge search and the
    allowance stock take their convex paths; False otherwise (the Lipschitz bound alone
    holds for any solid).
    """

    vertices: np.ndarray
    faces: np.ndarray
    kind: ClassVar[str] = MESH_KIND
    _cache: dict = field(default_factory=dict, repr=False, compare=False)

    def __post_init__(self):
        V = np.array(self.vertices, np.float64)
        F = np.array(self.faces, np.int64)
        if V.ndim != 2 or V.shape[1] != 3 or F.ndim != 2 or F.shape[1] != 3 or len(F) < 4:
            raise ValueError("a mesh surface needs vertices (n, 3) and at least 4 faces (m, 3)")
        if not np.all(np.isfinite(V)) or F.min() < 0 or F.max() >= len(V):
            raise ValueError("mesh vertices must be finite and face indices within the vertices")
        V.setflags(write=False)
        F.setflags(write=False)
        object.__setattr__(self, "vertices", V)
        object.__setattr__(self, "faces", F)
        object.__setattr__(self, "_cache", {})
        self._build()

    # -- construction ---------------------------------------------------------------------
    def _build(self):
        V, F = self.vertices, self.faces
        T = V[F]
        cr = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
        area2 = np.linalg.norm(cr, axis=1)
        diag = float(np.linalg.norm(V.max(axis=0) - V.min(axis=0)))
        good = area2 > (1e-14 * diag) ** 2
        fn = np.zeros_like(cr)
        fn[good] = cr[good] / area2[good, None]
        # vertex pseudonormals: angle-weighted face normals
        vn = np.zeros_like(V)
        for k in range(3):
            e1 = T[:, (k + 1) % 3] - T[:, k]
            e2 = T[:, (k + 2) % 3] - T[:, k]
            cosang = np.einsum("ij,ij->i", e1, e2) / np.maximum(np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1), 1e-300)
            ang = np.arccos(np.clip(cosang, -1.0, 1.0))
            np.add.at(vn, F[:, k], np.where(good, ang, 0.0)[:, None] * fn)
        # edge pseudonormals: the two faces of each edge (local edges ab, bc, ca)
        m = len(F)
        ea = F[:, [0, 1, 2]].ravel()
        eb = F[:, [1, 2, 0]].ravel()
        key = np.minimum(ea, eb) * len(V) + np.maximum(ea, eb)
        order = np.argsort(key, kind="stable")
        ks = key[order]
        if len(ks) % 2 or np.any(ks[0::2] != ks[1::2]) or np.any(ks[2::2] == ks[1:-1:2]):
            raise ValueError("the mesh is not closed: every edge must belong to exactly two faces")
        mate = np.empty(3 * m, np.int64)
        mate[order[0::2]] = order[1::2]
        mate[order[1::2]] = order[0::2]
        en = fn.repeat(3, axis=0) + fn[mate // 3]
        bad_edge = ~good.repeat(3) & ~good[mate // 3]
        if np.any(bad_edge):
            raise ValueError("the mesh has an edge between two zero-area faces (a sliver strip): its sign is undefined")
        # per face, the pseudonormal of each feature: face, edges ab, bc, ca, vertices a, b, c
        feat = np.empty((m, 7, 3))
        feat[:, 0] = fn
        feat[:, 1:4] = en.reshape(m, 3, 3)
        feat[:, 4:7] = vn[F]
        nrm = np.linalg.norm(feat, axis=2, keepdims=True)
        feat = feat / np.where(nrm > 0, nrm, 1.0)
        keep = np.flatnonzero(good)
        self._cache.update(feat=feat, diag=diag, face_normal=fn, keep=keep, mate=mate)
        self._build_tree(T, keep)

    def _build_tree(self, T, keep):
        """Balanced tree: ``levels + 1`` levels of 2**l nodes over ``LEAF_SIZE * 2**levels``
        slots (the triangle list padded by repeating its last triangle: a repeat changes no
        minimum). Node k of level l has children 2k, 2k+1."""
        n = len(keep)
        levels = max(0, math.ceil(math.log2(max(1.0, n / LEAF_SIZE))))
        slots = LEAF_SIZE << levels
        idx = np.r_[keep, np.full(slots - n, keep[-1])]
        cen = T[idx].mean(axis=1)
        for lev in range(levels):
            seg = 1 << lev
            c = cen.reshape(seg, -1, 3)
            ax = np.argmax(c.max(axis=1) - c.min(axis=1), axis=1)  # (seg,)
            kx = np.take_along_axis(c, ax[:, None, None], axis=2)[..., 0]
            o = np.argsort(kx, axis=1, kind="stable")
            base = (np.arange(seg) * c.shape[1])[:, None]
            perm = (base + o).ravel()
            idx, cen = idx[perm], cen[perm]
        tri = T[idx]  # (slots, 3, 3)
        lo = tri.min(axis=1).reshape(1 << levels, LEAF_SIZE, 3).min(axis=1)
        hi = tri.max(axis=1).reshape(1 << levels, LEAF_SIZE, 3).max(axis=1)
        rep = cen.reshape(1 << levels, LEAF_SIZE, 3)[:, LEAF_SIZE // 2]
        boxes = [(lo, hi, rep)]
        for _ in range(levels):
            lo = np.minimum(lo[0::2], lo[1::2])
            hi = np.maximum(hi[0::2], hi[1::2])
            rep = rep[0::2]
            boxes.append((lo, hi, rep))
        boxes.reverse()  # boxes[l]: level l, 2**l nodes
        self._cache.update(tree=boxes, leaf_faces=idx.reshape(1 << levels, LEAF_SIZE), levels=levels,
                           tri=T, slot_lo=tri.min(axis=1), slot_hi=tri.max(axis=1))

    # -- queries ---------------------------------------------------------------------------
    def _seeded_query(self, P):
        """:meth:`_query` started from a tight bound: every :data:`_SEED_STRIDE`-th point is
        queried first, and each point's bound ``U`` starts as its exact distance to the nearest
        triangle of the seed point before it (any triangle's distance bounds the mesh's from
        above, so the pruning stays exact; query points come in coherent runs -- z-map rows,
        path samples, faces -- which makes it tight and prunes most nodes early)."""
        n = len(P)
        if n <= 2 * _SEED_STRIDE:
            return self._query(P)
        seed = np.arange(0, n, _SEED_STRIDE)
        f_seed = self._query(P[seed])[2]
        t = self._cache["tri"][np.repeat(f_seed, _SEED_STRIDE)[:n]]
        c, _ = closest_points_on_triangles(P, t[:, 0], t[:, 1], t[:, 2])
        r = P - c
        return self._query(P, np.einsum("ij,ij->i", r, r))

    def _query(self, P, U2=None):
        """``(d2, closest, face, feature)`` of the nearest triangle to each point of ``P`` (n, 3);
        ``U2`` (optional): upper bounds of the squared distances to start the pruning with."""
        boxes, levels = self._cache["tree"], self._cache["levels"]
        n = len(P)
        pi = np.arange(n)
        node = np.zeros(n, np.int64)
        U0 = np.einsum("ij,ij->i", P - boxes[0][2][0], P - boxes[0][2][0])
        U2 = U0 if U2 is None else np.minimum(U0, U2)
        for lev in range(1, levels + 1):
            lo, hi, rep = boxes[lev]
            pi = np.repeat(pi, 2)
            node = (2 * np.repeat(node, 2)) + np.tile([0, 1], len(node))
            q = P[pi]
            r = q - rep[node]
            np.minimum.at(U2, pi, np.einsum("ij,ij->i", r, r))
            lb2 = _aabb_dist2(q, lo[node], hi[node])
            keep = lb2 <= U2[pi] * (1.0 + 1e-9) + 1e-300
            pi, node = pi[keep], node[keep]
        # leaves -> triangles: first the leaf nearest by its box, exactly, for a tight bound
        lb2 = _aabb_dist2(P[pi], boxes[levels][0][node], boxes[levels][1][node])
        order = np.lexsort((lb2, pi))
        head = np.zeros(len(pi), bool)
        head[order[np.r_[True, pi[order][1:] != pi[order][:-1]]]] = True
        best = self._exact(P, pi[head], node[head], U2)
        np.minimum.at(U2, best[0], best[1])
        rest = ~head & (lb2 <= U2[pi] * (1.0 + 1e-9) + 1e-300)
        more = self._exact(P, pi[rest], node[rest], U2)
        pi, d2, c, face, feature = (np.r_[x, y] for x, y in zip(best, more))
        order = np.lexsort((d2, pi))
        first = order[np.r_[True, pi[order][1:] != pi[order][:-1]]]
        return d2[first], c[first], face[first], feature[first]

    def _exact(self, P, pi, leaf, U2):
        """Exact distances from ``P[pi]`` to the triangles of ``leaf`` whose boxes are within
        ``sqrt(U2)``: ``(pi, d2, closest, face, feature)`` per surviving pair."""
        tlo, thi, leaf_faces, tri = (self._cache[k] for k in ("slot_lo", "slot_hi", "leaf_faces", "tri"))
        slot = (leaf[:, None] * LEAF_SIZE + np.arange(LEAF_SIZE)).ravel()
        pi = np.repeat(pi, LEAF_SIZE)
        q = P[pi]
        keep = _aabb_dist2(q, tlo[slot], thi[slot]) <= U2[pi] * (1.0 + 1e-9) + 1e-300
        pi, slot, q = pi[keep], slot[keep], q[keep]
        face = leaf_faces.ravel()[slot]
        t = tri[face]
        c, feature = closest_points_on_triangles(q, t[:, 0], t[:, 1], t[:, 2])
        r = q - c
        return pi, np.einsum("ij,ij->i", r, r), c, face, feature

    def _signed(self, P):
        P = np.asarray(P, float).reshape(-1, 3)
        n = len(P)
        d = np.empty(n)
        C = np.empty((n, 3))
        N = np.empty((n, 3))
        feat = self._cache["feat"]
        eps = ON_SURFACE_REL * self._cache["diag"]
        for a in range(0, n, _BLOCK):
            p = P[a:a + _BLOCK]
            d2, c, f, ft = self._seeded_query(p)
            pn = feat[f, ft]
            r = p - c
            dist = np.sqrt(d2)
            s = np.where(np.einsum("ij,ij->i", r, pn) < 0, -1.0, 1.0)
            on = dist <= eps
            with np.errstate(invalid="ignore", divide="ignore"):
                g = s[:, None] * r / dist[:, None]
            N[a:a + _BLOCK] = np.where(on[:, None], pn, g)
            d[a:a + _BLOCK] = np.where(on, 0.0, s * dist)
            C[a:a + _BLOCK] = c
        return d, C, N

    def surface_signed_distance(self, points):
        """``(dist, closest, normal)``: exact signed distance to the mesh's surface (negative
        inside the solid), the closest mesh point and the outward unit normal there (module
        docstring). The surface is the solid's whole boundary, so this is also the solid's
        signed distance."""
        p = np.asarray(points, float)
        d, c, nrm = self._signed(p)
        shape = p.shape[:-1]
        return d.reshape(shape), c.reshape(shape + (3,)), nrm.reshape(shape + (3,))

    def solid_signed_distance(self, points):
        """Exact signed distance to the design solid (positive outside)."""
        return self.surface_signed_distance(points)[0]

    def solid_mesh(self, chord_tol_mm: float = 0.01):
        """The mesh itself: it *is* the design solid (faceting error 0 against it)."""
        return SolidMesh(self.vertices, self.faces, {"faceting_bound_mm": 0.0, "inscribed": True, "design_mesh": True})

    def bounds(self):
        return self.vertices.min(axis=0).copy(), self.vertices.max(axis=0).copy()

    @property
    def convex(self) -> bool:  # type: ignore[override]
        if "convex" not in self._cache:
            self._cache["convex"] = self._is_convex()
        return self._cache["convex"]

    def _is_convex(self) -> bool:
        """Every edge convex (the far vertex of each edge's other face on the inner side of
        the face's plane, within :data:`CONVEX_ULPS` float32 spacings at the largest
        coordinate, the precision an STL file stores, or 1e-9 of the size) and the faces one
        connected surface.

        Then the solid is closed, connected and locally convex at every point (at an edge by
        its dihedral angle; at a vertex its cone is over a simple spherical polygon whose
        angles are those dihedral angles, so convex too), hence convex by the
        Tietze-Nakajima theorem (a closed, connected, locally convex set in R^n is convex).
        This assumes the mesh does not intersect itself, which the reader does not check
        (such a mesh bounds no solid). Within the tolerance it is a local test: a very shallow
        concave dish, each edge concave by less than the tolerance, reads convex (its depth is
        then missing from the tangent bound the gouge search takes from convexity)."""
        F, V, fn = self.faces, self.vertices, self._cache["face_normal"]
        mate = self._cache["mate"]
        m = len(F)
        tol = max(1e-9 * self._cache["diag"], CONVEX_ULPS * 2.0**-24 * float(np.max(np.abs(V))))
        g = mate // 3  # the other face of each (face, local edge)
        far = F[g, (mate % 3 + 2) % 3]  # its vertex off the shared edge
        f = np.repeat(np.arange(m), 3)
        if np.any(np.einsum("ij,ij->i", fn[f], V[far] - V[F[f, 0]]) > tol):
            return False
        label = np.arange(m)
        nb = g.reshape(m, 3)
        while True:  # connected components by label propagation with pointer jumping
            new = np.minimum(label, label[nb].min(axis=1))
            new = new[new]
            if np.array_equal(new, label):
                break
            label = new
        return bool(np.all(label == 0))

    # -- heights -------------------------------------------------------------------------------
    def _plan_grid(self):
        if "plan" in self._cache:
            return self._cache["plan"]
        T = self._cache["tri"]
        keep = self._cache["keep"]
        t2 = T[keep][:, :, :2]
        e1, e2 = t2[:, 1] - t2[:, 0], t2[:, 2] - t2[:, 0]
        area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
        up = keep[area > 0]  # vertical faces hold no plan point their neighbours do not
        t2 = T[up][:, :, :2]
        lo, hi = self.vertices[:, :2].min(axis=0), self.vertices[:, :2].max(axis=0)
        ext = np.maximum(hi - lo, 1e-9)
        cell = max(float(np.sqrt(ext[0] * ext[1] / max(len(up), 1))), 1e-9)
        nx, ny = (np.floor(ext / cell).astype(np.int64) + 1)
        i0 = np.clip(np.floor((t2.min(axis=1) - lo) / cell).astype(np.int64), 0, [nx - 1, ny - 1])
        i1 = np.clip(np.floor((t2.max(axis=1) - lo) / cell).astype(np.int64), 0, [nx - 1, ny - 1])
        cnt = (i1[:, 0] - i0[:, 0] + 1) * (i1[:, 1] - i0[:, 1] + 1)
        owner = np.repeat(np.arange(len(up)), cnt)
        k = np.arange(len(owner)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
        w = np.repeat(i1[:, 0] - i0[:, 0] + 1, cnt)
        cx = np.repeat(i0[:, 0], cnt) + k % w
        cy = np.repeat(i0[:, 1], cnt) + k // w
        cid = cy * nx + cx
        order = np.argsort(cid, kind="stable")
        start = np.searchsorted(cid[order], np.arange(nx * ny + 1))
        self._cache["plan"] = (lo, cell, nx, ny, up[owner[order]], start)
        return self._cache["plan"]

    def height(self, x, y):
        """``(z, valid)``: the top of the solid over plan points (the largest z where the
        vertical line meets the surface), and where the line meets it at all."""
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        shape = x.shape
        xs, ys = x.ravel(), y.ravel()
        lo, cell, nx, ny, cand, start = self._plan_grid()
        T = self._cache["tri"]
        z = np.full(len(xs), -np.inf)
        for a in range(0, len(xs), 65536):
            qx, qy = xs[a:a + 65536], ys[a:a + 65536]
            ix = np.floor((qx - lo[0]) / cell).astype(np.int64)
            iy = np.floor((qy - lo[1]) / cell).astype(np.int64)
            inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
            cid = np.where(inside, iy * nx + ix, 0)
            cnt = np.where(inside, start[cid + 1] - start[cid], 0)
            qi = np.repeat(np.arange(len(qx)), cnt)
            k = np.arange(len(qi)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
            f = cand[np.repeat(start[cid], cnt) + k]
            t = T[f]
            px, py = qx[qi], qy[qi]
            x0, y0 = t[:, 0, 0], t[:, 0, 1]
            e1x, e1y = t[:, 1, 0] - x0, t[:, 1, 1] - y0
            e2x, e2y = t[:, 2, 0] - x0, t[:, 2, 1] - y0
            det = e1x * e2y - e1y * e2x
            rx, ry = px - x0, py - y0
            u = (rx * e2y - ry * e2x) / det
            v = (e1x * ry - e1y * rx) / det
            tol = 1e-12
            hit = (u >= -tol) & (v >= -tol) & (u + v <= 1.0 + tol)
            zz = t[:, 0, 2] + u * (t[:, 1, 2] - t[:, 0, 2]) + v * (t[:, 2, 2] - t[:, 0, 2])
            zq = np.full(len(qx), -np.inf)
            np.maximum.at(zq, qi[hit], zz[hit])
            z[a:a + 65536] = zq
        valid = np.isfinite(z)
        return np.where(valid, z, 0.0).reshape(shape), valid.reshape(shape)

    # -- no parametrization -----------------------------------------------------------------------
    @property
    def u_range(self):
        raise NotImplementedError("a mesh surface has no parametrization")

    @property
    def v_range(self):
        raise NotImplementedError("a mesh surface has no parametrization")

    def evaluate(self, u, v):
        raise NotImplementedError("a mesh surface has no parametrization: give the toolpath as a CL file")

    def section_cross_range(self, feed_axis, max_tilt_rad, region_box):
        raise NotImplementedError("a mesh surface has no parametric raster: give the toolpath as a CL file")

    def section_interval(self, feed_axis, level, max_tilt_rad, region_box):
        raise NotImplementedError("a mesh surface has no parametric raster: give the toolpath as a CL file")

    def section_eval(self, feed_axis, level, s):
        raise NotImplementedError("a mesh surface has no parametric raster: give the toolpath as a CL file")
