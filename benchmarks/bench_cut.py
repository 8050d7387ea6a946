"""Cut benchmark: time per step and peak memory of simulate_cut at 1k, 4k, 16k steps.

Ellipsoid a, b, c = 25, 50, 20, ball R = 2.5, lead 15 deg, allowance 0.3 mm, spacing
0.5 mm, step-over 1 mm, zig-zag along x; the region box grows with the step count up to
the whole half-ellipsoid (11,273 steps), then the step-over shrinks (16k: ~0.7 mm). Each
size runs in a fresh process; peak RSS is the parent's plus each union worker's (they
run at the same time). ``cpu_s`` (parent + workers) is less sensitive to other load than
the wall time. Usage::

    python benchmarks/bench_cut.py [1000 4000 16000] [--workers 2] [--stage all|manifold]

``--stage manifold`` times the material removal alone (path, sweep plan, unions in the
workers, subtraction: the issue's "cut time"); ``all`` the whole verification, whose
z-map and deviation run in the parent while the workers union.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time


def _path(n_target: int):
    from psk_verify.geometry.surface import Ellipsoid
    from psk_verify.geometry.toolpath import RasterSpec, raster

    E = Ellipsoid((25.0, 50.0, 20.0))
    # a plan box around the crown, sized so the raster has about n_target steps; past the
    # whole half-ellipsoid (11,273 steps at step-over 1 mm) the step-over shrinks instead
    half, stepover = 5.0, 1.0
    while True:
        spec = RasterSpec(stepover=stepover, spacing=0.5, lead_deg=15.0,
                          region_box=((-half, -1.5 * half), (half, 1.5 * half)))
        tp = raster(E, spec, 2.5)
        if len(tp) >= n_target:
            return E, tp
        if half > 40:
            stepover *= len(tp) / n_target * 0.99
        else:
            half *= (n_target / len(tp)) ** 0.5 * 1.02


def run_one(n: int, workers: int) -> dict:
    sys.path.insert(0, ".")
    from psk_verify.cut.stock import Stock
    from psk_verify.cut.simulate import simulate_cut
    from psk_verify.tolerances import Tolerances
    from psk_verify.geometry.tool import Tool
    from tests.helpers.cut_paths import motion_from_cl

    E, tp = _path(n)
    mo = motion_from_cl(tp.cl, tp.axis)
    cpu0 = sum(getattr(resource.getrusage(w), f) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
               for f in ("ru_utime", "ru_stime"))
    t = time.perf_counter()
    res = simulate_cut(mo, E, Tool(radius=2.5), Stock(allowance=0.3), Tolerances(), workers=workers)
    total = time.perf_counter() - t
    rss_self = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    cpu = sum(getattr(resource.getrusage(w), f) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
              for f in ("ru_utime", "ru_stime")) - cpu0
    workers_mb = [round(x, 1) for x in res.worker_peak_rss_mb]
    return {
        "steps": len(tp), "total_s": round(total, 2), "ms_per_step": round(1e3 * total / len(tp), 3),
        "cpu_s": round(cpu, 2),  # parent + workers: less sensitive to other load than the wall time
        "manifold_ms_per_step": round(1e3 * res.timings_s["manifold"] / len(tp), 3),
        "timings_s": {k: round(v, 2) for k, v in res.timings_s.items()},
        # the workers run alongside the parent: their peaks add (an upper bound of the simultaneous total)
        "peak_rss_mb": round(rss_self, 1), "peak_rss_workers_mb": workers_mb,
        "peak_rss_total_mb": round(rss_self + sum(workers_mb), 1),
        "load_1min": round(os.getloadavg()[0], 2),
        "chord_error_mm": round(res.chord_error_mm, 4), "tube_sides": res.tube_sides,
        "triangles": res.machined.num_tri(), "max_gouge_mm": round(res.max_gouge_mm, 5),
        "scallop_max_mm": round(res.scallop_max_mm, 4), "zmap_scallop_max_mm": round(res.zmap.scallop_max_mm, 4),
        "agreement_mm": round(res.agreement_mm, 4), "agreement_bound_mm": round(res.agreement_bound_mm, 4),
        "gouge_steps": int(res.gouge.sum()), "shank_steps": int(res.shank_stock.sum()),
    }


def run_manifold(n: int, workers: int) -> dict:
    """The manifold method alone: ball path, sweep plan, unions in the workers, one subtraction."""
    sys.path.insert(0, ".")
    from psk_verify.cut.stock import Stock, stock_manifold
    from psk_verify.cut.pieces import ball_path
    from psk_verify.cut.unions import finish_manifold_cut
    from psk_verify.cut.simulate import start_sweep
    from psk_verify.tolerances import Tolerances
    from psk_verify.geometry.tool import Tool
    from tests.helpers.cut_paths import motion_from_cl

    E, tp = _path(n)
    mo = motion_from_cl(tp.cl, tp.axis)
    tol = Tolerances()
    stock = Stock(allowance=0.3)
    cpu0 = sum(getattr(resource.getrusage(w), f) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
               for f in ("ru_utime", "ru_stime"))
    t = time.perf_counter()
    pts, axes, _ = ball_path(mo, 0.25 * tol.chord_mm)
    job, plan = start_sweep(pts, axes, E, Tool(radius=2.5), stock, tol, workers=workers)
    t_plan = time.perf_counter() - t
    stock_m = stock_manifold(stock, E, tol.chord_mm)
    mc = finish_manifold_cut(stock_m, job)
    total = time.perf_counter() - t
    cpu = sum(getattr(resource.getrusage(w), f) for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN)
              for f in ("ru_utime", "ru_stime")) - cpu0
    workers_mb = [round(x, 1) for x in mc.worker_peak_rss_mb]
    rss_self = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {
        "stage": "manifold", "steps": len(tp), "total_s": round(total, 2), "ms_per_step": round(1e3 * total / len(tp), 3),
        "cpu_s": round(cpu, 2), "plan_s": round(t_plan, 2), "tube_pieces": plan.tube_pieces,
        "flute_hulls": plan.flute_hulls, "chord_error_mm": round(plan.faceting(mc), 4), "tube_sides": plan.spec.sides,
        "peak_rss_total_mb": round(rss_self + sum(workers_mb), 1), "load_1min": round(os.getloadavg()[0], 2),
        "triangles": mc.manifold.num_tri(), "removed_mm3": round(mc.volume_before - mc.volume_after, 3),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("sizes", nargs="*", type=int, default=[1000, 4000, 16000])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--stage", choices=["all", "manifold"], default="all",
                    help="all: the whole simulate_cut; manifold: the material removal alone")
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.one:
        fn = run_one if a.stage == "all" else run_manifold
        print(json.dumps(fn(a.sizes[0], a.workers)))
        return 0
    for n in a.sizes:
        out = subprocess.run([sys.executable, __file__, str(n), "--workers", str(a.workers), "--stage", a.stage, "--one"],
                             capture_output=True, text=True)
        print(out.stdout.strip() or out.stderr[-2000:], flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
