"""Kinematics: hand-derived values, FK/IK round trips, the paper's errata."""
from __future__ import annotations

import math

import numpy as np
import pytest

from psk_verify.kinematics.hexapod import (
    MachineError,
    compose_incremental_rotations,
    forward_kinematics,
    inverse_kinematics,
    jacobian_rcond,
    joints_on_circle,
    leg_jacobian,
    paper_eq18_platform_joints,
    paper_eq21_leg_lengths,
    paper_incremental_angles,
    paper_rotation,
    platform_rotation,
)
from psk_verify.geometry.rotations import axis_angle, minimal_rotation_from_z, rotation_angle

from .helpers.machines import paper_machine, random_axes, tilted
from psk_verify.tolerances import DEFAULT_TOLERANCES

E_Z = np.array([0.0, 0.0, 1.0])

# SPEC sec. 6, derived by hand: legs 1..6 join base and platform joints 30 deg apart,
# offset^2 = 300^2 + 200^2 - 2*300*200*cos 30 deg; home length (250 + 950)/2 = 600.
HAND_OFFSET = 161.484
HAND_DROP = 577.861  # sqrt(600^2 - 161.484^2)
HAND_CL0_DROP = 727.861  # + ell = 150


def test_zero_pose_matches_hand_values(machine):
    assert machine.horizontal_offset == pytest.approx(HAND_OFFSET, abs=1e-3)
    assert machine.platform_origin0[2] == pytest.approx(1100.0 - HAND_DROP, abs=1e-3)
    assert machine.cl0 == pytest.approx([0.0, 0.0, 1100.0 - HAND_CL0_DROP], abs=1e-3)
    legs = inverse_kinematics(machine, machine.cl0, E_Z, tol=DEFAULT_TOLERANCES).lengths
    assert legs == pytest.approx(np.full((1, 6), 600.0), abs=1e-9)


@pytest.mark.parametrize("dz", [-150.0, -20.0, 0.0, 35.0, 200.0])
def test_pure_vertical_move_hand_formula(machine, dz):
    cl = machine.cl0 + [0.0, 0.0, dz]
    legs = inverse_kinematics(machine, cl, E_Z, tol=DEFAULT_TOLERANCES).lengths
    expected = math.sqrt(HAND_OFFSET**2 + (HAND_DROP - dz) ** 2)
    assert legs == pytest.approx(np.full((1, 6), expected), abs=2e-3)


def _random_poses(machine, rng, n):
    t = random_axes(rng, n, 30.0)
    cl = machine.cl0 + rng.uniform([-60, -60, -80], [60, 60, 60], size=(n, 3))
    return cl, t


def test_fk_inverts_ik_from_far_seeds(machine, rng):
    cl, t = _random_poses(machine, rng, 400)
    ik = inverse_kinematics(machine, cl, t, tol=DEFAULT_TOLERANCES)
    # seeds at least 10 mm and 5 deg away from the answer
    off_dir = rng.normal(size=(400, 3))
    off_dir /= np.linalg.norm(off_dir, axis=1, keepdims=True)
    seed_p = ik.platform_origin + off_dir * rng.uniform(10, 40, (400, 1))
    w = rng.normal(size=(400, 3))
    w *= (np.radians(rng.uniform(5, 12, 400)) / np.linalg.norm(w, axis=1))[:, None]
    seed_R = axis_angle(w) @ ik.platform2machine
    assert np.all(np.linalg.norm(seed_p - ik.platform_origin, axis=1) >= 10)
    assert np.all(rotation_angle(np.swapaxes(seed_R, 1, 2) @ ik.platform2machine) >= math.radians(5) - 1e-12)
    fk = forward_kinematics(machine, ik.lengths, seed_R, seed_p, tol=DEFAULT_TOLERANCES)
    assert fk.converged.all(), np.unique(fk.reason)
    assert np.abs(fk.platform_origin - ik.platform_origin).max() < 1e-9
    ang = rotation_angle(np.swapaxes(fk.platform2machine, 1, 2) @ ik.platform2machine)
    assert ang.max() < 1e-9
    assert fk.iterations.max() <= 8  # quadratic convergence


