"""Scene throughput on the paper cap case (benchmark, not a test).

    python benchmarks/bench_scene.py [CASE.toml] [--repeat 3]

Runs the kinematic core on the case, builds the scene from the same case, and
times :func:`psk_verify.scene.check.check_scene` on the program's FK poses:
end-pose check (pose update + all pairs + broad phase) in steps/s, and the
between-step sweep as a ratio to it. Numbers go in the README.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from psk_verify.io.scene_keys import scene_geometry_for  # noqa: E402
from psk_verify.io.case import load_case  # noqa: E402
from psk_verify.scene.world import Scene
from psk_verify.scene.check import check_scene  # noqa: E402
from psk_verify.verify import verify  # noqa: E402
from psk_verify.tolerances import DEFAULT_TOLERANCES as TOL  # noqa: E402  (the default record: no signature defaults it, issue 12)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("case", nargs="?", default=str(ROOT / "cases" / "paper-ellipsoid-cap.toml"))
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    case = load_case(args.case)
    res = verify(case)
    motion = res.motion()
    g = scene_geometry_for(case)
    t0 = time.perf_counter()
    scene = Scene(g, case.machine if hasattr(case.machine, "workpiece_origin") else _arrays(case), tolerances=TOL)
    build = time.perf_counter() - t0
    best_steps = best_sweep = float("inf")
    for _ in range(args.repeat):
        r = check_scene(scene, None, motion, tolerances=TOL)
        best_steps = min(best_steps, r.timing.steps_s)
        best_sweep = min(best_sweep, r.timing.sweep_s)
    n = motion.n_steps
    print(f"case {case.name}: {n} steps, {len(scene.pairs)} body pairs, {len(scene.pp_a)} piece pairs, cores {os.cpu_count()}")
    print(f"scene build {build * 1e3:.1f} ms")
    print(f"end-pose check: {best_steps:.3f} s = {n / best_steps:,.0f} steps/s ({r.timing.fcl_calls / n:.2f} FCL calls/step)")
    print(f"between-step sweep: {best_sweep:.3f} s = {best_sweep / best_steps:.2f} x the end-pose check "
          f"({r.timing.sweep_samples} intermediate poses, {r.timing.sweep_fcl_calls} FCL calls)")
    print(f"min clearance {r.min_clearance.min():.3f} mm ({r.min_pair[int(r.min_clearance.argmin())]}); "
          f"steps flagged {sum(1 for x in r.reasons.per_step() if x)}")
    return 0


def _arrays(case):
    from psk_verify.scene.bodies import MachineArrays

    return MachineArrays.coerce(case.machine, case.workpiece_origin)


if __name__ == "__main__":
    raise SystemExit(main())
