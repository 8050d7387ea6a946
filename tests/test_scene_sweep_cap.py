"""The between-step proof terminates for any move, within stated work caps (issue 19 item 2, issue 18).

Every verdict here is compared with an independent computation along the move:
an exact capsule (segment-segment) distance written in this file for the legs,
analytic heights of the ellipsoid for the shank, and dense sampling of the
per-pose scene check (itself tested against analytic distances in test_scene.py)
for every other pair.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from psk_verify.kinematics.motion import Motion, PoseSamples
from psk_verify.geometry.rotations import minimal_rotation_from_z
from psk_verify.scene.results import GJK_MARGIN_MM, LEG_PAIR_NAMES
from psk_verify.scene.world import Scene
from psk_verify.scene.check import check_scene
from psk_verify.tolerances import DEFAULT_TOLERANCES

from .helpers.scene_setup import CL0_Z, ELL, FLUTE, WO, geometry, motion, paper_machine, poses
from .helpers.timing import cpu_seconds

REPO = Path(__file__).resolve().parents[1]
TOL = DEFAULT_TOLERANCES
LEG_PAIRS = [(j, k) for j in range(6) for k in range(j + 1, 6)]
# SPEC 6: horizontal offset of every leg, and the platform plane below the base at the zero pose
OFFSET, DROP = 161.484, 577.861


# ----------------------------------------------------------------------------- independent geometry
def capsule_axes_distance(p1, q1, p2, q2):
    """Exact distance of two segments and whether the closest points are interior to both.

    Written independently of psk_verify.geometry: the squared distance is a convex
    quadratic on [0, 1]^2, so its minimum is the unconstrained critical point when
    it lies inside, else on an edge, where it is a point-to-segment distance.
    """
    u, v, w = q1 - p1, q2 - p2, p1 - p2
    a, b, c, d, e = u @ u, u @ v, v @ v, u @ w, v @ w
    den = a * c - b * b
    best, interior = np.inf, False
    if den > 1e-12 * a * c:
        s, t = (b * e - c * d) / den, (a * e - b * d) / den
        if 0 < s < 1 and 0 < t < 1:
            best, interior = float(np.linalg.norm(w + s * u - t * v)), True

    def point_seg(p, o, dvec):
        f = np.clip((p - o) @ dvec / (dvec @ dvec), 0.0, 1.0)
        return float(np.linalg.norm(p - o - f * dvec))

    edge = min(point_seg(p1, p2, v), point_seg(q1, p2, v), point_seg(p2, p1, u), point_seg(q2, p1, u))
    if edge < best:
        return edge, False
    return best, interior


def dense_poses(mo: Motion, step: int, k: int) -> PoseSamples:
    return mo.between(np.full(k, step), np.linspace(0.0, 1.0, k))


def legs_at(m, st_: PoseSamples) -> np.ndarray:
    """Platform joints A_j (k, 6, 3) from the poses, by hand: A = p + R a."""
    return st_.platform_origin[:, None, :] + np.einsum("kij,lj->kli", st_.platform2machine, m.platform_joints)


def dense_capsule_clearance(m, st_: PoseSamples):
    """(k, 15) capsule clearance of the legs [B_j, A_j] and (k, 15) interior flags."""
    A = legs_at(m, st_)
    B = np.asarray(m.base_joints, float)
    out = np.empty((len(A), 15))
    inner = np.zeros((len(A), 15), bool)
    for i in range(len(A)):
        for c, (j, k) in enumerate(LEG_PAIRS):
            d, inn = capsule_axes_distance(B[j], A[i, j], B[k], A[i, k])
            out[i, c], inner[i, c] = d - m.leg_diameter, inn
    return out, inner


def move_codes(r, step: int = 1) -> set[str]:
    return set(r.reasons.per_step()[step])


def pair_flagged(codes: set[str], pair: str) -> bool:
    a, b = pair.split("-")
    legs = a.startswith("leg") and b.startswith("leg")
    return any(c in codes for c in (f"swept:{pair}", f"unproven:{pair}", f"collision:{pair}",
                                     f"leg_leg:{a[3:]}-{b[3:]}" if legs else ""))


# ----------------------------------------------------------------------------- the 360 mm retract
def test_paper_retract_of_360_mm_finishes_and_agrees_with_dense_capsules():
    """Legs 648 -> 312 mm (SPEC 6 hand values); the old bound was infinite here (phi = inf, > 60 s)."""
    m = paper_machine()
    z0 = CL0_Z - WO[2] - 50.0  # CL 50 mm below CL0 (frame P)
    st0 = poses(np.array([[0.0, 0.0, z0], [0.0, 0.0, z0 + 360.0]]))
    A = legs_at(m, st0)
    lengths = np.linalg.norm(A - m.base_joints, axis=-1)
    for dz, L in zip((-50.0, 310.0), lengths):
        np.testing.assert_allclose(L, np.hypot(OFFSET, DROP - dz), atol=2e-3)
    assert lengths[0, 0] == pytest.approx(648.295, abs=2e-3) and lengths[1, 0] == pytest.approx(312.772, abs=2e-3)
    sc = Scene(geometry(m), m, tolerances=TOL)
    assert np.all(np.isfinite(sc.displacement_bounds(motion(st0))))
    t = cpu_seconds()
    r = check_scene(sc, m, motion(st0), tolerances=TOL)
    assert cpu_seconds() - t < 30.0  # CPU, not wall: bounded work, whatever the load
    assert r.reasons.per_step() == ((), ()) and r.sweep.unproven_moves == () and r.notes == ()
    assert r.sweep.items <= TOL.sweep_items_per_move
    # independent dense check along the move: legs as exact capsules (clear everywhere) ...
    dense = dense_poses(motion(st0), 1, 721)  # every 0.5 mm
    cap, _ = dense_capsule_clearance(m, dense)
    assert cap.min() > 50.0
    # ... and the tool: vertical, its lowest non-cutting point is the shank face 7.5 mm above CL,
    # above the ellipsoid's top (z = 20) from the first instant on
    assert z0 + FLUTE > 20.0
    # the per-pose check agrees at every sample (no pair below 0)
    assert sc.distances(dense_poses(motion(st0), 1, 91)).min() > 0.0


# ----------------------------------------------------------------------------- long moves: clear only when dense agrees
def shank_face_clearance(xs: np.ndarray, zc: float) -> float:
    """Lowest height of the vertical shank's face (radius 2.5, 7.5 mm above CL) above the
    ellipsoid (25, 50, 20) along CL = (x, 0, zc), from the ellipsoid's heights under the disk."""
    u, v = np.meshgrid(np.linspace(-2.5, 2.5, 41), np.linspace(-2.5, 2.5, 41))
    keep = u ** 2 + v ** 2 <= 2.5 ** 2
    u, v = u[keep], v[keep]
    X = xs[:, None] + u[None, :]
    Y = np.broadcast_to(v[None, :], X.shape)
    arg = 1.0 - (X / 25.0) ** 2 - (Y / 50.0) ** 2
    top = np.where(arg > 0, 20.0 * np.sqrt(np.clip(arg, 0.0, None)), -np.inf)
    return float(zc + FLUTE - top.max())


