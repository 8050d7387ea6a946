"""The collision-aware planner's clear / not-clear answer (issue 15): ``clear_status`` gives,
per step, exactly what ``check_scene(..., sweep=False)``'s reasons say (no code: 1; a
``collision``/``near_miss`` of an offset-invariant pair: -1; any other code: 0), here
recomputed from check_scene's reason table on the same poses."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from psk_verify.io.case import load_case
from psk_verify.kinematics.hexapod import platform_rotation
from psk_verify.kinematics.motion import Motion, PoseSamples
from psk_verify.scene.bodies import MachineArrays
from psk_verify.scene.check import (BLOCKED, BLOCKED_INVARIANT, CLEAR, check_scene, clear_status,
                                    offset_invariant_pairs)
from psk_verify.scene.world import Scene
from psk_verify.tolerances import DEFAULT_TOLERANCES
from psk_verify.verify import load_toolpath, verify

from .helpers import scene_setup as ss
from .helpers.report_cases import CAP, PAPER, ROOT, paper_subset_cl

MESHES = ROOT / "cases" / "paper-ellipsoid-cap-meshes.toml"


def _from_reasons(res, invariant) -> np.ndarray:
    """The answer read off check_scene's reason table (the rule the planner used before)."""
    status = res.reasons.ok.astype(int)
    cols = [k for k, c in enumerate(res.reasons.codes)
            if c.partition(":")[0] in ("collision", "near_miss") and c.partition(":")[2] in invariant]
    if cols:
        status[res.reasons.flags[:, cols].any(axis=1)] = -1
    return status


def _poses(case, cl_zero, axis, off) -> PoseSamples:
    m = case.machine
    R, _ = platform_rotation(axis, m.twist, tol=case.tolerances)
    cl = cl_zero + off
    return PoseSamples(R, cl + m.ell * R[:, :, 2], off, cl, cl - case.workpiece_origin - off, R[:, :, 2])


def _both(case, scene, machine, poses):
    inv = offset_invariant_pairs(scene)
    ref = check_scene(scene, machine, Motion(poses, case.machine.ell, case.workpiece_origin, "pose"), sweep=False,
                      tolerances=case.tolerances)
    return _from_reasons(ref, inv), clear_status(scene, machine, poses, tolerances=case.tolerances, invariant=inv), ref


# shifts of the kinematic offsets (beyond the travel too: the scene does not care): the legs
# lean, the platform rises toward the base plate (near misses, then collisions with it)
SHIFTS = [(0, 0, 0), (0, 0, 500), (0, 0, 600), (0, 0, 630), (200, 200, 400), (-300, 100, 450), (40, -250, 0)]


@pytest.fixture(scope="module")
def paper_cases(tmp_path_factory):
    out = {}
    tmp = tmp_path_factory.mktemp("clear")
    for name, src, cl in (("cap", CAP, None), ("paper", PAPER, paper_subset_cl(tmp / "sub.csv", 50)),
                          ("paper-c0", None, None)):
        if name == "paper-c0":  # clearance 0: collisions only, no near misses
            text = PAPER.read_text().replace("clearance = 1.0", "clearance = 0.0")
            assert "clearance = 0.0" in text
            src = tmp / "paper-c0.toml"
            src.write_text(text)
            cl = tmp / "sub.csv"
        case = load_case(src)
        r = verify(case, toolpath_override=cl, checks=())
        tp = load_toolpath(case, cl)
        machine = MachineArrays.coerce(case.machine, case.workpiece_origin)
        out[name] = (case, np.asarray(tp.cl) + case.workpiece_origin, r.axis, r.plan.offsets, machine,
                     Scene(case.scene_geometry, machine, tolerances=case.tolerances))
    return out


@pytest.mark.parametrize("name", ["cap", "paper", "paper-c0"])
def test_equals_check_scene_at_the_kinematic_and_shifted_offsets(paper_cases, name):
    """Every step of the cap case, every 50th of the paper case (with clearance 1 and 0),
    at the kinematic planner's offsets and shifted ones: the same answer at every step.
    Across the shifts the paper case holds all three answers."""
    case, cl_zero, axis, offsets, machine, scene = paper_cases[name]
    seen = set()
    for shift in SHIFTS:
        want, got, _ = _both(case, scene, machine, _poses(case, cl_zero, axis, offsets + np.array(shift, float)))
        assert np.array_equal(got, want), (shift, np.flatnonzero(got != want)[:10])
        seen |= set(want.tolist())
    if name != "cap":
        assert seen == {CLEAR, BLOCKED, BLOCKED_INVARIANT}
    if name == "paper":  # platform-table at the kinematic offsets: the planner's proof
        want, _, _ = _both(case, scene, machine, _poses(case, cl_zero, axis, offsets))
        assert (want == BLOCKED_INVARIANT).sum() > 50


