"""A mesh part through the cut (issue 13): the paper's cap case on the analytic ellipsoid and on
a fine mesh of it (our own mesher, tests/helpers/meshparts.py) give the same verdicts, and
numbers within the mesh's faceting error ``h`` (computed from the mesh: an upper bound of how
far it lies inside the analytic solid, which bounds ``|sd_mesh - sd_analytic|``), plus each
number's own stated bracket. The same on a planted gouge (CL points pushed into the part).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import trimesh

from psk_verify.io.case import load_case
from psk_verify.verify import load_toolpath, verify

from .helpers.meshparts import half_ellipsoid_latlong, inscribed_faceting_bound

ROOT = Path(__file__).resolve().parent.parent
CAP = ROOT / "cases" / "paper-ellipsoid-cap.toml"
AXES = (25.0, 50.0, 20.0)
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def parts(tmp_path_factory):
    """The mesh, its faceting bound, and the cap case's toolpath written to a CL file."""
    d = tmp_path_factory.mktemp("meshpart")
    V, F = half_ellipsoid_latlong(AXES, 90, 360)
    h = inscribed_faceting_bound(V, F, AXES)
    trimesh.Trimesh(V, F, process=False).export(str(d / "part.stl"))
    tp = load_toolpath(load_case(CAP))
    return d, h, np.asarray(tp.cl, float), np.asarray(tp.axis, float)


def _cases(d: Path, name: str, cl: np.ndarray, axis: np.ndarray):
    np.savetxt(d / f"{name}.csv", np.c_[cl, axis], delimiter=",", header="x,y,z,i,j,k", comments="", fmt="%.17g")
    src = CAP.read_text().split("[toolpath]")[0]
    # the region's margin fixed (else each estimates its own from its contact points)
    src = src + f'[toolpath]\nfile = "{name}.csv"\n\n[tolerance]\nregion_margin_mm = 0.5\n'
    (d / f"{name}-analytic.toml").write_text(src)
    (d / f"{name}-mesh.toml").write_text(src.replace('surface = "ellipsoid"\nsemi_axes = [25.0, 50.0, 20.0]',
                                                     'surface = "mesh"\ndesign_mesh = "part.stl"\ndesign_mesh_units = "mm"'))
    a = verify(load_case(d / f"{name}-analytic.toml"), checks=("cut",))
    m = verify(load_case(d / f"{name}-mesh.toml"), checks=("cut",))
    assert m.case.surface.kind == "mesh" and a.case.surface.kind == "ellipsoid"
    return a, m


def _same_within(a, m, h):
    ca, cm = a.cut, m.cut
    res = a.case.tolerances.gouge_resolution_mm
    # gouge: the ball's depth per move is 1-Lipschitz in the surface: within h (plus the search resolution)
    assert np.max(np.abs(ca.gouge_depth_mm - cm.gouge_depth_mm)) <= h + res + 1e-9
    assert abs(ca.max_gouge_mm - cm.max_gouge_mm) <= h + ca.max_gouge_error_mm + cm.max_gouge_error_mm + 1e-9
    # excess: each bracket holds its own truth; the truths differ by at most h
    (la, ha), (lm, hm) = ca.scallop_bounds_mm, cm.scallop_bounds_mm
    assert lm <= ha + h + 1e-9 and la <= hm + h + 1e-9, (ca.scallop_bounds_mm, cm.scallop_bounds_mm, h)
    assert abs(ca.zmap.max_excess_mm - cm.zmap.max_excess_mm) <= h + 1e-9
    assert abs(ca.zmap.max_gouge_mm - cm.zmap.max_gouge_mm) <= h + 1e-9


def test_cap_case_on_a_mesh_of_the_ellipsoid_matches_the_analytic_part(parts):
    d, h, cl, axis = parts
    assert 0 < h < 0.005
    a, m = _cases(d, "cap", cl, axis)
    assert a.verdict == m.verdict == "pass"
    assert dict(a.part_failures) == dict(m.part_failures) == {}
    assert not a.cut.gouge.any() and not m.cut.gouge.any()
    assert any("a mesh of 64800 triangles" in n for n in m.notes) and not any("mesh of" in n for n in a.notes)
    _same_within(a, m, h)
    # the report's deviation map: each drawn vertex coloured by its distance to the mesh, within h of the analytic one
    from psk_verify.geometry.surface import Ellipsoid
    from psk_verify.report.records import PART_MESH_FACES

    dm = m.cut.display_mesh(m.case.surface, max_faces=PART_MESH_FACES, decimals=3)
    dE = Ellipsoid(AXES).solid_signed_distance(dm.vertices)
    assert len(dm.vertices) > 1000 and np.all(dm.deviation >= dE - 1e-9) and np.all(dm.deviation - dE <= h + 1e-9)


def test_a_planted_gouge_is_found_on_both_parts_with_the_same_depths(parts):
    d, h, cl, axis = parts
    from psk_verify.geometry.surface import Ellipsoid

    cl = cl.copy()
    planted = np.arange(500, 505)
    dist, closest, _ = Ellipsoid(AXES).surface_signed_distance(cl[planted])
    u = (cl[planted] - closest) / dist[:, None]
    cl[planted] -= 0.2 * u  # 0.2 mm into the part along the surface normal
    a, m = _cases(d, "gouge", cl, axis)
    assert a.verdict == m.verdict == "fail"
    ga, gm = np.flatnonzero(a.cut.gouge), np.flatnonzero(m.cut.gouge)
    assert set(planted) <= set(ga) and set(planted) <= set(gm)
    # the moves into and out of the planted steps; any difference only where a depth is within h of the threshold
    thr = a.case.tolerances.gouge_mm
    differ = np.flatnonzero(a.cut.gouge != m.cut.gouge)
    assert np.all(np.abs(a.cut.gouge_depth_mm[differ] - thr) <= h + a.case.tolerances.gouge_resolution_mm)
    # the analytic depth of each move into a planted step, independently: the ball centre's path is the
    # straight chord between the CL points ("pose" interpolation), sampled densely against Eberly's distance
    R = a.case.tool.radius
    s = np.linspace(0.0, 1.0, 20001)[:, None]
    E = Ellipsoid(AXES)
    ref = np.array([R - E.surface_signed_distance(cl[k - 1] + s * (cl[k] - cl[k - 1]))[0].min() for k in planted])
    assert ref[0] == pytest.approx(0.2, abs=1e-9) and np.all(ref[1:] > 0.2)  # the chords between pushed points dip deeper
    res = a.case.tolerances.gouge_resolution_mm
    assert np.all(a.cut.gouge_depth_mm[planted] >= ref - 1e-5) and np.all(a.cut.gouge_depth_mm[planted] <= ref + res + 1e-5)
    assert np.all(np.abs(m.cut.gouge_depth_mm[planted] - ref) <= h + res + 1e-5)
    _same_within(a, m, h)