@pytest.mark.parametrize("face_above_top", [0.1, 0.02, -0.05, -3.0])
def test_long_move_over_the_part_is_clear_only_when_the_dense_check_agrees(face_above_top):
    """A 400 mm move across the crown, shank face ``face_above_top`` above z = 20 at x = 0."""
    zc = 20.0 + face_above_top - FLUTE
    cl = np.array([[-200.0, 0.0, zc], [200.0, 0.0, zc]])
    m = paper_machine()
    g = geometry(m, extra={"machine": {"clearance": 0.0}})
    sc = Scene(g, m, tolerances=TOL)
    r = check_scene(sc, m, motion(poses(cl)), tolerances=TOL)
    xs = np.linspace(-200.0, 200.0, 8001)  # 0.05 mm
    truth = shank_face_clearance(xs, zc)
    assert truth == pytest.approx(face_above_top, abs=1e-6)  # the disk's centre passes over the top
    codes = move_codes(r)
    assert r.reasons.per_step()[0] == ()
    if truth > 0:
        assert codes == set(), codes  # proven clear, within the cap
    else:
        assert "swept:shank-part" in codes
    assert not any(c.startswith("unproven:") for c in codes)
    # every pair the proof calls clear is clear at dense samples of the per-pose check
    dense = sc.distances(dense_poses(motion(poses(cl)), 1, 801))
    for c, pair in enumerate(sc.pairs):
        if not pair_flagged(codes, pair):
            assert dense[:, c].min() >= -(TOL.sweep_mm + GJK_MARGIN_MM), pair


