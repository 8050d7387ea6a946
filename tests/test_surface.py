"""Design surface: parametrization, normals, exact distances, solid mesh, case reading.

Every check compares with an independent computation: finite differences, the
implicit gradient, brute-force sampling refined by scipy.optimize, analytic volumes.
"""
import math

import numpy as np
import pytest
import trimesh
from scipy.optimize import minimize

from psk_verify.io.casefile import CaseDocument
from psk_verify.errors import InputError
from psk_verify.geometry.surface import Ellipsoid, Plane
from psk_verify.io.tables import read_surface
from psk_verify.geometry.ellipsoid import ellipsoid_closest_point

AXES = (25.0, 50.0, 20.0)
E = Ellipsoid(AXES)


def _grid(n=9, margin=0.05):
    u = np.linspace(margin, math.pi - margin, n)
    v = np.linspace(-0.95 * AXES[1], 0.95 * AXES[1], n)
    return np.meshgrid(u, v, indexing="ij")


def test_points_lie_on_the_implicit_surface_upper_half():
    u, v = _grid()
    S, _, _ = E.evaluate(u, v)
    a, b, c = AXES
    assert np.allclose((S[..., 0] / a) ** 2 + (S[..., 1] / b) ** 2 + (S[..., 2] / c) ** 2, 1.0, atol=1e-14)
    assert np.all(S[..., 2] >= 0)
    assert np.allclose(S[..., 1], v)  # iso-v curves are the sections y = v


def test_partials_match_central_differences():
    u, v = _grid()
    _, Su, Sv = E.evaluate(u, v)
    h = 1e-6
    fd_u = (E.evaluate(u + h, v)[0] - E.evaluate(u - h, v)[0]) / (2 * h)
    fd_v = (E.evaluate(u, v + h)[0] - E.evaluate(u, v - h)[0]) / (2 * h)
    assert np.allclose(Su, fd_u, atol=1e-7)
    assert np.allclose(Sv, fd_v, atol=1e-7)


def test_normal_is_unit_outward_and_equals_the_implicit_gradient():
    u, v = _grid()
    n = E.normal(u, v)
    S, Su, Sv = E.evaluate(u, v)
    a, b, c = AXES
    grad = S / np.array([a * a, b * b, c * c])
    grad /= np.linalg.norm(grad, axis=-1, keepdims=True)
    assert np.allclose(np.linalg.norm(n, axis=-1), 1.0, atol=1e-14)
    assert np.allclose(n, grad, atol=1e-12)  # outward: same direction as the gradient
    # and it is eq 3 literally: the normalized cross product of the partials
    cr = np.cross(Su, Sv)
    assert np.allclose(n, cr / np.linalg.norm(cr, axis=-1, keepdims=True), atol=1e-12)
    # stepping along n leaves the solid
    out = S + 1e-3 * n
    assert np.all((out[..., 0] / a) ** 2 + (out[..., 1] / b) ** 2 + (out[..., 2] / c) ** 2 > 1)


def test_normal_at_the_poles_is_finite():
    n = E.normal(np.array([0.3, 2.0]), np.array([AXES[1], -AXES[1]]))
    assert np.allclose(n, [[0, 1, 0], [0, -1, 0]])


def _brute_distance(p, axes, n=400):
    """Unsigned distance from p to the full ellipsoid by dense sampling + BFGS refinement."""
    a, b, c = axes
    th = np.linspace(0, math.pi, n)
    ph = np.linspace(-math.pi, math.pi, 2 * n)
    T, Ph = np.meshgrid(th, ph, indexing="ij")

    def pt(t, f):
        return np.stack([a * np.sin(t) * np.cos(f), b * np.sin(t) * np.sin(f), c * np.cos(t)], axis=-1)

    d2 = np.sum((pt(T, Ph) - p) ** 2, axis=-1)
    k = np.unravel_index(np.argmin(d2), d2.shape)
    res = minimize(lambda x: np.sum((pt(x[0], x[1]) - p) ** 2), [T[k], Ph[k]], method="Nelder-Mead",
                   options={"xatol": 1e-13, "fatol": 1e-20, "maxiter": 4000})
    return math.sqrt(min(res.fun, d2[k]))


SPECIAL = np.array([
    [0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, -3],   # centre, inside on axes
    [10, 5, 0], [-3, 7, 0], [24.0, 0, 0], [0, 49.0, 0],      # inside on the base plane
    [30, 0, 0], [0, 0, 30], [0, -60, 0], [0, 70, 40],        # outside on axes / planes
    [12, -20, 15], [-40, 30, 25], [5, 5, 19.9], [0.1, 0.1, 0.1],
    [25, 0, 0], [0, 0, 20],                                  # on the surface
], dtype=float)


