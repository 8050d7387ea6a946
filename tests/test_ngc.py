"""LinuxCNC exports (issue 14): program.ngc + genhexkins.hal, program-joint.ngc, and the rpy model.

The round trip is judged by a re-implementation of LinuxCNC's genhexkins inverse
kinematics written here from its C source (``src/emc/kinematics/genhexkins.c``,
``genhexKinematicsInverse``, and ``pmRpyMatConvert`` in ``src/libposemath/_posemath.c``),
fed only what the exported files say (parsed as text), never psk_verify's rotation code.
The rpy-against-slerp values are derived with quaternions by hand (no rotation matrices).
"""
from __future__ import annotations

import csv
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from psk_verify.cli import main
from psk_verify.kinematics.motion import (Motion, PoseSamples, interpolation_deviation, matrix_from_rpy,
                                          rpy_rate_bound, unwrapped_rpy)

ROOT = Path(__file__).resolve().parents[1]
CAP = ROOT / "cases" / "paper-ellipsoid-cap.toml"
# the HAL pins genhexkins creates (genhexKinematicsSetup in genhexkins.c, prefix "genhexkins")
GENHEX_PINS = ({f"genhexkins.{part}.{i}.{c}" for part in ("base", "platform") for i in range(6) for c in "xyz"}
               | {"genhexkins.spindle-offset", "genhexkins.tool-offset", "genhexkins.screw-lead"})


# ----------------------------------------------------------------------------- genhexkins, from its C source
def pm_rpy_mat(r: float, p: float, y: float) -> list[list[float]]:
    """pmRpyMatConvert, line by line: ``m->x`` is the first *column* (PmRotationMatrix)."""
    sa, sb, sg = math.sin(y), math.sin(p), math.sin(r)
    ca, cb, cg = math.cos(y), math.cos(p), math.cos(r)
    x = (ca * cb, sa * cb, -sb)
    yv = (ca * sb * sg - sa * cg, sa * sb * sg + ca * cg, cb * sg)
    z = (ca * sb * cg + sa * sg, sa * sb * cg - ca * sg, cb * cg)
    return [x, yv, z]  # columns


def pm_mat_cart_mult(m, v):
    """pmMatCartMult: vout.x = m->x.x * v.x + m->y.x * v.y + m->z.x * v.z, ..."""
    return tuple(m[0][i] * v[0] + m[1][i] * v[1] + m[2][i] * v[2] for i in range(3))


def genhex_inverse(hal: dict[str, float], pos: dict[str, float]) -> list[float]:
    """genhexKinematicsInverse with genhex_read_hal_pins (screw-lead must be 0)."""
    assert hal.get("genhexkins.screw-lead", 0.0) == 0.0
    off = hal.get("genhexkins.spindle-offset", 0.0) + hal.get("genhexkins.tool-offset", 0.0)
    R = pm_rpy_mat(pos["A"] * math.pi / 180.0, pos["B"] * math.pi / 180.0, pos["C"] * math.pi / 180.0)
    joints = []
    for i in range(6):
        b = (hal[f"genhexkins.base.{i}.x"], hal[f"genhexkins.base.{i}.y"], hal[f"genhexkins.base.{i}.z"] + off)
        a = (hal[f"genhexkins.platform.{i}.x"], hal[f"genhexkins.platform.{i}.y"], hal[f"genhexkins.platform.{i}.z"] + off)
        t = pm_mat_cart_mult(R, a)
        aw = (pos["X"] + t[0], pos["Y"] + t[1], pos["Z"] + t[2])
        joints.append(math.sqrt(sum((aw[k] - b[k]) ** 2 for k in range(3))))
    return joints


def parse_hal(path: Path) -> dict[str, float]:
    out = {}
    for line in path.read_text().splitlines():
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        cmd, pin, value = line.split()
        assert cmd == "setp"
        out[pin] = float(value)
    return out


WORD = re.compile(r"([A-Z])\s*([-+]?\d+(?:\.\d*)?|[-+]?\.\d+)")


