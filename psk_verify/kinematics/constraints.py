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

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..geometry.segments import segment_distance, segment_distance_components
from .hexapod import Machine
from ..tolerances import Tolerances
from ..vocabulary import EQ34_J, EQ34_K, EQ34_PAIRS, LEG_PAIRS, LEG_PAIR_J as _PJ, LEG_PAIR_K as _PK

__all__ = [
    "LEG_PAIRS",
    "EQ34_PAIRS",
    "LegConstraints",
    "LegMargins",
    "evaluate_legs",
    "leg_margins",
    "eq34",
    "eq34_components",
    "cone_angles",
    "cone_angle_components",
    "travel_margin",
    "leg_pair_distances",
    "leg_pair_distances_components",
    "closest_pair",
]

# LEG_PAIRS, EQ34_PAIRS: re-exported from psk_verify.vocabulary (their one definition)


@dataclass(frozen=True)
class LegConstraints:
    """Constraint values at N poses. Angles in rad, lengths in mm.

    Stored: what no other field gives. Derived on access from them and the machine's
    limits, by the kernel's own operations (so the values are the kernel's, to the bit):
    the cone margins ``gamma - angle`` (:func:`leg_margins`) and eq 34's literal test
    ``h > D_c``. ``segment_distance`` is ``capsule_clearance + D_c``: the kernel keeps
    the clearance (``segment distance - D_c``, what the verdict and the outputs read),
    and adding ``D_c`` back may differ from the segment distance it was computed from
    by one rounding (below 1e-13 mm; docs/decisions.md, kinmem).
    """

    lengths: np.ndarray  # (N, 6)
    stroke_margin: np.ndarray  # (N, 6) min(d - dmin, dmax - d)
    base_angle: np.ndarray  # (N, 6) angle(s_j, s_cj), eqs 25-28
    platform_angle: np.ndarray  # (N, 6) angle(s_j, R s_cj^DD), eqs 29-32
    capsule_clearance: np.ndarray  # (N, 15) segment distance - D_c, LEG_PAIRS order
    eq34_signed: np.ndarray  # (N, 3) h as printed, EQ34_PAIRS order
    machine: Machine = field(repr=False)  # the limits the derived margins use

    @property
    def base_cone_margin(self) -> np.ndarray:
        """(N, 6) gamma_CD - base angle, rad (eqs 23, 28)."""
        return np.subtract(self.machine.base_cone, self.base_angle)

    @property
    def platform_cone_margin(self) -> np.ndarray:
        """(N, 6) gamma_DD - platform angle, rad (eqs 24, 32)."""
        return np.subtract(self.machine.platform_cone, self.platform_angle)

    @property
    def segment_distance(self) -> np.ndarray:
        """(N, 15) distance between the leg axes (segments), LEG_PAIRS order: clearance + D_c."""
        return self.capsule_clearance + self.machine.leg_diameter

    @property
    def eq34_ok(self) -> np.ndarray:
        """(N, 3) eq 34's literal test h > D_c."""
        return np.greater(self.eq34_signed, self.machine.leg_diameter)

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


def cone_angle_components(sx, sy, sz, cx, cy, cz):
    """Angle (rad) between unit vectors given by components (broadcasting arrays).

    ``atan2(|s x c|, s . c)``: the same angle as eq 28's arccos, accurate near 0.
    The one formula of every cone angle in the package (eqs 25-32).
    """
    x = sy * cz - sz * cy
    y = sz * cx - sx * cz
    z = sx * cy - sy * cx
    return np.arctan2(np.sqrt(x * x + y * y + z * z), sx * cx + sy * cy + sz * cz)


