"""The accuracy budget (issue 16): the worst-case tool error from independent leg and table errors.

A leg-length error ``delta_d`` (6,) moves the platform by the solution ``delta_x =
(delta_p, delta_w)`` of ``J delta_x = delta_d`` (``J``: the leg Jacobian,
:func:`~psk_verify.kinematics.hexapod.leg_jacobian` unscaled, reference the platform
origin p), and the ball centre CL = p - ell t by ``delta_CL = delta_p + ell t x
delta_w = G delta_x``, ``G = [I, ell [t]x]``. So ``delta_CL = K delta_d``, ``K = G
J^-1`` (3 x 6). With every leg wrong by at most ``e_leg`` independently (a box, not a
ball: each leg's own scale), the largest error along a unit direction u is attained
at a vertex of the box, ``delta_d = e_leg sign(u^T K)``, and is ``e_leg sum_j |u^T
K_j|`` (first order: the exact map exceeds it by a second-order term, measured at most
0.044 e_leg^2 per mm on the paper machine -- 4e-8 mm at e_leg = 1 um, 3e-5 of the
bound; tests/test_accuracy.py). Each table axis wrong by at most ``e_table`` moves the
part by that much independently, which adds ``e_table sum_i |u_i|``.

Reported per step along x, y, z of H0 (= P) and along ``n``: the design surface's
outward normal at the contact point (raster toolpaths), or the tool axis when the
toolpath has no normals (CL files) -- the direction in which an error gouges. On the
paper machine at the zero pose every leg has the same vertical component
``s_z = 577.861 / 600`` and the machine's symmetry makes every ``K_zj`` equal, so
``error_z = e_leg / s_z = 1.0383 e_leg`` (hand value; tests/test_accuracy.py).

Numpy only; takes the machine record, poses and the :class:`AccuracySpec` record.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .hexapod import Machine, jacobian_rcond, leg_jacobian
from ..tolerances import Tolerances

__all__ = ["AccuracySpec", "ToolErrors", "error_gains", "tool_error_bounds", "BLOCK"]

BLOCK = 65536  # rows of 6x6 solves at a time: memory stays bounded for any N


@dataclass(frozen=True)
class AccuracySpec:
    """``[accuracy]``: the largest error of each leg length and of each table axis (mm, >= 0)."""

    leg_error_mm: float = 0.0
    table_error_mm: float = 0.0


@dataclass(frozen=True)
class ToolErrors:
    """Worst-case tool error per step (mm); NaN where the Jacobian is singular (the error is unbounded)."""

    xyz: np.ndarray  # (N, 3) along x, y, z
    n: np.ndarray  # (N,) along the direction given (surface normal or tool axis)
    spec: AccuracySpec
    direction: str  # "surface normal" or "tool axis"


def error_gains(machine: Machine, R: np.ndarray, legs: np.ndarray, tol: Tolerances,
                rcond: np.ndarray | None = None) -> np.ndarray:
    """``K = G J^-1`` (N, 3, 6): the CL displacement per unit leg-length error, NaN rows where J is singular.

    ``R`` (N, 3, 3) platform rotations, ``legs`` (N, 6, 3) ``A_j - B_j`` (H0). Singular:
    the scaled Jacobian's reciprocal condition below ``tol.rank_rcond`` (rank deficient,
    as the conditioning check reports it; ``rcond`` (N,) when already computed, e.g. the
    pipeline's): a solve there returns rounding noise, not a gain."""
    R = np.asarray(R, float)
    legs = np.asarray(legs, float)
    n = len(R)
    out = np.full((n, 3, 6), np.nan)
    for a in range(0, n, BLOCK):
        b = min(a + BLOCK, n)
        J = leg_jacobian(machine, R[a:b], legs[a:b], scaled=False)  # (k, 6, 6)
        t = R[a:b, :, 2]
        G = np.zeros((b - a, 3, 6))
        G[:, :, :3] = np.eye(3)
        lt = machine.ell * t
        # ell [t]x: the skew matrix of ell t
        G[:, 0, 4], G[:, 0, 5] = -lt[:, 2], lt[:, 1]
        G[:, 1, 3], G[:, 1, 5] = lt[:, 2], -lt[:, 0]
        G[:, 2, 3], G[:, 2, 4] = -lt[:, 1], lt[:, 0]
        ok = np.isfinite(J).all(axis=(1, 2))
        if rcond is None:
            ok[ok] = jacobian_rcond(leg_jacobian(machine, R[a:b][ok], legs[a:b][ok])) >= tol.rank_rcond
        else:
            ok &= np.asarray(rcond[a:b], float) >= tol.rank_rcond
        JT = np.where(ok[:, None, None], np.swapaxes(J, 1, 2), np.eye(6))
        GT = np.swapaxes(G, 1, 2)
        try:
            KT = np.linalg.solve(JT, GT)  # K^T = J^-T G^T
        except np.linalg.LinAlgError:  # one singular row: solve them one by one
            KT = np.full((b - a, 6, 3), np.nan)
            for i in range(b - a):
                try:
                    KT[i] = np.linalg.solve(JT[i], GT[i])
                except np.linalg.LinAlgError:
                    ok[i] = False
        K = np.swapaxes(KT, 1, 2)
        out[a:b] = np.where(ok[:, None, None], K, np.nan)
    return out


def tool_error_bounds(machine: Machine, R: np.ndarray, legs, directions: np.ndarray, spec: AccuracySpec,
                      tol: Tolerances, direction: str = "surface normal", rcond: np.ndarray | None = None) -> ToolErrors:
    """Worst-case tool error at each pose (see the module docstring): along x, y, z and
    along ``directions`` (N, 3) unit vectors. ``rcond``: the poses' scaled-Jacobian
    reciprocal conditions if known (:func:`error_gains`). ``legs``: (N, 6, 3), or a
    function of a slice giving those rows (``Poses.legs_at``: only a block of legs is
    computed at a time)."""
    rows = legs if callable(legs) else (lambda sl: legs[sl])
    u = np.asarray(directions, float)
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    xyz = np.full((len(u), 3), np.nan)
    en = np.full(len(u), np.nan)
    for a in range(0, len(u), BLOCK):
        b = min(a + BLOCK, len(u))
        K = error_gains(machine, R[a:b], rows(slice(a, b)), tol, None if rcond is None else rcond[a:b])
        xyz[a:b] = spec.leg_error_mm * np.abs(K).sum(axis=2) + spec.table_error_mm
        nk = np.einsum("ki,kij->kj", u[a:b], K)
        en[a:b] = spec.leg_error_mm * np.abs(nk).sum(axis=1) + spec.table_error_mm * np.abs(u[a:b]).sum(axis=1)
    return ToolErrors(xyz=xyz, n=en, spec=spec, direction=direction)
