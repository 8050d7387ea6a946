"""Kinematics throughput: IK, constraints, leg-pair distances, conditioning, FK.

Run: ``python benchmarks/bench_kinematics.py [--sizes 10000 100000 1000000] [--threads 1 2]``.
Prints steps/s per stage at each size (best of 3), each stage timed on its own
(nothing is obtained by subtracting two timings):

* ``IK`` -- :func:`psk_verify.kinematics.hexapod.inverse_kinematics` (the reference form);
* ``IK+str+cone+eq34`` -- :func:`psk_verify.kinematics.program.evaluate_program` without
  the pairs and the conditioning: poses, strokes (22), both cones (23-32), eq 34;
* ``+15 pairs`` -- the same with the 15 exact leg-pair distances;
* ``+cond`` -- everything ``verify`` computes: also the scaled Jacobian's rcond;
* ``FK`` -- :func:`psk_verify.kinematics.hexapod.forward_kinematics` from seeds 5 mm off
  (at most 1e5 poses).

Not a test: it asserts nothing and is never timed by the test suite. Numbers
measured on the development machine are in README.md ("Performance").
"""
from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

from psk_verify.kinematics.hexapod import (
    build_machine,
    forward_kinematics,
    inverse_kinematics,
    joints_on_circle,
)
from psk_verify.kinematics.program import evaluate_program
from psk_verify.tolerances import DEFAULT_TOLERANCES


def paper_machine():
    return build_machine(
        joints_on_circle(300.0, [-15, 15, 105, 135, 225, 255]),
        joints_on_circle(200.0, [315, 45, 75, 165, 195, 285]),
        np.array([0.0, 0.0, 1100.0]), 150.0, (250.0, 950.0), 30.0, math.radians(45), math.radians(45),
        tol=DEFAULT_TOLERANCES,
    )


def poses(m, n, rng):
    z = rng.uniform(math.cos(math.radians(30)), 1.0, n)
    phi = rng.uniform(0, 2 * math.pi, n)
    r = np.sqrt(1 - z * z)
    t = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    cl = m.cl0 + rng.uniform(-50, 50, (n, 3))
    return cl, t


def best(f, reps=3):
    out = None
    tb = math.inf
    for _ in range(reps):
        t0 = time.perf_counter()
        out = f()
        tb = min(tb, time.perf_counter() - t0)
    return tb, out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    args = ap.parse_args()
    m = paper_machine()
    rng = np.random.default_rng(0)
    print(f"load average {os.getloadavg()[0]:.2f}, {os.cpu_count()} cores")
    print(f"{'steps':>9} {'threads':>7} {'IK':>10} {'IK+str+cone+eq34':>17} {'+15 pairs':>10} {'+cond':>10} {'FK':>10}   (steps/s)")
    for n in args.sizes:
        cl, t = poses(m, n, rng)
        t_ik, P = best(lambda: inverse_kinematics(m, cl, t, tol=DEFAULT_TOLERANCES))
        k = min(n, 100_000)
        seed_R = np.broadcast_to(np.eye(3), (k, 3, 3))
        seed_p = P.platform_origin[:k] + rng.normal(0, 5, (k, 3))
        for th in args.threads:
            t_base, _ = best(lambda: evaluate_program(m, cl, t, pairs=False, conditioning=False, threads=th, tol=DEFAULT_TOLERANCES))
            t_pairs, _ = best(lambda: evaluate_program(m, cl, t, conditioning=False, threads=th, tol=DEFAULT_TOLERANCES))
            t_all, _ = best(lambda: evaluate_program(m, cl, t, threads=th, tol=DEFAULT_TOLERANCES))
            t_fk, fk = best(lambda: forward_kinematics(m, P.lengths[:k], seed_R, seed_p, threads=th, tol=DEFAULT_TOLERANCES), reps=2)
            print(
                f"{n:>9} {th:>7} {n / t_ik:>10.3g} {n / t_base:>17.3g} {n / t_pairs:>10.3g} "
                f"{n / t_all:>10.3g} {k / t_fk:>10.3g}   FK converged {fk.converged.mean():.3f}, "
                f"max iterations {fk.iterations.max()}"
            )


if __name__ == "__main__":
    main()
