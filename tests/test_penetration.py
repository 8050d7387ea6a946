"""Penetration depth of mesh bodies (issue 19 item 4): the minimum translation distance.

Independent answers: hand-derived depths of boxes and cylinders pushed into each
other; the separating-axis theorem for two boxes (exact for polytopes); for curved
shapes a numerical minimisation of the Minkowski support function
``D = min_|n|=1 h_A(n) + h_B(-n)`` (the depth of two overlapping convex sets),
written here from the shapes' analytic support functions, sharing no code with
psk_verify.scene.penetration or FCL.
"""
from __future__ import annotations

from pathlib import Path

import fcl
import numpy as np
import pytest
import trimesh
from manifold3d import Manifold
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

from psk_verify.scene.bodies import MachineArrays
from psk_verify.io.scene_keys import scene_geometry_for
from psk_verify.io.case import load_case
from psk_verify.scene.convex import convex_decomposition, winding_inside
from psk_verify.io.meshes import load_mesh
from psk_verify.scene.penetration import BRACKET_MM, Solid, mtd_bounds
from psk_verify.scene.results import GJK_MARGIN_MM
from psk_verify.scene.world import Scene
from psk_verify.scene.check import check_scene
from psk_verify.geometry.rotations import minimal_rotation_from_z
from psk_verify.kinematics.motion import Motion, PoseSamples
from psk_verify.tolerances import DEFAULT_TOLERANCES as TOL  # the default record (issue 12: no signature defaults it)

ROOT = Path(__file__).resolve().parent.parent
EPA = 1e-5  # FCL's EPA against the reference (measured <= 4e-7 mm, docs/decisions.md)


# ----------------------------------------------------------------------------- independent reference
def _fib(n):
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    th = np.pi * (1 + 5 ** 0.5) * i
    return np.c_[np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)]


def h_points(V):
    return lambda n: np.max(np.atleast_2d(n) @ np.asarray(V).T, axis=1)


def h_cylinder(c, axis, r, half):
    def h(n):
        n = np.atleast_2d(n)
        an = n @ axis
        return n @ c + half * np.abs(an) + r * np.sqrt(np.clip(1 - an ** 2, 0, None))
    return h


def h_sphere(c, r):
    return lambda n: np.atleast_2d(n) @ c + r


def support_depth(hA, hB, samples=20000):
    """min over unit n of hA(n) + hB(-n): grid on the sphere, then Nelder-Mead from the best 8."""
    f = lambda n: hA(n) + hB(-n)  # noqa: E731
    D = _fib(samples)
    best = np.inf
    for i in np.argsort(f(D))[:8]:
        r = minimize(lambda x: f(x / np.linalg.norm(x))[0], D[i], method="Nelder-Mead",
                     options=dict(xatol=1e-10, fatol=1e-12, maxiter=4000))
        best = min(best, r.fun)
    return best


def sat_depth(VA, axesA, VB, axesB):
    """Exact MTD of two overlapping boxes (vertices, edge directions): the smallest overlap of
    their projections over face normals and edge cross products (separating-axis theorem)."""
    cands = list(axesA) + list(axesB) + [np.cross(a, b) for a in axesA for b in axesB]
    best = np.inf
    for n in cands:
        L = np.linalg.norm(n)
        if L < 1e-9:
            continue
        n = n / L
        pa, pb = VA @ n, VB @ n
        best = min(best, pa.max() - pb.min(), pb.max() - pa.min())
    return best


# ----------------------------------------------------------------------------- helpers
def bvh(mesh):
    g = fcl.BVHModel()
    g.beginModel(len(mesh.vertices), len(mesh.faces))
    g.addSubModel(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64))
    g.endModel()
    return g


def mesh_solid(mesh, R=np.eye(3), t=np.zeros(3)):
    s = Solid("mesh", mesh=mesh, geometry=bvh(mesh), reflex_angle=TOL.reflex_angle)
    s.place(R, np.asarray(t, float))
    return s


def prim(kind, dims, R=np.eye(3), t=np.zeros(3)):
    geom = {"cylinder": lambda: fcl.Cylinder(*dims), "box": lambda: fcl.Box(*dims),
            "sphere": lambda: fcl.Sphere(*dims), "capsule": lambda: fcl.Capsule(*dims)}[kind]()
    # (a capsule is only used against convex meshes here, where the EPA answer is returned
    # directly; its Solid kind matters only for support and point tests, which it never reaches)
    s = Solid(kind if kind != "capsule" else "cylinder", dims, geometry=geom, reflex_angle=TOL.reflex_angle)
    s.place(R, np.asarray(t, float))
    return s


