"""Mesh design surfaces (issue 13): the signed distance, closest point, normal and heights of
:class:`psk_verify.geometry.meshsurface.MeshSurface` against brute force over every triangle
(winding number for the sign) and against the analytic half-ellipsoid; the case keys and their
errors. The cut on a mesh part against the analytic part: tests/test_mesh_part_cut.py.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from psk_verify.geometry.meshsurface import MeshSurface, closest_points_on_triangles
from psk_verify.geometry.surface import Ellipsoid

from .helpers.meshparts import brute_force_distance, half_ellipsoid_latlong, inscribed_faceting_bound, winding_number

ROOT = Path(__file__).resolve().parent.parent
AXES = (25.0, 50.0, 20.0)


def _near_features(rng, V, F, n):
    """Points near vertices, near edge midpoints and near face centroids (noise 1e-3 .. 1)."""
    T = V[F]
    pts = []
    for base in (V[rng.integers(0, len(V), n)],
                 0.5 * (T[:, 0] + T[:, 1])[rng.integers(0, len(F), n)],
                 T.mean(axis=1)[rng.integers(0, len(F), n)]):
        scale = 10.0 ** rng.uniform(-3, 0, (n, 1))
        pts.append(base + scale * rng.normal(size=(n, 3)))
    return np.concatenate(pts)


def test_point_triangle_closest_point_against_dense_sampling():
    rng = np.random.default_rng(3)
    n = 400
    a, b, c = (rng.normal(size=(n, 3)) for _ in range(3))
    p = 2.0 * rng.normal(size=(n, 3))
    cp, feat = closest_points_on_triangles(p, a, b, c)
    k = 120
    i, j = np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")
    keep = i + j <= k
    w = np.c_[i[keep], j[keep], k - i[keep] - j[keep]] / k
    S = np.einsum("sk,nkd->nsd", w, np.stack([a, b, c], axis=1))  # (n, s, 3) samples on each triangle
    dense = np.linalg.norm(S - p[:, None, :], axis=2).min(axis=1)
    d = np.linalg.norm(p - cp, axis=1)
    # never above the dense minimum (it is exact), and below it by at most the grid's reach
    edge = np.max(np.linalg.norm(np.stack([b - a, c - b, a - c], 1), axis=2), axis=1)
    assert np.all(d <= dense + 1e-12)
    assert np.all(d >= dense - edge / k)
    # the closest point is on the triangle (barycentric coordinates in [0, 1])
    M = np.stack([b - a, c - a], axis=2)
    vw = np.linalg.lstsq(M[0], (cp - a)[0], rcond=None)[0]
    assert vw.min() >= -1e-9 and vw.sum() <= 1 + 1e-9
    assert set(np.unique(feat)) <= set(range(7)) and len(np.unique(feat)) >= 5


def _meshes():
    V, F = half_ellipsoid_latlong(AXES, 6, 16)
    ann = trimesh.creation.annulus(r_min=4.0, r_max=10.0, height=6.0, sections=24)  # not convex
    box = trimesh.creation.box(extents=[20.0, 10.0, 4.0])  # large faces, sharp edges
    return {"half-ellipsoid": (V, F), "annulus": (np.asarray(ann.vertices), np.asarray(ann.faces)),
            "box": (np.asarray(box.vertices), np.asarray(box.faces))}


@pytest.mark.parametrize("name", ["half-ellipsoid", "annulus", "box"])
def test_signed_distance_against_brute_force_and_winding_number(name):
    V, F = _meshes()[name]
    S = MeshSurface(V, F)
    rng = np.random.default_rng(7)
    lo, hi = V.min(axis=0), V.max(axis=0)
    P = np.concatenate([rng.uniform(lo - 5, hi + 5, (600, 3)), _near_features(rng, V, F, 200)])
    d, c, n = S.surface_signed_distance(P)
    ref = brute_force_distance(P, V, F, closest_points_on_triangles)
    np.testing.assert_allclose(np.abs(d), ref, rtol=0, atol=1e-12)
    inside = winding_number(P, V, F) > 0.5
    clear = ref > 1e-9
    assert np.array_equal(d[clear] < 0, inside[clear]), f"sign wrong at {np.count_nonzero((d < 0) != inside)} points"
    # the closest point is on the mesh, at |d| from p; p = c + d n; n is a unit vector
    assert np.max(brute_force_distance(c[:300], V, F, closest_points_on_triangles)) < 1e-9
    np.testing.assert_allclose(np.linalg.norm(P - c, axis=1), np.abs(d), atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(c + d[:, None] * n, P, atol=1e-9)
    np.testing.assert_array_equal(S.solid_signed_distance(P), d)
    assert S.convex == (name != "annulus")


def test_points_exactly_on_vertices_and_edges_have_zero_distance_and_a_pseudonormal():
    V, F = _meshes()["box"]
    S = MeshSurface(V, F)
    T = V[F]
    P = np.r_[V, 0.5 * (T[:, 0] + T[:, 1])]
    d, c, n = S.surface_signed_distance(P)
    assert np.max(np.abs(d)) < 1e-12
    # at a box corner the angle-weighted pseudonormal is the diagonal (1, 1, 1)/sqrt 3 up to signs
    corner = np.abs(n[: len(V)])
    np.testing.assert_allclose(corner, np.full_like(corner, 1 / np.sqrt(3)), atol=1e-12)


def test_fine_mesh_of_the_ellipsoid_agrees_with_the_analytic_solid_within_its_faceting_error():
    V, F = half_ellipsoid_latlong(AXES, 40, 160)
    h = inscribed_faceting_bound(V, F, AXES)
    assert 0 < h < 0.05
    S = MeshSurface(V, F)
    E = Ellipsoid(AXES)
    rng = np.random.default_rng(11)
    P = rng.uniform([-35, -60, -10], [35, 60, 30], (20000, 3))
    # and points on the analytic surface (there sd_M is the gap E -> M)
    u, v = rng.uniform(0, np.pi, 3000), rng.uniform(-50, 50, 3000)
    P = np.r_[P, E.evaluate(u, v)[0]]
    dM, _, nM = S.surface_signed_distance(P)
    dE = E.solid_signed_distance(P)
    assert np.all(dM >= dE - 1e-9), "the inscribed mesh solid lies inside the analytic one"
    assert np.max(dM - dE) <= h + 1e-9
    assert np.max(dM - dE) > 0.2 * h  # the bound is not vacuous either
    # heights: the top point over (x, y) is on the mesh, so inside E by at most h, and below E's top
    x, y = rng.uniform(-20, 20, 4000), rng.uniform(-40, 40, 4000)
    zM, okM = S.height(x, y)
    zE, okE = E.height(x, y)
    assert np.all(okE[okM]) and okM.sum() > 3000
    top = np.c_[x, y, zM][okM]
    assert np.all(zM[okM] <= zE[okM] + 1e-9)
    sd = E.solid_signed_distance(top)
    assert sd.min() >= -h - 1e-9 and sd.max() <= 1e-9


def test_height_against_brute_force_vertical_rays():
    V, F = _meshes()["annulus"]
    S = MeshSurface(V, F)
    rng = np.random.default_rng(5)
    x, y = rng.uniform(-12, 12, 500), rng.uniform(-12, 12, 500)
    z, ok = S.height(x, y)
    T = V[F]
    best = np.full(len(x), -np.inf)
    for t in T:  # every triangle: barycentric in plan, its z where it covers the point
        e1, e2 = t[1, :2] - t[0, :2], t[2, :2] - t[0, :2]
        det = e1[0] * e2[1] - e1[1] * e2[0]
        if abs(det) < 1e-12:
            continue
        rx, ry = x - t[0, 0], y - t[0, 1]
        u = (rx * e2[1] - ry * e2[0]) / det
        v = (e1[0] * ry - e1[1] * rx) / det
        hit = (u >= 0) & (v >= 0) & (u + v <= 1)
        best = np.where(hit, np.maximum(best, t[0, 2] + u * (t[1, 2] - t[0, 2]) + v * (t[2, 2] - t[0, 2])), best)
    assert np.array_equal(ok, np.isfinite(best))
    np.testing.assert_allclose(z[ok], best[ok], atol=1e-12)


def test_a_mesh_surface_has_no_raster():
    V, F = _meshes()["box"]
    with pytest.raises(NotImplementedError):
        MeshSurface(V, F).section_cross_range("x", None, None)


# ----------------------------------------------------------------------------- case keys
CAP = ROOT / "cases" / "paper-ellipsoid-cap.toml"


def _mesh_case(tmp_path, mesh_lines: str, toolpath: str = 'file = "cl.csv"\n') -> Path:
    src = CAP.read_text()
    src = src.replace('surface = "ellipsoid"\nsemi_axes = [25.0, 50.0, 20.0]', mesh_lines)
    head, tail = src.split("[toolpath]")
    p = tmp_path / "case.toml"
    p.write_text(head + "[toolpath]\n" + toolpath + "\n[expect]\nverdict = \"pass\"\n")
    (tmp_path / "cl.csv").write_text("x,y,z,i,j,k\n0,0,22.5,0,0,1\n0.5,0,22.5,0,0,1\n")
    return p


def _run(case: Path, *extra):
    import os

    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-m", "psk_verify", "run", str(case), "--out", str(case.parent / "out"), "--quiet",
                           *extra], capture_output=True, text=True, env=env, timeout=600)


def test_bad_design_meshes_exit_2_naming_file_and_key(tmp_path):
    V, F = half_ellipsoid_latlong(AXES, 6, 16)
    trimesh.Trimesh(V, F[:-3], process=False).export(str(tmp_path / "open.stl"))  # a hole in the base
    trimesh.Trimesh(V, F[:, ::-1], process=False).export(str(tmp_path / "inverted.stl"))  # negative volume
    trimesh.Trimesh(V, F, process=False).export(str(tmp_path / "good.stl"))
    cases = {
        "open": ('surface = "mesh"\ndesign_mesh = "open.stl"\ndesign_mesh_units = "mm"', "workpiece.design_mesh:", "not watertight"),
        "inverted": ('surface = "mesh"\ndesign_mesh = "inverted.stl"\ndesign_mesh_units = "mm"', "workpiece.design_mesh:", "volume"),
        "missing": ('surface = "mesh"\ndesign_mesh = "nowhere.stl"\ndesign_mesh_units = "mm"', "workpiece.design_mesh:", "not found"),
        "no units": ('surface = "mesh"\ndesign_mesh = "good.stl"', "workpiece.design_mesh_units:", "units"),
        "no key": ('surface = "mesh"', "workpiece.design_mesh:", ""),
    }
    for label, (lines, key, words) in cases.items():
        case = _mesh_case(tmp_path, lines)
        r = _run(case)
        err = r.stderr.strip()
        assert r.returncode == 2, (label, r.stderr)
        assert len(err.splitlines()) == 1 and str(case) in err and key in err and words in err, (label, err)
        assert not (tmp_path / "out").exists()


def test_a_mesh_case_needs_a_toolpath_file(tmp_path):
    V, F = half_ellipsoid_latlong(AXES, 6, 16)
    trimesh.Trimesh(V, F, process=False).export(str(tmp_path / "good.stl"))
    case = _mesh_case(tmp_path, 'surface = "mesh"\ndesign_mesh = "good.stl"\ndesign_mesh_units = "mm"',
                      toolpath="stepover = 1.0\nspacing = 0.5\n")
    r = _run(case, "--checks", "none", "--toolpath", str(tmp_path / "cl.csv"))
    assert r.returncode == 2 and "toolpath.file" in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "out").exists()
    # with a file it runs (and --toolpath replaces it); units scale the mesh (the same part in cm)
    case = _mesh_case(tmp_path, 'surface = "mesh"\ndesign_mesh = "good.stl"\ndesign_mesh_units = "mm"')
    r = _run(case, "--checks", "none", "--toolpath", str(tmp_path / "cl.csv"))
    assert r.returncode == 0, r.stderr
    trimesh.Trimesh(V / 10.0, F, process=False).export(str(tmp_path / "cm.stl"))
    from psk_verify.io.case import load_case

    a = load_case(_mesh_case(tmp_path, 'surface = "mesh"\ndesign_mesh = "cm.stl"\ndesign_mesh_units = "cm"'))
    np.testing.assert_allclose(np.r_[a.surface.bounds()], np.r_[(-25, -50, 0), AXES], atol=1e-5)


def test_convex_mesh_allowance_stock_equals_manifold3d_minkowski_sum_and_lies_in_the_offset():
    """cut/stock.py takes the hull of the vertex sums for a convex mesh; manifold3d's own
    Minkowski sum is the second method, and the offset solid {d <= a} bounds both."""
    import manifold3d as m3d

    from psk_verify.cut.polytopes import convex_hull, sphere_polytope
    from psk_verify.cut.stock import Stock, stock_manifold

    ico = trimesh.creation.icosphere(1, radius=5.0)
    S = MeshSurface(ico.vertices, ico.faces)
    assert S.convex
    a = 0.3
    fast = stock_manifold(Stock(allowance=a), S, 0.02)
    solid = m3d.Manifold(m3d.Mesh(np.asarray(ico.vertices, np.float32), np.asarray(ico.faces, np.uint32)))
    pts, _, _ = sphere_polytope(a, 0.02)
    ref = solid.minkowski_sum(convex_hull(pts))
    assert abs(fast.volume() - ref.volume()) <= 1e-4 * ref.volume()
    assert (fast - ref).volume() <= 1e-4 * ref.volume() and (ref - fast).volume() <= 1e-4 * ref.volume()
    # every stock vertex is in the offset solid (the ball polytope is inscribed), and close to its boundary
    me = fast.to_mesh()
    d = S.solid_signed_distance(np.asarray(me.vert_properties, float)[:, :3])
    assert d.max() <= a + 1e-5 and d.min() >= a - 0.02 - 1e-5
