"""The hexapod: machine geometry, zero pose, inverse and forward kinematics.

Everything is vectorized over steps: ``N`` poses are ``(N, 3, 3)`` rotations and
``(N, 3)`` positions; six legs are a ``(6, 3)`` or ``(N, 6, 3)`` array.

The paper's construction (eqs 15-20) rotates the tool axis about ``k_i`` through
CL0 and then translates CL0 to CL_i. Its end result is the pose
``R_i = M(t_i)`` (the minimal rotation taking ``t0 = e_z`` to ``t_i``, zero twist)
with CL at ``CL_i``, so that

    A_j,i = CL_i + M_i (A_j^HD + ell e_z)          (eqs 17-20, corrected)
    d_j,i = |A_j,i - B_j|                           (eq 14)

The printed formulas are kept, literally, as ``paper_*`` functions so that the
tests can show where they go wrong (SPEC sec. 4, errata (a)-(e)):

(a) eq 15 ``k = t x t0`` with the printed Rodrigues matrix turns ``t0`` *away*
    from ``t`` (``paper_rotation``); the right axis is ``t0 x t``.
(b) eqs 17-18 apply M to ``ell_dc = ell t_i``, which is already rotated; the
    right term is ``M (ell t0) = ell t_i`` (``paper_eq18_platform_joints``).
(c) eq 21 ``d = d_h + d_v`` adds two lengths; the exact length is eq 20 put
    into eq 14 (``paper_eq21_leg_lengths`` shows the literal sum).
(d) ``alpha = 0`` leaves k undefined: M = I; ``t = -t0`` has no unique minimal
    rotation: such steps are refused (``unreachable``).
(e) eq 16 / Table 1 ``dalpha = alpha_{i+1} - alpha_i`` is a scalar that does not
    take one axis to the next, and composing incremental rotations drifts in
    twist (``paper_incremental_angles``, ``compose_incremental_rotations``);
    ``M_i`` is computed from ``t0`` at every step.
"""
from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from ..parallel import for_blocks
from ..geometry.rotations import (
    E_Z,
    axis_angle,
    minimal_rotation_from_z,
    rodrigues,
    rotation_angle,
    unit_axes,
)
from ..tolerances import Tolerances

__all__ = [
    "MachineError",
    "Machine",
    "build_machine",
    "joints_on_circle",
    "Poses",
    "POSE_BLOCK",
    "rotated_platform_joints",
    "platform_rotation",
    "inverse_kinematics",
    "leg_jacobian",
    "jacobian_rcond",
    "ForwardSolutions",
    "FK_REASONS",
    "forward_kinematics",
    "AssemblyCheck",
    "commanded_assembly",
    "paper_rotation_axis",
    "paper_rotation",
    "paper_eq18_platform_joints",
    "paper_eq21_leg_lengths",
    "paper_incremental_angles",
    "compose_incremental_rotations",
]


class MachineError(ValueError):
    """The machine geometry is unusable; ``key`` names the case key at fault."""

    def __init__(self, key: str, message: str):
        self.key = key
        self.message = message
        super().__init__(message)


def joints_on_circle(radius: float, angles_deg, z: float = 0.0) -> np.ndarray:
    """Joint centres on a circle: ``(r cos a, r sin a, z)`` for each angle, (6, 3)."""
    a = np.radians(np.asarray(angles_deg, float))
    return np.stack([radius * np.cos(a), radius * np.sin(a), np.full_like(a, z)], axis=-1)


@dataclass(frozen=True)
class Machine:
    """Hexapod geometry, in the frames named (see the package docstring).

    Angles in radians. ``cl0`` and ``platform_origin0`` are the zero pose
    (eqs 9-10): every leg at ``(dmin + dmax) / 2``, platform parallel to the
    base, CL0 under ``S_RB``.
    """

    base_joints: np.ndarray  # (6, 3) B_j in H0
    platform_joints: np.ndarray  # (6, 3) A_j^HD in the platform frame
    base_origin: np.ndarray  # (3,) S_RB in H0
    ell: float  # joint plane -> CL along the tool axis
    stroke: tuple[float, float]  # (dmin, dmax), eq 22
    leg_diameter: float  # D_c, eqs 33-34
    base_cone: float  # gamma_CDmax, half-angle, rad (eqs 23, 28)
    platform_cone: float  # gamma_DDmax, half-angle, rad (eqs 24, 32)
    base_mount_axes: np.ndarray  # (6, 3) s_cj in H0 (unit)
    platform_mount_axes: np.ndarray  # (6, 3) s_cj^DD in HD (unit)
    cl0: np.ndarray  # (3,) CL0 in H0
    platform_origin0: np.ndarray  # (3,) p at the zero pose
    twist: float = 0.0  # constant twist about the tool axis, rad (0 = the paper's choice)
    characteristic_length: float = 1.0  # mm; scales the Jacobian's rotation columns
    horizontal_offset: float = 0.0  # |A_j - B_j|_xy at the zero pose (all legs)

    @property
    def home_length(self) -> float:
        """d_j0 = (dmin + dmax) / 2 (eq 9)."""
        return 0.5 * (self.stroke[0] + self.stroke[1])


