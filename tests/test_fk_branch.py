"""Forward kinematics on the commanded assembly, and ``fk_branch`` (issue 19 item 3).

The first build seeded each step's forward kinematics from the previous step's
pose; after a far or infeasible step Newton converged to another assembly of the
same leg lengths and the scene and the cut judged a pose the machine is not
commanded to take. Here the old failure is constructed and shown (the alternate
pose is checked to be a genuine assembly of the written lengths by computing its
legs independently), the new seeding is shown to give the commanded pose and to
agree with an independent least-squares FK (scipy), and ``fk_branch`` is shown to
be raised where the written lengths do not pin the commanded pose.
"""
from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares
from scipy.spatial.transform import Rotation

from psk_verify.io.case import load_case
from psk_verify.kinematics.hexapod import (
    commanded_assembly,
    forward_kinematics,
    inverse_kinematics,
    joints_on_circle,
)
from psk_verify.kinematics.program import evaluate_program
from psk_verify.tolerances import DEFAULT_TOLERANCES
from psk_verify.geometry.toolpath import Toolpath
from psk_verify.verify import LENGTH_DECIMALS, verify

from .helpers.machines import BASE_ANGLES, paper_machine

ROOT = Path(__file__).resolve().parents[1]
CAP = ROOT / "cases" / "paper-ellipsoid-cap.toml"
TOL = DEFAULT_TOLERANCES.fk_branch_mm


def _legs(m, R, p):
    """Leg lengths of poses, written out here: |p + R a_j - B_j|."""
    A = np.asarray(p)[..., None, :] + np.einsum("...ij,kj->...ki", R, m.platform_joints)
    return np.linalg.norm(A - m.base_joints, axis=-1)


def _pose_distance(m, R1, p1, R2, p2):
    """max over CL and the six platform joints of their distance between two poses, mm."""
    local = np.vstack([m.platform_joints, [0.0, 0.0, -m.ell]])
    X1 = np.asarray(p1)[..., None, :] + np.einsum("...ij,kj->...ki", R1, local)
    X2 = np.asarray(p2)[..., None, :] + np.einsum("...ij,kj->...ki", R2, local)
    return np.linalg.norm(X1 - X2, axis=-1).max(axis=-1)


def _lsq_fk(m, L, R0, p0):
    """An independent FK: scipy least squares (Levenberg-Marquardt) on the six leg
    errors, pose = (p0 + x, exp(w) R0), started at (R0, p0)."""
    def res(x):
        R = Rotation.from_rotvec(x[3:]).as_matrix() @ R0
        return _legs(m, R, p0 + x[:3]) - L

    sol = least_squares(res, np.zeros(6), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    return Rotation.from_rotvec(sol.x[3:]).as_matrix() @ R0, p0 + sol.x[:3], float(np.abs(sol.fun).max())


def _axes(rng, n, max_deg):
    th = np.radians(rng.uniform(0, max_deg, n))
    ph = rng.uniform(0, 2 * np.pi, n)
    return np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=1)


# ------------------------------------------------------------------ the old failure, in bulk
def test_previous_pose_seeding_finds_other_assemblies_commanded_seeding_never_does():
    """Random feasible steps of the paper machine, each after an arbitrary far pose.
    Seeded from the far pose (the old code), Newton lands on another assembly of the
    same written lengths on some of them; seeded from the commanded pose, never."""
    m = paper_machine()
    rng = np.random.default_rng(1)
    n = 2000
    cl1 = m.cl0 + rng.uniform([-80, -80, -150], [80, 80, 80], (n, 3))
    k1 = evaluate_program(m, cl1, _axes(rng, n, 35.0), tol=DEFAULT_TOLERANCES)
    feasible = k1.poses.reachable & k1.legs.hexapod_ok()
    cl0 = m.cl0 + rng.uniform(-400, 400, (n, 3))
    k0 = evaluate_program(m, cl0, _axes(rng, n, 90.0), tol=DEFAULT_TOLERANCES)
    L = np.round(k1.poses.lengths, LENGTH_DECIMALS)
    R1, p1 = k1.poses.platform2machine, k1.poses.platform_origin

    old = forward_kinematics(m, L, k0.poses.platform2machine, k0.poses.platform_origin, tol=DEFAULT_TOLERANCES)
    old_d = _pose_distance(m, np.nan_to_num(old.platform2machine), np.nan_to_num(old.platform_origin), R1, p1)
    alternate = feasible & old.converged & (old_d > 1.0)
    assert alternate.sum() >= 5, alternate.sum()
    # each alternate is a genuine assembly of the written lengths (legs computed here)
    i = np.nonzero(alternate)[0]
    assert np.abs(_legs(m, old.platform2machine[i], old.platform_origin[i]) - L[i]).max() < 1e-9
    assert old_d[i].max() > 100.0  # tens to hundreds of mm: the scene would judge another machine state

    new = commanded_assembly(m, np.where(feasible[:, None], L, np.nan), R1, p1, tol=DEFAULT_TOLERANCES)
    assert new.fk.converged[feasible].all()
    assert not new.branch.any()
    d_new = _pose_distance(m, new.fk.platform2machine[feasible], new.fk.platform_origin[feasible], R1[feasible], p1[feasible])
    assert d_new.max() < 1e-7
    assert np.allclose(new.pose_error_mm[feasible], d_new, atol=1e-12)


