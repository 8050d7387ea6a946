"""Collision scene: known answers, second methods, and the between-step guarantee."""
from __future__ import annotations

import fcl
import numpy as np
import pytest

from psk_verify.scene.bodies import (
    BODY_NAMES,
    LEG_PAIRS,
    MachineArrays,
    allowed_pairs,
    pair_name,
)
from psk_verify.geometry.segments import segment_distance
from psk_verify.kinematics.motion import Motion, PoseSamples
from psk_verify.geometry.rotations import minimal_rotation_from_z
from psk_verify.scene.results import GJK_MARGIN_MM, LEG_PAIR_NAMES
from psk_verify.scene.world import Scene
from psk_verify.scene.check import check_scene, eq34_disagreement
from psk_verify.scene.export import export_scene
from psk_verify.io.scene_files import write_scene
from psk_verify.tolerances import DEFAULT_TOLERANCES

TOL = DEFAULT_TOLERANCES  # the default record (issue 12: no signature defaults it)

from .helpers.scene_setup import CL0_Z, ELL, FLUTE, SURF, WO, Z_B, ZERO_CL_P, geometry, motion, paper_machine, poses


# ----------------------------------------------------------------------------- names and lists
def test_pair_names_follow_spec_order_and_allowed_list():
    assert pair_name("part", "spindle") == "spindle-part"
    assert pair_name("leg3", "leg1") == "leg1-leg3"
    allowed = allowed_pairs()
    assert {"leg1-base", "leg6-platform", "ball-part", "ball-stock", "shank-stock", "holder-stock"} <= allowed
    assert "shank-part" not in allowed and "holder-part" not in allowed and "spindle-part" not in allowed
    sc = Scene(geometry(), paper_machine(), tolerances=TOL)
    assert len([p for p in sc.pairs if p.count("leg") == 2]) == 15
    for p in sc.pairs:
        a, b = p.split("-")
        assert BODY_NAMES.index(a) < BODY_NAMES.index(b) and p not in allowed
    # the pairs the issue names are all checked
    need = [f"leg{j}-{b}" for j in range(1, 7) for b in ("spindle", "holder", "table", "fixture", "part")]
    need += [f"{a}-{b}" for a in ("platform", "spindle", "holder", "shank") for b in ("part", "fixture", "table")]
    need += ["base-platform"]
    assert set(need) <= set(sc.pairs)


# ----------------------------------------------------------------------------- the tolerance record
def test_the_scene_judges_with_the_record_it_is_given():
    """No signature defaults the record (issue 12, plan §5b): check_scene needs one, its
    ``gjk_margin_mm`` is the one taken off every FCL distance and reported, and a compiled
    Scene built with another margin is refused rather than silently used."""
    from dataclasses import replace

    m = paper_machine()
    mo = motion(poses(ZERO_CL_P))
    with pytest.raises(TypeError):
        check_scene(geometry(), m, mo)  # noqa: the missing record is the point
    wide = replace(TOL, gjk_margin_mm=0.5)
    r0 = check_scene(geometry(), m, mo, tolerances=TOL, sweep=False, keep_tables=True)
    r1 = check_scene(geometry(), m, mo, tolerances=wide, sweep=False, keep_tables=True)
    assert r0.summary()["gjk_margin_mm"] == TOL.gjk_margin_mm and r1.summary()["gjk_margin_mm"] == 0.5
    # FCL-measured pairs (exact, not a leg pair: legs are capsules first) move by the margins' difference
    legs = {f"leg{j}-leg{k}" for j in range(1, 7) for k in range(1, 7)}
    fcl_cols = [c for c, p in enumerate(r0.pairs) if r0.exact[0, c] and r1.exact[0, c] and p not in legs]
    assert fcl_cols
    np.testing.assert_allclose(r0.distance[0, fcl_cols] - r1.distance[0, fcl_cols], 0.5 - TOL.gjk_margin_mm, atol=1e-12)
    with pytest.raises(ValueError, match="other gjk_margin_mm"):
        check_scene(Scene(geometry(), m, tolerances=wide), m, mo, tolerances=TOL)
    # a record differing only in what the compiled scene does not use is accepted
    check_scene(Scene(geometry(), m, tolerances=TOL), m, mo, tolerances=replace(TOL, sweep_items_total=7), sweep=False)


