"""Convex polytopes of the cutter, and the checked way the cut builds a Manifold from a mesh.

The manifold cut sweeps convex pieces: the ball as a geodesic polytope inscribed in it
(:func:`sphere_polytope`, chord error measured), the ball end with its flutes
(:func:`cutter_polytope`, :func:`flute_polytope`), and their hulls between two poses
(:func:`convex_hull`, by Qhull: manifold3d's own hull was wrong on these inputs). Inscribed
corners keep the faceting one-sided: excess, never gouge. :func:`manifold_from_mesh` is the
one constructor for a Manifold from arrays in the cut: it raises
:class:`~psk_verify.errors.ManifoldError` naming what was built instead of letting an empty or
inside-out Manifold vanish from a union (issue 12, plan §6).
"""
from __future__ import annotations
import math
import numpy as np
import manifold3d as m3d
from ..errors import ManifoldError, checked_manifold
from ..geometry.tool import Tool

__all__ = ['sphere_polytope', 'flute_polytope', 'manifold_from_mesh']


# ----------------------------------------------------------------------------- building, checked
def manifold_from_mesh(V: np.ndarray, F: np.ndarray, what: str, **runs) -> m3d.Manifold:
    """A Manifold from vertices ``V`` (n, 3) and triangles ``F`` (m, 3), or :class:`ManifoldError`
    naming ``what`` (every Manifold the cut builds from a mesh comes through here).

    Three ways a mesh can fail, all raised rather than passed on: manifold3d 4.x's constructor
    raises its own ``manifold3d.ManifoldError`` (not manifold, non-finite vertex, index out of
    bounds); 3.x returns an empty Manifold whose ``status()`` says why (it would vanish from a
    union); and an inside-out mesh (every face wound inward) is accepted by both with a
    *negative* volume, which as a union operand is no solid at all. ``runs``: ``run_index``,
    ``run_original_id`` as ``manifold3d.Mesh`` takes them (the worker results keep their ids).
    """
    try:
        out = m3d.Manifold(m3d.Mesh(vert_properties=np.ascontiguousarray(V, np.float32),
                                    tri_verts=np.ascontiguousarray(F, np.uint32), **runs))
    except m3d.ManifoldError as exc:  # manifold3d >= 4 checks in the constructor
        raise ManifoldError(what, str(exc)) from None
    checked_manifold(out, what)
    volume = float(out.volume())
    if volume < 0:
        raise ManifoldError(what, f"the mesh is wound inside out (volume {volume:.6g} mm^3)")
    return out


# ----------------------------------------------------------------------------- convex hulls
def convex_hull(points: np.ndarray) -> m3d.Manifold:
    """The convex hull of ``points`` (k, 3) as a Manifold, computed by Qhull (scipy).

    Not ``Manifold.hull_points``: on this project's inputs (manifold3d 3.5.5:
    points on a few spheres and circles, many nearly coplanar) its hull's
    volume was wrong for 15 of 500 sampled swept cutters of the 4k-step
    benchmark, by up to +13.5 mm^3 against an independent tetrahedralization
    (larger: not inside the swept volume, a cut would remove material the tool
    never reaches); this one matched all 500. Costs about 1.5 ms more per
    hull. (``scipy.spatial.ConvexHull.volume`` itself is unreliable on such
    inputs; the mesh built here is what gets checked.) Qhull's
    facets are oriented outward here from its facet normals; the vertices are
    the input points (rounded to float32 for manifold3d, 7.6e-6 mm at 100 mm).
    Flat input (no volume) gives the empty Manifold, on purpose and before anything is
    built (it sweeps nothing); a hull manifold3d refuses raises :class:`ManifoldError`.
    """
    from scipy.spatial import ConvexHull, QhullError

    q = np.asarray(points, float)
    try:
        h = ConvexHull(q)
    except QhullError:  # fewer than 4 points or all in a plane: no volume
        return m3d.Manifold()
    f = h.simplices
    nrm = np.cross(q[f[:, 1]] - q[f[:, 0]], q[f[:, 2]] - q[f[:, 0]])
    flip = np.einsum("ij,ij->i", nrm, h.equations[:, :3]) < 0
    f = np.where(flip[:, None], f[:, ::-1], f)
    lut = np.empty(len(q), np.uint32)
    lut[h.vertices] = np.arange(len(h.vertices), dtype=np.uint32)
    return manifold_from_mesh(q[h.vertices], lut[f], f"the convex hull of {len(q)} points")


# ----------------------------------------------------------------------------- sphere
_ICO_V = None


