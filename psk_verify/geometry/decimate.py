"""Meshes made small enough to draw: vertex-clustering decimation, and the machined
part's display mesh with each drawn vertex's deviation from the design surface.

numpy only. The cut builds its display mesh with these (:meth:`psk_verify.cut.results.CutResult.display_mesh`)
and the report decimates the scene's bodies with the same :func:`decimate_mesh`, so
the report takes meshes and deviations as data and never reaches into the cut.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["decimate_mesh", "decimate_apart", "display_mesh", "DisplayMesh"]


def decimate_mesh(vertices: np.ndarray, faces: np.ndarray, max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertex-clustering decimation (Rossignac & Borrel 1993) to at most ``max_faces``.

    Vertices are snapped to a cubic grid, each occupied cell becomes one vertex (the
    mean of its members), faces that collapse are dropped, duplicates removed. The
    cell starts at the size that would give about ``max_faces`` faces on a closed
    surface and grows by 1.25x until the budget holds. Deterministic. The error is
    at most one cell diagonal.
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


def decimate_apart(vertices: np.ndarray, faces: np.ndarray, first: np.ndarray, max_faces: int) -> tuple[np.ndarray, np.ndarray, int, int]:
    """Decimate the faces marked ``first`` and the others apart, to at most ``max_faces``
    in all: returns ``(V, F, first_faces, first_vertices)``, the ``first`` faces first
    (``F[:first_faces]``, on ``V[:first_vertices]``).

    The others get at most a quarter of the budget (all of what the first leave).
    Apart, so that the budget goes where the detail is: for the machined part, the
    tool-made faces (decimated as one, the cap case's part, mostly untouched sides and
    base, got cells of about 1.3 mm, more than its 1 mm step-over)."""
    v0 = np.asarray(vertices, float)
    f0 = np.asarray(faces, np.int64)
    made = np.asarray(first, bool)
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
    return v, f, int(len(fm2)), int(len(vm))


@dataclass(frozen=True)
class DisplayMesh:
    """The machined part as drawn: decimated, the tool-made faces first, and the signed
    deviation of every drawn vertex from the design surface (mm, + above it)."""

    vertices: np.ndarray = field(repr=False)  # (V, 3), rounded to the precision they are drawn at
    faces: np.ndarray = field(repr=False)  # (F, 3) int64
    deviation: np.ndarray = field(repr=False)  # (V,) exact signed distance of each drawn vertex
    machined_faces: int  # F[:machined_faces] were made by the tool
    machined_vertices: int  # on V[:machined_vertices]
    faces_in: int  # faces before decimation


def display_mesh(vertices: np.ndarray, faces: np.ndarray, machined: np.ndarray, surface, *, max_faces: int,
                 decimals: int) -> DisplayMesh:
    """The :class:`DisplayMesh` of a machined mesh: :func:`decimate_apart` (tool-made
    faces ``machined`` first), vertices rounded to ``decimals``, and at each rounded
    vertex the exact signed distance to ``surface`` (its ``surface_signed_distance``),
    so that every drawn vertex is coloured by its own deviation."""
    V, F, nf, nv = decimate_apart(vertices, faces, machined, max_faces)
    V = np.round(V, decimals) + 0.0
    dev = np.asarray(surface.surface_signed_distance(V)[0], float) if len(V) else np.zeros(0)
    return DisplayMesh(V, F, dev, nf, nv, int(len(np.asarray(faces))))
