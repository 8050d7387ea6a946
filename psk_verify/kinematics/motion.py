"""Poses at the steps and between them: the controller's interpolation models.

The program (six leg lengths and three table offsets per step) is what the
machine runs; between two steps the controller interpolates either

``"pose"`` (default)
    the tool control point CL moves on the straight line between the two CLs
    (in H0), the platform rotation by slerp (the geodesic), the table offsets
    linearly;
``"rpy"`` (LinuxCNC's way)
    CL and the table offsets as in ``"pose"``, the platform's roll-pitch-yaw
    angles A, B, C (``R = Rz(C) Ry(B) Rx(A)``, genhexkins' convention) linearly,
    as LinuxCNC's trajectory planner moves A, B, C on a G1 line
    (``src/emc/tp/tc.c``, ``tcGetPosReal``); the angles are unwrapped across the
    steps (:func:`unwrapped_rpy`) exactly as ``program.ngc`` writes them;
``"legs"``
    the six leg lengths and the table offsets linearly; the pose at each
    instant is the forward kinematics of the interpolated leg lengths, so the
    tool's path bends between steps.

Every between-step check (collision sweep, cut, gouge attribution) samples the
same model through :class:`Motion`, so that they all judge the motion the
machine really makes. The move from step n-1 to step n belongs to step n.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..geometry.rotations import rotation_angle, slerp

__all__ = ["PoseSamples", "Motion", "rpy_from_matrix", "matrix_from_rpy", "unwrapped_rpy", "rpy_rate_bound",
           "InterpolationDeviation", "interpolation_deviation", "INTERPOLATIONS"]

INTERPOLATIONS = ("pose", "legs", "rpy")
"""The between-step models :class:`Motion` knows (``[machine] interpolation``)."""


@dataclass(frozen=True)
class PoseSamples:
    """k platform poses (at steps or in between), all arrays with leading k."""

    platform2machine: np.ndarray  # (k, 3, 3) R: HD -> H0
    platform_origin: np.ndarray  # (k, 3) p in H0, mm
    table_offset: np.ndarray  # (k, 3) (dx, dy, dz), mm
    cl_machine: np.ndarray  # (k, 3) ball centre CL in H0, mm
    cl_workpiece: np.ndarray  # (k, 3) ball centre CL in P, mm
    axis: np.ndarray  # (k, 3) unit tool axis t (tip -> spindle), H0 (= P)

    def __len__(self) -> int:
        return len(self.platform_origin)

    def platform_joints(self, platform_joints_in_platform: np.ndarray) -> np.ndarray:
        """Platform joint centres in H0, (k, 6, 3): ``A_j = p + R a_j``."""
        return self.platform_origin[:, None, :] + np.einsum("kij,lj->kli", self.platform2machine, platform_joints_in_platform)


class Motion:
    """The poses a program produces at its steps and during its moves.

    Parameters
    ----------
    steps : PoseSamples
        The N step poses (as the program produces them).
    ell : float
        Distance from the platform joint plane to CL along the tool axis.
    workpiece_origin : (3,) array
        H0 position of frame P at zero table offset.
    interpolation : "pose" | "legs" | "rpy"
    legs_to_poses : callable, optional
        For ``"legs"``: ``f(leg_lengths (k, 6), seed_index (k,) int) -> (R (k,3,3), p (k,3))``,
        forward kinematics seeded from the step pose ``seed_index``.
    leg_lengths : (N, 6) array, optional
        The program's leg lengths (needed for ``"legs"``).
    """

    def __init__(
        self,
        steps: PoseSamples,
        ell: float,
        workpiece_origin: np.ndarray,
        interpolation: str = "pose",
        legs_to_poses: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]] | None = None,
        leg_lengths: np.ndarray | None = None,
    ):
        if interpolation not in INTERPOLATIONS:
            raise ValueError(f"unknown interpolation {interpolation!r}")
        if interpolation == "legs" and (legs_to_poses is None or leg_lengths is None):
            raise ValueError("'legs' interpolation needs legs_to_poses and leg_lengths")
        self.steps = steps
        self.ell = float(ell)
        self.workpiece_origin = np.asarray(workpiece_origin, float)
        self.interpolation = interpolation
        # public: a copy of the motion (e.g. the scene's with its missing poses filled) is
        # built from these, so they are part of what a Motion is, not its internals
        self.legs_to_poses = legs_to_poses
        self.leg_lengths = leg_lengths
        self._rpy: np.ndarray | None = None

    @property
    def rpy(self) -> np.ndarray:
        """(N, 3) the steps' unwrapped roll, pitch, yaw (A, B, C) in rad (:func:`unwrapped_rpy`)."""
        if self._rpy is None:
            self._rpy = unwrapped_rpy(self.steps.platform2machine)
        return self._rpy

    def rotation_rate_bound(self) -> np.ndarray:
        """(N,) a bound on the platform's angular speed per unit fraction of the move into
        each step (row 0 = 0): ``max |omega|`` over the move, rad.

        ``"pose"``: slerp turns at the constant rate of the geodesic angle (exact).
        ``"rpy"``: :func:`rpy_rate_bound` (exact to within the ``sin B`` bound).
        ``"legs"``: not bounded here (the scene estimates it from chords).
        """
        st = self.steps
        out = np.zeros(len(st))
        if len(st) < 2:
            return out
        if self.interpolation == "rpy":
            out[1:] = rpy_rate_bound(self.rpy[:-1], self.rpy[1:])
        elif self.interpolation == "pose":
            out[1:] = rotation_angle(np.swapaxes(st.platform2machine[:-1], -1, -2) @ st.platform2machine[1:])
        else:
            raise ValueError("rotation_rate_bound: the 'legs' model has no closed-form rate")
        return out

    @property
    def n_steps(self) -> int:
        return len(self.steps)

    def between(self, step: int | np.ndarray, fractions: np.ndarray) -> PoseSamples:
        """Poses during the move into ``step`` (from ``step - 1``) at ``fractions`` in [0, 1].

        ``step`` may be an int (then ``fractions`` is (k,)) or an array (k,) of step
        numbers paired element-wise with ``fractions`` (k,). Step 0 has no move
        into it: its samples are the step-0 pose.
        """
        s = np.asarray(fractions, float)
        i1 = np.broadcast_to(np.asarray(step, int), s.shape).astype(int)
        i0 = np.maximum(i1 - 1, 0)
        st = self.steps
        off = (1 - s)[:, None] * st.table_offset[i0] + s[:, None] * st.table_offset[i1]
        if self.interpolation == "pose":
            cl = (1 - s)[:, None] * st.cl_machine[i0] + s[:, None] * st.cl_machine[i1]
            R = slerp(st.platform2machine[i0], st.platform2machine[i1], s)
            axis = R[..., :, 2]
            p = cl + self.ell * axis
        elif self.interpolation == "rpy":
            cl = (1 - s)[:, None] * st.cl_machine[i0] + s[:, None] * st.cl_machine[i1]
            R = matrix_from_rpy((1 - s)[:, None] * self.rpy[i0] + s[:, None] * self.rpy[i1])
            axis = R[..., :, 2]
            p = cl + self.ell * axis
        else:
            L = (1 - s)[:, None] * self.leg_lengths[i0] + s[:, None] * self.leg_lengths[i1]
            R, p = self.legs_to_poses(L, i0)
            axis = R[..., :, 2]
            cl = p - self.ell * axis
        clw = cl - self.workpiece_origin - off
        return PoseSamples(R, p, off, cl, clw, axis)