@pytest.mark.parametrize("face_above_top", [40.0, 15.0, 1.0, -1.0])
def test_long_move_under_legs_interpolation_terminates_and_agrees_with_dense_sampling(face_above_top):
    """Legs model (FK of linear leg lengths, first-order bounds): a 300 mm move that also
    tilts the tool by 20 deg, across the crown; the verdict matches dense sampling. The
    legs path sags below the chord (a 1 mm chord clearance is a 12.7 mm penetration,
    15 mm is 1.03 mm clear), so only the sampled truth decides the expectation."""
    from psk_verify.scene.bodies import MachineArrays
    from psk_verify.kinematics.hexapod import forward_kinematics

    from .helpers.machines import paper_machine as core_machine

    cm = core_machine()
    m = MachineArrays.coerce(cm, WO)
    zc = 20.0 + face_above_top - FLUTE
    t = np.array([[np.sin(np.radians(10)), 0.0, np.cos(np.radians(10))], [-np.sin(np.radians(10)), 0.0, np.cos(np.radians(10))]])
    # both ends far off the part (|x| = 150), so only the move can touch it
    st0 = poses(np.array([[-150.0, 0.0, zc], [150.0, 0.0, zc]]), t)
    L = np.linalg.norm(st0.platform_joints(m.platform_joints) - m.base_joints, axis=-1)

    def legs_to_poses(Lk, seed):
        sol = forward_kinematics(cm, Lk, st0.platform2machine[seed], st0.platform_origin[seed], tol=DEFAULT_TOLERANCES)
        assert np.all(sol.converged)
        return sol.platform2machine, sol.platform_origin

    mo = Motion(st0, ELL, WO, "legs", legs_to_poses, L)
    sc = Scene(geometry(m, extra={"machine": {"clearance": 0.0}}), m, tolerances=TOL)
    r = check_scene(sc, m, mo, tolerances=TOL)
    codes = move_codes(r)
    dense_st = dense_poses(mo, 1, 401)
    dense = sc.distances(dense_st)
    c = sc.pairs.index("shank-part")
    assert r.reasons.per_step()[0] == () and not any(x.startswith("unproven:") for x in codes)
    truth = dense[:, c].min()
    assert abs(truth) > 0.5  # well clear of the first-order error on both sides
    assert ("swept:shank-part" in codes) == (truth < 0)
    for k, pair in enumerate(sc.pairs):
        if not pair_flagged(codes, pair):
            assert dense[:, k].min() >= -(TOL.sweep_mm + GJK_MARGIN_MM), pair


# ----------------------------------------------------------------------------- the cap
def test_a_move_left_open_at_the_cap_fails_with_a_note_and_the_run_goes_on():
    """The 0.05 mm grazing move needs a few hundred items: with a cap of 50 it is not proven,
    so it reads unproven (never clear), with a note; the next move is still judged."""
    zc = 20.05 - FLUTE
    cl = np.array([[-40.0, 0.0, zc], [40.0, 0.0, zc], [0.0, 0.0, zc - 10.0]])  # the last step buries the shank
    m = paper_machine()
    g = geometry(m, extra={"machine": {"clearance": 0.0}})
    full = check_scene(g, m, motion(poses(cl)), tolerances=TOL)
    assert full.reasons.per_step()[1] == () and full.sweep.unproven_moves == ()
    capped = check_scene(g, m, motion(poses(cl)), tolerances=replace(TOL, sweep_items_per_move=50))
    assert "unproven:shank-part" in capped.reasons.per_step()[1]
    assert all(c.startswith("unproven:") for c in capped.reasons.per_step()[1])
    assert not capped.ok[1]
    assert capped.sweep.unproven_moves == (1,) and not capped.sweep.total_cap_reached
    assert len(capped.notes) == 1 and "not finished on 1 move(s)" in capped.notes[0] and "unproven" in capped.notes[0]
    assert "collision:shank-part" in capped.reasons.per_step()[2]  # the run went on
    s = json.loads(json.dumps(capped.summary()))
    assert s["sweep"]["unproven_moves"] == 1 and s["sweep"]["items_per_move_cap"] == 50
    # the program's cap: once it is spent, every open move is unproven
    total = check_scene(g, m, motion(poses(cl)), tolerances=replace(TOL, sweep_items_total=10))
    assert total.sweep.total_cap_reached and total.sweep.items <= 10
    assert "unproven:shank-part" in total.reasons.per_step()[1]