def test_fk_reports_failure_instead_of_a_wrong_pose(machine):
    # leg lengths no pose can have: legs 1 and 2 share a platform-side neighbourhood
    L = np.array([[250.0, 950.0, 250.0, 950.0, 250.0, 950.0], [5000.0] * 6])
    fk = forward_kinematics(machine, L, np.broadcast_to(np.eye(3), (2, 3, 3)), np.broadcast_to(machine.platform_origin0, (2, 3)), tol=DEFAULT_TOLERANCES)
    assert not fk.converged.any()
    assert all(r for r in fk.reason)
    assert np.isnan(fk.platform_origin).all()


def test_fk_from_the_mirror_side_is_not_a_success(machine):
    # lengths of a real pose, Newton started above the base (the mirror assembly mode)
    ik = inverse_kinematics(machine, machine.cl0 + [10.0, -5.0, 0.0], tilted(10, 30), tol=DEFAULT_TOLERANCES)
    mirror_p = ik.platform_origin.copy()
    mirror_p[:, 2] = 2 * 1100.0 - mirror_p[:, 2]
    fk = forward_kinematics(machine, ik.lengths, np.eye(3)[None], mirror_p, tol=DEFAULT_TOLERANCES)
    if fk.converged[0]:  # if it came back, it must be the pose below the base
        assert fk.platform_origin[0] == pytest.approx(ik.platform_origin[0], abs=1e-8)
    else:
        assert fk.reason[0] in ("mirror", "diverged", "max_iterations", "singular")


def test_jacobian_matches_finite_differences(machine):
    cl = machine.cl0 + [12.0, -7.0, -30.0]
    t = tilted(22, 40)
    ik = inverse_kinematics(machine, cl, t, tol=DEFAULT_TOLERANCES)
    J = leg_jacobian(machine, ik.platform2machine, ik.legs, scaled=False)[0]
    R0, p0 = ik.platform2machine[0], ik.platform_origin[0]

    def lengths(R, p):
        A = p + machine.platform_joints @ R.T
        return np.linalg.norm(A - machine.base_joints, axis=1)

    h = 1e-6
    num = np.zeros((6, 6))
    for k in range(3):
        dp = np.zeros(3)
        dp[k] = h
        num[:, k] = (lengths(R0, p0 + dp) - lengths(R0, p0 - dp)) / (2 * h)
        dw = np.zeros(3)
        dw[k] = h
        num[:, 3 + k] = (lengths(axis_angle(dw) @ R0, p0) - lengths(axis_angle(-dw) @ R0, p0)) / (2 * h)
    assert np.abs(num - J).max() < 1e-6


def test_radial_layout_has_rank_three_at_zero_pose(radial_machine):
    ik = inverse_kinematics(radial_machine, radial_machine.cl0, E_Z, tol=DEFAULT_TOLERANCES)
    sv = np.linalg.svd(leg_jacobian(radial_machine, ik.platform2machine, ik.legs)[0], compute_uv=False)
    assert np.sum(sv < 1e-9 * sv[0]) == 3
    assert jacobian_rcond(leg_jacobian(radial_machine, ik.platform2machine, ik.legs))[0] < 1e-12
    # the classic layout is well conditioned there
    m = paper_machine()
    ik2 = inverse_kinematics(m, m.cl0, E_Z, tol=DEFAULT_TOLERANCES)
    assert jacobian_rcond(leg_jacobian(m, ik2.platform2machine, ik2.legs))[0] > 0.1


# ------------------------------------------------------------------ errata (SPEC 4)
def test_erratum_a_paper_axis_turns_t0_away(rng):
    t = random_axes(rng, 50, 60.0)
    t = t[np.degrees(np.arccos(t[:, 2])) > 1.0]
    alpha = np.arccos(t[:, 2])
    away = np.einsum("nij,j->ni", paper_rotation(t), E_Z)
    # the paper's M(k = t x t0, alpha) takes t0 to the mirror of t: angle(t, M t0) = 2 alpha
    got = np.arccos(np.clip(np.einsum("ni,ni->n", away, t), -1, 1))
    assert got == pytest.approx(2 * alpha, abs=1e-9)
    M, ok = platform_rotation(t, tol=DEFAULT_TOLERANCES)
    assert ok.all()
    assert np.einsum("nij,j->ni", M, E_Z) == pytest.approx(t, abs=1e-12)


