"""The design surface ``S(u, v)`` and the design solid (paper eqs 1, 3; SPEC 2).

Two surfaces, both in the workpiece frame P (mm):

* :class:`Ellipsoid` -- the paper's example (section 6): the upper half (z >= 0) of the
  ellipsoid ``x²/a² + y²/b² + z²/c² = 1`` centred at P's origin, axes along x, y, z.
  The design solid is the half-ellipsoid with its flat base at z = 0.
* :class:`Plane` -- flat ground z = 0 with outward normal +z; the design solid is the
  box ``extent x [-depth, 0]``. Used for the analytic flat-ground scallop test.

Every surface offers analytic partials (:meth:`Surface.evaluate`), the unit outward
normal of eq 3 (:meth:`Surface.normal`), exact signed distances to the surface and to
the design solid, a watertight mesh of the solid with a proven faceting bound, a
height field (for z-map methods), and *planar sections* used by
:func:`psk_verify.geometry.toolpath.raster` to lay out "parallel, equally spaced" passes.

The exact point-to-ellipsoid distance follows D. Eberly, "Distance from a Point to an
Ellipse, an Ellipsoid, or a Hyperellipsoid" (Geometric Tools, 2013; rev. 2020),
vectorized: see :func:`ellipsoid_closest_point`.
"""
from __future__ import annotations
import functools
import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import ClassVar
import numpy as np
from .ellipsoid import ellipsoid_closest_point

__all__ = ['Surface', 'SolidMesh', 'Ellipsoid', 'Plane', 'SURFACE_KINDS']

SURFACE_KINDS = ("ellipsoid", "plane")
_FEED_AXES = {"x": 0, "y": 1}


def _feed_index(feed_axis: str) -> int:
    try:
        return _FEED_AXES[feed_axis]
    except KeyError:
        raise ValueError(f"feed_axis must be 'x' or 'y', got {feed_axis!r}") from None


def _box_signed_distance(points, lo, hi):
    """Exact signed distance to an axis-aligned box (positive outside)."""
    p = np.asarray(points, float)
    c = 0.5 * (lo + hi)
    h = 0.5 * (hi - lo)
    q = np.abs(p - c) - h
    outside = np.linalg.norm(np.maximum(q, 0.0), axis=-1)
    inside = np.minimum(np.max(q, axis=-1), 0.0)
    return outside + inside


@dataclass(frozen=True, eq=False)
class SolidMesh:
    """A triangle mesh of a design solid as plain arrays: ``vertices`` (n, 3) float64 mm,
    ``faces`` (m, 3) int64, outward winding, and ``metadata`` (``faceting_bound_mm``,
    ``inscribed``, ...). Geometry stays numpy only (issue 12): the scene, the cut and the
    report wrap these arrays in the mesh type each of them needs."""

    vertices: np.ndarray
    faces: np.ndarray
    metadata: dict

    def __post_init__(self):
        object.__setattr__(self, "vertices", np.array(self.vertices, np.float64))
        object.__setattr__(self, "faces", np.array(self.faces, np.int64))
        object.__setattr__(self, "metadata", dict(self.metadata))


# The box's corners, index 4*ix + 2*iy + iz (i = 0 at lo, 1 at hi), and its 12 outward
# triangles: the same arrays, in the same order, as ``trimesh.creation.box(bounds=...)``
# (test_surface checks it), so outputs built from a plane's solid are unchanged.
BOX_FACES = np.array([[1, 3, 0], [4, 1, 0], [0, 3, 2], [2, 4, 0], [1, 7, 3], [5, 1, 4],
                      [5, 7, 1], [3, 7, 2], [6, 4, 2], [2, 7, 6], [6, 5, 4], [7, 5, 6]], np.int64)


def box_vertices(lo, hi) -> np.ndarray:
    """The 8 corners of the box ``[lo, hi]`` in :data:`BOX_FACES`' order."""
    b = np.stack([np.asarray(lo, float), np.asarray(hi, float)])
    return np.array([[b[ix, 0], b[iy, 1], b[iz, 2]] for ix in (0, 1) for iy in (0, 1) for iz in (0, 1)])