def from_manifold(m):
    mm = m.to_mesh()
    return trimesh.Trimesh(np.asarray(mm.vert_properties, float)[:, :3], np.asarray(mm.tri_verts))


# ----------------------------------------------------------------------------- convex shapes
@pytest.mark.parametrize("kind", ["cylinder", "capsule", "box"])
@pytest.mark.parametrize("depth", [2.0, 5.0, 8.0])
def test_box_mesh_pushed_into_a_primitive_by_a_known_depth(kind, depth):
    """A 40 mm box mesh pushed along x into a cylinder (r 20, axis z), a capsule (r 20) or a
    box: the overlap along x is the depth (every other way out is longer than 20 mm)."""
    box = trimesh.creation.box(extents=[40, 40, 40])
    A = mesh_solid(box)
    dims = {"cylinder": (20.0, 60.0), "capsule": (20.0, 60.0), "box": (40.0, 40.0, 40.0)}[kind]
    B = prim(kind, dims, t=[20.0 + 20.0 - depth, 0.0, 0.0])
    b = mtd_bounds(A, B, tolerances=TOL)
    assert b.certified and abs(b.lower - depth) < EPA and abs(b.upper - depth) < EPA


def test_rotated_box_mesh_against_a_box_is_the_separating_axis_answer():
    rng = np.random.default_rng(7)
    box = trimesh.creation.box(extents=[30, 50, 70])
    checked = 0
    for _ in range(20):
        R = Rotation.random(random_state=rng).as_matrix()
        t = rng.normal(0, 12, 3)
        A = mesh_solid(box, R, t)
        B = prim("box", (40.0, 20.0, 60.0), t=[0.0, 0.0, 0.0])
        VA = box.vertices @ R.T + t
        VB = trimesh.creation.box(extents=[40, 20, 60]).vertices
        want = sat_depth(VA, R.T, VB, np.eye(3))
        assert want > 0  # the centres are within 12 mm: they overlap
        b = mtd_bounds(A, B, tolerances=TOL)
        assert abs(b.upper - want) < EPA and b.certified
        checked += 1
    assert checked == 20


@pytest.mark.parametrize("seed", range(3))
def test_convex_mesh_against_curved_shapes_is_the_support_function_minimum(seed):
    rng = np.random.default_rng(seed)
    box = trimesh.creation.box(extents=[60, 240, 150])  # the tall fixture's block
    for kind in ("cylinder", "sphere", "ellipsoid"):
        R1 = Rotation.random(random_state=rng).as_matrix()
        t1 = rng.normal(0, 5, 3)
        R2 = Rotation.random(random_state=rng).as_matrix()
        n = rng.normal(size=3)
        t2 = t1 + 40 * n / np.linalg.norm(n)
        A = mesh_solid(box, R1, t1)
        if kind == "cylinder":
            B = prim("cylinder", (50.0, 100.0), R2, t2)
            hB = h_cylinder(t2, R2[:, 2], 50.0, 50.0)
        elif kind == "sphere":
            B = prim("sphere", (30.0,), R2, t2)
            hB = h_sphere(t2, 30.0)
        else:  # the part: semi-axes (25, 50, 20); h(n) = c.n + |diag(a) R^T n|
            ax = np.array([25.0, 50.0, 20.0])
            B = Solid("ellipsoid", ax, geometry=fcl.Ellipsoid(*ax), reflex_angle=TOL.reflex_angle)
            B.place(R2, t2)
            hB = lambda n, R2=R2, t2=t2: np.atleast_2d(n) @ t2 + np.linalg.norm((np.atleast_2d(n) @ R2) * ax, axis=1)  # noqa: E731
        want = support_depth(h_points(box.vertices @ R1.T + t1), hB)
        assert want > 0
        b = mtd_bounds(A, B, tolerances=TOL)
        assert b.certified and abs(b.upper - want) < EPA


# ----------------------------------------------------------------------------- non-convex meshes
def _l_shape():
    return from_manifold(Manifold.cube((100, 20, 20)) + Manifold.cube((20, 100, 20)))


