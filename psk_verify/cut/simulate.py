"""Material removal with manifold3d, checked by a z-map; the entry point :func:`simulate_cut`.

Method (manifold, the primary one)
    The ball's sweep along the ball-centre path is a set of closed **tube**
    meshes (:mod:`psk_verify.cut.sweep`): rings of corners on the ball at every path
    sample, joined by triangle bands, capped by polygonal hemispheres; pieces
    split where a turn is too sharp for the chord budget or where a ring test
    cannot prove the piece free of self-intersection. Every corner lies on the
    true ball, so the tube is inside the true sweep: faceting leaves excess,
    never gouge; its **chord error** (how far inside the sweep the surface can
    lie) is measured from the built geometry. Straight runs of the path are
    merged where every merged sample lies within ``delta`` of the chord, with
    the radius shrunk by ``delta`` (one-sided again). The flutes' sweep over a
    move is the hull of the fluted cylinder at the two poses, cut by a plane
    above the stock under the flutes' reach; moves whose flutes stay above it
    add nothing. Tubes and flute hulls are unioned in path order in worker
    processes (both cores) and the stock minus those unions is one
    subtraction. Union and difference are order-independent set operations,
    so order and batching change the result only by floating-point rounding.
    The capsule form (hull of the two posed cutter polytopes per move,
    :func:`manifold_cut`) is kept as the reference the tubes are tested
    against; it costs ~5x more (neighbouring capsules overlap ~10-fold).

Method (z-map, the second one): :mod:`psk_verify.cut.zmap`.

Deviation and gouge attribution: :mod:`psk_verify.cut.deviation`.
"""
from __future__ import annotations

import math
import multiprocessing as mp
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import manifold3d as m3d

from .zmap import near_path_mask  # the fine z-map's nodes near the path (the other zmap names below)
from .deviation import (
    ZMAP_MAX_SLOPE_DEG,
    DeviationStats,
    cc_samples,
    estimate_region_margin,
    gentle_region_deviation,
    gouge_bounds,
    mesh_deviation,
    zmap_deviation,
)
from ..errors import InputError
from ..geometry.segments import clip_segments_to_box
from ..tolerances import DEFAULT_TOLERANCES, Tolerances
from ..geometry.tool import Tool
from ..geometry.rotations import minimal_rotation_from_z
from . import sweep
from ..parallel import for_blocks, forking_quietly, quiet_worker
from .zmap import RangeMax, ZMap, body_surface_points, capsule_bottom, dilated_max, posed_points, zmap_sampling_error

__all__ = [
    "Stock",
    "cut_region",
    "sphere_polytope",
    "ball_path",
    "merge_straight_runs",
    "flute_polytope",
    "flute_reach",
    "plane_clips",
    "flute_items",
    "SweepPlan",
    "start_sweep",
    "start_sweep_unions",
    "submit_flute_hulls",
    "manifold_cut",
    "start_capsule_unions",
    "finish_manifold_cut",
    "CutResult",
    "simulate_cut",
    "mesh_precision_mm",
    "excess_bounds",
    "refine_zmap_excess",
]


CLIP_GRID_MM = 0.25
"""Node spacing of the initial-stock map the flutes' clip planes are fitted to (``start_sweep``): half
the body map's. Its range-maximum table holds ~log2(nx) log2(ny) copies of the map (87 MB at 16k
steps; 0.125 mm would take 0.4 GB for clips ~0.1 mm lower)."""

# ----------------------------------------------------------------------------- stock
@dataclass(frozen=True)
class Stock:
    """The in-process stock before cutting (same fields as ``case.StockSpec``, which works too).

    ``allowance`` (mm, >= 0): the design solid grown by this distance (Minkowski
    sum with a ball). ``box``: ``[[x0, y0, z0], [x1, y1, z1]]`` in the workpiece
    frame P; when given, ``allowance`` is ignored.
    """

    allowance: float | None = 0.3
    box: np.ndarray | None = None


def _to_manifold(mesh) -> m3d.Manifold:
    """A manifold3d Manifold from a trimesh-like mesh (``vertices``, ``faces``) or a Manifold."""
    if isinstance(mesh, m3d.Manifold):
        return mesh
    v = np.ascontiguousarray(np.asarray(mesh.vertices, np.float32))
    f = np.ascontiguousarray(np.asarray(mesh.faces, np.uint32))
    out = m3d.Manifold(m3d.Mesh(vert_properties=v, tri_verts=f))
    if out.status() != m3d.Error.NoError:
        raise InputError("design surface", None, f"solid mesh is not a valid manifold ({out.status()})")
    return out


def _box_manifold(lo, hi) -> m3d.Manifold:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return m3d.Manifold.cube(list(hi - lo)).translate(list(lo))


def stock_manifold(stock: Stock, surface, chord_mm: float, region=None) -> m3d.Manifold:
    """The stock as a Manifold (ids: the stock keeps its own ``original_id``).

    ``region`` (optional ``(lo (3,), hi (3,))`` in P): build only the stock's part inside
    that box, for a cut whose removal stays inside it (:func:`cut_region`): the rest of the
    part costs work but changes no number of the cut. Allowance stock: the Minkowski
    sum ``S (+) B`` of the design solid ``S`` with the allowance polytope ``B`` (inside the
    ball of radius ``a``) is taken of ``S`` clipped to the region grown by ``a`` plus a
    margin, then clipped to the region: a point ``p`` of the region is ``s + b`` with
    ``|b| <= a``, so its ``s`` lies in the grown box, and ``((S ^ grown) (+) B) ^ region
    = (S (+) B) ^ region`` exactly (test_cut.py checks it against the whole-part sum).
    The cost is then proportional to the design triangles near the path, not to the
    part's (cap case: 0.33 s -> 0.02 s CPU, docs/decisions.md).
    """
    if stock.box is not None:
        lo, hi = np.asarray(stock.box, float)
        if region is not None:
            lo, hi = np.maximum(lo, region[0]), np.minimum(hi, region[1])
            if np.any(hi <= lo):
                return m3d.Manifold().as_original()
        return _box_manifold(lo, hi).as_original()
    solid = _to_manifold(surface.solid_mesh(chord_mm))
    a = float(stock.allowance or 0.0)
    if region is not None:
        grow = a + max(1.0, a)  # the margin keeps the clip faces' sums strictly outside the region
        solid = solid ^ _box_manifold(np.asarray(region[0], float) - grow, np.asarray(region[1], float) + grow)
    if a:
        pts, _, _ = sphere_polytope(a, max(chord_mm, 0.02 * a))
        solid = solid.minkowski_sum(convex_hull(pts))
    if region is not None:
        solid = solid ^ _box_manifold(region[0], region[1])
    return solid.as_original()


def cut_region(path_pts: np.ndarray, tool: Tool, surface, stock: Stock, margin: float = 1.0):
    """A box ``(lo, hi)`` in P holding everything the cut can remove: the ball path's plan
    extent widened by the flutes' reach ``R + flute_length`` (the fluted cylinder about an
    axis at any tilt) plus ``margin``, over the whole height of the stock. The tubes (the
    ball, ``R`` around the path) and the flute hulls (hulls of the fluted cylinder at two
    poses) lie inside it, so the stock outside it is never touched."""
    reach = float(tool.radius) + float(tool.flute_length) + float(margin)
    lo = np.r_[path_pts[:, :2].min(axis=0) - reach, -np.inf]
    hi = np.r_[path_pts[:, :2].max(axis=0) + reach, np.inf]
    if stock.box is not None:
        zb = np.asarray(stock.box, float)[:, 2]
    else:
        sb = np.asarray(surface.bounds(), float).reshape(2, 3)[:, 2]
        a = float(stock.allowance or 0.0)
        zb = np.array([sb[0] - a, sb[1] + a])
    lo[2], hi[2] = zb[0] - 1.0 - margin, zb[1] + 1.0 + margin
    return lo, hi


