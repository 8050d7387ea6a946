"""The twist optimiser (issue 15) against brute force, a symmetric case and thick legs.

The reference margins here come from the plain chain (platform_rotation's Rodrigues
form, A_j = CL + ell t + R a_j, evaluate_legs), not from the fused evaluate_program the
optimiser uses."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from psk_verify.kinematics.constraints import evaluate_legs
from psk_verify.kinematics.hexapod import inverse_kinematics, platform_rotation
from psk_verify.kinematics.twist import TwistSpec, optimise_twist, twist_score
from psk_verify.tolerances import DEFAULT_TOLERANCES

from .helpers.machines import paper_machine, tilted

TOL = DEFAULT_TOLERANCES


def _reference(machine, cl, t, tau):
    """(normalised margin, feasible) of one pose by the plain chain."""
    R, _ = platform_rotation(t[None], np.array([tau]), tol=TOL)
    A = cl + machine.ell * t + machine.platform_joints @ R[0].T
    lc = evaluate_legs(machine, R, (A - machine.base_joints)[None], TOL)
    half = 0.5 * (machine.stroke[1] - machine.stroke[0])
    v = min(lc.stroke_margin.min() / half, lc.base_cone_margin.min() / machine.base_cone,
            lc.platform_cone_margin.min() / machine.platform_cone, lc.capsule_clearance.min() / machine.leg_diameter)
    return v, bool(lc.hexapod_ok()[0])


def _steps(machine):
    tilts = [(20, 0), (30, 90), (25, 200), (35, 45)]
    axes = np.array([tilted(d, a) for d, a in tilts])
    cl = machine.cl0 + np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, -5.0]])
    return cl, axes


@pytest.mark.parametrize("rate_deg", [10.0, 20.0])
def test_dp_equals_brute_force_over_every_twist_sequence(rate_deg):
    """Grid [-30, 30] step 10 (7 values), 4 steps: every one of the 7^4 sequences within
    the rate limit, scored with reference margins; the DP (unrefined) reaches the best
    total, and its own sequence respects the limit."""
    m = paper_machine(leg_diameter=100.0)
    cl, axes = _steps(m)
    spec = TwistSpec(math.radians(-30), math.radians(30), math.radians(rate_deg), math.radians(10), refine=False)
    grid = spec.grid_values()
    assert len(grid) == 7
    ref = [[_reference(m, cl[i], axes[i], g) for g in grid] for i in range(4)]
    n = len(cl)
    best = -np.inf
    for seq in itertools.product(range(7), repeat=4):
        if any(abs(grid[a] - grid[b]) > spec.rate + 1e-12 for a, b in zip(seq, seq[1:])):
            continue
        total = sum(float(twist_score(np.array(ref[i][k][0]), np.array(ref[i][k][1]), np.array(grid[k]), n))
                    for i, k in enumerate(seq))
        best = max(best, total)
    ch = optimise_twist(m, cl, axes, spec, TOL)
    got = sum(float(twist_score(np.array(_reference(m, cl[i], axes[i], ch.twist[i])[0]),
                                np.array(_reference(m, cl[i], axes[i], ch.twist[i])[1]), np.array(ch.twist[i]), n))
              for i in range(n))
    assert got == pytest.approx(best, abs=1e-9)
    assert np.all(np.abs(np.diff(ch.twist)) <= spec.rate + 1e-12)


def test_refinement_never_loses_and_keeps_the_limits():
    m = paper_machine(leg_diameter=100.0)
    cl, axes = _steps(m)
    coarse = TwistSpec(math.radians(-30), math.radians(30), math.radians(10), math.radians(10), refine=False)
    fine = TwistSpec(coarse.lo, coarse.hi, coarse.rate, coarse.grid, refine=True)
    a, b = optimise_twist(m, cl, axes, coarse, TOL), optimise_twist(m, cl, axes, fine, TOL)
    n = len(cl)
    assert twist_score(b.margin, b.feasible, b.twist, n).sum() >= twist_score(a.margin, a.feasible, a.twist, n).sum()
    assert np.all(np.abs(np.diff(b.twist)) <= fine.rate + 1e-12)
    assert np.all((b.twist >= fine.lo) & (b.twist <= fine.hi))
    for i in range(n):  # the reported margins are the reference chain's at the chosen twist
        v, ok = _reference(m, cl[i], axes[i], b.twist[i])
        assert b.margin[i] == pytest.approx(v, abs=1e-9) and b.feasible[i] == ok


def test_symmetric_poses_have_their_optimum_at_zero_twist():
    """The paper machine is mirror-symmetric about the x-z plane (base angles -15/15,
    105/255, 135/225; platform 315/45, 75/285, 165/195): for CL in that plane and axes
    tilted in it, twist tau and -tau give mirrored legs, so the margin is even in tau;
    a scan of the reference margin shows its maximum at 0, and the optimiser returns 0."""
    m = paper_machine()
    axes = np.array([tilted(0, 0), tilted(15, 0), tilted(20, 180), tilted(10, 0)])
    cl = m.cl0 + np.array([[0, 0, 0], [20, 0, 0], [-30, 0, 10], [0, 0, -20.0]])
    scan = np.radians(np.arange(-30, 30.01, 0.5))
    for i in range(len(cl)):
        v = np.array([_reference(m, cl[i], axes[i], s)[0] for s in scan])
        assert np.allclose(v, v[::-1], atol=1e-9)  # even in tau
        assert np.argmax(v) == len(scan) // 2  # maximal at 0
    ch = optimise_twist(m, cl, axes, TwistSpec(math.radians(-30), math.radians(30), math.radians(2), math.radians(1)), TOL)
    assert np.all(np.abs(ch.twist) <= 1e-12)


def test_thick_legs_fail_at_zero_twist_and_pass_at_the_chosen_one():
    """Legs 100 mm thick: at zero twist the capsule leg-leg clearance of these poses is
    negative (strokes and cones pass: found by a scan of tilts and azimuths); the optimiser's twist makes every step
    feasible, checked by the plain chain with a machine built with that constant twist."""
    m = paper_machine(leg_diameter=100.0)
    axes = np.array([tilted(25, 210), tilted(28, 210), tilted(28, 225), tilted(25, 210)])
    cl = np.repeat(m.cl0[None], len(axes), axis=0)
    R0, _ = platform_rotation(axes, 0.0, tol=TOL)
    lc0 = evaluate_legs(m, R0, inverse_kinematics(m, cl, axes, TOL).legs, TOL)
    assert np.all(lc0.capsule_clearance.min(axis=1) <= 0) and not lc0.hexapod_ok().any()
    assert (lc0.stroke_margin >= 0).all() and (lc0.base_cone_margin >= 0).all() and (lc0.platform_cone_margin >= 0).all()
    spec = TwistSpec(math.radians(-30), math.radians(30), math.radians(5), math.radians(1))
    ch = optimise_twist(m, cl, axes, spec, TOL)
    assert not ch.feasible_zero.any() and ch.feasible.all()
    for i in range(len(cl)):
        mt = paper_machine(leg_diameter=100.0, twist=float(ch.twist[i]))
        p = inverse_kinematics(mt, cl[i:i + 1], axes[i:i + 1], TOL)
        assert evaluate_legs(mt, p.platform2machine, p.legs, TOL).hexapod_ok()[0]


def test_any_twist_leaves_cl_and_the_axis_recovered_by_fk_unchanged(rng):
    """Random twists in [-180, 180] deg per step: the IK's legs change, but forward
    kinematics of those lengths (seeded, as the pipeline does, from the commanded pose
    M Rz(tau) built here by hand) recovers a pose whose axis is t and whose CL is the
    commanded CL."""
    from psk_verify.kinematics.hexapod import forward_kinematics
    from psk_verify.kinematics.program import evaluate_program

    m = paper_machine()
    n = 40
    axes = np.array([tilted(d, a) for d, a in zip(rng.uniform(0, 30, n), rng.uniform(0, 360, n))])
    cl = m.cl0 + rng.uniform(-30, 30, (n, 3))
    tw = rng.uniform(-math.pi, math.pi, n)
    k = evaluate_program(m, cl, axes, TOL, twist=tw)
    k0 = evaluate_program(m, cl, axes, TOL)
    assert np.abs(k.poses.lengths - k0.poses.lengths).max() > 1.0  # the twist does move the legs
    seed = np.einsum("nij,njk->nik", k0.poses.platform2machine,
                     np.array([[[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]] for a in tw]))
    fk = forward_kinematics(m, k.poses.lengths, seed, k0.poses.platform_origin, TOL)
    ok = fk.converged
    assert ok.sum() >= 0.9 * n
    assert np.abs(fk.platform2machine[ok][:, :, 2] - axes[ok]).max() < 1e-8
    assert np.abs(fk.platform_origin[ok] - m.ell * axes[ok] - cl[ok]).max() < 1e-6