def _icosahedron():
    p = (1 + 5**0.5) / 2
    v = np.array([[-1, p, 0], [1, p, 0], [-1, -p, 0], [1, -p, 0], [0, -1, p], [0, 1, p], [0, -1, -p], [0, 1, -p],
                  [p, 0, -1], [p, 0, 1], [-p, 0, -1], [-p, 0, 1]], float)
    v /= np.linalg.norm(v, axis=1)[:, None]
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
                  [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
                  [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    return v, f


def _geodesic_unit(nu: int) -> np.ndarray:
    v, f = _icosahedron()
    i, j = np.meshgrid(np.arange(nu + 1), np.arange(nu + 1), indexing="ij")
    keep = i + j <= nu
    i, j = i[keep], j[keep]
    k = nu - i - j
    A, B, C = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    p = (i[None, :, None] * A[:, None] + j[None, :, None] * B[:, None] + k[None, :, None] * C[:, None]).reshape(-1, 3)
    p /= np.linalg.norm(p, axis=1)[:, None]
    p = np.unique(np.round(p, 10), axis=0)
    return p / np.linalg.norm(p, axis=1)[:, None]


def _chord_error(points: np.ndarray, radius: float) -> float:
    me = convex_hull(points).to_mesh()
    v = np.asarray(me.vert_properties, float)[:, :3]
    f = np.asarray(me.tri_verts)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n /= np.linalg.norm(n, axis=1)[:, None]
    return float(radius - np.min(np.abs(np.einsum("ij,ij->i", n, v[f[:, 0]]))))


def sphere_polytope(radius: float, chord_mm: float, max_frequency: int = 40) -> tuple[np.ndarray, float, int]:
    """Corners of a geodesic sphere of ``radius`` whose chord error is <= ``chord_mm``.

    Returns ``(points (V, 3), chord_error_mm, frequency)``. The chord error is the
    exact largest depth of a hull facet below the sphere (R minus the smallest
    facet-plane distance from the centre); about ``0.28 R / nu^2`` (R = 2.5:
    0.0196 mm at nu = 6 with 362 corners, 0.0148 mm at nu = 7 with 492).
    """
    R = float(radius)
    nu = max(1, int(math.floor(math.sqrt(0.28 * R / max(chord_mm, 1e-9)))) - 1)
    while True:
        pts = _geodesic_unit(nu) * R
        err = _chord_error(pts, R)
        if err <= chord_mm or nu >= max_frequency:
            return pts, err, nu
        nu += 1


def _cutter_support(n: np.ndarray, R: float, top: float) -> np.ndarray:
    """Support function of hull(ball(0, R), disk z = top of radius R) in unit directions n."""
    nxy = np.hypot(n[:, 0], n[:, 1])
    return np.where(n[:, 2] <= 0, R, np.maximum(R, top * n[:, 2] + R * nxy))


def cutter_polytope(tool: Tool, chord_mm: float) -> tuple[np.ndarray, float, int, float]:
    """Corners of the cutting part (ball + fluted cylinder) in the tool frame, inscribed.

    The lower half of a geodesic sphere of radius R (its upper half lies in the
    fluted cylinder) and rings of the cylinder ``r = R`` at ``z = 0 .. flute_length``,
    no two rings farther apart than the sphere's longest edge (so that clipping
    to the stock keeps every face that reaches it, :func:`manifold_cut`). Every
    corner lies on the true cutter, so the hull is inside it.

    Returns ``(points (V, 3) mm, chord_error_mm, frequency, edge_mm)``:
    chord error = the largest support-function gap over the hull's facet
    normals (exact for the sphere part), edge = the longest hull edge.
    """
    R = float(tool.radius)
    top = float(tool.flute_length)
    unit, _, nu = sphere_polytope(1.0, chord_mm / R)
    ball = unit[unit[:, 2] <= 1e-12] * R
    n_ring = max(8, int(math.ceil(math.pi / math.acos(max(-1.0, 1.0 - chord_mm / R)))))
    ang = np.linspace(0, 2 * np.pi, n_ring, endpoint=False)
    ring = np.c_[R * np.cos(ang), R * np.sin(ang)]
    me = convex_hull(unit * R).to_mesh()
    V = np.asarray(me.vert_properties, float)[:, :3]
    F = np.asarray(me.tri_verts)
    edge = float(np.max(np.linalg.norm(V[F] - V[np.roll(F, 1, axis=1)], axis=2)))
    levels = np.linspace(0.0, top, max(2, int(math.ceil(top / edge)) + 1))
    pts = np.concatenate([ball] + [np.c_[ring, np.full(n_ring, z)] for z in levels])
    me = convex_hull(pts).to_mesh()
    V = np.asarray(me.vert_properties, float)[:, :3]
    F = np.asarray(me.tri_verts)
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    area2 = np.linalg.norm(n, axis=1)
    keep = area2 > 1e-9 * R * R
    n = n[keep] / area2[keep, None]
    d = np.einsum("ij,ij->i", n, V[F[keep, 0]])
    err = float(np.max(_cutter_support(n, R, top) - d))
    return pts, err, nu, edge


def flute_polytope(tool: Tool, chord_mm: float) -> tuple[np.ndarray, float]:
    """Corners of the fluted cylinder (radius R, axial height 0 .. flute_length) in the tool frame.

    The ball's sweep is the tube (:mod:`psk_verify.cut.sweep`); the flutes' is the
    hull of this polytope at the two poses of a move, cut by a plane above the
    stock (:func:`flute_items`). Two rings of ``n`` corners on the cylinder
    (inscribed: chord error ``R (1 - cos(pi / n))``). Returns ``(points (2n, 3), chord_error_mm)``.
    """
    R = float(tool.radius)
    top = float(tool.flute_length)
    n = max(8, int(math.ceil(math.pi / math.acos(max(-1.0, 1.0 - chord_mm / R)))))
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    pts = np.concatenate([np.c_[R * np.cos(ang), R * np.sin(ang), np.full(n, z)] for z in (0.0, top)])
    return pts, R * (1.0 - math.cos(math.pi / n))