# --------------------------------------------------------------------------------------
# Surfaces
# --------------------------------------------------------------------------------------
class Surface(ABC):
    """A parametric design surface ``S(u, v)`` in frame P with its design solid.

    Subclasses are frozen dataclasses. ``kind`` names the surface; ``u_range`` and
    ``v_range`` are the parameter ranges of :meth:`evaluate`.

    Sections (used by the raster): a *section* is the curve where the top surface
    meets the vertical plane ``{cross coordinate = level}``, the cross coordinate being
    y for ``feed_axis = "x"`` and x for ``feed_axis = "y"``. It is parametrized by a
    section parameter ``s`` increasing with the feed coordinate.
    """

    kind: ClassVar[str] = ""
    convex: ClassVar[bool] = False
    """True when ``surface_signed_distance``, where positive, is the distance to a convex
    set (then ``max(d, 0)`` is convex: its tangent planes bound it from below)."""

    @property
    @abstractmethod
    def u_range(self) -> tuple[float, float]: ...

    @property
    @abstractmethod
    def v_range(self) -> tuple[float, float]: ...

    @abstractmethod
    def evaluate(self, u, v):
        """``(S, S_u, S_v)``, arrays (..., 3), with analytic partials (eq 1)."""

    def normal(self, u, v):
        """Unit outward normal, eq 3: ``(S_u x S_v) / |S_u x S_v|``."""
        _, su, sv = self.evaluate(u, v)
        c = np.cross(su, sv)
        return c / np.linalg.norm(c, axis=-1, keepdims=True)

    @abstractmethod
    def surface_signed_distance(self, points):
        """``(dist, closest, normal)``: exact signed distance to the surface (positive on
        the normal side), the closest surface point and its unit outward normal."""

    @abstractmethod
    def solid_signed_distance(self, points):
        """Exact signed distance to the design solid (positive outside)."""

    @abstractmethod
    def solid_mesh(self, chord_tol_mm: float):
        """Watertight :class:`SolidMesh` of the design solid, faceting error <= chord_tol
        (any object with ``vertices``, ``faces`` and ``metadata`` will do, e.g. a trimesh)."""

    @abstractmethod
    def bounds(self):
        """``(lo, hi)``, arrays (3,), the axis-aligned bounds of the design solid."""

    @abstractmethod
    def height(self, x, y):
        """``(z, valid)``: the top surface height over plan points, and where it exists."""

    # -- sections, for the raster -----------------------------------------------------
    @abstractmethod
    def section_cross_range(self, feed_axis: str, max_tilt_rad: float | None, region_box):
        """``(lo, hi)`` of cross coordinates whose section meets the region, or None."""

    @abstractmethod
    def section_interval(self, feed_axis: str, level: float, max_tilt_rad: float | None, region_box):
        """``(s0, s1)`` of the section at ``level`` inside the region, or None if empty.

        The region is: normal within ``max_tilt_rad`` of +z (None: no limit) and plan
        point inside ``region_box`` ([[x0, y0], [x1, y1]], None: no limit)."""

    @abstractmethod
    def section_eval(self, feed_axis: str, level: float, s):
        """``(S, dS_ds, n)`` along the section at ``level``, arrays (len(s), 3)."""


def _validated_box(region_box):
    if region_box is None:
        return None
    b = np.asarray(region_box, float)
    if b.shape != (2, 2):
        raise ValueError(f"region_box must be [[x0, y0], [x1, y1]], got {region_box!r}")
    return b


def _interval_intersect(*intervals):
    lo, hi = -math.inf, math.inf
    for a, b in intervals:
        lo, hi = max(lo, a), min(hi, b)
    return (lo, hi) if lo <= hi else None


