"""Results the report tests share: the paper cases, made small enough for a browser test.

``paper_subset_cl(path, stride)`` writes a CL file (SPEC 8: header ``x,y,z,i,j,k``)
holding every ``stride``-th step of the paper case's own raster, equator included,
so that the failing paper case runs in seconds; the full case is a slow test.
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from psk_verify.io.case import load_case
from psk_verify.verify import load_toolpath, verify

ROOT = Path(__file__).resolve().parents[2]
CAP = ROOT / "cases" / "paper-ellipsoid-cap.toml"
PAPER = ROOT / "cases" / "paper-ellipsoid.toml"
PAPER_STRIDE = 150


def write_cl(path: Path, cl: np.ndarray, axis: np.ndarray) -> Path:
    data = np.hstack([np.asarray(cl, float), np.asarray(axis, float)])
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write("x,y,z,i,j,k\n")
        np.savetxt(fh, data, fmt="%.17g", delimiter=",")
    return path


def paper_subset_cl(path: Path, stride: int = PAPER_STRIDE) -> Path:
    tp = load_toolpath(load_case(PAPER))
    idx = np.arange(0, len(tp.cl), stride)
    return write_cl(path, np.asarray(tp.cl)[idx], np.asarray(tp.axis)[idx])


@lru_cache(maxsize=None)
def cap_result():
    return verify(load_case(CAP), checks=())  # kinematics only: scene and cut are tested on their own


@lru_cache(maxsize=None)
def paper_subset_result(tmpdir: str):
    cl = paper_subset_cl(Path(tmpdir) / "paper-subset.csv")
    return verify(load_case(PAPER), toolpath_override=cl, checks=())


def tiny_unreachable_result(tmpdir: str):
    """Five steps of the cap machine, step 2 with t = -t0 (``unreachable``: no pose)."""
    cl = np.array([[0, 0, 22.5], [1, 0, 22.5], [2, 0, 22.4], [3, 0, 22.3], [4, 0, 22.2]], float)
    ax = np.array([[0, 0, 1], [0, 0, 1], [0, 0, -1], [np.sin(0.2), 0, np.cos(0.2)], [0, 0, 1]], float)
    path = write_cl(Path(tmpdir) / "tiny-unreachable.csv", cl, ax)
    return verify(load_case(CAP), toolpath_override=path, checks=())