def test_l_shape_decomposes_exactly_and_bounds_its_depth():
    """An L of two 20 mm bars. A 10 mm cube in the corner square [10,20]^2 x [5,15]
    leaves the L by the diagonal (10, 10): MTD = 10 sqrt 2 (hand: leaving the x-bar needs
    y >= 20, leaving the y-bar x >= 20, up or down needs 15), while the deepest piece
    says 10: lower 10 <= 14.142 <= upper."""
    L = _l_shape()
    A = mesh_solid(L)
    dec = A.decomposition
    assert dec.exact and len(dec.parts) == 2
    B = prim("box", (10.0, 10.0, 10.0), t=[15.0, 15.0, 10.0])
    b = mtd_bounds(A, B, tolerances=TOL)
    true = 10 * np.sqrt(2)
    assert abs(b.lower - 10.0) < EPA
    assert true - EPA <= b.upper <= true + BRACKET_MM + EPA and not b.certified
    # in one bar only, pushed 7 mm through the top: the piece's own MTD frees the L: exact
    B.place(np.eye(3), np.array([50.0, 10.0, 18.0]))
    b = mtd_bounds(A, B, tolerances=TOL)
    assert b.certified and abs(b.upper - 7.0) < EPA


def test_shipped_meshes_decompose_into_their_convex_pieces():
    """The shipped solids are unions of convex pieces (meshes/make_meshes.py): spindle head
    = revolved body + motor box, holder = three revolved steps, fixture = base + riser
    (the jaws touch the riser: base, riser + jaws = 3 boxes after the cuts)."""
    for name, n in (("spindle_head.stl", 3), ("holder.stl", 3), ("fixture.stl", 3)):
        m = load_mesh(name, units="mm", file="c.toml", key="k")
        dec = convex_decomposition(m, reflex_angle=TOL.reflex_angle)
        assert dec.exact and len(dec.parts) == n, (name, dec.note)
        vol = sum(trimesh.convex.convex_hull(p).volume for p in dec.parts)
        assert abs(vol - m.volume) < 1e-6 * m.volume  # the pieces' hulls tile the solid
        # every mesh vertex lies in some piece, a point outside the hull in none
        assert all(dec.inside(v, 1e-6) for v in m.vertices[::17])
        assert not dec.inside(m.bounds[1] + 1.0, 1e-6)


def test_a_finely_curved_concavity_hits_the_piece_cap_and_keeps_inscribed_pieces():
    torus = trimesh.creation.torus(30, 10)
    dec = convex_decomposition(torus, max_parts=16, reflex_angle=TOL.reflex_angle)
    assert not dec.exact and "convex pieces" in dec.note
    for p in dec.parts:  # what is kept lies inside the solid: a valid lower-bound set
        c = p.mean(axis=0)
        assert winding_inside(torus.vertices, torus.faces, c)


# ----------------------------------------------------------------------------- the scene, tall fixture
TALL = ROOT / "cases" / "variants" / "tall-fixture.toml"


@pytest.fixture(scope="module")
def tall():
    case = load_case(str(TALL))
    m = MachineArrays.coerce(case.machine, case.workpiece_origin)
    return Scene(scene_geometry_for(case), m, tolerances=TOL), m


def _poses(m: MachineArrays, cl_p, t):
    """Poses of CL (frame P) with tool axis t, zero table offset (the case's ell and origin)."""
    cl_p = np.atleast_2d(np.asarray(cl_p, float))
    t = np.broadcast_to(np.asarray(t, float) / np.linalg.norm(t), cl_p.shape).copy()
    cl = cl_p + m.workpiece_origin
    return PoseSamples(minimal_rotation_from_z(t), cl + m.ell * t, np.zeros_like(cl), cl, cl_p, t)


def test_tall_fixture_spindle_pushed_into_the_block_by_known_depths(tall):
    """Tall block x 30..90, y +-120, z 0..150 (frame P); spindle a cylinder r 50 from 62.5 to
    130 mm above CL along t (ell 150, platform plate 20 mm).

    Vertical tool at CL_P = (-20 + d, 0, 30): the spindle's side crosses the face x = 30 by d;
    its lowest point, 92.5, is 57.5 below the top: MTD = d.
    Tilted 15 deg toward +x (t = (sin a, 0, cos a)): the farthest point in +x is the upper rim
    p = CL + 130 t + 50 (cos a, 0, -sin a) (z_P = 20 + 125.57 - 12.94 = 132.6, inside the face),
    so with CL_x = 30 + d - 130 sin a - 50 cos a the overlap along x is d; lifting it off the
    top takes > 60 mm: MTD = d. (The old triangle contacts read -2.52/-6.45/-10.06 for such
    2/5/8 mm overlaps, issue 19.)"""
    sc, m = tall
    d = np.array([2.0, 5.0, 8.0])
    st = _poses(m, np.c_[-20.0 + d, np.zeros(3), np.full(3, 30.0)], [0.0, 0.0, 1.0])
    got = sc.distances(st, ["spindle-fixture"])[:, 0]
    np.testing.assert_allclose(got, -d - GJK_MARGIN_MM, atol=EPA)
    a = np.radians(15.0)
    cx = 30.0 + d - 130 * np.sin(a) - 50 * np.cos(a)
    st = _poses(m, np.c_[cx, np.zeros(3), np.full(3, 20.0)], [np.sin(a), 0.0, np.cos(a)])
    got = sc.distances(st, ["spindle-fixture"])[:, 0]
    np.testing.assert_allclose(got, -d - GJK_MARGIN_MM, atol=EPA)


