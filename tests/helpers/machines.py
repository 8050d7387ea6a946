"""The paper machine (SPEC sec. 6) as the kinematic core's record, and tool axes for tests."""
from __future__ import annotations

import math

import numpy as np

from psk_verify.kinematics.hexapod import build_machine, joints_on_circle
from psk_verify.tolerances import DEFAULT_TOLERANCES

BASE_ANGLES = [-15, 15, 105, 135, 225, 255]
PLATFORM_ANGLES = [315, 45, 75, 165, 195, 285]


def paper_machine(**kw):
    args = dict(
        base_joints_in_base=joints_on_circle(300.0, BASE_ANGLES),
        platform_joints=joints_on_circle(200.0, PLATFORM_ANGLES),
        base_origin=np.array([0.0, 0.0, 1100.0]),
        ell=150.0,
        stroke=(250.0, 950.0),
        leg_diameter=30.0,
        base_cone=math.radians(45),
        platform_cone=math.radians(45),
        tol=DEFAULT_TOLERANCES,
    )
    args.update(kw)
    return build_machine(**args)



def tilted(deg: float, azimuth_deg: float = 0.0) -> np.ndarray:
    a, b = math.radians(deg), math.radians(azimuth_deg)
    return np.array([math.sin(a) * math.cos(b), math.sin(a) * math.sin(b), math.cos(a)])


def random_axes(rng, n, max_tilt_deg):
    """Unit axes uniformly over the spherical cap of the given half-angle about +z."""
    z = rng.uniform(math.cos(math.radians(max_tilt_deg)), 1.0, n)
    phi = rng.uniform(0, 2 * math.pi, n)
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