# ----------------------------------------------------------------------------- zero pose
def test_zero_pose_paper_machine_leg_distances():
    m = paper_machine()
    r = check_scene(geometry(), m, motion(poses(ZERO_CL_P)), tolerances=TOL, keep_tables=True)
    cap_axes = r.leg_leg_capsule[0] + m.leg_diameter  # distance between the leg axes
    base_side = [LEG_PAIR_NAMES.index(p) for p in ("1-2", "3-4", "5-6")]
    plat_side = [LEG_PAIR_NAMES.index(p) for p in ("2-3", "4-5", "1-6")]
    # base-side pairs: nearest at the base joints, 2 * 300 * sin 15 deg apart
    np.testing.assert_allclose(cap_axes[base_side], 600 * np.sin(np.radians(15)), atol=1e-9)
    assert np.all(np.abs(cap_axes[base_side] - 155.0) < 0.5)
    # platform-side pairs: axes pass ~103.5 mm apart; brute force over both axes
    A = m.platform_joints + [0, 0, Z_B - 577.861]
    for c in plat_side:
        j, k = LEG_PAIRS[c]
        u = np.linspace(0, 1, 801)
        P = m.base_joints[j] + u[:, None] * (A[j] - m.base_joints[j])
        Q = m.base_joints[k] + u[:, None] * (A[k] - m.base_joints[k])
        dd = np.linalg.norm(P[:, None] - Q[None], axis=2)
        a, b = np.unravel_index(np.argmin(dd), dd.shape)
        ua = np.clip(u[a] + np.linspace(-2e-3, 2e-3, 801), 0, 1)
        ub = np.clip(u[b] + np.linspace(-2e-3, 2e-3, 801), 0, 1)
        P = m.base_joints[j] + ua[:, None] * (A[j] - m.base_joints[j])
        Q = m.base_joints[k] + ub[:, None] * (A[k] - m.base_joints[k])
        brute = np.min(np.linalg.norm(P[:, None] - Q[None], axis=2))
        assert abs(cap_axes[c] - brute) < 1e-3 and abs(cap_axes[c] - 103.5) < 0.1
    # real (flat-ended) shape never closer than the capsule; verdict clear
    assert np.all(r.leg_leg[0] >= r.leg_leg_capsule[0] - 1e-6)
    assert r.reasons.per_step() == ((),) and r.min_clearance[0] > 1.0


def test_eq34_disagreement_at_zero_pose_mirror_pairs():
    """Mirror-symmetric pairs: the infinite leg lines cross, eq 34 gives h = 0 and fails."""
    m = paper_machine()
    r = check_scene(geometry(), m, motion(poses(ZERO_CL_P)), tolerances=TOL)
    A = m.platform_joints + [0, 0, Z_B - 577.861]
    s = (A - m.base_joints) / np.linalg.norm(A - m.base_joints, axis=1)[:, None]
    h = []
    for j in (0, 2, 4):  # eq 34, literal signed, pairs (1,2), (3,4), (5,6)
        n = np.cross(s[j], s[j + 1])
        h.append(n @ (m.base_joints[j] - m.base_joints[j + 1]) / np.linalg.norm(n))
    h = np.array([h])
    np.testing.assert_allclose(h, 0.0, atol=1e-9)
    table = eq34_disagreement(h, r.leg_leg, m.leg_diameter)
    assert {p: sorted(v) for p, v in table["pairs"].items()} == {"1-2": ["eq34_only"], "3-4": ["eq34_only"], "5-6": ["eq34_only"]}
    assert table["counts"] == {"eq34_only": 3, "true_only": 0} and table["steps"] == {"eq34_only": 1, "true_only": 0}
    for c, p in enumerate(("1-2", "3-4", "5-6")):
        e = table["pairs"][p]["eq34_only"]
        assert (e["count"], e["first_step"], e["last_step"], e["worst"]["step"]) == (1, 0, 0, 0)
        assert e["worst"]["eq34_h"] == pytest.approx(h[0, c], abs=1e-12)
        assert e["worst"]["true_mm"] == pytest.approx(r.leg_leg[0, LEG_PAIR_NAMES.index(p)]) and e["worst"]["true_mm"] > 0


