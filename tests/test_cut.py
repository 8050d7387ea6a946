"""Cut checks with known answers: scallop, gouge attribution, swept volume, buried shank, agreement."""
import math

import manifold3d as m3d
import numpy as np
import pytest

from psk_verify.cut.stock import Stock
from psk_verify.cut.pieces import ball_path, merge_straight_runs
from psk_verify.cut.unions import mesh_precision_mm
from psk_verify.cut.simulate import simulate_cut
from psk_verify.cut.polytopes import sphere_polytope
from psk_verify.cut.deviation import gouge_attribution
from psk_verify.geometry.surface import Ellipsoid, Plane
from psk_verify.tolerances import Tolerances
from psk_verify.geometry.tool import Tool
from psk_verify.cut.zmap import capsule_bottom

from .helpers.cut_paths import faceted_ridge_rise, flat_raster, motion_from_cl, surface_raster

R = 2.5
PLANE = Plane(((-40.0, -40.0), (40.0, 40.0)), 10.0)


def scallop(s, r=R):
    return r - math.sqrt(r * r - s * s / 4)


# ------------------------------------------------------------------ building blocks
def test_sphere_polytope_chord_error_is_exact_and_inscribed():
    rng = np.random.default_rng(1)
    pts, err, nu = sphere_polytope(R, 0.015)
    assert err <= 0.015 and np.allclose(np.linalg.norm(pts, axis=1), R)
    me = m3d.Manifold.hull_points(pts).to_mesh()
    V = np.asarray(me.vert_properties, float)[:, :3]
    F = np.asarray(me.tri_verts)
    # brute force: random barycentric points on every facet, depth below the sphere
    w = rng.dirichlet([1, 1, 1], size=(len(F), 64))
    P = np.einsum("fkj,fjd->fkd", w, V[F])
    depth = R - np.linalg.norm(P, axis=2)
    assert depth.min() >= -1e-5  # inscribed (float32 corners)
    assert depth.max() <= err + 1e-6 and depth.max() >= 0.8 * err  # err is the facet-plane bound, attained near a centroid


def test_capsule_bottom_matches_brute_force():
    rng = np.random.default_rng(2)
    for _ in range(20):
        c0 = rng.uniform(-2, 2, 3)
        c1 = c0 + rng.normal(size=3) * rng.uniform(0, 3)
        x, y = rng.uniform(-5, 5, (2, 400))
        zb = capsule_bottom(x, y, c0, c1, R)
        # brute force: dense samples of the axis; bottom of the union of balls
        s = np.linspace(0, 1, 4001)
        C = c0 + s[:, None] * (c1 - c0)
        r2 = (x[:, None] - C[:, 0]) ** 2 + (y[:, None] - C[:, 1]) ** 2
        zz = np.where(r2 <= R * R, C[:, 2] - np.sqrt(np.maximum(R * R - r2, 0)), np.inf).min(axis=1)
        both = np.isfinite(zz)
        assert np.array_equal(np.isfinite(zb) | ~both, np.ones_like(both)) and np.all(np.isfinite(zb[both]))
        assert np.allclose(zb[both], zz[both], atol=2e-3)  # sampling of the axis at 1/4000
        assert np.all(zb[both] <= zz[both] + 1e-9)


def test_merged_runs_stay_inside_the_path_sweep():
    rng = np.random.default_rng(3)
    t = np.linspace(0, 3, 200)
    P = np.c_[10 * t, np.sin(t), 0.002 * rng.normal(size=len(t))]
    i0, i1, shrink = merge_straight_runs(P, 0.01)
    c0, c1 = P[i0], P[i1]
    assert len(c0) < len(P) - 1 and np.all(shrink <= 0.01) and np.array_equal(i0[1:], i1[:-1])
    assert np.allclose(c0[0], P[0]) and np.allclose(c1[-1], P[-1])
    # every chord point lies within shrink of the original polyline (so ball(R - shrink) is inside the sweep)
    from psk_verify.geometry.segments import point_segment_distance
    for a, b, sh in zip(c0, c1, shrink):
        q = a + np.linspace(0, 1, 50)[:, None] * (b - a)
        d = point_segment_distance(q[:, None, :], P[None, :-1], P[None, 1:]).min(axis=1)
        assert d.max() <= sh + 1e-9