def stock_top(stock: Stock, surface, X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """Initial z-map heights: the stock's top above each (x, y), ``-inf`` where none.

    Box: its top face. Allowance: the point above the design surface at distance
    ``allowance`` from it, by Newton on the exact signed distance
    (``d(z) = a``, ``d'(z) = n_z``), started at ``height + a``. Nodes where the
    design surface has no height keep ``-inf`` (the ring of width ``a`` around
    the design footprint is left out: no toolpath reaches it in finishing).
    """
    if stock.box is not None:
        lo, hi = np.asarray(stock.box, float)
        inside = (X >= lo[0]) & (X <= hi[0]) & (Y >= lo[1]) & (Y <= hi[1])
        return np.where(inside, hi[2], -np.inf)
    a = float(stock.allowance or 0.0)
    h, valid = surface.height(X.ravel(), Y.ravel())
    h = np.asarray(h, float)
    valid = np.asarray(valid, bool)
    z = np.where(valid, h + a, np.nan)
    idx = np.nonzero(valid)[0]
    pts = np.c_[X.ravel()[idx], Y.ravel()[idx], z[idx]]
    act = np.arange(len(pts))
    for _ in range(30):
        d, _, n = surface.surface_signed_distance(pts[act])
        nz = np.maximum(np.asarray(n)[:, 2], 0.05)
        step = (np.asarray(d) - a) / nz
        pts[act, 2] -= step
        act = act[np.abs(step) > 1e-9]
        if not len(act):
            break
    z[idx] = pts[:, 2]
    return np.where(valid, z, -np.inf).reshape(X.shape)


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
    Flat input (no volume) gives the empty Manifold.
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
    return m3d.Manifold(m3d.Mesh(vert_properties=np.ascontiguousarray(q[h.vertices], np.float32),
                                 tri_verts=np.ascontiguousarray(lut[f])))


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


class _Moments:
    """Summed-area tables of a stock map's finite nodes (count, x, y, z and their products, in node
    units about the map's origin and mean height): least-squares planes over any node rectangle in O(1)."""

    def __init__(self, stock_map: ZMap):
        z = stock_map.z
        fin = np.isfinite(z)
        self.z0 = float(z[fin].mean()) if fin.any() else 0.0
        Y, X = np.indices(z.shape, dtype=float)
        W = fin.astype(float)
        Z = np.where(fin, z - self.z0, 0.0)
        self.t = {}
        for name, q in (("w", W), ("x", W * X), ("y", W * Y), ("xx", W * X * X), ("yy", W * Y * Y),
                        ("xy", W * X * Y), ("z", Z), ("xz", Z * X), ("yz", Z * Y)):
            t = np.zeros((z.shape[0] + 1, z.shape[1] + 1))
            t[1:, 1:] = q.cumsum(0).cumsum(1)
            self.t[name] = t

    def slopes(self, i0, i1, j0, j1) -> tuple[np.ndarray, np.ndarray]:
        """Least-squares ``dz/di, dz/dj`` (per node) over the inclusive node rectangles; 0 with < 3 nodes."""
        S = {k: t[j1 + 1, i1 + 1] - t[j0, i1 + 1] - t[j1 + 1, i0] + t[j0, i0] for k, t in self.t.items()}
        n = S["w"]
        with np.errstate(invalid="ignore", divide="ignore"):
            mx, my, mz = S["x"] / n, S["y"] / n, S["z"] / n
            sxx = S["xx"] - n * mx * mx
            syy = S["yy"] - n * my * my
            sxy = S["xy"] - n * mx * my
            sxz = S["xz"] - n * mx * mz
            syz = S["yz"] - n * my * mz
            det = sxx * syy - sxy * sxy
            good = (n >= 3) & (det > 1e-9 * np.maximum(sxx * syy, 1e-300))
            b = np.where(good, (sxz * syy - syz * sxy) / np.where(good, det, 1.0), 0.0)
            c = np.where(good, (syz * sxx - sxz * sxy) / np.where(good, det, 1.0), 0.0)
        return b, c


def _fit_planes(c0: np.ndarray, c1: np.ndarray, rho: np.ndarray, stock_map: ZMap, moments: _Moments,
                chunk: int = 64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares planes ``z = a + b x + c y`` over the stock map's nodes in each move's box widened
    by ``rho``, lifted to the highest node plus one cell times ``1 + |b| + |c|``: ``(b, c, a)``."""
    g = stock_map.g
    ny, nx = stock_map.z.shape
    lo = np.minimum(c0, c1)[:, :2] - rho[:, None]
    hi = np.maximum(c0, c1)[:, :2] + rho[:, None]
    i0 = np.clip(np.floor((lo[:, 0] - stock_map.x0) / g), 0, nx - 1).astype(int)
    i1 = np.clip(np.ceil((hi[:, 0] - stock_map.x0) / g), 0, nx - 1).astype(int)
    j0 = np.clip(np.floor((lo[:, 1] - stock_map.y0) / g), 0, ny - 1).astype(int)
    j1 = np.clip(np.ceil((hi[:, 1] - stock_map.y0) / g), 0, ny - 1).astype(int)
    outside = (hi[:, 0] < stock_map.x0) | (hi[:, 1] < stock_map.y0) | \
        (lo[:, 0] > stock_map.x0 + (nx - 1) * g) | (lo[:, 1] > stock_map.y0 + (ny - 1) * g)
    b, c = moments.slopes(i0, i1, j0, j1)
    b, c = b / g, c / g
    Zf = np.where(np.isfinite(stock_map.z), stock_map.z, -np.inf)
    n = len(c0)
    a = np.full(n, -np.inf)
    order = np.argsort((i1 - i0 + 1) * (j1 - j0 + 1), kind="stable")  # chunks of like windows: little padding
    starts = list(range(0, n, chunk))

    def chunks(k0: int, k1: int) -> None:  # each chunk writes its own moves: both cores
        for s0 in starts[k0:k1]:
            sl = order[s0:s0 + chunk]
            wx = int(np.max(i1[sl] - i0[sl])) + 1
            wy = int(np.max(j1[sl] - j0[sl])) + 1
            I = i0[sl, None] + np.arange(wx)
            J = j0[sl, None] + np.arange(wy)
            ok = (I[:, None, :] <= i1[sl, None, None]) & (J[:, :, None] <= j1[sl, None, None])
            z = Zf[np.minimum(J, ny - 1)[:, :, None], np.minimum(I, nx - 1)[:, None, :]]
            res = z - b[sl, None, None] * (stock_map.x0 + g * I[:, None, :]) \
                - c[sl, None, None] * (stock_map.y0 + g * J[:, :, None])
            a[sl] = np.max(np.where(ok, res, -np.inf), axis=(1, 2))

    for_blocks(chunks, len(starts), 4)
    a = np.where(outside, -np.inf, a + g * (1.0 + np.abs(b) + np.abs(c)))
    return b, c, a


def flute_reach(b, c, a, c0, c1, a0, a1, R: float, flute: float) -> np.ndarray:
    """Plan radius about each move's box (of its two CLs) that holds the part of its flute hull
    under the plane ``z - b x - c y <= a`` (per move; ``a = -inf``: none, radius ``R + E``).

    A hull point is ``X = Y + (1 - l)(d + e)``: Y in the pose-0 cylinder, d the
    move, ``|e| <= E = turn * hypot(flute, R)`` the axis turn's displacement, l in
    [0, 1] (likewise from pose 1 with ``-l (d + e)``). So X lies within
    ``R + |t_xy| h + E`` of the box, h the axial height of Y, and ``r(Y) <= r(X) +
    max(0, -m.d) + E |m|`` (residual r = m.x, m = (-b, -c, 1)); cylinder points at
    height h have ``r >= r(CL) + h m.t - R |m x t|``, which bounds h. Either
    pose's bound holds, so the smaller is taken.
    """
    turn = np.arccos(np.clip(np.einsum("ij,ij->i", a0, a1), -1, 1))
    E = turn * math.hypot(flute, R)
    m = np.c_[-b, -c, np.ones_like(b)]
    md = np.einsum("ij,ij->i", m, c1 - c0)
    em = E * np.linalg.norm(m, axis=1)
    out = np.full(len(b), np.inf)
    for cl, t, lift in ((c0, a0, np.maximum(0.0, -md)), (c1, a1, np.maximum(0.0, md))):
        mt = np.einsum("ij,ij->i", m, t)
        lat = np.linalg.norm(np.cross(m, t), axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            hk = np.where(mt > 1e-9, (a + lift + em - np.einsum("ij,ij->i", m, cl) + R * lat) / mt, flute)
        hk = np.clip(np.nan_to_num(hk, nan=flute, posinf=flute, neginf=0.0), 0.0, flute)
        out = np.minimum(out, R + np.hypot(t[:, 0], t[:, 1]) * hk)
    return out + E


def plane_clips(c0: np.ndarray, c1: np.ndarray, a0: np.ndarray, a1: np.ndarray, stock_map: ZMap,
                R: float, flute: float, rounds: int = 3,
                stock_max: RangeMax | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per move a plane ``z = a + b x + c y`` above the stock under the flutes' reach: ``(b, c, a)``.

    A plane fitted over a plan rectangle (the move's box widened by ``rho``;
    :func:`_fit_planes`: least-squares slope of the stock map's nodes, lifted
    to the highest node plus one cell times ``1 + |b| + |c|`` for what lies
    between nodes, ``-inf`` where no stock is under it) bounds the stock in
    that rectangle; it is valid for the move when the rectangle holds every
    point of the move's flute hull that can be in the stock. The whole reach
    (``R + |t_xy| flute + turn * lever``) does; so does the reach
    (:func:`flute_reach`) of the hull's part under the highest stock in a valid
    rectangle (three range-maximum rounds), and the reach of its part under a
    plane fitted over a valid rectangle (up to ``rounds`` refits, for the moves
    whose flutes still reach under their plane). The stock map (initial stock)
    bounds the in-process stock from above. A first version fitted over the
    flutes' ball-level footprint and checked only that the hull's part under
    the plane stayed there: a pillar of stock just outside rose above that
    plane into the flutes (test). Measured: a level clip at the highest stock
    kept flute corners on 64 % of the 4k-step benchmark's moves, one plane over
    the whole reach kept 3,497 flute hulls at 16k steps (the slope at the
    midpoint alone: 5k, it has no neighbours at an allowance stock's rim);
    these planes: 0 and 787. ``stock_max``: the map's :class:`RangeMax`, if the
    caller has one.
    """
    s = np.maximum(np.hypot(a0[:, 0], a0[:, 1]), np.hypot(a1[:, 0], a1[:, 1]))
    turn = np.arccos(np.clip(np.einsum("ij,ij->i", a0, a1), -1, 1))
    E = turn * math.hypot(flute, R)  # the turn moves a cylinder point by at most this

    m_of = lambda b, c: np.c_[-b, -c, np.ones_like(b)]  # noqa: E731

    def lowest(b, c, sel):
        """Lowest residual ``z - b x - c y`` of the true fluted cylinder over both poses of the moves ``sel``."""
        m = m_of(b, c)
        low = np.full(len(b), np.inf)
        for cl, t in ((c0[sel], a0[sel]), (c1[sel], a1[sel])):
            mt = np.einsum("ij,ij->i", m, t)
            low = np.minimum(low, np.einsum("ij,ij->i", m, cl) + np.minimum(0.0, flute * mt)
                             - R * np.linalg.norm(np.cross(m, t), axis=1))
        return low

    def reach(b, c, a, sel):
        return flute_reach(b, c, a, c0[sel], c1[sel], a0[sel], a1[sel], R, flute)

    # a window is valid when it holds every hull point that can be in the stock. The whole reach
    # is; so is the reach under the highest stock in a valid window (the level rounds, O(1) each
    # with the range maximum), and the reach under a plane fitted over a valid window (the rounds)
    n = len(c0)
    idx = np.arange(n)
    zero = np.zeros(n)
    rho = R + s * flute + E
    top = RangeMax(stock_map) if stock_max is None else stock_max
    lo = np.minimum(c0, c1)[:, :2]
    hi = np.maximum(c0, c1)[:, :2]
    for _ in range(3):
        level = top.query(lo - rho[:, None], hi + rho[:, None]) + stock_map.g
        rho = np.minimum(rho, np.where(np.isfinite(level), reach(zero, zero, level, idx), rho))
    mom = _Moments(stock_map)
    b, c, a = _fit_planes(c0, c1, rho, stock_map, mom)
    for _ in range(rounds):
        # only moves whose flutes reach under their plane are worth a tighter one
        sel = np.flatnonzero(np.isfinite(a))
        sel = sel[lowest(b[sel], c[sel], sel) <= a[sel]]
        if not len(sel):
            break
        rho_k = np.minimum(reach(b[sel], c[sel], a[sel], sel), rho[sel])
        b[sel], c[sel], a[sel] = _fit_planes(c0[sel], c1[sel], rho_k, stock_map, mom)
        rho[sel] = rho_k
    return b, c, a


# ----------------------------------------------------------------------------- path
def ball_path(motion, chord_mm: float, max_sub: int = 64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Samples of the ball-centre path in P, their tool axes, and the step owning each segment.

    Step poses, plus interior samples of every move whose path bends (``"legs"``
    interpolation): a move whose midpoint lies ``e`` off its chord gets
    ``ceil(sqrt(4 e / chord_mm))`` pieces (a sagitta shrinks as 1/n^2), so the
    polyline is within about ``chord_mm / 4`` of the path. Linear moves (``"pose"``)
    are exact with one piece.

    Returns ``points (M, 3)``, ``axes (M, 3)`` and ``owner (M - 1,)``: segment k
    (points k..k+1) is part of the move into step ``owner[k]``. A single pose is
    returned twice, a move of length zero owned by step 0 (so both methods cut
    the tool there).
    """
    cl = np.asarray(motion.steps.cl_workpiece, float)
    ax = np.asarray(motion.steps.axis, float)
    N = len(cl)
    if N == 1:  # one pose: a move of length zero into step 0, so that it cuts like any other
        return np.repeat(cl, 2, axis=0), np.repeat(ax, 2, axis=0), np.zeros(1, int)
    if N < 1:
        return cl.copy(), ax.copy(), np.zeros(0, int)
    steps = np.arange(1, N)
    mid = motion.between(steps, np.full(N - 1, 0.5)).cl_workpiece
    e = np.linalg.norm(mid - 0.5 * (cl[:-1] + cl[1:]), axis=1)
    nsub = np.clip(np.ceil(np.sqrt(4 * e / max(chord_mm, 1e-12))), 1, max_sub).astype(int)
    if np.all(nsub == 1):
        return cl.copy(), ax.copy(), steps.copy()
    own = np.repeat(steps, nsub - 1)
    frac = np.concatenate([np.arange(1, n) / n for n in nsub])
    inner = motion.between(own, frac)
    pts = np.empty((1 + nsub.sum(), 3))
    axes = np.empty_like(pts)
    pos = np.cumsum(nsub)  # where each step lands (step n at pos[n-1])
    is_step = np.zeros(len(pts), bool)
    is_step[0] = True
    is_step[pos] = True
    pts[0], axes[0] = cl[0], ax[0]
    pts[pos], axes[pos] = cl[1:], ax[1:]
    pts[~is_step], axes[~is_step] = inner.cl_workpiece, inner.axis
    return pts, axes, np.repeat(steps, nsub)


def merge_straight_runs(points: np.ndarray, delta: float, axes: np.ndarray | None = None,
                        lever: float | np.ndarray = 0.0, max_run: int = 64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge consecutive path segments into chords where every sample lies within ``delta``.

    Returns ``(i0 (K,), i1 (K,), shrink (K,))``: capsule k is the chord from
    sample ``i0[k]`` to ``i1[k]`` with the cutter shrunk by ``shrink[k]``, the
    largest distance of a merged sample from its chord plus ``lever`` times the
    largest angle (rad) between the run's tool axes and its end axes (so that
    a cutter point ``lever`` mm from the ball centre moves by at most that much; the
    ball itself does not change under a turn about its centre, so ``lever`` is
    the distance from the centre of the farthest flute point that can reach the
    stock, ``hypot(axial height, R)``, a scalar or one value per sample, the run
    using its largest): each
    merged capsule lies inside the union of the capsules it replaces, to first
    order in the axis change. ``delta = 0`` merges exactly straight, constant-axis runs.
    """
    P = np.asarray(points, float)
    A = None if axes is None else np.asarray(axes, float)
    M = len(P)
    if M < 2:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0)

    lev = np.broadcast_to(np.asarray(lever, float), (M,))

    def dev(i, j):
        d = _max_chord_dev(P, i, j)
        lv = float(lev[i:j + 1].max())
        if A is not None and lv > 0:
            ca = np.clip(A[i:j + 1] @ A[i], -1, 1).min()
            cb = np.clip(A[i:j + 1] @ A[j], -1, 1).min()
            d += lv * float(np.arccos(min(ca, cb)))
        return d

    # span 2 for every start at once: where even that fails, the run is the single segment
    no2 = np.ones(M, bool)
    if M >= 3:
        a, q, b = P[:-2], P[1:-1], P[2:]
        d = b - a
        dd = np.einsum("ij,ij->i", d, d)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.clip(np.einsum("ij,ij->i", q - a, d) / dd, 0, 1)
        d2 = np.where(dd > 0, np.linalg.norm(q - (a + t[:, None] * d), axis=1), np.linalg.norm(q - a, axis=1))
        if A is not None:
            lv = np.maximum.reduce([lev[:-2], lev[1:-1], lev[2:]])
            ca = np.minimum(np.einsum("ij,ij->i", A[1:-1], A[:-2]), np.einsum("ij,ij->i", A[2:], A[:-2]))
            cb = np.minimum(np.einsum("ij,ij->i", A[:-2], A[2:]), np.einsum("ij,ij->i", A[1:-1], A[2:]))
            d2 = d2 + np.where(lv > 0, lv * np.arccos(np.clip(np.minimum(ca, cb), -1, 1)), 0.0)
        no2[:-2] = d2 > delta * (1 + 1e-9) + 1e-15
    starts, ends, shr = [], [], []
    i = 0
    while i < M - 1:
        if no2[i]:
            starts.append(i)
            ends.append(i + 1)
            shr.append(0.0)
            i += 1
            continue
        best, best_dev = i + 1, 0.0
        span = 2
        lo_ok = i + 1
        while span <= max_run and i + span < M:
            j = i + span
            dj = dev(i, j)
            if dj <= delta:
                best, best_dev, lo_ok = j, dj, j
                span *= 2
            else:
                hi = j
                while hi - lo_ok > 1:
                    mid = (lo_ok + hi) // 2
                    dm = dev(i, mid)
                    if dm <= delta:
                        lo_ok, best, best_dev = mid, mid, dm
                    else:
                        hi = mid
                break
        starts.append(i)
        ends.append(best)
        shr.append(best_dev)
        i = best
    return np.asarray(starts), np.asarray(ends), np.asarray(shr)


def flute_lever(centres: np.ndarray, axes: np.ndarray, top: np.ndarray, R: float, flute_length: float) -> np.ndarray:
    """Distance from the ball centre of the farthest flute point that can reach below ``top`` (M,).

    A flute point at axial height h (0..flute_length) lies up to R off the axis,
    so its lowest is at ``z + h t_z - R sin(tilt)``: it can reach height ``top``
    only if ``h <= (top - z + R sin(tilt)) / t_z``; it is ``hypot(h, R)`` from the
    centre, which bounds how far a turn of the axis by phi moves it (phi times
    that). 0 where no flute point reaches (the ball does not change under a turn
    about its centre). An earlier form used the vertical gap ``top - z`` as the
    lever, short by the tilt term, the 1/t_z and the radius (test).
    """
    A = np.asarray(axes, float)
    sin_tilt = np.hypot(A[:, 0], A[:, 1])
    t_z = np.maximum(A[:, 2], 1e-6)
    h = np.clip((np.asarray(top, float) - np.asarray(centres, float)[:, 2] + R * sin_tilt) / t_z, 0.0, flute_length)
    reach = np.asarray(top, float) - np.asarray(centres, float)[:, 2] + R * sin_tilt > 0.0
    return np.where(reach, np.hypot(h, R), 0.0)


def _max_chord_dev(P: np.ndarray, i: int, j: int) -> float:
    a, b = P[i], P[j]
    q = P[i + 1 : j]
    d = b - a
    dd = float(d @ d)
    if dd == 0:
        return float(np.max(np.linalg.norm(q - a, axis=1), initial=0.0))
    t = np.clip((q - a) @ d / dd, 0, 1)
    # distance of each sample to the chord, and (for a monotone chord) the chord to the path:
    dev = float(np.max(np.linalg.norm(q - (a + t[:, None] * d), axis=1), initial=0.0))
    if np.any(np.diff(np.r_[0.0, t, 1.0]) < 0):  # the path turns back along the chord: do not merge
        return math.inf
    return dev


# ----------------------------------------------------------------------------- manifold cut
def _arrays(man: m3d.Manifold) -> dict:
    """Plain (picklable) arrays of a Manifold, with its runs of original ids.

    float32 (manifold3d 3.5's ``Mesh64`` constructor rejects every array we give
    it), owning copies (its constructor rejects numpy views): a coordinate
    of 100 mm is kept to 7.6e-6 mm.
    """
    me = man.to_mesh()
    return {
        "v": np.array(np.asarray(me.vert_properties, np.float32)[:, :3], order="C", copy=True),
        "f": np.array(me.tri_verts, np.uint32, order="C", copy=True),
        "run_index": np.array(me.run_index, np.uint32, order="C", copy=True),
        "run_id": np.array(me.run_original_id, np.uint32, order="C", copy=True),
    }


def _from_arrays(a: dict) -> m3d.Manifold:
    return m3d.Manifold(m3d.Mesh(vert_properties=a["v"], tri_verts=a["f"], run_index=a["run_index"],
                                   run_original_id=a["run_id"]))


FLOAT32_UNIT_ROUNDOFF = 2.0**-24
"""Relative rounding error of one float32 coordinate (half an ulp): manifold3d's ``Mesh``
carries float32 vertices, and every mesh handed to or taken from it here is one."""


def mesh_precision_mm(man: m3d.Manifold, booleans: int = 1, roundings: int = 1) -> float:
    """How far manifold3d's own arithmetic may have moved a surface of ``man`` (mm).

    Two sources, both from the library, neither from our faceting:

    * **epsilon** of each boolean: Manifold treats features within epsilon as
      coincident and collapses edges whose removal moves the surface by less
      (its results are epsilon-valid). manifold3d >= 4 derives it from the
      operand's immediate bounding box, ``get_precision()`` (relative: float
      epsilon for a Manifold made from a float32 ``Mesh``) times the box's scale
      (largest absolute coordinate); 3.x kept an absolute ``get_tolerance()``
      with a history (manifold PR #1836 removed it). ``booleans``: how many
      booleans a surface went through (a tree union's depth plus the subtraction).
    * **float32 storage**: each round trip through a float32 ``Mesh`` rounds
      every coordinate by at most ``FLOAT32_UNIT_ROUNDOFF`` times its size, a
      point by ``sqrt(3)`` times that. ``roundings``: how many round trips.

    At 16 mm both are ~2e-6 mm: far below the chord budget, but a test
    that bounds a manifold number by an analytic one must allow for them.
    """
    if man.is_empty():
        return 0.0
    scale = float(np.max(np.abs(np.asarray(man.bounding_box(), float))))
    if hasattr(man, "get_precision"):  # manifold3d >= 4: relative precision
        eps = float(man.get_precision()) * scale
    else:  # manifold3d 3.x: absolute tolerance
        eps = float(man.get_tolerance())
    return booleans * eps + roundings * math.sqrt(3.0) * FLOAT32_UNIT_ROUNDOFF * scale


def _rotations(axes: np.ndarray) -> np.ndarray:
    """Minimal rotations e_z -> axis; the antipodal axis (never cut: `unreachable`) gets a half turn about x."""
    M = minimal_rotation_from_z(axes)
    bad = ~np.isfinite(M).all(axis=(1, 2))
    M[bad] = np.diag([1.0, -1.0, -1.0])
    return M


class _TreeUnion:
    """Union of manifolds pushed in path order, merged as a balanced binary tree.

    A stack of partial unions by level, as in a bottom-up merge sort:
    neighbours along the path, which overlap, meet first, every level is
    evaluated so the lazy tree stays small, and only O(log n) partial unions
    are alive at once. Measured on the 4k-step benchmark (capsules): 15-20 %
    less CPU than unioning batches of 128 and then all batch unions at once.
    """

    def __init__(self, batch: int = 1):
        self.batch = batch
        self.pending: list[m3d.Manifold] = []
        self.stack: list[tuple[int, m3d.Manifold]] = []

    def _push(self, u: m3d.Manifold, level: int = 0) -> None:
        while self.stack and self.stack[-1][0] == level:
            u = self.stack.pop()[1] + u
            u.num_tri()
            level += 1
        self.stack.append((level, u))

    def add(self, m: m3d.Manifold) -> None:
        if m.is_empty():
            return
        self.pending.append(m)
        if len(self.pending) >= self.batch:
            self.flush()

    def flush(self) -> None:
        if self.pending:
            u = m3d.Manifold.batch_boolean(self.pending, m3d.OpType.Add) if len(self.pending) > 1 else self.pending[0]
            u.num_tri()
            self._push(u)
            self.pending = []

    def result(self) -> m3d.Manifold | None:
        self.flush()
        if not self.stack:
            return None
        U = self.stack.pop()[1]
        while self.stack:
            U = self.stack.pop()[1] + U
            U.num_tri()
        return U


def _union_out(U: m3d.Manifold | None, skipped: int, t0: float) -> dict:
    if U is None:
        return {"empty": True, "skipped": skipped, "seconds": time.perf_counter() - t0, **_process_peak()}
    out = _arrays(U)
    out.update(empty=False, skipped=skipped, seconds=time.perf_counter() - t0, **_process_peak())
    return out


def _union_capsules(args) -> dict:
    """Worker: the union of the swept cutters ``k`` (hull of the two posed, clipped cutters), as arrays.

    The reference sweep (:func:`manifold_cut`). Cutter corners above
    ``clip_z[k]`` are dropped (the stock never reaches there). Consecutive
    capsules are unioned ``batch`` at a time, then as a tree (:class:`_TreeUnion`).
    """
    c0, c1, a0, a1, scale, clip_z, cutter, batch = args
    t0 = time.perf_counter()
    skipped = 0
    tree = _TreeUnion(batch)
    block = 256  # capsules posed at once (vectorized), then hulled one by one
    for s in range(0, len(c0), block):
        sl = slice(s, min(s + block, len(c0)))
        Q = np.concatenate([_posed(c0[sl], a0[sl], scale[sl], cutter), _posed(c1[sl], a1[sl], scale[sl], cutter)], axis=1)
        for k in range(len(Q)):
            q = Q[k][Q[k, :, 2] <= clip_z[s + k]]
            if len(q) < 4:
                skipped += 1
                continue
            tree.add(convex_hull(q))
    return _union_out(tree.result(), skipped, t0)


def _posed(c: np.ndarray, axes: np.ndarray, scale: np.ndarray, corners: np.ndarray) -> np.ndarray:
    """Corners (V, 3) in the tool frame posed at centres ``c`` (k, 3) with ``axes`` (k, 3), scaled: (k, V, 3)."""
    return c[:, None, :] + scale[:, None, None] * (corners @ np.swapaxes(_rotations(axes), 1, 2))


def _union_sweep(args) -> dict:
    """Worker: the union of the ball's tube pieces and the flutes' swept hulls, in path order, as arrays.

    ``items``: ``("tube", (Q, start_cap))`` (polyline, :func:`psk_verify.cut.sweep.tube_mesh` with
    ``spec``) or ``("hull", (corners, normal, offset))`` (convex hull of posed
    corners cut to ``normal . x <= offset``, :func:`flute_items`).
    """
    items, spec, batch = args
    t0 = time.perf_counter()
    tree = _TreeUnion(batch)
    err = 0.0
    for kind, data in items:
        if kind == "tube":
            Q, start_cap = data
            V, F = sweep.tube_mesh(Q, spec, start_cap)
            err = max(err, sweep.tube_error(Q, V, spec))
            tree.add(m3d.Manifold(m3d.Mesh(vert_properties=np.ascontiguousarray(V, np.float32),
                                           tri_verts=np.ascontiguousarray(F, np.uint32))))
        else:
            corners, normal, offset = data
            # manifold3d keeps the side where normal . x >= offset
            tree.add(convex_hull(corners).trim_by_plane(list(-normal), -offset))
    out = _union_out(tree.result(), 0, t0)
    out["tube_error"] = err
    return out


def _process_peak() -> dict:
    """This process's id and peak resident set (MB, Linux ``ru_maxrss`` is in KiB)."""
    import os
    import resource

    return {"pid": os.getpid(), "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


@dataclass(frozen=True)
class ManifoldCut:
    """Result of :func:`manifold_cut`."""

    manifold: m3d.Manifold
    vertices: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3)
    cut_face: np.ndarray  # (F,) bool: the face was made by the tool
    volume_before: float
    volume_after: float
    n_pieces: int  # swept pieces unioned: capsules, or tube pieces and flute hulls
    workers: int
    skipped: int  # capsules that reach no stock
    seconds: float
    worker_peak_rss_mb: tuple[float, ...] = ()  # per worker process (empty when run in-process)
    tube_error_mm: float = 0.0  # the tubes' chord error (psk_verify.cut.sweep.tube_error), 0 for capsules


class _UnionJob:
    """Unions under way: in worker processes, or done in-process (one worker).

    More runs can be handed over with :meth:`submit` until :meth:`result`
    collects every run's output, in submission order.
    """

    def __init__(self, jobs: list, workers: int, fn=None):
        self.fn = _union_capsules if fn is None else fn
        self.t0 = time.perf_counter()
        self.pool = None
        self.pending: list = []
        self.outs: list[dict] | None = None
        self.done: list[dict] = []
        self.workers = workers
        if workers > 1 and len(jobs) > 1:
            # forked now, while the parent is small: a worker's resident set is its own work
            with forking_quietly():  # workers end quietly on Ctrl-C / SIGTERM (issue 18)
                self.pool = mp.get_context("fork").Pool(workers, initializer=quiet_worker)
        self.submit(jobs)

    def submit(self, jobs: list) -> None:
        if self.pool is not None:
            self.pending.append(self.pool.map_async(self.fn, jobs, chunksize=1))
        else:
            self.done += [self.fn(j) for j in jobs]

    def result(self) -> list[dict]:
        if self.outs is None:
            if self.pool is None:
                self.outs = self.done
            else:
                try:
                    self.outs = [o for p in self.pending for o in p.get()]
                    self.pool.close()
                except BaseException:
                    self.pool.terminate()
                    raise
                finally:
                    self.pool.join()
        return self.outs

    def abort(self) -> None:
        """Stop the workers (the caller failed before collecting)."""
        if self.pool is not None and self.outs is None:
            self.pool.terminate()
            self.pool.join()


def flute_items(c0, c1, a0, a1, scale, planes, corners: np.ndarray,
                chunk: int = 256) -> tuple[list[int], list[tuple[np.ndarray, np.ndarray, float]]]:
    """The flutes' swept hulls that reach under their clip planes: ``(move indices, items)``.

    An item ``(corners, normal, offset)``: the hull of both poses' corners
    (scaled about CL by ``scale``), cut to the half-space ``normal . x <=
    offset``, the move's plane ``z - b x - c y <= a`` (:func:`plane_clips`) that
    holds all the stock under the flutes' reach: the cut keeps exactly the part
    of the hull that can meet stock. A move whose corners all lie above its
    plane has a hull above it (convex) and is left out. (Dropping corners
    before the hull instead, as a level clip does, is not exact: the hull of
    two turned poses has long diagonal edges without corners along them, and a
    test found such hulls short of the stock by up to 5 um.)
    """
    b, c, a = planes
    moves, items = [], []
    s = np.sqrt(1.0 + b * b + c * c)
    for s0 in range(0, len(c0), chunk):
        sl = slice(s0, min(s0 + chunk, len(c0)))
        live = np.flatnonzero(np.isfinite(a[sl])) + s0
        if not len(live):
            continue
        Q = np.concatenate([_posed(c0[live], a0[live], scale[live], corners),
                            _posed(c1[live], a1[live], scale[live], corners)], axis=1)
        h = Q[:, :, 2] - b[live, None] * Q[:, :, 0] - c[live, None] * Q[:, :, 1]
        for k in np.flatnonzero(h.min(axis=1) <= a[live]):
            m = int(live[k])
            moves.append(m)
            items.append((Q[k], np.array([-b[m], -c[m], 1.0]) / s[m], float(a[m] / s[m])))
    return moves, items


def _sweep_runs(items: list, spec, n_jobs: int, batch: int) -> list:
    """``items`` ``(path position, item, triangles)`` sorted along the path, cut into ``n_jobs``
    contiguous runs of about equal triangle counts: the worker arguments of :func:`_union_sweep`."""
    items = sorted(items, key=lambda it: it[0])
    if not items:
        return []
    weight = np.cumsum([it[2] for it in items])
    cuts = np.searchsorted(weight, np.linspace(0, weight[-1], n_jobs + 1)[1:-1]) if n_jobs > 1 else []
    bounds = [0] + [int(x) + 1 for x in cuts] + [len(items)]
    return [([it[1] for it in items[a:b]], spec, batch) for a, b in zip(bounds[:-1], bounds[1:]) if b > a]


def start_sweep_unions(ball_pts: np.ndarray, pieces: list[tuple[int, int]], spec, ball_pos: np.ndarray,
                       flute_pos: list[int] = (), flute_hulls: list = (), *, workers: int | None = None,
                       batch: int = 4, jobs_per_worker: int = 2, min_parallel: int = 50_000) -> _UnionJob:
    """Start the union of the ball's tube pieces (and flute hulls) in worker processes and return at once.

    ``pieces``: ``(first, last)`` into ``ball_pts`` (:func:`psk_verify.cut.sweep.split_pieces`),
    ``ball_pos``: each ball point's index on the path. The tubes are split
    into ``workers * jobs_per_worker`` contiguous runs of about equal triangle
    counts (with at least ``min_parallel`` triangles in all; else one run, here).
    Flute hulls (:func:`flute_items`) given here or later to
    :func:`submit_flute_hulls` are unioned in runs of their own. Union is
    commutative and associative: the split changes only rounding.
    """
    # a piece that starts where the previous one ended closes with a flat ring (tube_mesh)
    items = [(int(ball_pos[s]), ("tube", (ball_pts[s:e + 1], k == 0 or pieces[k - 1][1] != s)),
              2 * spec.sides * (e - s + 2 * spec.cap_steps)) for k, (s, e) in enumerate(pieces)]
    total = sum(it[2] for it in items)
    if workers is None:
        workers = max(1, min(mp.cpu_count(), 8))
    if total < min_parallel:
        workers = 1
    job = _UnionJob(_sweep_runs(items, spec, 1 if workers == 1 else workers * jobs_per_worker, batch), workers,
                    _union_sweep)
    job.n_pieces = len(items)
    job.sweep_args = (spec, batch, jobs_per_worker)
    submit_flute_hulls(job, flute_pos, flute_hulls)
    return job


def submit_flute_hulls(job: _UnionJob, flute_pos, flute_hulls) -> None:
    """Hand the flutes' hulls (:func:`flute_items`; ``flute_pos``: their path positions) to ``job``."""
    if not len(flute_hulls):
        return
    spec, batch, per = job.sweep_args
    items = [(int(p), ("hull", q), 2 * len(q[0])) for p, q in zip(flute_pos, flute_hulls)]
    n_jobs = 1 if job.pool is None or len(items) < 64 else job.workers * per
    job.submit(_sweep_runs(items, spec, n_jobs, batch))
    job.n_pieces += len(items)


def start_capsule_unions(c0: np.ndarray, c1: np.ndarray, cutter: np.ndarray, *,
                         axes0: np.ndarray | None = None, axes1: np.ndarray | None = None,
                         scale: np.ndarray | None = None, clip_z: np.ndarray | None = None,
                         workers: int | None = None, batch: int = 4, min_parallel: int = 200,
                         jobs_per_worker: int = 2) -> _UnionJob:
    """Start the unions of :func:`manifold_cut` (arguments as there) and return at once.

    With more than one worker and at least ``min_parallel`` capsules, the
    capsules are split into ``workers * jobs_per_worker`` contiguous runs
    handed to a pool of forked processes (several runs per worker even out
    their loads); the caller keeps its core busy meanwhile (``simulate_cut``
    runs the z-map there) and collects with :func:`finish_manifold_cut`.
    """
    c0 = np.asarray(c0, float)
    c1 = np.asarray(c1, float)
    K = len(c0)
    ez = np.tile([0.0, 0.0, 1.0], (K, 1))
    a0 = ez if axes0 is None else np.asarray(axes0, float)
    a1 = ez if axes1 is None else np.asarray(axes1, float)
    sc = np.ones(K) if scale is None else np.asarray(scale, float)
    cz = np.full(K, np.inf) if clip_z is None else np.asarray(clip_z, float)
    if workers is None:
        workers = max(1, min(mp.cpu_count(), 8))
    if K < min_parallel:
        workers = 1
    n_jobs = 1 if workers == 1 else workers * jobs_per_worker
    bounds = np.linspace(0, K, n_jobs + 1).astype(int)
    jobs = [(c0[a:b], c1[a:b], a0[a:b], a1[a:b], sc[a:b], cz[a:b], cutter, batch)
            for a, b in zip(bounds[:-1], bounds[1:]) if b > a]
    job = _UnionJob(jobs, workers)
    job.n_pieces = K
    return job


def finish_manifold_cut(stock: m3d.Manifold, job: _UnionJob) -> ManifoldCut:
    """Wait for the unions of ``job`` and subtract them from ``stock`` one run's union at a time.

    Measured at 10k steps: one ``batch_boolean`` of the stock and all runs'
    unions took the parent from 360 MB to 769 MB; one at a time it peaks lower
    and costs about the same."""
    stock = stock.as_original() if stock.original_id() < 0 else stock
    stock_id = stock.original_id()
    outs = job.result()
    result = stock
    for o in outs:  # one run's union at a time: its arrays and Manifold are dropped once subtracted
        if not o["empty"]:
            u = _from_arrays(o)
            for key in ("v", "f", "run_index", "run_id"):
                o.pop(key)
            result = result - u
            result.num_tri()
            del u
    ra = _arrays(result)
    v = ra["v"].astype(np.float64)
    f = ra["f"].astype(np.int64)
    run_index = ra["run_index"].astype(np.int64)
    run_id = ra["run_id"].astype(np.int64)
    tri_id = np.repeat(run_id, np.diff(run_index) // 3)
    cut_face = tri_id != stock_id
    peaks = {}
    if job.pool is not None:
        for o in outs:
            peaks[o["pid"]] = max(peaks.get(o["pid"], 0.0), o["peak_rss_mb"])
    return ManifoldCut(result, v, f, cut_face, float(stock.volume()), float(result.volume()), job.n_pieces,
                       job.workers, sum(o["skipped"] for o in outs), time.perf_counter() - job.t0,
                       tuple(sorted(peaks.values())), max((o.get("tube_error", 0.0) for o in outs), default=0.0))


def manifold_cut(stock: m3d.Manifold, c0: np.ndarray, c1: np.ndarray, cutter: np.ndarray, *,
                 axes0: np.ndarray | None = None, axes1: np.ndarray | None = None, scale: np.ndarray | None = None,
                 clip_z: np.ndarray | None = None, workers: int | None = None, batch: int = 4,
                 min_parallel: int = 200) -> ManifoldCut:
    """Subtract the swept cutters ``hull(cutter at (c0[k], axes0[k]), cutter at (c1[k], axes1[k]))``.

    ``cutter``: corners of the cutter polytope in the tool frame (CL at the
    origin, axis +z), scaled about CL by ``scale[k]`` (default 1); axes default
    to +z. ``clip_z[k]`` (default +inf): corners above it are dropped — pass the
    highest the stock reaches under the capsule plus one polytope edge, so
    that every face that reaches the stock keeps its corners (the swept part
    that remains is unchanged where there is stock).

    The capsules are split into contiguous runs, unioned in worker processes
    (default all cores, when there are at least ``min_parallel``), ``batch`` at
    a time and then as a tree (:func:`_union_capsules`); the parent subtracts the runs' unions from the stock
    one at a time (:func:`finish_manifold_cut`). Union is commutative and associative, so the
    split changes nothing but rounding. :func:`start_capsule_unions` and
    :func:`finish_manifold_cut` are the two halves, for callers that work
    while the unions run.

    Measured alternatives, rejected: tiling the stock into slabs cut in
    parallel and unioned afterwards — the seams of independently cut tiles do
    not match after the float32 round trip between processes and leave
    internal faces. The swept ball of each move as the hull of three rings
    (perpendicular to the move at both ends, and to the previous move at the
    start, corners at equal angles from the hinge line: inscribed, and within
    ``R (1 - cos(pi/n) cos(theta/2))`` of the true sweep, theta the turn) —
    exact and 4x fewer corners, but neighbours then meet in nearly coincident
    faces and their union cost 30 % more CPU than the capsules' (4k-step
    benchmark, 600 moves: 4.2 s against 3.2 s) with 2.7x the triangles.
    """
    job = start_capsule_unions(c0, c1, cutter, axes0=axes0, axes1=axes1, scale=scale, clip_z=clip_z,
                               workers=workers, batch=batch, min_parallel=min_parallel)
    return finish_manifold_cut(stock, job)


# ----------------------------------------------------------------------------- non-cutting bodies
CONTACT_POINT_BUDGET = 1_000_000
"""Body-contact check: (pose, body point) tests held at once (about 100 MB of temporaries)."""


def stock_reach_box(zmap: ZMap, outer: ZMap | None, r_body: float) -> tuple[np.ndarray, np.ndarray]:
    """The box (lo (3,), hi (3,)) in P that CL must enter for a body within ``r_body`` of CL to
    reach any material of the maps: their plan extents plus one node spacing (``lookup_max``
    reads the nodes around a point), up to the highest initial top; empty (lo > hi) when
    there is no material."""
    los, his, tops = [], [], []
    for m in (zmap, outer):
        if m is None or not m.z.size or not np.isfinite(m.z).any():
            continue
        los.append([m.x0 - m.g, m.y0 - m.g])
        his.append([m.x0 + m.nx * m.g, m.y0 + m.ny * m.g])
        tops.append(float(np.max(m.z[np.isfinite(m.z)])))
    if not los:
        return np.full(3, np.inf), np.full(3, -np.inf)
    lo = np.r_[np.min(los, axis=0) - r_body, -np.inf]
    hi = np.r_[np.max(his, axis=0) + r_body, max(tops) + r_body]
    return lo, hi


def contact_sample_plan(motion, reach: float, sample_mm: float, box) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where to sample each move for the body check: ``(f_lo, f_hi, counts, with_lo)`` per step.

    Samples are needed only while CL is inside ``box`` (:func:`stock_reach_box`: elsewhere
    no body point can reach material), so each move is clipped to the fractions
    ``[f_lo, f_hi]`` where its CL is in the box and sampled there so that no body
    point moves more than ``sample_mm`` between samples (CL displacement plus
    ``reach`` times the tilt change, pro rata). The count is thus bounded by the
    stock's size over the resolution, not by the move's length: two CL rows 2e7 mm
    apart cost a few hundred samples, not 7e7 (issue 18). Pose model: CL moves on
    the chord, so the clip is exact. Legs model: the box is widened by twice the
    move's midpoint deviation from its chord (first order, like ``ball_path``).
    Sample i of move n (``counts[n]`` of them) is at ``f_lo + (f_hi - f_lo) (i + 1 -
    with_lo) / (counts - with_lo)``: the clipped range's end always, its start when
    it is interior (fraction 0 is the previous step, sampled by its own move).
    A move entirely outside has no sample (its bodies are clear).
    """
    cl = np.asarray(motion.steps.cl_workpiece, float)
    ax = np.asarray(motion.steps.axis, float)
    N = len(cl)
    lo, hi = (np.asarray(v, float) for v in box)
    if N == 0:
        return np.zeros(0), np.ones(0), np.zeros(0, int), np.zeros(0, int)
    p0 = np.concatenate([cl[:1], cl[:-1]])  # step 0: a move of length zero at its pose
    d = cl - p0
    widen = np.zeros(N)
    if N > 1 and getattr(motion, "interpolation", "pose") != "pose":
        mid = motion.between(np.arange(1, N), np.full(N - 1, 0.5)).cl_workpiece
        widen[1:] = 2.0 * np.linalg.norm(mid - 0.5 * (cl[:-1] + cl[1:]), axis=1)
    f_lo, f_hi, hit = clip_segments_to_box(p0, d, lo[None, :] - widen[:, None], hi[None, :] + widen[:, None])
    tilt = np.r_[0.0, np.arccos(np.clip(np.einsum("ij,ij->i", ax[1:], ax[:-1]), -1, 1))]
    disp = (np.linalg.norm(d, axis=1) + reach * tilt) * (f_hi - f_lo)
    with_lo = (hit & (f_lo > 0)).astype(int)
    counts = np.where(hit, np.maximum(1, np.ceil(disp / sample_mm)).astype(np.int64) + with_lo, 0)
    counts[0] = 1 if hit[0] else 0
    return f_lo, f_hi, counts, with_lo


def body_contacts(motion, tool: Tool, zmap: ZMap, path_pts: np.ndarray, owner: np.ndarray, *,
                  contact_mm: float, sample_mm: float, chunk: int = 16, outer: ZMap | None = None,
                  outer_max: RangeMax | None = None, patch_mm: float = 4.0) -> tuple[dict[str, np.ndarray], ZMap]:
    """Cut the z-map along the path and find neck/shank/holder contact with the stock.

    For every step n, the body's surface points at the step pose and at
    samples of the move into n (spaced so no body point moves more than
    ``sample_mm`` between samples, from the CL displacement and the tilt
    change) are tested against the stock **as it was before that move**
    (material below ``Z``, taking the largest of the four surrounding nodes).
    The depth of the deepest point below the stock top is the penetration;
    above ``contact_mm`` it is a collision. Moves are processed in chunks of
    ``chunk``: points are first tested against the field before the chunk
    (more material, so a point that clears it clears the exact state), and
    only the points that do not are re-tested against the exact state (the
    chunk's earlier capsules applied point-wise).

    Bounding before testing points: a pose is dropped when the body's lowest
    possible point clears the highest initial stock under the body's plan box
    (``outer_max``, plus one coarse cell for peaks between its nodes); the
    body's surface points are grouped into cubes of ``patch_mm`` (a centre
    and a radius each), and a patch is dropped when its lowest possible point
    clears the same bound taken over the patch's own plan box
    (:func:`~psk_verify.cut.zmap.dilated_max`); only the points of the remaining
    patches that lie below their patch's bound are looked up. Each bound is
    the body-level one restricted to a smaller box, so it drops only points
    the body-level test would have kept with a depth at most ``contact_mm``
    under the same assumption: the verdicts are those of testing every point.

    ``zmap`` covers the ball's reach (the only place the stock changes);
    ``outer``, a coarser map of the **initial** stock over the bodies' reach,
    answers for points outside it.

    Returns ``({"shank": (N,), "holder": (N,)} penetration mm (<= 0: clear;
    ``-inf`` where a bounding test already proved the body clear), the cut z-map)``.
    """
    N = motion.n_steps
    R = tool.radius
    bodies = {"shank": [p for p in tool.non_cutting() if p.body == "shank"],
              "holder": [p for p in tool.non_cutting() if p.body == "holder"]}
    pts_tool = {b: (np.concatenate([body_surface_points(p.z_from, p.z_to, p.radius, sample_mm) for p in ps])
                    if ps else np.zeros((0, 3))) for b, ps in bodies.items()}
    reach = tool.length_to_spindle_mm + 0.5 * tool.holder_diameter
    # pose samples per move, only where the bodies can reach the stock (the job's needs, not the coordinates)
    r_body = max((float(np.linalg.norm(P, axis=1).max()) for P in pts_tool.values() if len(P)), default=0.0)
    f_lo, f_hi, nf, with_lo = contact_sample_plan(motion, reach, sample_mm, stock_reach_box(zmap, outer, r_body))
    step_of = np.repeat(np.arange(N), nf)
    pen = {b: np.full(N, -np.inf) for b in bodies}
    # segments of the cut, by owner step (segment k: path_pts[k] -> path_pts[k+1])
    seg_owner = owner
    seg_start = np.searchsorted(seg_owner, np.arange(N + 1), side="left")  # segments of move n: [seg_start[n], seg_start[n+1])
    pose_start = np.searchsorted(step_of, np.arange(N + 1), side="left")
    patches = {b: _patches(P, patch_mm) for b, P in pts_tool.items()}
    rad_max = max((float(v[3].max(initial=0.0)) for v in patches.values()), default=0.0)
    dil = None if outer_max is None or outer is None else dilated_max(outer_max, outer, rad_max, outer.g)
    outer_top = np.max(outer.z) if outer is not None and outer.z.size else -np.inf
    zmax_global = max(np.max(zmap.z) if zmap.z.size else -np.inf, outer_top)

    def top_at(x, y):
        t = zmap.lookup_max(x, y)
        if outer is not None:
            fx = (x - zmap.x0) / zmap.g
            fy = (y - zmap.y0) / zmap.g
            out = (fx < 0) | (fy < 0) | (fx > zmap.nx - 1) | (fy > zmap.ny - 1)
            if np.any(out):
                t = np.where(out, outer.lookup_max(x, y), t)
        return t

    for a in range(0, N, chunk):
        b = min(N, a + chunk)
        ps, pe = pose_start[a], pose_start[b]
        if pe > ps:  # this chunk's poses only: memory bounded by the chunk, not the program
            k_of = step_of[ps:pe]
            i_in = np.arange(pe - ps) - (pose_start[k_of] - ps)  # sample index within its move
            span = (f_hi - f_lo)[k_of]
            frac = f_lo[k_of] + span * (i_in + 1 - with_lo[k_of]) / np.maximum(nf[k_of] - with_lo[k_of], 1)
            poses = motion.between(k_of, frac)
            pcl, pax = poses.cl_workpiece, poses.axis  # indexed from ps
        for body, P in pts_tool.items():
            if not len(P) or pe <= ps:
                continue
            # quick reject: the body's lowest possible point above every node
            low = pcl[:, 2] + np.minimum(P[:, 2].min() * pax[:, 2], P[:, 2].max() * pax[:, 2]) \
                - np.abs(P[:, :2]).max() * np.sqrt(np.maximum(0.0, 1 - pax[:, 2] ** 2)) - 1e-9
            if outer_max is not None:  # the initial stock bounds the current one: local maximum under the body
                rad = np.abs(P[:, :2]).max() + np.abs(P[:, 2]).max() * np.sqrt(np.maximum(0.0, 1 - pax[:, 2] ** 2))
                loc = outer_max.query(pcl[:, :2] - rad[:, None], pcl[:, :2] + rad[:, None])
                loc = loc + (0.0 if outer is None else outer.g)  # peaks between the coarse nodes
            else:
                loc = np.full(pe - ps, zmax_global)
            ci = np.nonzero(low - loc < contact_mm)[0]
            if not len(ci):
                continue
            # poses in slices of at most CONTACT_POINT_BUDGET point tests: memory bounded for a buried body
            for cand in np.array_split(ci, -(-len(ci) * len(P) // CONTACT_POINT_BUDGET)):  # local sample indices
                M = _rotations(pax[cand])
                # patches first: a patch whose lowest possible point clears the stock bound around it is dropped
                Ps, pstart, pcen, prad = patches[body]
                cw = pcl[cand][:, None, :] + np.matmul(M, pcen.T).transpose(0, 2, 1)  # (k, patches, 3)
                bnd = loc[cand][:, None] if dil is None else np.minimum(loc[cand][:, None], dil.lookup_max(cw[..., 0], cw[..., 1]))
                kp, pp = np.nonzero(cw[..., 2] - prad[None, :] < bnd + contact_mm)
                if not len(kp):
                    continue
                # then the points of the kept patches below their patch's bound: z first, then x, y for those
                cnt = pstart[pp + 1] - pstart[pp]
                rep = np.repeat(np.arange(len(kp)), cnt)
                pi = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt - pstart[pp], cnt)
                ki = kp[rep]
                zp = pcl[cand[ki], 2] + np.einsum("nj,nj->n", M[ki, 2, :], Ps[pi])
                low_pt = np.nonzero(zp < bnd[kp, pp][rep] + contact_mm)[0] if dil is not None else \
                    np.nonzero(zp < loc[cand][ki] + contact_mm)[0]
                if not len(low_pt):
                    continue
                ki, pi, qz = ki[low_pt], pi[low_pt], zp[low_pt]
                xy = pcl[cand[ki], :2] + np.einsum("nij,nj->ni", M[ki, :2, :], Ps[pi])
                top = top_at(xy[:, 0], xy[:, 1])
                depth = top - qz
                hot = np.nonzero(depth > contact_mm)[0]
                if len(hot):
                    # exact state before each move: apply the chunk's earlier segments point-wise
                    n_of = k_of[cand[ki[hot]]]
                    s0 = seg_start[a]
                    for n in np.unique(n_of):
                        h = hot[n_of == n]
                        if seg_start[n] > s0:
                            c0 = path_pts[s0:seg_start[n]]
                            c1 = path_pts[s0 + 1:seg_start[n] + 1]
                            zb = np.min(_bottom_max4(zmap, xy[h, 0], xy[h, 1], c0, c1, R), axis=1)
                            depth[h] = np.minimum(top[h], zb) - qz[h]
                np.maximum.at(pen[body], k_of[cand[ki]], depth)
        s, e = seg_start[a], seg_start[b]
        if e > s:
            zmap.cut_segments(path_pts[s:e], path_pts[s + 1:e + 1], R, continues=s > 0)
            if outer_max is None:
                zmax_global = max(np.max(zmap.z), outer_top)
    return pen, zmap


def _patches(P: np.ndarray, size: float):
    """Group tool-frame points (K, 3) into cubes of edge ``size``.

    Returns ``(points sorted by patch (K, 3), starts (n + 1,), centres (n, 3), radii (n,))``:
    patch j holds ``points[starts[j]:starts[j + 1]]``, all within ``radii[j]`` of ``centres[j]``.
    """
    if not len(P):
        return P, np.zeros(1, int), np.zeros((0, 3)), np.zeros(0)
    key = np.floor(P / size).astype(np.int64)
    _, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.ravel()
    order = np.argsort(inv, kind="stable")
    counts = np.bincount(inv)
    starts = np.r_[0, np.cumsum(counts)]
    Ps = P[order]
    lo = np.minimum.reduceat(Ps, starts[:-1], axis=0)
    hi = np.maximum.reduceat(Ps, starts[:-1], axis=0)
    cen = 0.5 * (lo + hi)
    d2 = np.sum((Ps - np.repeat(cen, counts, axis=0)) ** 2, axis=1)
    rad = np.sqrt(np.maximum.reduceat(d2, starts[:-1])) * (1 + 1e-12) + 1e-12
    return Ps, starts, cen, rad


def _bottom_max4(zmap: ZMap, x, y, c0, c1, R):
    """Capsule bottoms at the (up to) four nodes around (x, y), max over the nodes: (k, S)."""
    fx = np.floor((x - zmap.x0) / zmap.g)
    fy = np.floor((y - zmap.y0) / zmap.g)
    out = None
    for di in (0, 1):
        for dj in (0, 1):
            nx = zmap.x0 + zmap.g * (fx + di)
            ny = zmap.y0 + zmap.g * (fy + dj)
            zb = capsule_bottom_cross(nx, ny, c0, c1, R)
            out = zb if out is None else np.maximum(out, zb)
    return out


def capsule_bottom_cross(x, y, c0, c1, R):
    from .zmap import capsule_bottom

    return capsule_bottom(x[:, None], y[:, None], c0[None, :, :], c1[None, :, :], R)


# ----------------------------------------------------------------------------- result
@dataclass(frozen=True)
class MethodNumbers:
    """One method's part-level numbers (mm)."""

    method: str
    max_gouge_mm: float
    max_excess_mm: float
    scallop_max_mm: float
    scallop_mean_mm: float
    removed_volume_mm3: float
    samples: int
    error_bound_mm: float
    """How far this method's maxima may lie from the true machined surface's, one-sided:
    manifold reads high by at most the chord error; the z-map reads low by at most its sampling error."""


@dataclass(frozen=True)
class CutResult:
    """Everything the cut check found. Per-step arrays have length N (steps).

    Per step: ``gouge`` (the move into the step, or the step pose for step 0,
    brings the ball centre closer to the design surface than R - gouge_tol),
    ``gouge_depth_mm`` (R minus the smallest centre distance on that move, > 0
    means the ball went below the surface; may be <= gouge_tol where not
    flagged), ``shank_stock`` / ``holder_stock`` (collision of the non-cutting
    parts with the in-process stock at the step or during the move into it)
    and their penetrations.

    Part level, the headline numbers (each a bound of the truth):

    - ``max_gouge_mm``: an **upper bound** of the deepest point the tool left
      below the design surface: the largest of the ball's analytic bound
      (:func:`psk_verify.cut.deviation.gouge_bounds`) and both methods' readings
      (each a real machined point: lower bounds); where the manifold reads
      deeper than the ball can reach (the flutes' own gouge), its reading
      plus its chord error. A flute gouge shallower than the ball's bound
      plus the chord error can go unseen by that rule, by at most the chord
      error (only the manifold models the flutes). The truth lies in
      ``[max_gouge_mm - max_gouge_error_mm, max_gouge_mm]``. (The manifold
      alone reads low by up to its chord error: a true 0.020 mm gouge read
      0.0067 mm, issue 19.)
    - ``max_excess_mm`` = ``scallop_max_mm``: an **upper bound** of the highest
      machined point above the design surface inside the machined region, the
      top of ``scallop_bounds_mm``, a two-sided bracket of the truth (the
      intersection of the manifold's interval ``[m - chord error / cos, m]``
      and the z-map's ``[z, z + sampling error]``, the z-map refined locally
      where a limit falls inside it: :func:`excess_bounds`,
      :func:`refine_zmap_excess`); ``scallop_error_mm`` is its width: the truth
      lies within it below ``scallop_max_mm``. The ``excess`` and ``scallop``
      verdicts compare the upper bound with ``excess_mm`` / ``scallop_mm``: never
      a wrong pass, and the verdict follows the truth whenever the truth is
      farther than that error from the limit (a false alarm needs a truth
      within ``scallop_error_mm`` below the limit, after refinement).
    - ``scallop_mean_mm`` (the manifold's, reads high), both methods' numbers,
      their agreement, ``chord_error_mm`` (the manifold's faceting + path
      merging, one-sided), ``removed_volume_mm3`` (manifold).

    ``part_failures`` lists the part-level codes: ``excess``, ``scallop``, and
    ``no_contact`` (neither method removed any material: the program never
    touches the stock, so nothing of the part was machined or checked).
    """

    gouge: np.ndarray
    gouge_depth_mm: np.ndarray
    shank_stock: np.ndarray
    holder_stock: np.ndarray
    shank_penetration_mm: np.ndarray
    holder_penetration_mm: np.ndarray
    max_gouge_mm: float
    max_excess_mm: float
    scallop_max_mm: float
    scallop_mean_mm: float
    removed_volume_mm3: float
    chord_error_mm: float
    tube_sides: int  # corners of the ball tube's rings (psk_verify.cut.sweep.TubeSpec.sides)
    region_margin_mm: float
    manifold: MethodNumbers
    zmap: MethodNumbers
    agreement_mm: float
    """Largest difference of max gouge / max excess between the methods."""
    agreement_bound_mm: float
    """Sum of the two methods' stated error bounds: ``agreement_mm`` must not exceed it."""
    methods_agree: bool
    tolerances: Tolerances
    part_failures: tuple[str, ...]
    machined: m3d.Manifold = field(repr=False)
    deviation_points: np.ndarray = field(repr=False)  # (S, 3) decimated samples on the machined surface
    deviation_mm: np.ndarray = field(repr=False)  # (S,) signed deviation (+ above design)
    timings_s: dict = field(default_factory=dict)
    worker_peak_rss_mb: tuple[float, ...] = ()
    """Peak resident set of each union worker process (MB; empty when the unions ran in-process)."""
    compared_fraction: float = 1.0
    """Share of the machined region where the two methods are compared (design slope within
    ``deviation.ZMAP_MAX_SLOPE_DEG``; steeper parts are the manifold's alone)."""
    max_gouge_error_mm: float = 0.0
    """``max_gouge_mm`` minus the deepest gouge actually seen (the largest lower bound): the truth
    lies within this below ``max_gouge_mm`` (the ball's bound is refined to ``gouge_resolution_mm``)."""
    scallop_error_mm: float = 0.0
    """Width of ``scallop_bounds_mm``: the truth lies within this below ``scallop_max_mm``."""
    scallop_bounds_mm: tuple[float, float] = (0.0, 0.0)
    """Lower and upper bound of the true highest excess in the machined region (mm)."""
    scallop_refinement: dict = field(default_factory=dict)
    """What the local z-map refinement did (empty when no limit fell inside the bounds)."""
    machined_cut_face: np.ndarray | None = field(default=None, repr=False)
    """(F,) bool per face of :meth:`machined_trimesh`: made by the tool (else the stock's own
    surface, untouched). The report draws and scales its deviation map by it."""
    deviation_in_region: np.ndarray | None = field(default=None, repr=False)
    """(S,) bool per ``deviation_points`` sample: inside the machined region, where excess
    is judged (gouge is judged at every sample). The report's colour scale comes from it."""

    def step_reasons(self) -> list[list[str]]:
        """Reason codes per step (SPEC 8): ``gouge``, ``collision:shank-stock``, ``collision:holder-stock``."""
        out: list[list[str]] = [[] for _ in range(len(self.gouge))]
        for i in np.nonzero(self.gouge)[0]:
            out[i].append("gouge")
        for i in np.nonzero(self.shank_stock)[0]:
            out[i].append("collision:shank-stock")
        for i in np.nonzero(self.holder_stock)[0]:
            out[i].append("collision:holder-stock")
        return out

    def machined_trimesh(self):
        """The machined part as a ``trimesh.Trimesh`` (for ``DIR/machined.stl``)."""
        import trimesh

        me = self.machined.to_mesh()
        return trimesh.Trimesh(np.asarray(me.vert_properties)[:, :3], np.asarray(me.tri_verts), process=False)

    def summary(self) -> dict:
        """The ``cut`` section of summary.json (plain floats)."""
        def meth(mn: MethodNumbers):
            return {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in mn.__dict__.items()}

        return {
            "max_gouge_mm": self.max_gouge_mm,
            "max_gouge_error_mm": self.max_gouge_error_mm,
            "max_excess_mm": self.max_excess_mm,
            "scallop_max_mm": self.scallop_max_mm,
            "scallop_error_mm": self.scallop_error_mm,
            "scallop_bounds_mm": [float(x) for x in self.scallop_bounds_mm],
            "bounds": {"max_gouge_mm": "upper bound (true gouge in [max_gouge_mm - max_gouge_error_mm, max_gouge_mm])",
                       "scallop_max_mm": "upper bound (true scallop in [scallop_max_mm - scallop_error_mm, scallop_max_mm] = scallop_bounds_mm)",
                       "max_excess_mm": "the same upper bound as scallop_max_mm"},
            "scallop_mean_mm": self.scallop_mean_mm,
            "removed_volume_mm3": self.removed_volume_mm3,
            "chord_error_mm": self.chord_error_mm,
            "region_margin_mm": self.region_margin_mm,
            "gouge_steps": int(np.count_nonzero(self.gouge)),
            "shank_stock_steps": int(np.count_nonzero(self.shank_stock)),
            "holder_stock_steps": int(np.count_nonzero(self.holder_stock)),
            "tolerance": {"gouge_mm": self.tolerances.gouge_mm, "excess_mm": self.tolerances.excess_mm,
                          "scallop_mm": self.tolerances.scallop_mm, "chord_mm": self.tolerances.chord_mm,
                          "zmap_grid_mm": self.tolerances.zmap_grid_mm},
            "methods": {"manifold": meth(self.manifold), "zmap": meth(self.zmap)},
            "agreement_mm": self.agreement_mm,
            "agreement_bound_mm": self.agreement_bound_mm,
            "methods_agree": self.methods_agree,
            "compared_region": {"max_slope_deg": ZMAP_MAX_SLOPE_DEG, "fraction": self.compared_fraction},
            "part_failures": list(self.part_failures),
            "scallop_refinement": dict(self.scallop_refinement),
        }


@dataclass(frozen=True)
class SweepPlan:
    """What :func:`start_sweep` decided: the tube faceting, the path merging and the flute hulls."""

    spec: "sweep.TubeSpec"
    ball_shrink_mm: float  # straight runs of the ball path merged within this
    flute_shrink_mm: float
    flute_error_mm: float
    flute_hulls: int  # moves whose flutes reach under their clip plane
    tube_pieces: int

    def faceting(self, mc: ManifoldCut) -> float:
        """The cut's one-sided chord error: tubes (measured) or flutes, each with its merging."""
        return max(self.ball_shrink_mm + mc.tube_error_mm,
                   self.flute_shrink_mm + self.flute_error_mm if self.flute_hulls else 0.0)


def start_sweep(path_pts: np.ndarray, path_axes: np.ndarray, surface, tool: Tool, stock: Stock, tol: Tolerances, *,
                grid: float = CLIP_GRID_MM, workers: int | None = None) -> tuple[_UnionJob, SweepPlan]:
    """Start the unions of the swept volume of ``tool`` along the ball path (``ball_path``).

    The ball's as tubes around the path (:mod:`psk_verify.cut.sweep`; straight runs
    merged within a quarter of the chord budget; the ball turns into itself,
    so the axes play no part), the flutes' as hulls of the two posed flute
    polytopes of each move (runs merged with the axis turn times the flute
    lever), cut by a plane above the initial stock (``grid``: its map's node
    spacing), for the moves whose flutes reach under it. Collect with
    :func:`finish_manifold_cut`.
    """
    R = float(tool.radius)
    fl = float(tool.flute_length)
    j0, j1, shrink_b = merge_straight_runs(path_pts, 0.25 * tol.chord_mm)
    used_b = float(np.max(shrink_b, initial=0.0))
    ball_pos = np.r_[j0, j1[-1:]] if len(j0) else np.zeros(1, int)
    ball_pos = ball_pos[sweep.dedupe(path_pts[ball_pos], 1e-6)]
    spec = sweep.tube_spec(R - used_b, tol.chord_mm - used_b)
    pieces = sweep.split_pieces(path_pts[ball_pos], spec)
    if not pieces and len(ball_pos):  # the whole path is one point: its tube is the ball there
        pieces = [(0, 0)]
    # the tubes' unions start now; the flutes are planned meanwhile
    job = start_sweep_unions(path_pts[ball_pos], pieces, spec, ball_pos, workers=workers)
    try:
        near = _initial_zmap(stock, surface, path_pts, R + fl, grid)
        reach_pt = R + fl * np.hypot(path_axes[:, 0], path_axes[:, 1])
        near_max = RangeMax(near)
        top_pt = near_max.query(path_pts[:, :2] - reach_pt[:, None], path_pts[:, :2] + reach_pt[:, None])
        lever = flute_lever(path_pts, path_axes, top_pt + near.g, R, fl)
        i0, i1, shrink = merge_straight_runs(path_pts, 0.25 * tol.chord_mm, path_axes, lever=lever)
        used_f = float(np.max(shrink, initial=0.0))
        corners, flute_err = flute_polytope(tool, tol.chord_mm - used_f)
        c0, c1, a0, a1 = path_pts[i0], path_pts[i1], path_axes[i0], path_axes[i1]
        planes = plane_clips(c0, c1, a0, a1, near, R, fl, stock_max=near_max)
        f_moves, f_items = flute_items(c0, c1, a0, a1, (R - shrink) / R, planes, corners)
        del near, near_max
        submit_flute_hulls(job, [int(i0[k]) for k in f_moves], f_items)
    except BaseException:
        job.abort()
        raise
    return job, SweepPlan(spec, used_b, used_f, flute_err, len(f_moves), len(pieces))


# ----------------------------------------------------------------------------- entry point
def simulate_cut(motion, surface, tool: Tool, stock: Stock, tolerances: Tolerances = DEFAULT_TOLERANCES, *,
                 progress: Callable[[str, float], None] | None = None, workers: int | None = None,
                 max_deviation_samples: int = 20000) -> CutResult:
    """Cut ``stock`` along ``motion`` with the ball of ``tool`` and judge the part against ``surface``.

    Parameters
    ----------
    motion : psk_verify.kinematics.motion.Motion
        The poses the program really produces (FK of its leg lengths plus the
        table offsets); ``motion.steps.cl_workpiece`` are ball centres in P and
        ``motion.between`` the interpolated moves.
    surface : psk_verify.geometry.surface.Surface
        The design surface: ``surface_signed_distance`` (exact), ``solid_mesh``,
        ``height``.
    tool, stock, tolerances
        See :class:`~psk_verify.geometry.tool.Tool`, :class:`Stock`, :class:`~psk_verify.tolerances.Tolerances`
        (``gouge_mm``, ``excess_mm``, ``scallop_mm``, ``chord_mm``, ``zmap_grid_mm``,
        ``contact_mm``, ``region_margin_mm``, ``body_sample_mm``, ``gouge_resolution_mm``).
    progress : callable, optional
        ``progress(stage, fraction)`` between stages.

    Returns
    -------
    CutResult
    """
    tol = tolerances
    R = float(tool.radius)
    timings = {}

    def report(stage, f):
        if progress is not None:
            progress(stage, f)

    # 1. the path; the initial stock over the bodies' reach (coarse: cheap)
    t = time.perf_counter()
    path_pts, path_axes, owner = ball_path(motion, 0.25 * tol.chord_mm)
    outer = _initial_zmap(stock, surface, path_pts, tool.length_to_spindle_mm + 0.5 * tool.holder_diameter,
                          max(tol.body_sample_mm, tol.zmap_grid_mm))
    outer_max = RangeMax(outer)
    timings["setup"] = time.perf_counter() - t

    # 2. the sweep's unions start in worker processes; this process runs the z-map meanwhile
    report("manifold", 0.1)
    t = time.perf_counter()
    job, sw = start_sweep(path_pts, path_axes, surface, tool, stock, tol, grid=min(CLIP_GRID_MM, outer.g),
                          workers=workers)
    nu = sw.spec.sides
    timings["manifold_start"] = time.perf_counter() - t
    try:
        # 3. gouge attribution (analytic, per move)
        report("gouge", 0.2)
        t = time.perf_counter()
        gb = gouge_bounds(motion, surface, R, tol.gouge_mm, resolution=tol.gouge_resolution_mm)
        gouge, depth = gb.gouge, gb.depth
        timings["gouge"] = time.perf_counter() - t

        # 4. z-map cut with the in-process body check, on the fine map over the ball's reach
        report("zmap", 0.3)
        t = time.perf_counter()
        zm = _initial_zmap(stock, surface, path_pts, R + 4 * tol.zmap_grid_mm, tol.zmap_grid_mm, fill=outer)
        z0 = zm.z.copy()
        timings["zmap_setup"] = time.perf_counter() - t
        t = time.perf_counter()
        pen, zm = body_contacts(motion, tool, zm, path_pts, owner, contact_mm=tol.contact_mm,
                                sample_mm=tol.body_sample_mm, outer=outer, outer_max=outer_max)
        timings["zmap"] = time.perf_counter() - t

        # 5. region: contact points of the path; the z-map's deviation
        t = time.perf_counter()
        cc, cc_label = cc_samples(path_pts, owner, surface)
        w = tol.region_margin_mm if tol.region_margin_mm is not None else estimate_region_margin(cc, cc_label)
        dev_z = zmap_deviation(zm, z0, surface, cc, w)
        timings["deviation_zmap"] = time.perf_counter() - t

        # 6. the manifold: collect the unions, one subtraction, deviation of the tool-made faces
        report("manifold", 0.7)
        t = time.perf_counter()
        stock_m = stock_manifold(stock, surface, tol.chord_mm, region=cut_region(path_pts, tool, surface, stock))
        mc = finish_manifold_cut(stock_m, job)
        timings["manifold_finish"] = time.perf_counter() - t
    except BaseException:
        job.abort()
        raise
    timings["manifold"] = mc.seconds
    faceting = sw.faceting(mc)
    t = time.perf_counter()
    dev_m = mesh_deviation(mc.vertices, mc.faces, mc.cut_face, surface, cc, w)
    timings["deviation_manifold"] = time.perf_counter() - t

    fin = np.isfinite(z0)
    removed_z = float(np.sum(z0[fin] - zm.z[fin]) * zm.g**2)
    z_err = zmap_sampling_error(tol.zmap_grid_mm, dev_z.max_slope_tan)
    mn = MethodNumbers("manifold", dev_m.max_gouge, dev_m.max_excess, dev_m.max_excess, dev_m.mean_excess,
                       mc.volume_before - mc.volume_after, dev_m.samples, faceting)
    zn = MethodNumbers("zmap", dev_z.max_gouge, dev_z.max_excess, dev_z.max_excess, dev_z.mean_excess,
                       removed_z, dev_z.samples, z_err)
    # compared where both judge: design slopes within ZMAP_MAX_SLOPE_DEG (deviation module)
    agreement = max(abs(dev_m.max_gouge_gentle - dev_z.max_gouge_gentle), abs(dev_m.max_excess_gentle - dev_z.max_excess_gentle))
    bound = faceting + z_err + 1e-6
    # headline gouge: an upper bound. The ball's analytic bound, and each method's reading (a real
    # machined point, so a lower bound of the truth; the manifold's may show the flutes' own gouge)
    seen = max(gb.max_depth, mn.max_gouge_mm, zn.max_gouge_mm)
    max_gouge = max(gb.max_depth_bound, seen)
    if mn.max_gouge_mm > gb.max_depth_bound + FLUTE_GOUGE_MARGIN_MM:
        # deeper than the ball can go: the flutes cut it; the manifold reads low by up to its chord error
        max_gouge = max(max_gouge, mn.max_gouge_mm + faceting)
    # headline excess/scallop: the upper end of a two-sided bracket, refined where a limit falls inside it
    limits = [x for x in (tol.excess_mm, tol.scallop_mm) if x is not None]
    zl, zu = dev_z.max_excess, dev_z.max_excess + z_err
    lo, hi = excess_bounds(dev_m, zl, zu, faceting)
    refinement: dict = {}
    if any(lo < x < hi for x in limits) and dev_z.samples:
        t = time.perf_counter()
        zl, zu, refinement = refine_zmap_excess(zm, dev_z, z_err, lo, surface, stock, path_pts, R, cc, w)
        lo, hi = excess_bounds(dev_m, zl, zu, faceting)
        timings["scallop_refinement"] = time.perf_counter() - t  # wall clock: not in the summary
    excess_est = hi  # never a wrong pass; a false alarm only within hi - lo below the limit
    failures = []
    if excess_est > tol.excess_mm:
        failures.append("excess")
    if tol.scallop_mm is not None and excess_est > tol.scallop_mm:
        failures.append("scallop")
    if not mc.cut_face.any() and removed_z <= 0.0:
        failures.append("no_contact")
    # decimated deviation samples for the report
    P, D, G = dev_m.points, dev_m.deviation, dev_m.in_region
    if len(P) > max_deviation_samples:
        keep = np.random.default_rng(0).choice(len(P), max_deviation_samples, replace=False)
        extremes = [int(np.argmax(D)), int(np.argmin(D))]
        if np.any(G):  # the region's own maximum too: the report's colour scale ends there
            extremes.append(int(np.flatnonzero(G)[np.argmax(D[G])]))
        keep = np.union1d(keep, extremes)
        P, D, G = P[keep], D[keep], G[keep]
    report("done", 1.0)
    return CutResult(
        gouge=gouge, gouge_depth_mm=depth,
        shank_stock=pen["shank"] > tol.contact_mm, holder_stock=pen["holder"] > tol.contact_mm,
        shank_penetration_mm=pen["shank"], holder_penetration_mm=pen["holder"],
        max_gouge_mm=float(max_gouge), max_excess_mm=float(excess_est),
        scallop_max_mm=float(excess_est), scallop_mean_mm=mn.scallop_mean_mm,
        removed_volume_mm3=mn.removed_volume_mm3, chord_error_mm=faceting, tube_sides=nu,
        region_margin_mm=float(w), manifold=mn, zmap=zn, agreement_mm=float(agreement),
        agreement_bound_mm=float(bound), methods_agree=bool(agreement <= bound), tolerances=tol,
        part_failures=tuple(failures), machined=mc.manifold, deviation_points=P, deviation_mm=D,
        timings_s=timings, compared_fraction=float(dev_z.gentle_fraction), worker_peak_rss_mb=mc.worker_peak_rss_mb,
        max_gouge_error_mm=float(max_gouge - seen), scallop_error_mm=float(hi - lo),
        scallop_bounds_mm=(float(lo), float(hi)), scallop_refinement=refinement,
        machined_cut_face=np.asarray(mc.cut_face, bool), deviation_in_region=np.asarray(G, bool),
    )


FLUTE_GOUGE_MARGIN_MM = 1.0e-4
"""A manifold gouge reading this much deeper than the ball's upper bound is the flutes' own
(float32 corners at 100 mm carry 7.6e-6 mm): the headline then adds the manifold's chord error."""


def excess_bounds(dev_m: DeviationStats, z_low: float, z_high: float, faceting: float) -> tuple[float, float]:
    """Lower and upper bound of the true highest excess in the machined region (mm).

    The manifold's faces lie inside the true sweep by at most ``faceting``
    along their own normals (inscribed tubes and flutes, one-sided), so its
    maximum ``m`` is above the truth, and the true surface lies at most
    ``faceting / cos`` below that sample along the design normal, ``cos`` the
    smallest cosine between the design normal and the faces there
    (``DeviationStats.excess_normal_cos``: a scallop ridge is the meeting of
    two tilted faces, whose meeting line rises by ``e / cos`` when each lies
    ``e`` inside; with ``faceting`` alone a 2 mm flat raster's bound missed the
    truth by 0.2 um). So the manifold bounds the truth within ``[m -
    faceting / cos, m]`` (nothing from below where ``cos < 0.1``); over the gentle part (design slope
    within ``deviation.ZMAP_MAX_SLOPE_DEG``) the z-map bounds it within
    ``[z_low, z_high]`` (exact node heights plus the sampling error); the
    steeper part is the manifold's alone. So the truth ``T = max(T_gentle,
    T_steep)`` lies in ``[max(z_low, m - faceting / cos), min(m, max(min(m_gentle,
    z_high), m_steep))]``. Should the methods contradict each other (an
    empty intersection), the hull of the two readings is returned, which
    ``methods_agree`` also reports.
    """
    m = float(dev_m.max_excess)
    cos = float(dev_m.excess_normal_cos)
    lo = max(float(z_low), m - faceting / cos if cos >= 0.1 else 0.0, 0.0)
    hi = min(m, max(min(float(dev_m.max_excess_gentle), float(z_high)), float(dev_m.max_excess_steep)))
    return (lo, hi) if lo <= hi else (hi, lo)


REFINE_FACTOR = 4
"""Local z-map refinement (:func:`refine_zmap_excess`): node spacing divided by this."""
REFINE_MAX_POINTS = 2_000_000
"""Fine points in all (bounded work; candidates beyond keep the coarse bound)."""
_LOOKUP_PIECE_MM = 0.5
"""Path segments are split into pieces no longer than this to find the ones over a point (the
union of the pieces' capsules is the segment's: the heights are unchanged)."""


def refine_zmap_excess(zm: ZMap, dev_z: DeviationStats, z_err: float, lo: float, surface, stock: Stock,
                       path_pts: np.ndarray, radius: float, cc: np.ndarray, w: float, *,
                       factor: int = REFINE_FACTOR, max_points: int = REFINE_MAX_POINTS) -> tuple[float, float, dict]:
    """Tighter z-map bounds of the highest gentle excess, from exact heights on a finer local lattice.

    A point whose true excess is at least ``lo`` (a lower bound of the
    maximum) has a coarse node within half a cell diagonal reading at least
    ``lo - z_err``: only the cells around such **candidate** nodes can hold the
    maximum. Those cells are sampled on a lattice ``factor`` times finer, at
    which the machined height is computed exactly as the z-map does it (the
    initial stock lowered by the lowest capsule bottom of every path segment
    over the point: :func:`psk_verify.cut.zmap.capsule_bottom`), and judged the
    same way (exact signed distance, region, design slope within
    ``ZMAP_MAX_SLOPE_DEG``), highest candidates first, up to ``max_points``.
    The sampling error shrinks by ``factor`` (the same slope statistic).
    Returns ``(low, high, info)``: the highest exact excess seen and an upper
    bound of the gentle maximum (refined cells: their maximum plus the fine
    sampling error; candidates left out: the coarse bound).
    """
    from scipy.spatial import cKDTree

    g = zm.g
    f = int(factor)
    sel = dev_z.in_region & (dev_z.deviation >= lo - z_err)
    info = {"factor": f, "candidates": int(np.count_nonzero(sel)), "candidates_left": 0, "points": 0}
    low, high = float(dev_z.max_excess), float(lo)
    if not np.any(sel):
        return low, max(high, low + z_err), info
    P, D = dev_z.points[sel], dev_z.deviation[sel]
    order = np.argsort(-D, kind="stable")
    P, D = P[order], D[order]
    per = (2 * f + 1) ** 2  # fine points of the four cells around a node
    take = min(len(P), max(1, max_points // per))
    if take < len(P):
        info["candidates_left"] = int(len(P) - take)
        high = max(high, float(D[take]) + z_err)
        P = P[:take]
    ix = np.rint((P[:, 0] - zm.x0) / g).astype(np.int64)
    iy = np.rint((P[:, 1] - zm.y0) / g).astype(np.int64)
    off = np.arange(-f, f + 1)
    shape = (len(ix), 2 * f + 1, 2 * f + 1)
    FX = np.broadcast_to(ix[:, None, None] * f + off[None, None, :], shape).ravel()
    FY = np.broadcast_to(iy[:, None, None] * f + off[None, :, None], shape).ravel()
    span = int(zm.nx) * f + 2 * f + 1
    key = np.unique((FY + f) * span + (FX + f))  # one integer per fine lattice point
    x = zm.x0 + (key % span - f) * (g / f)
    y = zm.y0 + (key // span - f) * (g / f)
    z0 = np.asarray(stock_top(stock, surface, x, y), float).ravel()
    z = z0.copy()
    # path segments in pieces of at most _LOOKUP_PIECE_MM, found over each point by their midpoints
    pts = np.asarray(path_pts, float)
    c0, c1 = (pts[:-1], pts[1:]) if len(pts) > 1 else (pts, pts)
    L = np.linalg.norm(c1 - c0, axis=1)
    n = np.maximum(1, np.ceil(L / _LOOKUP_PIECE_MM)).astype(np.int64)
    seg = np.repeat(np.arange(len(c0)), n)
    t0 = np.concatenate([np.arange(k) / k for k in n])
    t1 = np.concatenate([np.arange(1, k + 1) / k for k in n])
    a0 = c0[seg] + t0[:, None] * (c1 - c0)[seg]
    a1 = c0[seg] + t1[:, None] * (c1 - c0)[seg]
    half = 0.5 * float(np.max(np.linalg.norm((a1 - a0)[:, :2], axis=1), initial=0.0))
    tree = cKDTree(0.5 * (a0 + a1)[:, :2])
    chunk = 20_000
    for s0 in range(0, len(x), chunk):
        q = np.c_[x[s0:s0 + chunk], y[s0:s0 + chunk]]
        pairs = cKDTree(q).sparse_distance_matrix(tree, radius + half + 1e-9, output_type="ndarray")
        if not len(pairs):
            continue
        pi, si = pairs["i"].astype(np.int64), pairs["j"].astype(np.int64)
        zb = capsule_bottom(q[pi, 0], q[pi, 1], a0[si], a1[si], radius)
        low_z = np.full(len(q), np.inf)
        np.minimum.at(low_z, pi, zb)
        z[s0:s0 + chunk] = np.minimum(z[s0:s0 + chunk], low_z)
    cut = np.isfinite(z0) & (z < z0 - 1e-9)
    info["points"] = int(len(x))
    if np.any(cut):
        d, keep = gentle_region_deviation(surface, np.c_[x[cut], y[cut], z[cut]], cc, w)
        if np.any(keep):
            best = float(np.max(d[keep]))
            low = max(low, best)
            high = max(high, best + z_err / f)
    return low, max(high, low), info


def _initial_zmap(stock: Stock, surface, path_pts: np.ndarray, reach: float, grid: float,
                  fill: ZMap | None = None) -> ZMap:
    """A z-map over the path footprint widened by ``reach``, clipped to the stock.

    ``fill`` (optional, a coarser map of the same initial stock): the exact stock top
    is computed only at the nodes within ``reach`` of the path in plan
    (:func:`~psk_verify.cut.zmap.near_path_mask`: the cost follows the path, not its
    bounding box); the other nodes take ``fill``'s value (its largest of the four
    nodes around), what a point outside this map would be answered with anyway.
    """
    lo = path_pts[:, :2].min(axis=0) - reach
    hi = path_pts[:, :2].max(axis=0) + reach
    if stock.box is not None:
        b = np.asarray(stock.box, float)
        lo, hi = np.maximum(lo, b[0, :2]), np.minimum(hi, b[1, :2])
    else:
        sb = np.asarray(surface.bounds(), float).reshape(2, 3)
        a = float(stock.allowance or 0.0)
        lo = np.maximum(lo, sb[0, :2] - a)
        hi = np.minimum(hi, sb[1, :2] + a)
    # align nodes to the grid origin so equal-spaced passes land on nodes
    lo = np.floor(lo / grid) * grid
    top = lambda X, Y: stock_top(stock, surface, X, Y)  # noqa: E731
    if fill is None:
        return ZMap.over(lo, hi, grid, top)
    return ZMap.over(lo, hi, grid, top, keep=lambda xs, ys: near_path_mask(xs, ys, path_pts[:, :2], reach),
                     fill=fill.lookup_max)