def test_thick_legs_collide_on_platform_side_pairs_only():
    m = paper_machine(leg_diameter=120.0)
    r = check_scene(geometry(m), m, motion(poses(ZERO_CL_P)), tolerances=TOL, keep_tables=True)
    legleg = sorted(c for c in r.reasons.per_step()[0] if c.startswith("leg_leg"))
    assert legleg == ["leg_leg:1-6", "leg_leg:2-3", "leg_leg:4-5"]
    # the capsule says the same (axes 103.5 apart < 120)
    assert np.all(r.leg_leg_capsule[0, [LEG_PAIR_NAMES.index(p) for p in ("2-3", "4-5", "1-6")]] < 0)
    # eq 34 never looks at these pairs: they appear as true_only rows
    h = np.zeros((1, 3))
    pairs = eq34_disagreement(h, r.leg_leg, m.leg_diameter)["pairs"]
    true_only = sorted(p for p, v in pairs.items() if "true_only" in v)
    assert true_only == ["1-6", "2-3", "4-5"]
    assert all(pairs[p]["true_only"]["worst"]["eq34_h"] is None for p in true_only)
    assert all(pairs[p]["true_only"]["worst"]["true_mm"] < 0 for p in true_only)


# ----------------------------------------------------------------------------- FCL cross-checks
def _rand_segments(rng, n):
    p1 = rng.uniform(-100, 100, (n, 3))
    p2 = rng.uniform(-100, 100, (n, 3))
    d1 = rng.normal(size=(n, 3))
    d2 = rng.normal(size=(n, 3))
    d1 /= np.linalg.norm(d1, axis=1)[:, None]
    d2 /= np.linalg.norm(d2, axis=1)[:, None]
    L1 = rng.uniform(20, 200, n)
    L2 = rng.uniform(20, 200, n)
    return p1, d1, L1, p2, d2, L2


def _obj(geom, centre, axis):
    return fcl.CollisionObject(geom, fcl.Transform(minimal_rotation_from_z(axis * np.sign(axis[2] + 1e-300)), centre))


def test_fcl_capsule_equals_exact_segment_distance():
    rng = np.random.default_rng(1)
    p1, d1, L1, p2, d2, L2 = _rand_segments(rng, 400)
    r = 15.0
    # the analytic capsule-capsule solver; with enable_signed_distance FCL uses GJK (~1e-5 mm)
    req = fcl.DistanceRequest()
    exact = segment_distance(p1, p1 + L1[:, None] * d1, p2, p2 + L2[:, None] * d2) - 2 * r
    got = []
    for i in range(len(p1)):
        a = _obj(fcl.Capsule(r, L1[i]), p1[i] + 0.5 * L1[i] * d1[i], d1[i])
        b = _obj(fcl.Capsule(r, L2[i]), p2[i] + 0.5 * L2[i] * d2[i], d2[i])
        got.append(fcl.distance(a, b, req, fcl.DistanceResult()))
    got = np.array(got)
    sep = exact > 0
    assert sep.sum() > 100
    assert np.max(np.abs(got[sep] - exact[sep])) < 1e-9


