"""Kinematics throughput: IK, constraints, leg-pair distances, conditioning, FK.

Run: ``python benchmarks/bench_kinematics.py [--sizes 10000 100000 1000000]``.
Prints steps/s per stage at each size (best of 3). Not a test: it asserts nothing
and is never timed by the test suite. Numbers measured on the development machine
are in README.md ("Performance").
"""
from __future__ import annotations

import argparse
import math
import time

import numpy as np

from psk_verify.constraints import evaluate_legs, leg_pair_distances
from psk_verify.hexapod import build_machine, forward_kinematics, inverse_kinematics, jacobian_rcond, joints_on_circle, leg_jacobian


def paper_machine():
    return build_machine(
        joints_on_circle(300.0, [-15, 15, 105, 135, 225, 255]),
        joints_on_circle(200.0, [315, 45, 75, 165, 195, 285]),
        np.array([0.0, 0.0, 1100.0]), 150.0, (250.0, 950.0), 30.0, math.radians(45), math.radians(45),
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
    args = ap.parse_args()
    m = paper_machine()
    rng = np.random.default_rng(0)
    print(f"{'steps':>9} {'IK':>12} {'IK+str+cone+eq34':>18} {'+15 pairs':>12} {'+cond':>12} {'FK':>12}   (steps/s)")
    for n in args.sizes:
        cl, t = poses(m, n, rng)
        t_ik, P = best(lambda: inverse_kinematics(m, cl, t))
        t_all, c = best(lambda: evaluate_legs(m, P.platform2machine, P.legs))
        t_pairs, _ = best(lambda: leg_pair_distances(m.base_joints, P.legs))
        t_cond, _ = best(lambda: jacobian_rcond(leg_jacobian(m, P.platform2machine, P.legs)))
        k = min(n, 100_000)
        seed_R = np.broadcast_to(np.eye(3), (k, 3, 3))
        seed_p = P.platform_origin[:k] + rng.normal(0, 5, (k, 3))
        t_fk, fk = best(lambda: forward_kinematics(m, P.lengths[:k], seed_R, seed_p), reps=1)
        no_pairs = t_ik + t_all - t_pairs
        print(
            f"{n:>9} {n / t_ik:>12.3g} {n / no_pairs:>18.3g} {n / (t_ik + t_all):>12.3g} "
            f"{n / (t_ik + t_all + t_cond):>12.3g} {k / t_fk:>12.3g}   FK converged {fk.converged.mean():.3f}, "
            f"max iterations {fk.iterations.max()}"
        )


if __name__ == "__main__":
    main()