def parse_ngc(path: Path) -> list[dict]:
    """Modal G-code reading: every motion line's axis words (carried over when omitted), its G, F."""
    moves = []
    state = {c: 0.0 for c in "XYZABCUVW"}
    feed = None
    for raw in path.read_text().splitlines():
        line = re.sub(r"\([^)]*\)", "", raw).split(";", 1)[0].strip().upper()
        if not line or line == "%":
            continue
        words = WORD.findall(line)
        gs = [float(v) for c, v in words if c == "G"]
        motion = [g for g in gs if g in (0.0, 1.0)]
        for c, v in words:
            if c in state:
                state[c] = float(v)
            elif c == "F":
                feed = float(v)
        if motion:
            moves.append({"G": int(motion[-1]), **state, "F": feed})
    return moves


def read_program(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def run_cli(args) -> int:
    return main([str(a) for a in args])


def _tilted_case(tmp_path: Path, twist_deg: float) -> Path:
    """The cap machine on a CL file of large tilts (to 40 deg, every azimuth), with a twist."""
    rng = np.random.default_rng(14)
    n = 80
    tilt = np.radians(np.r_[0.0, rng.uniform(0, 40, n - 1)])
    az = np.radians(np.linspace(0, 720, n))
    t = np.c_[np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), np.cos(tilt)]
    cl = np.c_[rng.uniform(-20, 20, n), rng.uniform(-20, 20, n), rng.uniform(25, 60, n)]
    rows = ["x,y,z,i,j,k"] + [",".join(f"{v:.12f}" for v in np.r_[c, a]) for c, a in zip(cl, t)]
    (tmp_path / "tilts.csv").write_text("\n".join(rows) + "\n")
    text = CAP.read_text()
    text = text.replace("platform_cone_deg = 45.0", f"platform_cone_deg = 45.0\ntwist_deg = {twist_deg}", 1)
    text = text.replace('pattern = "zigzag"', 'pattern = "zigzag"\nfile = "tilts.csv"', 1)
    p = tmp_path / "tilts.toml"
    p.write_text(text)
    return p


def _export(tmp_path: Path, case: Path, name: str) -> Path:
    out = tmp_path / name
    code = run_cli(["run", case, "--out", out, "--checks", "none", "--quiet",
                    "--format", "csv", "--format", "json", "--format", "ngc", "--format", "ngc-joint"])
    assert code in (0, 1)
    return out


def _assert_round_trip(out: Path) -> tuple[list[dict], list[dict]]:
    prog = read_program(out / "program.csv")
    hal = parse_hal(out / "genhexkins.hal")
    assert set(hal) == GENHEX_PINS  # every pin genhexkins reads for these, and no other name
    moves = parse_ngc(out / "program.ngc")
    rows = [r for r in prog if r["d1"] != ""]
    assert len(moves) == len(rows) == len(prog)
    worst = 0.0
    for r, mv in zip(rows, moves):
        d = [float(r[f"d{j}"]) for j in range(1, 7)]
        joints = genhex_inverse(hal, mv)
        worst = max(worst, max(abs(a - b) for a, b in zip(joints, d)))
        # X Y Z is CL in H0 (program.csv x y z); U V W the table offsets
        for c, col in zip("XYZUVW", ("x", "y", "z", "dx", "dy", "dz")):
            assert mv[c] == pytest.approx(float(r[col]), abs=1e-6)
    assert worst < 1e-5, worst
    abc = np.array([[mv["A"], mv["B"], mv["C"]] for mv in moves])
    assert np.abs(np.diff(abc, axis=0)).max() < 180.0  # unwrapped: no jump of a turn between steps
    return prog, moves


def test_genhexkins_reproduces_the_cap_case_legs(tmp_path):
    out = _export(tmp_path, CAP, "cap")
    prog, moves = _assert_round_trip(out)
    text = (out / "program.ngc").read_text()
    assert "G21" in text and "G90" in text and "G61" in text
    # the cap case has no feed anywhere: no F is invented, and the file says so
    assert all(mv["F"] is None for mv in moves) and "no feed rate" in text


def test_genhexkins_reproduces_large_tilts_and_a_twist_across_180(tmp_path):
    out = _export(tmp_path, _tilted_case(tmp_path, 175.0), "tilts")
    prog, moves = _assert_round_trip(out)
    c = np.array([mv["C"] for mv in moves])
    assert c.max() > 180.0 or c.min() < -180.0  # the yaw crossed +-180: the unwrapping was exercised
    tilt = np.degrees(np.arccos(np.clip([float(r["k"]) for r in prog], -1, 1)))
    assert tilt.max() > 35.0


