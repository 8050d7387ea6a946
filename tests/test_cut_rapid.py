"""Rapid moves in the cut (issue 13): ``rapid_stock`` against a brute-force sequential cut,
the machined region without the rapids, and the code through the pipeline."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from psk_verify.cut.deviation import cc_samples
from psk_verify.cut.rapid import rapid_segments, rapid_stock_steps
from psk_verify.cut.zmap import ZMap


def _brute(P, owner, rapid, z0, x0, y0, g, R, depth):
    """Sequential cut by dense balls (200 per segment, not the capsule formula): the
    deepest penetration of each rapid segment's balls into the field left by the
    segments before it; returns per step the largest such depth."""
    ny, nx = z0.shape
    X, Y = np.meshgrid(x0 + g * np.arange(nx), y0 + g * np.arange(ny))
    z = z0.copy()
    pen = np.full(int(owner.max()) + 1, -np.inf)
    for k in range(len(P) - 1):
        s = np.linspace(0, 1, 201)[:, None]
        C = P[k] + s * (P[k + 1] - P[k])
        d2 = (X[None] - C[:, 0, None, None]) ** 2 + (Y[None] - C[:, 1, None, None]) ** 2
        bottom = np.where(d2 <= R * R, C[:, 2, None, None] - np.sqrt(np.maximum(R * R - d2, 0)), np.inf).min(axis=0)
        if rapid[owner[k]]:
            pen[owner[k]] = max(pen[owner[k]], float(np.max(np.where(np.isfinite(z), z - bottom, -np.inf))))
        z = np.minimum(z, bottom)
    return pen


@pytest.mark.parametrize("seed", range(5))
def test_rapid_stock_matches_a_brute_force_sequential_cut(seed):
    rng = np.random.default_rng(seed)
    g, R, depth = 0.25, 2.0, 0.01
    nx = ny = 61
    X, Y = np.meshgrid(g * np.arange(nx), g * np.arange(ny))
    z0 = 5.0 + 0.8 * np.sin(X / 2.0) * np.cos(Y / 3.0)
    z0[:5, :5] = -np.inf  # a corner without material
    n = 25
    P = np.cumsum(rng.normal(0, 2.0, (n, 3)), axis=0)
    P[:, :2] = 7.5 + np.clip(P[:, :2] - P[:, :2].mean(axis=0), -9, 9)
    P[:, 2] = rng.uniform(5.5, 9.0, n)
    owner = np.arange(1, n)
    rapid = rng.random(n) < 0.5
    got = rapid_stock_steps(P, owner, rapid, ZMap(0.0, 0.0, g, z0), R, depth, n)
    pen = _brute(P, owner, rapid, z0, 0.0, 0.0, g, R, depth)
    clear = np.abs(pen - depth) > 2e-3  # the 200 balls sit above the capsule by < (L/200)^2 / 2R
    both = pen[np.flatnonzero(rapid[1:]) + 1]
    assert (both > depth + 2e-3).any() and (both < depth - 2e-3).any()  # both answers occur
    for s in np.flatnonzero(rapid[1:]) + 1:
        if clear[s]:
            assert got[s] == (pen[s] > depth), (s, pen[s])
    assert not got[~rapid].any()


def test_rapid_step_zero_and_no_rapid():
    z0 = np.full((41, 41), 5.0)
    zm = ZMap(0.0, 0.0, 0.25, z0)
    P = np.array([[5.0, 5.0, 6.0], [6.0, 5.0, 20.0]])  # the ball at step 0 is 1 mm into the stock
    assert rapid_stock_steps(P, np.array([1]), np.array([True, False]), zm, 2.0, 0.01, 2).tolist() == [True, False]
    assert rapid_stock_steps(P + [0, 0, 1.2], np.array([1]), np.array([True, True]), zm, 2.0, 0.01, 2).tolist() == [False, False]
    assert np.array_equal(zm.z, z0)  # the map it was given is not cut
    assert rapid_segments(np.array([1]), None) is None and rapid_segments(np.array([1]), np.array([False, False])) is None


def test_retract_through_cut_material_is_not_flagged_plunge_onto_stock_is():
    """Cut along y = 5 at z = 6 (ball R 2 into a flat top at 5), then rapid up: the ball
    leaves through what it cut (not flagged). A rapid down onto uncut stock at x = 15 is."""
    zm = ZMap(0.0, 0.0, 0.1, np.full((101, 201), 5.0))
    P = np.array([[2.0, 5.0, 6.0], [10.0, 5.0, 6.0], [10.0, 5.0, 20.0], [15.0, 5.0, 20.0], [15.0, 5.0, 6.0]])
    rapid = np.array([False, False, True, True, True])
    got = rapid_stock_steps(P, np.arange(1, 5), rapid, zm, 2.0, 0.01, 5)
    assert got.tolist() == [False, False, False, False, True]


class _Flat:
    """z = 0 plane as the design: closest point straight below."""

    def bounds(self):
        return np.array([-50.0, -50.0, -10.0]), np.array([50.0, 50.0, 0.0])

    def surface_signed_distance(self, Q):
        Q = np.asarray(Q, float)
        c = Q.copy()
        c[:, 2] = 0.0
        return Q[:, 2], c, None


def test_rapid_segments_leave_the_machined_region():
    """Contact samples of a path whose last segment is a rapid traverse to x = 40: none
    past the cutting moves' x with ``keep``; some without (the independent fact: the
    samples' x lie on the kept segments)."""
    P = np.array([[0.0, 0, 2], [5, 0, 2], [10, 0, 2], [15, 0, 2], [40, 0, 20]])
    owner = np.arange(1, 5)
    rapid = np.array([False, False, False, False, True])
    cc_all, _ = cc_samples(P, owner, _Flat())
    cc_keep, _ = cc_samples(P, owner, _Flat(), keep=~rapid_segments(owner, rapid))
    assert cc_all[:, 0].max() == 40.0 and (cc_all[:, 0] > 15).any()
    assert cc_keep[:, 0].max() <= 15.0 and cc_keep[:, 0].min() == 0.0


