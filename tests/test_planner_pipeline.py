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


AWARE = 'planner = "nearest"\ncollision_aware = true\n'


def _single_pose_clear(case, cl_zero, axis, offsets):
    """Clear (no collision, no near miss) at each offset, by a freshly compiled scene and
    one check_scene call over all of them: independent of the planner's callback and order."""
    from psk_verify.kinematics.hexapod import platform_rotation
    from psk_verify.kinematics.motion import Motion, PoseSamples
    from psk_verify.scene.bodies import MachineArrays
    from psk_verify.scene.check import check_scene

    m, tol = case.machine, case.tolerances
    k = len(offsets)
    R, _ = platform_rotation(np.broadcast_to(axis, (k, 3)), 0.0, tol=tol)
    cl = cl_zero + offsets
    p = cl + m.ell * R[:, :, 2]
    poses = PoseSamples(R, p, offsets, cl, cl - case.workpiece_origin - offsets, R[:, :, 2])
    res = check_scene(case.scene_geometry, MachineArrays.coerce(m, case.workpiece_origin),
                      Motion(poses, m.ell, case.workpiece_origin, "pose"), sweep=False, tolerances=tol)
    return res.reasons.ok


def _ring_case(tmp_path, aware: bool, tries: int = 24):
    """The cap machine on a 5 mm table lattice with a table-borne ring (inner radius 262,
    outer 300, 40 high, 310..350 mm above P's origin) around the legs, plus a block
    under the part: the legs meet the ring at the kinematic offsets, a collision the
    table can move away (the legs change with the offset, the ring moves with it)."""
    import trimesh

    ring = trimesh.creation.annulus(r_min=262.0, r_max=300.0, height=40.0)
    ring.apply_translation([0, 0, 330.0])
    block = trimesh.creation.box(extents=[30.0, 60.0, 50.0])
    block.apply_translation([0, 0, -25.0])
    trimesh.util.concatenate([block, ring]).export(tmp_path / "ring.stl")
    keys = 'increment = [5.0, 5.0, 5.0]\nplanner = "nearest"\nfixture_mesh = "ring.stl"\nfixture_mesh_units = "mm"\n'
    keys += f"clear_offset_tries = {tries}\n" if aware else "collision_aware = false\n"  # on by default with "nearest"
    return load_case(_case(tmp_path, CAP, 'increment = [1.0, 1.0, 1.0]\nplanner = "nearest"\n', keys,
                           name="aware.toml" if aware else "plain.toml"))


