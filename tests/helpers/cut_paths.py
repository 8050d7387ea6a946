"""Test motions for the cut checks, built directly (no kinematic core)."""
import numpy as np

from psk_verify.kinematics.motion import Motion, PoseSamples
from psk_verify.geometry.rotations import minimal_rotation_from_z

ELL = 150.0
ORIGIN = np.array([0.0, 0.0, 300.0])


def motion_from_cl(cl, axis=None, ell=ELL, origin=ORIGIN):
    """A 'pose'-interpolated Motion through ball centres ``cl`` (N, 3) in P."""
    cl = np.asarray(cl, float)
    n = len(cl)
    if axis is None:
        axis = np.tile([0.0, 0.0, 1.0], (n, 1))
    axis = np.asarray(axis, float)
    axis = axis / np.linalg.norm(axis, axis=1)[:, None]
    R = minimal_rotation_from_z(axis)
    clm = cl + origin
    steps = PoseSamples(R, clm + ell * axis, np.zeros((n, 3)), clm, cl.copy(), axis)
    return Motion(steps, ell, origin)


def flat_raster(x0, x1, y_levels, spacing, z):
    """Zig-zag raster along x at the given y levels, CL height z (link moves between passes)."""
    xs = np.arange(x0, x1 + 1e-9, spacing)
    rows = []
    for k, y in enumerate(y_levels):
        x = xs if k % 2 == 0 else xs[::-1]
        rows.append(np.c_[x, np.full_like(x, y), np.full_like(x, z)])
    return np.concatenate(rows)


def surface_raster(surface, xs, ys, offset):
    """Zig-zag passes over ``surface`` at plan positions ``xs`` along x, one pass per y in ``ys``:
    ball centres ``offset(k)`` along the design normal above the surface point (pass k)."""
    rows = []
    for k, y in enumerate(ys):
        x = xs if k % 2 == 0 else xs[::-1]
        z, _ = surface.height(x, np.full_like(x, y))
        _, _, n = surface.surface_signed_distance(np.c_[x, np.full_like(x, y), z])
        rows.append(np.c_[x, np.full_like(x, y), z] + offset(k) * n)
    return np.concatenate(rows)


def faceted_ridge_rise(e, w, r):
    """How much higher than the true sweep's ridge the manifold cut's ridge can lie.

    The tube facets lie between the ball of radius ``r`` (corners on it) and the ball
    shrunk by the chord error ``e``, so a ridge at lateral distance ``w`` from the
    ball centres lies below the shrunk sweep's ridge: ``sqrt(r^2 - w^2) - sqrt((r - e)^2 - w^2)``
    above the true one, which is more than ``e`` (the two flanks meet at an angle:
    the ridge rises by about ``e / cos``)."""
    return float(np.sqrt(r * r - w * w) - np.sqrt((r - e) ** 2 - w * w))
