"""Height-field (z-map) cut: the second, independent method, and the in-process stock.

The stock is a height field ``Z[iy, ix]`` on a regular grid (spacing ``g``) in
the workpiece frame P: material is everything below ``Z`` (``-inf``: none).
The ball sweeps a **capsule** between consecutive samples of the ball-centre
path (not balls at the steps only, which leave a feed-direction cusp of
``R - sqrt(R^2 - (p/2)^2)`` = 0.0125 mm at p = 0.5 mm spacing); a cut lowers
every node to the capsule's lowest point on the node's vertical line,
computed in closed form (two spheres and the lateral cylinder, whose end
disks lie inside the spheres). Node heights are therefore exact; between
nodes the field is not interpolated (errors: see :func:`zmap_sampling_error`).

The z-map assumes the tool clears the column above the ball (true for a
ball-end mill whose flutes reach the stock top, false when the shank is
buried: that case is exactly what :func:`body_penetration` reports, against the
stock as it was *before* the move).
"""
from __future__ import annotations

import numpy as np

from ..parallel import default_threads, for_blocks
from ..geometry.rotations import minimal_rotation_from_z

__all__ = [
    "ZMap",
    "capsule_bottom",
    "body_surface_points",
    "zmap_sampling_error",
    "RangeMax",
    "dilated_max",
    "near_path_mask",
]


def capsule_bottom(px, py, c0, c1, radius, start_ball=True):
    """Lowest z of the capsule ``seg(c0, c1) (+) ball(radius)`` on vertical lines.

    ``px, py`` (...,) broadcast with ``c0, c1`` (..., 3). Returns z (...,), ``+inf``
    where the line misses the capsule. Exact: the capsule is the union of the
    two end balls and the finite cylinder, and a lowest point on an end disk
    lies inside an end ball. ``start_ball`` (bool, or broadcast with the
    segments): where False the ball at ``c0`` is left out (a path's previous
    segment, which ended there, has it).
    """
    px = np.asarray(px, float)
    py = np.asarray(py, float)
    c0 = np.asarray(c0, float)
    c1 = np.asarray(c1, float)
    R2 = float(radius) ** 2
    out = np.full(np.broadcast_shapes(px.shape, c0.shape[:-1]), np.inf)
    start = np.asarray(start_ball, bool)
    for c, use in ((c0, start), (c1, None)):  # use: where the ball counts (None: everywhere)
        if use is not None and not use.any():
            continue
        r2 = (px - c[..., 0]) ** 2 + (py - c[..., 1]) ** 2
        z = c[..., 2] - np.sqrt(np.maximum(R2 - r2, 0.0))
        hit = r2 <= R2 if use is None else (r2 <= R2) & use
        out = np.where(hit, np.minimum(out, z), out)
    d = c1 - c0
    L = np.linalg.norm(d, axis=-1)
    Ls = np.where(L > 0, L, 1.0)
    u = d / Ls[..., None]
    qx = px - c0[..., 0]
    qy = py - c0[..., 1]
    qz = -c0[..., 2]
    qu = qx * u[..., 0] + qy * u[..., 1] + qz * u[..., 2]
    A = 1.0 - u[..., 2] ** 2
    B = qz - qu * u[..., 2]
    C = qx * qx + qy * qy + qz * qz - qu * qu - R2
    disc = B * B - A * C
    ok = (A > 1e-12) & (L > 0) & (disc >= 0)
    As = np.where(ok, A, 1.0)
    z = (-B - np.sqrt(np.where(ok, disc, 0.0))) / As
    t = (qu + z * u[..., 2]) / Ls  # axial parameter of the lowest lateral point, in units of L
    ok &= (t >= 0.0) & (t <= 1.0)
    return np.where(ok, np.minimum(out, z), out)