# ----------------------------------------------------------------------------- property: any move
def _pose(cl_p, tilt_deg, azimuth_deg, twist_deg):
    tl, az, tw = np.radians([tilt_deg, azimuth_deg, twist_deg])
    t = np.array([np.sin(tl) * np.cos(az), np.sin(tl) * np.sin(az), np.cos(tl)])
    c, s = np.cos(tw), np.sin(tw)
    Rt = minimal_rotation_from_z(t[None])[0]
    R = Rt @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])  # twist about the tool axis
    return R, np.asarray(cl_p, float)


_moves = st.tuples(
    st.tuples(st.floats(-80, 80), st.floats(-80, 80), st.floats(-10, 120)),  # start CL in P
    st.floats(0.0, 1.0),  # length fraction (0 .. 700 mm, cubed: short moves are common too)
    st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)),  # direction
    st.tuples(st.floats(0, 35), st.floats(0, 360), st.floats(-30, 30)),  # start tilt, azimuth, twist
    st.tuples(st.floats(0, 35), st.floats(0, 360), st.floats(-30, 30)),  # end
    st.sampled_from([30.0, 95.0]),  # leg diameter (95: platform-side pairs 8.5 mm apart at rest)
)

PROPERTY_CAP = 3000


@settings(max_examples=int(os.environ.get("PSK_SWEEP_EXAMPLES", "100" if os.environ.get("PSK_SLOW") == "1" else "12")),
          deadline=None,
          suppress_health_check=[HealthCheck.too_slow], print_blob=True)
@given(_moves)
@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_property_the_proof_terminates_within_its_cap_and_never_calls_a_collision_clear(move):
    start, frac, direction, e0, e1, leg_d = move
    dirv = np.asarray(direction, float)
    if np.linalg.norm(dirv) < 1e-3:
        dirv = np.array([1.0, 0.0, 0.0])
    length = 700.0 * frac ** 3
    p0 = np.asarray(start, float)
    p1 = p0 + length * dirv / np.linalg.norm(dirv)
    (R0, c0), (R1, c1) = _pose(p0, *e0), _pose(p1, *e1)
    R = np.stack([R0, R1])
    cl_p = np.stack([c0, c1])
    cl = cl_p + WO
    st_ = PoseSamples(R, cl + ELL * R[:, :, 2], np.zeros((2, 3)), cl, cl_p, R[:, :, 2].copy())
    m = paper_machine(leg_d)
    sc = Scene(geometry(m, extra={"machine": {"clearance": 0.0}}), m, tolerances=TOL)
    mo = Motion(st_, ELL, WO, "pose")
    tol = replace(TOL, sweep_items_per_move=PROPERTY_CAP, sweep_items_total=PROPERTY_CAP)
    t = cpu_seconds()
    r = check_scene(sc, m, mo, tolerances=tol, keep_tables=True)
    assert cpu_seconds() - t < 60.0
    assert r.sweep.items <= PROPERTY_CAP
    codes = move_codes(r)
    if r.sweep.unproven_moves:
        assert any(c.startswith("unproven:") for c in codes) and r.notes
    # dense sampling: the per-pose scene at 241 instants, and exact capsules for the legs
    dense_st = dense_poses(mo, 1, 241)
    dense = sc.distances(dense_st)
    ends = r.distance
    for c, pair in enumerate(sc.pairs):
        if pair_flagged(codes, pair) or ends[0, c] < 0:
            continue  # flagged at the move, or already colliding where it starts (reported at step 0)
        assert dense[:, c].min() >= -(TOL.sweep_mm + GJK_MARGIN_MM), (pair, float(dense[:, c].min()))
    cap, inner = dense_capsule_clearance(m, dense_st)
    for c, name in enumerate(LEG_PAIR_NAMES):
        pair = f"leg{name.split('-')[0]}-leg{name.split('-')[1]}"
        real_hit = inner[:, c] & (cap[:, c] < -(TOL.sweep_mm + GJK_MARGIN_MM))  # capsule = real shape there
        if np.any(real_hit) and ends[0, sc.pairs.index(pair)] >= 0:
            assert pair_flagged(codes, pair), (pair, float(cap[real_hit, c].min()))


