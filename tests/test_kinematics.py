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
    k = evaluate_program(m, cl, t, block=256)  # several blocks, both threads
    ref = inverse_kinematics(m, cl, t)
    reach = ref.reachable
    assert k.poses.reachable.tolist() == reach.tolist() and not reach[7]
    for f in ("platform2machine", "platform_origin", "platform_joints", "legs", "lengths"):
        a, b = getattr(k.poses, f), getattr(ref, f)
        assert np.array_equal(np.isnan(a), np.isnan(b)), f
        assert np.nanmax(np.abs(a - b)) < 1e-9, f
    # unreachable rows are evaluated at the zero pose, as verify() always did
    R_safe = np.where(reach[:, None, None], ref.platform2machine, np.eye(3))
    legs_safe = np.where(reach[:, None, None], ref.legs, m.platform_origin0 + m.platform_joints - m.base_joints)
    lc = evaluate_legs(m, R_safe, legs_safe)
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
    k = evaluate_program(m, cl, t)
    ok = k.poses.reachable
    axis = np.array([1.0, 1.0, 0.0]) / math.sqrt(2.0)
    from psk_verify.geometry.rotations import rodrigues

    seed_R = rodrigues(axis, math.radians(5.0)) @ k.poses.platform2machine[ok]
    seed_p = k.poses.platform_origin[ok] + np.array([6.0, -6.0, 6.0])
    fk = forward_kinematics(m, k.poses.lengths[ok], seed_R, seed_p)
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
    a = evaluate_program(m, cl, t, threads=1, block=5000)
    b = evaluate_program(m, cl, t, threads=2, block=333)
    for part in ("poses", "legs"):
        x, y = getattr(a, part), getattr(b, part)
        for f in x.__dataclass_fields__:
            assert np.array_equal(getattr(x, f), getattr(y, f), equal_nan=True), f"{part}.{f}"
    assert np.array_equal(a.rcond, b.rcond)


def test_stages_not_asked_for_are_nan_not_zero(rng):
    """A quantity not computed must never read as a pass (margin > 0 fails on NaN)."""
    m = paper_machine()
    cl, t = _program(m, rng, 50)
    k = evaluate_program(m, cl, t, pairs=False, conditioning=False)
    assert np.isnan(k.legs.capsule_clearance).all() and np.isnan(k.rcond).all()
    assert not (k.legs.capsule_clearance > 0).any() and not (k.rcond >= 0).any()
    assert np.isfinite(k.legs.stroke_margin).all()


def test_zero_steps_and_mismatched_rows():
    m = paper_machine()
    k = evaluate_program(m, np.zeros((0, 3)), np.zeros((0, 3)))
    assert k.poses.legs.shape == (0, 6, 3) and k.legs.segment_distance.shape == (0, 15) and k.rcond.shape == (0,)
    with pytest.raises(ValueError, match="cl has 2 rows, axis 1"):
        evaluate_program(m, np.zeros((2, 3)), np.array([[0.0, 0.0, 1.0]]))


@pytest.mark.parametrize("delta, reachable", [(1.36353847e-04, False), (3e-3, True)])
def test_axes_next_to_antipodal(delta, reachable):
    """An axis 1e-8 from t = -t0 (the fuzz suite's find) is unreachable, not an assertion error;
    one 4.5e-6 from it is posed with M t0 = t to 1e-9 by both forms."""
    from psk_verify.kinematics.hexapod import platform_rotation

    m = paper_machine()
    t = np.array([[delta, 0.0, -1.0]])
    t /= np.linalg.norm(t, axis=1)[:, None]
    cl = m.cl0[None] + np.array([[0.0, -10.0, 0.0]])
    k = evaluate_program(m, cl, t)
    ref = inverse_kinematics(m, cl, t)
    assert k.poses.reachable[0] == reachable == ref.reachable[0]
    if reachable:
        M, _ = platform_rotation(t)
        assert np.abs(M[0, :, 2] - t[0]).max() <= 1e-9
        assert np.allclose(k.poses.lengths, ref.lengths, rtol=0, atol=1e-9)