def test_collision_aware_planner_takes_the_nearest_clear_offset(tmp_path):
    """Every 120th step of the cap case inside the ring. The kinematic planner keeps the
    zero offset and the legs meet the ring. The collision-aware one moves the table; at
    every step that moved, a brute force over the 5 mm lattice ball around the previous
    offset shows that the chosen offset is feasible and clear and that no nearer one is
    both (a freshly compiled scene judges every lattice point, not the planner's
    callback); the run's own scene check (FK poses, sweep) finds nothing at the steps
    that moved; no_clear_offset marks exactly the step collisions the planner kept."""
    from psk_verify.kinematics.hexapod import platform_rotation
    from psk_verify.kinematics.table import feasible_offsets

    from .helpers.report_cases import write_cl

    plain_case = _ring_case(tmp_path, False)
    full = load_toolpath(plain_case)
    idx = np.arange(0, len(full.cl), 120)[:5]
    cl_file = write_cl(tmp_path / "ring-steps.csv", np.asarray(full.cl)[idx], np.asarray(full.axis)[idx])
    plain = verify(plain_case, toolpath_override=cl_file, checks=("scene",))
    assert any(c.startswith("collision:leg") and c.endswith("-fixture") for c in plain.reasons.codes)
    assert (plain.legs.hexapod_ok() & plain.poses.reachable).all() and np.all(plain.plan.offsets == 0)
    case = _ring_case(tmp_path, True)
    res = verify(case, toolpath_override=cl_file, checks=("scene",))
    prev_all = np.vstack([np.zeros(3), res.plan.offsets[:-1]])
    moved = np.nonzero(np.any(res.plan.offsets != prev_all, axis=1))[0]
    assert len(moved) >= 1 and res.plan.clear_moves == len(moved)
    cl_zero = np.asarray(full.cl)[idx] + case.workpiece_origin
    axes = np.asarray(full.axis)[idx]
    inc = case.table.increment
    for j in moved:
        prev = prev_all[j]
        r = np.linalg.norm(res.plan.offsets[j] - prev)
        n = int(np.ceil(r / inc.min())) + 1
        g = np.stack(np.meshgrid(*[np.arange(-n, n + 1) * inc[a] for a in range(3)], indexing="ij"), -1).reshape(-1, 3) + prev
        g = g[np.linalg.norm(g - prev, axis=1) <= r + 1e-9]
        R, _ = platform_rotation(axes[j][None], 0.0, tol=case.tolerances)
        kin = feasible_offsets(case.machine, case.table, np.broadcast_to(R[0, :, 2], (len(g), 3)), cl_zero[j] + g, g,
                               case.tolerances)
        clear = np.zeros(len(g), bool)
        clear[kin] = _single_pose_clear(case, cl_zero[j], axes[j], g[kin])
        d = np.linalg.norm(g - prev, axis=1)
        assert (kin & clear).any()
        assert d[kin & clear].min() == pytest.approx(r, abs=1e-9), (j, d[kin & clear].min(), r)
        # the tries: the feasible offsets nearer than the chosen one, plus the chosen one
        assert res.plan.clear_tries[j] >= int((kin & (d < r - 1e-9)).sum()) + 1
    codes = res.reasons.codes
    scene_step = [k for k, c in enumerate(codes) if c.split(":")[0] in ("collision", "near_miss", "leg_leg")]
    at = res.reasons.flags[:, scene_step].any(axis=1)
    assert not at[moved].any()
    flagged = res.reasons.flags[:, codes.index("no_clear_offset")] if "no_clear_offset" in codes else np.zeros(res.steps, bool)
    assert np.array_equal(flagged, at & res.plan.no_clear)
    assert not (res.plan.no_clear & res.plan.clear_invariant).any()  # legs vs a table-borne body: never invariant
    # the outputs: program.csv's last column and summary.json's digest, recomputed from each other
    from psk_verify.report.summary import summary

    buf = io.StringIO()
    write_program_csv(res, buf)
    rows = list(csv.DictReader(io.StringIO(buf.getvalue())))
    assert "clear_offsets_tried" in rows[0]  # appended after the columns before it (source_line, from a file, is last)
    tried = np.array([int(r["clear_offsets_tried"]) for r in rows])
    assert np.array_equal(tried, res.plan.clear_tries)
    digest = summary(res)["collision_aware_table"]
    assert digest["offsets_tried"] == int(tried.sum()) and digest["scene_moves"] == len(moved)
    assert digest["no_clear_offset_steps"] == sum("no_clear_offset" in r["reasons"] for r in rows)
    assert "collision_aware_table" not in summary(plain) and "twist_optimization" not in summary(plain)


