"""Surface distances, raster and CL-file throughput (benchmark, not a test).

    python benchmarks/bench_surface_toolpath.py [--repeat 3] [--rows 1000000]

Prints the best of ``repeat`` runs for: exact ellipsoid distance on 1e6 points
(spread and near the surface), half-solid distance, solid_mesh at 0.01 mm, the
paper raster (12 deg cap) and the whole upper half, CL write and read.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from psk_verify.geometry.surface import Ellipsoid  # noqa: E402
from psk_verify.geometry.toolpath import RasterSpec, Toolpath, raster  # noqa: E402
from psk_verify.io.cl import read_cl_file, write_cl_file  # noqa: E402


def best(fn, repeat):
    times = []
    out = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--rows", type=int, default=1_000_000)
    args = ap.parse_args(argv)
    E = Ellipsoid((25.0, 50.0, 20.0))
    rng = np.random.default_rng(0)
    spread = rng.uniform(-60, 60, (1_000_000, 3))
    near = E.evaluate(rng.uniform(0, np.pi, 1_000_000), rng.uniform(-49.9, 49.9, 1_000_000))[0]
    near += rng.normal(scale=0.5, size=near.shape)
    print(f"surface distance, 1e6 spread points : {best(lambda: E.surface_signed_distance(spread), args.repeat)[0]:.3f} s")
    print(f"surface distance, 1e6 near-surface  : {best(lambda: E.surface_signed_distance(near), args.repeat)[0]:.3f} s")
    print(f"solid distance,   1e6 spread points : {best(lambda: E.solid_signed_distance(spread), args.repeat)[0]:.3f} s")
    t, m = best(lambda: E.solid_mesh(0.01), args.repeat)
    print(f"solid_mesh(0.01)                    : {t:.3f} s, {len(m.faces)} faces, bound {m.metadata['faceting_bound_mm']:.4f} mm")
    cap = RasterSpec(stepover=1.0, spacing=0.5, lead_deg=15.0, max_surface_tilt_deg=12.0)
    t, tp = best(lambda: raster(E, cap, 2.5), args.repeat)
    print(f"raster, paper cap (12 deg)          : {t * 1e3:.1f} ms, {len(tp)} points, {tp.passes} passes")
    whole = RasterSpec(stepover=1.0, spacing=0.5, lead_deg=15.0)
    t, tp = best(lambda: raster(E, whole, 2.5), args.repeat)
    print(f"raster, whole upper half            : {t * 1e3:.1f} ms, {len(tp)} points, {tp.passes} passes")
    n = args.rows
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    big = Toolpath(cl=rng.uniform(-50, 50, (n, 3)), axis=axis, pass_index=np.zeros(n, int))
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "cl.csv"
        print(f"write_cl_file, {n} rows        : {best(lambda: write_cl_file(p, big), 1)[0]:.2f} s")
        print(f"read_cl_file,  {n} rows        : {best(lambda: read_cl_file(p), args.repeat)[0]:.2f} s")
        with open(p, "a") as fh:
            fh.write("1,2,3,0,0,0.5\n")
        t0 = time.perf_counter()
        try:
            read_cl_file(p)
        except Exception as exc:  # noqa: BLE001 - we only time it
            msg = str(exc)
        print(f"read_cl_file, bad last line         : {time.perf_counter() - t0:.2f} s ({msg.split(': ')[1]})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