def test_cylinder_never_closer_than_capsule_and_equal_on_the_sides():
    """FCL's GJK on flat-ended cylinders, measured (3000 random pairs): never below the
    capsule; where the closest points lie on the sides it reads up to 1.5e-4 mm above
    the exact (capsule) value. Stated tolerance: 3e-4 mm."""
    rng = np.random.default_rng(2)
    p1, d1, L1, p2, d2, L2 = _rand_segments(rng, 600)
    r = 15.0
    req = fcl.DistanceRequest(enable_signed_distance=True)
    cap, s, t = segment_distance(p1, p1 + L1[:, None] * d1, p2, p2 + L2[:, None] * d2, return_params=True)
    cap = cap - 2 * r
    cyl = []
    for i in range(len(p1)):
        a = _obj(fcl.Cylinder(r, L1[i]), p1[i] + 0.5 * L1[i] * d1[i], d1[i])
        b = _obj(fcl.Cylinder(r, L2[i]), p2[i] + 0.5 * L2[i] * d2[i], d2[i])
        cyl.append(fcl.distance(a, b, req, fcl.DistanceResult()))
    cyl = np.array(cyl)
    sep = cap > 0
    below = np.max(cap[sep] - cyl[sep])  # how far FCL reads below the capsule (GJK error)
    assert below < 1e-9
    side = sep & (s > 1e-6) & (s < 1 - 1e-6) & (t > 1e-6) & (t < 1 - 1e-6)
    assert side.sum() > 20
    assert np.max(np.abs(cyl[side] - cap[side])) < 3e-4
    ends = sep & ~side
    assert np.any(cyl[ends] > cap[ends] + 1.0)  # flat ends: strictly farther somewhere


def test_overlapping_cylinders_signed_distance_not_minus_one():
    a = fcl.CollisionObject(fcl.Cylinder(15, 100), fcl.Transform())
    b = fcl.CollisionObject(fcl.Cylinder(15, 100), fcl.Transform(np.eye(3), np.array([20.0, 0, 0])))
    signed = fcl.distance(a, b, fcl.DistanceRequest(enable_signed_distance=True), fcl.DistanceResult())
    unsigned = fcl.distance(a, b, fcl.DistanceRequest(), fcl.DistanceResult())
    assert abs(signed - (-10.0)) < 1e-6  # penetration 30 - 20
    assert unsigned == -1.0  # the pitfall the scene avoids


def test_scene_leg_real_shape_matches_one_piece_cylinders():
    """Second method: the strut's stages against one FCL cylinder from B_j to A_j."""
    rng = np.random.default_rng(3)
    m = paper_machine()
    sc = Scene(geometry(), m, tolerances=TOL)
    n = 40
    t = np.c_[rng.normal(0, 0.35, (n, 2)), np.ones(n)]
    cl = ZERO_CL_P + np.c_[rng.uniform(-80, 80, (n, 2)), rng.uniform(-150, 150, n)]
    st = poses(cl, t)
    r = check_scene(sc, m, motion(st), sweep=False, tolerances=TOL, keep_tables=True)
    A = st.platform_joints(m.platform_joints)
    req = fcl.DistanceRequest(enable_signed_distance=True)
    worst_high = worst_low = 0.0
    for i in range(n):
        objs = []
        for j in range(6):
            v = A[i, j] - m.base_joints[j]
            L = np.linalg.norm(v)
            objs.append(_obj(fcl.Cylinder(15.0, L), m.base_joints[j] + 0.5 * v, -v / L))
        for c, (j, k) in enumerate(LEG_PAIRS):
            ref = fcl.distance(objs[j], objs[k], req, fcl.DistanceResult())
            worst_high = max(worst_high, r.leg_leg[i, c] - ref)
            worst_low = max(worst_low, ref - r.leg_leg[i, c])
    # GJK tolerance on both sides (see the cylinder test); the scene subtracts its margin
    assert worst_high < 3e-4 and worst_low < GJK_MARGIN_MM + 3e-4
    assert np.all(r.leg_leg >= r.leg_leg_capsule - 1e-9)