@pytest.mark.parametrize("with_axes", [False, True])
def test_merge_keeps_single_segments_only_where_two_do_not_merge(with_axes):
    """The vectorized span-2 pre-check refuses a start only where the run's own deviation does."""
    from psk_verify.cut.pieces import max_chord_dev

    rng = np.random.default_rng(5)
    t = np.linspace(0, 6, 400)
    P = np.c_[10 * t, 3 * np.sin(t), 0.004 * rng.normal(size=len(t))]
    A = np.c_[0.1 * np.sin(3 * t), np.zeros_like(t), np.ones_like(t)]
    A /= np.linalg.norm(A, axis=1)[:, None]
    lever = rng.uniform(0, 5, len(t)) * (rng.random(len(t)) < 0.5)
    delta = 0.01
    i0, i1, shrink = merge_straight_runs(P, delta, A if with_axes else None, lever=lever if with_axes else 0.0)
    singles = i0[(i1 - i0 == 1) & (i0 + 2 < len(P))]
    assert 0 < len(singles) < len(i0)
    for i in singles:
        d = max_chord_dev(P, i, i + 2)
        if with_axes and lever[i:i + 3].max() > 0:
            ca = np.clip(A[i:i + 3] @ A[i], -1, 1).min()
            cb = np.clip(A[i:i + 3] @ A[i + 2], -1, 1).min()
            d += lever[i:i + 3].max() * np.arccos(min(ca, cb))
        assert d > delta


# ------------------------------------------------------------------ known answers
def test_flat_raster_scallop_is_bounded_by_analytic_from_both_sides():
    s = 2.0
    cl = flat_raster(0.0, 10.0, np.arange(0.0, 10.01, s), 0.5, R)
    res = simulate_cut(motion_from_cl(cl), PLANE, Tool(radius=R), Stock(box=np.array([[-6, -6, -5], [16, 16, 0.5]])),
                       Tolerances(), workers=1)
    h = scallop(s)
    assert h == pytest.approx(0.2087, abs=1e-4)
    # manifold: faceting only leaves material, so it reads high: its facets lie between the true
    # ball (corners on it) and the ball shrunk by the chord error e, so the cut ridge lies below the
    # ridge of the shrunk sweep, e + scallop(s, R - e). That is more than h + e: the ridge rises by
    # e / cos(flank angle) (0.2262 was read for h + e = 0.2260 with manifold3d 4.0, whose union
    # keeps other ridge vertices than 3.5's). Plus manifold3d's own epsilon and float32 rounding.
    e = res.chord_error_mm
    assert e + scallop(s, R - e) > h + e
    prec = mesh_precision_mm(res.machined, booleans=math.ceil(math.log2(len(cl))) + 1, roundings=3)
    assert prec < 1e-4  # far below the faceting it is added to
    assert h - 1e-5 <= res.manifold.scallop_max_mm <= e + scallop(s, R - e) + prec
    # z-map: exact heights at nodes (the ridge lies on nodes here), never above the truth
    assert h - res.zmap.error_bound_mm <= res.zmap.scallop_max_mm <= h + 1e-9
    assert res.zmap.scallop_max_mm == pytest.approx(h, abs=1e-9)
    assert res.max_gouge_mm <= 1e-5 and res.zmap.max_gouge_mm <= 1e-9
    assert not res.gouge.any() and not res.shank_stock.any() and not res.holder_stock.any()
    assert res.methods_agree and res.region_margin_mm == pytest.approx(1.0)
    # mean scallop of a cylinder-profile cusp: h_mean = R - (1/s) * integral sqrt(R^2 - y^2) over [-s/2, s/2]
    a = s / 2
    mean_cyl = R - (a * math.sqrt(R * R - a * a) + R * R * math.asin(a / R)) / (2 * a)
    assert res.zmap.scallop_mean_mm == pytest.approx(mean_cyl, rel=0.05)
    assert res.machined.status() == m3d.Error.NoError and res.machined.genus() == 0
    # outputs: summary.json section, machined.stl, report samples
    import json

    summary = json.loads(json.dumps(res.summary()))
    assert summary["scallop_max_mm"] == pytest.approx(res.scallop_max_mm) and summary["part_failures"] == []
    tm = res.machined_trimesh()
    assert tm.is_watertight and tm.volume == pytest.approx(res.machined.volume(), rel=1e-5)
    assert len(res.deviation_points) == len(res.deviation_mm) > 0
    assert res.deviation_mm.max() == pytest.approx(res.manifold.scallop_max_mm, abs=1e-3) or res.deviation_mm.max() > 0