# ----------------------------------------------------------------------------- roll, pitch, yaw
def matrix_from_rpy(abc: np.ndarray) -> np.ndarray:
    """``R = Rz(C) Ry(B) Rx(A)`` for angles (..., 3) = (A, B, C) in rad: (..., 3, 3).

    LinuxCNC's ``pmRpyMatConvert`` (``src/libposemath/_posemath.c``) with ``r, p, y =
    A, B, C``, the rotation genhexkins applies to its platform points.
    """
    abc = np.asarray(abc, float)
    ca, cb, cc = np.cos(abc[..., 0]), np.cos(abc[..., 1]), np.cos(abc[..., 2])
    sa, sb, sc = np.sin(abc[..., 0]), np.sin(abc[..., 1]), np.sin(abc[..., 2])
    R = np.empty(abc.shape[:-1] + (3, 3))
    R[..., 0, 0] = cc * cb
    R[..., 0, 1] = cc * sb * sa - sc * ca
    R[..., 0, 2] = cc * sb * ca + sc * sa
    R[..., 1, 0] = sc * cb
    R[..., 1, 1] = sc * sb * sa + cc * ca
    R[..., 1, 2] = sc * sb * ca - cc * sa
    R[..., 2, 0] = -sb
    R[..., 2, 1] = cb * sa
    R[..., 2, 2] = cb * ca
    return R