def test_ball_and_shank_against_analytic_distances():
    """Ball vs the ellipsoid (exact Eberly distance - R); shank bottom face above the top; ball vs table top."""
    rng = np.random.default_rng(4)
    m = paper_machine()
    sc = Scene(geometry(), m, tolerances=TOL)
    # ball centres around the cap, above z = 0 where the half-ellipsoid is the full one
    u = rng.uniform(0.2, 1.3, 30)
    w = rng.uniform(0, 2 * np.pi, 30)
    dirs = np.c_[np.sin(u) * np.cos(w), np.sin(u) * np.sin(w), np.cos(u)]
    base = dirs * np.array([25.0, 50.0, 20.0])
    cl = base + dirs * rng.uniform(3.0, 30.0, (30, 1))
    cl = cl[cl[:, 2] > 3.0]
    st = poses(cl)
    X = sc.transforms(st)
    ball = sc.nL + [p.body for p in sc.others].index("ball")  # the sphere piece
    part = sc.nL + [p.body for p in sc.others].index("part")
    raw = np.array([sc.fcl_distance(ball, part, X, i, ("t", i), raw=True) for i in range(len(cl))])
    got = np.array([sc.fcl_distance(ball, part, X, i, ("t", i)) for i in range(len(cl))])
    exact = SURF.solid_signed_distance(cl) - 2.5
    # FCL's GJK reads the ellipsoid high by up to ~1.3e-3 mm (measured); the scene's margin covers it
    assert np.all(raw >= exact - 1e-9) and np.all(raw - exact < 1.5e-3)
    assert np.all(got <= exact) and np.all(exact - got < GJK_MARGIN_MM)
    # vertical tool right above the top: shank's lower face at CL + 7.5, part top at z = 20
    z = np.array([15.0, 22.0, 31.5])
    d = sc.distances(poses(np.c_[np.zeros(3), np.zeros(3), z]), ["shank-part", "ball-table"])
    np.testing.assert_allclose(d[:, 0], z + FLUTE - 20.0, atol=GJK_MARGIN_MM + 1e-5)
    assert np.all(d[:, 0] <= z + FLUTE - 20.0)  # a lower bound
    table_top = -50.0  # fixture 50 mm below the part's flat base at z = 0
    np.testing.assert_allclose(d[:, 1], z - 2.5 - table_top, atol=GJK_MARGIN_MM + 1e-6)


# ----------------------------------------------------------------------------- known-step verdicts
def tall_fixture_case():
    """A 200 mm tall fixture beside the tool's path at CL z = -100 (P): the spindle
    (radius 50, lower face 62.5 above CL) reaches it where x + 50 > -45.3."""
    extra = {"machine": {"table": {"fixture_size": [90.6, 140.6, 200.0]}}}
    x = np.linspace(-250.05, -90.05, 161)
    cl = np.c_[x, np.zeros_like(x), np.full_like(x, -100.0)]
    return geometry(extra=extra), x, cl


def test_tall_fixture_collision_at_exactly_the_predicted_steps():
    g, x, cl = tall_fixture_case()
    m = paper_machine()
    r = check_scene(g, m, motion(poses(cl)), tolerances=TOL, keep_tables=True)
    gap = (-45.3 - (x + 50.0))  # spindle side to fixture face (vertical cylinder vs box side)
    hit = [i for i, rs in enumerate(r.reasons.per_step()) if "collision:spindle-fixture" in rs]
    assert hit == list(np.nonzero(gap < 0)[0]) and len(hit) == 6
    near = [i for i, rs in enumerate(r.reasons.per_step()) if "near_miss:spindle-fixture" in rs]
    assert near == list(np.nonzero((gap >= 0) & (gap < 1.0))[0]) and len(near) == 1
    col = r.column("spindle-fixture")
    ex = r.exact[:, r.pairs.index("spindle-fixture")]
    np.testing.assert_allclose(col[ex & (gap > -20)], gap[ex & (gap > -20)], atol=GJK_MARGIN_MM + 1e-6)
    # no other body pair fails along this path
    others = {c for rs in r.reasons.per_step() for c in rs if "spindle-fixture" not in c}
    assert others == set()


