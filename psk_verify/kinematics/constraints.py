"""The hexapod's constraints (Sigma-lambda, eqs 22-34) and the table's (Sigma-chi, eq 35).

All functions are vectorized over steps. Margins are positive when the
constraint holds, in mm (strokes, clearances, travel) or rad (cones).

eq 34 is kept exactly as printed for the pairs (1,2), (3,4), (5,6)::

    h = (s_j x s_k) / |s_j x s_k| . (B_j - B_k)  >  D_c                (33, 34)

It is *signed* as printed, and ``|h|`` is the distance between the two legs'
*infinite lines*. For mirror-symmetric leg pairs the lines cross (h = 0) at the
zero pose while the legs are far apart, so the literal test fails there; the line
distance never exceeds the segment distance, so on the pairs it checks it can
only over-report; and it never looks at pairs (2,3), (4,5), (6,1). Parallel
legs (``|s_j x s_k| <= tol.parallel``) have no common normal: h is then the
distance between the parallel lines, ``|(B_j - B_k) x s_j|``, reported positive.
It is reported beside the true distances and never decides ``ok``.

The verdict uses the true leg-leg distance: the capsule model here (exact
segment-segment distance of the leg axes minus the diameter); the collision
scene refines it with the legs' real shape.
"""
from __future__ import annotations

from dataclasses import dataclass
from itertools import combinations

import numpy as np

from ..geometry.segments import segment_distance, segment_distance_components
from .hexapod import Machine
from ..tolerances import DEFAULT_TOLERANCES, Tolerances

__all__ = [
    "LEG_PAIRS",
    "EQ34_PAIRS",
    "LegConstraints",
    "evaluate_legs",
    "eq34",
    "cone_angles",
    "travel_margin",
    "leg_pair_distances",
    "closest_pair",
]

LEG_PAIRS: tuple[tuple[int, int], ...] = tuple(combinations(range(6), 2))  # 15 pairs, 0-based
EQ34_PAIRS: tuple[tuple[int, int], ...] = ((0, 1), (2, 3), (4, 5))
_PJ = np.array([p[0] for p in LEG_PAIRS])
_PK = np.array([p[1] for p in LEG_PAIRS])


@dataclass(frozen=True)
class LegConstraints:
    """Constraint values at N poses. Angles in rad, lengths in mm."""

    lengths: np.ndarray  # (N, 6)
    stroke_margin: np.ndarray  # (N, 6) min(d - dmin, dmax - d)
    base_angle: np.ndarray  # (N, 6) angle(s_j, s_cj), eqs 25-28
    platform_angle: np.ndarray  # (N, 6) angle(s_j, R s_cj^DD), eqs 29-32
    base_cone_margin: np.ndarray  # (N, 6) gamma_CD - angle
    platform_cone_margin: np.ndarray  # (N, 6) gamma_DD - angle
    segment_distance: np.ndarray  # (N, 15) distance between leg axes (segments), LEG_PAIRS order
    capsule_clearance: np.ndarray  # (N, 15) segment distance - D_c
    eq34_signed: np.ndarray  # (N, 3) h as printed, EQ34_PAIRS order
    eq34_ok: np.ndarray  # (N, 3) literal test h > D_c

    @property
    def eq34_abs(self) -> np.ndarray:
        return np.abs(self.eq34_signed)

    def hexapod_ok(self) -> np.ndarray:
        """Sigma-lambda: strokes (22), cones (23-32), leg-leg true distance > 0 (33, capsule)."""
        return (
            (self.stroke_margin >= 0).all(axis=1)
            & (self.base_cone_margin >= 0).all(axis=1)
            & (self.platform_cone_margin >= 0).all(axis=1)
            & (self.capsule_clearance > 0).all(axis=1)
        )

    def min_margin_mm(self) -> np.ndarray:
        """The smallest margin of any constraint, in mm (N,).

        Cone margins are turned into mm as ``margin_rad * d_j`` (the sideways
        move of the leg's far end that closes the margin). Used as the planner's
        tie-break ("larger minimum constraint margin").
        """
        return np.minimum.reduce(
            [
                self.stroke_margin.min(axis=1),
                (self.base_cone_margin * self.lengths).min(axis=1),
                (self.platform_cone_margin * self.lengths).min(axis=1),
                self.capsule_clearance.min(axis=1),
            ]
        )


