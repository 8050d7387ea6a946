"""Initial z-maps computed only near the path: the nodes that matter are exact, the mask is a
superset of the path's reach (checked by brute-force distances to the segments), and the
cut's numbers do not change."""
import math

import numpy as np
import pytest

from psk_verify.cut.stock import Stock, initial_zmap
from psk_verify.cut.simulate import simulate_cut
from psk_verify.geometry.surface import Ellipsoid
from psk_verify.tolerances import Tolerances
from psk_verify.geometry.tool import Tool
from psk_verify.cut.zmap import near_path_mask

from .helpers.cut_paths import motion_from_cl, surface_raster

E = Ellipsoid((25.0, 50.0, 20.0))


def _dist_to_polyline(X, Y, P):
    """Plan distance of every node to the polyline P (K, 2), brute force over all segments."""
    q = np.c_[X.ravel(), Y.ravel()]
    best = np.full(len(q), np.inf)
    for a, b in zip(P[:-1], P[1:]):
        d = b - a
        L2 = float(d @ d)
        t = np.zeros(len(q)) if L2 == 0 else np.clip((q - a) @ d / L2, 0, 1)
        best = np.minimum(best, np.linalg.norm(q - (a + t[:, None] * d), axis=1))
    if len(P) == 1:
        best = np.linalg.norm(q - P[0], axis=1)
    return best.reshape(X.shape)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_mask_holds_every_node_within_reach_of_the_path(seed):
    rng = np.random.default_rng(seed)
    g = 0.05 * (1 + seed)
    xs = -10 + g * np.arange(int(20 / g) + 1)
    ys = -8 + g * np.arange(int(16 / g) + 1)
    # long and short segments, a repeated point, points outside the grid
    P = np.cumsum(rng.normal(0, 3.0, (12, 2)), axis=0)
    P[4] = P[3]
    P[7:] += rng.normal(0, 0.1, (5, 2))
    reach = rng.uniform(0.3, 3.0)
    m = near_path_mask(xs, ys, P, reach)
    X, Y = np.meshgrid(xs, ys)
    d = _dist_to_polyline(X, Y, P)
    assert np.all(m[d <= reach])  # superset
    assert not np.any(m[d > 1.5 * reach + 1e-9])  # and not much more: reach + spacing / 2 at most
    one = near_path_mask(xs, ys, P[:1], reach)  # a path of one point: its disc
    assert np.all(one[_dist_to_polyline(X, Y, P[:1]) <= reach])


@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_a_diagonal_path_computes_few_nodes_of_its_box():
    """Work follows the path: a diagonal across the crown computes a strip, not the box."""
    calls = []

    class Counting(Ellipsoid):
        def height(self, x, y):
            calls.append(np.size(x))
            return super().height(x, y)

    S = Counting((25.0, 50.0, 20.0))
    stock = Stock(allowance=0.3)
    t = np.linspace(-1, 1, 81)[:, None]
    pts = np.c_[15 * t, 30 * t, np.full_like(t, 30.0)]
    coarse = initial_zmap(stock, S, pts, 20.0, 0.5)
    calls.clear()
    fine = initial_zmap(stock, S, pts, 2.7, 0.05, fill=coarse)
    assert sum(calls) < 0.3 * fine.z.size  # a strip of width ~2.5 reach along the 67 mm diagonal
    full = initial_zmap(stock, E, pts, 2.7, 0.05)
    assert full.z.shape == fine.z.shape
    X, Y = np.meshgrid(full.xs, full.ys)
    d = _dist_to_polyline(X, Y, pts[:, :2])
    near = d <= 2.7
    assert np.array_equal(fine.z[near], full.z[near])  # bit for bit where the path reaches
    far = ~near_path_mask(full.xs, full.ys, pts[:, :2], 2.7)
    assert np.array_equal(fine.z[far], coarse.lookup_max(X[far], Y[far]))


def test_cut_numbers_do_not_depend_on_the_mask(monkeypatch):
    """An ellipsoid patch, tilted tool: the cut with the masked fine map gives the numbers of
    the cut with the whole map computed exactly."""
    import psk_verify.cut.simulate as cut_mod

    cl = surface_raster(E, np.arange(-3.0, 3.01, 0.5), np.arange(-2.0, 2.01, 1.0), lambda k: 2.5)
    tilt = math.radians(20.0)
    axes = np.tile([math.sin(tilt), 0.0, math.cos(tilt)], (len(cl), 1))
    args = (motion_from_cl(cl, axes), E, Tool(radius=2.5), Stock(allowance=0.3), Tolerances())
    masked = simulate_cut(*args, workers=1)
    real = cut_mod.initial_zmap
    monkeypatch.setattr(cut_mod, "initial_zmap", lambda *a, fill=None: real(*a))
    whole = simulate_cut(*args, workers=1)
    for f in ("max_gouge_mm", "removed_volume_mm3"):
        assert getattr(masked.zmap, f) == getattr(whole.zmap, f), f
    assert masked.zmap.scallop_max_mm == whole.zmap.scallop_max_mm
    assert np.array_equal(masked.shank_penetration_mm, whole.shank_penetration_mm)
    assert np.array_equal(masked.holder_penetration_mm, whole.holder_penetration_mm)
