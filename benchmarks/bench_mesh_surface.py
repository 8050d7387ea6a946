"""Mesh design surface throughput (benchmark, not a test): points per second of
``MeshSurface.surface_signed_distance`` on a mesh of the paper's half-ellipsoid.

    python benchmarks/bench_mesh_surface.py [--repeat 3] [--points 200000] [--rings 90]

Query sets: cut-like (points within -0.5 .. +3 mm of the surface, as the deviation and the
gouge search ask), spread (uniform in the bounding box grown by 10 mm), and the analytic
ellipsoid's distance on the cut-like set for comparison. Also the build time, the convexity
check and ``height`` on a plan grid.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from psk_verify.geometry.meshsurface import MeshSurface  # noqa: E402
from psk_verify.geometry.surface import Ellipsoid  # noqa: E402
from tests.helpers.meshparts import half_ellipsoid_latlong  # noqa: E402


def best(fn, repeat):
    t = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        t.append(time.perf_counter() - t0)
    return min(t)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--points", type=int, default=200_000)
    ap.add_argument("--rings", type=int, default=90)
    a = ap.parse_args(argv)
    axes = (25.0, 50.0, 20.0)
    V, F = half_ellipsoid_latlong(axes, a.rings, 4 * a.rings)
    t0 = time.perf_counter()
    S = MeshSurface(V, F)
    print(f"mesh: {len(F)} triangles, build {time.perf_counter() - t0:.2f} s")
    t0 = time.perf_counter()
    print(f"convex: {S.convex} ({time.perf_counter() - t0:.2f} s)")
    E = Ellipsoid(axes)
    rng = np.random.default_rng(0)
    u, v = rng.uniform(0.2, np.pi - 0.2, a.points), rng.uniform(-45, 45, a.points)
    S0, _, _ = E.evaluate(u, v)
    near = S0 + E.normal(u, v) * rng.uniform(-0.5, 3.0, (a.points, 1))
    lo, hi = S.bounds()
    spread = rng.uniform(lo - 10, hi + 10, (a.points, 3))
    for label, P in (("cut-like", near), ("spread", spread)):
        s = best(lambda: S.surface_signed_distance(P), a.repeat)
        print(f"mesh distance, {label}: {a.points / s:,.0f} points/s")
    s = best(lambda: E.surface_signed_distance(near), a.repeat)
    print(f"analytic ellipsoid distance, cut-like: {a.points / s:,.0f} points/s")
    X, Y = np.meshgrid(np.linspace(-20, 20, 400), np.linspace(-40, 40, 400))
    s = best(lambda: S.height(X, Y), a.repeat)
    print(f"height: {X.size / s:,.0f} points/s")


if __name__ == "__main__":
    main()