# ----------------------------------------------------------------------------- whole runs in a subprocess
RUN_LIMIT_S = 180.0  # CPU seconds (was > 600 s for far rows); a regression fails here, not at a global timeout
HANG_LIMIT_S = 3600.0  # wall: only a hang, never a busy machine, reaches it

_RUNNER = textwrap.dedent(f"""
    import json, resource, subprocess, sys, time
    t = time.perf_counter()
    try:
        p = subprocess.run([sys.executable, "-m", "psk_verify", "run", *sys.argv[1:], "--quiet"],
                           capture_output=True, text=True, timeout={HANG_LIMIT_S})
        rc, err = p.returncode, p.stderr[-2000:]
    except subprocess.TimeoutExpired:
        rc, err = None, "timed out"
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    print(json.dumps({{"rc": rc, "s": ru.ru_utime + ru.ru_stime, "wall_s": time.perf_counter() - t, "stderr": err,
                      "rss_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024}}))
""")


def _run(tmp_path: Path, case: Path, cl_rows: list[str]) -> tuple[dict, dict, list[str]]:
    cl = tmp_path / "path.csv"
    cl.write_text("x,y,z,i,j,k\n" + "\n".join(cl_rows) + "\n")
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    p = subprocess.run([sys.executable, "-c", _RUNNER, str(case), "--toolpath", str(cl), "--out", str(out)],
                       capture_output=True, text=True, env=env, timeout=HANG_LIMIT_S + 60)
    assert p.returncode == 0, p.stderr
    run = json.loads(p.stdout.strip().splitlines()[-1])
    print(case.name, {k: run[k] for k in ("rc", "s", "rss_mb")})
    assert run["rc"] is not None, f"psk-verify did not finish within {HANG_LIMIT_S} s"
    summary = json.loads((out / "summary.json").read_text())
    rows = (out / "program.csv").read_text().splitlines()
    return run, summary, rows


@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_cl_rows_ten_thousand_km_apart_finish_quickly_with_bounded_memory(tmp_path):
    """Issue 18: two rows at -/+1e7 mm ran > 600 s (scene sweep and cut contacts sampled the
    2e7 mm move). All checks on: exit 1 within a bounded time and memory, with the reasons."""
    run, s, rows = _run(tmp_path, REPO / "cases" / "paper-ellipsoid-cap.toml",
                        ["-10000000,0,30,0,0,1", "10000000,0,30,0,0,1"])
    assert run["rc"] == 1, run["stderr"]
    assert run["s"] < RUN_LIMIT_S and run["rss_mb"] < 1500.0, run
    assert s["verdict"] == "fail" and s["failed_steps"] == 2
    assert any(k.startswith("stroke:") for k in s["failures"])
    # the move between them is either proven or says it is not: never a silent pass
    move = rows[2].split(",")
    header = rows[0].split(",")
    reasons = move[header.index("reasons")].split(";")
    sweep = s["scene"]["sweep"]
    if sweep["unproven_moves"]:
        assert any(c.startswith("unproven:") for c in reasons)
        assert any("not finished" in n for n in s["notes"])
    assert sweep["items"] <= DEFAULT_TOLERANCES.sweep_items_total


