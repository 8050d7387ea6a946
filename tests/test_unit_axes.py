"""Tool axes within the documented tolerance are normalised wherever they enter (issue 19 item 1).

SPEC 8 accepts CL-file axes with ``| |t| - 1 | <= 1e-6``: any file printed to 6
decimals. The first build used them unnormalised and ended in a traceback
(``AssertionError: M t0 != t``). Here: the normaliser itself, the CL reader, the
raster, the kinematics' entry points, the twist, and the CLI on the cap case's own
raster printed to 6 decimals, whose leg lengths are compared with an independent
computation from the exact axes, bounded by what the printing implies.
"""
from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from psk_verify.io.case import load_case
from psk_verify.cli import main
from psk_verify.kinematics.hexapod import inverse_kinematics, platform_rotation
from psk_verify.kinematics.program import evaluate_program
from psk_verify.geometry.rotations import NonUnitAxisError, unit_axes
from psk_verify.tolerances import DEFAULT_TOLERANCES
from psk_verify.geometry.toolpath import Toolpath
from psk_verify.io.cl import read_cl_file
from psk_verify.verify import load_toolpath

from .helpers.machines import paper_machine

ROOT = Path(__file__).resolve().parents[1]
CAP = ROOT / "cases" / "paper-ellipsoid-cap.toml"
TOL = DEFAULT_TOLERANCES.unit_axis


def _independent_min_rotation(t: np.ndarray) -> np.ndarray:
    """Minimal rotation e_z -> t/|t| by scipy's rotation vector (axis e_z x t, angle acos t_z):
    a second construction, not the package's closed form."""
    t = np.asarray(t, float) / np.linalg.norm(t, axis=1, keepdims=True)
    k = np.cross([0.0, 0.0, 1.0], t)
    s = np.linalg.norm(k, axis=1)
    ang = np.arctan2(s, t[:, 2])
    rv = np.where(s[:, None] > 0, k / np.where(s > 0, s, 1.0)[:, None], 0.0) * ang[:, None]
    return Rotation.from_rotvec(rv).as_matrix()


def _independent_lengths(machine, cl, t, twist=0.0):
    """d_j = |CL + R (a_j + ell e_z) - B_j| with R = R(t, twist) M_min(t), all by scipy."""
    M = _independent_min_rotation(t)
    if twist:
        tu = t / np.linalg.norm(t, axis=1, keepdims=True)
        M = Rotation.from_rotvec(tu * twist).as_matrix() @ M
    local = machine.platform_joints + np.array([0.0, 0.0, machine.ell])
    A = cl[:, None, :] + np.einsum("nij,kj->nki", M, local)
    return np.linalg.norm(A - machine.base_joints, axis=-1)


def _random_axes(rng, n, max_deg=35.0):
    th = np.radians(rng.uniform(0, max_deg, n))
    ph = rng.uniform(0, 2 * np.pi, n)
    return np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=1)


# ------------------------------------------------------------------ the normaliser
@pytest.mark.parametrize("dev", [1e-6 * 0.999, -1e-6 * 0.999, 1e-7, -1e-7, 3e-9])
def test_unit_axes_scales_within_tolerance_and_keeps_the_direction(dev):
    rng = np.random.default_rng(7)
    t = _random_axes(rng, 200)
    raw = t * (1.0 + dev)
    assert np.all(np.abs(np.linalg.norm(raw, axis=1) - 1) > 0.5 * abs(dev))  # really off
    u = unit_axes(raw, TOL)
    assert np.abs(np.linalg.norm(u, axis=1) - 1).max() < 4e-16
    assert np.abs(u - t).max() < 1e-15  # the same direction: the closest unit vector
    # idempotent, bit for bit (so a CL file written at repr precision reads back unchanged)
    assert np.array_equal(unit_axes(u, TOL), u)