BAD_KEYS = [
    ("unknown twist mode", "platform_cone_deg = 45.0\n", 'platform_cone_deg = 45.0\ntwist = "best"\n', "machine.hexapod.twist"),
    ("twist_deg with optimize", "platform_cone_deg = 45.0\n", 'platform_cone_deg = 45.0\ntwist = "optimize"\ntwist_deg = 5.0\n',
     "machine.hexapod.twist_deg"),
    ("rate without optimize", "platform_cone_deg = 45.0\n", "platform_cone_deg = 45.0\ntwist_rate_deg = 1.0\n",
     "machine.hexapod.twist_rate_deg"),
    ("range order", "platform_cone_deg = 45.0\n", 'platform_cone_deg = 45.0\ntwist = "optimize"\ntwist_range_deg = [10, -10]\n',
     "machine.hexapod.twist_range_deg"),
    ("negative rate", "platform_cone_deg = 45.0\n", 'platform_cone_deg = 45.0\ntwist = "optimize"\ntwist_rate_deg = -1\n',
     "machine.hexapod.twist_rate_deg"),
    ("grid too fine", "platform_cone_deg = 45.0\n", 'platform_cone_deg = 45.0\ntwist = "optimize"\ntwist_grid_deg = 0.01\n',
     "machine.hexapod.twist_grid_deg"),
    ("aware with paper planner", 'planner = "nearest"\n', 'planner = "paper"\ncollision_aware = true\n',
     "machine.table.collision_aware"),
    ("aware not a bool", 'planner = "nearest"\n', 'planner = "nearest"\ncollision_aware = "yes"\n',
     "machine.table.collision_aware"),
    ("zero tries", 'planner = "nearest"\n', 'planner = "nearest"\ncollision_aware = true\nclear_offset_tries = 0\n',
     "machine.table.clear_offset_tries"),
    ("zero tries by default", 'planner = "nearest"\n', 'planner = "nearest"\nclear_offset_tries = 0\n',
     "machine.table.clear_offset_tries"),
    ("tries with aware off", 'planner = "nearest"\n', 'planner = "nearest"\ncollision_aware = false\nclear_offset_tries = 5\n',
     "machine.table.clear_offset_tries"),
    ("tries with the paper planner", 'planner = "nearest"\n', 'planner = "paper"\nclear_offset_tries = 5\n',
     "machine.table.clear_offset_tries"),
]


@pytest.mark.parametrize("what,old,new,key", BAD_KEYS, ids=[b[0] for b in BAD_KEYS])
def test_bad_planner_keys_are_exit_2_naming_file_and_key(tmp_path, capsys, what, old, new, key):
    p = _case(tmp_path, CAP, old, new)
    code = main(["run", str(p), "--out", str(tmp_path / "o")])
    _, err = capsys.readouterr()
    lines = [ln for ln in err.strip().splitlines() if ln]
    assert code == 2 and len(lines) == 1, err
    assert str(p) in lines[0] and key in lines[0], lines[0]
    assert not (tmp_path / "o").exists()


def _table_of(tmp_path, keys: str, name: str):
    return load_case(_case(tmp_path, CAP, 'planner = "nearest"\n', keys, name=name))


def test_collision_aware_is_the_default_with_the_nearest_planner_only(tmp_path):
    """The case keys' defaults: on with "nearest" (not set by the user), off with "paper";
    ``clear_offset_tries`` alone is read with the default on; false turns it off."""
    t = _table_of(tmp_path, 'planner = "nearest"\n', "n.toml").table
    assert t.collision_aware and not t.collision_aware_explicit and t.clear_offset_tries == 64
    t = _table_of(tmp_path, 'planner = "nearest"\nclear_offset_tries = 5\n', "n5.toml").table
    assert t.collision_aware and t.clear_offset_tries == 5
    t = _table_of(tmp_path, 'planner = "nearest"\ncollision_aware = false\n', "off.toml").table
    assert not t.collision_aware and t.collision_aware_explicit
    t = _table_of(tmp_path, 'planner = "nearest"\ncollision_aware = true\n', "on.toml").table
    assert t.collision_aware and t.collision_aware_explicit
    for keys in ('planner = "paper"\n', 'planner = "paper"\ncollision_aware = false\n'):
        t = _table_of(tmp_path, keys, "p.toml").table
        assert not t.collision_aware