def cone_angles(s: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """Angle (rad) between unit leg directions s (..., 6, 3) and unit axes (..., 6, 3):
    :func:`cone_angle_components` on the plain (..., 3) form."""
    s = np.asarray(s, float)
    axes = np.asarray(axes, float)
    return cone_angle_components(s[..., 0], s[..., 1], s[..., 2], axes[..., 0], axes[..., 1], axes[..., 2])


class LegMargins(NamedTuple):
    """What :func:`leg_margins` returns; every array (..., 6), one column per leg."""

    d: np.ndarray  # leg lengths |q_j|, mm
    s: tuple[np.ndarray, np.ndarray, np.ndarray]  # unit leg directions q_j / |q_j|, components
    stroke: np.ndarray  # min(d - dmin, dmax - d), mm (eq 22)
    base_angle: np.ndarray  # angle(s_j, s_cj), rad (eqs 25-28)
    platform_angle: np.ndarray  # angle(s_j, R s_cj^DD), rad (eqs 29-32)
    base_margin: np.ndarray  # gamma_CD - base_angle
    platform_margin: np.ndarray  # gamma_DD - platform_angle


def leg_margins(machine: Machine, q, platform_axes, base_axes=None, out=None) -> LegMargins:
    """The constraint kernel: strokes (eq 22) and both joint cones (eqs 23-32) from the legs.

    ``q = (qx, qy, qz)``: the legs ``A_j - B_j`` as component arrays (..., 6);
    ``platform_axes = (cx, cy, cz)``: the platform mounting axes turned by the pose,
    ``R s_cj^DD`` (eq 30), components broadcasting against q; ``base_axes``: the base
    mounting axes' components (default: the machine's). ``out``: optional preallocated
    arrays ``(d, stroke, base_angle, platform_angle, base_margin, platform_margin)``
    written in place (the fused evaluation's output rows).

    The one formula behind :func:`evaluate_legs` (reference, plain arrays),
    :func:`psk_verify.kinematics.program.evaluate_program` (fused, blocks) and the table
    search (one orientation, many positions; it adds its Lipschitz slack itself).
    """
    qx, qy, qz = q
    if base_axes is None:
        bm = np.asarray(machine.base_mount_axes, float)
        base_axes = (bm[:, 0], bm[:, 1], bm[:, 2])
    o_d, o_st, o_ba, o_pa, o_bm, o_pm = (None,) * 6 if out is None else out
    d = np.sqrt(qx * qx + qy * qy + qz * qz, out=o_d)
    dmin, dmax = machine.stroke
    stroke = np.minimum(d - dmin, dmax - d, out=o_st)
    inv = 1.0 / d
    sx, sy, sz = qx * inv, qy * inv, qz * inv
    ba = cone_angle_components(sx, sy, sz, *base_axes)
    pa = cone_angle_components(sx, sy, sz, *platform_axes)
    if o_ba is not None:
        o_ba[...] = ba
        o_pa[...] = pa
        ba, pa = o_ba, o_pa
    bmar = np.subtract(machine.base_cone, ba, out=o_bm)
    pmar = np.subtract(machine.platform_cone, pa, out=o_pm)
    return LegMargins(d, (sx, sy, sz), stroke, ba, pa, bmar, pmar)


def eq34_components(machine: Machine, sx, sy, sz, tol: Tolerances) -> np.ndarray:
    """Eq 34 as printed for :data:`EQ34_PAIRS` from unit leg directions' components
    (..., 6): signed h (..., 3), mm. See the module docstring (parallel legs:
    ``|s_j x s_k| <= tol.parallel``, h is the parallel lines' distance)."""
    j, k = EQ34_J, EQ34_K
    B = np.asarray(machine.base_joints, float)
    dB = B[j] - B[k]  # (3, 3): B_j - B_k per pair
    ajx, ajy, ajz = sx[..., j], sy[..., j], sz[..., j]
    nx = ajy * sz[..., k] - ajz * sy[..., k]
    ny = ajz * sx[..., k] - ajx * sz[..., k]
    nz = ajx * sy[..., k] - ajy * sx[..., k]
    nn = np.sqrt(nx * nx + ny * ny + nz * nz)
    par = nn <= tol.parallel
    with np.errstate(invalid="ignore", divide="ignore"):
        h = (nx * dB[:, 0] + ny * dB[:, 1] + nz * dB[:, 2]) / np.where(par, 1.0, nn)
    if np.any(par):
        vx = dB[:, 1] * ajz - dB[:, 2] * ajy
        vy = dB[:, 2] * ajx - dB[:, 0] * ajz
        vz = dB[:, 0] * ajy - dB[:, 1] * ajx
        h = np.where(par, np.sqrt(vx * vx + vy * vy + vz * vz), h)
    return h


def eq34(machine: Machine, s: np.ndarray, tol: Tolerances) -> np.ndarray:
    """Eq 34 as printed for EQ34_PAIRS: signed h (N, 3), mm, from unit leg directions
    s (N, 6, 3): :func:`eq34_components` on the plain form. See the module docstring."""
    s = np.asarray(s, float)
    return eq34_components(machine, s[..., 0], s[..., 1], s[..., 2], tol)


def leg_pair_distances(B: np.ndarray, legs: np.ndarray) -> np.ndarray:
    """Exact distances between the 15 leg-axis segments ``B_j -> B_j + legs_j``, (N, 15).

    Plain (..., 3) form of Ericson's segment distance; the constraint kernel's callers
    use :func:`leg_pair_distances_components`, tested against this and against an
    independent Ericson in the tests.
    """
    legs = np.asarray(legs, float)
    return segment_distance(B[_PJ], B[_PJ] + legs[..., _PJ, :], B[_PK], B[_PK] + legs[..., _PK, :])


def leg_pair_distances_components(B: np.ndarray, qx: np.ndarray, qy: np.ndarray, qz: np.ndarray) -> np.ndarray:
    """:func:`leg_pair_distances` from the legs' components ``q = A_j - B_j`` (each (..., 6)),
    (..., 15) in :data:`LEG_PAIRS` order: the leg-pair part of the constraint kernel."""
    return segment_distance_components(
        (B[_PJ, 0], B[_PJ, 1], B[_PJ, 2]), (qx[..., _PJ], qy[..., _PJ], qz[..., _PJ]),
        (B[_PK, 0], B[_PK, 1], B[_PK, 2]), (qx[..., _PK], qy[..., _PK], qz[..., _PK]),
    )


def evaluate_legs(machine: Machine, R: np.ndarray, legs: np.ndarray, tol: Tolerances) -> LegConstraints:
    """All hexapod constraints at N poses (R (N,3,3), legs ``A_j - B_j`` (N,6,3)).

    The plain reference form: splits its arrays into components and calls the
    constraint kernel (:func:`leg_margins`, :func:`eq34_components`,
    :func:`leg_pair_distances_components`), as the fused form
    :func:`psk_verify.kinematics.program.evaluate_program` does (tested equal, and both
    tested against brute-force cone angles and an independent segment distance).
    """
    legs = np.asarray(legs, float)
    R = np.asarray(R, float)
    pm = machine.platform_mount_axes @ np.swapaxes(R, -1, -2)  # R s_cj^DD (eq 30), (N, 6, 3)
    q = (legs[..., 0], legs[..., 1], legs[..., 2])
    k = leg_margins(machine, q, (pm[..., 0], pm[..., 1], pm[..., 2]))
    seg = leg_pair_distances_components(machine.base_joints, *q)
    h = eq34_components(machine, *k.s, tol)
    return LegConstraints(
        lengths=k.d,
        stroke_margin=k.stroke,
        base_angle=k.base_angle,
        platform_angle=k.platform_angle,
        capsule_clearance=seg - machine.leg_diameter,
        eq34_signed=h,
        machine=machine,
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