def test_ngc_joint_is_the_legs_and_the_table(tmp_path):
    out = _export(tmp_path, _tilted_case(tmp_path, 30.0), "joint")
    prog = read_program(out / "program.csv")
    moves = parse_ngc(out / "program-joint.ngc")
    assert len(moves) == len(prog)
    for r, mv in zip(prog, moves):
        for c, col in zip("XYZABCUVW", ("d1", "d2", "d3", "d4", "d5", "d6", "dx", "dy", "dz")):
            assert mv[c] == pytest.approx(float(r[col]), abs=1e-9 if col.startswith("d") and col[1:].isdigit() else 1e-6)


def test_feed_and_rapid_words_follow_the_program(tmp_path):
    """Per-step feeds (NaN = none) and rapids, given through the Toolpath record."""
    from psk_verify.geometry.toolpath import Toolpath
    from psk_verify.io.case import load_case
    from psk_verify.report.ngc import write_program_ngc
    from psk_verify.verify import load_toolpath, verify
    import io

    case = load_case(CAP)
    full = load_toolpath(case)
    n = 6
    tp = Toolpath(cl=full.cl[:n], axis=full.axis[:n], pass_index=np.zeros(n, int), source="test",
                  feed_mm_min=np.array([np.nan, 300.0, 300.0, 300.0, 1200.0, 1200.0]),
                  rapid=np.array([True, False, False, False, False, True]))
    res = verify(case, toolpath=tp, checks=())
    buf = io.StringIO()
    write_program_ngc(res, buf)
    (tmp_path / "p.ngc").write_text(buf.getvalue())
    moves = parse_ngc(tmp_path / "p.ngc")
    assert [mv["G"] for mv in moves] == [0, 1, 1, 1, 1, 0]
    assert [mv["F"] for mv in moves] == [None, 300.0, 300.0, 300.0, 1200.0, 1200.0]
    assert "no feed rate" not in buf.getvalue()
    lines = [l for l in buf.getvalue().splitlines() if l.startswith("G1")]
    assert sum("F" in l for l in lines) == 2  # F only where the feed changes
    # a program without any feed (and no [toolpath] feed_mm_min): no F is invented, and it says so
    bare = Toolpath(cl=full.cl[:n], axis=full.axis[:n], pass_index=np.zeros(n, int), source="test")
    buf = io.StringIO()
    write_program_ngc(verify(case, toolpath=bare, checks=()), buf)
    assert "no feed rate" in buf.getvalue()
    assert not any("F" in l.split("(")[0] for l in buf.getvalue().splitlines() if l.startswith("G1"))


# ----------------------------------------------------------------------------- rpy against slerp, by hand
def qmul(p, q):
    w1, x1, y1, z1 = p
    w2, x2, y2, z2 = q
    return (w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2, w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2, w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2)


def q_rpy(a, b, c):
    """Rz(c) Ry(b) Rx(a) as a quaternion product of the three half-angle quaternions."""
    qz = (math.cos(c / 2), 0.0, 0.0, math.sin(c / 2))
    qy = (math.cos(b / 2), 0.0, math.sin(b / 2), 0.0)
    qx = (math.cos(a / 2), math.sin(a / 2), 0.0, 0.0)
    return qmul(qz, qmul(qy, qx))


def hand_midpoint_gap_arcsec(a, b, c) -> float:
    """Angle between the rpy midpoint q(a/2, b/2, c/2) and slerp's midpoint of I -> q(a, b, c),
    which is sqrt(q) = (1 + q) / |1 + q| for a unit q with w > 0."""
    q = q_rpy(a, b, c)
    h = (1.0 + q[0], q[1], q[2], q[3])
    n = math.sqrt(sum(v * v for v in h))
    half = tuple(v / n for v in h)
    mid = q_rpy(a / 2, b / 2, c / 2)
    dot = abs(sum(u * v for u, v in zip(half, mid)))
    return math.degrees(2.0 * math.acos(min(1.0, dot))) * 3600.0


def _two_step_motion(abc0_deg, abc1_deg, interpolation):
    R = matrix_from_rpy(np.radians([abc0_deg, abc1_deg]))
    cl = np.array([[0.0, 0.0, 372.139], [0.0, 0.0, 372.139]])
    st = PoseSamples(R, cl + 150.0 * R[:, :, 2], np.zeros((2, 3)), cl, cl - [0, 0, 300.0], R[:, :, 2].copy())
    return Motion(st, 150.0, np.array([0.0, 0.0, 300.0]), interpolation)


