"""User mesh files for scene bodies (STL, OBJ, PLY, GLB through trimesh).

A mesh replaces a primitive body (spindle head, holder, fixture, table, stock,
design solid). It is checked on load and refused with an :class:`InputError`
naming the case file, the key and the reason; it is never repaired silently:

* the file must exist and load as triangles (a GLB/GLTF scene is flattened with
  its node transforms);
* every vertex finite, at least one face, no degenerate bounding box;
* ``units`` must be stated (``"mm"``, ``"cm"``, ``"m"`` or ``"in"``); vertices are
  scaled to mm, never guessed from the size;
* where the body must be a solid (``watertight=True``: everything the scene
  measures signed distances against) the mesh must be watertight with a
  consistent winding and positive volume.

Relative paths resolve against the case file's directory first, then against
the shipped ``meshes/`` directory of the repository (``"meshes/holder.stl"`` or
``"holder.stl"`` both find the shipped holder).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import InputError

__all__ = ["UNITS_TO_MM", "SHIPPED_MESH_DIR", "resolve_mesh_path", "load_mesh"]

UNITS_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}
SHIPPED_MESH_DIR = Path(__file__).resolve().parent.parent / "meshes"
_SUFFIXES = (".stl", ".obj", ".ply", ".glb", ".gltf", ".off")


def resolve_mesh_path(name: str, case_dir: str | Path | None) -> Path | None:
    """The file a case's mesh key names, or None when no candidate exists."""
    p = Path(name).expanduser()
    if p.is_absolute():
        return p if p.is_file() else None
    candidates = []
    if case_dir is not None:
        candidates.append(Path(case_dir) / p)
    candidates.append(SHIPPED_MESH_DIR / p)
    if p.parts and p.parts[0] == "meshes":
        candidates.append(SHIPPED_MESH_DIR.joinpath(*p.parts[1:]))
    for c in candidates:
        if c.is_file():
            return c
    return None


def load_mesh(
    name: str,
    *,
    units: str | None,
    file: str,
    key: str,
    case_dir: str | Path | None = None,
    watertight: bool = True,
):
    """Load, check and scale a mesh to mm; returns a ``trimesh.Trimesh``.

    Parameters
    ----------
    name : path as written in the case (see module docstring for resolution).
    units : the case's ``*_units`` value; ``None`` (missing) is refused.
    file, key : the case file and dotted key, for the error message.
    watertight : require a closed, consistently wound solid of positive volume.
    """
    import trimesh

    if units is None:
        raise InputError(file, key + "_units", f"mesh {name!r}: state its units ({', '.join(UNITS_TO_MM)})")
    if units not in UNITS_TO_MM:
        raise InputError(file, key + "_units", f"expected one of {', '.join(UNITS_TO_MM)}, got {units!r}")
    path = resolve_mesh_path(name, case_dir)
    if path is None:
        raise InputError(file, key, f"mesh file {name!r} not found (relative to the case directory or meshes/)")
    if path.suffix.lower() not in _SUFFIXES:
        raise InputError(file, key, f"mesh {name!r}: unsupported format {path.suffix!r} (STL, OBJ, PLY, GLB)")
    try:
        loaded = trimesh.load(str(path), process=False)
    except Exception as exc:  # trimesh raises many types for bad files
        raise InputError(file, key, f"mesh {name!r} cannot be read ({type(exc).__name__}: {exc})") from None
    if isinstance(loaded, trimesh.Scene):
        if not loaded.geometry:
            raise InputError(file, key, f"mesh {name!r} contains no geometry")
        loaded = loaded.to_geometry() if hasattr(loaded, "to_geometry") else loaded.dump(concatenate=True)
    if not isinstance(loaded, trimesh.Trimesh):
        raise InputError(file, key, f"mesh {name!r} is not a triangle mesh (got {type(loaded).__name__})")
    V = np.asarray(loaded.vertices, float)
    F = np.asarray(loaded.faces, int)
    if len(F) == 0 or len(V) < 4:
        raise InputError(file, key, f"mesh {name!r} has no faces")
    if not np.all(np.isfinite(V)):
        raise InputError(file, key, f"mesh {name!r} has non-finite vertices")
    mesh = trimesh.Trimesh(V * UNITS_TO_MM[units], F, process=True)  # merge duplicate vertices only
    ext = mesh.extents
    if not np.all(ext > 0):
        raise InputError(file, key, f"mesh {name!r} is flat (extents {np.round(ext, 6).tolist()} mm)")
    if watertight:
        if not mesh.is_watertight:
            raise InputError(file, key, f"mesh {name!r} is not watertight (open edges): a solid is needed here")
        if not mesh.is_winding_consistent:
            raise InputError(file, key, f"mesh {name!r} has inconsistent face winding")
        if not mesh.volume > 0:
            raise InputError(file, key, f"mesh {name!r} has non-positive volume {mesh.volume:.6g} mm^3 (faces inverted?)")
    return mesh
