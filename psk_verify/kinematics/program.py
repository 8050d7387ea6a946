"""The kinematic program at speed: IK, every leg constraint and the conditioning, fused.

:func:`evaluate_program` computes, for N tool poses, what
:func:`~psk_verify.kinematics.hexapod.inverse_kinematics`,
:func:`~psk_verify.kinematics.constraints.evaluate_legs`,
:func:`~psk_verify.kinematics.hexapod.leg_jacobian` and
:func:`~psk_verify.kinematics.hexapod.jacobian_rcond` compute one after the other. Those
stay the reference forms (plain, (N, 6, 3) arrays); this one gets the same
numbers (tested to 1e-9) in a single pass over cache-sized blocks of steps:

* structure of arrays: every quantity is a set of (n, 6) or (n, 15) component
  arrays, never a small trailing axis of 3 (numpy is slow at those);
* blocks of :data:`BLOCK` steps keep the ~100 temporaries of a block in the
  processor's cache instead of streaming 10^6-row arrays through memory;
* the blocks run on both cores (:mod:`psk_verify.parallel`); each block writes
  its own rows of preallocated outputs, so the result does not depend on the
  blocking or the thread count (bit-identical, tested);
* the twist is applied as ``M Rz(twist)`` (equal to ``R(t, twist) M`` because
  ``t = M e_z``), a 2-D rotation of two columns instead of a 3x3 product.

Unreachable steps (``t = -t0``, erratum (d)) get NaN poses, as in
:func:`~psk_verify.kinematics.hexapod.inverse_kinematics`, and their constraints and
conditioning are evaluated at the zero pose so that no NaN spreads into the
tables (the verdict flags them ``unreachable`` anyway); ``rcond`` is 0 there.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .constraints import LegConstraints, eq34_components, leg_margins, leg_pair_distances_components
from .hexapod import Machine, Poses, jacobian_rcond, rotated_platform_joints
from ..parallel import for_blocks
from ..geometry.rotations import unit_axes
from ..tolerances import Tolerances

__all__ = ["BLOCK", "ProgramKinematics", "evaluate_program"]

BLOCK = 2048
"""Steps per block: the ~100 (n, 6) and ~50 (n, 15) float64 temporaries of a
block stay in a core's cache; smaller blocks pay more per-call overhead, larger
ones leave the cache (the throughput by block size is in docs/decisions.md)."""

@dataclass(frozen=True)
class ProgramKinematics:
    """IK poses, leg constraints and Jacobian conditioning at N steps.

    ``legs.segment_distance`` / ``capsule_clearance`` are NaN when the pairs
    were not asked for, ``rcond`` is NaN when the conditioning was not: a value
    not computed never reads as a pass.
    """

    poses: Poses
    legs: LegConstraints
    rcond: np.ndarray  # (N,) scaled-Jacobian sigma_min / sigma_max, 0 where unreachable


def evaluate_program(
    machine: Machine,
    cl: np.ndarray,
    axis: np.ndarray,
    tol: Tolerances,
    *,
    pairs: bool = True,
    conditioning: bool = True,
    threads: int | None = None,
    block: int | None = None,
    twist: np.ndarray | None = None,
) -> ProgramKinematics:
    """IK of the tool poses (CL in H0 (N, 3), unit axes (N, 3)) and all hexapod checks.

    The same quantities as the reference chain (module docstring): eqs 14-21
    corrected for the poses, eqs 22-34 for the constraints (eq 34 as printed
    beside the exact leg-pair distances), the scaled Jacobian's reciprocal
    condition number (values below 1e-6 refined by SVD, as in
    :func:`~psk_verify.kinematics.hexapod.jacobian_rcond`). Axes within ``tol.unit_axis``
    of unit length are normalised first (:func:`~psk_verify.geometry.rotations.unit_axes`;
    farther off: ValueError), as in :func:`~psk_verify.kinematics.hexapod.platform_rotation`.
    ``twist`` (N,) rad: a twist per step (``[machine.hexapod] twist = "optimize"``) in
    place of the machine's constant one.
    """
    cl = np.ascontiguousarray(np.asarray(cl, float).reshape(-1, 3))
    t = np.ascontiguousarray(unit_axes(np.asarray(axis, float).reshape(-1, 3), tol.unit_axis, finite_only=True))
    if len(cl) != len(t):
        raise ValueError(f"cl has {len(cl)} rows, axis {len(t)}")
    n = len(cl)
    out = _Outputs(n, pairs, conditioning)
    ctx = _Context(machine, tol, pairs, conditioning)
    if twist is not None:
        tw = np.broadcast_to(np.asarray(twist, float), (n,))
        ctx.twisted, ctx.twist_cos, ctx.twist_sin = True, np.cos(tw), np.sin(tw)
    block = BLOCK if block is None else max(1, int(block))
    for_blocks(lambda a, b: _block(ctx, cl[a:b], t[a:b], out, a, b), n, block, threads)
    if not np.all(out.err <= 1e-9):
        raise AssertionError(f"M t0 != t (max error {np.nanmax(out.err):g})")
    reach = out.reachable
    if not reach.all():
        bad = ~reach
        out.d_safe = out.lengths.copy()  # the constraints keep the zero-pose lengths
        for arr in (out.R, out.p, out.lengths):
            arr[bad] = np.nan
    poses = Poses(out.R, out.p, out.lengths, reach, machine)
    lc = LegConstraints(
        lengths=out.d_safe,
        stroke_margin=out.stroke,
        base_angle=out.base_angle,
        platform_angle=out.platform_angle,
        capsule_clearance=out.capsule,
        eq34_signed=out.h,
        machine=machine,
    )
    return ProgramKinematics(poses, lc, out.rcond)


class _Context:
    """Per-machine constants, prepared once."""

    def __init__(self, m: Machine, tol: Tolerances, pairs: bool, conditioning: bool):
        self.m = m
        self.tol = tol
        self.pairs = pairs
        self.conditioning = conditioning
        a = np.asarray(m.platform_joints, float)
        self.a = a
        self.Bj = np.asarray(m.base_joints, float)
        self.B = [self.Bj[:, i].copy() for i in range(3)]
        self.bm = [np.asarray(m.base_mount_axes, float)[:, i].copy() for i in range(3)]
        self.pm = [np.asarray(m.platform_mount_axes, float)[:, i].copy() for i in range(3)]
        self.twisted = m.twist != 0.0
        self.cos_tw = math.cos(m.twist)
        self.sin_tw = math.sin(m.twist)
        self.twist_cos = self.twist_sin = None  # (N,) per step, when evaluate_program is given a twist
        self.p0 = np.asarray(m.platform_origin0, float)
        self.inv_L = 1.0 / m.characteristic_length


class _Outputs:
    """Preallocated result arrays; each block writes its own rows. Only what the records
    store: the joints, the legs, the cone margins, the segment distances and eq 34's
    test live in a block's temporaries (the records derive them, docs/decisions.md kinmem)."""

    def __init__(self, n: int, pairs: bool, conditioning: bool):
        e = np.empty
        self.R, self.p = e((n, 3, 3)), e((n, 3))
        self.lengths, self.stroke = e((n, 6)), e((n, 6))
        self.base_angle, self.platform_angle = e((n, 6)), e((n, 6))
        self.capsule = e((n, 15)) if pairs else np.full((n, 15), np.nan)
        self.h = e((n, 3))
        self.rcond = e(n) if conditioning else np.full(n, np.nan)
        self.reachable = e(n, bool)
        self.err = np.zeros(n)
        self.d_safe = self.lengths