def cone_angles(s: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """Angle (rad) between unit leg directions s (..., 6, 3) and unit axes (..., 6, 3).

    ``atan2(|s x c|, s . c)``: the same angle as eq 28's arccos, accurate near 0.
    """
    c = np.cross(s, axes)
    return np.arctan2(np.sqrt(np.einsum("...i,...i->...", c, c)), np.einsum("...i,...i->...", s, axes))


def eq34(machine: Machine, s: np.ndarray, tol: Tolerances = DEFAULT_TOLERANCES) -> np.ndarray:
    """Eq 34 as printed for EQ34_PAIRS: signed h (N, 3), mm. See the module docstring."""
    B = machine.base_joints
    out = np.empty(s.shape[:-2] + (len(EQ34_PAIRS),))
    for col, (j, k) in enumerate(EQ34_PAIRS):
        n = np.cross(s[..., j, :], s[..., k, :])
        nn = np.linalg.norm(n, axis=-1)
        dB = B[j] - B[k]
        par = nn <= tol.parallel
        with np.errstate(invalid="ignore", divide="ignore"):
            h = (n @ dB) / np.where(par, 1.0, nn)
        h_par = np.linalg.norm(np.cross(dB, s[..., j, :]), axis=-1)
        out[..., col] = np.where(par, h_par, h)
    return out


def leg_pair_distances(B: np.ndarray, legs: np.ndarray) -> np.ndarray:
    """Exact distances between the 15 leg-axis segments ``B_j -> B_j + legs_j``, (N, 15).

    Plain (..., 3) form of Ericson's segment distance; the fused evaluation and
    the table search use :func:`leg_pair_distances_components`, tested against this.
    """
    legs = np.asarray(legs, float)
    return segment_distance(B[_PJ], B[_PJ] + legs[..., _PJ, :], B[_PK], B[_PK] + legs[..., _PK, :])


def leg_pair_distances_components(B: np.ndarray, qx: np.ndarray, qy: np.ndarray, qz: np.ndarray) -> np.ndarray:
    """:func:`leg_pair_distances` from the legs' components ``q = A_j - B_j`` (each (N, 6)),
    (N, 15): the form the fused evaluation and the table search use."""
    return segment_distance_components(
        (B[_PJ, 0], B[_PJ, 1], B[_PJ, 2]), (qx[:, _PJ], qy[:, _PJ], qz[:, _PJ]),
        (B[_PK, 0], B[_PK, 1], B[_PK, 2]), (qx[:, _PK], qy[:, _PK], qz[:, _PK]),
    )


def cone_angle_components(sx, sy, sz, cx, cy, cz):
    """atan2(|s x c|, s . c) on component arrays."""
    x = sy * cz - sz * cy
    y = sz * cx - sx * cz
    z = sx * cy - sy * cx
    return np.arctan2(np.sqrt(x * x + y * y + z * z), sx * cx + sy * cy + sz * cz)


def evaluate_legs(machine: Machine, R: np.ndarray, legs: np.ndarray, tol: Tolerances = DEFAULT_TOLERANCES) -> LegConstraints:
    """All hexapod constraints at N poses (R (N,3,3), legs ``A_j - B_j`` (N,6,3)).

    The plain reference form, built from :func:`cone_angles`, :func:`eq34` and
    :func:`leg_pair_distances`. The pipeline uses the fused form
    :func:`psk_verify.kinematics.program.evaluate_program`, tested equal to this one.
    """
    legs = np.asarray(legs, float)
    R = np.asarray(R, float)
    d = np.linalg.norm(legs, axis=-1)
    s = legs / d[..., None]
    dmin, dmax = machine.stroke
    base_angle = cone_angles(s, machine.base_mount_axes)
    plat_angle = cone_angles(s, machine.platform_mount_axes @ np.swapaxes(R, -1, -2))  # R s_cj^DD (eq 30)
    seg = leg_pair_distances(machine.base_joints, legs)
    h = eq34(machine, s, tol)
    return LegConstraints(
        lengths=d,
        stroke_margin=np.minimum(d - dmin, dmax - d),
        base_angle=base_angle,
        platform_angle=plat_angle,
        base_cone_margin=machine.base_cone - base_angle,
        platform_cone_margin=machine.platform_cone - plat_angle,
        segment_distance=seg,
        capsule_clearance=seg - machine.leg_diameter,
        eq34_signed=h,
        eq34_ok=h > machine.leg_diameter,
    )


def closest_pair(clearance: np.ndarray, tie_mm: float = 1e-9) -> np.ndarray:
    """Index (N,) into LEG_PAIRS of the pair with the smallest clearance (N, 15).

    Pairs within ``tie_mm`` of the smallest are tied and the first in LEG_PAIRS
    order is named: by symmetry several pairs often share one distance (e.g.
    legs closest at their base joints), and a plain argmin would let 1e-13 mm
    of rounding choose among them, differently for equal computations.
    """
    c = np.asarray(clearance, float)
    if c.shape[0] == 0:
        return np.zeros(0, int)
    return np.argmax(c <= c.min(axis=1, keepdims=True) + tie_mm, axis=1)


def travel_margin(offset: np.ndarray, travel: np.ndarray) -> np.ndarray:
    """Eq 35 margins (N, 3), mm: ``min(d - dmin, dmax - d)`` per axis; the
    inequalities are strict, so a margin must be > 0."""
    offset = np.asarray(offset, float)
    return np.minimum(offset - travel[:, 0], travel[:, 1] - offset)