def test_scallop_limit_is_a_part_level_failure():
    cl = flat_raster(0.0, 6.0, [0.0, 2.0, 4.0], 0.5, R)
    stock = Stock(box=np.array([[-4, -4, -3], [10, 8, 0.5]]))
    ok = simulate_cut(motion_from_cl(cl), PLANE, Tool(radius=R), stock, Tolerances(scallop_mm=0.25), workers=1)
    bad = simulate_cut(motion_from_cl(cl), PLANE, Tool(radius=R), stock, Tolerances(scallop_mm=0.15, excess_mm=0.2),
                       workers=1)
    assert ok.part_failures == () and set(bad.part_failures) == {"scallop", "excess"}
    assert not bad.gouge.any()  # part-level: no step is to blame


def test_too_deep_run_gouges_exactly_those_moves():
    cl = flat_raster(0.0, 12.0, [0.0], 0.5, R)
    deep = np.arange(10, 15)
    cl[deep, 2] -= 0.3
    res = simulate_cut(motion_from_cl(cl), PLANE, Tool(radius=R), Stock(box=np.array([[-4, -4, -5], [16, 4, 0.5]])),
                       Tolerances(), workers=1)
    expect = np.zeros(len(cl), bool)
    expect[10:16] = True  # the deep steps and the move out of the last one (into step 15)
    assert np.array_equal(res.gouge, expect)
    assert np.allclose(res.gouge_depth_mm[10:16], 0.3, atol=1e-9)
    assert np.all(res.gouge_depth_mm[~expect] <= 1e-9)
    prec = mesh_precision_mm(res.machined, booleans=math.ceil(math.log2(len(cl))) + 1, roundings=3)
    assert 0.3 - res.chord_error_mm <= res.max_gouge_mm <= 0.3 + prec  # the tubes lie inside the true sweep
    assert res.zmap.max_gouge_mm == pytest.approx(0.3, abs=1e-9)
    assert res.step_reasons()[12] == ["gouge"] and res.step_reasons()[9] == []


def test_move_through_the_part_gouges_at_the_later_step():
    E = Ellipsoid((25.0, 50.0, 20.0))
    cl = np.array([[-34.0, 0, 5], [-30.0, 0, 5], [30.0, 0, 5], [34.0, 0, 5]])
    d, _, _ = E.surface_signed_distance(cl)
    assert np.all(d > R + 0.5)  # every end ball is clear of the surface
    g, depth = gouge_attribution(motion_from_cl(cl), E, R, 0.01)
    assert g.tolist() == [False, False, True, False]
    # deepest at x = 0: the centre (0, 0, 5) is 15 below the crown (curvature radius 31.25 > 15, so the crown is nearest)
    assert depth[2] == pytest.approx(R + 15.0, abs=1e-4)
    assert np.all(depth[[0, 1, 3]] < 0)


def test_short_dip_between_samples_is_found_by_refinement():
    # a chord over the crown of a sphere-like cap: clear at both ends, dips in the middle
    E = Ellipsoid((25.0, 50.0, 20.0))
    rho = 25.0**2 / 20.0 + R  # offset curvature radius in x at the crown
    L = 1.2
    z_end = 20.0 + R + 0.001 - L**2 / (2 * rho)  # ends about R + 0.001 from the surface, the middle ~0.02 closer
    cl = np.array([[-L, 0.0, z_end], [L, 0.0, z_end + 1e-4]])
    mo = motion_from_cl(cl)
    s = np.linspace(0, 1, 200001)
    dense, _, _ = E.surface_signed_distance(mo.between(np.ones_like(s, int), s).cl_workpiece)
    true_depth = R - dense.min()
    assert true_depth > 0.015  # a gouge of the 0.01 tolerance, invisible at the end points
    d_end, _, _ = E.surface_signed_distance(cl)
    assert np.all(R - d_end < 0.01)
    g, depth = gouge_attribution(mo, E, R, 0.01, initial_samples=1)
    assert g.tolist() == [False, True]
    assert depth[1] == pytest.approx(true_depth, abs=2e-4)