def test_erratum_b_rotating_an_already_rotated_vector(machine):
    t = tilted(25, 10)
    M, _ = platform_rotation(t[None], tol=DEFAULT_TOLERANCES)
    literal = paper_eq18_platform_joints(machine, t[None], M)[0]
    correct = machine.cl0 + machine.ell * t + machine.platform_joints @ M[0].T
    # eq 18 uses M (ell t) instead of M (ell t0) = ell t: off by ell |M t - t| = 2 ell sin(alpha/2)
    gap = np.linalg.norm(literal - correct, axis=1)
    assert gap == pytest.approx(np.full(6, 2 * 150.0 * math.sin(math.radians(25) / 2)), abs=1e-9)
    # at the zero tilt the two agree
    M0, _ = platform_rotation(E_Z[None], tol=DEFAULT_TOLERANCES)
    assert paper_eq18_platform_joints(machine, E_Z[None], M0)[0] == pytest.approx(machine.cl0 + 150.0 * E_Z + machine.platform_joints)


def test_erratum_c_sum_of_lengths(machine):
    lit = paper_eq21_leg_lengths(machine, machine.cl0[None], E_Z[None], tol=DEFAULT_TOLERANCES)
    assert lit == pytest.approx(np.full((1, 6), 1200.0))  # 600 + 600: beyond the 950 stroke
    cl = machine.cl0 + [15.0, 5.0, -40.0]
    t = tilted(18, 70)
    exact = inverse_kinematics(machine, cl, t, tol=DEFAULT_TOLERANCES).lengths
    assert np.all(paper_eq21_leg_lengths(machine, cl[None], t[None], tol=DEFAULT_TOLERANCES) > exact + 500)


def test_erratum_d_zero_angle_and_antipode():
    M, ok = platform_rotation(E_Z[None], tol=DEFAULT_TOLERANCES)
    assert ok[0] and np.array_equal(M[0], np.eye(3))
    M, ok = platform_rotation(np.array([[0.0, 0.0, -1.0], [1e-9, 0.0, -1.0]]) / np.linalg.norm([[0.0, 0.0, -1.0], [1e-9, 0.0, -1.0]], axis=1, keepdims=True), tol=DEFAULT_TOLERANCES)
    assert not ok[0]
    assert np.isnan(M[0]).all()


def test_erratum_e_scalar_increment_is_not_the_axis_change():
    t = np.array([tilted(20, 0), tilted(20, 90)])
    assert paper_incremental_angles(t)[0] == pytest.approx(0.0, abs=1e-12)
    between = math.degrees(math.acos(float(t[0] @ t[1])))
    assert between == pytest.approx(math.degrees(math.acos(math.cos(math.radians(20)) ** 2)), abs=1e-9)
    assert between > 27.9


def test_erratum_e_composed_increments_drift_in_twist():
    # a closed loop of tool axes: t0 -> 20 deg toward x -> 20 deg toward y -> t0
    path = np.array([E_Z, tilted(20, 0), tilted(20, 90), E_Z])
    composed = compose_incremental_rotations(path)
    assert composed[-1] @ E_Z == pytest.approx(E_Z, abs=1e-12)
    twist = math.degrees(rotation_angle(composed[-1]))
    assert twist > 1.0  # holonomy: the composition ends twisted about the axis
    assert np.allclose(minimal_rotation_from_z(path[-1]), np.eye(3))


def test_machine_refusals():
    with pytest.raises(MachineError, match="coincide"):
        angles = [-15, 15, 105, 225, 225, 255]
        paper_machine(base_joints_in_base=joints_on_circle(300.0, angles))
    with pytest.raises(MachineError, match="horizontal offset"):
        paper_machine(platform_joints=joints_on_circle(200.0, [315, 45, 75, 165, 195, 290]))
    with pytest.raises(MachineError, match="min < max"):
        paper_machine(stroke=(950.0, 250.0))
