"""Constraints (eqs 22-35): eq 34 as printed vs the true distances, cones, strokes."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from psk_verify.kinematics.constraints import EQ34_PAIRS, LEG_PAIRS, eq34, evaluate_legs, travel_margin
from psk_verify.geometry.segments import segment_distance
from psk_verify.kinematics.hexapod import inverse_kinematics

from .helpers.machines import random_axes, tilted
from psk_verify.tolerances import DEFAULT_TOLERANCES

E_Z = np.array([0.0, 0.0, 1.0])


def _at(machine, cl, t):
    ik = inverse_kinematics(machine, np.atleast_2d(cl), np.atleast_2d(t), tol=DEFAULT_TOLERANCES)
    return ik, evaluate_legs(machine, ik.platform2machine, ik.legs, tol=DEFAULT_TOLERANCES)


def test_eq34_is_zero_for_mirror_pairs_at_zero_pose(machine):
    ik, c = _at(machine, machine.cl0, E_Z)
    # mirror-symmetric legs: their infinite lines cross on the mirror plane
    assert np.abs(c.eq34_signed).max() < 1e-9
    assert not c.eq34_ok.any()  # the literal test h > D_c fails at the zero pose...
    # ...while the legs are far apart: base-side pairs 2 * 300 * sin 15 deg = 155.29 mm
    B, A = machine.base_joints, machine.base_joints + ik.legs[0]
    for j, k in EQ34_PAIRS:
        d = segment_distance(B[j], A[j], B[k], A[k])
        assert d == pytest.approx(2 * 300 * math.sin(math.radians(15)), abs=1e-6)
        assert c.segment_distance[0, LEG_PAIRS.index((j, k))] == pytest.approx(d, abs=1e-9)
    # the pairs eq 34 never checks are the closest: platform side 2 * 200 * sin 15 = 103.53
    for j, k in ((1, 2), (3, 4), (0, 5)):
        assert c.segment_distance[0, LEG_PAIRS.index((j, k))] == pytest.approx(2 * 200 * math.sin(math.radians(15)), abs=1e-6)
    assert c.hexapod_ok()[0]


def test_eq34_signed_at_20_degrees(machine):
    _, c = _at(machine, machine.cl0, tilted(20, 0))
    assert c.eq34_signed[0, 1] == pytest.approx(-44.0, abs=0.5)  # SPEC sec. 5: reaches -44 mm
    assert not c.eq34_ok[0, 1]
    assert c.hexapod_ok()[0]  # true distances are fine


def test_eq34_never_exceeds_segment_distance(machine, rng):
    cl = machine.cl0 + rng.uniform(-50, 50, (300, 3))
    _, c = _at(machine, cl, random_axes(rng, 300, 35))
    for col, pair in enumerate(EQ34_PAIRS):
        assert np.all(np.abs(c.eq34_signed[:, col]) <= c.segment_distance[:, LEG_PAIRS.index(pair)] + 1e-9)


def test_eq34_parallel_legs_no_division_by_zero(machine):
    s = np.zeros((1, 6, 3))
    s[..., 2] = -1.0  # every leg vertical: parallel
    h = eq34(machine, s, tol=DEFAULT_TOLERANCES)
    assert np.isfinite(h).all()
    B = machine.base_joints
    for col, (j, k) in enumerate(EQ34_PAIRS):
        assert h[0, col] == pytest.approx(np.linalg.norm((B[j] - B[k])[:2]))


def test_pair_distances_match_plain_segment_distance(machine, rng):
    cl = machine.cl0 + rng.uniform(-80, 80, (500, 3))
    ik, c = _at(machine, cl, random_axes(rng, 500, 40))
    B = machine.base_joints
    A = B + ik.legs
    full = np.stack([segment_distance(B[j], A[:, j], B[k], A[:, k]) for j, k in LEG_PAIRS], axis=1)
    assert np.abs(c.segment_distance - full).max() < 1e-9
    s = ik.legs / np.linalg.norm(ik.legs, axis=-1, keepdims=True)
    assert np.abs(c.eq34_signed - eq34(machine, s, tol=DEFAULT_TOLERANCES)).max() < 1e-9


def test_segment_distance_against_numerical_minimum(rng):
    P = rng.normal(size=(60, 4, 3)) * 100
    P[::5, 3] = P[::5, 2] + (P[::5, 1] - P[::5, 0]) * 0.7  # some parallel pairs
    d = segment_distance(P[:, 0], P[:, 1], P[:, 2], P[:, 3])
    for i in range(len(P)):
        f = lambda x: np.linalg.norm(P[i, 0] + x[0] * (P[i, 1] - P[i, 0]) - P[i, 2] - x[1] * (P[i, 3] - P[i, 2]))
        best = min(
            minimize(f, x0, bounds=[(0, 1), (0, 1)], method="L-BFGS-B").fun
            for x0 in ([0.5, 0.5], [0, 0], [1, 1], [0, 1], [1, 0])
        )
        assert d[i] <= best + 1e-7
        assert d[i] >= best - 1e-6


def test_cones_match_the_papers_arccos_and_stroke(machine, rng):
    cl = machine.cl0 + rng.uniform(-40, 40, (50, 3))
    t = random_axes(rng, 50, 30)
    ik, c = _at(machine, cl, t)
    s = ik.legs / np.linalg.norm(ik.legs, axis=-1, keepdims=True)
    eq28 = np.abs(np.arccos(np.clip(np.einsum("nij,ij->ni", s, machine.base_mount_axes), -1, 1)))
    assert c.base_angle == pytest.approx(eq28, abs=1e-7)
    plat_axes = np.einsum("nij,kj->nki", ik.platform2machine, machine.platform_mount_axes)
    eq32 = np.arccos(np.clip(np.einsum("nij,nij->ni", plat_axes, s), -1, 1))
    assert c.platform_angle == pytest.approx(eq32, abs=1e-7)
    d = np.linalg.norm(ik.legs, axis=-1)
    assert c.stroke_margin == pytest.approx(np.minimum(d - 250, 950 - d))


def test_cone_limit_at_cl0_between_30_and_38_degrees(machine):
    ok = [bool(_at(machine, machine.cl0, tilted(deg, 0))[1].hexapod_ok()[0]) for deg in (30, 38)]
    assert ok == [True, False]  # SPEC sec. 4: a 38 deg tilt fails at CL0


def test_travel_is_strict():
    tr = np.array([[-300.0, 300], [-300, 300], [-200, 200]])
    m = travel_margin(np.array([[0, 0, 0], [300, 0, 0], [0, -299.5, 199]]), tr)
    assert (m[0] > 0).all() and not (m[1] > 0).all() and (m[2] > 0).all()


def test_closest_pair_ignores_rounding_between_tied_pairs():
    from psk_verify.kinematics.constraints import closest_pair

    c = np.full((3, 15), 100.0)
    c[0, [4, 9]] = [73.5, 73.5 - 1e-13]  # tied by symmetry, split by rounding
    c[1, [4, 9]] = [73.5, 73.5 - 1e-6]  # a real difference
    c[2, 14] = 50.0
    assert closest_pair(c).tolist() == [4, 9, 14]
    assert closest_pair(np.zeros((0, 15))).shape == (0,)


def test_segment_distance_degenerate_segments():
    """A segment that is a point: the distance is the point-segment distance (both orders)."""
    p, q = np.array([0.0, 0.0, 0.0]), np.array([10.0, 0.0, 0.0])
    x = np.array([4.0, 3.0, 0.0])
    assert float(segment_distance(p, q, x, x)) == pytest.approx(3.0)
    assert float(segment_distance(x, x, p, q)) == pytest.approx(3.0)
    d, s, t = segment_distance(p, q, x, x, return_params=True)
    assert float(s) == pytest.approx(0.4) and float(t) == 0.0
    assert float(segment_distance(x, x, x + 1.0, x + 1.0)) == pytest.approx(math.sqrt(3.0))