def build_machine(
    base_joints_in_base: np.ndarray,
    platform_joints: np.ndarray,
    base_origin: np.ndarray,
    ell: float,
    stroke: tuple[float, float],
    leg_diameter: float,
    base_cone: float,
    platform_cone: float,
    base_mount_axes: np.ndarray | None = None,
    platform_mount_axes: np.ndarray | None = None,
    twist: float = 0.0,
    *,
    tol: Tolerances,
) -> Machine:
    """Build and check a machine; raise :class:`MachineError` naming the key at fault.

    The zero pose (eqs 9, 9b, 10) needs one horizontal offset ``|A_j - B_j|_xy``
    shared by all legs (for joints in their planes); a machine that lacks it is
    refused, not averaged. Joints that coincide are refused. Mounting axes
    default to the zero-pose leg directions (SPEC sec. 5: Figures 5-6 are missing).
    """
    B = np.asarray(base_joints_in_base, float) + np.asarray(base_origin, float)
    a = np.asarray(platform_joints, float)
    origin = np.asarray(base_origin, float)
    dmin, dmax = float(stroke[0]), float(stroke[1])
    if not dmin < dmax:
        raise MachineError("machine.hexapod.stroke", f"expected [min, max] with min < max, got [{dmin}, {dmax}]")
    for name, pts in (("base", B), ("platform", a)):
        d = np.linalg.norm(pts[:, None, :] - pts[None, :, :], axis=-1)
        iu = np.triu_indices(6, 1)
        bad = np.nonzero(d[iu] < tol.coincident_mm)[0]
        if bad.size:
            j, k = iu[0][bad[0]] + 1, iu[1][bad[0]] + 1
            raise MachineError(
                f"machine.hexapod.{name}_joints",
                f"{name} joints {j} and {k} coincide (a leg pair shares one joint): refused",
            )
    d0 = 0.5 * (dmin + dmax)
    # zero pose: platform origin at (x_RB, y_RB, z_A), platform parallel to the base
    horiz = np.linalg.norm(origin[None, :2] + a[:, :2] - B[:, :2], axis=-1)
    if np.ptp(horiz) > tol.horizontal_offset_mm:
        listing = ", ".join(f"{h:.3f}" for h in horiz)
        raise MachineError(
            "machine.hexapod",
            f"legs do not share one horizontal offset |A_j - B_j|_xy at the zero pose ({listing} mm): "
            "the paper's zero pose (eqs 9-10) is undefined",
        )
    if np.any(horiz >= d0):
        raise MachineError(
            "machine.hexapod.stroke",
            f"home leg length {d0:.3f} mm is not longer than the horizontal offset {horiz.max():.3f} mm",
        )
    zA = B[:, 2] - a[:, 2] - np.sqrt(d0 * d0 - horiz * horiz)  # eq 10, one value per leg
    if np.ptp(zA) > tol.horizontal_offset_mm:
        raise MachineError("machine.hexapod", "legs give different zero-pose platform heights (joint heights differ)")
    p0 = np.array([origin[0], origin[1], zA.mean()])
    cl0 = p0 - ell * E_Z
    A0 = p0 + a
    s0 = (A0 - B) / np.linalg.norm(A0 - B, axis=-1, keepdims=True)
    bm = s0.copy() if base_mount_axes is None else _unit_rows(base_mount_axes, "machine.hexapod.base_mount_axes")
    pm = s0.copy() if platform_mount_axes is None else _unit_rows(platform_mount_axes, "machine.hexapod.platform_mount_axes")
    char = float(np.mean(np.linalg.norm(a[:, :2], axis=-1)))
    return Machine(
        base_joints=B,
        platform_joints=a,
        base_origin=origin,
        ell=float(ell),
        stroke=(dmin, dmax),
        leg_diameter=float(leg_diameter),
        base_cone=float(base_cone),
        platform_cone=float(platform_cone),
        base_mount_axes=bm,
        platform_mount_axes=pm,
        cl0=cl0,
        platform_origin0=p0,
        twist=float(twist),
        characteristic_length=char if char > 0 else 1.0,
        horizontal_offset=float(horiz.mean()),
    )