def rpy_from_matrix(R: np.ndarray) -> np.ndarray:
    """Angles (..., 3) = (A, B, C) in rad with ``R = Rz(C) Ry(B) Rx(A)``, B in [-pi/2, pi/2].

    The principal solution; at ``|B| = pi/2`` (the platform's x axis vertical) only
    ``C - A`` (or ``C + A``) is defined and A is set to 0 there.
    """
    R = np.asarray(R, float)
    B = np.arcsin(np.clip(-R[..., 2, 0], -1.0, 1.0))
    A = np.arctan2(R[..., 2, 1], R[..., 2, 2])
    C = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    lock = np.hypot(R[..., 0, 0], R[..., 1, 0]) < 1e-12
    if np.any(lock):
        A = np.where(lock, 0.0, A)
        C = np.where(lock, np.arctan2(-R[..., 0, 1], R[..., 1, 1]), C)
    return np.stack([A, B, C], axis=-1)


def unwrapped_rpy(R: np.ndarray) -> np.ndarray:
    """(N, 3) roll, pitch, yaw of the rotations (N, 3, 3), continuous along the sequence.

    Each angle is the principal value (:func:`rpy_from_matrix`) plus the multiple of
    2 pi nearest to the previous step's angle (``numpy.unwrap``), so a yaw that crosses
    +-180 deg keeps going (181, 182 ...) instead of jumping by 360 deg, which a
    controller interpolating A, B, C linearly would turn as a full revolution. B stays
    on the principal branch (|B| < 90 deg); a path through |B| = 90 deg (a tilt of the
    platform's x axis to vertical) has no continuous RPY and is not handled.
    Rows that are not finite (no pose) are left NaN and skipped by the unwrapping.
    """
    R = np.asarray(R, float).reshape(-1, 3, 3)
    out = np.full((len(R), 3), np.nan)
    good = np.isfinite(R).all(axis=(1, 2))
    if good.all():  # in blocks: no copy of R, bounded temporaries
        for a in range(0, len(R), _RPY_BLOCK):
            out[a:a + _RPY_BLOCK] = rpy_from_matrix(R[a:a + _RPY_BLOCK])
        _unwrap_in_place(out, _RPY_BLOCK)
    elif good.any():
        out[good] = np.unwrap(rpy_from_matrix(R[good]), axis=0)
    return out


_RPY_BLOCK = 65536  # rows at a time in unwrapped_rpy (each row on its own: no value depends on it)