def test_shank_into_part_collision_and_near_miss_steps():
    """Vertical tool above the top of the part: shank-part distance = z + 7.5 - 20 exactly."""
    z = np.linspace(5.05, 30.05, 26)
    cl = np.c_[np.zeros_like(z), np.zeros_like(z), z]
    m = paper_machine()
    d = z + FLUTE - 20.0
    known = d[9]  # a step's known distance (1.55 mm); other pairs stay farther than that
    g = geometry(extra={"machine": {"clearance": float(known + 1e-3)}})
    r = check_scene(g, m, motion(poses(cl)), tolerances=TOL)
    coll = [i for i, rs in enumerate(r.reasons.per_step()) if "collision:shank-part" in rs]
    near = [i for i, rs in enumerate(r.reasons.per_step()) if "near_miss:shank-part" in rs]
    assert coll == list(np.nonzero(d < 0)[0])
    assert near == [8, 9] and near == list(np.nonzero((d >= 0) & (d < known + 1e-3))[0])
    # nothing else: ball-fixture is z - 2.5 >= 2.55, holder-part z + 2.5 (the ball in the
    # part is the cut, not a collision)
    assert {c.split(":")[1] for rs in r.reasons.per_step() for c in rs} == {"shank-part"}
    # clearance 0 turns near misses off
    r0 = check_scene(geometry(extra={"machine": {"clearance": 0.0}}), m, motion(poses(cl)), tolerances=TOL)
    assert not any(c.startswith("near_miss") for rs in r0.reasons.per_step() for c in rs)
    assert [i for i, rs in enumerate(r0.reasons.per_step()) if rs] == coll and all(
        set(rs) == {"collision:shank-part"} for rs in r0.reasons.per_step() if rs)


def test_swept_collision_between_clear_end_poses():
    """Straight move across the top at CL z = 10 (P): both ends clear, the shank
    (lower face at z = 17.5) cuts through the top (z = 20) on the way."""
    cl = np.array([[-40.0, 0.0, 10.0], [40.0, 0.0, 10.0]])
    m = paper_machine()
    g = geometry()
    ends = check_scene(g, m, motion(poses(cl)), sweep=False, tolerances=TOL)
    assert ends.reasons.per_step() == ((), ())
    r = check_scene(g, m, motion(poses(cl)), tolerances=TOL)
    assert r.reasons.per_step()[0] == () and "swept:shank-part" in r.reasons.per_step()[1]
    assert all(c.startswith("swept:") for c in r.reasons.per_step()[1])


@pytest.mark.parametrize("clear_by, swept", [(0.05, False), (-0.01, True)])
def test_sweep_guarantee_is_tight(clear_by, swept):
    """Crossing over the top with the shank's face ``clear_by`` above z = 20: a
    0.01 mm penetration midway between two steps 80 mm apart is found; a 0.05 mm
    clearance is proven safe (no false alarm)."""
    zc = 20.0 + clear_by - FLUTE
    cl = np.array([[-40.0, 0.0, zc], [40.0, 0.0, zc]])
    r = check_scene(geometry(extra={"machine": {"clearance": 0.0}}), paper_machine(), motion(poses(cl)), tolerances=TOL)
    assert ("swept:shank-part" in r.reasons.per_step()[1]) == swept
    assert r.reasons.per_step()[0] == ()


def test_paper_cap_like_path_is_clear():
    """Tilted tool (15 deg lead) on the ellipsoid's crown: no collision, no sweep."""
    u = np.linspace(-5, 5, 41)  # normal within 10 deg of +z: tool tilt 5..25 deg
    cc = np.c_[u, np.zeros_like(u), 20 * np.sqrt(1 - (u / 25) ** 2)]
    n = np.c_[cc[:, 0] / 625, np.zeros_like(u), cc[:, 2] / 400]
    n /= np.linalg.norm(n, axis=1)[:, None]
    cl = cc + 2.5 * n
    b = np.radians(15)
    t = np.c_[n[:, 0] * np.cos(b) + n[:, 2] * np.sin(b), np.zeros_like(u), n[:, 2] * np.cos(b) - n[:, 0] * np.sin(b)]
    r = check_scene(geometry(), paper_machine(), motion(poses(cl, t)), tolerances=TOL)
    assert all(rs == () for rs in r.reasons.per_step())
    assert np.all(r.min_clearance > 1.0)