def _unit_rows(v, key: str) -> np.ndarray:
    """Mounting axes as unit rows: any finite non-zero vector names a direction.

    Each row is divided by its largest component magnitude *before* the norm, so that
    the norm neither overflows (components of 1e308 made it inf, the axis (0, 0, 0),
    and a cone check read 0 deg: a wrong PASS, issue 18) nor underflows. A row whose
    largest component is zero or subnormal (below 2.2e-308, too few bits to carry a
    direction) is refused.
    """
    v = np.asarray(v, float)
    if not np.all(np.isfinite(v)):
        raise MachineError(key, "mounting axes must be finite vectors")
    big = np.max(np.abs(v), axis=-1, keepdims=True)
    bad = ~(big >= np.finfo(float).tiny)
    if np.any(bad):
        row = int(np.nonzero(bad.ravel())[0][0])
        raise MachineError(key, f"mounting axes must be non-zero vectors (row {row}: largest component "
                                f"{float(big.ravel()[row]):g}, need at least {np.finfo(float).tiny:g})")
    s = v / big
    u = s / np.linalg.norm(s, axis=-1, keepdims=True)
    assert np.all(np.isfinite(u)) and np.allclose(np.linalg.norm(u, axis=-1), 1.0, rtol=0, atol=1e-12)
    return u


# --------------------------------------------------------------------------- IK
POSE_BLOCK = 8192
"""Rows of :class:`Poses`' derived joint arrays computed at a time (their temporaries
stay a few MB for any N)."""


