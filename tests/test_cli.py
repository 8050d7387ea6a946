"""The CLI contract (SPEC 8): outputs, exit codes, one-line errors naming file and key."""
from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest

from psk_verify.cli import main
from psk_verify.geometry.rotations import minimal_rotation_from_z

ROOT = Path(__file__).resolve().parents[1]
CAP = ROOT / "cases" / "paper-ellipsoid-cap.toml"


def run(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def _edit(tmp_path, old, new, name="case.toml"):
    text = CAP.read_text()
    assert old in text, old
    p = tmp_path / name
    p.write_text(text.replace(old, new, 1))
    return p


def _assert_input_error(code, err, file, key, out_dir):
    assert code == 2
    lines = [l for l in err.strip().splitlines() if l]
    assert len(lines) == 1, err
    assert str(file) in lines[0] and key in lines[0], lines[0]
    assert not Path(out_dir).exists()
    assert not any(p.name.startswith(f".{Path(out_dir).name}.tmp") for p in Path(out_dir).parent.iterdir())


def test_cap_case_program_recomputes_from_csv_and_summary(tmp_path, capsys):
    out = tmp_path / "cap"
    code, stdout, _ = run(["run", CAP, "--out", out, "--checks", "none", "--quiet"], capsys)
    assert code == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["verdict"] == "pass" and s["failed_steps"] == 0 and s["first_failure"] is None
    m = s["machine"]
    B = np.array(m["base_joints"])
    a = np.array(m["platform_joints"])
    with open(out / "program.csv") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0].keys())[:18] == "step,x,y,z,i,j,k,dx,dy,dz,d1,d2,d3,d4,d5,d6,ok,reasons".split(",")
    assert len(rows) == s["steps"]
    # SPEC 8: anyone can recompute every leg length from program.csv and summary.json alone
    for r in rows[:: max(1, len(rows) // 50)]:
        cl = np.array([float(r[k]) for k in "xyz"])
        t = np.array([float(r[k]) for k in "ijk"])
        M = minimal_rotation_from_z(t)
        A = cl + (a + [0, 0, m["ell"]]) @ M.T
        d = np.linalg.norm(A - B, axis=1)
        assert d == pytest.approx([float(r[f"d{j}"]) for j in range(1, 7)], abs=1e-6)
        assert r["ok"] == "1" and r["reasons"] == ""


def test_paper_as_printed_is_refused(tmp_path, capsys):
    case = ROOT / "cases" / "paper-table-as-printed.toml"
    code, _, err = run(["run", case, "--out", tmp_path / "o"], capsys)
    _assert_input_error(code, err, case, "base_joints", tmp_path / "o")
    assert "base joints 4 and 5 coincide" in err


BAD_CASES = [
    ("missing key", "ell = 150.0\n", "", "machine.hexapod.ell"),
    ("wrong type", "ell = 150.0", "ell = [150.0]", "machine.hexapod.ell"),
    ("string for number", "leg_diameter = 30.0", 'leg_diameter = "30"', "machine.hexapod.leg_diameter"),
    ("nan", "ell = 150.0", "ell = nan", "machine.hexapod.ell"),
    ("inf", "radius = 2.5", "radius = inf", "tool.radius"),
    ("stroke order", "stroke = [250.0, 950.0]", "stroke = [950.0, 250.0]", "machine.hexapod.stroke"),
    ("unknown surface", 'surface = "ellipsoid"', 'surface = "torus"', "workpiece.surface"),
    ("unequal offsets", "platform_angles_deg = [315, 45, 75, 165, 195, 285]", "platform_angles_deg = [315, 45, 75, 165, 195, 290]", "machine.hexapod"),
    ("bad shape", "base_origin = [0.0, 0.0, 1100.0]", "base_origin = [0.0, 1100.0]", "machine.hexapod.base_origin"),
    # the default strut (stage_length = d_min) would need d_max / d_min = inf stages (found by the fuzz suite)
    ("tiny d_min", "stroke = [250.0, 950.0]", "stroke = [2.2250738585072014e-308, 950.0]", "machine.hexapod.stroke"),
]


@pytest.mark.parametrize("what,old,new,key", BAD_CASES, ids=[b[0] for b in BAD_CASES])
def test_bad_case_is_exit_2_naming_file_and_key(tmp_path, capsys, what, old, new, key):
    p = _edit(tmp_path, old, new)
    code, _, err = run(["run", p, "--out", tmp_path / "o"], capsys)
    _assert_input_error(code, err, p, key, tmp_path / "o")


def _cl_file(tmp_path, rows, header="x,y,z,i,j,k"):
    p = tmp_path / "cl.csv"
    p.write_text(header + "\n" + "\n".join(rows) + ("\n" if rows else ""))
    return p


GOOD_ROW = "0.0,0.0,22.5,0.0,0.0,1.0"
BAD_CL = [
    ("non-unit axis", [GOOD_ROW, "0.1,0.0,22.5,0.0,0.0,1.1"], "line 3"),
    ("zero axis", [GOOD_ROW, GOOD_ROW, "0.1,0.0,22.5,0.0,0.0,0.0"], "line 4"),
    ("malformed row", [GOOD_ROW, "0.1,0.0,22.5,0.0,0.0"], "line 3"),
    ("not a number", ["0.0,abc,22.5,0.0,0.0,1.0"], "line 2"),
    ("nan", [GOOD_ROW, "nan,0.0,22.5,0.0,0.0,1.0"], "line 3"),
    ("empty toolpath", [], "at least one row"),
]


@pytest.mark.parametrize("what,rows,where", BAD_CL, ids=[b[0] for b in BAD_CL])
def test_bad_cl_file_is_exit_2_naming_file_and_line(tmp_path, capsys, what, rows, where):
    cl = _cl_file(tmp_path, rows)
    code, _, err = run(["run", CAP, "--toolpath", cl, "--out", tmp_path / "o"], capsys)
    _assert_input_error(code, err, cl, where, tmp_path / "o")


def test_cl_file_with_home_axis_opposite_is_unreachable_not_a_crash(tmp_path, capsys):
    cl = _cl_file(tmp_path, [GOOD_ROW, "0.5,0.0,22.5,0.0,0.0,-1.0", "1.0,0.0,22.5,0.0,0.0,1.0"])
    out = tmp_path / "o"
    code, _, err = run(["run", CAP, "--toolpath", cl, "--out", out, "--checks", "none", "--quiet"], capsys)
    assert code == 1
    with open(out / "program.csv") as f:
        rows = list(csv.DictReader(f))
    assert rows[1]["ok"] == "0" and rows[1]["reasons"] == "unreachable"
    assert all(rows[1][f"d{j}"] == "" for j in range(1, 7))
    assert rows[0]["ok"] == "1" and rows[2]["ok"] == "1"
    text = (out / "program.csv").read_text() + (out / "summary.json").read_text()
    assert not re.search(r"\bnan\b|\binf\b|NaN|Infinity", text)


def test_out_refuses_a_foreign_folder(tmp_path, capsys):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    code, _, err = run(["run", CAP, "--out", out, "--checks", "none"], capsys)
    assert code == 2 and "--force" in err
    assert (out / "thesis.tex").read_text() == "precious"


def test_scene_export_places_the_ball_at_the_steps_cl(tmp_path, capsys):
    import trimesh

    out = tmp_path / "s.glb"
    code, stdout, _ = run(["scene", CAP, "--step", 7, "--out", out], capsys)
    assert code == 0 and out.exists()
    scene = trimesh.load(out)
    names = list(scene.geometry.keys())
    assert any(n.startswith("ball") for n in names) and any(n.startswith("leg1") for n in names)
    # independent: the step's CL in H0 from the CLI run's program.csv
    res = tmp_path / "o"
    run(["run", CAP, "--out", res, "--checks", "none", "--quiet"], capsys)
    with open(res / "program.csv") as f:
        row = list(csv.DictReader(f))[7]
    cl = np.array([float(row[k]) for k in "xyz"])
    ball_nodes = [n for n in scene.graph.nodes_geometry if n.startswith("ball")]
    T, geom = scene.graph[ball_nodes[0]]
    verts = trimesh.transform_points(scene.geometry[geom].vertices, T)
    # the cutting part spans the ball (centre CL) and the flutes above it: the ball's lowest
    # point is R below CL along -t, so CL lies inside the body's bounding box
    assert np.all(verts.min(axis=0) <= cl + 1e-6) and np.all(verts.max(axis=0) >= cl - 1e-6)


def test_scene_export_bad_step_is_exit_2(tmp_path, capsys):
    code, _, err = run(["scene", CAP, "--step", 10**6, "--out", tmp_path / "s.glb"], capsys)
    assert code == 2 and "--step" in err and not (tmp_path / "s.glb").exists()