@dataclass(frozen=True)
class Ellipsoid(Surface):
    """Upper half of the ellipsoid ``x²/a² + y²/b² + z²/c² = 1`` (paper section 6).

    Parametrization (iso-v curves are the planar sections y = v)::

        S(u, v) = (-a w cos u, v, c w sin u),  w = sqrt(1 - v²/b²),
        u in [0, pi] (x increasing with u), v in [-b, b].

    With this orientation ``S_u x S_v = (-c w cos u, a c v / b², a w sin u)`` points
    away from the material (eq 3) and equals ``a c w`` times the implicit gradient
    ``(x/a², y/b², z/c²)``. At the poles v = ±b, ``w = 0``: ``S_u = 0`` and ``S_v`` is
    infinite, while the closed form of the normal above stays finite (``±y``).
    """

    semi_axes: tuple[float, float, float] = (25.0, 50.0, 20.0)
    kind: ClassVar[str] = "ellipsoid"
    convex: ClassVar[bool] = True  # outside, the distance to the (convex) solid ellipsoid

    def __post_init__(self):
        e = tuple(float(x) for x in np.asarray(self.semi_axes, float).reshape(-1))
        if len(e) != 3 or not all(math.isfinite(x) and x > 0 for x in e):
            raise ValueError(f"semi_axes must be three positive numbers, got {self.semi_axes!r}")
        object.__setattr__(self, "semi_axes", e)

    @property
    def u_range(self):
        return (0.0, math.pi)

    @property
    def v_range(self):
        b = self.semi_axes[1]
        return (-b, b)

    # -- parametric --------------------------------------------------------------------
    def evaluate(self, u, v):
        a, b, c = self.semi_axes
        u, v = np.broadcast_arrays(np.asarray(u, float), np.asarray(v, float))
        w = np.sqrt(np.maximum(1.0 - (v / b) ** 2, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            dw = -v / (b * b * w)
        cu, su_ = np.cos(u), np.sin(u)
        S = np.stack([-a * w * cu, v, c * w * su_], axis=-1)
        S_u = np.stack([a * w * su_, np.zeros_like(u), c * w * cu], axis=-1)
        S_v = np.stack([-a * dw * cu, np.ones_like(u), c * dw * su_], axis=-1)
        return S, S_u, S_v

    def normal(self, u, v):
        """Eq 3 in closed form: ``S_u x S_v = (-c w cos u, a c v/b², a w sin u)``, normalized."""
        a, b, c = self.semi_axes
        u, v = np.broadcast_arrays(np.asarray(u, float), np.asarray(v, float))
        w = np.sqrt(np.maximum(1.0 - (v / b) ** 2, 0.0))
        nvec = np.stack([-c * w * np.cos(u), a * c * v / (b * b), a * w * np.sin(u)], axis=-1)
        return nvec / np.linalg.norm(nvec, axis=-1, keepdims=True)

    # -- distances ---------------------------------------------------------------------
    def surface_signed_distance(self, points):
        """Exact signed distance to the ellipsoid ``x²/a²+y²/b²+z²/c² = 1`` (Eberly).

        The whole closed quadric is used; for a point with z >= 0 the closest point
        has z >= 0 (the closest point keeps the signs of the coordinates), so there it
        is also the distance to the upper half, the design surface. Accurate to about
        1e-12 mm relative to the size; vectorized over the points (timed by
        benchmarks/bench_surface_toolpath.py).
        """
        return ellipsoid_closest_point(points, self.semi_axes)

    def solid_signed_distance(self, points):
        """Exact signed distance to the half-ellipsoid solid ``E ∩ {z >= 0}``.

        * z >= 0, outside E: the closest point of E has z >= 0, so ``d = d_E``.
        * inside (z >= 0, inside E): ``d = -min(|d_E|, z)`` (the foot on z = 0 lies in
          the base disk because the disk is E's projection).
        * z < 0: the closest point is on the base disk (a point of the curved part
          with z > 0 has an outward normal with n_z > 0, which cannot point to
          z < 0): ``d = sqrt(z² + d_disk(x, y)²)``, ``d_disk`` the 2-D distance to
          the filled base ellipse (Eberly in 2-D).
        """
        p = np.asarray(points, float)
        a, b, c = self.semi_axes
        dE, _, _ = ellipsoid_closest_point(p, self.semi_axes)
        z = p[..., 2]
        out = np.where(dE > 0, dE, -np.minimum(-dE, z))
        below = z < 0
        if np.any(below):
            d2, _, _ = ellipsoid_closest_point(p[below][:, :2], (a, b))
            out[below] = np.hypot(z[below], np.maximum(d2, 0.0))
        return out

    # -- mesh ----------------------------------------------------------------------------
    def solid_mesh(self, chord_tol_mm: float = 0.01):
        """Watertight mesh of the half-ellipsoid, **inscribed** (every vertex on the
        true surface, so the mesh lies inside the solid: faceting never adds material).

        Built from the upper half of an octahedron subdivided ``n`` times (integer
        lattice ``|i| + |j| + k = n``, ``k >= 0``), projected to the unit sphere and
        mapped by ``diag(a, b, c)``; the base is a fan over the rim (z = 0 exactly).
        Bound: a flat triangle inscribed in the unit sphere with circumradius rho lies
        within ``delta = 1 - sqrt(1 - rho²)`` of the sphere; mapped by ``D`` its points
        lie within ``max_vertex |D v| * delta`` of the ellipsoid (along the ray from the
        centre), in both Hausdorff directions. ``n`` is the smallest with that bound
        <= ``chord_tol_mm`` over every triangle. The mesh carries
        ``metadata["faceting_bound_mm"]`` and ``metadata["inscribed"] = True``.
        """
        tol = float(chord_tol_mm)
        if not (math.isfinite(tol) and tol > 0):
            raise ValueError(f"chord_tol_mm must be positive, got {chord_tol_mm!r}")
        verts, faces, bound, n = _half_ellipsoid_mesh(self.semi_axes, tol)
        return SolidMesh(verts, faces, {"faceting_bound_mm": float(bound), "inscribed": True, "subdivisions": int(n)})

    def bounds(self):
        a, b, c = self.semi_axes
        return np.array([-a, -b, 0.0]), np.array([a, b, c])

    def height(self, x, y):
        a, b, c = self.semi_axes
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        arg = 1.0 - (x / a) ** 2 - (y / b) ** 2
        valid = arg >= 0
        return c * np.sqrt(np.where(valid, arg, 0.0)), valid

    # -- sections ------------------------------------------------------------------------
    def _tilt_plan_axes(self, max_tilt_rad):
        """Semi-axes (X_t, Y_t) of the plan ellipse where the normal is within the tilt.

        ``n_z >= cos(alpha)`` on the upper half is
        ``x²(1/a⁴ + T/(a²c²)) + y²(1/b⁴ + T/(b²c²)) <= T/c²``, ``T = tan²(alpha)``.
        """
        a, b, c = self.semi_axes
        if max_tilt_rad is None or max_tilt_rad >= math.pi / 2:
            return a, b
        T = math.tan(max_tilt_rad) ** 2
        rhs = T / c**2
        X = math.sqrt(rhs / (1 / a**4 + T / (a * a * c * c)))
        Y = math.sqrt(rhs / (1 / b**4 + T / (b * b * c * c)))
        return X, Y

    def _roles(self, feed_axis):
        fi = _feed_index(feed_axis)
        a, b, c = self.semi_axes
        return (fi, 1 - fi, (a, b)[fi], (a, b)[1 - fi], c)

    def section_cross_range(self, feed_axis, max_tilt_rad, region_box):
        fi, ci, A, B, c = self._roles(feed_axis)
        tilt = self._tilt_plan_axes(max_tilt_rad)
        Bt = tilt[ci]
        box = _validated_box(region_box)
        ivs = [(-B, B), (-Bt, Bt)]
        if box is not None:
            ivs.append((box[0, ci], box[1, ci]))
        return _interval_intersect(*ivs)

    def section_interval(self, feed_axis, level, max_tilt_rad, region_box):
        fi, ci, A, B, c = self._roles(feed_axis)
        L = float(level)
        if abs(L) >= B:
            return None  # a pole (single point, no feed direction) or off the surface
        w = math.sqrt(1.0 - (L / B) ** 2)
        Ft_axes = self._tilt_plan_axes(max_tilt_rad)
        At, Bt = Ft_axes[fi], Ft_axes[ci]
        ivs = [(-A * w, A * w)]
        if max_tilt_rad is not None and max_tilt_rad < math.pi / 2:
            if abs(L) > Bt:
                return None
            ft = At * math.sqrt(max(0.0, 1.0 - (L / Bt) ** 2))
            ivs.append((-ft, ft))
        box = _validated_box(region_box)
        if box is not None:
            if not (box[0, ci] <= L <= box[1, ci]):
                return None
            ivs.append((box[0, fi], box[1, fi]))
        iv = _interval_intersect(*ivs)
        if iv is None:
            return None
        # f = -A w cos s  ->  s = arccos(-f / (A w)), increasing with f
        s0, s1 = (math.acos(min(1.0, max(-1.0, -f / (A * w)))) for f in iv)
        return (s0, s1)

    def section_eval(self, feed_axis, level, s):
        fi, ci, A, B, c = self._roles(feed_axis)
        s = np.asarray(s, float)
        L = float(level)
        w = math.sqrt(max(0.0, 1.0 - (L / B) ** 2))
        f = -A * w * np.cos(s)
        z = c * w * np.sin(s)
        S = np.empty(s.shape + (3,))
        S[..., fi] = f
        S[..., ci] = L
        S[..., 2] = z
        dS = np.empty_like(S)
        dS[..., fi] = A * w * np.sin(s)
        dS[..., ci] = 0.0
        dS[..., 2] = c * w * np.cos(s)
        a, b, _ = self.semi_axes
        grad = S / np.array([a * a, b * b, c * c])
        n = grad / np.linalg.norm(grad, axis=-1, keepdims=True)
        return S, dS, n


@functools.lru_cache(maxsize=16)
def _half_ellipsoid_mesh(semi_axes, tol):
    """Cached (vertices, faces, bound, n) of :meth:`Ellipsoid.solid_mesh` (read-only)."""
    D = np.asarray(semi_axes, float)
    emax = float(D.max())
    n = max(2, int(math.ceil(1.2 / math.sqrt(2.0 * tol / emax))))
    while True:
        verts_unit, faces = half_octasphere(n)
        bound = _inscribed_bound(verts_unit, faces[:-4 * n], D)  # cap triangles only
        if bound <= tol or n > 4000:
            break
        n = int(math.ceil(n * max(1.05, math.sqrt(bound / tol))))
    verts = verts_unit * D
    verts.setflags(write=False)
    faces.setflags(write=False)
    return verts, faces, bound, n


def half_octasphere(n: int):
    """Unit-sphere vertices and faces of the subdivided upper half octahedron + base fan.

    The last ``4 n`` faces are the base fan (normal -z) around the origin vertex."""
    # lattice points |i| + |j| + k = n, k >= 0; vertices numbered in order of first use by the
    # faces (quadrants (+,+), (+,-), (-,+), (-,-); in each the upward triangles, then the
    # downward ones; corners in face order), vectorized; the order is pinned by
    # tests/test_surface_mesh_order.py
    ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    up = ii + jj <= n - 1
    dn = ii + jj <= n - 2
    iu, ju = ii[up], jj[up]
    idn, jdn = ii[dn], jj[dn]
    corner_i = np.concatenate([np.stack([iu, iu + 1, iu], 1), np.stack([idn + 1, idn + 1, idn], 1)])
    corner_j = np.concatenate([np.stack([ju, ju, ju + 1], 1), np.stack([jdn, jdn + 1, jdn + 1], 1)])
    keys_ijk = []
    for sx in (1, -1):
        for sy in (1, -1):
            keys_ijk.append(np.stack([sx * corner_i, sy * corner_j, n - corner_i - corner_j], -1))
    keys_ijk = np.concatenate(keys_ijk).reshape(-1, 3)  # (faces * 3, 3) in call order
    code = ((keys_ijk[:, 0] + n) * (2 * n + 1) + (keys_ijk[:, 1] + n)) * (n + 1) + keys_ijk[:, 2]
    _, first, inverse = np.unique(code, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")  # unique keys by first use
    rank = np.empty(len(order), np.int64)
    rank[order] = np.arange(len(order))
    lattice = keys_ijk[first[order]].astype(float)
    faces = rank[inverse.ravel()].reshape(-1, 3)
    unit = lattice / np.linalg.norm(lattice, axis=1, keepdims=True)
    # rim: k == 0, ordered by angle; base fan around an added centre vertex
    rim = np.nonzero(lattice[:, 2] == 0)[0]
    ang = np.arctan2(lattice[rim, 1], lattice[rim, 0])
    rim = rim[np.argsort(ang)]
    centre = len(unit)
    unit = np.vstack([unit, [0.0, 0.0, 0.0]])
    base = np.stack([np.full(rim.size, centre), np.roll(rim, -1), rim], axis=1)
    faces = np.vstack([faces, base])
    # orient every face outward: (face normal) . (centroid - interior point) > 0
    interior = np.array([0.0, 0.0, 0.25])
    tri = unit[faces]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.einsum("ij,ij->i", nrm, tri.mean(axis=1) - interior) < 0
    faces[flip] = faces[flip][:, ::-1]
    return unit, faces


def _inscribed_bound(unit, faces, D):
    """Max over triangles of ``max_vertex |D v| * (1 - sqrt(1 - rho²))`` (see solid_mesh)."""
    tri = unit[faces]
    la = np.linalg.norm(tri[:, 1] - tri[:, 2], axis=1)
    lb = np.linalg.norm(tri[:, 2] - tri[:, 0], axis=1)
    lc = np.linalg.norm(tri[:, 0] - tri[:, 1], axis=1)
    area2 = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    rho = la * lb * lc / (2.0 * area2)  # abc / (4 area), area2 = 2 area
    rho = np.minimum(rho, 1.0)
    delta = rho * rho / (1.0 + np.sqrt(1.0 - rho * rho))  # = 1 - sqrt(1 - rho²), stable
    scale = np.max(np.linalg.norm(tri * D, axis=2), axis=1)
    return float(np.max(scale * delta))


@dataclass(frozen=True)
class Plane(Surface):
    """Flat ground z = 0, outward normal +z; design solid ``extent x [-depth, 0]``.

    ``S(u, v) = (u, v, 0)``, ``u in [x0, x1]``, ``v in [y0, y1]``; ``S_u x S_v = +z``.
    Distances to the *surface* use the infinite plane (``dist = z``), distances to
    the *solid* use the box.
    """

    extent: tuple[tuple[float, float], tuple[float, float]] = ((-50.0, -50.0), (50.0, 50.0))
    depth: float = 10.0
    kind: ClassVar[str] = "plane"
    convex: ClassVar[bool] = True  # d = z, linear

    def __post_init__(self):
        ext = np.asarray(self.extent, float)
        if ext.shape != (2, 2) or not np.all(np.isfinite(ext)) or not np.all(ext[1] > ext[0]):
            raise ValueError(f"extent must be [[x0, y0], [x1, y1]] with x0 < x1, y0 < y1, got {self.extent!r}")
        dep = float(self.depth)
        if not (math.isfinite(dep) and dep > 0):
            raise ValueError(f"depth must be positive, got {self.depth!r}")
        object.__setattr__(self, "extent", tuple(tuple(float(x) for x in row) for row in ext))
        object.__setattr__(self, "depth", dep)

    @property
    def _ext(self):
        return np.asarray(self.extent, float)

    @property
    def u_range(self):
        e = self._ext
        return (e[0, 0], e[1, 0])

    @property
    def v_range(self):
        e = self._ext
        return (e[0, 1], e[1, 1])

    def evaluate(self, u, v):
        u, v = np.broadcast_arrays(np.asarray(u, float), np.asarray(v, float))
        S = np.stack([u, v, np.zeros_like(u)], axis=-1)
        S_u = np.broadcast_to(np.array([1.0, 0.0, 0.0]), S.shape).copy()
        S_v = np.broadcast_to(np.array([0.0, 1.0, 0.0]), S.shape).copy()
        return S, S_u, S_v

    def surface_signed_distance(self, points):
        p = np.asarray(points, float)
        closest = p.copy()
        closest[..., 2] = 0.0
        normal = np.zeros_like(p)
        normal[..., 2] = 1.0
        return p[..., 2].copy(), closest, normal

    def solid_signed_distance(self, points):
        lo, hi = self.bounds()
        return _box_signed_distance(points, lo, hi)

    def solid_mesh(self, chord_tol_mm: float = 0.01):
        """The box, exact (faceting error 0; trivially inscribed)."""
        lo, hi = self.bounds()
        return SolidMesh(box_vertices(lo, hi), BOX_FACES, {"faceting_bound_mm": 0.0, "inscribed": True})

    def bounds(self):
        e = self._ext
        return np.array([e[0, 0], e[0, 1], -self.depth]), np.array([e[1, 0], e[1, 1], 0.0])

    def height(self, x, y):
        e = self._ext
        x, y = np.broadcast_arrays(np.asarray(x, float), np.asarray(y, float))
        valid = (x >= e[0, 0]) & (x <= e[1, 0]) & (y >= e[0, 1]) & (y <= e[1, 1])
        return np.zeros_like(x), valid

    def section_cross_range(self, feed_axis, max_tilt_rad, region_box):
        fi = _feed_index(feed_axis)
        ci = 1 - fi
        e = self._ext
        ivs = [(e[0, ci], e[1, ci])]
        box = _validated_box(region_box)
        if box is not None:
            ivs.append((box[0, ci], box[1, ci]))
        return _interval_intersect(*ivs)

    def section_interval(self, feed_axis, level, max_tilt_rad, region_box):
        fi = _feed_index(feed_axis)
        ci = 1 - fi
        e = self._ext
        if not (e[0, ci] <= level <= e[1, ci]):
            return None
        ivs = [(e[0, fi], e[1, fi])]
        box = _validated_box(region_box)
        if box is not None:
            if not (box[0, ci] <= level <= box[1, ci]):
                return None
            ivs.append((box[0, fi], box[1, fi]))
        return _interval_intersect(*ivs)

    def section_eval(self, feed_axis, level, s):
        fi = _feed_index(feed_axis)
        s = np.asarray(s, float)
        S = np.zeros(s.shape + (3,))
        S[..., fi] = s
        S[..., 1 - fi] = float(level)
        dS = np.zeros_like(S)
        dS[..., fi] = 1.0
        n = np.zeros_like(S)
        n[..., 2] = 1.0
        return S, dS, n