def rotated_platform_joints(a: np.ndarray, r) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``R a_j`` as three (n, 6) component arrays, from the platform joints ``a`` (6, 3) (HD)
    and the rotation's entries ``r[i][k]`` (each (n,)).

    The one formula of the platform joints: the fused evaluation
    (:func:`psk_verify.kinematics.program.evaluate_program`) and :class:`Poses`' derived
    ``platform_joints`` / ``legs`` both call it, so they agree to the bit. The third
    column of ``a`` enters only when some joint is off the plane z = 0.
    """
    a = np.asarray(a, float)
    ax, ay, az = a[:, 0], a[:, 1], a[:, 2]
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = r
    ux = r00[:, None] * ax + r01[:, None] * ay
    uy = r10[:, None] * ax + r11[:, None] * ay
    uz = r20[:, None] * ax + r21[:, None] * ay
    if np.any(az != 0.0):
        ux += r02[:, None] * az
        uy += r12[:, None] * az
        uz += r22[:, None] * az
    return ux, uy, uz


@dataclass(frozen=True)
class Poses:
    """N platform poses and their legs (H0).

    The platform joints ``A_j = p + R a_j`` and the legs ``A_j - B_j`` ((N, 6, 3) each,
    288 bytes per step) are not stored: they are computed on access from the rotation,
    the origin and the machine's joints, by :func:`rotated_platform_joints` in blocks of
    :data:`POSE_BLOCK` rows, bit for bit what the fused evaluation computed (NaN rows
    where there is no pose). Each access computes them again: a caller that needs a
    few rows asks for those (:meth:`platform_joints_at`, :meth:`legs_at`).
    """

    platform2machine: np.ndarray  # (N, 3, 3) R
    platform_origin: np.ndarray  # (N, 3) p
    lengths: np.ndarray  # (N, 6) d_j
    reachable: np.ndarray  # (N,) bool; False where t = -t0 (no pose: NaN rows)
    machine: Machine = field(repr=False)  # whose joints the derived arrays use

    @property
    def platform_joints(self) -> np.ndarray:
        """(N, 6, 3) A_j in H0 (computed on access)."""
        return self._joints(slice(None), False)

    @property
    def legs(self) -> np.ndarray:
        """(N, 6, 3) A_j - B_j in H0 (computed on access)."""
        return self._joints(slice(None), True)

    def platform_joints_at(self, rows) -> np.ndarray:
        """``platform_joints[rows]`` (a slice or an index array) without computing the other rows."""
        return self._joints(rows, False)

    def legs_at(self, rows) -> np.ndarray:
        """``legs[rows]`` (a slice or an index array) without computing the other rows."""
        return self._joints(rows, True)

    def _joints(self, rows, legs: bool) -> np.ndarray:
        R = self.platform2machine[rows]
        p = self.platform_origin[rows]
        a = self.machine.platform_joints
        B = np.asarray(self.machine.base_joints, float)
        n = len(R)
        out = np.empty((n, len(a), 3))
        for s in range(0, n, POSE_BLOCK):
            e = min(s + POSE_BLOCK, n)
            Rb, pb = R[s:e], p[s:e]
            u = rotated_platform_joints(a, [[Rb[:, i, k] for k in range(3)] for i in range(3)])
            for c in range(3):
                A = u[c] + pb[:, c][:, None]
                out[s:e, :, c] = A - B[:, c] if legs else A
        return out


def platform_rotation(axis: np.ndarray, twist: float | np.ndarray = 0.0, *, tol: Tolerances) -> tuple[np.ndarray, np.ndarray]:
    """``M = R(t, twist) M_min(t)`` for unit axes (N, 3); returns (M (N,3,3), reachable (N,)).

    The axes are first scaled to unit length (:func:`~psk_verify.geometry.rotations.unit_axes`:
    within ``tol.unit_axis``, else ValueError), so that both the minimal rotation
    and the twist's Rodrigues matrix about t are rotations. ``t = -t0``
    (``1 + t_z <= tol.antipodal``) has no unique minimal rotation: those rows
    are NaN and ``reachable`` is False (erratum (d)); so are non-finite rows.
    Asserts ``M t0 = t`` on every reachable row (erratum (a)).
    """
    t = unit_axes(axis, tol.unit_axis, finite_only=True)
    reachable = (1.0 + t[..., 2]) > tol.antipodal
    tt = np.where(reachable[..., None], t, E_Z)
    M = minimal_rotation_from_z(tt)
    tw = np.asarray(twist, float)
    if np.any(tw != 0.0):
        M = rodrigues(tt, np.broadcast_to(tw, tt.shape[:-1])) @ M
    err = np.abs(M[..., :, 2] - tt).max() if M.size else 0.0
    assert err < 1e-9, f"M t0 != t (max error {err:g})"
    M = np.where(reachable[..., None, None], M, np.nan)
    return M, reachable


def inverse_kinematics(machine: Machine, cl: np.ndarray, axis: np.ndarray, tol: Tolerances) -> Poses:
    """Leg lengths for tool poses (CL in H0 (N,3), unit tool axis t (N,3)).

    ``A_j = CL + M (A_j^HD + ell e_z)``, ``d_j = |A_j - B_j|`` (eqs 14, 17-20 corrected).
    Axes within ``tol.unit_axis`` of unit length are normalised (:func:`platform_rotation`).
    """
    cl = np.asarray(cl, float).reshape(-1, 3)
    R, reachable = platform_rotation(np.asarray(axis, float).reshape(-1, 3), machine.twist, tol=tol)
    p = cl + machine.ell * R[:, :, 2]
    A = p[:, None, :] + machine.platform_joints @ np.swapaxes(R, 1, 2)
    legs = A - machine.base_joints
    lengths = np.sqrt(np.einsum("nij,nij->ni", legs, legs))  # the plain form; the record derives A and legs itself
    return Poses(R, p, lengths, reachable, machine)


def leg_jacobian(machine: Machine, R: np.ndarray, legs: np.ndarray, *, scaled: bool = True) -> np.ndarray:
    """Leg-length Jacobian (N, 6, 6): ``d(d_j) = s_j . dp + ((R a_j) x s_j) . dw``.

    Columns: platform-origin velocity (mm) then angular velocity. With
    ``scaled`` the rotation columns are divided by ``machine.characteristic_length``
    (the mean platform joint radius, mm) so that all columns are mm per mm and a
    condition number means something (SPEC sec. 4). Reference point: the platform
    origin (centre of the joint plane).
    """
    s = legs / np.linalg.norm(legs, axis=-1, keepdims=True)
    r = machine.platform_joints @ np.swapaxes(R, -1, -2)  # (N, 6, 3) R a_j
    m = np.cross(r, s)
    if scaled:
        m = m / machine.characteristic_length
    return np.concatenate([s, m], axis=-1)


def jacobian_rcond(J: np.ndarray) -> np.ndarray:
    """Reciprocal condition number sigma_min / sigma_max in [0, 1], (N,). 0 = rank deficient.

    Reported instead of the condition number so that a rank-deficient pose is a
    finite 0, never inf, in every output. Computed from the eigenvalues of
    ``J^T J`` (about twice as fast as a batched SVD); where that estimate falls
    below 1e-6 (it loses digits as rcond^2 approaches machine precision) the
    value is recomputed by SVD, so small values are exact too.
    """
    J = np.asarray(J, float)
    if J.shape[0] == 0:
        return np.zeros(0)
    ev = np.linalg.eigvalsh(np.matmul(np.swapaxes(J, -1, -2), J))
    top = ev[..., -1]
    rc = np.sqrt(np.clip(ev[..., 0], 0.0, None) / np.where(top > 0, top, 1.0))
    rc = np.where(top > 0, rc, 0.0)
    low = np.nonzero(rc < 1e-6)[0]
    if low.size:
        sv = np.linalg.svd(J[low], compute_uv=False)
        rc[low] = np.where(sv[:, 0] > 0, sv[:, -1] / np.where(sv[:, 0] > 0, sv[:, 0], 1.0), 0.0)
    return rc


# --------------------------------------------------------------------------- FK
@dataclass(frozen=True)
class ForwardSolutions:
    """Forward kinematics of N leg-length sets; how each solve ended.

    ``reason`` is "" on success, else one of "diverged", "max_iterations",
    "singular" (Jacobian rank deficient at an iterate), "mirror" (the solution
    is not below the base with the tool pointing down: the other assembly mode).
    It is kept as ``reason_code``, an index into :data:`FK_REASONS` (1 byte a step
    instead of a 64-byte string) and spelt out on access.
    Poses of failed solves are NaN.
    """

    platform2machine: np.ndarray  # (N, 3, 3)
    platform_origin: np.ndarray  # (N, 3)
    converged: np.ndarray  # (N,) bool
    iterations: np.ndarray  # (N,) int32
    residual_mm: np.ndarray  # (N,) max |d_j(pose) - d_j|
    reason_code: np.ndarray  # (N,) int8 index into FK_REASONS

    @property
    def reason(self) -> np.ndarray:
        """(N,) str: how each solve ended, "" on success (:data:`FK_REASONS`)."""
        return _FK_REASON_NAMES[self.reason_code]


FK_REASONS = ("", "diverged", "max_iterations", "singular", "mirror")
"""How a forward-kinematics solve ends: ``ForwardSolutions.reason_code`` indexes this."""
_FK_REASON_NAMES = np.array(FK_REASONS)
_DIVERGED, _MAX_ITERATIONS, _SINGULAR, _MIRROR = (FK_REASONS.index(r) for r in FK_REASONS[1:])


def forward_kinematics(
    machine: Machine,
    lengths: np.ndarray,
    seed_R: np.ndarray,
    seed_p: np.ndarray,
    tol: Tolerances,
    *,
    threads: int | None = None,
    block: int | None = None,
    mirror_check: bool = True,
) -> ForwardSolutions:
    """Newton on the six leg lengths, batched, with a correct rotation update.

    Each iterate solves ``J [dp; dw] = -(d(pose) - d)`` with the unscaled leg
    Jacobian and updates ``p += dp``, ``R = exp([dw]x) R`` (a rotation-vector
    update on SO(3): quadratic convergence at any tilt, unlike roll/pitch/yaw
    rate updates). Steps are capped (|dp| <= dmax/4, |dw| <= 0.5 rad) far from the
    solution. A solve diverges when its residual exceeds the stroke's span or
    keeps growing. The converged pose must have the platform below the base and
    the tool axis pointing down-to-up (t_z > 0), else it is the mirror mode;
    ``mirror_check=False`` drops that test, for solves whose assembly is judged
    against a known pose instead (:func:`commanded_assembly`).

    Solved in blocks of :data:`FK_BLOCK` poses on ``threads`` threads (default:
    every core, :mod:`psk_verify.parallel`); every solve is independent, so
    neither changes a value.
    """
    block = FK_BLOCK if block is None else max(1, int(block))
    L = np.asarray(lengths, float).reshape(-1, 6)
    n = len(L)
    sR = np.asarray(seed_R, float).reshape(-1, 3, 3)
    sp = np.asarray(seed_p, float).reshape(-1, 3)
    if n <= block:
        return _forward_block(machine, L, sR, sp, tol, mirror_check)
    out = ForwardSolutions(np.empty((n, 3, 3)), np.empty((n, 3)), np.empty(n, bool), np.empty(n, np.int32),
                           np.empty(n), np.empty(n, np.int8))

    def run(a: int, b: int) -> None:
        part = _forward_block(machine, L[a:b], sR[a:b], sp[a:b], tol, mirror_check)
        for f in fields(ForwardSolutions):
            getattr(out, f.name)[a:b] = getattr(part, f.name)

    for_blocks(run, n, block, threads)
    return out


FK_BLOCK = 4096
"""Poses solved at a time (memory bounded, cache-sized; the blocks run on both
cores). Every solve is independent, so the blocking changes no value."""


def _forward_block(machine, L, seed_R, seed_p, tol, mirror_check=True) -> ForwardSolutions:
    n = len(L)
    R = np.array(seed_R, float).reshape(n, 3, 3)
    p = np.array(seed_p, float).reshape(n, 3)
    B = machine.base_joints
    a = machine.platform_joints
    dmin, dmax = machine.stroke
    span = dmax - dmin
    converged = np.zeros(n, bool)
    failed = np.zeros(n, bool)
    reason = np.zeros(n, np.int8)
    iters = np.zeros(n, np.int32)
    resid = np.full(n, np.inf)
    active = np.isfinite(L).all(axis=1) & np.isfinite(R).all(axis=(1, 2)) & np.isfinite(p).all(axis=1)
    failed[~active] = True
    reason[~active] = _DIVERGED
    prev = np.full(n, np.inf)
    for it in range(tol.fk_max_iterations + 1):
        idx = np.nonzero(active)[0]
        if idx.size == 0:
            break
        Ri, pi = R[idx], p[idx]
        legs = pi[:, None, :] + a @ np.swapaxes(Ri, 1, 2) - B
        d = np.sqrt(np.einsum("nij,nij->ni", legs, legs))
        f = d - L[idx]
        r = np.abs(f).max(axis=1)
        resid[idx] = r
        done = r <= tol.fk_residual_mm
        bad = ~np.isfinite(r) | (r > span) | ((it >= 8) & (r > 0.5 * prev[idx]) & (r > 1e3 * tol.fk_residual_mm))
        bad &= ~done
        prev[idx] = r
        converged[idx[done]] = True
        failed[idx[bad]] = True
        reason[idx[bad]] = _DIVERGED
        iters[idx] = it
        go = ~(done | bad)
        if it == tol.fk_max_iterations:
            failed[idx[go]] = True
            reason[idx[go]] = _MAX_ITERATIONS
            go[:] = False
        active[idx[~go]] = False
        idx = idx[go]
        if idx.size == 0:
            break
        J = leg_jacobian(machine, Ri[go], legs[go], scaled=False)
        rhs = -f[go]
        delta, ok = _solve6(J, rhs)
        sing = ~ok
        failed[idx[sing]] = True
        reason[idx[sing]] = _SINGULAR
        active[idx[sing]] = False
        idx, delta = idx[ok], delta[ok]
        dp, dw = delta[:, :3], delta[:, 3:]
        npn = np.linalg.norm(dp, axis=1, keepdims=True)
        dp = dp * np.minimum(1.0, (0.25 * dmax) / np.maximum(npn, 1e-300))
        nw = np.linalg.norm(dw, axis=1, keepdims=True)
        dw = dw * np.minimum(1.0, 0.5 / np.maximum(nw, 1e-300))
        p[idx] = p[idx] + dp
        R[idx] = axis_angle(dw) @ R[idx]
    # assembly mode: platform below the base, tool axis with t_z > 0
    t = R[:, :, 2]
    below = p[:, 2] < B[:, 2].min()
    mirror = converged & ~(below & (t[:, 2] > 0)) if mirror_check else np.zeros(n, bool)
    converged &= ~mirror
    reason[mirror] = _MIRROR
    fail = ~converged
    R[fail] = np.nan
    p[fail] = np.nan
    resid = np.where(np.isfinite(resid), resid, np.nan)
    return ForwardSolutions(R, p, converged, iters, resid, reason)


@dataclass(frozen=True)
class AssemblyCheck:
    """Forward kinematics of written leg lengths, compared with the commanded poses.

    ``fk`` is the solve (seeded from the commanded pose); the errors are those of
    the recovered pose against the commanded one, 0 on rows without a commanded
    pose and NaN where the solve failed (no recovered pose to compare).
    ``branch`` is True on a row with a commanded pose whose lengths do not
    reproduce it: the solve failed, or CL or a platform joint lies farther than
    ``tol.fk_branch_mm`` from its commanded position (reason code ``fk_branch``).
    """

    fk: ForwardSolutions
    position_error_mm: np.ndarray  # (N,) |CL_fk - CL_cmd|
    angle_error: np.ndarray  # (N,) rotation angle of R_fk^T R_cmd, rad
    pose_error_mm: np.ndarray  # (N,) max(|CL_fk - CL_cmd|, max_j |A_j,fk - A_j,cmd|)
    branch: np.ndarray  # (N,) bool


def commanded_assembly(
    machine: Machine,
    lengths: np.ndarray,
    R_cmd: np.ndarray,
    p_cmd: np.ndarray,
    tol: Tolerances,
    *,
    threads: int | None = None,
) -> AssemblyCheck:
    """The pose the machine takes for the written ``lengths`` (N, 6), checked against the commanded one.

    Why the seed is the commanded pose. A Gough-Stewart platform has up to 40
    assemblies for one set of leg lengths; the machine takes the one that is
    *continuous with its motion*: the legs move continuously and the platform
    follows them, and two assemblies meet only where the leg Jacobian is
    singular, so the platform can change assembly only by passing through a
    singular configuration. The program is computed by inverse kinematics from
    commanded poses; between steps the controller runs the commanded motion
    (``"pose"`` interpolation: IK along the Cartesian path, so the legs follow
    the commanded poses), and a commanded motion that passes no singularity
    keeps the platform on the commanded assembly. So the pose the machine takes
    at a step is the solution of the written lengths *continuous with the
    commanded pose*, and Newton started at the commanded pose finds exactly that
    one (it is the nearest solution; with a non-singular Jacobian Newton
    converges to it quadratically from the written lengths' rounding error).

    Not the *previous* step's pose (genhexkins's seed): that follows Newton's
    basin of attraction, not continuity, and after a far or infeasible step it can
    converge to another assembly of the same lengths, a pose the machine is not
    commanded to take (issue 19 item 3; measured in docs/decisions.md). The previous
    pose is not needed: IK is known.

    The check. The recovered pose must put CL and every platform joint within
    ``tol.fk_branch_mm`` of their commanded positions. It fails (``branch``)
    where the written lengths do not pin the commanded pose: near a singular
    configuration, where rounding the lengths to the program's precision moves
    the solution far or Newton finds no solution nearby, i.e. exactly where a
    real machine may switch assembly; or where the lengths are not those of the
    commanded pose at all. Rows without a commanded pose (NaN ``R_cmd``,
    ``p_cmd`` or ``lengths``: ``unreachable``) are neither solved nor flagged.
    The assembly is judged by this comparison, not by
    :func:`forward_kinematics`'s mirror test (platform below the base, t_z > 0):
    a commanded pose with a horizontal or downward tool (an infeasible step of
    a steep raster) is reproduced exactly and is not a branch change.
    """
    L = np.asarray(lengths, float).reshape(-1, 6)
    Rc = np.asarray(R_cmd, float).reshape(-1, 3, 3)
    pc = np.asarray(p_cmd, float).reshape(-1, 3)
    has = np.isfinite(L).all(axis=1) & np.isfinite(Rc).all(axis=(1, 2)) & np.isfinite(pc).all(axis=1)
    fk = forward_kinematics(machine, np.where(has[:, None], L, np.nan), Rc, pc, tol, threads=threads, mirror_check=False)
    n = len(L)
    pos, ang, pose_err = np.empty(n), np.empty(n), np.empty(n)
    for s in range(0, n, ASSEMBLY_BLOCK):  # every row on its own: the blocks bound the (k, 6, 3) temporaries
        e = min(s + ASSEMBLY_BLOCK, n)
        pos[s:e], ang[s:e], pose_err[s:e] = _assembly_errors(machine, fk, has, Rc, pc, s, e)
    branch = has & ~(pose_err <= tol.fk_branch_mm)  # NaN (failed) is a branch
    return AssemblyCheck(fk, pos, ang, pose_err, branch)


ASSEMBLY_BLOCK = 16384
"""Rows of :func:`commanded_assembly`'s comparison computed at a time (a row's values
do not depend on the blocking)."""


def _assembly_errors(machine: Machine, fk: ForwardSolutions, has: np.ndarray, Rc: np.ndarray, pc: np.ndarray,
                     s: int, e: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(CL error, angle error, pose error) of rows ``s:e`` of :func:`commanded_assembly`."""
    has, conv = has[s:e], fk.converged[s:e]
    Rc, pc = Rc[s:e], pc[s:e]
    good = conv & has
    Rf = np.where(good[:, None, None], fk.platform2machine[s:e], Rc)
    pf = np.where(good[:, None], fk.platform_origin[s:e], pc)
    Rf, pf = np.nan_to_num(Rf), np.nan_to_num(pf)
    Rc0, pc0 = np.nan_to_num(Rc), np.nan_to_num(pc)
    cl_err = np.linalg.norm((pf - machine.ell * Rf[:, :, 2]) - (pc0 - machine.ell * Rc0[:, :, 2]), axis=1)
    a = machine.platform_joints
    joint_err = np.linalg.norm((pf - pc0)[:, None, :] + a @ np.swapaxes(Rf - Rc0, 1, 2), axis=-1).max(axis=1)
    ang = np.where(has, rotation_angle(np.swapaxes(Rf, 1, 2) @ Rc0), 0.0)
    failed = has & ~conv
    pose_err = np.maximum(cl_err, joint_err)
    return np.where(failed, np.nan, cl_err), np.where(failed, np.nan, ang), np.where(failed, np.nan, pose_err)


