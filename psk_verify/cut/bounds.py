"""The excess side of the deviation: how much material is left, bounded from both methods.

:func:`excess_bounds` turns a method's deviation statistics and its sampling error into a
``(low, high)`` bracket of the largest excess (the manifold's faceting is one-sided: it adds
excess, never gouge). :func:`refine_zmap_excess` re-reads the z-map's excess on a finer grid
(``REFINE_FACTOR``) near where the coarse map found it, so the bracket is tight where the
scallop tolerance is judged, without paying the fine grid over the whole footprint.
``FLUTE_GOUGE_MARGIN_MM`` tells a flute's gouge from the ball's in the headline.
"""
from __future__ import annotations
import numpy as np
from .deviation import DeviationStats, gentle_region_deviation
from .zmap import ZMap, capsule_bottom
from .stock import Stock, stock_top

__all__ = ['excess_bounds', 'refine_zmap_excess']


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
