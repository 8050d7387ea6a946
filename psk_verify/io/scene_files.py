"""``psk-verify scene --out F``: a posed scene written as ``.glb`` or ``.stl``, atomically.

The scene itself (a ``trimesh.Scene``, one node per body) is built by
:func:`psk_verify.scene.export.export_scene`; writing the file is the edge's job, here,
through :func:`psk_verify.io.atomic.write_atomic` (the scene layer writes no files).
"""
from __future__ import annotations

from pathlib import Path

from .atomic import write_atomic

__all__ = ["write_scene", "SCENE_SUFFIXES"]

SCENE_SUFFIXES = (".glb", ".stl")


def write_scene(scene, path) -> Path:
    """Write a ``trimesh.Scene`` as ``.glb`` (bodies as named nodes) or ``.stl`` (one
    mesh), atomically (no temporary file is ever left). ``ValueError`` for any other
    suffix, before anything is written."""
    import trimesh

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".glb":
        data = scene.export(file_type="glb")
    elif suffix == ".stl":
        mesh = scene.to_geometry() if hasattr(scene, "to_geometry") else trimesh.util.concatenate(list(scene.dump()))
        data = mesh.export(file_type="stl")
    else:
        raise ValueError(f"unsupported scene format {suffix!r} (use .glb or .stl)")
    return write_atomic(path, lambda fh: fh.write(data), binary=True)