def test_equals_check_scene_with_mesh_bodies(tmp_path):
    """The shipped spindle, holder and fixture meshes (penetration depths of their convex
    pieces where they overlap): every 40th step of the cap case, at its offsets and raised
    or lowered so that the platform meets the base or the part meets the tool."""
    case = load_case(MESHES)
    tp = load_toolpath(case)
    idx = np.arange(0, len(tp.cl), 40)
    cl_zero = np.asarray(tp.cl)[idx] + case.workpiece_origin
    axis = np.asarray(tp.axis)[idx]
    machine = MachineArrays.coerce(case.machine, case.workpiece_origin)
    scene = Scene(case.scene_geometry, machine, tolerances=case.tolerances)
    seen = set()
    for dz, table_up in ((0.0, 0.0), (600.0, 0.0), (630.0, 0.0), (0.0, 25.0), (0.0, 40.0)):
        poses = _poses(case, cl_zero, axis, np.tile([0.0, 0.0, dz], (len(idx), 1)))
        if table_up:  # the table alone rises under the tool: the part meets the holder and spindle
            off = poses.table_offset + np.array([0.0, 0.0, table_up])
            poses = PoseSamples(poses.platform2machine, poses.platform_origin, off, poses.cl_machine,
                                poses.cl_machine - case.workpiece_origin - off, poses.axis)
        want, got, _ = _both(case, scene, machine, poses)
        assert np.array_equal(got, want), (dz, table_up, np.flatnonzero(got != want)[:10])
        seen |= set(want.tolist())
    assert seen == {CLEAR, BLOCKED, BLOCKED_INVARIANT}


def _band_pose(body_a: str, body_b: str, gap: float, place):
    """A pose where the lower face of ``body_a``'s piece lies ``gap`` above the upper face
    of ``body_b``'s (their AABB gap, and their true distance: the faces are horizontal and
    overlap in plan), found by moving CL vertically from ``place`` (P)."""
    m = ss.paper_machine()
    g = ss.geometry(m)
    scene = Scene(g, m, tolerances=DEFAULT_TOLERANCES)
    qa, qb = scene.piece_body.index(body_a), scene.piece_body.index(body_b)

    def gap_at(cl_p):
        X = scene.transforms(ss.poses(cl_p))
        return X.lo[0, qa, 2] - X.hi[0, qb, 2]

    cl_p = np.asarray(place, float)
    up = np.array([0.0, 0.0, 1.0])
    for _ in range(3):  # the gap is linear in CL's height, slope +1 or -1
        slope = gap_at(cl_p + up) - gap_at(cl_p)
        cl_p = cl_p + (gap - gap_at(cl_p)) / slope * up
    return scene, m, ss.poses(cl_p)


@pytest.mark.parametrize("a,b,place,code,answer", [
    ("ball", "table", (200.0, 0.0, -40.0), "near_miss:ball-table", BLOCKED_INVARIANT),
    ("base", "platform", (0.0, 0.0, 600.0), "near_miss:base-platform", BLOCKED),
])
def test_a_pair_in_the_band_above_the_clearance_is_judged_as_check_scene_judges_it(a, b, place, code, answer):
    """Two flat faces 1.001 mm apart (clearance 1): the AABB bound is 1.001, above the
    clearance, but FCL's value minus the 0.002 mm GJK margin is 0.999, below it, and
    check_scene (which measures the pair because its bound is below the step's nearest
    distance so far) reports a near miss. clear_status measures the pairs of that band
    and gives the same answer; without the band (band_mm = 0) it would call the step clear."""
    scene, m, poses = _band_pose(a, b, 1.001, place)  # a above b
    inv = offset_invariant_pairs(scene)
    ref = check_scene(scene, m, ss.motion(poses), sweep=False, tolerances=DEFAULT_TOLERANCES)
    assert ref.reasons.codes == (code,)
    lb = scene.aabb_lower_bound(scene.transforms(poses), pp=np.flatnonzero(scene.pp_pair == scene.pairs.index(code[10:])))
    assert 1.0 < lb.min() < 1.0 + 2 * DEFAULT_TOLERANCES.gjk_margin_mm
    assert _from_reasons(ref, inv).tolist() == [answer]
    assert clear_status(scene, m, poses, tolerances=DEFAULT_TOLERANCES, invariant=inv).tolist() == [answer]
    assert clear_status(scene, m, poses, tolerances=DEFAULT_TOLERANCES, invariant=inv, band_mm=0.0).tolist() == [CLEAR]


def test_a_pose_without_finite_numbers_is_clear_as_check_scene_reports_it(paper_cases):
    case, cl_zero, axis, offsets, machine, scene = paper_cases["paper"]
    poses = _poses(case, cl_zero[:12], axis[:12], offsets[:12] + np.array([0.0, 0.0, 630.0]))
    R = poses.platform2machine.copy()
    R[3] = np.nan
    poses = PoseSamples(R, poses.platform_origin, poses.table_offset, poses.cl_machine, poses.cl_workpiece, poses.axis)
    want, got, _ = _both(case, scene, machine, poses)
    assert want[3] == CLEAR and np.array_equal(got, want) and (want != CLEAR).sum() >= 6


def test_offset_invariant_pairs_are_the_platform_and_table_borne_ones(paper_cases):
    """Platform-borne (platform, spindle, holder, shank, ball) against table-borne (table,
    fixture, part; the paper case's stock has no pieces of its own), less the allowed
    contact ball-part."""
    scene = paper_cases["paper"][5]
    want = {f"{a}-{b}" for a in ("platform", "spindle", "holder", "shank", "ball") for b in ("table", "fixture", "part")}
    assert set(offset_invariant_pairs(scene)) == want - {"ball-part"}


def test_unknown_invariant_pair_is_refused(paper_cases):
    case, cl_zero, axis, offsets, machine, scene = paper_cases["cap"]
    with pytest.raises(ValueError, match="not checked pairs"):
        clear_status(scene, machine, _poses(case, cl_zero[:2], axis[:2], offsets[:2]), tolerances=case.tolerances,
                     invariant=("ball-part",))