def test_tall_fixture_platform_on_the_block_by_known_depths(tall):
    """Vertical tool at CL_P = (-40, 0, 20 - d): the platform plate (r 230, 20 thick, lower
    face 130 above CL) covers the block's whole top (at x = 90 it reaches |y| <= 189 > 120)
    and sits d below its top z = 150; the spindle (x <= 10) misses the block. MTD = d
    (sideways is > 100 mm)."""
    sc, m = tall
    d = np.array([2.0, 5.0, 8.0])
    st = _poses(m, np.c_[np.full(3, -40.0), np.zeros(3), 20.0 - d], [0.0, 0.0, 1.0])
    got = sc.distances(st, ["platform-fixture", "spindle-fixture"])
    np.testing.assert_allclose(got[:, 0], -d - GJK_MARGIN_MM, atol=EPA)
    assert np.all(got[:, 1] > 0)


def test_tall_fixture_tilted_platform_is_the_support_function_minimum(tall):
    """Tilted platforms dipping into the block: the scene against the independent minimum."""
    sc, m = tall
    plate = next(p for p in sc.others if p.body == "platform")
    fix = next(p for p in sc.others if p.body == "fixture")
    r, L = plate.dims
    for tilt, cx, cz in ((10.0, -150.0, 20.0), (20.0, -170.0, 22.0), (25.0, -120.0, 15.0)):
        a = np.radians(tilt)
        t = np.array([np.sin(a), 0.0, np.cos(a)])
        st = _poses(m, [[cx, 0.0, cz]], t)
        got = sc.distances(st, ["platform-fixture"])[0, 0]
        R = minimal_rotation_from_z(t[None])[0]
        cl = np.array([cx, 0.0, cz])  # frame P: the block's coordinates
        centre = cl + m.ell * t + R @ plate.t_local
        want = support_depth(h_points(np.asarray(fix.mesh.vertices)), h_cylinder(centre, R @ plate.R_local[:, 2], r, L / 2))
        assert want > 1.0, tilt  # these poses do overlap
        assert abs(got - (-want - GJK_MARGIN_MM)) < EPA, (tilt, got, want)


def test_tall_fixture_tilted_spindle_over_the_top_edge_is_the_support_function_minimum(tall):
    """Spindles leaning into the block with their upper rim above its top (z 150): the deepest
    point is no longer one face's, and FCL's triangle contacts read -26.00 and -35.37 mm at the
    2nd and 3rd poses where the minimum is -24.83 and -30.26 (measured before this change)."""
    sc, m = tall
    fix = next(p for p in sc.others if p.body == "fixture")
    for tilt, cx, cz in ((15.0, -30.0, 40.0), (20.0, -35.0, 45.0), (25.0, -40.0, 35.0)):
        a = np.radians(tilt)
        t = np.array([np.sin(a), 0.0, np.cos(a)])
        got = sc.distances(_poses(m, [[cx, 0.0, cz]], t), ["spindle-fixture"])[0, 0]
        # spindle: r 50 from 62.5 to 130 above CL along t, i.e. centre CL + 96.25 t, half length 33.75
        want = support_depth(h_points(np.asarray(fix.mesh.vertices)), h_cylinder(np.array([cx, 0.0, cz]) + 96.25 * t, t, 50.0, 33.75))
        assert abs(got - (-want - GJK_MARGIN_MM)) < EPA, (tilt, got, want)


def test_a_body_inside_a_mesh_is_a_collision_by_its_depth(tall):
    """Vertical tool at CL_P = (60, 0, 50): the holder (r 15, 22.5..62.5 above CL, so
    x 45..75, z 72.5..112.5) lies wholly inside the block; no triangle meets it (FCL's
    mesh distance is +15, to the faces x = 30 and 90). Its way out is 45 mm along x."""
    sc, m = tall
    st = _poses(m, [[60.0, 0.0, 50.0]], [0.0, 0.0, 1.0])
    got = sc.distances(st, ["holder-fixture"])[0, 0]
    assert abs(got - (-45.0 - GJK_MARGIN_MM)) < EPA
    r = check_scene(sc, None, Motion(st, m.ell, m.workpiece_origin, "pose"), sweep=False, tolerances=TOL)
    assert "collision:holder-fixture" in r.reasons.per_step()[0]
    md = r.summary()["mesh_depth"]
    assert md["measured"] >= 1 and md["certified"] == md["measured"]