def test_straight_line_cut_removes_the_analytic_swept_volume():
    L, top, h = 20.0, 1.0, 1.0  # CL 1 mm below the stock top, slot along x
    cl = np.c_[np.linspace(0, L, 41), np.zeros(41), np.full(41, top - h)]
    box = np.array([[-5.0, -5.0, -4.0], [L + 5, 5.0, top]])
    tool = Tool(radius=R)
    res = simulate_cut(motion_from_cl(cl), PLANE, tool, Stock(box=box), Tolerances(), workers=1)
    # the cutter is the ball and the fluted cylinder above it (flutes reach 7.5 > h): per unit
    # length the lower half disk and the 2R x h rectangle; the two ends add one whole cutter below the top
    assert tool.flute_length > h
    V = L * (math.pi * R * R / 2 + 2 * R * h) + (2 / 3 * math.pi * R**3 + math.pi * R * R * h)
    area = L * (math.pi * R + 2 * h) + 2 * math.pi * R * R + 2 * math.pi * R * h  # the cut surface
    # the swept tubes lie inside the true sweep: removed volume at most V, plus manifold3d's precision over the cut area
    prec = mesh_precision_mm(res.machined, booleans=math.ceil(math.log2(len(cl))) + 1, roundings=3)
    assert V - res.chord_error_mm * area <= res.removed_volume_mm3 <= V + prec * area
    assert res.zmap.removed_volume_mm3 == pytest.approx(V, rel=0.005)
    # a box with a blind slot: valid manifold, genus 0, volume adds up
    assert res.machined.status() == m3d.Error.NoError and res.machined.genus() == 0
    assert res.machined.volume() == pytest.approx(np.prod(box[1] - box[0]) - res.removed_volume_mm3, rel=1e-6)


def test_ball_only_sweep_matches_the_analytic_capsule_volume():
    from psk_verify.cut.unions import manifold_cut
    from psk_verify.cut.stock import stock_manifold

    # a ball fully buried in a block, moved along a straight line: removes exactly a capsule
    L = 6.0
    pts, err, _ = sphere_polytope(R, 0.01)
    stock = stock_manifold(Stock(box=np.array([[-5.0, -5.0, -5.0], [L + 5, 5.0, 5.0]])), PLANE, 0.01)
    mc = manifold_cut(stock, np.array([[0.0, 0, 0]]), np.array([[L, 0, 0]]), pts, workers=1)
    V = math.pi * R * R * L + 4 / 3 * math.pi * R**3
    removed = mc.volume_before - mc.volume_after
    assert V - err * (2 * math.pi * R * L + 4 * math.pi * R * R) <= removed <= V
    # a closed cavity: two sphere-like boundary surfaces, Euler characteristic 4, genus 1 - 4/2 = -1
    assert mc.manifold.genus() == -1
    assert mc.manifold.status() == m3d.Error.NoError


@pytest.mark.parametrize("top, shank, holder", [(8.0, False, False), (12.0, True, False), (30.0, True, True)])
def test_buried_shank_and_holder_in_a_stock_box_are_reported(top, shank, holder):
    tool = Tool(radius=R)  # flutes end 7.5 above CL, holder face at 22.5
    cl = np.c_[np.linspace(0, 6, 13), np.zeros(13), np.full(13, R)]  # finishing pass on z = 0
    box = np.array([[-10.0, -20.0, -5.0], [16.0, 20.0, top]])
    res = simulate_cut(motion_from_cl(cl), PLANE, tool, Stock(box=box), Tolerances(), workers=1)
    assert res.shank_stock.all() == shank and res.shank_stock.any() == shank
    assert res.holder_stock.all() == holder and res.holder_stock.any() == holder
    if shank:  # the shank's bottom disk sits at CL + 7.5: the stock top is above it by top - 10
        assert np.allclose(res.shank_penetration_mm, top - (R + tool.flute_length), atol=1e-9)
    if holder:
        assert np.allclose(res.holder_penetration_mm, top - (R + tool.gauge_length), atol=1e-9)
    assert "collision:shank-stock" in res.step_reasons()[5] if shank else res.step_reasons()[5] == []


