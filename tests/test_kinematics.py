"""The fused kinematic evaluation against the reference chain and an independent FK."""
from __future__ import annotations

import math

import numpy as np
import pytest

from psk_verify.kinematics.constraints import evaluate_legs
from psk_verify.geometry.segments import segment_distance
from psk_verify.kinematics.hexapod import (
    forward_kinematics,
    inverse_kinematics,
    jacobian_rcond,
    joints_on_circle,
    leg_jacobian,
)
from psk_verify.kinematics.program import evaluate_program
from psk_verify.kinematics.constraints import LEG_PAIRS

from .helpers.machines import BASE_ANGLES, PLATFORM_ANGLES, paper_machine, random_axes
from psk_verify.tolerances import DEFAULT_TOLERANCES

MACHINES = {
    "paper": {},
    "twisted": {"twist": math.radians(17.0)},
    "platform joints off their plane": {"platform_joints": joints_on_circle(200.0, PLATFORM_ANGLES, z=12.5)},
    "radial (singular)": {"platform_joints": joints_on_circle(200.0, BASE_ANGLES)},
}


def _program(machine, rng, n=3000):
    t = random_axes(rng, n, 50.0)
    cl = machine.cl0 + rng.uniform(-120.0, 120.0, (n, 3))
    t[7] = [0.0, 0.0, -1.0]  # t = -t0: unreachable (erratum (d))
    t[8] = [0.0, 0.0, 1.0]  # alpha = 0
    cl[9] = machine.cl0
    return cl, t


@pytest.mark.parametrize("name", list(MACHINES))
def test_fused_equals_the_reference_chain(name, rng):
    m = paper_machine(**MACHINES[name])
    cl, t = _program(m, rng)
    k = evaluate_program(m, cl, t, block=256, tol=DEFAULT_TOLERANCES)  # several blocks, both threads
    ref = inverse_kinematics(m, cl, t, tol=DEFAULT_TOLERANCES)
    reach = ref.reachable
    assert k.poses.reachable.tolist() == reach.tolist() and not reach[7]
    for f in ("platform2machine", "platform_origin", "platform_joints", "legs", "lengths"):
        a, b = getattr(k.poses, f), getattr(ref, f)
        assert np.array_equal(np.isnan(a), np.isnan(b)), f
        assert np.nanmax(np.abs(a - b)) < 1e-9, f
    # unreachable rows are evaluated at the zero pose, as verify() always did
    R_safe = np.where(reach[:, None, None], ref.platform2machine, np.eye(3))
    legs_safe = np.where(reach[:, None, None], ref.legs, m.platform_origin0 + m.platform_joints - m.base_joints)
    lc = evaluate_legs(m, R_safe, legs_safe, tol=DEFAULT_TOLERANCES)
    for f in ("lengths", "stroke_margin", "base_angle", "platform_angle", "base_cone_margin",
              "platform_cone_margin", "segment_distance", "capsule_clearance", "eq34_signed"):
        assert np.abs(getattr(k.legs, f) - getattr(lc, f)).max() < 1e-9, f
    assert np.array_equal(k.legs.eq34_ok, lc.eq34_ok)
    rc = np.where(reach, jacobian_rcond(leg_jacobian(m, R_safe, legs_safe)), 0.0)
    assert np.abs(k.rcond - rc).max() < 1e-9
    assert k.rcond[7] == 0.0
    if name.startswith("radial"):
        assert k.rcond[9] < 1e-12  # rank 3 at the zero pose (the SVD refinement ran)


def test_fused_legs_satisfy_an_independent_forward_kinematics(rng):
    """FK Newton from 10 mm / 5 deg away recovers the pose from the fused lengths; pair
    distances agree with the plain segment distance."""
    m = paper_machine()
    cl, t = _program(m, rng, 400)
    k = evaluate_program(m, cl, t, tol=DEFAULT_TOLERANCES)
    ok = k.poses.reachable
    axis = np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0)
    from psk_verify.geometry.rotations import rodrigues

    seed_R = rodrigues(axis, math.radians(5.0)) @ k.poses.platform2machine[ok]
    seed_p = k.poses.platform_origin[ok] + np.array([6.0, -6.0, 6.0])
    fk = forward_kinematics(m, k.poses.lengths[ok], seed_R, seed_p, tol=DEFAULT_TOLERANCES)
    assert fk.converged.all()
    assert np.abs(fk.platform_origin - k.poses.platform_origin[ok]).max() < 1e-9
    assert np.abs(fk.platform2machine - k.poses.platform2machine[ok]).max() < 1e-9
    B, A = m.base_joints, k.poses.platform_joints
    i = np.nonzero(ok)[0][:50]
    for c, (j, l) in enumerate(LEG_PAIRS):
        d = segment_distance(B[j], A[i, j], B[l], A[i, l])
        assert np.abs(k.legs.segment_distance[i, c] - d).max() < 1e-9