@pytest.mark.parametrize("step_deg, pattern, expect_arcsec", [
    (1.0, (1, 1, 0), 7.854), (5.0, (1, 1, 0), 196.412),   # roll and pitch together
    (1.0, (1, 1, 1), 13.643), (5.0, (1, 1, 1), 344.993),  # all three: the "14 arcsec at 1 deg"
])
def test_rpy_against_slerp_at_mid_move_matches_the_hand_values(step_deg, pattern, expect_arcsec):
    abc1 = [step_deg * p for p in pattern]
    hand = hand_midpoint_gap_arcsec(*np.radians(abc1))
    assert hand == pytest.approx(expect_arcsec, abs=5e-3)
    rpy = _two_step_motion([0, 0, 0], abc1, "rpy").between(1, np.array([0.5]))
    pose = _two_step_motion([0, 0, 0], abc1, "pose").between(1, np.array([0.5]))
    rel = np.swapaxes(rpy.platform2machine, -1, -2) @ pose.platform2machine
    got = math.degrees(math.acos(np.clip((np.trace(rel[0]) - 1) / 2, -1, 1))) * 3600
    assert got == pytest.approx(hand, rel=1e-6, abs=1e-4)
    # the reported deviation samples the midpoint, so it is at least the hand value there
    st = _two_step_motion([0, 0, 0], abc1, "rpy").steps
    dev = interpolation_deviation(st, np.zeros((1, 3)))
    assert dev.max_angle_rad * 180 / math.pi * 3600 >= hand - 1e-3 and dev.angle_step == 1  # 1e-3 arcsec: rounding


def test_single_angle_moves_are_geodesics_and_rpy_equals_slerp():
    """A move of one of A, B, C alone is a one-parameter subgroup (Rz(c s) R0, R0 Rx(a s), or
    Rz Ry(b s) Rx = R0 Rx^T Ry(b s) Rx): the two models coincide."""
    for abc1 in ([10, 20, 30 + 7], [10 + 7, 20, 30], [10, 20 + 7, 30]):
        st = _two_step_motion([10, 20, 30], abc1, "rpy").steps
        assert interpolation_deviation(st, np.zeros((1, 3))).max_angle_rad < 1e-9


def test_rpy_rate_bound_holds_and_is_tight():
    """|omega| by finite differences along the rpy path never exceeds the bound; with
    dA dC sin B < 0 the bound is the true speed (at the end where |B| is largest)."""
    rng = np.random.default_rng(3)
    for _ in range(200):
        a0, a1 = rng.uniform(-1.2, 1.2, 3), rng.uniform(-1.2, 1.2, 3)
        s = np.linspace(0, 1, 2001)
        R = matrix_from_rpy((1 - s)[:, None] * a0 + s[:, None] * a1)
        rel = np.swapaxes(R[:-1], -1, -2) @ R[1:]
        speed = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)) / np.diff(s)
        assert speed.max() <= rpy_rate_bound(a0, a1) * (1 + 1e-6)
    a0, a1 = np.array([0.0, 0.3, 0.0]), np.array([0.4, 0.3, -0.5])  # dA dC < 0, B > 0 constant
    s = np.linspace(0, 1, 2001)
    R = matrix_from_rpy((1 - s)[:, None] * a0 + s[:, None] * a1)
    rel = np.swapaxes(R[:-1], -1, -2) @ R[1:]
    speed = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1)) / np.diff(s)
    hand = math.sqrt(0.4 ** 2 + 0.5 ** 2 + 2 * 0.4 * 0.5 * math.sin(0.3))
    assert speed.max() == pytest.approx(hand, rel=1e-5)
    assert rpy_rate_bound(a0, a1) == pytest.approx(hand, rel=1e-12)


def test_unwrapped_yaw_keeps_going_past_180():
    c = np.radians(np.arange(170.0, 200.0, 3.0))
    R = matrix_from_rpy(np.c_[np.zeros_like(c), np.full_like(c, 0.2), c])
    abc = unwrapped_rpy(R)
    np.testing.assert_allclose(abc[:, 2], c, atol=1e-12)  # 191, 194 ... not -169


