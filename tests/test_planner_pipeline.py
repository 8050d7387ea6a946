"""Issue 15 through the pipeline: twist = "optimize" leaves CL and the tool axis alone,
the collision-aware planner on a scene whose answer is known, and the case keys' errors."""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np
import pytest

from psk_verify.cli import main
from psk_verify.io.case import load_case
from psk_verify.report.program_csv import write_program_csv
from psk_verify.verify import load_toolpath, verify

from .helpers.report_cases import CAP, PAPER, paper_subset_cl

TWIST_KEYS = 'platform_cone_deg = 45.0\ntwist = "optimize"\ntwist_range_deg = 30.0\ntwist_rate_deg = 2.0\ntwist_grid_deg = 2.0\n'


def _case(tmp_path, src, old, new, name="case.toml"):
    text = Path(src).read_text()
    assert old in text, old
    p = tmp_path / name
    p.write_text(text.replace(old, new, 1))
    return p


def test_twist_changes_neither_cl_nor_the_axis_recovered_by_fk(tmp_path):
    """Every 150th step of the paper case, kinematics only, with and without the twist
    optimiser: CL in P (CL in H0 minus origin and offset) and the axis are the toolpath's
    in both; the FK of the written leg lengths recovers that axis and CL (the twist lives
    only in the platform's turn about t), and program.csv's twist_deg is the chosen one."""
    cl_file = paper_subset_cl(tmp_path / "sub.csv")
    plain = verify(load_case(PAPER), toolpath_override=cl_file, checks=())
    tw_case = load_case(_case(tmp_path, PAPER, "platform_cone_deg = 45.0\n", TWIST_KEYS))
    res = verify(tw_case, toolpath_override=cl_file, checks=())
    tp = load_toolpath(tw_case, cl_file)
    assert np.abs(res.twist).max() > math.radians(1.0)  # the optimiser did turn the platform
    assert np.all(np.abs(np.diff(res.twist)) <= math.radians(2.0) + 1e-12)
    for r in (plain, res):
        assert np.allclose(r.cl_machine - r.plan.offsets - r.case.workpiece_origin, tp.cl, atol=1e-9)
        assert np.allclose(r.axis, tp.axis, atol=1e-12)
    good = res.fk.converged & res.poses.reachable
    assert good.sum() >= 0.9 * res.steps
    axis_fk = res.fk.platform2machine[good][:, :, 2]
    assert np.abs(axis_fk - tp.axis[good]).max() < 1e-8
    cl_fk = res.fk.platform_origin[good] - res.case.machine.ell * axis_fk
    assert np.abs(cl_fk - res.cl_machine[good]).max() < 1e-6
    # the platform did turn: R e_x differs from the zero-twist rotation's by the twist
    R0 = plain.poses.platform2machine[good]
    cosang = np.einsum("ni,ni->n", R0[:, :, 0], res.fk.platform2machine[good][:, :, 0])
    assert np.allclose(cosang, np.cos(res.twist[good]), atol=1e-7)
    buf = io.StringIO()
    write_program_csv(res, buf)
    rows = list(csv.DictReader(io.StringIO(buf.getvalue())))
    assert np.allclose([float(r["twist_deg"]) for r in rows], np.degrees(res.twist), atol=1e-6)
    for k, c in enumerate("xyz"):
        assert np.allclose([float(r[c]) for r in rows], res.cl_machine[:, k], atol=1e-8)


def test_collision_aware_planner_moves_the_table_off_a_collision(tmp_path):
    """The cap machine with a fixed box hanging where the part's table-mounted stock...
    kept simple: a box fixed in H0 around the platform's position at zero offset of the
    first steps would collide at the kinematic choice; the collision-aware planner moves
    the table (and with it CL and the platform) until the scene is clear, and the full
    scene check (FK poses, sweep) agrees at the steps."""
    pytest.importorskip("fcl")