def test_blocking_and_threads_change_no_bit(rng):
    m = paper_machine(twist=math.radians(-8.0))
    cl, t = _program(m, rng, 5000)
    a = evaluate_program(m, cl, t, threads=1, block=5000, tol=DEFAULT_TOLERANCES)
    b = evaluate_program(m, cl, t, threads=2, block=333, tol=DEFAULT_TOLERANCES)
    derived = {"poses": ("platform_joints", "legs"),
               "legs": ("base_cone_margin", "platform_cone_margin", "segment_distance", "eq34_ok")}
    for part in ("poses", "legs"):
        x, y = getattr(a, part), getattr(b, part)
        names = [f for f in x.__dataclass_fields__ if f != "machine"] + list(derived[part])
        for f in names:
            assert np.array_equal(getattr(x, f), getattr(y, f), equal_nan=True), f"{part}.{f}"
    assert np.array_equal(a.rcond, b.rcond)


def test_stages_not_asked_for_are_nan_not_zero(rng):
    """A quantity not computed must never read as a pass (margin > 0 fails on NaN)."""
    m = paper_machine()
    cl, t = _program(m, rng, 50)
    k = evaluate_program(m, cl, t, pairs=False, conditioning=False, tol=DEFAULT_TOLERANCES)
    assert np.isnan(k.legs.capsule_clearance).all() and np.isnan(k.rcond).all()
    assert not (k.legs.capsule_clearance > 0).any() and not (k.rcond >= 0).any()
    assert np.isfinite(k.legs.stroke_margin).all()


def test_zero_steps_and_mismatched_rows():
    m = paper_machine()
    k = evaluate_program(m, np.zeros((0, 3)), np.zeros((0, 3)), tol=DEFAULT_TOLERANCES)
    assert k.poses.legs.shape == (0, 6, 3) and k.legs.segment_distance.shape == (0, 15) and k.rcond.shape == (0,)
    with pytest.raises(ValueError, match="cl has 2 rows, axis 1"):
        evaluate_program(m, np.zeros((2, 3)), np.array([[0.0, 0.0, 1.0]]), tol=DEFAULT_TOLERANCES)


@pytest.mark.parametrize("delta, reachable", [(1.36353847e-04, False), (3e-3, True)])
def test_axes_next_to_antipodal(delta, reachable):
    """An axis 1e-8 from t = -t0 (the fuzz suite's find) is unreachable, not an assertion error;
    one 4.5e-6 from it is posed with M t0 = t to 1e-9 by both forms."""
    from psk_verify.kinematics.hexapod import platform_rotation

    m = paper_machine()
    t = np.array([[delta, 0.0, -1.0]])
    t /= np.linalg.norm(t, axis=1)[:, None]
    cl = m.cl0[None] + np.array([[0.0, -10.0, 0.0]])
    k = evaluate_program(m, cl, t, tol=DEFAULT_TOLERANCES)
    ref = inverse_kinematics(m, cl, t, tol=DEFAULT_TOLERANCES)
    assert k.poses.reachable[0] == reachable == ref.reachable[0]
    if reachable:
        M, _ = platform_rotation(t, tol=DEFAULT_TOLERANCES)
        assert np.abs(M[0, :, 2] - t[0]).max() <= 1e-9
        assert np.allclose(k.poses.lengths, ref.lengths, rtol=0, atol=1e-9)