def _unwrap_in_place(x: np.ndarray, block: int = _RPY_BLOCK) -> None:
    """``x[:] = numpy.unwrap(x, axis=0)`` (period 2 pi) a block of rows at a time.

    numpy's own arithmetic, step for step (``numpy.lib.function_base.unwrap``: the
    difference taken modulo 2 pi into [-pi, pi), a difference of exactly +pi kept as
    +pi, no correction below pi, the corrections summed in order), with the running sum
    carried from block to block as the first term of the next block's cumulative sum,
    so the values are the same to the bit (tested against ``numpy.unwrap``), with
    temporaries of ``block`` rows instead of six (N, 3) arrays."""
    period = 2.0 * np.pi
    high = period / 2
    low = -high
    if len(x) < 2:
        return
    prev = x[0].copy()
    carry = np.zeros(x.shape[1:])
    for a in range(1, len(x), block):
        blk = x[a:a + block]
        dd = np.diff(np.concatenate([prev[None], blk]), axis=0)
        ddmod = np.mod(dd - low, period) + low
        np.copyto(ddmod, high, where=(ddmod == low) & (dd > 0))
        ph = ddmod - dd
        np.copyto(ph, 0, where=abs(dd) < high)
        cs = np.cumsum(np.concatenate([carry[None], ph]), axis=0)[1:]
        prev, carry = blk[-1].copy(), cs[-1]
        blk += cs


def rpy_rate_bound(abc0: np.ndarray, abc1: np.ndarray) -> np.ndarray:
    """Largest angular speed (rad per unit fraction) of the linear RPY move abc0 -> abc1, bounded.

    With ``R = Rz(C) Ry(B) Rx(A)`` the angular velocity is ``omega = C' e_z + B' Rz e_y +
    A' Rz Ry e_x``, and since ``e_z . Rz e_y = 0``, ``Rz e_y . Rz Ry e_x = 0`` and ``e_z .
    Rz Ry e_x = -sin B``: ``|omega|^2 = A'^2 + B'^2 + C'^2 - 2 A' C' sin B``. On a linear
    move the rates are the constant differences and ``|B|`` never exceeds ``max(|B0|,
    |B1|)``, so ``|omega| <= sqrt(dA^2 + dB^2 + dC^2 + 2 |dA dC| sin(min(pi/2, max|B|)))``.
    """
    a0, a1 = np.asarray(abc0, float), np.asarray(abc1, float)
    d = a1 - a0
    bmax = np.minimum(np.maximum(np.abs(a0[..., 1]), np.abs(a1[..., 1])), 0.5 * np.pi)
    return np.sqrt(np.einsum("...i,...i->...", d, d) + 2.0 * np.abs(d[..., 0] * d[..., 2]) * np.sin(bmax))


DEVIATION_FRACTIONS = np.linspace(0.0, 1.0, 9)[1:-1]
"""Interior fractions of every move at which :func:`interpolation_deviation` compares the models."""


@dataclass(frozen=True)
class InterpolationDeviation:
    """How far LinuxCNC's linear roll-pitch-yaw path (``"rpy"``) strays from slerp (``"pose"``).

    Both models move CL and the table alike; they differ only in the platform's
    rotation between steps. Compared at :data:`DEVIATION_FRACTIONS` of every move
    (sampled: the true maximum can be slightly larger between samples).
    """

    max_angle_rad: float  # largest rotation angle between the two models' platform rotations
    angle_step: int | None  # the move (into this step) where it occurs
    max_joint_mm: float  # largest distance between the two models' positions of a platform joint
    joint_step: int | None
    fractions: int  # samples per move

    def summary(self) -> dict:
        return {"models": ["rpy", "pose"], "max_angle_arcsec": float(np.degrees(self.max_angle_rad) * 3600.0),
                "max_angle_step": self.angle_step, "max_platform_joint_mm": self.max_joint_mm,
                "max_platform_joint_step": self.joint_step, "samples_per_move": self.fractions,
                "note": "rpy (LinuxCNC's linear A, B, C) against slerp over every move, at the samples only"}


def _quat_rpy(abc: np.ndarray) -> np.ndarray:
    """Unit quaternions (..., 4) = (w, x, y, z) of ``Rz(C) Ry(B) Rx(A)`` (the product of
    the three half-angle quaternions, multiplied out)."""
    h = 0.5 * np.asarray(abc, float)
    ca, cb, cc = np.cos(h[..., 0]), np.cos(h[..., 1]), np.cos(h[..., 2])
    sa, sb, sc = np.sin(h[..., 0]), np.sin(h[..., 1]), np.sin(h[..., 2])
    return np.stack([cc * cb * ca + sc * sb * sa, cc * cb * sa - sc * sb * ca,
                     cc * sb * ca + sc * cb * sa, sc * cb * ca - cc * sb * sa], axis=-1)