# ----------------------------------------------------------------------------- export
def test_export_scene_places_bodies(tmp_path):
    import trimesh

    m = paper_machine()
    g = geometry()
    st = poses(np.array([[10.0, 5.0, 30.0]]), [0.2, 0.1, 1.0])
    sc = export_scene(g, m, st)
    names = {n.split("_")[0] for n in sc.graph.nodes_geometry}
    assert {"leg1", "leg6", "base", "platform", "spindle", "holder", "shank", "ball", "table", "fixture", "stock", "part"} <= names
    ball = [sc.geometry[sc.graph[n][1]] for n in sc.graph.nodes_geometry if n == "ball_0"][0]
    T, gname = sc.graph["ball_0"]
    centre = (T @ np.r_[ball.bounding_sphere.primitive.center, 1.0])[:3]
    np.testing.assert_allclose(centre, st.cl_machine[0], atol=1e-6)
    for suffix in (".glb", ".stl"):
        write_scene(sc, tmp_path / f"s{suffix}")
        back = trimesh.load(str(tmp_path / f"s{suffix}"))
        assert len(getattr(back, "geometry", {None: back})) >= 1


# ----------------------------------------------------------------------------- parallel axes, core record, legs model
def test_parallel_cylinders_exact_where_fcl_gjk_fails():
    from psk_verify.scene.world import parallel_cylinders

    e = np.array([0.0, 0.0, 1.0])
    # coaxial, 31 mm apart: FCL's GJK says 43.14 (the pitfall), the formula 31
    a = fcl.CollisionObject(fcl.Cylinder(15, 100), fcl.Transform())
    b = fcl.CollisionObject(fcl.Cylinder(15, 100), fcl.Transform(np.eye(3), np.array([0.0, 0, 131.0])))
    assert abs(fcl.distance(a, b, fcl.DistanceRequest(enable_signed_distance=True), fcl.DistanceResult()) - 31.0) > 10
    assert parallel_cylinders(np.r_[0, 0, -50.0], 100 * e, np.r_[0, 0, 81.0], 100 * e, 15, 15) == pytest.approx(31.0, abs=1e-12)
    # side by side (radial gap), diagonal (rim to rim), overlapping (penetration), reversed direction
    assert parallel_cylinders(np.zeros(3), 100 * e, np.r_[40.0, 0, 20], 50 * e, 15, 15) == pytest.approx(10.0)
    assert parallel_cylinders(np.zeros(3), 100 * e, np.r_[33.0, 0, 104], -50 * -e, 15, 15) == pytest.approx(5.0)
    assert parallel_cylinders(np.zeros(3), 100 * e, np.r_[20.0, 0, 20], 50 * e, 15, 15) == pytest.approx(-10.0)
    assert parallel_cylinders(np.zeros(3), 100 * e, np.r_[0.0, 0, 150], -40 * e, 15, 15) == pytest.approx(10.0)
    # not parallel: declined
    assert parallel_cylinders(np.zeros(3), 100 * e, np.r_[40.0, 0, 0], np.r_[0, 50.0, 50], 15, 15) is None
    # slightly off-axis FCL is right again: the formula agrees within its tilt allowance
    for off in (0.5, 3.0):
        b.setTransform(fcl.Transform(np.eye(3), np.array([off, 0, 131.0])))
        f = fcl.distance(a, b, fcl.DistanceRequest(enable_signed_distance=True), fcl.DistanceResult())
        assert f == pytest.approx(parallel_cylinders(np.r_[0, 0, -50.0], 100 * e, np.r_[off, 0, 81.0], 100 * e, 15, 15), abs=1e-6)


def test_scene_accepts_the_core_machine_record():
    from .helpers.machines import paper_machine as core_machine

    cm = core_machine()
    mine = paper_machine()
    arr = MachineArrays.coerce(cm, WO)
    np.testing.assert_allclose(arr.base_joints, mine.base_joints, atol=1e-9)
    np.testing.assert_allclose(cm.cl0, [0, 0, CL0_Z], atol=1e-3)
    r1 = check_scene(geometry(arr), arr, motion(poses(ZERO_CL_P)), tolerances=TOL)
    r2 = check_scene(geometry(mine), mine, motion(poses(ZERO_CL_P)), tolerances=TOL)
    np.testing.assert_allclose(r1.leg_leg, r2.leg_leg, atol=1e-9)