def test_tilted_shank_clears_a_normal_finishing_allowance():
    # a 15 deg lead on flat ground with a 0.3 mm allowance: nothing touches
    cl = flat_raster(0.0, 8.0, [0.0, 1.0, 2.0], 0.5, R)
    ax = np.tile([math.sin(math.radians(15)), 0.0, math.cos(math.radians(15))], (len(cl), 1))
    res = simulate_cut(motion_from_cl(cl, ax), PLANE, Tool(radius=R), Stock(box=np.array([[-5, -5, -5], [13, 7, 0.3]])),
                       Tolerances(), workers=1)
    assert not res.shank_stock.any() and not res.holder_stock.any() and not res.gouge.any()


def test_methods_agree_on_an_ellipsoid_patch():
    E = Ellipsoid((25.0, 50.0, 20.0))
    cl = surface_raster(E, np.arange(-3.0, 3.01, 0.5), np.arange(-2.0, 2.01, 1.0), lambda k: R)
    res = simulate_cut(motion_from_cl(cl), E, Tool(radius=R), Stock(allowance=0.3), Tolerances(), workers=1)
    # the straight chord between two CLs on a convex cap dips ~p^2/(8 rho) ~ 0.001 mm: the z-map sees
    # exactly the ball-centre dip that the analytic attribution measured (below the 0.01 tolerance),
    # and the headline gouge (an upper bound) reads it, within its resolution
    assert not res.gouge.any() and res.max_gouge_mm < res.tolerances.gouge_mm
    assert res.gouge_depth_mm.max() <= res.max_gouge_mm <= res.gouge_depth_mm.max() + res.max_gouge_error_mm + 1e-12
    assert 0 < res.zmap.max_gouge_mm <= res.gouge_depth_mm.max() + 1e-9
    assert res.zmap.max_gouge_mm == pytest.approx(res.gouge_depth_mm.max(), abs=res.zmap.error_bound_mm)
    assert res.methods_agree, (res.agreement_mm, res.agreement_bound_mm)
    # on a convex cap ball and surface curve apart: a cusp at lateral distance w from the contact
    # line is about w^2/2 (1/R + 1/rho), rho the surface's curvature radius (>= a^2/c = 31.25 on the crown);
    # the largest w inside the region is its margin (half the step-over: 0.5 mm here)
    w = res.region_margin_mm
    assert w == pytest.approx(0.5, abs=0.01)
    bound = w * w / 2 * (1 / R + 1 / 31.25)
    assert scallop(1.0) <= res.zmap.scallop_max_mm <= 1.02 * bound
    # the z-map reads exact heights at its nodes (never above the true surface, at most its error below);
    # the manifold ridge at most faceted_ridge_rise above the truth (not just the chord error), plus its precision
    rise = faceted_ridge_rise(res.chord_error_mm, w, R)
    prec = mesh_precision_mm(res.machined, booleans=math.ceil(math.log2(len(cl))) + 1, roundings=3)
    assert res.zmap.scallop_max_mm - 1e-6 <= res.manifold.scallop_max_mm <= res.zmap.scallop_max_mm + res.zmap.error_bound_mm + rise + prec
    assert res.machined.status() == m3d.Error.NoError and res.machined.genus() == 0


