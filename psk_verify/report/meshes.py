"""The report's meshes as plain lists: scene bodies decimated for the 3D view, the
machined part's display mesh (the cut hands it over with its deviations), the
deviation map's colour scale."""
from __future__ import annotations
from typing import Any
import numpy as np
from ..geometry.decimate import DisplayMesh, decimate_mesh
from ..vocabulary import body_group
from .records import MESH_FACES, round_finite, round_nested

__all__ = ['decimate_mesh', 'mesh_record', 'part_record', 'deviation_scale', 'scene_bodies']


# ----------------------------------------------------------------------------- meshes
def mesh_record(vertices: np.ndarray, faces: np.ndarray, max_faces: int = MESH_FACES, decimals: int = 3) -> dict:
    """A decimated mesh as plain lists: ``x, y, z, i, j, k`` (plotly mesh3d's layout)."""
    v0 = np.asarray(vertices, float)
    f0 = np.asarray(faces, np.int64)
    v, f = decimate_mesh(v0, f0, max_faces)
    return {
        "x": round_nested(v[:, 0], decimals),
        "y": round_nested(v[:, 1], decimals),
        "z": round_nested(v[:, 2], decimals),
        "i": f[:, 0].tolist(),
        "j": f[:, 1].tolist(),
        "k": f[:, 2].tolist(),
        "faces_in": int(len(f0)),
        "faces": int(len(f)),
    }


def scene_bodies(scene: Any, max_faces: int = MESH_FACES) -> list[dict]:
    """Bodies of a ``trimesh.Scene``-like object, in world coordinates, decimated.

    Accepts a trimesh Scene (``graph.nodes_geometry``, ``graph[node]``, ``geometry``)
    or a mapping ``name -> (vertices, faces)`` / ``name -> mesh``. Returns one
    record per node, sorted by name: ``name``, ``body`` (the SPEC body name the node
    belongs to), ``group`` (``platform``, ``table``, ``legs`` or ``fixed``: how the
    body moves from step to step), ``colour`` and the mesh lists.
    """
    items: list[tuple[str, np.ndarray, np.ndarray, Any]] = []
    if hasattr(scene, "graph") and hasattr(scene, "geometry"):
        for node in sorted(scene.graph.nodes_geometry):
            T, gname = scene.graph[node]
            g = scene.geometry[gname]
            v = np.asarray(g.vertices, float) @ np.asarray(T)[:3, :3].T + np.asarray(T)[:3, 3]
            items.append((str(node), v, np.asarray(g.faces), g))
    else:
        for name in sorted(scene):
            g = scene[name]
            if isinstance(g, (tuple, list)):
                items.append((str(name), np.asarray(g[0], float), np.asarray(g[1]), None))
            else:
                items.append((str(name), np.asarray(g.vertices, float), np.asarray(g.faces), g))
    out = []
    for name, v, f, g in items:
        body = name.rsplit("_", 1)[0] if name.rsplit("_", 1)[-1].isdigit() else name
        group = body_group(body)
        colour = None
        try:
            fc = np.asarray(g.visual.face_colors)
            if len(fc):
                colour = [int(c) for c in fc[0][:4]]
        except Exception:  # no colour: the page chooses
            colour = None
        rec = {"name": name, "body": body, "group": group, "colour": colour}
        rec.update(mesh_record(v, f, max_faces))
        out.append(rec)
    return out


def part_record(mesh: DisplayMesh) -> dict:
    """The machined part for the deviation map, from the cut's display mesh (decimated,
    tool-made faces first: ``machined_faces`` of them, on the first ``machined_vertices``
    vertices), in :func:`mesh_record`'s layout plus each vertex's ``deviation``."""
    v, f = mesh.vertices, mesh.faces
    return {
        "x": round_nested(v[:, 0], 3), "y": round_nested(v[:, 1], 3), "z": round_nested(v[:, 2], 3),
        "i": f[:, 0].tolist(), "j": f[:, 1].tolist(), "k": f[:, 2].tolist(),
        "faces_in": int(mesh.faces_in), "faces": int(len(f)),
        "machined_faces": int(mesh.machined_faces), "machined_vertices": int(mesh.machined_vertices),
        "deviation": round_nested(mesh.deviation, 4),
    }


COLOUR_FLOOR_MM = 1e-3  # the deviation map's smallest half-range: a perfect part still gets a scale


def deviation_scale(cut: Any, vertex_dev: np.ndarray, machined_vertices: int) -> dict:
    """The deviation map's colour scale: symmetric about 0, ``[-L, L]``.

    ``L`` is the largest deviation the cut found in the machined region (at least
    :data:`COLOUR_FLOOR_MM`): over its deviation samples (the tool-made faces), the
    deepest point below the design anywhere and the highest above it inside the
    region (``cut.deviation_in_region``; every sample when the cut gives no region),
    the rule of the manifold method's own max gouge and max excess (the cut's headline
    numbers are upper bounds above those readings; the map draws the manifold's mesh, so
    its scale ends at what that mesh holds). Untouched stock and walls never set it
    (issue 17: they did, and the scallops vanished).

    Returns ``limits``, ``source`` and what lies outside: tool-made vertices of the
    drawn mesh beyond ``±L`` (drawn saturated: where a pass ends the ball's flank
    rises to the allowance) and the untouched vertices (drawn grey) with their range.
    """
    d = np.asarray(getattr(cut, "deviation_mm", np.zeros(0)), float).reshape(-1)
    reg = getattr(cut, "deviation_in_region", None)
    reg = np.ones(len(d), bool) if reg is None or len(reg) != len(d) else np.asarray(reg, bool)
    judged = np.isfinite(d) & ((d < 0) | reg)
    L = max(float(np.max(np.abs(d[judged]), initial=0.0)), COLOUR_FLOOR_MM)
    vd = np.asarray(vertex_dev, float)
    dm, du = vd[:machined_vertices], vd[machined_vertices:]
    def rng(x):
        return [round_finite(x.min(), 4), round_finite(x.max(), 4)] if len(x) else None
    return {
        "limits": [-L, L],
        "source": "largest deviation of the drawn (manifold) cut in the machined region: deepest gouge on any tool-made face, highest excess inside the region",
        "samples": int(judged.sum()),
        "machined_vertices": int(len(dm)),
        "saturated_below": int((dm < -L).sum()),
        "saturated_above": int((dm > L).sum()),
        "machined_range": rng(dm),
        "untouched_vertices": int(len(du)),
        "untouched_range": rng(du),
    }
