"""The posed bodies as meshes, for looking at a step (:func:`export_scene`, :func:`write_scene`).

One trimesh node per body at one pose, from the same compiled :class:`~psk_verify.scene.world.Scene`
the check uses, so what is drawn is what was checked (the CLI's ``scene`` command, the
report's 3-D view). Not used by the check itself.
"""
from __future__ import annotations
import numpy as np
from .bodies import BODY_NAMES, SceneGeometry
from ..kinematics.motion import PoseSamples
from .sweep_proof import slice_poses
from .world import Scene
from ..tolerances import DEFAULT_TOLERANCES

__all__ = ['export_scene']


# --------------------------------------------------------------------------- export
def export_scene(geometry: SceneGeometry, machine, pose: PoseSamples, index: int = 0):
    """A ``trimesh.Scene`` of every body at pose ``index`` of ``pose`` (one node per body)."""
    import trimesh

    # drawing only: no distance is asked, so no tolerance enters the meshes; the default record
    # is passed because a Scene needs one
    scene = Scene(geometry, machine, tolerances=DEFAULT_TOLERANCES) if not isinstance(geometry, Scene) else geometry
    g = scene.geometry
    X = scene.transforms(slice_poses(pose, index, index + 1))
    out = trimesh.Scene()
    colours = {"leg": [90, 110, 200, 255], "base": [150, 150, 150, 255], "platform": [170, 170, 170, 255],
               "spindle": [200, 140, 60, 255], "holder": [220, 190, 60, 255], "shank": [120, 120, 120, 255],
               "ball": [220, 60, 60, 255], "table": [100, 100, 100, 255], "fixture": [60, 160, 90, 255],
               "stock": [200, 200, 230, 120], "part": [80, 170, 220, 255]}
    L = g.legs
    bodies: dict[str, list] = {}
    for q in range(scene.nL):
        m = trimesh.creation.cylinder(radius=L.radius, height=L.stage_length, sections=32)
        bodies.setdefault(scene.piece_body[q], []).append((m, X.R[0, q], X.t[0, q]))
    for i, p in enumerate(scene.others):
        m = p.trimesh(own_frame=True)
        bodies.setdefault(p.body, []).append((m, X.R[0, scene.nL + i], X.t[0, scene.nL + i]))
    if g.stock_allowance is not None and g.piece("part") is not None and g.piece("part").kind == "ellipsoid":
        axes = np.asarray(g.piece("part").dims) + g.stock_allowance  # display only (not the exact offset)
        m = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
        m.apply_scale(axes)
        q = scene.nL + [p.body for p in scene.others].index("part")
        bodies["stock"] = [(m, X.R[0, q], X.t[0, q])]
    for name in BODY_NAMES:
        for k, (m, R, t) in enumerate(bodies.get(name, [])):
            mm = m.copy()
            mm.apply_transform(_T(R, t))
            key = "leg" if name.startswith("leg") else name
            mm.visual.face_colors = colours[key]
            out.add_geometry(mm, geom_name=f"{name}" if k == 0 else f"{name}_{k}", node_name=f"{name}_{k}")
    return out


def _T(R, t):
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T