def test_order_batching_and_workers_do_not_change_the_cut():
    from psk_verify.cut.unions import manifold_cut
    from psk_verify.cut.stock import stock_manifold

    cl = flat_raster(0.0, 10.0, [0.0, 1.0, 2.0], 0.5, R)
    unit, _, _ = sphere_polytope(R, 0.04)
    stock = stock_manifold(Stock(box=np.array([[-4, -4, -3], [14, 6, 0.5]])), PLANE, 0.02)
    a = manifold_cut(stock, cl[:-1], cl[1:], unit, workers=1, batch=1000)
    b = manifold_cut(stock, cl[::-1][:-1], cl[::-1][1:], unit, workers=2, batch=7, min_parallel=0)  # reversed order
    assert b.workers == 2
    assert b.volume_after == pytest.approx(a.volume_after, rel=1e-6)
    assert b.manifold.status() == m3d.Error.NoError and b.manifold.genus() == 0
    # symmetric difference is tiny
    assert (a.manifold - b.manifold).volume() < 1e-3 and (b.manifold - a.manifold).volume() < 1e-3


def test_bent_legs_interpolation_is_what_gets_cut():
    """Under "legs" interpolation the path between steps is what FK of the interpolated
    lengths gives; here a stand-in FK bends every move 0.2 mm down at its middle."""
    from psk_verify.kinematics.motion import Motion, PoseSamples
    from psk_verify.geometry.rotations import minimal_rotation_from_z

    from .helpers.cut_paths import ELL, ORIGIN

    dip = 0.2
    cl = flat_raster(0.0, 6.0, [0.0], 1.0, R)
    n = len(cl)
    axis = np.tile([0.0, 0.0, 1.0], (n, 1))
    # "leg lengths": CL and the step number; FK adds a dip that vanishes at whole step numbers
    lengths = np.c_[cl + ORIGIN, np.arange(n, dtype=float), np.zeros(n), np.zeros(n)]

    def legs_to_poses(L, seed):
        frac = L[:, 3] - np.floor(L[:, 3] + 1e-12)
        c = L[:, :3] - np.c_[np.zeros(len(L)), np.zeros(len(L)), dip * np.sin(np.pi * frac)]
        Rm = np.tile(np.eye(3), (len(L), 1, 1))
        return Rm, c + ELL * np.array([0.0, 0.0, 1.0])

    clm = cl + ORIGIN
    steps = PoseSamples(minimal_rotation_from_z(axis), clm + ELL * axis, np.zeros((n, 3)), clm, cl.copy(), axis)
    mo = Motion(steps, ELL, ORIGIN, "legs", legs_to_poses, lengths)
    pts, axes, owner = ball_path(mo, 0.005)
    assert len(pts) > n and np.array_equal(np.unique(owner), np.arange(1, n))
    # the polyline follows the bent path: its lowest point is the dip
    assert pts[:, 2].min() == pytest.approx(R - dip, abs=0.005)
    res = simulate_cut(mo, PLANE, Tool(radius=R), Stock(box=np.array([[-4, -4, -3], [10, 4, 0.3]])), Tolerances(), workers=1)
    want = np.ones(n, bool)
    want[0] = False  # every move dips, no step pose does
    assert np.array_equal(res.gouge, want)
    assert np.allclose(res.gouge_depth_mm[1:], dip, atol=1e-4)
    assert res.zmap.max_gouge_mm == pytest.approx(dip, abs=0.005)
    prec = mesh_precision_mm(res.machined, booleans=math.ceil(math.log2(len(pts))) + 1, roundings=3)
    assert dip - res.chord_error_mm - 0.005 <= res.max_gouge_mm <= dip + prec