def test_rpy_move_leg_lengths_mid_move_are_genhexkins_of_linear_abc():
    """Between steps the rpy model is what LinuxCNC runs: genhexkins (this file's copy) of the
    linearly interpolated X Y Z A B C gives the legs of Motion.between's poses."""
    from tests.helpers.scene_setup import paper_machine

    m = paper_machine()
    a = np.asarray(m.platform_joints) + [0, 0, 150.0]
    hal = {f"genhexkins.{n}.{i}.{c}": float(v[i][k]) for n, v in (("base", m.base_joints), ("platform", a))
           for i in range(6) for k, c in enumerate("xyz")}
    e0, e1 = [12.0, -8.0, 150.0], [-6.0, 14.0, 215.0]
    mo = _two_step_motion(e0, e1, "rpy")
    cl0, cl1 = mo.steps.cl_machine
    for s in (0.25, 0.5, 0.8):
        smp = mo.between(1, np.array([s]))
        A = smp.platform_origin[0] + np.asarray(m.platform_joints) @ smp.platform2machine[0].T
        ours = np.linalg.norm(A - m.base_joints, axis=1)
        pos = dict(zip("XYZ", (1 - s) * cl0 + s * cl1), **dict(zip("ABC", (1 - s) * np.array(e0) + s * np.array(e1))))
        np.testing.assert_allclose(ours, genhex_inverse(hal, pos), atol=1e-9)
    # and the slerp model's legs differ mid-move by the deviation's size, not by rounding
    sl = _two_step_motion(e0, e1, "pose").between(1, np.array([0.5]))
    A_sl = sl.platform_origin[0] + np.asarray(m.platform_joints) @ sl.platform2machine[0].T
    d_sl = np.linalg.norm(A_sl - m.base_joints, axis=1)
    pos = dict(zip("XYZ", 0.5 * (cl0 + cl1)), **dict(zip("ABC", 0.5 * (np.array(e0) + np.array(e1)))))
    assert np.abs(d_sl - genhex_inverse(hal, pos)).max() > 0.1


def test_summary_reports_the_deviation_and_rpy_is_accepted(tmp_path, capsys):
    case = tmp_path / "rpy.toml"
    case.write_text(CAP.read_text().replace('interpolation = "pose"', 'interpolation = "rpy"', 1))
    out = tmp_path / "out"
    assert run_cli(["run", case, "--out", out, "--checks", "none", "--format", "json"]) == 0
    console = capsys.readouterr().out
    s = json.loads((out / "summary.json").read_text())
    d = s["interpolation_deviation"]
    assert (f"against slerp: up to {d['max_angle_arcsec']:.1f} arcsec (move into step {d['max_angle_step']}), "
            f"platform joints up to {d['max_platform_joint_mm']:.4f} mm") in console
    assert s["interpolation"] == "rpy"
    dev = s["interpolation_deviation"]
    assert dev["max_angle_arcsec"] > 0 and dev["max_platform_joint_mm"] > 0
    # the platform joints sit <= |A^HD + ell e_z| = 250 mm from CL: |dA| <= 2 sin(angle / 2) * 250
    assert dev["max_platform_joint_mm"] <= 2 * math.sin(math.radians(dev["max_angle_arcsec"] / 3600) / 2) * 250.0 + 1e-9


