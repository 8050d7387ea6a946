"""The stock before cutting: its record (:class:`Stock`), its solid (:func:`stock_manifold`),
its top as heights (:func:`stock_top`) and the first z-map over the path (:func:`initial_zmap`).

Why one module: both methods of the cut start from the same stock, the manifold cut from its
solid and the z-map cut from its heights, and they must agree on it (an allowance stock is the
design solid grown by ``allowance``, a box stock its box, in the workpiece frame P). Every
Manifold built here is status-checked (:func:`~psk_verify.errors.checked_manifold`); a design
solid manifold3d refuses is bad input (``InputError``).
"""
from __future__ import annotations
from dataclasses import dataclass
import numpy as np
import manifold3d as m3d
from .zmap import near_path_mask  # the fine z-map's nodes near the path (the other zmap names below)
from ..errors import InputError, ManifoldError, checked_manifold
from .zmap import ZMap
from .polytopes import convex_hull, manifold_from_mesh, sphere_polytope

__all__ = ['Stock']


CLIP_GRID_MM = 0.25
"""Node spacing of the initial-stock map the flutes' clip planes are fitted to (``start_sweep``): half
the body map's: its range-maximum table holds ~log2(nx) log2(ny) copies of the map, so a finer
map costs memory for clip planes only slightly lower (the numbers: docs/decisions.md)."""

# ----------------------------------------------------------------------------- stock
@dataclass(frozen=True)
class Stock:
    """The in-process stock before cutting: the one stock record (the case reader,
    :func:`psk_verify.io.tables.read_stock`, builds it; the scene and the cut take it).

    ``allowance`` (mm, >= 0): the design solid grown by this distance (Minkowski
    sum with a ball). ``box``: ``[[x0, y0, z0], [x1, y1, z1]]`` in the workpiece
    frame P; when given, ``allowance`` is ignored.
    """

    allowance: float | None = 0.3
    box: np.ndarray | None = None


def _to_manifold(mesh) -> m3d.Manifold:
    """A manifold3d Manifold from a trimesh-like mesh (``vertices``, ``faces``) or a Manifold.

    The design solid can come from the user (a mesh part): one manifold3d refuses is bad
    input (``InputError``, exit 2), checked the same way on manifold3d 3.x and 4.x."""
    if isinstance(mesh, m3d.Manifold):
        return checked_manifold(mesh, "the design solid")
    try:
        return manifold_from_mesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), "the design solid")
    except ManifoldError as exc:
        raise InputError("design surface", None, f"solid mesh is not a valid manifold ({exc.status})") from None


def _box_manifold(lo, hi) -> m3d.Manifold:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return checked_manifold(m3d.Manifold.cube(list(hi - lo)).translate(list(lo)), f"the box {lo} .. {hi}")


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
    part's (docs/decisions.md).
    """
    if stock.box is not None:
        lo, hi = np.asarray(stock.box, float)
        if region is not None:
            lo, hi = np.maximum(lo, region[0]), np.minimum(hi, region[1])
            if np.any(hi <= lo):
                return m3d.Manifold().as_original()
        return checked_manifold(_box_manifold(lo, hi).as_original(), "the stock box")
    solid = _to_manifold(surface.solid_mesh(chord_mm))
    a = float(stock.allowance or 0.0)
    if region is not None:
        grow = a + max(1.0, a)  # the margin keeps the clip faces' sums strictly outside the region
        solid = solid ^ _box_manifold(np.asarray(region[0], float) - grow, np.asarray(region[1], float) + grow)
    if a:
        pts, _, _ = sphere_polytope(a, max(chord_mm, 0.02 * a))
        if getattr(surface, "kind", None) == "mesh" and surface.convex:
            solid = _convex_minkowski(solid, pts)
        else:
            solid = solid.minkowski_sum(convex_hull(pts))
    if region is not None:
        solid = solid ^ _box_manifold(region[0], region[1])
    return checked_manifold(solid.as_original(), "the stock")


def _convex_minkowski(solid: m3d.Manifold, pts: np.ndarray) -> m3d.Manifold:
    """``solid (+) hull(pts)`` for a convex ``solid``: the hull of the pairwise sums of the
    vertices, exact for two convex polytopes. For a mesh design solid (issue 13) manifold3d's
    ``minkowski_sum`` took minutes on a 65k-triangle convex mesh (it did not take its convex
    path), the hull 1.5 s (docs/decisions.md)."""
    V = np.asarray(solid.to_mesh().vert_properties, float)[:, :3]
    if not len(V):
        return solid
    return convex_hull((V[:, None, :] + np.asarray(pts, float)[None, :, :]).reshape(-1, 3))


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


def initial_zmap(stock: Stock, surface, path_pts: np.ndarray, reach: float, grid: float,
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