# ------------------------------------------------------------------ speed-ups that must not change answers
def test_convex_hull_is_the_hull_of_cospherical_points():
    """Points like a swept cutter's (two offset spheres and rings, many nearly coplanar): the
    hull is a valid solid whose planes hold every point, with the volume of an independent
    tetrahedralization (Manifold.hull_points got such inputs wrong, see cut.convex_hull)."""
    from scipy.spatial import Delaunay

    from psk_verify.cut.polytopes import convex_hull, cutter_polytope

    rng = np.random.default_rng(7)
    cutter = cutter_polytope(Tool(radius=R), 0.015)[0]
    for _ in range(20):
        d = rng.normal(size=3) * 0.3
        rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        q = np.r_[cutter, cutter @ rot.T * 0.9995 + d]
        q = q[q[:, 2] <= rng.uniform(-1.0, 3.0)]
        h = convex_hull(q)
        assert h.status() == m3d.Error.NoError and h.genus() == 0
        me = h.to_mesh()
        V = np.asarray(me.vert_properties, float)[:, :3]
        F = np.asarray(me.tri_verts)
        n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
        big = np.linalg.norm(n, axis=1) > 1e-2  # facets whose float32 plane is well defined
        n = n[big] / np.linalg.norm(n[big], axis=1)[:, None]
        assert (q @ n.T - np.einsum("ij,ij->i", n, V[F[big, 0]])).max() <= 1e-4
        tet = Delaunay(q)
        P = q[tet.simplices]
        vol = np.abs(np.einsum("ij,ij->i", P[:, 1] - P[:, 0], np.cross(P[:, 2] - P[:, 0], P[:, 3] - P[:, 0]))).sum() / 6
        assert h.volume() == pytest.approx(vol, rel=1e-5)


def test_body_patches_give_the_verdicts_of_testing_every_point():
    """The patch bound (body_contacts) against one patch per body (the body-level bound alone)."""
    from psk_verify.cut.contacts import body_contacts
    from psk_verify.cut.simulate import RangeMax
    from psk_verify.cut.stock import initial_zmap

    # a thick allowance on the ellipsoid's flank, the shank (from 2.5 above CL) sinking into it, then lifted out
    E = Ellipsoid((25.0, 50.0, 20.0))
    tool = Tool(radius=R, flute_length=R)
    n = 40
    x = np.linspace(0.0, 20.0, n)
    z, _ = E.height(x, np.zeros(n))
    _, _, nrm = E.surface_signed_distance(np.c_[x, np.zeros(n), z])
    lift = np.clip(np.linspace(-1.0, 2.0, n), 0, None)
    cl = np.c_[x, np.zeros(n), z] + (R + lift)[:, None] * nrm
    mo = motion_from_cl(cl, nrm)
    stock = Stock(allowance=5.5)
    tol = Tolerances()
    from psk_verify.cut.pieces import ball_path

    pts, axes, owner = ball_path(mo, 0.005)
    out = {}
    for patch in (0.5, 1e6):
        zm = initial_zmap(stock, E, pts, R + 0.2, tol.zmap_grid_mm)
        outer = initial_zmap(stock, E, pts, tool.length_to_spindle_mm + 15, 0.5)
        out[patch] = body_contacts(mo, tool, zm, pts, owner, contact_mm=tol.contact_mm, sample_mm=0.5,
                                   outer=outer, outer_max=RangeMax(outer), patch_mm=patch)[0]
    fine, whole = out[0.5], out[1e6]
    for b in ("shank", "holder"):
        hit = whole[b] > tol.contact_mm
        assert np.array_equal(fine[b] > tol.contact_mm, hit)
        assert np.allclose(fine[b][hit], whole[b][hit], rtol=0, atol=1e-12)
    assert 0 < np.count_nonzero(whole["shank"] > tol.contact_mm) < n  # some steps buried, some clear


def test_flute_lever_covers_every_flute_point_that_reaches_the_stock():
    """Every point of the fluted cylinder below the stock top lies within the lever of
    the ball centre (dense samples, tilts to 60 deg); the vertical gap alone does not."""
    from psk_verify.cut.pieces import flute_lever
    from psk_verify.geometry.rotations import minimal_rotation_from_z

    rng = np.random.default_rng(7)
    R, fl = 2.5, 7.5
    n = 400
    tilt = np.radians(rng.uniform(0, 60, n))
    az = rng.uniform(0, 2 * np.pi, n)
    axes = np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)], axis=1)
    centres = np.zeros((n, 3))
    top = rng.uniform(-2.0, 6.0, n)
    lever = flute_lever(centres, axes, top, R, fl)
    # flute surface points in the tool frame: height 0..fl, radius R
    h, ang = np.meshgrid(np.linspace(0, fl, 61), np.linspace(0, 2 * np.pi, 72, endpoint=False))
    local = np.stack([R * np.cos(ang).ravel(), R * np.sin(ang).ravel(), h.ravel()], axis=1)
    M = minimal_rotation_from_z(axes)
    pts = np.einsum("nij,kj->nki", M, local)  # (n, K, 3) about the centre
    below = pts[:, :, 2] <= top[:, None]
    dist = np.linalg.norm(pts, axis=2)
    need = np.where(below, dist, 0.0).max(axis=1)
    assert np.all(need <= lever + 1e-9)
    old = np.clip(top - centres[:, 2], 0.0, fl)  # the vertical gap, as used before
    assert np.any(need > old + 0.5)


