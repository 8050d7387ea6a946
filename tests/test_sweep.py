"""The ball's sweep as tube pieces (psk_verify.cut.sweep): inscribed, embedded, and within the stated chord error.

Checked against independent computations: exact point-to-polyline distances of
dense samples on the surfaces, the generalized winding number of sample points
(an embedded closed surface has winding 0 or 1 everywhere, a self-overlapping one
reaches 2), and the capsule reference cut.
"""
from __future__ import annotations

import math

import manifold3d as m3d
import numpy as np
import pytest

from psk_verify.cut import sweep
from psk_verify.geometry.segments import point_segment_distance
from psk_verify.cut.stock import Stock, stock_manifold
from psk_verify.cut.unions import manifold_cut, start_sweep_unions, finish_manifold_cut
from psk_verify.cut.polytopes import sphere_polytope
from psk_verify.geometry.surface import Plane

R = 2.5


def polyline_distance(X: np.ndarray, P: np.ndarray) -> np.ndarray:
    """Exact distance of points X (n, 3) to the polyline P (m, 3)."""
    return np.min([point_segment_distance(X, a, b) for a, b in zip(P[:-1], P[1:])], axis=0)


def surface_samples(V: np.ndarray, F: np.ndarray, per_face: int, rng) -> np.ndarray:
    u = rng.random((len(F), per_face, 2))
    flip = u.sum(-1) > 1
    u[flip] = 1 - u[flip]
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    X = A[:, None] + u[..., :1] * (B - A)[:, None] + u[..., 1:] * (C - A)[:, None]
    return np.concatenate([X.reshape(-1, 3), V])


