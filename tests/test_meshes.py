"""User meshes: loading checks, units, and scene distances against primitives."""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from psk_verify.errors import InputError
from psk_verify.io.meshes import SHIPPED_MESH_DIR, load_mesh
from psk_verify.scene.results import GJK_MARGIN_MM
from psk_verify.scene.world import Scene
from psk_verify.scene.check import check_scene

from .helpers.scene_setup import geometry, motion, paper_machine, poses
from psk_verify.tolerances import DEFAULT_TOLERANCES as TOL  # the default record (issue 12: no signature defaults it)

ROOT = Path(__file__).resolve().parent.parent


def _load(name, tmp_path, **kw):
    kw.setdefault("units", "mm")
    return load_mesh(str(name), file="case.toml", key="machine.table.fixture_mesh", case_dir=tmp_path, **kw)


def test_shipped_meshes_are_closed_solids_with_documented_bounds():
    bounds = {
        "spindle_head.stl": [[-50, -50, -87.5], [130, 50, -20]],
        "holder.stl": [[-20, -20, -127.5], [20, 20, -87.5]],
        "fixture.stl": [[-60, -80, -50], [60, 80, 0]],
    }
    for name, b in bounds.items():
        m = load_mesh(f"meshes/{name}", units="mm", file="c.toml", key="k", case_dir="/nonexistent")
        assert m.is_watertight and m.volume > 0
        np.testing.assert_allclose(m.bounds, b, atol=1e-6)
    # the holder is a solid of revolution: its volume against the profile's (Pappus), within faceting
    h = load_mesh("holder.stl", units="mm", file="c.toml", key="k")
    frusta = [(12, 12, 10), (12, 15, 10), (15, 15, 12), (20, 20, 8)]
    exact = sum(np.pi * L / 3 * (r0 * r0 + r0 * r1 + r1 * r1) for r0, r1, L in frusta)
    assert 0.995 * exact < h.volume < exact


def test_make_meshes_script_reproduces_the_shipped_files(tmp_path):
    import shutil

    shutil.copy(ROOT / "meshes" / "make_meshes.py", tmp_path / "make_meshes.py")
    subprocess.run([sys.executable, str(tmp_path / "make_meshes.py")], check=True, capture_output=True)
    for name in ("spindle_head.stl", "holder.stl", "fixture.stl"):
        a = trimesh.load(str(tmp_path / name))
        b = trimesh.load(str(SHIPPED_MESH_DIR / name))
        assert abs(a.volume - b.volume) < 1e-6 * b.volume and np.allclose(a.bounds, b.bounds)


def test_units_scale_and_must_be_stated(tmp_path):
    trimesh.creation.box(extents=[0.1, 0.2, 0.3]).export(str(tmp_path / "b.stl"))
    m = _load("b.stl", tmp_path, units="m")
    np.testing.assert_allclose(m.extents, [100, 200, 300], rtol=1e-6)
    with pytest.raises(InputError, match=r"case.toml: machine.table.fixture_mesh_units: .*state its units"):
        _load("b.stl", tmp_path, units=None)
    with pytest.raises(InputError, match="fixture_mesh_units: expected one of"):
        _load("b.stl", tmp_path, units="furlong")


def test_bad_meshes_are_refused_with_the_reason(tmp_path):
    box = trimesh.creation.box(extents=[10, 10, 10])
    open_box = trimesh.Trimesh(box.vertices, box.faces[:-1], process=False)
    open_box.export(str(tmp_path / "open.stl"))
    with pytest.raises(InputError, match="machine.table.fixture_mesh: .*not watertight"):
        _load("open.stl", tmp_path)
    assert _load("open.stl", tmp_path, watertight=False).is_watertight is False  # allowed where no solid is needed
    inverted = trimesh.Trimesh(box.vertices, box.faces[:, ::-1], process=False)
    inverted.export(str(tmp_path / "inv.stl"))
    with pytest.raises(InputError, match="non-positive volume"):
        _load("inv.stl", tmp_path)
    with pytest.raises(InputError, match="not found"):
        _load("missing.stl", tmp_path)
    (tmp_path / "x.step").write_text("ISO-10303-21;")
    with pytest.raises(InputError, match="unsupported format"):
        _load("x.step", tmp_path)
    (tmp_path / "junk.stl").write_bytes(b"\x00" * 10)
    with pytest.raises(InputError, match="junk.stl"):
        _load("junk.stl", tmp_path)