@pytest.mark.parametrize("p", list(SPECIAL) + list(np.random.default_rng(7).uniform(-60, 60, (12, 3))))
def test_exact_distance_matches_brute_force(p):
    d, c, n = E.surface_signed_distance(p[None])
    a, b, cc = AXES
    inside = (p[0] / a) ** 2 + (p[1] / b) ** 2 + (p[2] / cc) ** 2 < 1
    brute = _brute_distance(p, AXES)
    assert abs(abs(d[0]) - brute) < 1e-7
    assert (d[0] < 0) == inside or abs(d[0]) < 1e-12
    # the closest point is on the surface and p = closest + d n
    assert abs((c[0, 0] / a) ** 2 + (c[0, 1] / b) ** 2 + (c[0, 2] / cc) ** 2 - 1) < 1e-14
    assert np.allclose(p, c[0] + d[0] * n[0], atol=1e-11)
    assert abs(np.linalg.norm(n[0]) - 1) < 1e-14


def test_distance_on_rays_is_exact_for_a_sphere():
    # a sphere is an ellipsoid with equal axes: distance = |p| - R (independent answer)
    rng = np.random.default_rng(1)
    p = rng.normal(size=(2000, 3)) * rng.uniform(0, 20, (2000, 1))
    p[:3] = [[0, 0, 0], [0, 0, 4], [3, 0, 0]]
    d, c, n = ellipsoid_closest_point(p, (7.0, 7.0, 7.0))
    assert np.allclose(d, np.linalg.norm(p, axis=1) - 7.0, atol=1e-12)
    assert np.allclose(np.linalg.norm(c, axis=1), 7.0, atol=1e-12)


def test_distance_is_accurate_for_offset_surface_points():
    # points built as S + h n have signed distance h exactly (|h| below the smallest
    # radius of curvature, so the offset point's closest point is S)
    rng = np.random.default_rng(2)
    u = rng.uniform(0.01, math.pi - 0.01, 5000)
    v = rng.uniform(-49.9, 49.9, 5000)
    S, _, _ = E.evaluate(u, v)
    n = E.normal(u, v)
    h = rng.uniform(-7.5, 30.0, 5000)  # min radius of curvature is c²/b = 8 mm
    d, c, nn = E.surface_signed_distance(S + h[:, None] * n)
    assert np.max(np.abs(d - h)) < 1e-9
    assert np.max(np.abs(c - S)) < 1e-8
    assert np.max(np.abs(nn - n)) < 1e-9


def test_one_million_points_in_reasonable_time():
    rng = np.random.default_rng(3)
    p = rng.uniform(-60, 60, (1_000_000, 3))
    d, c, n = E.surface_signed_distance(p)
    a, b, cc = AXES
    assert np.max(np.abs((c[:, 0] / a) ** 2 + (c[:, 1] / b) ** 2 + (c[:, 2] / cc) ** 2 - 1)) < 1e-13
    assert np.max(np.abs(p - c - d[:, None] * n)) < 1e-10


def _brute_solid_distance(p):
    """Distance to the half-ellipsoid boundary (cap z >= 0 plus base disk), brute force."""
    a, b, c = AXES
    n = 300
    th = np.linspace(0, math.pi / 2, n)  # polar angle from +z
    ph = np.linspace(-math.pi, math.pi, 2 * n)
    T, Ph = np.meshgrid(th, ph, indexing="ij")

    def cap(t, f):
        t = np.clip(t, 0, math.pi / 2)
        return np.stack([a * np.sin(t) * np.cos(f), b * np.sin(t) * np.sin(f), c * np.cos(t)], axis=-1)

    def disk(rho, f):
        rho = np.clip(rho, 0, 1)
        return np.stack([a * rho * np.cos(f), b * rho * np.sin(f), 0 * rho], axis=-1)

    best = math.inf
    for fun in (cap, disk):
        X0 = T if fun is cap else np.meshgrid(np.linspace(0, 1, n), ph, indexing="ij")[0]
        d2 = np.sum((fun(X0, Ph) - p) ** 2, axis=-1)
        k = np.unravel_index(np.argmin(d2), d2.shape)
        res = minimize(lambda x: np.sum((fun(x[0], x[1]) - p) ** 2), [X0[k], Ph[k]], method="Nelder-Mead",
                       options={"xatol": 1e-12, "fatol": 1e-20, "maxiter": 4000})
        best = min(best, res.fun, d2[k])
    return math.sqrt(best)