def _solve6(J: np.ndarray, rhs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Batched 6x6 solve (LAPACK, partial pivoting); rank-deficient rows flagged.

    The batch is solved at once; only if LAPACK reports an exactly singular
    matrix are the rows checked one by one (their reciprocal condition below
    ``1e-12`` is flagged ``singular``).
    """
    out = np.zeros_like(rhs)
    ok = np.ones(len(J), bool)
    if len(J) == 0:
        return out, ok
    try:
        out = np.linalg.solve(J, rhs[..., None])[..., 0]
        good = np.isfinite(out).all(axis=1)
        if good.all():
            return out, ok
    except np.linalg.LinAlgError:
        good = np.zeros(len(J), bool)
    for i in np.nonzero(~good)[0]:
        sv = np.linalg.svd(J[i], compute_uv=False)
        if sv[-1] > 1e-12 * max(sv[0], 1e-300):
            out[i] = np.linalg.solve(J[i], rhs[i])
        else:
            ok[i] = False
            out[i] = 0.0
    return out, ok


# ------------------------------------------------------ the paper's literal formulas
def paper_rotation_axis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Eq 15 as printed: ``k = t x t0 / |t x t0|``, ``cos alpha = t . t0``."""
    t = np.asarray(axis, float)
    k = np.cross(t, E_Z)
    with np.errstate(invalid="ignore", divide="ignore"):
        k = k / np.linalg.norm(k, axis=-1, keepdims=True)
    alpha = np.arccos(np.clip(t[..., 2], -1.0, 1.0))
    return k, alpha


def paper_rotation(axis: np.ndarray) -> np.ndarray:
    """The paper's M(k, alpha) with its eq 15 axis: turns t0 *away* from t (erratum (a))."""
    k, alpha = paper_rotation_axis(axis)
    return rodrigues(k, alpha)


def paper_eq18_platform_joints(machine: Machine, axis: np.ndarray, M: np.ndarray | None = None) -> np.ndarray:
    """Eq 18 as printed: ``A'_j = CL0 + M ell_dc + M A_j^HD`` with ``ell_dc = ell t_i``.

    ``M`` defaults to the paper's own matrix (``paper_rotation``); pass the
    corrected minimal rotation to isolate erratum (b) (M applied to an already
    rotated vector).
    """
    t = np.asarray(axis, float)
    if M is None:
        M = paper_rotation(t)
    ell_dc = machine.ell * t
    return machine.cl0 + np.einsum("...ij,...j->...i", M, ell_dc)[..., None, :] + machine.platform_joints @ np.swapaxes(M, -1, -2)


def paper_eq21_leg_lengths(machine: Machine, cl: np.ndarray, axis: np.ndarray, tol: Tolerances) -> np.ndarray:
    """Eq 21 as printed: ``d = d_h + d_v``, the SUM of the leg lengths after the
    rotation at CL0 (eq 18 into eq 14) and after the translation (eq 20 into
    eq 14). Dimensionally a sum of two lengths, never the leg length (erratum (c)).
    The rotation used is the corrected one (:func:`platform_rotation` with ``tol``),
    so that only (c) is shown.
    """
    cl = np.asarray(cl, float).reshape(-1, 3)
    t = np.asarray(axis, float).reshape(-1, 3)
    R, _ = platform_rotation(t, tol=tol)
    A_rot = machine.cl0 + machine.ell * t[:, None, :] + machine.platform_joints @ np.swapaxes(R, 1, 2)
    d_h = np.linalg.norm(A_rot - machine.base_joints, axis=-1)
    A = A_rot + (cl - machine.cl0)[:, None, :]  # eqs 19-20: a * t_i = CL_i - CL0
    d_v = np.linalg.norm(A - machine.base_joints, axis=-1)
    return d_h + d_v


def paper_incremental_angles(axes: np.ndarray) -> np.ndarray:
    """Eq 16: ``dalpha_i = alpha_{i+1} - alpha_i`` with ``alpha_i = angle(t_i, t0)`` (N-1,)."""
    alpha = np.arccos(np.clip(np.asarray(axes, float)[:, 2], -1.0, 1.0))
    return np.diff(alpha)


def compose_incremental_rotations(axes: np.ndarray) -> np.ndarray:
    """Compose the minimal rotations t_i -> t_{i+1} from t_0 = e_z (Table 1's way).

    Returns the accumulated rotations (N, 3, 3); they take e_z to each t_i but
    carry a twist about the tool axis that depends on the path (holonomy),
    unlike ``minimal_rotation_from_z(t_i)``: erratum (e).
    """
    t = np.asarray(axes, float)
    out = np.empty((len(t), 3, 3))
    acc = minimal_rotation_from_z(t[0])
    out[0] = acc
    for i in range(1, len(t)):
        a, b = t[i - 1], t[i]
        k = np.cross(a, b)
        s = np.linalg.norm(k)
        ang = np.arctan2(s, float(a @ b))
        step = np.eye(3) if s < 1e-15 else rodrigues(k / s, ang)
        acc = step @ acc
        out[i] = acc
    return out