def _quat_conj_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``conj(p) q`` for quaternions (..., 4): the rotation from p's frame to q's."""
    w1, x1, y1, z1 = p[..., 0], -p[..., 1], -p[..., 2], -p[..., 3]
    w2, x2, y2, z2 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
                     w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2], axis=-1)


def interpolation_deviation(steps: PoseSamples, platform_points: np.ndarray, *,
                            fractions: np.ndarray = DEVIATION_FRACTIONS, chunk: int = 16384) -> InterpolationDeviation:
    """Compare the ``"rpy"`` and ``"pose"`` models over every move of ``steps``.

    ``platform_points`` (k, 3): points of the platform about CL in the platform frame
    (the platform joints ``A_j^HD + ell e_z``). CL is the same in both models, so a
    point's distance between them is ``|a - R_rel a| = 2 |v x a|`` with ``(w, v)`` the
    quaternion of ``R_rel = R_rpy^T R_slerp``, whose angle is ``2 atan2(|v|, |w|)``.
    Quaternions throughout (the steps' from their unwrapped RPY; slerp in the hemisphere
    of the shorter rotation, as :func:`~psk_verify.geometry.rotations.slerp`): about ten
    times cheaper than matrices, so every run can afford it. Memory is bounded by
    ``chunk`` moves at a time.
    """
    R = np.asarray(steps.platform2machine, float)
    N = len(R)
    pts = np.asarray(platform_points, float).reshape(-1, 3)
    fr = np.asarray(fractions, float)
    best_a, step_a, best_j, step_j = 0.0, None, 0.0, None
    if N >= 2:
        abc = unwrapped_rpy(R)
        for a in range(1, N, chunk):
            idx = np.arange(a, min(a + chunk, N))
            q = _quat_rpy(abc[a - 1:idx[-1] + 1])  # the chunk's steps and the one before (row by row)
            q0, q1 = q[:-1], q[1:]
            q1 = np.where((np.einsum("ij,ij->i", q0, q1) < 0)[:, None], -q1, q1)
            om = 2.0 * np.arctan2(np.linalg.norm(q1 - q0, axis=1), np.linalg.norm(q1 + q0, axis=1))  # angle between them
            so = np.sin(om)
            small = so < 1e-12
            so = np.where(small, 1.0, so)
            s = fr[None, :]
            c0 = np.where(small[:, None], 1.0 - s, np.sin((1.0 - s) * om[:, None]) / so[:, None])
            c1 = np.where(small[:, None], s, np.sin(s * om[:, None]) / so[:, None])
            qs = c0[..., None] * q0[:, None, :] + c1[..., None] * q1[:, None, :]
            qs /= np.linalg.norm(qs, axis=-1, keepdims=True)
            qr = _quat_rpy((1.0 - s)[..., None] * abc[idx - 1][:, None, :] + s[..., None] * abc[idx][:, None, :])
            d = _quat_conj_mul(qr, qs)  # (m, f, 4)
            v = d[..., 1:]
            ang = (2.0 * np.arctan2(np.linalg.norm(v, axis=-1), np.abs(d[..., 0]))).max(axis=1)
            jd = np.zeros(len(idx))
            for p in pts:  # k points (six joints): one (m, f) pass each
                jd = np.maximum(jd, 2.0 * np.linalg.norm(np.cross(v, p), axis=-1).max(axis=1))
            ang, jd = np.nan_to_num(ang), np.nan_to_num(jd)
            k = int(np.argmax(ang))
            if ang[k] > best_a:
                best_a, step_a = float(ang[k]), int(idx[k])
            k = int(np.argmax(jd))
            if jd[k] > best_j:
                best_j, step_j = float(jd[k]), int(idx[k])
    return InterpolationDeviation(best_a, step_a, best_j, step_j, len(fr))
