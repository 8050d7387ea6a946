"""Exact convex decomposition of a closed triangle mesh, and point-in-solid tests.

Why: FCL's GJK/EPA gives the true signed distance (negative = minimum
translation distance, MTD) only between *convex* shapes; for a triangle mesh
(``BVHModel``) it returns -1 when the surfaces cross and says nothing when one
solid lies inside the other. A mesh body is therefore also split into convex
pieces whose union is the solid (:func:`convex_decomposition`), so that
:mod:`psk_verify.scene.penetration` can ask EPA for each piece.

Method: cut along reflex edges (Chazelle's "naive" decomposition, SIAM J.
Comput. 13 (1984) 488). A closed polyhedron is convex iff it has no reflex
edge (outward dihedral turn > the record's ``reflex_angle``). While a part has one, it is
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

from ..errors import ManifoldError, checked_manifold
from ..tolerances import DEFAULT_TOLERANCES

__all__ = ["ConvexDecomposition", "convex_decomposition", "winding_inside", "MAX_CONVEX_PARTS", "MAX_DECOMPOSE_FACES",
           "REFLEX_ANGLE"]

MAX_CONVEX_PARTS = 64
"""Most convex pieces one mesh is split into (each costs one EPA call per overlapping query)."""
MAX_DECOMPOSE_FACES = 5000
"""A non-convex mesh with more triangles is not decomposed (each cut re-reads the piece, so the
work grows with the triangles times the pieces: docs/decisions.md): its depth is then bounded by its hull,
the triangle test and a winding-number point test only (``exact = False``, no lower bound)."""
REFLEX_ANGLE = DEFAULT_TOLERANCES.reflex_angle
"""rad: the default record's ``reflex_angle`` (a smaller dihedral turn is flat). Documented value
only: :func:`convex_decomposition` takes the angle of the record it is given."""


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


def _to_manifold(V: np.ndarray, F: np.ndarray, what: str = "the mesh body's solid"):
    """The Manifold of a closed mesh, or :class:`~psk_verify.errors.ManifoldError` naming ``what``
    (manifold3d 4.x refuses a bad mesh in its constructor, 3.x by ``status()``; both raise here)."""
    import manifold3d as m3d

    try:  # float64 where manifold3d accepts it (4.x)
        mesh = m3d.Mesh64(vert_properties=np.ascontiguousarray(V, np.float64), tri_verts=np.ascontiguousarray(F, np.uint64))
    except Exception:  # 3.x: float32 vertices
        mesh = m3d.Mesh(vert_properties=np.ascontiguousarray(V, np.float32), tri_verts=np.ascontiguousarray(F, np.uint32))
    try:
        out = m3d.Manifold(mesh)
    except m3d.ManifoldError as exc:
        raise ManifoldError(what, str(exc)) from None
    return checked_manifold(out, what)


def _from_manifold(m) -> tuple[np.ndarray, np.ndarray]:
    mesh = m.to_mesh64() if hasattr(m, "to_mesh64") else m.to_mesh()
    return np.asarray(mesh.vert_properties, float)[:, :3], np.asarray(mesh.tri_verts, np.int64)


def _reflex_edges(V: np.ndarray, F: np.ndarray, reflex_angle: float):
    """Reflex edges of a closed, outward-wound mesh: endpoints (E, 2, 3), adjacent face normals (E, 2, 3)."""
    import trimesh

    t = trimesh.Trimesh(V, F, process=True)
    if len(t.face_adjacency) == 0:
        return np.zeros((0, 2, 3)), np.zeros((0, 2, 3)), t
    ang = t.face_adjacency_angles
    reflex = (~t.face_adjacency_convex) & (ang > reflex_angle)
    edges = t.vertices[t.face_adjacency_edges[reflex]]
    normals = t.face_normals[t.face_adjacency[reflex]]
    return edges, normals, t


def _cut_planes(edges: np.ndarray, normals: np.ndarray, scale: float, top: int = 4):
    """Cut planes (unit normal, offset) through reflex edges that validly split them, the ones
    that resolve the most reflex edges first (at most ``top``, each with a positive score)."""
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
    sgn = np.sign(N[np.arange(len(N)), np.abs(N).argmax(1)])
    N = N * sgn[:, None]
    off = off * sgn
    key = np.round(np.c_[N * 1e6, off / scale * 1e6])
    _, first = np.unique(key, axis=0, return_index=True)
    first = np.sort(first)
    if len(first) > 400:  # keep the work bounded on finely faceted meshes (axis planes come last)
        first = np.r_[first[:200], first[-200:]]
    N, off = N[first], off[first]
    tol = 1e-7 * scale
    on = (np.abs(N @ p0.T - off[:, None]) <= tol) & (np.abs(N @ p1.T - off[:, None]) <= tol)  # (C, E)
    ci, ei = np.nonzero(on)
    v = np.cross(e[ei], N[ci])  # the cut's trace in the edge's cross-section
    v /= np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-300)
    a = np.einsum("ij,ij->i", v, normals[ei, 0])
    b = np.einsum("ij,ij->i", v, normals[ei, 1])
    t = 1e-9
    valid = ((a >= -t) & (b >= -t)) | ((a <= t) & (b <= t))  # trace inside the exterior wedge's closure
    score = np.bincount(ci[valid], minlength=len(N))
    order = np.argsort(-score, kind="stable")[:top]
    return [(N[c], float(off[c])) for c in order if score[c] > 0]


def convex_decomposition(mesh, *, reflex_angle: float, max_parts: int = MAX_CONVEX_PARTS,
                         max_faces: int = MAX_DECOMPOSE_FACES) -> ConvexDecomposition:
    """Split a closed, outward-wound triangle mesh (``vertices``, ``faces``) into convex pieces.

    ``reflex_angle`` (rad): the tolerance record's ``reflex_angle``, the dihedral turn below
    which an edge counts as flat. See the module docstring for the method and what ``exact``
    promises.
    """
    V0 = np.asarray(mesh.vertices, float)
    F0 = np.asarray(mesh.faces, np.int64)
    hull_v, _, hull_vol = _hull(V0)
    scale = float(np.max(V0.max(0) - V0.min(0)))
    import trimesh

    volume = float(trimesh.Trimesh(V0, F0, process=False).volume)
    edges, normals, _ = _reflex_edges(V0, F0, reflex_angle)
    if not len(edges) and hull_vol - volume <= 1e-6 * hull_vol:  # convex (and in one piece)
        _, eq, _ = _hull(V0)
        return ConvexDecomposition((hull_v,), (eq,), hull_v, True)
    if len(F0) > max_faces:
        return ConvexDecomposition((), (), hull_v, False, f"{len(F0)} faces > {max_faces}: not decomposed (hull only)")
    try:
        solid = _to_manifold(V0, F0)
    except ManifoldError as exc:  # manifold3d refuses some meshes trimesh calls watertight: degrade, said in the note
        return ConvexDecomposition((), (), hull_v, False, f"manifold3d refuses the mesh ({exc.status}): hull only")
    if solid.is_empty():
        return ConvexDecomposition((), (), hull_v, False, "manifold3d reads the mesh as empty: hull only")
    queue = list(solid.decompose())
    parts, planes = [], []
    note = ""
    vol_sum = 0.0
    splits = 0
    while queue:
        m = queue.pop()
        V, F = _from_manifold(m)
        if len(F) < 4:
            continue
        edges, normals, _ = _reflex_edges(V, F, reflex_angle)
        if not len(edges):
            try:
                hv, eq, hvol = _hull(V)
            except Exception:  # scipy's QhullError: a flat sliver left by rounding
                note = "a piece is too thin for a hull (rounding sliver)"
                continue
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
        splits += 1
        for n, off in _cut_planes(edges, normals, scale):
            pos, neg = m.split_by_plane(tuple(n), off)
            if not (pos.is_empty() or neg.is_empty()):
                break
        else:
            note = "no cut plane through a reflex edge splits a piece"
            continue
        # a side may fall apart into several solids: each is its own part. Checked as the new
        # leaves they are, not as split results (status() on an intermediate boolean changes the
        # next one's triangles in manifold3d 4.0.0, docs/decisions.md); a split result in error
        # gives no component, which the volume sum below reports (exact = False)
        queue.extend(checked_manifold(c, "a convex piece split by a plane through a reflex edge")
                     for q in (pos, neg) for c in q.decompose() if c.volume() > 1e-12 * scale ** 3)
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