def test_rapid_moves_through_the_pipeline_cap_case():
    """The cap raster with rapid moves around it (checks: cut): a rapid plunge onto the
    uncut stock is ``rapid_stock``; the retract from the last cutting pose and a high
    traverse over uncut stock beyond the raster are not; and that traverse does not
    make the stock under it (0.3 mm allowance, uncut) count as excess."""
    from psk_verify.geometry.toolpath import Toolpath
    from psk_verify.io.case import load_case
    from psk_verify.verify import load_toolpath, verify

    case = load_case(Path(__file__).resolve().parents[1] / "cases" / "paper-ellipsoid-cap.toml")
    tp = load_toolpath(case)
    up = np.array([0.0, 0.0, 15.0])
    z = np.array([[0.0, 0.0, 1.0]])
    cl = np.vstack([tp.cl[:1] + up, tp.cl, tp.cl[-1:] + up, [[-20.0, 23.5, 40.0], [-20.0, 0.0, 40.0]]])
    ax = np.vstack([tp.axis[:1], tp.axis, tp.axis[-1:], z, z])
    n = len(cl)
    rapid = np.zeros(n, bool)
    rapid[[0, 1, n - 3, n - 2, n - 1]] = True  # FROM above, plunge onto cl[0]; retract, traverse
    tpr = Toolpath(cl=cl, axis=ax, pass_index=np.zeros(n, int), rapid=rapid, source="rapids")
    res = verify(case, toolpath=tpr, checks=("cut",))
    assert "rapid_stock" in res.reasons.codes
    flagged = np.flatnonzero(res.reasons.flags[:, res.reasons.codes.index("rapid_stock")])
    assert flagged.tolist() == [1], flagged
    assert res.cut.summary()["rapid_stock_steps"] == 1
    # the stock under the traverse is 0.3 mm above the design and uncut: were the traverse
    # part of the machined region, the excess would be at least that
    assert res.cut.max_excess_mm < 0.2, res.cut.max_excess_mm


def test_a_rapid_ten_thousand_km_long_is_clipped_to_the_map():
    """Rows 2e7 mm apart (issue 18's shape) as a rapid through the stock: flagged, and the
    work is the map's (a few pieces), not 4e6 pieces of 2R."""
    import time

    zm = ZMap(0.0, 0.0, 0.1, np.full((101, 101), 5.0))
    P = np.array([[-1e7, 5.0, 6.0], [1e7, 5.0, 6.0], [1e7, 5.0, 60.0], [-1e7, 5.0, 60.0]])
    t = time.perf_counter()
    got = rapid_stock_steps(P, np.arange(1, 4), np.array([True, True, True, True]), zm, 2.0, 0.01, 4)
    assert got.tolist() == [False, True, False, False]
    assert time.perf_counter() - t < 20.0
