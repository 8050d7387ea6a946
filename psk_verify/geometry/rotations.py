"""Rotations, vectorized over leading axes.

Conventions (see the package docstring): active rotations, column vectors,
``v_B = R_A2B @ v_A``. Rotation matrices everywhere; no quaternions cross a
module boundary (fcl wants [w, x, y, z], scipy [x, y, z, w]; matrices avoid the
question).
"""
from __future__ import annotations

import numpy as np

__all__ = [
    "E_Z",
    "skew",
    "rodrigues",
    "axis_angle",
    "minimal_rotation_from_z",
    "rotation_angle",
    "slerp",
    "unit_axes",
    "NonUnitAxisError",
]

E_Z = np.array([0.0, 0.0, 1.0])


def skew(w: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[w]x`` for ``w`` of shape (..., 3)."""
    w = np.asarray(w, dtype=float)
    out = np.zeros(w.shape[:-1] + (3, 3))
    out[..., 0, 1] = -w[..., 2]
    out[..., 0, 2] = w[..., 1]
    out[..., 1, 0] = w[..., 2]
    out[..., 1, 2] = -w[..., 0]
    out[..., 2, 0] = -w[..., 1]
    out[..., 2, 1] = w[..., 0]
    return out


class NonUnitAxisError(ValueError):
    """A tool axis whose length is off 1 by more than the tolerance (or zero/not finite).

    ``index`` is the position of the first such row (a tuple over the leading
    axes; for an (N, 3) array ``index[0]`` is the 0-based step), ``norm`` its length.
    """

    def __init__(self, index: tuple, norm: float, max_deviation: float):
        self.index = index
        self.norm = norm
        self.max_deviation = max_deviation
        where = index[0] if len(index) == 1 else index
        super().__init__(f"tool axis {where}: expected a unit vector with | |t| - 1 | <= {max_deviation:g}, got |t| = {norm:.9g}")


_UNIT_EXACT = 8.0 * np.finfo(float).eps
"""Rows whose length is already within this of 1 are returned bit for bit: dividing
by |t| leaves a length error of a few ulp, so this makes :func:`unit_axes`
idempotent (a CL file written at repr precision reads back unchanged)."""


def unit_axes(t: np.ndarray, max_deviation: float, *, finite_only: bool = False) -> np.ndarray:
    """Tool axes (..., 3) scaled to unit length, refusing any that are not unit within ``max_deviation``.

    Every tool axis enters the verifier through here (CL files, the raster, the
    kinematics' entry points, the twist about the axis): a CL file printed to 6
    decimals has ``| |t| - 1 |`` up to ~1e-6, which the documented tolerance
    (``Tolerances.unit_axis``, SPEC 8) accepts, but the minimal rotation of an
    unnormalised axis is not a rotation (its ``M t0`` misses ``t`` by the length
    error) and leg lengths would carry it. Rows within the tolerance are divided
    by their length (the direction is kept, which is the closest unit vector);
    rows already unit to a few ulp are returned unchanged (``_UNIT_EXACT``).

    A row that is finite but off by more than ``max_deviation`` (or zero) raises
    :class:`NonUnitAxisError`: refused, never silently repaired. A non-finite row
    raises too, unless ``finite_only`` is set, in which case it is returned as it
    is (the kinematics report such a row ``unreachable``).
    """
    t = np.asarray(t, dtype=float)
    n = np.sqrt(np.einsum("...i,...i->...", t, t))
    finite = np.isfinite(n)
    bad = ~(np.abs(n - 1.0) <= max_deviation)
    if finite_only:
        bad &= finite
    if np.any(bad):
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        raise NonUnitAxisError(idx, float(n[idx]), max_deviation)
    fix = finite & (np.abs(n - 1.0) > _UNIT_EXACT)
    if not np.any(fix):
        return t
    out = t.copy()
    out[fix] = t[fix] / n[fix][..., None]
    return out


def rodrigues(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Right-handed rotation by ``angle`` (rad) about unit ``axis``: shape (..., 3, 3).

    This is the matrix M(k, alpha) printed with eqs 17-18 (Shahinpoor): it is the
    standard Rodrigues matrix, ``M @ v`` turns ``v`` counter-clockwise about ``k``.
    """
    k = np.asarray(axis, dtype=float)
    a = np.asarray(angle, dtype=float)[..., None, None]
    K = skew(k)
    eye = np.broadcast_to(np.eye(3), K.shape)
    return eye + np.sin(a) * K + (1.0 - np.cos(a)) * (K @ K)


def axis_angle(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrices from rotation vectors (axis * angle), shape (..., 3) -> (..., 3, 3).

    Exact for small angles too (series for sin(x)/x and (1-cos x)/x^2).
    """
    w = np.asarray(rotvec, dtype=float)
    th2 = np.einsum("...i,...i->...", w, w)
    th = np.sqrt(th2)
    small = th2 < 1e-12
    safe = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(safe)) / (safe * safe))
    K = skew(w)
    eye = np.broadcast_to(np.eye(3), K.shape)
    return eye + a[..., None, None] * K + b[..., None, None] * (K @ K)


def minimal_rotation_from_z(t: np.ndarray) -> np.ndarray:
    """The minimal rotation M taking ``t0 = e_z`` to the unit vector ``t``: (..., 3, 3).

    Rotation about ``k = t0 x t / |t0 x t|`` by ``alpha = angle(t0, t)``, zero twist
    about the tool axis. Closed form ``M = I + [v]x + [v]x^2 / (1 + t_z)`` with
    ``v = e_z x t``; at ``alpha = 0`` it is exactly I (erratum (d)). Undefined for
    ``t = -e_z`` (``1 + t_z = 0``): the caller must refuse those steps first; here
    they yield NaN rows that the caller masks.

    Erratum (a): the paper's ``k = t x t0`` (eq 15) with its Rodrigues matrix turns
    ``t0`` away from ``t`` (see ``hexapod.paper_rotation``); this function asserts
    nothing but its tests check ``M @ e_z == t``.
    """
    t = np.asarray(t, dtype=float)
    x, y, z = t[..., 0], t[..., 1], t[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        f = 1.0 / (1.0 + z)
    M = np.empty(t.shape[:-1] + (3, 3))
    M[..., 0, 0] = 1.0 - x * x * f
    M[..., 0, 1] = -x * y * f
    M[..., 0, 2] = x
    M[..., 1, 0] = -x * y * f
    M[..., 1, 1] = 1.0 - y * y * f
    M[..., 1, 2] = y
    M[..., 2, 0] = -x
    M[..., 2, 1] = -y
    M[..., 2, 2] = z
    return M


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Rotation angle (rad) of rotation matrices (..., 3, 3), robust near 0 and pi."""
    R = np.asarray(R, dtype=float)
    # angle from both the symmetric and antisymmetric parts: atan2(|sin|, cos)
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    s = 0.5 * np.linalg.norm(w, axis=-1)
    c = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(s, c)


def log_rotation(R: np.ndarray) -> np.ndarray:
    """Rotation vector (axis * angle) of rotation matrices; angle in [0, pi)."""
    R = np.asarray(R, dtype=float)
    w = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1)
    s = 0.5 * np.linalg.norm(w, axis=-1)
    c = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    th = np.arctan2(s, c)
    small = s < 1e-9
    # near 0: w/2 ~ theta * axis; near pi (not used for between-step slerp) fall back to eigen axis
    scale = np.where(small, 0.5 * (1.0 + th * th / 6.0), th / (2.0 * np.where(small, 1.0, s)))
    out = w * scale[..., None]
    near_pi = small & (c < 0)
    if np.any(near_pi):
        idx = np.nonzero(near_pi)
        for i in zip(*idx):
            vals, vecs = np.linalg.eigh(0.5 * (R[i] + R[i].T))
            out[i] = vecs[:, np.argmax(vals)] * np.pi
    return out


def slerp(R0: np.ndarray, R1: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Geodesic interpolation ``R0 -> R1`` at fraction ``s`` (broadcasting)."""
    rel = np.swapaxes(R0, -1, -2) @ R1
    w = log_rotation(rel)
    s = np.asarray(s, dtype=float)
    return R0 @ axis_angle(w * s[..., None])