def body_surface_points(z_from: float, z_to: float, radius: float, spacing: float) -> np.ndarray:
    """Points on the surface of the cylinder ``z_from..z_to`` of ``radius`` (tool frame).

    Lateral surface, bottom and top disks, no two neighbours farther apart than
    ``spacing``. Returns (K, 3).
    """
    n_ang = max(8, int(np.ceil(2 * np.pi * radius / spacing)))
    n_ax = max(2, int(np.ceil((z_to - z_from) / spacing)) + 1)
    a = np.linspace(0, 2 * np.pi, n_ang, endpoint=False)
    zz = np.linspace(z_from, z_to, n_ax)
    lat = np.stack(np.broadcast_arrays(radius * np.cos(a)[None, :], radius * np.sin(a)[None, :], zz[:, None]), -1).reshape(-1, 3)
    rings = [np.zeros((1, 2))]
    n_rad = max(1, int(np.ceil(radius / spacing)))
    for r in np.linspace(0, radius, n_rad + 1)[1:]:
        m = max(8, int(np.ceil(2 * np.pi * r / spacing)))
        b = np.linspace(0, 2 * np.pi, m, endpoint=False)
        rings.append(np.c_[r * np.cos(b), r * np.sin(b)])
    disk = np.concatenate(rings)
    caps = [np.c_[disk, np.full(len(disk), z)] for z in (z_from, z_to)]
    return np.concatenate([lat] + caps)


def zmap_sampling_error(grid_mm: float, slope_tan: float) -> float:
    """Vertical error bound of a node-sampled height field between nodes.

    The highest (or lowest) point of a surface of slope at most ``slope_tan``
    lies within ``g / sqrt(2)`` (half a cell diagonal) of a node, so the node
    values miss it by at most ``g / sqrt(2) * slope_tan``. On a flank of slope
    angle phi the vertical error converts to ``~ g tan(phi)`` along z
    (0.087 mm at 60 deg for g = 0.05, the issue's figure).
    """
    return float(grid_mm) / np.sqrt(2.0) * float(slope_tan)