def test_glb_scene_is_flattened_with_node_transforms(tmp_path):
    sc = trimesh.Scene()
    sc.add_geometry(trimesh.creation.box(extents=[10, 10, 10]), transform=trimesh.transformations.translation_matrix([100, 0, 0]))
    sc.add_geometry(trimesh.creation.box(extents=[10, 10, 10]))
    (tmp_path / "two.glb").write_bytes(sc.export(file_type="glb"))
    m = _load("two.glb", tmp_path)
    np.testing.assert_allclose(m.bounds, [[-5, -5, -5], [105, 5, 5]], atol=1e-6)
    assert abs(m.volume - 2000.0) < 1e-6


def test_fixture_mesh_gives_the_primitive_box_distances(tmp_path):
    """Second method: the tall-fixture path against the same box as a mesh (BVH)."""
    trimesh.creation.box(bounds=[[-45.3, -70.3, -200.0], [45.3, 70.3, 0.0]]).export(str(tmp_path / "fix.stl"))
    x = np.linspace(-140.05, -90.05, 51)
    cl = np.c_[x, np.zeros_like(x), np.full_like(x, -100.0)]
    m = paper_machine()
    g_box = geometry(extra={"machine": {"table": {"fixture_size": [90.6, 140.6, 200.0]}}})
    g_mesh = geometry(extra={"machine": {"table": {"fixture_mesh": str(tmp_path / "fix.stl"), "fixture_mesh_units": "mm"}}})
    st = poses(cl)
    d_box = Scene(g_box, m, tolerances=TOL).distances(st, ["spindle-fixture", "holder-fixture"])
    d_mesh = Scene(g_mesh, m, tolerances=TOL).distances(st, ["spindle-fixture", "holder-fixture"])
    gap = -45.3 - (x + 50.0)
    np.testing.assert_allclose(d_box[:, 0], gap, atol=GJK_MARGIN_MM + 1e-6)
    clear = gap > 0
    # cylinder vs mesh: same value where apart (the box mesh is exact)
    np.testing.assert_allclose(d_mesh[clear, 0], gap[clear], atol=GJK_MARGIN_MM + 1e-4)
    np.testing.assert_allclose(d_mesh[:, 1], d_box[:, 1], atol=2 * GJK_MARGIN_MM + 1e-4)
    # overlapping: the mesh's penetration depth is the box primitive's (EPA, a convex mesh is one piece)
    assert np.all(d_mesh[~clear, 0] < 0)
    np.testing.assert_allclose(d_mesh[~clear, 0], d_box[~clear, 0], atol=1e-5)
    r = check_scene(g_mesh, m, motion(st), tolerances=TOL)
    assert [i for i, rs in enumerate(r.reasons.per_step()) if "collision:spindle-fixture" in rs] == list(np.nonzero(~clear)[0])


def test_scene_with_the_shipped_meshes():
    m = paper_machine()
    g = geometry(extra={
        "machine": {"spindle": {"mesh": "meshes/spindle_head.stl", "mesh_units": "mm"},
                    "table": {"fixture_mesh": "meshes/fixture.stl", "fixture_mesh_units": "mm"}},
        "tool": {"holder_mesh": "meshes/holder.stl", "holder_mesh_units": "mm"},
    })
    kinds = {p.body: p.kind for p in g.pieces}
    assert kinds["spindle"] == kinds["holder"] == kinds["fixture"] == "mesh"
    # vertical tool straight above the top: holder face 22.5 above CL; part top z = 20
    z = np.array([10.0, 25.0])
    d = Scene(g, m, tolerances=TOL).distances(poses(np.c_[np.zeros(2), np.zeros(2), z]), ["holder-part", "spindle-part"])
    np.testing.assert_allclose(d[:, 0], z + 22.5 - 20.0, atol=GJK_MARGIN_MM + 1e-4)
    np.testing.assert_allclose(d[:, 1], z + 62.5 - 20.0, atol=GJK_MARGIN_MM + 1e-4)
