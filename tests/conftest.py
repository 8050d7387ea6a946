"""Shared fixtures: the paper machine (SPEC sec. 6) and variants, a seeded generator.

The plain helpers behind them live in ``tests/helpers/`` (import those, not this file)."""
from __future__ import annotations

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

from psk_verify.kinematics.hexapod import joints_on_circle

from .helpers.machines import BASE_ANGLES, paper_machine


@pytest.fixture
def machine():
    return paper_machine()


@pytest.fixture
def radial_machine():
    return paper_machine(platform_joints=joints_on_circle(200.0, BASE_ANGLES))


@pytest.fixture
def rng():
    return np.random.default_rng(20261212)


def pytest_collection_modifyitems(config, items):
    """Slow suites run when PSK_SLOW=1 (CI sets it) or with ``-m slow``."""
    import os

    if os.environ.get("PSK_SLOW") == "1" or "slow" in (config.getoption("-m") or ""):
        return
    skip = pytest.mark.skip(reason="slow suite: set PSK_SLOW=1 (CI does) or run -m slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