@pytest.mark.parametrize("p", [
    [0, 0, 5], [0, 0, 19], [20, 0, 1], [0, 0, -5], [10, 10, -3], [30, 0, -4], [40, 40, -10],
    [30, 0, 5], [0, 0, 25], [0, 55, 1], [26, 0, -0.5], [0, 0, 0.0], [5, 5, 0.0],
])
def test_solid_distance_matches_brute_force(p):
    p = np.asarray(p, float)
    a, b, c = AXES
    d = float(E.solid_signed_distance(p[None])[0])
    inside = p[2] > 0 and (p[0] / a) ** 2 + (p[1] / b) ** 2 + (p[2] / c) ** 2 < 1
    assert abs(abs(d) - _brute_solid_distance(p)) < 1e-6
    assert (d < 0) == inside or d == 0


def test_solid_mesh_is_watertight_inscribed_and_within_tolerance():
    a, b, c = AXES
    for tol in (0.05, 0.01):
        s = E.solid_mesh(tol)  # plain arrays; trimesh measures them independently
        m = trimesh.Trimesh(vertices=s.vertices, faces=s.faces, process=False)
        assert m.is_watertight and m.is_winding_consistent and m.volume > 0
        exact = 2.0 / 3.0 * math.pi * a * b * c
        # inscribed: smaller than the solid, by at most (area of the boundary) * tol
        area = m.area
        assert exact - area * tol <= m.volume < exact
        # vertices on the boundary, facet points within tol inside (exact distance)
        assert np.max(np.abs(E.solid_signed_distance(m.vertices))) < 1e-9
        tri = m.vertices[m.faces]
        samples = np.concatenate([tri.mean(axis=1), 0.5 * (tri[:, 0] + tri[:, 1]),
                                  (tri[:, 0] + tri[:, 1] + 4 * tri[:, 2]) / 6])
        ds = E.solid_signed_distance(samples)
        assert ds.max() < 1e-9 and ds.min() > -tol
        assert s.metadata["inscribed"] and s.metadata["faceting_bound_mm"] <= tol
        lo, hi = E.bounds()
        assert np.allclose(m.bounds, [lo, hi])


def test_height_matches_the_parametrization():
    u, v = _grid()
    S, _, _ = E.evaluate(u, v)
    z, valid = E.height(S[..., 0], S[..., 1])
    assert valid.all() and np.allclose(z, S[..., 2], atol=1e-12)
    z, valid = E.height(np.array([26.0, 0.0]), np.array([0.0, 51.0]))
    assert not valid.any()


def test_section_eval_agrees_with_evaluate_for_feed_x():
    s = np.linspace(0.1, 3.0, 7)
    S1, dS1, n1 = E.section_eval("x", 12.0, s)
    S2, Su, _ = E.evaluate(s, 12.0)
    assert np.allclose(S1, S2) and np.allclose(dS1, Su) and np.allclose(n1, E.normal(s, 12.0))
    # feed "y": sections x = level, y increases with s, on the surface
    S3, dS3, n3 = E.section_eval("y", 5.0, s)
    assert np.allclose(S3[:, 0], 5.0) and np.all(np.diff(S3[:, 1]) > 0)
    assert np.allclose(E.surface_signed_distance(S3)[0], 0, atol=1e-12)
    fd = (E.section_eval("y", 5.0, s + 1e-6)[0] - E.section_eval("y", 5.0, s - 1e-6)[0]) / 2e-6
    assert np.allclose(dS3, fd, atol=1e-7)


# ---- plane -------------------------------------------------------------------------------
PL = Plane(((-10.0, -5.0), (30.0, 15.0)), 8.0)


def test_plane_distances_and_box():
    rng = np.random.default_rng(4)
    p = rng.uniform(-40, 40, (3000, 3))
    d, c, n = PL.surface_signed_distance(p)
    assert np.allclose(d, p[:, 2]) and np.allclose(c[:, :2], p[:, :2]) and np.allclose(n, [0, 0, 1])
    # box signed distance, brute force: outside = distance to the clamped point,
    # inside = minus the distance to the nearest face
    lo, hi = PL.bounds()
    q = np.clip(p, lo, hi)
    inside = np.all((p > lo) & (p < hi), axis=1)
    out = np.linalg.norm(p - q, axis=1)
    ins = np.min(np.concatenate([p - lo, hi - p], axis=1), axis=1)
    expect = np.where(inside, -ins, out)
    assert np.allclose(PL.solid_signed_distance(p), expect, atol=1e-12)
    s = PL.solid_mesh(0.01)
    m = trimesh.Trimesh(vertices=s.vertices, faces=s.faces, process=False)
    assert m.is_watertight and m.volume == pytest.approx(40 * 20 * 8)
    # the same arrays as trimesh's box, in the same order (outputs built from them unchanged)
    ref = trimesh.creation.box(bounds=np.stack(PL.bounds()))
    assert np.array_equal(s.vertices, ref.vertices) and np.array_equal(s.faces, ref.faces)
    assert s.metadata == {"faceting_bound_mm": 0.0, "inscribed": True}
    S, Su, Sv = PL.evaluate(np.array([1.0]), np.array([2.0]))
    assert np.allclose(S, [[1, 2, 0]]) and np.allclose(PL.normal(1.0, 2.0), [0, 0, 1])