def test_the_default_where_the_scene_does_not_run_is_not_news_but_a_key_the_user_set_is(tmp_path, capsys):
    """``--checks none``: the default collision_aware prints nothing about itself; set true
    by the user, the run says it was not applied. Both: no clear_offsets_tried column and no
    collision_aware_table (the planner did not see the scene)."""
    import json

    cl_file = paper_subset_cl(tmp_path / "sub.csv", 2000)
    out = {}
    for name, keys in (("default", 'planner = "nearest"\n'), ("set", 'planner = "nearest"\ncollision_aware = true\n')):
        p = _case(tmp_path, PAPER, 'planner = "nearest"\n', keys, name=f"{name}.toml")
        code = main(["run", str(p), "--toolpath", str(cl_file), "--checks", "none", "--out", str(tmp_path / name), "--quiet"])
        _, err = capsys.readouterr()
        assert code in (0, 1), err
        s = json.loads((tmp_path / name / "summary.json").read_text())
        head = (tmp_path / name / "program.csv").read_text().splitlines()[0].split(",")
        assert "collision_aware_table" not in s and "clear_offsets_tried" not in head
        out[name] = [n for n in s["notes"] if n.startswith("collision_aware")]
    assert out["default"] == []
    assert len(out["set"]) == 1 and "not applied" in out["set"][0]


def test_the_default_with_the_scene_adds_only_its_own_column_key_and_code(tmp_path):
    """Every 150th step of the paper case with the scene: the default run and a run with
    ``collision_aware = false`` have the same offsets and lengths (every colliding feasible
    step collides through an offset-invariant pair, so nothing moves), the default's
    program.csv is the other's with ``clear_offsets_tried`` added and
    ``no_clear_offset`` on exactly the kinematically feasible steps that collide at the
    step; summary.json differs by ``collision_aware_table``, the note and the code's count."""
    import json

    cl_file = paper_subset_cl(tmp_path / "sub.csv")
    runs = {}
    for name, keys in (("default", 'planner = "nearest"\n'), ("off", 'planner = "nearest"\ncollision_aware = false\n')):
        p = _case(tmp_path, PAPER, 'planner = "nearest"\n', keys, name=f"{name}.toml")
        code = main(["run", str(p), "--toolpath", str(cl_file), "--checks", "scene", "--out", str(tmp_path / name), "--quiet"])
        assert code == 1
        rows = list(csv.reader(io.StringIO((tmp_path / name / "program.csv").read_text())))
        runs[name] = (rows, json.loads((tmp_path / name / "summary.json").read_text()))
    (on, s_on), (off, s_off) = runs["default"], runs["off"]
    k = on[0].index("clear_offsets_tried")  # where it is with the scene: after the other columns, before a file's source_line
    assert on[0][k + 1:] == ["source_line"] and on[0][:k] + on[0][k + 1:] == off[0]
    on = [row[:k] + row[k + 1:] + [row[k]] for row in on]
    r = on[0].index("reasons")
    kin = ("unreachable", "stroke", "base_cone", "platform_cone", "table_travel", "orientation", "singular", "fk_branch")
    flagged = 0
    for a, b in zip(on[1:], off[1:]):
        assert a[:r] + a[r + 1:-1] == b[:r] + b[r + 1:]
        codes = b[r].split(";") if b[r] else []
        feasible_colliding = (any(c.split(":")[0] in ("collision", "near_miss", "leg_leg") for c in codes)
                              and not any(c.split(":")[0] in kin for c in codes))
        want = ";".join(codes + ["no_clear_offset"]) if feasible_colliding else b[r]
        assert a[r] == want
        flagged += feasible_colliding
    assert flagged >= 5
    digest = s_on["collision_aware_table"]
    assert digest["no_clear_offset_steps"] == digest["no_clear_offset_proven"] == flagged
    assert digest["scene_moves"] == 0 and "collision_aware_table" not in s_off
    assert s_on["failures"].pop("no_clear_offset") == flagged
    assert s_on["failures"] == s_off["failures"] and s_on["failed_steps"] == s_off["failed_steps"]
