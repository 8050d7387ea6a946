"""Shared fixtures: the paper machine (SPEC sec. 6) and variants, random poses."""
from __future__ import annotations

import math
import os

import numpy as np
import pytest
import scipy.linalg  # noqa: F401  (loads scipy's BLAS, so that the limit below reaches it too)
from threadpoolctl import threadpool_limits

# One BLAS thread in the test processes (and, through the environment, in the CLI processes
# they start; a test that sets the variables itself still does). The suite runs on 2 loaded
# cores, where OpenBLAS's second thread spins instead of working: the flute tests of
# test_sweep.py took 4.6 s CPU with 2 BLAS threads and 1.1 s with one (docs/decisions.md).
# The library's own parallelism (psk_verify.parallel) is unchanged, and
# test_reliability_outputs.py checks that BLAS thread counts do not change the bytes.
threadpool_limits(limits=1, user_api="blas")
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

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


@pytest.fixture
def machine():
    return paper_machine()


@pytest.fixture
def radial_machine():
    return paper_machine(platform_joints=joints_on_circle(200.0, BASE_ANGLES))


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)


def tilted(deg: float, azimuth_deg: float = 0.0) -> np.ndarray:
    a, b = math.radians(deg), math.radians(azimuth_deg)
    return np.array([math.sin(a) * math.cos(b), math.sin(a) * math.sin(b), math.cos(a)])


def random_axes(rng, n, max_tilt_deg):
    """Unit axes uniformly over the spherical cap of the given half-angle about +z."""
    z = rng.uniform(math.cos(math.radians(max_tilt_deg)), 1.0, n)
    phi = rng.uniform(0, 2 * math.pi, n)
    r = np.sqrt(1 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def pytest_collection_modifyitems(config, items):
    """Slow suites run when PSK_SLOW=1 (CI sets it) or with ``-m slow``."""
    import os

    if os.environ.get("PSK_SLOW") == "1" or "slow" in (config.getoption("-m") or ""):
        return
    skip = pytest.mark.skip(reason="slow suite: set PSK_SLOW=1 (CI does) or run -m slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
