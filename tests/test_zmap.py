"""z-map helpers against brute force."""
import numpy as np
import pytest

from psk_verify.cut.zmap import RangeMax, ZMap


def test_range_max_matches_brute_force():
    rng = np.random.default_rng(0)
    z = rng.normal(size=(37, 53))
    z[5:9, 10:20] = -np.inf
    zm = ZMap(1.0, 2.0, 0.5, z)
    rm = RangeMax(zm)
    lo = rng.uniform(-5, 30, (800, 2))
    hi = lo + rng.uniform(0, 10, (800, 2))
    q = rm.query(lo, hi)
    X, Y = np.meshgrid(zm.xs, zm.ys)
    for k in range(len(lo)):
        # the rectangle widened to the enclosing nodes
        x0 = np.floor((lo[k, 0] - 1) / 0.5) * 0.5 + 1 - 1e-9
        x1 = np.ceil((hi[k, 0] - 1) / 0.5) * 0.5 + 1 + 1e-9
        y0 = np.floor((lo[k, 1] - 2) / 0.5) * 0.5 + 2 - 1e-9
        y1 = np.ceil((hi[k, 1] - 2) / 0.5) * 0.5 + 2 + 1e-9
        sel = (X >= x0) & (X <= x1) & (Y >= y0) & (Y <= y1)
        bf = z[sel].max() if sel.any() else -np.inf
        assert bf == q[k], (k, bf, q[k])


def test_zmap_deviation_judges_only_gentle_slopes(monkeypatch):
    """The height field's numbers cover design slopes within ZMAP_MAX_SLOPE_DEG: a column
    beside the ellipsoid's vertical flank (lowered by a ball passing beside the wall, which
    a height field cannot represent) is not the z-map's to judge; one over the crown is."""
    from psk_verify.cut import deviation
    from psk_verify.cut.deviation import zmap_deviation
    from psk_verify.geometry.surface import Ellipsoid
    from psk_verify.cut.zmap import ZMap

    E = Ellipsoid((25.0, 50.0, 20.0))

    def h(X, Y):
        z, ok = E.height(X, Y)
        return np.where(ok, z, np.nan)

    zm = ZMap.over(np.array([-26.0, -5.0]), np.array([26.0, 5.0]), 0.5, lambda X, Y: np.full(np.shape(X), 30.0))
    z0 = zm.z.copy()
    design = h(*np.meshgrid(zm.xs, zm.ys))
    zm.z[:] = np.where(np.isfinite(design), design + 0.01, 30.0)  # cut to 0.01 above design over the footprint
    row = int(np.argmin(np.abs(zm.ys)))
    beside = (row, int(np.argmin(np.abs(zm.xs - 25.5))))  # outside the footprint, beside the wall
    zm.z[beside] = 5.0
    cc = np.c_[np.linspace(-24.0, 24.0, 97), np.zeros(97), np.zeros(97)]
    cc[:, 2] = h(cc[:, 0], cc[:, 1])
    dev = zmap_deviation(zm, z0, E, cc, 2.0)
    assert dev.max_excess == pytest.approx(0.01, abs=0.005)
    assert 0.0 < dev.gentle_fraction < 1.0
    monkeypatch.setattr(deviation, "ZMAP_MAX_SLOPE_DEG", 90.0)  # judged everywhere: the column counts
    assert zmap_deviation(zm, z0, E, cc, 2.0).max_excess > 0.3
    monkeypatch.undo()
    zm.z[row, int(np.argmin(np.abs(zm.xs)))] += 0.5  # over the crown: judged
    assert zmap_deviation(zm, z0, E, cc, 2.0).max_excess > 0.45


def test_initial_map_does_not_depend_on_blocks_or_threads():
    from psk_verify.cut.stock import Stock, stock_top
    from psk_verify.geometry.surface import Ellipsoid

    E = Ellipsoid((25.0, 50.0, 20.0))
    top = lambda X, Y: stock_top(Stock(allowance=0.3), E, X, Y)  # noqa: E731
    a = ZMap.over((-10.0, -12.0), (10.0, 12.0), 0.1, top, threads=1)
    b = ZMap.over((-10.0, -12.0), (10.0, 12.0), 0.1, top, block_nodes=3000, threads=2)
    assert np.array_equal(a.z, b.z) and np.isfinite(a.z).any()


def test_cut_does_not_depend_on_threads_or_chunks():
    rng = np.random.default_rng(2)
    P = np.cumsum(rng.normal(0, 0.4, (60, 3)), axis=0) + [0, 0, 3.0]
    base = ZMap(-8.0, -8.0, 0.05, np.full((321, 321), 5.0))
    a, b = base.copy(), base.copy()
    a.cut_segments(P[:-1], P[1:], 2.5, threads=1)
    b.cut_segments(P[:-1], P[1:], 2.5, chunk_cells=20_000, threads=2)
    assert np.array_equal(a.z, b.z) and (a.z < 5.0).any()


def test_joined_segments_skip_their_start_balls_without_changing_the_map():
    rng = np.random.default_rng(6)
    P = np.cumsum(rng.normal(0, 0.4, (40, 3)), axis=0) + [0, 0, 3.0]
    base = ZMap(-8.0, -8.0, 0.05, np.full((321, 321), 5.0))
    whole, parts = base.copy(), base.copy()
    for k in range(len(P) - 1):  # each capsule alone: both balls
        whole.cut_segments(P[k:k + 1], P[k + 1:k + 2], 2.5)
    parts.cut_segments(P[:20], P[1:21], 2.5)  # joined within a call and across calls
    parts.cut_segments(P[20:-1], P[21:], 2.5, continues=True)
    assert np.array_equal(whole.z, parts.z) and (whole.z < 5.0).any()
    # without the first segment's start ball the map differs: the flag is honoured
    skipped = base.copy()
    skipped.cut_segments(P[:-1], P[1:], 2.5, continues=True)
    assert not np.array_equal(skipped.z, whole.z)