def test_bad_interpolation_is_exit_2_naming_file_and_key(tmp_path, capsys):
    case = tmp_path / "bad.toml"
    case.write_text(CAP.read_text().replace('interpolation = "pose"', 'interpolation = "abc"', 1))
    out = tmp_path / "out"
    code = run_cli(["run", case, "--out", out, "--quiet", "--format", "ngc"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and str(case) in err[0] and "interpolation" in err[0]
    assert not out.exists()


# ----------------------------------------------------------------------------- a verdict the model decides
def _box_obj(path: Path, centre, extents, yaw_rad: float) -> None:
    """A box (12 triangles) turned by ``yaw_rad`` about z, written as OBJ (mm)."""
    cx, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    v = []
    for i in (-1, 1):
        for j in (-1, 1):
            for k in (-1, 1):
                x, y, z = 0.5 * i * extents[0], 0.5 * j * extents[1], 0.5 * k * extents[2]
                v.append((centre[0] + cx * x - sy * y, centre[1] + sy * x + cx * y, centre[2] + z))
    faces = [(1, 3, 4), (1, 4, 2), (5, 6, 8), (5, 8, 7), (1, 2, 6), (1, 6, 5), (3, 7, 8), (3, 8, 4),
             (1, 5, 7), (1, 7, 3), (2, 4, 8), (2, 8, 6)]
    faces = [(a, c, b) for a, b, c in faces]  # counter-clockwise seen from outside (positive volume)
    path.write_text("".join(f"v {a:.9f} {b:.9f} {c:.9f}\n" for a, b, c in v) + "".join(f"f {a} {b} {c}\n" for a, b, c in faces))


def test_a_move_collides_under_rpy_and_is_clear_under_slerp(tmp_path):
    """CL fixed, the tool turning from (A, B, C) = (0, 15, -30) to (-15, 0, 30) deg; a block
    beside the spindle at azimuth 45 deg. Mid-move the two models put the spindle about 3 mm
    apart: the block is placed between them. Judged independently by dense sampling of the
    per-pose scene along paths built here (genhexkins' rotation of linear A, B, C; scipy's
    slerp), then by the between-step proof under each model."""
    from scipy.spatial.transform import Rotation, Slerp

    from psk_verify.io.casefile import CaseDocument
    from psk_verify.io.scene_keys import scene_geometry_from_case
    from psk_verify.scene.check import check_scene
    from psk_verify.scene.world import Scene
    from psk_verify.tolerances import DEFAULT_TOLERANCES as TOL
    from tests.helpers.scene_setup import ELL, WO, paper_machine

    m = paper_machine()
    clp = np.array([0.0, 0.0, 100.0])
    u = np.array([math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0])
    _box_obj(tmp_path / "block.obj", clp + 80.0 * u + [0, 0, 24.0], (40.0, 120.0, 68.0), math.pi / 4)
    doc = CaseDocument(str(tmp_path / "t.toml"), {"tool": {"radius": 2.5}, "machine": {"clearance": 0.0},
                                                  "workpiece": {"solid_mesh": "block.obj", "solid_mesh_units": "mm"}})
    sc = Scene(scene_geometry_from_case(doc.root(), m, surface=None, case_dir=tmp_path), m, tolerances=TOL)
    e0, e1 = np.radians([0.0, 15.0, -30.0]), np.radians([-15.0, 0.0, 30.0])

    def samples(Rs):
        k = len(Rs)
        cl = np.tile(clp + WO, (k, 1))
        return PoseSamples(Rs, cl + ELL * Rs[:, :, 2], np.zeros((k, 3)), cl, np.tile(clp, (k, 1)), Rs[:, :, 2].copy())

    def genhex_R(abc):
        return np.array([np.array(pm_rpy_mat(*a)).T for a in abc])  # columns -> matrix

    s = np.linspace(0.0, 1.0, 401)
    R_rpy = genhex_R((1 - s)[:, None] * e0 + s[:, None] * e1)
    ends = genhex_R(np.stack([e0, e1]))
    R_slerp = Slerp([0.0, 1.0], Rotation.from_matrix(ends))(s).as_matrix()
    c = sc.pairs.index("spindle-part")
    d_rpy, d_slerp = sc.distances(samples(R_rpy)), sc.distances(samples(R_slerp))
    assert d_rpy[[0, -1], c].min() > 5.0  # clear at both steps
    assert d_rpy[:, c].min() < -1.0 < 1.0 < d_slerp[:, c].min()  # mid-move: rpy hits, slerp passes
    others = np.delete(np.arange(len(sc.pairs)), c)
    assert min(d_rpy[:, others].min(), d_slerp[:, others].min()) > 20.0  # nothing else near
    st = samples(ends)
    for interp, hit in (("rpy", True), ("pose", False)):
        r = check_scene(sc, m, Motion(st, ELL, WO, interp), tolerances=TOL)
        codes = set(r.reasons.per_step()[1])
        assert r.reasons.per_step()[0] == ()
        assert (("swept:spindle-part" in codes) == hit) and codes <= {"swept:spindle-part"}, (interp, codes)


def test_deviation_digest_matches_matrices_and_scipy_slerp():
    """The quaternion digest against a second method: matrices of linear A, B, C (this
    file's genhexkins rotation) and scipy's slerp, at the same fractions, over a random program."""
    from scipy.spatial.transform import Rotation, Slerp

    from psk_verify.kinematics.motion import DEVIATION_FRACTIONS

    rng = np.random.default_rng(7)
    n = 60
    abc = np.cumsum(rng.normal(0.0, 0.08, (n, 3)), axis=0)
    abc[:, 1] = np.clip(abc[:, 1], -1.0, 1.0)
    R = np.array([np.array(pm_rpy_mat(*a)).T for a in abc])
    z = np.zeros((n, 3))
    pts = np.array([[200.0, 0.0, 150.0], [0.0, -200.0, 150.0], [30.0, 40.0, -10.0]])
    dev = interpolation_deviation(PoseSamples(R, z, z, z, z, R[:, :, 2].copy()), pts)
    best_a = best_j = 0.0
    for i in range(1, n):
        sl = Slerp([0.0, 1.0], Rotation.from_matrix(R[i - 1:i + 1]))(DEVIATION_FRACTIONS).as_matrix()
        for f, Rs in zip(DEVIATION_FRACTIONS, sl):
            Rr = np.array(pm_rpy_mat(*((1 - f) * abc[i - 1] + f * abc[i]))).T
            best_a = max(best_a, Rotation.from_matrix(Rr.T @ Rs).magnitude())
            best_j = max(best_j, np.linalg.norm((Rr - Rs) @ pts.T, axis=0).max())
    assert dev.max_angle_rad == pytest.approx(best_a, rel=1e-7, abs=1e-12)
    assert dev.max_joint_mm == pytest.approx(best_j, rel=1e-7, abs=1e-9)


def test_a_path_through_pitch_90_is_flagged_in_the_program(tmp_path):
    """Tool axes tilting 80 -> 100 deg toward +x: the minimal rotation Ry(tilt) has B = tilt up
    to 90 deg and (A, B, C) = (180, 180 - tilt, 180) beyond, so roll and yaw turn by 180 deg
    on the move through 90: genhexkins would swing the platform; the file says so."""
    rows = ["x,y,z,i,j,k"]
    for k, tilt in enumerate((80.0, 85.0, 89.0, 91.0, 95.0)):
        t = math.radians(tilt)
        rows.append(f"{k:.1f},0,40,{math.sin(t):.15f},0,{math.cos(t):.15f}")
    (tmp_path / "p.csv").write_text("\n".join(rows) + "\n")
    out = tmp_path / "out"
    assert run_cli(["run", CAP, "--toolpath", tmp_path / "p.csv", "--out", out, "--checks", "none", "--quiet",
                    "--format", "ngc"]) == 1
    text = (out / "program.ngc").read_text()
    assert "WARNING: A or C turns by more than 90 deg between steps on 1 move[s], first into step 3" in text
    moves = parse_ngc(out / "program.ngc")
    assert [round(mv["B"], 6) for mv in moves] == [80.0, 85.0, 89.0, 89.0, 85.0]


def test_body_contact_sampling_follows_the_rpy_turn():
    """The shank/holder check samples a move so no body point moves more than sample_mm:
    under rpy the turn is bounded by the hand rate sqrt(dA^2 + dB^2 + dC^2 + 2|dA dC| sin max|B|),
    not by the angle between the end axes."""
    from psk_verify.cut.contacts import contact_sample_plan

    e0, e1 = [0.0, 15.0, -30.0], [-15.0, 0.0, 30.0]
    box = (np.array([-1e3, -1e3, -1e3]), np.array([1e3, 1e3, 1e3]))
    dA, dB, dC = np.radians([-15.0, -15.0, 60.0])
    hand = math.sqrt(dA ** 2 + dB ** 2 + dC ** 2 + 2 * abs(dA * dC) * math.sin(math.radians(15.0)))
    _, _, n_rpy, _ = contact_sample_plan(_two_step_motion(e0, e1, "rpy"), 100.0, 0.5, box)
    _, _, n_pose, _ = contact_sample_plan(_two_step_motion(e0, e1, "pose"), 100.0, 0.5, box)
    assert n_rpy[1] == math.ceil(100.0 * hand / 0.5)
    R = matrix_from_rpy(np.radians([e0, e1]))
    chord = math.acos(float(R[0, :, 2] @ R[1, :, 2]))  # the angle between the end axes
    assert n_pose[1] == math.ceil(100.0 * chord / 0.5) < n_rpy[1]