# ---- case reading ------------------------------------------------------------------------
def _wp(table):
    return CaseDocument("case.toml", {"workpiece": table}).root().table("workpiece")


def test_read_surface():
    s = read_surface(_wp({"surface": "ellipsoid", "semi_axes": [25, 50, 20]}))
    assert s == Ellipsoid((25.0, 50.0, 20.0))
    p = read_surface(_wp({"surface": "plane", "extent": [[0, 0], [10, 20]], "depth": 5}))
    assert p == Plane(((0.0, 0.0), (10.0, 20.0)), 5.0)


@pytest.mark.parametrize("table, key", [
    ({"surface": "torus"}, "workpiece.surface"),
    ({}, "workpiece.surface"),
    ({"surface": "ellipsoid", "semi_axes": [25, -50, 20]}, "workpiece.semi_axes"),
    ({"surface": "ellipsoid", "semi_axes": [25, 50]}, "workpiece.semi_axes"),
    ({"surface": "plane", "extent": [[10, 0], [0, 20]], "depth": 5}, "workpiece.extent"),
    ({"surface": "plane", "extent": [[0, 0], [10, 20]], "depth": 0}, "workpiece.depth"),
])
def test_read_surface_errors_name_the_key(table, key):
    with pytest.raises(InputError) as ei:
        read_surface(_wp(table))
    msg = str(ei.value)
    assert msg.startswith(f"case.toml: {key}:")
    if table.get("surface") == "torus":
        assert "'ellipsoid'" in msg and "'plane'" in msg


@pytest.mark.parametrize("base", [(10, 5, 0), (3, -7, 0), (0, 0, 0), (20, 30, 0), (1, 1, 0),
                                  (24.9, 0, 0), (0, 49, 0), (0, 0, 5), (7, 0, 3), (40, 0, 0)])
def test_distance_is_continuous_across_axis_planes_down_to_subnormals(base):
    # the special case y_min = 0 (Eberly) must join the general case continuously:
    # moving a point by h changes its distance by at most h (1-Lipschitz)
    base = np.asarray(base, float)
    hs = [0.0, 1e-320, 1e-307, 1e-300, 1e-200, 1e-100, 1e-30, 1e-15, 1e-12, 1e-9]
    pts = np.array([base + s * h * np.eye(3)[k] for k in range(3) for h in hs for s in (1, -1)])
    d, c, n = E.surface_signed_distance(pts)
    assert np.all(np.isfinite(d)) and np.all(np.isfinite(c)) and np.all(np.isfinite(n))
    step = np.array([h for k in range(3) for h in hs for s in (1, -1)])
    assert np.all(np.abs(d - d[0]) <= step + 1e-12)
    # the closest point keeps the side of the query point
    assert np.all(c * pts >= 0)


def test_exact_distance_is_a_global_minimum_over_dense_samples():
    # 200 random points (a quarter of them near the axis planes), 180k surface samples:
    # exact <= sampled minimum, and the sampled minimum exceeds it by < the sampling gap
    rng = np.random.default_rng(11)
    p = rng.uniform(-45, 45, (200, 3)) * np.array([1.0, 1.6, 0.8])
    p[np.arange(50), rng.integers(0, 3, 50)] *= 1e-7
    th = np.linspace(0, math.pi, 300)
    ph = np.linspace(-math.pi, math.pi, 600, endpoint=False)
    T, Ph = np.meshgrid(th, ph, indexing="ij")
    a, b, c = AXES
    S = np.stack([a * np.sin(T) * np.cos(Ph), b * np.sin(T) * np.sin(Ph), c * np.cos(T)], -1).reshape(-1, 3)
    gap = max(a, b, c) * math.pi / 299  # largest sample spacing (arc), bounds the excess
    d, _, _ = E.surface_signed_distance(p)
    for chunk in np.array_split(np.arange(len(p)), 20):
        dm = np.sqrt(np.min(np.sum((p[chunk, None, :] - S[None]) ** 2, axis=-1), axis=1))
        assert np.all(np.abs(d[chunk]) <= dm + 1e-9)
        assert np.all(dm - np.abs(d[chunk]) <= gap)