def test_unit_axes_refuses_beyond_tolerance_zero_and_nan():
    t = np.array([[0.0, 0.0, 1.0], [0.6, 0.0, 0.8 * (1 + 2e-6)], [0.0, 0.0, 1.0]])
    with pytest.raises(NonUnitAxisError) as e:
        unit_axes(t, TOL)
    assert e.value.index == (1,) and "1e-06" in str(e.value)
    with pytest.raises(NonUnitAxisError):
        unit_axes(np.zeros((1, 3)), TOL)
    nan = np.array([[np.nan, 0.0, 1.0], [0.0, 0.0, 1.0 + 5e-7]])
    with pytest.raises(NonUnitAxisError):
        unit_axes(nan, TOL)
    out = unit_axes(nan, TOL, finite_only=True)  # the kinematics: NaN rows pass (reported unreachable)
    assert np.isnan(out[0, 0]) and out[1, 2] == 1.0


def test_toolpath_normalises_and_refuses():
    tp = Toolpath(cl=np.zeros((2, 3)), axis=[[0.0, 0.6, 0.8 * (1 + 9e-7)], [0, 0, 1 - 9e-7]], pass_index=[0, 0])
    assert np.abs(np.linalg.norm(tp.axis, axis=1) - 1).max() < 4e-16
    assert not tp.axis.flags.writeable
    with pytest.raises(ValueError, match="tool axis 1"):
        Toolpath(cl=np.zeros((2, 3)), axis=[[0, 0, 1], [0, 0, 1.00001]], pass_index=[0, 0])


def test_raster_axes_are_unit():
    tp = load_toolpath(load_case(CAP))
    assert np.abs(np.linalg.norm(tp.axis, axis=1) - 1).max() < 4e-16


# ------------------------------------------------------------------ the CL reader
@pytest.mark.parametrize("dev", [1e-6 * 0.999, -1e-6 * 0.999, 1e-7, -1e-7])
def test_cl_file_axes_off_by_up_to_1e6_read_as_unit(tmp_path, dev):
    rng = np.random.default_rng(3)
    t = _random_axes(rng, 50)
    p = tmp_path / "cl.csv"
    with open(p, "w") as fh:
        fh.write("x,y,z,i,j,k\n")
        np.savetxt(fh, np.hstack([rng.uniform(-20, 20, (50, 3)), t * (1 + dev)]), fmt="%.17g", delimiter=",")
    tp = read_cl_file(p)
    assert np.abs(np.linalg.norm(tp.axis, axis=1) - 1).max() < 4e-16
    assert np.abs(tp.axis - t).max() < 1e-15


# ------------------------------------------------------------------ the kinematics' entry points
@pytest.mark.parametrize("twist_deg", [0.0, 10.0])
@pytest.mark.parametrize("dev", [1e-6 * 0.999, -1e-7])
def test_kinematics_of_unnormalised_axes_equal_the_exact_ones(twist_deg, dev):
    """platform_rotation (the twist's Rodrigues matrix about t included), inverse_kinematics
    and the fused evaluate_program, given axes off unit length, give the exact axes'
    legs, computed independently by scipy."""
    m = paper_machine(twist=math.radians(twist_deg))
    rng = np.random.default_rng(11)
    t = _random_axes(rng, 300)
    cl = m.cl0 + rng.uniform(-40, 40, (300, 3))
    raw = t * (1 + dev)
    R, reach = platform_rotation(raw, m.twist, tol=DEFAULT_TOLERANCES)
    assert reach.all()
    assert np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max() < 1e-14  # a rotation
    assert np.abs(R[:, :, 2] - t).max() < 1e-15
    ref = _independent_lengths(m, cl, t, m.twist)
    ik = inverse_kinematics(m, cl, raw, tol=DEFAULT_TOLERANCES)
    kin = evaluate_program(m, cl, raw, tol=DEFAULT_TOLERANCES)
    assert np.abs(ik.lengths - ref).max() < 1e-9
    assert np.abs(kin.poses.lengths - ref).max() < 1e-9


def test_kinematics_refuse_axes_beyond_tolerance():
    m = paper_machine()
    bad = np.array([[0.0, 0.0, 1.0 + 2e-6]])
    with pytest.raises(ValueError):
        evaluate_program(m, m.cl0[None], bad, tol=DEFAULT_TOLERANCES)
    with pytest.raises(ValueError):
        platform_rotation(bad, tol=DEFAULT_TOLERANCES)