@pytest.mark.parametrize("model", ["pose", "legs"])
def test_displacement_bound_covers_the_sampled_motion(model):
    """Second method: dense sampling of every body's AABB corners along the move
    never moves farther than the bound (pose model: a proof; legs model: checked here)."""
    from psk_verify.kinematics.hexapod import forward_kinematics

    from .helpers.machines import paper_machine as core_machine

    cm = core_machine()
    m = MachineArrays.coerce(cm, WO)
    cl = np.array([[-30.0, -10.0, 40.0], [35.0, 20.0, 10.0], [0.0, 60.0, 60.0]])
    t = np.array([[0.3, -0.2, 1.0], [-0.25, 0.3, 1.0], [0.0, 0.0, 1.0]])
    st = poses(cl, t, off=[[0, 0, 0], [5.0, -3.0, 2.0], [5.0, -3.0, 2.0]])
    A = st.platform_joints(m.platform_joints)
    L = np.linalg.norm(A - m.base_joints, axis=-1)

    def legs_to_poses(Lk, seed):
        sol = forward_kinematics(cm, Lk, st.platform2machine[seed], st.platform_origin[seed], tol=DEFAULT_TOLERANCES)
        assert np.all(sol.converged)
        return sol.platform2machine, sol.platform_origin

    mo = Motion(st, ELL, WO, model, legs_to_poses, L)
    sc = Scene(geometry(m), m, tolerances=TOL)
    bound = sc.displacement_bounds(mo)
    s = np.linspace(0, 1, 201)
    for n in (1, 2):
        X = sc.transforms(mo.between(np.full(len(s), n), s))
        corners = np.stack([X.lo, X.hi], axis=0)  # box corners move with the body for rigid pieces
        for b, name in enumerate(sc.body_names):
            if name == "stock":
                continue
            q = sc.body_pieces[b]
            if name.startswith("leg"):
                pts = np.concatenate([X.seg0[:, q], X.seg1[:, q]], axis=1)  # stage axis ends
            else:
                pts = 0.5 * (corners[0][:, q] + corners[1][:, q])  # piece AABB centres
            moved = np.linalg.norm(pts - pts[:1], axis=-1).max()
            assert moved <= bound[n, b] + 1e-9, (model, n, name, moved, bound[n, b])


def test_summary_is_json_ready_and_names_the_nearest_pair():
    import json

    m = paper_machine(leg_diameter=120.0)
    r = check_scene(geometry(m), m, motion(poses(np.stack([ZERO_CL_P, ZERO_CL_P + [0, 0, -20.0]]))), eq34_signed=np.zeros((2, 3)), tolerances=TOL)
    s = json.loads(json.dumps(r.summary()))
    assert s["min_clearance"]["pair"] in ("leg2-leg3", "leg4-leg5", "leg1-leg6")
    assert s["min_clearance"]["value"] == pytest.approx(float(r.min_clearance.min()))
    assert s["failures"]["leg_leg:2-3"] == 2 and s["eq34_vs_true"]["counts"]["true_only"] == 6
    assert s["leg_leg_min"]["value"] >= s["leg_leg_min"]["capsule"]


def test_steps_without_a_pose_are_reported_nan_and_do_not_break_the_rest():
    z = np.array([30.0, 10.0, 30.0, 5.0])
    st = poses(np.c_[np.zeros(4), np.zeros(4), z])
    R = st.platform2machine.copy()
    R[1] = np.nan  # e.g. an unreachable step
    st = PoseSamples(R, st.platform_origin, st.table_offset, st.cl_machine, st.cl_workpiece, st.axis)
    r = check_scene(geometry(), paper_machine(), motion(st), tolerances=TOL, keep_tables=True)
    assert np.all(np.isnan(r.distance[1])) and r.reasons.per_step()[1] == ()
    assert r.reasons.per_step()[3] == ("collision:shank-part",)  # z + 7.5 - 20 < 0
    assert r.reasons.per_step()[0] == r.reasons.per_step()[2] == () and np.isfinite(r.min_clearance[[0, 2, 3]]).all()
    assert r.summary()["min_clearance"]["step"] == 3
