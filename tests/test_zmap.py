"""z-map helpers against brute force."""
import numpy as np

from psk_verify.zmap import RangeMax, ZMap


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