class ZMap:
    """A height field over ``[x0, x0 + (nx-1) g] x [y0, y0 + (ny-1) g]`` in P.

    ``z`` (ny, nx): material top at each node, ``-inf`` where there is none.
    A working buffer (mutable): :meth:`cut_segments` lowers it in place.
    """

    def __init__(self, x0: float, y0: float, grid: float, z: np.ndarray):
        self.x0 = float(x0)
        self.y0 = float(y0)
        self.g = float(grid)
        self.z = np.asarray(z, float)
        self.ny, self.nx = self.z.shape

    @classmethod
    def over(cls, lo_xy, hi_xy, grid: float, top, block_nodes: int = 100_000, threads: int | None = None,
             keep=None, fill=None) -> "ZMap":
        """A grid covering ``lo_xy..hi_xy``; ``top(x, y) -> z`` gives the initial stock (node-wise).

        ``top`` is called on blocks of whole rows of about ``block_nodes`` nodes:
        an exact stock top (Newton on a signed distance) needs a dozen
        temporaries per node, 0.5 GB for the 1M nodes of a 4k-step path at once.
        ``keep(xs, ys) -> (ny, nx) bool`` (optional): only those nodes get ``top``;
        the others get ``fill(x, y)`` (1-D arrays; default ``-inf``), for maps whose
        exact values matter only near a path (:func:`near_path_mask`).
        """
        nx = int(np.floor((hi_xy[0] - lo_xy[0]) / grid)) + 1
        ny = int(np.floor((hi_xy[1] - lo_xy[1]) / grid)) + 1
        x = lo_xy[0] + grid * np.arange(nx)
        y = lo_xy[1] + grid * np.arange(ny)
        z = np.empty((ny, nx))
        mask = None if keep is None else np.asarray(keep(x, y), bool)

        def rows_of(a: int, b: int) -> None:
            X, Y = np.meshgrid(x, y[a:b])
            if mask is None:
                z[a:b] = np.asarray(top(X, Y), float)
                return
            m = mask[a:b]
            zb = np.empty(X.shape)
            if m.any():
                zb[m] = np.asarray(top(X[m], Y[m]), float)
            if not m.all():
                zb[~m] = -np.inf if fill is None else np.asarray(fill(X[~m], Y[~m]), float)
            z[a:b] = zb

        # row blocks on both cores (``top`` is a pure function of the nodes: the map does not
        # depend on the blocking)
        for_blocks(rows_of, ny, max(1, block_nodes // max(nx, 1)), threads)
        return cls(lo_xy[0], lo_xy[1], grid, z)

    @property
    def xs(self) -> np.ndarray:
        return self.x0 + self.g * np.arange(self.nx)

    @property
    def ys(self) -> np.ndarray:
        return self.y0 + self.g * np.arange(self.ny)

    def copy(self) -> "ZMap":
        return ZMap(self.x0, self.y0, self.g, self.z.copy())

    def cut_segments(self, c0: np.ndarray, c1: np.ndarray, radius: float, chunk_cells: int = 250_000,
                     threads: int | None = None, continues: bool = False) -> None:
        """Lower the field by the capsules ``seg(c0[k], c1[k]) (+) ball(radius)`` (in place).

        Vectorized over segments in chunks whose windows hold about
        ``chunk_cells`` nodes (a dozen float64 temporaries each, so the chunk bounds
        the memory; much larger chunks are slower too: docs/decisions.md); the order of
        the segments does not matter (min). A segment that starts where the one
        before it ended skips its start ball (that one's end ball, over the same
        nodes, is the same set: the field is bit-identical); ``continues``: the
        first segment starts where the last one of the previous call ended.
        """
        c0 = np.atleast_2d(np.asarray(c0, float))
        c1 = np.atleast_2d(np.asarray(c1, float))
        if len(c0) == 0:
            return
        start_ball = np.r_[not continues, np.any(c0[1:] != c1[:-1], axis=1)]
        lo = np.minimum(c0, c1)[:, :2] - radius
        hi = np.maximum(c0, c1)[:, :2] + radius
        ix0 = np.clip(np.ceil((lo[:, 0] - self.x0) / self.g), 0, self.nx).astype(int)
        ix1 = np.clip(np.floor((hi[:, 0] - self.x0) / self.g) + 1, 0, self.nx).astype(int)
        iy0 = np.clip(np.ceil((lo[:, 1] - self.y0) / self.g), 0, self.ny).astype(int)
        iy1 = np.clip(np.floor((hi[:, 1] - self.y0) / self.g) + 1, 0, self.ny).astype(int)
        wx = np.maximum(ix1 - ix0, 0)
        wy = np.maximum(iy1 - iy0, 0)
        # windows padded to the chunk's largest: (K, wy, wx) arrays, per-segment values broadcast
        zflat = self.z.reshape(-1)
        n = len(c0)
        wmax = max(int(wx.max()) * int(wy.max()), 1)
        nthreads = default_threads() if threads is None else max(1, int(threads))
        step = max(1, min(chunk_cells // wmax, -(-n // nthreads)))  # at least one chunk per thread
        starts = list(range(0, n, step))
        found: list = [None] * len(starts)

        def chunks(a: int, b: int) -> None:  # the capsules' bottoms, on both cores
            for k in range(a, b):
                sl = slice(starts[k], min(n, starts[k] + step))
                W, H = int(wx[sl].max()), int(wy[sl].max())
                if W == 0 or H == 0:
                    continue
                jx = ix0[sl, None, None] + np.arange(W)[None, None, :]
                jy = iy0[sl, None, None] + np.arange(H)[None, :, None]
                inside = (jx < ix1[sl, None, None]) & (jy < iy1[sl, None, None])
                zb = capsule_bottom(self.x0 + self.g * jx, self.y0 + self.g * jy, c0[sl, None, None, :],
                                    c1[sl, None, None, :], radius, start_ball[sl, None, None])
                hit = inside & np.isfinite(zb)
                found[k] = ((np.broadcast_to(jy, hit.shape) * self.nx + np.broadcast_to(jx, hit.shape))[hit], zb[hit])

        for_blocks(chunks, len(starts), 1, threads)
        for f in found:  # lowered here, one chunk at a time (min is order-free)
            if f is not None:
                np.minimum.at(zflat, f[0], f[1])

    def lookup_max(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Largest node height among the (up to) four nodes around each (x, y).

        Conservative for the material top between nodes up to the sampling
        error; ``-inf`` outside the grid.
        """
        fx = (np.asarray(x, float) - self.x0) / self.g
        fy = (np.asarray(y, float) - self.y0) / self.g
        i0 = np.floor(fx).astype(int)
        j0 = np.floor(fy).astype(int)
        out = np.full(np.shape(fx), -np.inf)
        for di in (0, 1):
            for dj in (0, 1):
                i = i0 + di
                j = j0 + dj
                ok = (i >= 0) & (i < self.nx) & (j >= 0) & (j < self.ny)
                v = np.where(ok, self.z[np.clip(j, 0, self.ny - 1), np.clip(i, 0, self.nx - 1)], -np.inf)
                out = np.maximum(out, v)
        return out


def near_path_mask(xs: np.ndarray, ys: np.ndarray, path_xy: np.ndarray, reach: float) -> np.ndarray:
    """``(ny, nx)`` bool: the grid nodes within (at least) ``reach`` in plan of the polyline
    ``path_xy`` (K, 2) -- a superset: every node within ``reach`` of a segment is True.

    The segments are sampled at spacing ``s <= reach / 2`` and every node within
    ``reach + s / 2`` of a sample is marked (a node within ``reach`` of a segment is
    within ``reach + s / 2`` of its nearest sample), row by row as x-intervals, so the
    work is the samples times the rows of a disc: proportional to the path's length,
    not to its bounding box.
    """
    xs = np.asarray(xs, float)
    ys = np.asarray(ys, float)
    nx, ny = len(xs), len(ys)
    mask = np.zeros((ny, nx), bool)
    P = np.asarray(path_xy, float).reshape(-1, 2)
    if not len(P) or nx == 0 or ny == 0:
        return mask
    s = 0.5 * float(reach) if reach > 0 else 1.0
    seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
    k = np.maximum(1, np.ceil(seg / s)).astype(int)
    seg_of = np.repeat(np.arange(len(seg)), k)
    frac = (np.arange(len(seg_of)) - np.repeat(np.cumsum(k) - k, k)) / np.repeat(k, k)
    samples = np.concatenate([P[seg_of] + frac[:, None] * (P[seg_of + 1] - P[seg_of]), P[-1:]])
    r = float(reach) + 0.5 * s + 1e-9 * (1.0 + float(reach))  # the margin: rounding of the interval ends
    x0, y0 = xs[0], ys[0]
    g = (xs[-1] - x0) / (nx - 1) if nx > 1 else ((ys[-1] - y0) / (ny - 1) if ny > 1 else 1.0)
    diff = np.zeros(ny * (nx + 1), np.int64)  # interval starts +1, ends -1, row by row (flat)
    n_rows = int(np.ceil(r / g)) + 1
    dj = np.arange(-n_rows, n_rows + 1)
    for a in range(0, len(samples), 4096):  # bounded temporaries: 4096 samples x the disc's rows
        c = samples[a:a + 4096]
        j = np.round((c[:, 1] - y0) / g).astype(np.int64)[:, None] + dj[None, :]
        dy = ys[np.clip(j, 0, ny - 1)] - c[:, 1:2]
        half2 = r * r - dy * dy
        ok = (j >= 0) & (j < ny) & (half2 >= 0)
        half = np.sqrt(np.where(ok, half2, 0.0))
        i0 = np.clip(np.ceil((c[:, :1] - half - x0) / g), 0, nx).astype(np.int64)
        i1 = np.clip(np.floor((c[:, :1] + half - x0) / g) + 1, 0, nx).astype(np.int64)
        ok &= i1 > i0
        # integer counts (exact in any order): bincount, ~10x faster than np.add.at at 10^5 samples
        diff += np.bincount(j[ok] * (nx + 1) + i0[ok], minlength=len(diff))
        diff -= np.bincount(j[ok] * (nx + 1) + i1[ok], minlength=len(diff))
    return np.cumsum(diff.reshape(ny, nx + 1)[:, :nx], axis=1) > 0


def posed_points(points_tool: np.ndarray, cl: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Tool-frame points (K, 3) at poses (P, 3)+(P, 3) -> (P, K, 3) in the workpiece frame.

    Axisymmetric bodies: the twist about the axis does not matter, so the
    minimal rotation e_z -> axis places them.
    """
    M = minimal_rotation_from_z(axis)
    return cl[:, None, :] + np.einsum("pij,kj->pki", M, points_tool)


class RangeMax:
    """Largest node height over axis-aligned plan rectangles, O(1) per query (2-D sparse table).

    Built once from a height field (e.g. the initial stock, which bounds the
    in-process stock from above). Queries are vectorized.
    """

    def __init__(self, zmap: ZMap):
        self.x0, self.y0, self.g = zmap.x0, zmap.y0, zmap.g
        z = np.where(np.isfinite(zmap.z), zmap.z, -np.inf)
        self.ny, self.nx = z.shape
        self.levels: dict[tuple[int, int], np.ndarray] = {}
        row = [z]
        kx = 0
        while (1 << (kx + 1)) <= self.nx:
            a = row[-1]
            h = 1 << kx
            row.append(np.maximum(a[:, :-h], a[:, h:]))
            kx += 1
        for i, a in enumerate(row):
            self.levels[(i, 0)] = a
            ky = 0
            while (1 << (ky + 1)) <= self.ny:
                b = self.levels[(i, ky)]
                h = 1 << ky
                self.levels[(i, ky + 1)] = np.maximum(b[:-h, :], b[h:, :])
                ky += 1

    def query(self, lo_xy: np.ndarray, hi_xy: np.ndarray) -> np.ndarray:
        """Max height over the nodes in ``[lo, hi]`` widened to the enclosing nodes; ``-inf`` if outside."""
        lo_xy = np.atleast_2d(lo_xy)
        hi_xy = np.atleast_2d(hi_xy)
        fi0 = np.floor((lo_xy[:, 0] - self.x0) / self.g)
        fi1 = np.ceil((hi_xy[:, 0] - self.x0) / self.g)
        fj0 = np.floor((lo_xy[:, 1] - self.y0) / self.g)
        fj1 = np.ceil((hi_xy[:, 1] - self.y0) / self.g)
        outside = (fi1 < 0) | (fj1 < 0) | (fi0 > self.nx - 1) | (fj0 > self.ny - 1)
        i0 = np.clip(fi0, 0, self.nx - 1).astype(int)
        i1 = np.clip(fi1, 0, self.nx - 1).astype(int)
        j0 = np.clip(fj0, 0, self.ny - 1).astype(int)
        j1 = np.clip(fj1, 0, self.ny - 1).astype(int)
        i1 = np.maximum(i1, i0)
        j1 = np.maximum(j1, j0)
        kx = np.floor(np.log2(i1 - i0 + 1)).astype(int)
        ky = np.floor(np.log2(j1 - j0 + 1)).astype(int)
        out = np.full(len(i0), -np.inf)
        for key in set(zip(kx.tolist(), ky.tolist())):
            sel = (kx == key[0]) & (ky == key[1])
            T = self.levels[key]
            a0, a1 = i0[sel], i1[sel] - (1 << key[0]) + 1
            b0, b1 = j0[sel], j1[sel] - (1 << key[1]) + 1
            out[sel] = np.maximum(np.maximum(T[b0, a0], T[b0, a1]), np.maximum(T[b1, a0], T[b1, a1]))
        return np.where(outside, -np.inf, out)


def dilated_max(range_max: RangeMax, zmap: ZMap, radius: float, margin: float = 0.0) -> ZMap:
    """A height field whose node value bounds the heights of ``zmap`` over ``radius`` around it.

    Node ``(x, y)`` holds ``range_max`` over the plan box ``[x, y] +- (radius + g)``
    plus ``margin``, on ``zmap``'s grid padded so that every box reaching the
    grid has a node: for any point ``c`` and any ``r <= radius``, each of the
    four nodes around ``c`` (:meth:`ZMap.lookup_max`) bounds the box
    ``c +- r``, which lies inside that node's box. ``-inf`` where a box misses
    the grid. One query per node, once; then O(1) per bound.
    """
    g = zmap.g
    pad = int(np.ceil((radius + g) / g)) + 1
    xs = zmap.x0 + g * np.arange(-pad, zmap.nx + pad)
    ys = zmap.y0 + g * np.arange(-pad, zmap.ny + pad)
    X, Y = np.meshgrid(xs, ys)
    c = np.c_[X.ravel(), Y.ravel()]
    h = radius + g
    z = range_max.query(c - h, c + h) + margin
    return ZMap(xs[0], ys[0], g, z.reshape(X.shape))