# ------------------------------------------------------------------ the old failure, through verify
# Found by the search above (seed 1): a far, infeasible pose (tool tilted 64 deg, CL 290 mm
# off-centre), then a feasible step and three small moves after it; CL in H0.
FAR = ([288.106, -1.457, 261.232], [0.902896, -0.018163, 0.429475])
NEXT = ([79.844, -38.057, 417.419], [0.262795, 0.120277, 0.957325])


def _locked_cap_case():
    """The cap case with the table locked (travel +-0.5 mm: offset 0 is the only lattice
    point), so the commanded poses are exactly the CL file's."""
    case = load_case(CAP)
    return replace(case, table=replace(case.table, travel=np.array([[-0.5, 0.5]] * 3)))


def test_far_infeasible_step_then_feasible_steps_judged_at_the_commanded_pose():
    case = _locked_cap_case()
    m = case.machine
    cl = np.array([FAR[0], NEXT[0]] + [np.add(NEXT[0], [0.5 * k, 0.0, 0.0]) for k in (1, 2, 3)])
    t = np.array([FAR[1]] + [NEXT[1]] * 4)
    tp = Toolpath(cl=cl - case.workpiece_origin, axis=t, pass_index=np.zeros(5, int), source="far-then-feasible")
    res = verify(case, toolpath=tp, checks=())
    assert res.plan.offsets.tolist() == [[0.0, 0.0, 0.0]] * 5
    assert not res.ok[0] and res.ok[1:].all(), [res.reasons.step(i) for i in range(5)]
    R, p = res.poses.platform2machine, res.poses.platform_origin
    L = res.program_lengths
    # what the old code did: step 1 seeded from step 0's pose
    old = forward_kinematics(m, L[1:2], R[0:1], p[0:1], tol=DEFAULT_TOLERANCES)
    assert old.converged[0]
    assert np.abs(_legs(m, old.platform2machine, old.platform_origin) - L[1]).max() < 1e-9  # same lengths
    old_d = _pose_distance(m, old.platform2machine[0], old.platform_origin[0], R[1], p[1])
    assert old_d > 100.0
    # the new: every step's FK pose is the commanded one, and no fk_branch
    d = _pose_distance(m, res.fk.platform2machine, res.fk.platform_origin, R, p)
    assert d.max() < 1e-7
    assert "fk_branch" not in res.reasons.counts()
    assert res.fk_position_error.max() < 1e-7
    # the motion the scene and the cut judge is the commanded one
    st = res.motion().steps
    assert _pose_distance(m, st.platform2machine, st.platform_origin, R, p).max() < 1e-7
    # an independent FK (least squares from the commanded pose) agrees with ours
    for i in range(5):
        Rl, pl, r = _lsq_fk(m, L[i], R[i], p[i])
        assert r < 1e-9
        assert _pose_distance(m, Rl, pl, res.fk.platform2machine[i], res.fk.platform_origin[i]) < 1e-7


# ------------------------------------------------------------------ fk_branch raised
def _near_radial_machine(eps_deg):
    """Platform joints at the base joints' angles (architecturally singular) turned by
    +-eps: near-singular everywhere, rcond ~ 6e-3 * eps_deg."""
    eps = np.array([eps_deg, -eps_deg] * 3)
    return paper_machine(platform_joints=joints_on_circle(200.0, np.array(BASE_ANGLES, float) + eps))