def winding(X: np.ndarray, V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Generalized winding number (van Oosterom and Strackee solid angles)."""
    w = np.zeros(len(X))
    for s in range(0, len(F), 2000):
        f = F[s:s + 2000]
        a = V[f[:, 0]][None] - X[:, None]
        b = V[f[:, 1]][None] - X[:, None]
        c = V[f[:, 2]][None] - X[:, None]
        la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, c))
        num = np.einsum("...i,...i", a, np.cross(b, c))
        den = la * lb * lc + np.einsum("...i,...i", a, b) * lc + np.einsum("...i,...i", b, c) * la \
            + np.einsum("...i,...i", c, a) * lb
        w += 2 * np.arctan2(num, den).sum(axis=1)
    return w / (4 * math.pi)


def wavy_path(n=120, seed=0):
    rng = np.random.default_rng(seed)
    s = np.linspace(0, 30, n)
    P = np.c_[s, 3 * np.sin(s / 5), 2 * np.cos(s / 7)] + 0.01 * rng.standard_normal((n, 3))
    P = np.concatenate([P, P[-1] + np.c_[np.zeros(5), np.linspace(0.5, 2.5, 5), np.zeros(5)]])  # a sharp corner
    return P


@pytest.mark.parametrize("radius, chord", [(2.5, 0.015), (1.0, 0.005), (6.0, 0.05)])
def test_tube_spec_meets_its_budget(radius, chord):
    spec = sweep.tube_spec(radius, chord)
    assert spec.cap_error <= 0.9 * chord
    assert radius * (1 - math.cos(math.pi / spec.sides) * math.cos(spec.max_turn / 2)) <= 0.9 * chord + 1e-12


def test_pieces_cover_the_path_once_and_split_at_sharp_turns():
    P = wavy_path()
    spec = sweep.tube_spec(R, 0.015)
    pcs = sweep.split_pieces(P, spec)
    assert pcs[0][0] == 0 and pcs[-1][1] == len(P) - 1
    assert all(a[1] == b[0] for a, b in zip(pcs[:-1], pcs[1:]))
    assert all(e > s for s, e in pcs)
    T = np.diff(P, axis=0)
    T /= np.linalg.norm(T, axis=1)[:, None]
    sharp = np.flatnonzero(np.einsum("ij,ij->i", T[:-1], T[1:]) < math.cos(spec.max_turn)) + 1
    assert set(sharp) <= {s for s, _ in pcs}


@pytest.mark.parametrize("flat_starts", [False, True])
def test_tube_union_is_inscribed_and_within_its_stated_chord_error(flat_starts):
    """Also with every piece after the first closed by its flat first ring (as the cut builds them)."""
    P = wavy_path()
    spec = sweep.tube_spec(R, 0.015)
    rng = np.random.default_rng(1)
    parts, err = [], 0.0
    for k, (s, e) in enumerate(sweep.split_pieces(P, spec)):
        V, F = sweep.tube_mesh(P[s:e + 1], spec, start_cap=not flat_starts or k == 0)
        err = max(err, sweep.tube_error(P[s:e + 1], V, spec))
        # inscribed: every surface point within R of the path (exact distances)
        X = surface_samples(V, F, 2, rng)
        assert polyline_distance(X, P[s:e + 1]).max() <= R + 1e-9
        m = m3d.Manifold(m3d.Mesh(vert_properties=V.astype(np.float32), tri_verts=F.astype(np.uint32)))
        assert m.status() == m3d.Error.NoError and m.volume() > 0 and m.genus() == 0
        parts.append(m)
    assert err <= 0.015
    U = m3d.Manifold.batch_boolean(parts, m3d.OpType.Add)
    me = U.to_mesh()
    V, F = np.asarray(me.vert_properties, float)[:, :3], np.asarray(me.tri_verts)
    X = surface_samples(V, F, 3, rng)
    d = polyline_distance(X, P)
    # the union's surface lies between the stated error inside the true sweep and the sweep itself
    # (float32 vertices: 4e-6 mm at 30 mm)
    assert d.max() <= R + 1e-5
    assert d.min() >= R - err - 1e-5
    assert R - d.min() > 0.3 * err  # the bound is not loose by orders of magnitude


def test_ring_test_splits_a_turn_tighter_than_the_ball():
    # a U-turn of radius 1.2 mm < R: one tube around it would fold into itself on the inside
    a = np.linspace(0, math.pi, 40)
    P = np.c_[1.2 * np.cos(a), 1.2 * np.sin(a), np.zeros_like(a)]
    P = np.concatenate([np.c_[np.full(6, 1.2), np.linspace(-5, -0.25, 6), np.zeros(6)], P,
                        np.c_[np.full(6, -1.2), np.linspace(-0.25, -5, 6), np.zeros(6)]])
    spec = sweep.tube_spec(R, 0.05)
    spec = sweep.TubeSpec(spec.radius, spec.sides, spec.cap_steps, math.pi, spec.cap_error)  # no turn splits
    grid = np.stack(np.meshgrid(np.linspace(-4, 4, 17), np.linspace(-6, 4, 21), np.linspace(-2, 2, 5)), -1).reshape(-1, 3)
    near = grid[polyline_distance(grid, P) < R - 0.1]
    # the negative control: one tube around the whole turn overlaps itself
    V, F = sweep.tube_mesh(P, spec)
    assert winding(near, V, F).max() > 1.5
    assert sweep._embedded(P, R) is not None
    pcs = sweep.split_pieces(P, spec)
    assert len(pcs) > 1
    # every piece of more than one segment, and a few single ones, has winding 0 or 1 everywhere
    for s, e in [p for p in pcs if p[1] - p[0] > 1] + pcs[1:4]:
        V, F = sweep.tube_mesh(P[s:e + 1], spec)
        w = winding(near, V, F)
        assert np.all((np.abs(w) < 1e-6) | (np.abs(w - 1) < 1e-6)), np.unique(np.round(w, 3))


def test_tubes_and_capsules_cut_the_same_part_within_their_chord_errors():
    # a zig-zag raster over a flat stock: the tube cut and the capsule reference cut are both
    # inscribed in the true sweep, so each removes at most the exact volume and at least that less
    # its chord error times the cut area; they differ by at most the sum
    xs = np.arange(0.0, 10.01, 0.5)
    P = np.concatenate([np.c_[xs if k % 2 == 0 else xs[::-1], np.full_like(xs, y), np.full_like(xs, R - 0.4)]
                        for k, y in enumerate([0.0, 1.0, 2.0])])
    stock = stock_manifold(Stock(box=np.array([[-4, -4, -3], [14, 6, 0.0]])), Plane(), 0.02)
    spec = sweep.tube_spec(R, 0.015)
    keep = sweep.dedupe(P, 1e-6)
    Q = P[keep]
    pcs = sweep.split_pieces(Q, spec)
    tube = finish_manifold_cut(stock, start_sweep_unions(Q, pcs, spec, keep, [], [], workers=1))
    tube2 = finish_manifold_cut(stock, start_sweep_unions(Q, pcs, spec, keep, [], [], workers=2, min_parallel=0))
    assert tube2.workers == 2 and tube2.volume_after == pytest.approx(tube.volume_after, rel=1e-6)
    # the path reversed: other ring frames and caps, the same set up to the faceting
    Qr = Q[::-1].copy()
    back = finish_manifold_cut(stock, start_sweep_unions(Qr, sweep.split_pieces(Qr, spec), spec, np.arange(len(Qr)),
                                                         workers=1))
    area = 12.0 * 5.0  # plan area of the cut, generous
    assert abs(back.volume_after - tube.volume_after) <= max(back.tube_error_mm, tube.tube_error_mm) * area
    assert (tube.manifold - back.manifold).volume() <= tube.tube_error_mm * area
    unit, cerr, _ = sphere_polytope(R, 0.015)
    caps = manifold_cut(stock, P[:-1], P[1:], unit, workers=1)
    removed_t = tube.volume_before - tube.volume_after
    removed_c = caps.volume_before - caps.volume_after
    assert tube.tube_error_mm <= 0.015
    assert abs(removed_t - removed_c) <= (tube.tube_error_mm + cerr) * area
    assert tube.manifold.status() == m3d.Error.NoError and tube.manifold.genus() == 0


def _in_hull(X, equations, block=16):
    """``np.all(X @ eq[:, :3].T + eq[:, 3] <= 0, axis=1)``, the facets taken a block at a time
    on the points still inside: the same mask, without testing every facet on the (many)
    box samples an early facet already rejects."""
    keep = np.arange(len(X))
    for a in range(0, len(equations), block):
        e = equations[a:a + block]
        keep = keep[np.all(X[keep] @ e[:, :3].T + e[:, 3] <= 0, axis=1)]
    mask = np.zeros(len(X), bool)
    mask[keep] = True
    return mask


def flute_items_hold_the_stock(c0, c1, a0, a1, stock_map, in_stock, rng, z_cap) -> tuple[int, int]:
    """Plan the flute hulls over ``stock_map`` and check them against dense samples of each move's
    full hull: a sample in the stock (``in_stock(X)``) must lie in the move's cut hull, and a move
    left out must have none. ``z_cap(lo, hi)`` bounds the sampled heights. Returns
    ``(moves with samples in the stock, moves kept)``."""
    from scipy.spatial import ConvexHull

    from psk_verify.cut.unions import posed_corners
    from psk_verify.cut.polytopes import convex_hull, flute_polytope
    from psk_verify.cut.pieces import flute_items, plane_clips
    from psk_verify.geometry.tool import Tool

    tool = Tool(radius=R)
    corners, _ = flute_polytope(tool, 0.015)
    planes = plane_clips(c0, c1, a0, a1, stock_map, R, tool.flute_length)
    moves, items = flute_items(c0, c1, a0, a1, np.ones(len(c0)), planes, corners)
    kept_by = dict(zip(moves, items))
    hit = 0
    for k in range(len(c0)):
        full = np.concatenate([posed_corners(c0[k:k + 1], a0[k:k + 1], np.ones(1), corners)[0],
                               posed_corners(c1[k:k + 1], a1[k:k + 1], np.ones(1), corners)[0]])
        hf = ConvexHull(full)
        lo, hi = full.min(axis=0), full.max(axis=0)
        hi[2] = min(hi[2], z_cap(lo, hi))
        if hi[2] <= lo[2]:
            continue
        X = lo + (hi - lo) * rng.random((25000, 3))
        X = X[_in_hull(X, hf.equations)]
        X = X[in_stock(X)]
        if not len(X):
            continue
        assert k in kept_by, k
        q, normal, offset = kept_by[k]
        cut = convex_hull(q).trim_by_plane(list(-normal), -offset)  # as the sweep worker does
        h = ConvexHull(np.asarray(cut.to_mesh().vert_properties, float)[:, :3])
        assert np.all(X @ h.equations[:, :3].T + h.equations[:, 3] <= 2e-5), k  # float32 corners
        hit += 1
    return hit, len(moves)


def test_flute_clip_keeps_every_part_of_the_flute_hull_under_the_stock():
    """Random tilted moves over an allowance stock on an ellipsoid: points of the full flute hull
    (both poses) that lie in the stock (exact stock top) are inside the hull cut by the move's
    plane, and moves left out have no such point."""
    from psk_verify.cut.stock import initial_zmap, stock_top
    from psk_verify.geometry.surface import Ellipsoid
    from psk_verify.geometry.tool import Tool

    rng = np.random.default_rng(3)
    E = Ellipsoid((25.0, 50.0, 20.0))
    stock = Stock(allowance=0.3)
    tool = Tool(radius=R)
    n = 60
    xy = rng.uniform(-15, 15, (n, 2))
    z, _ = E.height(xy[:, 0], xy[:, 1])
    _, _, nrm = E.surface_signed_distance(np.c_[xy, z])
    c0 = np.c_[xy, z] + (R + rng.uniform(-1.0, 0.1, n))[:, None] * nrm  # some below the allowance
    step = rng.normal(size=(n, 3))
    step -= np.einsum("ij,ij->i", step, nrm)[:, None] * nrm
    length = np.where(rng.random(n) < 0.2, rng.uniform(2, 12, n), 0.5)  # some long moves
    c1 = c0 + length[:, None] * step / np.linalg.norm(step, axis=1)[:, None]
    c1[::7, 2] -= 0.8  # some plunge into the stock
    tilt = np.radians(rng.uniform(0, 85, (n, 1)))  # up to side milling
    side = rng.normal(size=(n, 3))
    a0 = nrm + np.tan(tilt) * (side - np.einsum("ij,ij->i", side, nrm)[:, None] * nrm) / np.linalg.norm(side, axis=1)[:, None]
    a0 /= np.linalg.norm(a0, axis=1)[:, None]
    a1 = a0 + np.where(rng.random((n, 1)) < 0.3, 0.4, 0.05) * rng.normal(size=(n, 3))  # some large turns
    a1 /= np.linalg.norm(a1, axis=1)[:, None]
    near = initial_zmap(stock, E, np.r_[c0, c1], R + tool.flute_length, 0.25)
    hit, kept = flute_items_hold_the_stock(
        c0, c1, a0, a1, near, lambda X: X[:, 2] < stock_top(stock, E, X[:, 0], X[:, 1]) - 1e-9, rng,
        lambda lo, hi: lo[2] + 3.0)  # the stock is near the hull's bottom
    assert hit >= 5 and kept < n  # both kinds occur


def test_plane_moments_give_the_least_squares_slope_of_any_rectangle():
    from psk_verify.cut.pieces import Moments
    from psk_verify.cut.zmap import ZMap

    rng = np.random.default_rng(11)
    z = 40 + 0.3 * np.arange(60)[None, :] - 0.2 * np.arange(50)[:, None] + rng.normal(0, 0.5, (50, 60))
    z[rng.random(z.shape) < 0.2] = -np.inf  # holes: no stock
    m = Moments(ZMap(-3.0, 7.0, 0.25, z))
    i0 = rng.integers(0, 50, 40)
    j0 = rng.integers(0, 40, 40)
    i1 = i0 + rng.integers(1, 10, 40)
    j1 = j0 + rng.integers(1, 10, 40)
    b, c = m.slopes(i0, i1, j0, j1)
    for k in range(40):
        J, I = np.mgrid[j0[k]:j1[k] + 1, i0[k]:i1[k] + 1]
        f = np.isfinite(z[J, I])
        M = np.c_[np.ones(f.sum()), I[f], J[f]]
        sol = np.linalg.lstsq(M, z[J, I][f], rcond=None)[0]
        assert (b[k], c[k]) == pytest.approx((sol[1], sol[2]), abs=1e-8)


def turned_axes(rng, n, max_tilt_deg, big_turn, share):
    """Tool axes at both ends of n moves: tilts up to ``max_tilt_deg``, a ``share`` of them turned
    by about ``big_turn`` rad (the rest by 0.02-0.03), never below 3 deg above the horizon."""
    tilt = np.radians(rng.uniform(0, max_tilt_deg, n))
    az = rng.uniform(0, 2 * np.pi, n)
    a0 = np.c_[np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)]
    a1 = a0 + np.where(rng.random((n, 1)) < share, big_turn, 0.025) * rng.normal(size=(n, 3))
    a1[a1[:, 2] < 0.05, 2] = 0.05
    return a0, a1 / np.linalg.norm(a1, axis=1)[:, None]


@pytest.mark.parametrize("seed", [0, 1])
def test_flute_planes_hold_the_stock_next_to_pillars(seed):
    """A flat stock map with pillars next to the moves (the stock between nodes is their highest
    neighbour): every point of a flute hull that is in the stock lies in the cut hull. Pillars
    just outside a window that does not hold the hull's stock break it: planes fitted over the
    flutes' ball-level footprint failed here (the reach bound itself: the next test)."""
    from psk_verify.cut.zmap import ZMap

    rng = np.random.default_rng(seed)
    g = 0.25
    z = np.zeros((161, 161))  # [-20, 20]^2, top at 0
    for _ in range(60):  # pillars 0.5 - 1 mm wide, 1 - 8 mm tall
        i, j = rng.integers(4, 156, 2)
        w = rng.integers(2, 5)
        z[j:j + w, i:i + w] = rng.uniform(1, 8)
    zmap = ZMap(-20.0, -20.0, g, z)

    def top(X):
        fx, fy = (X[:, 0] + 20) / g, (X[:, 1] + 20) / g
        i, j = np.clip(np.floor(fx).astype(int), 0, 159), np.clip(np.floor(fy).astype(int), 0, 159)
        return np.maximum.reduce([z[j, i], z[j, i + 1], z[j + 1, i], z[j + 1, i + 1]])

    n = 80
    c0 = np.c_[rng.uniform(-12, 12, (n, 2)), rng.uniform(R - 0.3, R + 6, n)]
    step = rng.normal(size=(n, 3))
    step[:, 2] *= 0.3
    length = np.where(rng.random(n) < 0.3, rng.uniform(2, 8, n), 0.5)
    ramp = rng.random(n) < 0.3  # steep ramps up and down: the move's direction against the plane
    step[ramp, 2] = np.sign(step[ramp, 2]) * 2.0 * np.linalg.norm(step[ramp, :2], axis=1)
    c1 = c0 + length[:, None] * step / np.linalg.norm(step, axis=1)[:, None]
    a0, a1 = turned_axes(rng, n, 80, 0.5, 0.4)
    hit, kept = flute_items_hold_the_stock(c0, c1, a0, a1, zmap, lambda X: X[:, 2] < top(X) - 1e-9, rng,
                                           lambda lo, hi: 8.0)
    assert hit >= 10 and kept < n


def test_flute_reach_holds_every_hull_point_under_the_plane():
    """Random moves (long, ramped, turned) and random planes: every point of the flute hull of
    the two poses under the plane lies within flute_reach of the box of the two CLs."""
    from psk_verify.cut.unions import posed_corners
    from psk_verify.cut.polytopes import flute_polytope
    from psk_verify.cut.pieces import flute_reach
    from psk_verify.geometry.tool import Tool

    rng = np.random.default_rng(8)
    tool = Tool(radius=R)
    n = 150
    c0 = rng.uniform(-5, 5, (n, 3))
    d = rng.normal(size=(n, 3)) * np.where(rng.random((n, 1)) < 0.5, 3.0, 0.3)
    c1 = c0 + d
    a0, a1 = turned_axes(rng, n, 85, 1.0, 0.5)
    b, c = rng.normal(0, 1.0, n), rng.normal(0, 1.0, n)
    corners, _ = flute_polytope(tool, 0.01)
    worst = -np.inf
    for k in range(n):
        full = np.concatenate([posed_corners(c0[k:k + 1], a0[k:k + 1], np.ones(1), corners)[0],
                               posed_corners(c1[k:k + 1], a1[k:k + 1], np.ones(1), corners)[0]])
        res_c = full[:, 2] - b[k] * full[:, 0] - c[k] * full[:, 1]
        a = np.quantile(res_c, rng.uniform(0.02, 0.5))  # a plane through the hull's lower part
        w = rng.dirichlet(np.full(len(full), 0.02), 2000)
        X = np.concatenate([w @ full, full])
        X = X[X[:, 2] - b[k] * X[:, 0] - c[k] * X[:, 1] <= a]
        r = flute_reach(b[k:k + 1], c[k:k + 1], np.array([a]), c0[k:k + 1], c1[k:k + 1], a0[k:k + 1], a1[k:k + 1],
                        R, tool.flute_length)[0]
        lo, hi = np.minimum(c0[k], c1[k])[:2], np.maximum(c0[k], c1[k])[:2]
        out = np.maximum(np.maximum(lo - X[:, :2], X[:, :2] - hi), 0).max(axis=1)  # Chebyshev distance to the box
        worst = max(worst, float((out - r).max(initial=-np.inf)))
    assert worst <= 1e-9
    assert worst > -0.5  # the bound is not loose everywhere
