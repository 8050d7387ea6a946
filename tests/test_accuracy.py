"""The accuracy budget (issue 16): worst-case tool error from independent leg and table errors.

Checked against a hand value at the zero pose and against a second method: Monte Carlo
through the existing forward kinematics (Newton on the perturbed leg lengths), which must
never exceed the bound and must reach >= 99 % of it at a vertex of the error box.
"""
from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from psk_verify.cli import main
from psk_verify.kinematics.accuracy import AccuracySpec, tool_error_bounds
from psk_verify.kinematics.hexapod import forward_kinematics, inverse_kinematics
from psk_verify.tolerances import DEFAULT_TOLERANCES as TOL

from .helpers.dynamics_cases import CAP as CAP_CASE, CL0, read_program, write_case
from .helpers.machines import paper_machine, tilted

SECOND_ORDER_PER_MM = 0.1
VERTICES = np.array(list(itertools.product((-1.0, 1.0), repeat=6)))  # the 64 sign vertices


def test_zero_pose_z_error_is_the_hand_value():
    """Every leg's vertical component is 577.861 / 600 at the zero pose, and the machine's
    three-fold symmetry with its mirror permutes the six legs transitively, so every leg
    moves CL equally in z: a unit error on all six lifts the platform by 600/577.861, so
    each leg's share is 1/6 of that and the worst case is 600/577.861 = 1.0383 per unit."""
    m = paper_machine()
    P = inverse_kinematics(m, m.cl0[None], np.array([[0.0, 0.0, 1.0]]), TOL)
    e = tool_error_bounds(m, P.platform2machine, P.legs, np.array([[0.0, 0.0, 1.0]]), AccuracySpec(1e-3, 0.0), TOL)
    assert e.xyz[0, 2] == pytest.approx(1e-3 * 600.0 / 577.861, rel=1e-6)
    assert e.n[0] == pytest.approx(e.xyz[0, 2], rel=1e-12)
    assert 4e-3 < e.xyz[0, 0] < 5.5e-3 and 4e-3 < e.xyz[0, 1] < 5.5e-3  # the "4-5 um sideways"


def _fk_cl(m, L, P):
    sol = forward_kinematics(m, L, np.repeat(P.platform2machine, len(L), 0), np.repeat(P.platform_origin, len(L), 0), TOL)
    assert sol.converged.all()
    return sol.platform_origin - m.ell * sol.platform2machine[:, :, 2]


@pytest.mark.parametrize("tilt, azimuth, offset", [(0.0, 0.0, (0, 0, 0)), (25.0, 30.0, (20, -15, -40)), (12.0, 200.0, (-30, 10, 25))])
def test_monte_carlo_through_forward_kinematics_stays_within_and_reaches_the_bound(tilt, azimuth, offset):
    m = paper_machine()
    t = tilted(tilt, azimuth)
    cl = m.cl0 + np.array(offset, float)
    P = inverse_kinematics(m, cl[None], t[None], TOL)
    normal = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    e_leg = 1e-3
    dirs = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], normal])
    bounds = np.array([tool_error_bounds(m, P.platform2machine, P.legs, d[None], AccuracySpec(e_leg, 0.0), TOL).n[0] for d in dirs])
    rng = np.random.default_rng(16)
    deltas = np.concatenate([e_leg * VERTICES, rng.uniform(-e_leg, e_leg, (2000, 6))])
    err = _fk_cl(m, P.lengths + deltas, P) - cl  # (k, 3)
    along = np.abs(err @ dirs.T)  # (k, 4)
    # the bound is first order: the exact map exceeds it by a second-order term only, measured
    # <= 0.044 e^2 per mm on these poses (4e-8 mm at 1 um); allowed here: 0.1 e^2 per mm
    assert np.all(along <= bounds + SECOND_ORDER_PER_MM * e_leg**2), (along.max(axis=0) - bounds, bounds)
    assert np.all(along[:64].max(axis=0) >= 0.99 * bounds), (along[:64].max(axis=0), bounds)
    # ... and it is second order: ten times the error, a hundred times the excess (within 5 %)
    big = np.abs((_fk_cl(m, P.lengths + 10 * e_leg * VERTICES, P) - cl) @ dirs.T).max(axis=0)
    excess1 = along[:64].max(axis=0) - bounds
    excess10 = big - 10 * bounds
    grows = np.abs(excess1) > 1e-12  # where the first-order bound is not exact already
    assert np.allclose(excess10[grows], 100 * excess1[grows], rtol=0.05), (excess10, excess1)