def test_near_singular_pose_lengths_rounded_to_program_precision_raise_fk_branch():
    """Near a singular configuration the 9-decimal lengths no longer pin the pose: the
    commanded pose matches them to their rounding, yet an independent least-squares FK
    from the commanded pose finds another pose matching them as well that lies farther
    than the tolerance away (so does ours): ``fk_branch``. At a well-conditioned pose of
    the same machine family the rounding moves the pose by nanometres, both FKs agree,
    and nothing is raised."""
    t = np.array([[math.sin(0.2), 0.0, math.cos(0.2)]])
    for eps, expect_branch in ((1e-5, True), (10.0, False)):
        m = _near_radial_machine(eps)
        ik = inverse_kinematics(m, m.cl0[None] + [10.0, 5.0, -20.0], t, tol=DEFAULT_TOLERANCES)
        L = np.round(ik.lengths, LENGTH_DECIMALS)
        assert np.abs(ik.lengths - L).max() <= 0.5 * 10.0**-LENGTH_DECIMALS
        chk = commanded_assembly(m, L, ik.platform2machine, ik.platform_origin, tol=DEFAULT_TOLERANCES)
        Rl, pl, r = _lsq_fk(m, L[0], ik.platform2machine[0], ik.platform_origin[0])
        d_lsq = _pose_distance(m, Rl, pl, ik.platform2machine[0], ik.platform_origin[0])
        assert r < 1e-9
        assert chk.branch[0] == expect_branch
        assert (d_lsq > TOL) == expect_branch, d_lsq
        if expect_branch:
            assert not chk.fk.converged[0] or chk.pose_error_mm[0] > TOL
        else:
            assert chk.fk.converged[0] and d_lsq < 1e-7
            assert _pose_distance(m, Rl, pl, chk.fk.platform2machine[0], chk.fk.platform_origin[0]) < 1e-9


def test_lengths_that_are_not_the_commanded_poses_raise_fk_branch():
    """Written lengths perturbed (one leg +0.01 mm, or those of another pose) do not
    reproduce the commanded pose: the nearest assembly is off by more than the
    tolerance (checked by the independent FK), and ``fk_branch`` is raised."""
    m = paper_machine()
    rng = np.random.default_rng(5)
    n = 40
    ik = inverse_kinematics(m, m.cl0 + rng.uniform(-30, 30, (n, 3)), _axes(rng, n, 20.0), tol=DEFAULT_TOLERANCES)
    L = np.round(ik.lengths, LENGTH_DECIMALS)
    L_bad = L.copy()
    L_bad[np.arange(n), rng.integers(0, 6, n)] += 0.01
    L_bad[::2] = np.roll(L, 1, axis=0)[::2]  # every other row: another step's lengths
    ok = commanded_assembly(m, L, ik.platform2machine, ik.platform_origin, tol=DEFAULT_TOLERANCES)
    bad = commanded_assembly(m, L_bad, ik.platform2machine, ik.platform_origin, tol=DEFAULT_TOLERANCES)
    assert not ok.branch.any() and np.nanmax(ok.pose_error_mm) < 1e-7
    assert bad.branch.all()
    for i in range(0, n, 7):
        Rl, pl, _ = _lsq_fk(m, L_bad[i], ik.platform2machine[i], ik.platform_origin[i])
        assert _pose_distance(m, Rl, pl, ik.platform2machine[i], ik.platform_origin[i]) > TOL
        if bad.fk.converged[i]:
            assert _pose_distance(m, Rl, pl, bad.fk.platform2machine[i], bad.fk.platform_origin[i]) < 1e-6


def test_architecturally_singular_case_is_fk_branch_everywhere_and_unreachable_never():
    """The radial layout has a self-motion (it moves with the legs locked): the lengths
    pin no pose. An unreachable step (t = -t0) has no commanded pose and gets no fk_branch."""
    res = verify(load_case(ROOT / "cases" / "radial-singular.toml"), checks=())
    counts = res.reasons.counts()
    assert counts.get("fk_branch") == res.steps == counts.get("singular")
    case = _locked_cap_case()
    tp = Toolpath(cl=np.array([[0.0, 0.0, 22.5], [0.0, 0.0, 22.5]]), axis=[[0, 0, 1], [0, 0, -1]],
                  pass_index=[0, 0], source="down")
    res = verify(case, toolpath=tp, checks=())
    assert res.reasons.step(0) == [] and res.reasons.step(1) == ["unreachable"]