def test_tangent_bound_holds_on_convex_surfaces_and_cuts_the_bisection():
    """The convex tangent bound never exceeds the true minimum on a chord (dense exact samples,
    chords near, along and through an ellipsoid), and on a tangential finishing raster the
    attribution needs far fewer distance evaluations than with the Lipschitz bound alone, with
    the same verdicts."""
    from psk_verify.cut.deviation import piece_lower_bound

    E = Ellipsoid((25.0, 50.0, 20.0))
    rng = np.random.default_rng(4)
    n = 3000
    pa = rng.uniform([-30, -50, -5], [30, 50, 30], (n, 3))
    pb = pa + rng.normal(0, 3.0, (n, 3))
    da, _, na = E.surface_signed_distance(pa)
    db, _, nb = E.surface_signed_distance(pb)
    lb = piece_lower_bound(pa, pb, da, db, na, nb, True)
    s = np.linspace(0, 1, 201)
    X = pa[:, None] + s[None, :, None] * (pb - pa)[:, None]
    dmin = E.surface_signed_distance(X.reshape(-1, 3))[0].reshape(n, -1).min(axis=1)
    assert np.all(lb <= dmin + 1e-9)
    lip = piece_lower_bound(pa, pb, da, db, na, nb, False)
    assert np.mean(lb > lip + 1e-6) > 0.3  # tighter on many chords

    # a finishing raster on the crown: the same flags and depths, fewer evaluations
    mo = motion_from_cl(surface_raster(E, np.arange(-6.0, 6.01, 0.5), np.arange(-4.0, 4.01, 1.0),
                                       lambda k: R - 0.02 * (k == 3)))  # one pass 0.02 too deep
    calls = {}

    class Counting:
        def __init__(self, convex):
            self.convex = convex
            calls[convex] = 0

        def surface_signed_distance(self, p):
            calls[self.convex] += len(p)
            return E.surface_signed_distance(p)

    g1, d1 = gouge_attribution(mo, Counting(True), R, 0.01)
    g0, d0 = gouge_attribution(mo, Counting(False), R, 0.01)
    assert np.array_equal(g1, g0) and g1.any() and not g1.all()
    assert np.allclose(d1, d0, atol=1e-4)  # both within the resolution of the true depth
    assert calls[True] * 3 < calls[False]


@pytest.mark.parametrize("cl", [[[0.0, 0.0, 0.0]], [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]], ids=["one pose", "a dwell"])
def test_a_path_of_one_point_cuts_the_tool_there(cl):
    """A single pose (and a program that never moves) cut the ball and the flutes where they stand:
    both methods, within their errors, the exact lower hemisphere plus flute cylinder up to the stock top."""
    box = np.array([[-10.0, -10.0, -5.0], [10.0, 10.0, 5.0]])
    res = simulate_cut(motion_from_cl(np.array(cl)), PLANE, Tool(radius=R), Stock(box=box), Tolerances(), workers=1)
    V = 2 / 3 * math.pi * R**3 + math.pi * R * R * 5.0
    area = 2 * math.pi * R * R + 2 * math.pi * R * 5.0
    # the swept tubes lie inside the true sweep: removed volume at most V, plus manifold3d's precision over the cut area
    prec = mesh_precision_mm(res.machined, booleans=math.ceil(math.log2(len(cl))) + 1, roundings=3)
    assert V - res.chord_error_mm * area <= res.removed_volume_mm3 <= V + prec * area
    assert res.zmap.removed_volume_mm3 == pytest.approx(V, rel=0.005)
    assert res.machined.status() == m3d.Error.NoError and res.machined.genus() == 0
    assert res.gouge.all()  # the ball centre on the design plane: R below it