def test_disjoint_convex_pieces_in_one_file_are_two_pieces():
    """No reflex edge, yet not convex: two boxes 100 mm apart must not become one hull."""
    b = trimesh.util.concatenate([trimesh.creation.box(extents=[10, 10, 10]),
                                  trimesh.creation.box(extents=[10, 10, 10]).apply_translation([100, 0, 0])])
    dec = convex_decomposition(b, reflex_angle=TOL.reflex_angle)
    assert dec.exact and len(dec.parts) == 2
    assert not dec.inside(np.array([50.0, 0.0, 0.0]))
    A = mesh_solid(b)
    B = prim("sphere", (3.0,), t=[50.0, 0.0, 0.0])  # between the boxes: apart, not inside a hull
    assert mtd_bounds(A, B, tolerances=TOL).upper == 0.0


def test_an_undecomposed_mesh_still_brackets_the_depth():
    """Above the face cap a mesh keeps no pieces: no lower bound (0), but the upper bound from
    its hull, push-out and bisection (FCL's triangle test and the winding number) still frees
    it. The L's corner cube: true MTD 10 sqrt 2. A 10 mm cube at (60, 10, 10), wholly inside
    the x bar (0..100 x 0..20 x 0..20), meeting no triangle: 15 mm out by +-y or +-z, 45 by x."""
    L = _l_shape()
    A = Solid("mesh", mesh=L, geometry=bvh(L), reflex_angle=TOL.reflex_angle)
    A.__dict__["decomposition"] = convex_decomposition(L, max_faces=4, reflex_angle=TOL.reflex_angle)  # as a too-large mesh would be
    A.place(np.eye(3), np.zeros(3))
    assert not A.exact and A.decomposition.parts == ()
    B = prim("box", (10.0, 10.0, 10.0), t=[15.0, 15.0, 10.0])
    b = mtd_bounds(A, B, tolerances=TOL)
    assert b.lower == 0.0 and 10 * np.sqrt(2) - EPA <= b.upper <= 20.0 + BRACKET_MM
    B.place(np.eye(3), np.array([60.0, 10.0, 10.0]))
    b = mtd_bounds(A, B, tolerances=TOL)
    assert b.lower == 0.0 and 15.0 - EPA <= b.upper <= 15.0 + 2 * BRACKET_MM


@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_tall_fixture_case_depths_are_the_support_function_minimum():
    """The case's own program (FK poses): at colliding steps of platform-, spindle- and
    holder-fixture the scene's value is minus the independent minimum (cylinder vs block)."""
    from psk_verify.verify import verify

    case = load_case(str(TALL))
    motion = verify(case, checks=()).motion()  # the kinematics' program; the scene is run here
    m = MachineArrays.coerce(case.machine, case.workpiece_origin)
    sc = Scene(scene_geometry_for(case), m, tolerances=TOL)
    r = check_scene(sc, None, motion, sweep=False, tolerances=TOL, keep_tables=True)
    fix = next(p for p in sc.others if p.body == "fixture")
    qf = sc.nL + sc.others.index(fix)
    for body in ("platform", "spindle", "holder"):
        piece = next(p for p in sc.others if p.body == body)
        q = sc.nL + sc.others.index(piece)
        col = r.column(f"{body}-fixture")
        hit = np.nonzero(col < 0)[0]
        assert len(hit) > 50, body
        for n in hit[np.linspace(0, len(hit) - 1, 4).astype(int)]:
            X = sc.transforms(PoseSamples(*(a[n:n + 1] for a in (motion.steps.platform2machine, motion.steps.platform_origin,
                                                                  motion.steps.table_offset, motion.steps.cl_machine,
                                                                  motion.steps.cl_workpiece, motion.steps.axis))))
            R, t = X.R[0, q], X.t[0, q]
            V = np.asarray(fix.mesh.vertices) @ X.R[0, qf].T + X.t[0, qf]
            want = support_depth(h_points(V), h_cylinder(t, R[:, 2], piece.dims[0], piece.dims[1] / 2))
            assert abs(col[n] - (-want - GJK_MARGIN_MM)) < EPA, (body, n, col[n], want)
    md = r.summary()["mesh_depth"]
    assert md["measured"] == md["certified"] > 0  # a convex block: every depth exact
