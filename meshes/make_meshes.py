"""Generate the shipped meshes of the paper machine (run: ``python meshes/make_meshes.py``).

All three are watertight, consistently wound solids in mm (state
``*_mesh_units = "mm"`` in a case). Dimensions fit the paper machine (SPEC 6:
ell = 150) with the default tool of ``psk_verify.geometry.tool`` (R = 2.5: holder face
22.5 mm above CL, spindle nose 62.5 mm above CL) and the default 20 mm platform
plate.

``spindle_head.stl`` -- frame HD (platform joint plane z = 0, tool axis +z, CL at
    z = -150): the spindle housing from the platform's lower face z = -20 down to
    the nose z = -87.5: a 100 mm body, a 20 mm taper to 70 mm at the nose, and a
    motor box 120 x 80 x 30 mm offset to +x on top (z = -50 .. -20). Use as
    ``[machine.spindle] mesh``.
``holder.stl`` -- frame HD: a collet chuck from the nose z = -87.5 down to the
    holder face z = -127.5: 40 mm flange (8 mm), 30 mm body, 10 mm cone to the
    24 mm nut. Use as ``[tool] holder_mesh``.
``fixture.stl`` -- frame P (workpiece frame, part base at z = 0): a vise for the
    paper ellipsoid (25 x 50 x 20): a 120 x 160 x 30 base plate (z = -50 .. -20),
    a 70 x 120 x 20 riser under the part (z = -20 .. 0) and two jaws 15 mm thick
    clamping the riser's long sides up to z = -5. Use as ``[machine.table] fixture_mesh``.

Every solid is built by manifold3d (revolve / boolean union), so it is a closed
2-manifold; the script checks that with trimesh before writing.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh
from manifold3d import CrossSection, Manifold

HERE = Path(__file__).resolve().parent
SEGMENTS = 96


def _revolve(profile_rz: list[tuple[float, float]]) -> Manifold:
    """Solid of revolution about z from a closed (r, z) polygon (r >= 0)."""
    return Manifold.revolve(CrossSection([profile_rz]), SEGMENTS)


def _box(lo, hi) -> Manifold:
    lo = np.asarray(lo, float)
    hi = np.asarray(hi, float)
    return Manifold.cube(tuple(hi - lo)).translate(tuple(lo))


def spindle_head() -> Manifold:
    body = _revolve([(0.0, -87.5), (35.0, -87.5), (50.0, -67.5), (50.0, -20.0), (0.0, -20.0)])
    motor = _box([10.0, -40.0, -50.0], [130.0, 40.0, -20.0])
    return body + motor


def holder() -> Manifold:
    return _revolve([(0.0, -127.5), (12.0, -127.5), (12.0, -117.5), (15.0, -107.5),
                     (15.0, -95.5), (20.0, -95.5), (20.0, -87.5), (0.0, -87.5)])


def fixture() -> Manifold:
    base = _box([-60.0, -80.0, -50.0], [60.0, 80.0, -20.0])
    riser = _box([-35.0, -60.0, -20.0], [35.0, 60.0, 0.0])
    jaws = _box([-50.0, -60.0, -20.0], [-35.0, 60.0, -5.0]) + _box([35.0, -60.0, -20.0], [50.0, 60.0, -5.0])
    return base + riser + jaws


def to_trimesh(m: Manifold) -> trimesh.Trimesh:
    mesh = m.to_mesh()
    t = trimesh.Trimesh(np.asarray(mesh.vert_properties)[:, :3], np.asarray(mesh.tri_verts), process=True)
    assert t.is_watertight and t.is_winding_consistent and t.volume > 0, "not a closed solid"
    return t


def main() -> None:
    for name, build in (("spindle_head", spindle_head), ("holder", holder), ("fixture", fixture)):
        t = to_trimesh(build())
        path = HERE / f"{name}.stl"
        t.export(str(path))
        print(f"{path.name}: {len(t.faces)} triangles, bounds {np.round(t.bounds, 3).tolist()}, volume {t.volume:.1f} mm^3")


if __name__ == "__main__":
    main()