@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_twist_180_with_the_scene_finishes_with_bounded_memory(tmp_path):
    """Issue 18: ``twist_deg = 180`` with the scene took 14.9 GB for 12 steps."""
    text = (REPO / "cases" / "paper-ellipsoid-cap.toml").read_text()
    assert "platform_cone_deg = 45.0\n" in text
    case = tmp_path / "twist.toml"
    case.write_text(text.replace("platform_cone_deg = 45.0\n", "platform_cone_deg = 45.0\ntwist_deg = 180.0\n", 1))
    run, s, rows = _run(tmp_path, case, [f"{-10 + 2 * k},0,25,0,0,1" for k in range(12)])
    assert run["rc"] == 1, run["stderr"]
    assert run["s"] < RUN_LIMIT_S and run["rss_mb"] < 1500.0, run
    assert s["verdict"] == "fail" and s["failed_steps"] == 12 and s["steps"] == 12
    assert s["scene"]["sweep"]["items"] <= DEFAULT_TOLERANCES.sweep_items_total


# ----------------------------------------------------------------------------- the cut's body contacts
@pytest.mark.parametrize("half_length", [60.0, pytest.param(5.0e6, marks=pytest.mark.slow)])
def test_body_contacts_on_a_long_move_sample_only_near_the_stock_and_find_the_analytic_depth(half_length):
    """A move from x = -L to +L at CL z = R crosses a stock box of top 30 (both ends far
    outside it): the shank (from CL + 7.5) and the holder (from CL + 22.5) pass through it,
    penetrating 30 - 10 = 20 and 30 - 25 = 5 mm, at L = 60 mm as at L = 5e6 mm (issue 18:
    sampling followed the coordinates, 2e7 poses here), with a number of samples set by the
    stock's size over the 0.5 mm spacing."""
    from psk_verify.cut.stock import Stock
    from psk_verify.cut.contacts import contact_sample_plan, stock_reach_box
    from psk_verify.cut.simulate import simulate_cut
    from psk_verify.geometry.surface import Plane
    from psk_verify.geometry.tool import Tool
    from psk_verify.cut.zmap import ZMap

    from .helpers.cut_paths import motion_from_cl

    R = 2.5
    tool = Tool(radius=R)
    box = np.array([[-10.0, -20.0, -5.0], [16.0, 20.0, 30.0]])
    cl = np.array([[-half_length, 0.0, R], [half_length, 0.0, R]])
    mo = motion_from_cl(cl)
    t = cpu_seconds()
    res = simulate_cut(mo, Plane(((-40.0, -40.0), (40.0, 40.0)), 10.0), tool, Stock(box=box), TOL, workers=1)
    assert cpu_seconds() - t < 120.0
    assert res.shank_penetration_mm[1] == pytest.approx(30.0 - (R + tool.flute_length), abs=1e-9)
    assert res.holder_penetration_mm[1] == pytest.approx(30.0 - (R + tool.gauge_length), abs=1e-9)
    assert "collision:holder-stock" in res.step_reasons()[1] and "collision:shank-stock" in res.step_reasons()[1]
    assert res.step_reasons()[0] == [] or all("stock" not in c for c in res.step_reasons()[0])
    # the plan: samples only while CL is within reach of the material, at the stated spacing
    zmap = ZMap.over(box[0, :2], box[1, :2], 0.5, lambda X, Y: np.full(X.shape, 30.0))
    reach = tool.length_to_spindle_mm + 0.5 * tool.holder_diameter
    r_body = float(np.hypot(0.5 * tool.holder_diameter, tool.length_to_spindle_mm))
    lo, hi = stock_reach_box(zmap, None, r_body)
    assert np.all(lo[:2] <= box[0, :2] - r_body) and np.all(hi[:2] >= box[1, :2] + r_body) and hi[2] >= 30.0
    f_lo, f_hi, counts, _ = contact_sample_plan(mo, reach, 0.5, (lo, hi))
    inside = (hi[0] - lo[0]) / (2 * half_length)  # the fraction of the move over the reach box
    assert f_hi[1] - f_lo[1] == pytest.approx(min(1.0, inside), rel=1e-9)
    assert counts[1] <= np.ceil((hi[0] - lo[0]) / 0.5) + 2
    # a move that never comes near the material has no sample at all
    far = motion_from_cl(np.array([[-half_length, 500.0, R], [half_length, 500.0, R]]))
    assert contact_sample_plan(far, reach, 0.5, (lo, hi))[2].sum() == 0