# ------------------------------------------------------------------ the CLI
def _write_cl(path, cl, axis, fmt):
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write("x,y,z,i,j,k\n")
        np.savetxt(fh, np.hstack([cl, axis]), fmt=fmt, delimiter=",")
    return path


@pytest.mark.parametrize("dev", [1e-6 * 0.999, -1e-6 * 0.999, 1e-7, -1e-7])
def test_cli_accepts_axes_off_by_1e6_and_1e7(tmp_path, capsys, dev):
    tp = load_toolpath(load_case(CAP))
    idx = np.arange(0, len(tp), 20)
    p = _write_cl(tmp_path / "cl.csv", tp.cl[idx], tp.axis[idx] * (1 + dev), "%.17g")
    out = tmp_path / "out"
    code = main(["run", str(CAP), "--toolpath", str(p), "--out", str(out), "--checks", "none", "--quiet"])
    _, err = capsys.readouterr()
    assert code == 0, err
    assert {"summary.json", "program.csv", "report.html"} <= {q.name for q in out.iterdir()}


@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_cap_raster_printed_to_6_decimals_runs_and_keeps_the_leg_lengths(tmp_path):
    """The cap case's toolpath written with 6 decimals (|t| off by up to 6e-7) through a
    real CLI process with every check: exit 0 or 1, outputs written, no traceback. The
    leg lengths in program.csv equal those of the exact (unprinted) raster, computed
    independently, within the bound the printing implies, step by step:
    ``|d_j' - d_j| <= |CL' - CL| + ||M' - M||_2 |a_j + ell e_z|`` (triangle inequality on
    ``A_j = CL + M (a_j + ell e_z)``), plus program.csv's 9-decimal rounding."""
    case = load_case(CAP)
    tp = load_toolpath(case)
    p = _write_cl(tmp_path / "cap6.csv", tp.cl, tp.axis, "%.6f")
    printed = np.loadtxt(p, delimiter=",", skiprows=1)
    off = np.abs(np.linalg.norm(printed[:, 3:], axis=1) - 1)
    assert off.max() > 1e-7  # the case the first build crashed on (its check was 1e-9)
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "psk_verify", "run", str(CAP), "--toolpath", str(p),
                           "--out", str(out), "--quiet"], capture_output=True, text=True, timeout=900)
    assert proc.returncode in (0, 1), proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    assert {"summary.json", "program.csv", "report.html"} <= {q.name for q in out.iterdir()}
    s = json.loads((out / "summary.json").read_text())
    assert s["steps"] == len(tp)
    with open(out / "program.csv") as f:
        rows = list(csv.DictReader(f))
    d = np.array([[float(r[f"d{j}"]) for j in range(1, 7)] for r in rows])
    offsets = np.array([[float(r[k]) for k in ("dx", "dy", "dz")] for r in rows])
    m = case.machine
    cl_exact = tp.cl + case.workpiece_origin + offsets
    ref = _independent_lengths(m, cl_exact, tp.axis)
    # the bound the printing implies, per step
    cl_print = printed[:, :3] + case.workpiece_origin + offsets
    dM = _independent_min_rotation(printed[:, 3:]) - _independent_min_rotation(tp.axis)
    dM_norm = np.linalg.norm(dM, ord=2, axis=(1, 2))
    lever = np.linalg.norm(m.platform_joints + np.array([0.0, 0.0, m.ell]), axis=1)
    bound = np.linalg.norm(cl_print - cl_exact, axis=1)[:, None] + dM_norm[:, None] * lever[None, :] + 1e-9
    err = np.abs(d - ref)
    assert np.all(err <= bound), (err / bound).max()
    # and the bound is what 6 decimals imply: CL to 0.87 um, the axis to ~1.7e-6 rad, 250 mm levers
    assert bound.max() < 1e-3
    assert err.max() > 1e-7  # the comparison sees the printing (it is not comparing a file with itself)
