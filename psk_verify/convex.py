"""Exact convex decomposition of a closed triangle mesh, and point-in-solid tests.

Why: FCL's GJK/EPA gives the true signed distance (negative = minimum
translation distance, MTD) only between *convex* shapes; for a triangle mesh
(``BVHModel``) it returns -1 when the surfaces cross and says nothing when one
solid lies inside the other. A mesh body is therefore also split into convex
pieces whose union is the solid (:func:`convex_decomposition`), so that
:mod:`psk_verify.penetration` can ask EPA for each piece.

Method: cut along reflex edges (Chazelle's "naive" decomposition, SIAM J.
Comput. 13 (1984) 488). A closed polyhedron is convex iff it has no reflex
edge (outward dihedral turn > :data:`REFLEX_ANGLE`). While a part has one, it is
split (manifold3d ``split_by_plane``, an exact boolean with a half-space) by a
plane through a reflex edge that divides its interior wedge into two convex
wedges; among such planes (the two adjacent face planes, and the axis-aligned
planes containing the edge) the one that resolves the most reflex edges at
once is taken, so a revolved profile's step (96 reflex edges on one circle) is
one cut, and a union of boxes is cut along its own faces. Every cut removes at
least one reflex edge and creates none (the new edges lie in the cut plane,
where the interior is the intersection of two half-spaces), so the process
ends; it stops at ``max_parts`` pieces.

The result is *exact* (``ConvexDecomposition.exact``) when every piece is convex
and their volumes add up to the mesh's (relative 1e-6): then the pieces
partition the solid, up to manifold3d's vertex rounding (float32 in manifold3d
3.x, about 1e-5 mm at 100 mm). When the cap is reached (a finely faceted
concave surface: every facet plane resolves few edges) the convex pieces found
so far are kept: each lies inside the solid (what a lower bound of the
penetration depth needs), but they no longer cover it (``exact = False``).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .tolerances import DEFAULT_TOLERANCES

__all__ = ["ConvexDecomposition", "convex_decomposition", "winding_inside", "MAX_CONVEX_PARTS", "REFLEX_ANGLE"]

MAX_CONVEX_PARTS = 64
"""Most convex pieces one mesh is split into (each costs one EPA call per overlapping query)."""
REFLEX_ANGLE = DEFAULT_TOLERANCES.reflex_angle  # rad: a smaller dihedral turn is flat


@dataclass(frozen=True)
class ConvexDecomposition:
    """Convex pieces of a closed mesh, in the mesh's coordinates.

    ``parts``: hull vertices of each piece; ``planes``: each piece's half-spaces
    ``(m, 4)`` rows ``(n, d)`` with ``n.x + d <= 0`` inside; ``hull``: vertices of
    the whole mesh's convex hull; ``exact``: the pieces partition the solid;
    ``note``: why not, when they do not.
    """

    parts: tuple[np.ndarray, ...]
    planes: tuple[np.ndarray, ...]
    hull: np.ndarray
    exact: bool
    note: str = ""

    @property
    def convex(self) -> bool:
        """The mesh itself is convex (one exact piece)."""
        return self.exact and len(self.parts) == 1

    def inside(self, p: np.ndarray, tol: float = 0.0) -> bool:
        """Whether point ``p`` (mesh coordinates) is in some piece (only meaningful when exact)."""
        p = np.asarray(p, float)
        for pl in self.planes:
            if np.all(pl[:, :3] @ p + pl[:, 3] <= tol):
                return True
        return False


def _hull(V: np.ndarray):
    from scipy.spatial import ConvexHull

    h = ConvexHull(V)
    return V[h.vertices], h.equations, float(h.volume)


def _to_manifold(V: np.ndarray, F: np.ndarray):
    import manifold3d as m3d

    try:  # float64 where manifold3d accepts it (4.x)
        return m3d.Manifold(m3d.Mesh64(vert_properties=np.ascontiguousarray(V, np.float64),
                                       tri_verts=np.ascontiguousarray(F, np.uint64)))
    except Exception:  # 3.x: float32 vertices
        return m3d.Manifold(m3d.Mesh(vert_properties=np.ascontiguousarray(V, np.float32),
                                     tri_verts=np.ascontiguousarray(F, np.uint32)))


def _from_manifold(m) -> tuple[np.ndarray, np.ndarray]:
    mesh = m.to_mesh64() if hasattr(m, "to_mesh64") else m.to_mesh()
    return np.asarray(mesh.vert_properties, float)[:, :3], np.asarray(mesh.tri_verts, np.int64)


def _reflex_edges(V: np.ndarray, F: np.ndarray):
    """Reflex edges of a closed, outward-wound mesh: endpoints (E, 2, 3), adjacent face normals (E, 2, 3)."""
    import trimesh

    t = trimesh.Trimesh(V, F, process=True)
    if len(t.face_adjacency) == 0:
        return np.zeros((0, 2, 3)), np.zeros((0, 2, 3)), t
    ang = t.face_adjacency_angles
    reflex = (~t.face_adjacency_convex) & (ang > REFLEX_ANGLE)
    edges = t.vertices[t.face_adjacency_edges[reflex]]
    normals = t.face_normals[t.face_adjacency[reflex]]
    return edges, normals, t


def _best_plane(edges: np.ndarray, normals: np.ndarray, scale: float):
    """The cut plane (unit normal, offset) through a reflex edge that validly splits the most reflex edges."""
    p0, p1 = edges[:, 0], edges[:, 1]
    e = p1 - p0
    e /= np.linalg.norm(e, axis=1, keepdims=True)
    cand_n = [normals[:, 0], normals[:, 1]]
    cand_p = [p0, p0]
    for k in range(3):  # axis planes containing the edge
        ok = np.abs(e[:, k]) < 1e-9
        n = np.zeros((int(ok.sum()), 3))
        n[:, k] = 1.0
        cand_n.append(n)
        cand_p.append(p0[ok])
    N = np.concatenate(cand_n)
    P = np.concatenate(cand_p)
    off = np.einsum("ij,ij->i", N, P)
    # dedupe (sign-normalised, rounded)
    sgn = np.where(np.abs(N).argmax(1)[:, None] == np.arange(3), N, 0).sum(1)
    N = N * np.sign(sgn)[:, None]
    off = off * np.sign(sgn)
    key = np.round(np.c_[N * 1e6, off / scale * 1e6])
    _, first = np.unique(key, axis=0, return_index=True)
    N, off = N[first], off[first]
    if len(N) > 400:  # keep the work bounded on finely faceted meshes
        N, off = N[:400], off[:400]
    tol = 1e-7 * scale
    on0 = np.abs(N @ p0.T - off[:, None]) <= tol  # (C, E)
    on1 = np.abs(N @ p1.T - off[:, None]) <= tol
    v = np.cross(e[None, :, :], N[:, None, :])  # (C, E, 3) the cut's trace in the edge's cross-section
    v /= np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-300)
    a = np.einsum("cek,ek->ce", v, normals[:, 0])
    b = np.einsum("cek,ek->ce", v, normals[:, 1])
    t = 1e-9
    valid = ((a >= -t) & (b >= -t)) | ((a <= t) & (b <= t))  # trace inside the exterior wedge's closure
    score = (on0 & on1 & valid).sum(axis=1)
    c = int(np.argmax(score))
    return N[c], float(off[c]), int(score[c])


def convex_decomposition(mesh, *, max_parts: int = MAX_CONVEX_PARTS) -> ConvexDecomposition:
    """Split a closed, outward-wound triangle mesh (``vertices``, ``faces``) into convex pieces.

    See the module docstring for the method and what ``exact`` promises.
    """
    V0 = np.asarray(mesh.vertices, float)
    F0 = np.asarray(mesh.faces, np.int64)
    hull_v, _, hull_vol = _hull(V0)
    scale = float(np.max(V0.max(0) - V0.min(0)))
    import trimesh

    volume = float(trimesh.Trimesh(V0, F0, process=False).volume)
    edges, normals, _ = _reflex_edges(V0, F0)
    if not len(edges):
        _, eq, _ = _hull(V0)
        return ConvexDecomposition((hull_v,), (eq,), hull_v, True)
    queue = list(_to_manifold(V0, F0).decompose())
    parts, planes = [], []
    note = ""
    vol_sum = 0.0
    splits = 0
    while queue:
        m = queue.pop()
        V, F = _from_manifold(m)
        if len(F) < 4:
            continue
        edges, normals, _ = _reflex_edges(V, F)
        if not len(edges):
            hv, eq, hvol = _hull(V)
            if hvol - float(m.volume()) > 1e-6 * hvol:  # no reflex edge yet not convex: not a single closed solid
                note = "a piece without reflex edges is not convex (open or self-touching piece)"
                continue
            parts.append(hv)
            planes.append(eq)
            vol_sum += float(m.volume())
            continue
        if len(parts) + len(queue) + 2 > max_parts or splits > 4 * max_parts:
            note = f"more than {max_parts} convex pieces needed: the pieces found lie inside the solid but do not cover it"
            continue  # drop this non-convex remainder (inscribed pieces stay valid lower-bound sets)
        n, off, score = _best_plane(edges, normals, scale)
        splits += 1
        if score == 0:
            note = "no valid cut plane found through a reflex edge"
            continue
        pos, neg = m.split_by_plane(tuple(n), off)
        if pos.is_empty() or neg.is_empty():
            note = "a cut through a reflex edge left one side empty (rounding)"
            continue
        # a side may fall apart into several solids: each is its own part
        queue.extend(c for q in (pos, neg) for c in q.decompose() if c.volume() > 1e-12 * scale ** 3)
    exact = not note and abs(vol_sum - volume) <= 1e-6 * max(volume, 1e-300)
    if not note and not exact:
        note = f"piece volumes {vol_sum:.9g} != mesh volume {volume:.9g} mm^3"
    return ConvexDecomposition(tuple(parts), tuple(planes), hull_v, exact, note)


def winding_inside(V: np.ndarray, F: np.ndarray, p: np.ndarray) -> bool:
    """Point ``p`` inside the closed mesh (V, F): generalised winding number > 1/2
    (Jacobson et al., SIGGRAPH 2013; the solid angle of each triangle by Van
    Oosterom and Strackee, IEEE TBME 30 (1983) 125)."""
    a = V[F[:, 0]] - p
    b = V[F[:, 1]] - p
    c = V[F[:, 2]] - p
    la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
    det = np.einsum("ij,ij->i", a, np.cross(b, c))
    den = la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la + np.einsum("ij,ij->i", c, a) * lb
    w = np.sum(2.0 * np.arctan2(det, den)) / (4.0 * np.pi)
    return bool(w > 0.5)