# ----------------------------------------------------------------------------- oracle
# Independent of the constraint kernel (constraints.leg_margins, eq34_components,
# leg_pair_distances_components), which the reference, the fused form and the table
# search all call: plain numpy / plain Python written from the equations.
def _ericson(p1, q1, p2, q2) -> float:
    """Segment-segment distance, Ericson, Real-Time Collision Detection sec. 5.1.9, scalar."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = float(d1 @ d1), float(d2 @ d2), float(d2 @ r)
    clamp = lambda x: min(max(x, 0.0), 1.0)  # noqa: E731
    if a <= 1e-12 and e <= 1e-12:
        return float(np.linalg.norm(r))
    if a <= 1e-12:
        s, t = 0.0, clamp(f / e)
    else:
        c = float(d1 @ r)
        if e <= 1e-12:
            s, t = clamp(-c / a), 0.0
        else:
            b = float(d1 @ d2)
            den = a * e - b * b
            s = clamp((b * f - c * e) / den) if den != 0.0 else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                s, t = clamp(-c / a), 0.0
            elif t > 1.0:
                s, t = clamp((b - c) / a), 1.0
    return float(np.linalg.norm((p1 + s * d1) - (p2 + t * d2)))


def _oracle(m, R, legs):
    """Lengths, strokes, cone angles (arccos of normalised dot products), the 15 segment
    distances (Ericson) and eq 34 as printed, pose by pose."""
    n = len(legs)
    d = np.linalg.norm(legs, axis=-1)
    s = legs / d[..., None]
    unit = lambda v: v / np.linalg.norm(v, axis=-1, keepdims=True)  # noqa: E731
    base = np.arccos(np.clip(np.einsum("nji,ji->nj", s, unit(m.base_mount_axes)), -1.0, 1.0))
    pax = unit(np.einsum("nik,jk->nji", R, m.platform_mount_axes))  # R s_cj^DD (eq 30)
    plat = np.arccos(np.clip(np.einsum("nji,nji->nj", s, pax), -1.0, 1.0))
    B = m.base_joints
    seg = np.array([[_ericson(B[j], B[j] + legs[i, j], B[k], B[k] + legs[i, k]) for j, k in LEG_PAIRS] for i in range(n)])
    h = np.empty((n, 3))
    for c, (j, k) in enumerate(((0, 1), (2, 3), (4, 5))):
        nrm = np.cross(s[:, j], s[:, k])
        h[:, c] = (nrm @ (B[j] - B[k])) / np.linalg.norm(nrm, axis=-1)
    stroke = np.minimum(d - m.stroke[0], m.stroke[1] - d)
    return {"lengths": d, "stroke_margin": stroke, "base_angle": base, "platform_angle": plat,
            "base_cone_margin": m.base_cone - base, "platform_cone_margin": m.platform_cone - plat,
            "segment_distance": seg, "capsule_clearance": seg - m.leg_diameter, "eq34_signed": h}


@pytest.mark.parametrize("name", ["paper", "twisted", "platform joints off their plane"])
def test_constraint_kernel_against_an_independent_oracle(name, rng):
    """Reference (evaluate_legs), fused (evaluate_program) and the table search's
    margins (margins_at, one orientation) against arccos cone angles and Ericson's
    segment distance on random poses, to 1e-9."""
    from psk_verify.kinematics.table import margins_at

    m = paper_machine(**MACHINES[name])
    n = 150
    t = random_axes(rng, n, 40.0)
    cl = m.cl0 + rng.uniform(-150.0, 150.0, (n, 3))
    ik = inverse_kinematics(m, cl, t, tol=DEFAULT_TOLERANCES)
    assert ik.reachable.all()
    want = _oracle(m, ik.platform2machine, ik.legs)
    ref = evaluate_legs(m, ik.platform2machine, ik.legs, tol=DEFAULT_TOLERANCES)
    fused = evaluate_program(m, cl, t, tol=DEFAULT_TOLERANCES, block=64).legs
    for f, w in want.items():
        assert np.abs(getattr(ref, f) - w).max() < 1e-9, ("reference", f)
        assert np.abs(getattr(fused, f) - w).max() < 1e-9, ("fused", f)
    # the margins vary across the sample: the comparison is not of constants
    assert np.ptp(want["platform_angle"]) > 0.1 and np.ptp(want["segment_distance"]) > 10.0
    # table search, one orientation, many positions, at h = 0: its exact minimum margin
    # (cones in mm as margin * length, LegConstraints.min_margin_mm) and its verdict
    R1 = ik.platform2machine[0]
    cl1 = m.cl0 + rng.uniform(-150.0, 150.0, (n, 3))
    legs1 = cl1[:, None, :] + m.ell * R1[:, 2] + m.platform_joints @ R1.T - m.base_joints
    w1 = _oracle(m, np.broadcast_to(R1, (n, 3, 3)), legs1)
    ub, exact = margins_at(m, R1, cl1, 0.0)
    mins = np.minimum.reduce([w1["stroke_margin"].min(1), (w1["base_cone_margin"] * w1["lengths"]).min(1),
                              (w1["platform_cone_margin"] * w1["lengths"]).min(1), w1["capsule_clearance"].min(1)])
    feasible = (w1["stroke_margin"] >= 0).all(1) & (w1["base_cone_margin"] >= 0).all(1) & (w1["platform_cone_margin"] >= 0).all(1) & (w1["capsule_clearance"] > 0).all(1)
    assert 0 < feasible.sum() < n  # both verdicts occur
    assert ((ub >= 0) == feasible).all()
    assert np.abs(exact[feasible] - mins[feasible]).max() < 1e-9
