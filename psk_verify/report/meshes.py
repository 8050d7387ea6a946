"""meshes: split from model.py (issue 12). TODO: say what this module is and why."""
from __future__ import annotations
import math
from typing import Any
import numpy as np
from .records import MESH_FACES, PART_MESH_FACES, round_finite, round_nested
from ..vocabulary import body_group

__all__ = ['decimate_mesh', 'mesh_record', 'part_record', 'deviation_scale', 'scene_bodies']


# ----------------------------------------------------------------------------- meshes
def decimate_mesh(vertices: np.ndarray, faces: np.ndarray, max_faces: int = MESH_FACES) -> tuple[np.ndarray, np.ndarray]:
    """Vertex-clustering decimation (Rossignac & Borrel 1993) to at most ``max_faces``.

    Vertices are snapped to a cubic grid, each occupied cell becomes one vertex (the
    mean of its members), faces that collapse are dropped, duplicates removed. The
    cell starts at the size that would give about ``max_faces`` faces on a closed
    surface and grows by 1.25x until the budget holds. Deterministic. The error is
    at most one cell diagonal (reported by :func:`mesh_record`).
    """
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    if len(f) <= max_faces or len(v) == 0:
        return v, f
    lo, hi = v.min(axis=0), v.max(axis=0)
    ext = np.maximum(hi - lo, 1e-9)
    area = 2.0 * (ext[0] * ext[1] + ext[1] * ext[2] + ext[0] * ext[2])
    cell = math.sqrt(area / max(max_faces / 2.0, 1.0))
    while True:
        key = np.floor((v - lo) / cell).astype(np.int64)
        _, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        ff = inv[f]
        good = (ff[:, 0] != ff[:, 1]) & (ff[:, 1] != ff[:, 2]) & (ff[:, 0] != ff[:, 2])
        ff = ff[good]
        if len(ff):
            srt = np.sort(ff, axis=1)
            _, first = np.unique(srt, axis=0, return_index=True)
            ff = ff[np.sort(first)]
        if len(ff) <= max_faces:
            break
        cell *= 1.25
    counts = np.bincount(inv).astype(float)
    nv = np.stack([np.bincount(inv, weights=v[:, c]) for c in range(3)], axis=1) / counts[:, None]
    used = np.unique(ff)
    remap = np.full(len(nv), -1, np.int64)
    remap[used] = np.arange(len(used))
    return nv[used], remap[ff]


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


def part_record(vertices: np.ndarray, faces: np.ndarray, machined: np.ndarray, max_faces: int = PART_MESH_FACES) -> dict:
    """The machined part for the deviation map: the tool-made faces and the untouched
    ones decimated apart, the tool-made first (``machined_faces`` of them, on the first
    ``machined_vertices`` vertices), in :func:`mesh_record`'s layout.

    Apart, so that the face budget goes where the scallops are: decimated as one,
    the cap case's part (mostly untouched sides and base) got cells of about 1.3 mm,
    more than its 1 mm step-over. The untouched faces get at most a quarter of
    ``max_faces`` (all of what the tool-made ones leave)."""
    v0 = np.asarray(vertices, float)
    f0 = np.asarray(faces, np.int64)
    made = np.asarray(machined, bool)
    fm, fu = f0[made], f0[~made]
    bu = min(len(fu), max_faces // 4)
    bm = max_faces - bu
    if len(fm) < bm:
        bm, bu = len(fm), max_faces - len(fm)
    parts = []
    for f, budget in ((fm, bm), (fu, bu)):
        used = np.unique(f)
        remap = np.full(len(v0), -1, np.int64)
        remap[used] = np.arange(len(used))
        parts.append(decimate_mesh(v0[used], remap[f], max(budget, 1)) if len(f) else (np.zeros((0, 3)), np.zeros((0, 3), np.int64)))
    (vm, fm2), (vu, fu2) = parts
    v = np.concatenate([vm, vu])
    f = np.concatenate([fm2, fu2 + len(vm)]).astype(np.int64)
    return {
        "x": round_nested(v[:, 0], 3), "y": round_nested(v[:, 1], 3), "z": round_nested(v[:, 2], 3),
        "i": f[:, 0].tolist(), "j": f[:, 1].tolist(), "k": f[:, 2].tolist(),
        "faces_in": int(len(f0)), "faces": int(len(f)),
        "machined_faces": int(len(fm2)), "machined_vertices": int(len(vm)),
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