def test_table_error_adds_per_axis_and_along_the_normal():
    m = paper_machine()
    P = inverse_kinematics(m, m.cl0[None], np.array([[0.0, 0.0, 1.0]]), TOL)
    n = np.array([[0.6, 0.0, 0.8]])
    e = tool_error_bounds(m, P.platform2machine, P.legs, n, AccuracySpec(0.0, 2e-3), TOL)
    assert np.allclose(e.xyz, 2e-3) and e.n[0] == pytest.approx(2e-3 * 1.4)
    # brute force over the table box's vertices: the part moves by -delta, the worst along n is sum |n_i| e
    worst = max(abs(n[0] @ (2e-3 * np.array(v))) for v in itertools.product((-1, 1), repeat=3))
    assert e.n[0] == pytest.approx(worst)


def test_a_singular_pose_has_an_unbounded_error():
    from .helpers.machines import BASE_ANGLES
    from psk_verify.kinematics.hexapod import joints_on_circle

    m = paper_machine(platform_joints=joints_on_circle(200.0, BASE_ANGLES))  # radial: rank 3 at the zero pose
    P = inverse_kinematics(m, m.cl0[None], np.array([[0.0, 0.0, 1.0]]), TOL)
    e = tool_error_bounds(m, P.platform2machine, P.legs, np.array([[0.0, 0.0, 1.0]]), AccuracySpec(1e-3, 0.0), TOL)
    assert np.isnan(e.n[0]) and np.isnan(e.xyz).all()


def run(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("leg_error, flagged", [(0.0095, False), (0.0097, True)])
def test_accuracy_code_where_error_n_exceeds_the_gouge_tolerance(tmp_path, capsys, leg_error, flagged):
    """At the zero pose a CL file (no normals: n = the tool axis, +z) has error_n =
    1.0383 leg_error: 0.00986 mm passes the 0.01 mm gouge tolerance, 0.01007 mm does not."""
    case = write_case(tmp_path, [CL0, CL0 + [0.5, 0.0, 0.0]], tables=f"[accuracy]\nleg_error_mm = {leg_error}\n")
    code, out, err = run(["run", case, "--out", tmp_path / "out", "--checks", "none", "--quiet"], capsys)
    rows = read_program(tmp_path / "out")
    assert code == (1 if flagged else 0), err
    assert float(rows[0]["error_n_mm"]) == pytest.approx(leg_error * 600.0 / 577.861, rel=1e-6)
    assert float(rows[0]["error_z_mm"]) == pytest.approx(float(rows[0]["error_n_mm"]), abs=1e-9)
    assert ("accuracy" in rows[0]["reasons"].split(";")) is flagged
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    acc = s["accuracy"]
    assert acc["checked"] and acc["direction_n"] == "tool axis" and acc["leg_error_mm"] == leg_error
    for c in ("error_x_mm", "error_y_mm", "error_z_mm", "error_n_mm"):
        col = [float(r[c]) for r in rows]
        assert acc[c]["value"] == pytest.approx(max(col), abs=1e-9) and acc[c]["step"] == int(np.argmax(col))
    assert s["failures"].get("accuracy", 0) == (2 if flagged else 0)
    assert "feed_mm_min" not in rows[0]  # no feed: no time columns


def test_raster_error_n_is_along_the_design_surface_normal(tmp_path):
    """A raster knows its contact normals: error_n is taken along them, not along the tool
    axis (15 deg of lead apart on the cap case), and a Monte Carlo through FK at a few
    steps stays within that bound and reaches 99 % of it at a sign vertex."""
    from psk_verify.io.case import load_case
    from psk_verify.verify import verify

    text = (CAP_CASE.read_text() + "\n[accuracy]\nleg_error_mm = 0.001\n").replace("[expect]", "[expect_unused]")
    case_file = tmp_path / "cap.toml"
    case_file.write_text(text)
    case = load_case(case_file)
    r = verify(case, checks=())
    acc = r.accuracy
    assert acc.direction == "surface normal"
    n = np.asarray(r.toolpath.normal)
    m = case.machine
    for k in (0, len(n) // 2, len(n) - 1):
        P = inverse_kinematics(m, r.cl_machine[k][None], r.axis[k][None], TOL)
        err = _fk_cl(m, P.lengths + 1e-3 * VERTICES, P) - r.cl_machine[k]
        worst = np.abs(err @ n[k]).max()
        assert 0.99 * acc.n[k] <= worst <= acc.n[k] + SECOND_ORDER_PER_MM * 1e-6
        along_axis = np.abs(err @ r.axis[k]).max()
        assert abs(along_axis - worst) > 1e-2 * worst  # a different direction, a different number