def _block(c: _Context, cl: np.ndarray, t: np.ndarray, o: _Outputs, a: int, b: int) -> None:
    m, tol = c.m, c.tol
    tx, ty, tz = t[:, 0], t[:, 1], t[:, 2]
    reach = (1.0 + tz) > tol.antipodal
    o.reachable[a:b] = reach
    all_reach = bool(reach.all())
    if not all_reach:  # evaluate the unreachable rows at the zero pose
        tx, ty, tz = np.where(reach, tx, 0.0), np.where(reach, ty, 0.0), np.where(reach, tz, 1.0)
    # minimal rotation e_z -> t (rotations.minimal_rotation_from_z), then the twist: M Rz(twist)
    f = 1.0 / (1.0 + tz)
    m00 = 1.0 - tx * tx * f
    m01 = -tx * ty * f
    m11 = 1.0 - ty * ty * f
    m22 = 1.0 - (tx * tx + ty * ty) * f
    o.err[a:b] = np.abs(m22 - tz)  # M t0 = t (erratum (a)): column 2 is t by construction, its z must agree
    m10, m20, m21 = m01, -tx, -ty
    if c.twisted:
        cs, sn = (c.cos_tw, c.sin_tw) if c.twist_cos is None else (c.twist_cos[a:b], c.twist_sin[a:b])
        r00, r01 = cs * m00 + sn * m01, cs * m01 - sn * m00
        r10, r11 = cs * m10 + sn * m11, cs * m11 - sn * m10
        r20, r21 = cs * m20 + sn * m21, cs * m21 - sn * m20
    else:
        r00, r01, r10, r11, r20, r21 = m00, m01, m10, m11, m20, m21
    r02, r12, r22 = tx, ty, tz
    if not all_reach and c.twisted:  # the zero pose has R = I
        r00, r11 = np.where(reach, r00, 1.0), np.where(reach, r11, 1.0)
        r01, r10, r20, r21 = (np.where(reach, v, 0.0) for v in (r01, r10, r20, r21))
    R = o.R[a:b]
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = r00, r01, r02
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = r10, r11, r12
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = r20, r21, r22
    ell = m.ell
    px = cl[:, 0] + ell * r02
    py = cl[:, 1] + ell * r12
    pz = cl[:, 2] + ell * r22
    if not all_reach:
        px, py, pz = np.where(reach, px, c.p0[0]), np.where(reach, py, c.p0[1]), np.where(reach, pz, c.p0[2])
    P = o.p[a:b]
    P[:, 0], P[:, 1], P[:, 2] = px, py, pz
    # R a_j (n, 6): the formula Poses derives its joints and legs with
    col = lambda v: v[:, None]  # noqa: E731
    ux, uy, uz = rotated_platform_joints(c.a, ((r00, r01, r02), (r10, r11, r12), (r20, r21, r22)))
    qx = (ux + col(px)) - c.B[0]
    qy = (uy + col(py)) - c.B[1]
    qz = (uz + col(pz)) - c.B[2]
    # the constraint kernel (constraints.leg_margins): strokes (22), cones (25-32) with the
    # base mount axes fixed and the platform mount axes turned by R
    px_, py_, pz_ = c.pm
    cx = col(r00) * px_ + col(r01) * py_ + col(r02) * pz_
    cy = col(r10) * px_ + col(r11) * py_ + col(r12) * pz_
    cz = col(r20) * px_ + col(r21) * py_ + col(r22) * pz_
    rows = (o.lengths[a:b], o.stroke[a:b], o.base_angle[a:b], o.platform_angle[a:b], None, None)
    k = leg_margins(m, (qx, qy, qz), (cx, cy, cz), c.bm, out=rows)
    sx, sy, sz = k.s
    # eq 34 as printed (constraints.eq34_components)
    o.h[a:b] = eq34_components(m, sx, sy, sz, tol)
    if c.pairs:
        np.subtract(leg_pair_distances_components(c.Bj, qx, qy, qz), m.leg_diameter, out=o.capsule[a:b])
    if c.conditioning:
        o.rcond[a:b] = _rcond_block(c, ux, uy, uz, sx, sy, sz)
        if not all_reach:
            o.rcond[a:b][~reach] = 0.0


def _rcond_block(c: _Context, ux, uy, uz, sx, sy, sz) -> np.ndarray:
    """sigma_min / sigma_max of the scaled leg Jacobian ``[s_j, (R a_j x s_j) / L]`` (rows j),
    built from the components and passed to :func:`~psk_verify.kinematics.hexapod.jacobian_rcond`."""
    il = c.inv_L
    J = np.empty(sx.shape + (6,))
    J[:, :, 0], J[:, :, 1], J[:, :, 2] = sx, sy, sz
    J[:, :, 3] = (uy * sz - uz * sy) * il
    J[:, :, 4] = (uz * sx - ux * sz) * il
    J[:, :, 5] = (ux * sy - uy * sx) * il
    return jacobian_rcond(J)
