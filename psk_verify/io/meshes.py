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

import io
import math
import os
import stat
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["UNITS_TO_MM", "SHIPPED_MESH_DIR", "MAX_MESH_BYTES", "MAX_MESH_COORD_MM", "resolve_mesh_path", "load_mesh"]

MAX_MESH_BYTES = 256 << 20
"""A mesh file (or a file it references) larger than this (256 MiB) is refused: the
scene's distance queries grow with the triangles (LIBRARY-NOTES), far past any
useful collision mesh."""
MAX_MESH_COORD_MM = 1.0e5
"""Every mesh vertex coordinate, in mm after unit scaling, is within +-this in its
frame: the scene's largest body size (``bodies.MAX_BODY_MM``) plus room to place it."""

UNITS_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "in": 25.4}
SHIPPED_MESH_DIR = Path(__file__).resolve().parent.parent.parent / "meshes"
_SUFFIXES = (".stl", ".obj", ".ply", ".glb", ".gltf", ".off")


def resolve_mesh_path(name: str, case_dir: str | Path | None) -> Path | None:
    """The file a case's mesh key names, or None when no candidate exists."""
    if "\x00" in name:
        return None
    p = Path(os.path.expanduser(name))  # "~nosuchuser/..." stays as written (Path.expanduser raised)
    if p.is_absolute():
        return p if _exists(p) else None
    candidates = []
    if case_dir is not None:
        candidates.append(Path(case_dir) / p)
    candidates.append(SHIPPED_MESH_DIR / p)
    if p.parts and p.parts[0] == "meshes":
        candidates.append(SHIPPED_MESH_DIR.joinpath(*p.parts[1:]))
    for c in candidates:
        if _exists(c):
            return c
    return None


def _exists(p: Path) -> bool:
    """Names an existing file of any kind: a FIFO or a folder is then refused by name
    when it is opened, rather than reported as missing."""
    try:
        return os.path.lexists(p)
    except (OSError, ValueError):
        return False


class _NotRegular(Exception):
    """A file a mesh references (glTF buffer, OBJ material, texture) is not a regular file."""


def _shown(name: str) -> str:
    """A mesh name as echoed in a message: its repr, at most 60 characters (one line)."""
    r = repr(name)
    return r if len(r) <= 60 else r[:57] + "..."


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if len(text) <= 120 else text[:117] + "..."


def _read_regular(path: Path, file: str, key: str, name: str) -> bytes:
    """The bytes of a regular file of at most MAX_MESH_BYTES, or InputError (a FIFO
    or device would block or never end)."""
    try:
        with open(path, "rb", opener=lambda p, f: os.open(p, f | os.O_NONBLOCK)) as fh:
            st = os.fstat(fh.fileno())
            if not stat.S_ISREG(st.st_mode):
                raise InputError(file, key, f"mesh {_shown(name)} is not a regular file")
            if st.st_size > MAX_MESH_BYTES:
                raise InputError(file, key, f"mesh {_shown(name)} is {st.st_size} bytes, over the {MAX_MESH_BYTES >> 20} MiB a mesh may have")
            return fh.read(MAX_MESH_BYTES + 1)
    except OSError as exc:
        raise InputError(file, key, f"mesh {_shown(name)} cannot be read ({exc.strerror or exc})") from None


def _resolver_base():
    from trimesh.resolvers import FilePathResolver

    return FilePathResolver


class _RegularFileResolver:
    """trimesh's FilePathResolver, but a referenced file must be a regular file of at
    most MAX_MESH_BYTES (a glTF buffer that is a FIFO blocked for ever: issue 18).
    Built lazily so that importing this module does not import trimesh."""

    def __new__(cls, source: str):
        base = _resolver_base()

        class Resolver(base):
            def get(self, name):
                for candidate in (name.strip(), name.strip().lstrip("/"), os.path.split(name)[-1]):
                    try:
                        p = self.absolute(candidate)
                    except ValueError:
                        continue
                    if os.path.lexists(p):
                        try:
                            with open(p, "rb", opener=lambda q, f: os.open(q, f | os.O_NONBLOCK)) as fh:
                                st = os.fstat(fh.fileno())
                                if not stat.S_ISREG(st.st_mode):
                                    raise _NotRegular(name, "not a regular file")
                                if st.st_size > MAX_MESH_BYTES:
                                    raise _NotRegular(name, f"over {MAX_MESH_BYTES >> 20} MiB")
                                return fh.read(MAX_MESH_BYTES + 1)
                        except OSError:
                            raise FileNotFoundError(name) from None
                return super().get(name)

            def namespaced(self, namespace):
                return _RegularFileResolver(os.path.join(self.parent, namespace))

        return Resolver(source)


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
        raise InputError(file, key + "_units", f"mesh {_shown(name)}: state its units ({', '.join(UNITS_TO_MM)})")
    if units not in UNITS_TO_MM:
        raise InputError(file, key + "_units", f"expected one of {', '.join(UNITS_TO_MM)}, got {units!r}")
    path = resolve_mesh_path(name, case_dir)
    if path is None:
        raise InputError(file, key, f"mesh file {_shown(name)} not found (relative to the case directory or meshes/)")
    if path.suffix.lower() not in _SUFFIXES:
        raise InputError(file, key, f"mesh {_shown(name)}: unsupported format {path.suffix!r} (STL, OBJ, PLY, GLB)")
    data = _read_regular(path, file, key, name)
    try:
        # trimesh checks a file's stored normals against the triangles': with coordinates
        # near float32's limit the cross products overflow (a RuntimeWarning, no error).
        # The vertices are judged below (finite, within MAX_MESH_COORD_MM after scaling), so
        # the loader's floating-point warnings carry nothing and are silenced
        with np.errstate(all="ignore"):
            loaded = trimesh.load(io.BytesIO(data), file_type=path.suffix.lower().lstrip("."), process=False,
                                  resolver=_RegularFileResolver(str(path)))
    except _NotRegular as exc:
        raise InputError(file, key, f"mesh {_shown(name)} references {exc.args[0]!r}: {exc.args[1]}") from None
    except Exception as exc:  # trimesh raises many types for bad files
        raise InputError(file, key, f"mesh {_shown(name)} cannot be read ({type(exc).__name__}: {_one_line(exc)})") from None
    if isinstance(loaded, trimesh.Scene):
        if not loaded.geometry:
            raise InputError(file, key, f"mesh {_shown(name)} contains no geometry")
        loaded = loaded.to_geometry() if hasattr(loaded, "to_geometry") else loaded.dump(concatenate=True)
    if not isinstance(loaded, trimesh.Trimesh):
        raise InputError(file, key, f"mesh {_shown(name)} is not a triangle mesh (got {type(loaded).__name__})")
    V = np.asarray(loaded.vertices, float)
    F = np.asarray(loaded.faces)
    if len(F) == 0 or len(V) < 4:
        raise InputError(file, key, f"mesh {_shown(name)} has no faces")
    if F.ndim != 2 or F.shape[1] != 3 or not np.issubdtype(F.dtype, np.integer):
        raise InputError(file, key, f"mesh {_shown(name)} is not a triangle mesh (faces of shape {list(F.shape)})")
    if F.min() < 0 or F.max() >= len(V):
        raise InputError(file, key, f"mesh {_shown(name)} has a face index outside 0..{len(V) - 1} (found {int(F.min())}..{int(F.max())})")
    if not np.all(np.isfinite(V)):
        raise InputError(file, key, f"mesh {_shown(name)} has non-finite vertices")
    # the limit holds for the numbers as used: in mm, after the unit scaling (an OBJ in
    # metres near 1e306 overflowed to inf when scaled; +-1e12 mm read as "flat": issue 18)
    with np.errstate(over="ignore"):
        V = V * UNITS_TO_MM[units]
    big = float(np.max(np.abs(V))) if np.all(np.isfinite(V)) else math.inf
    if not big <= MAX_MESH_COORD_MM:
        raise InputError(file, key, f"mesh {_shown(name)}: a vertex coordinate reaches {big:.3g} mm (scaled from {units}), "
                                    f"more than the {MAX_MESH_COORD_MM:g} mm a body may reach")
    mesh = trimesh.Trimesh(V, F.astype(np.int64), process=True)  # merge duplicate vertices only
    ext = mesh.extents
    if not np.all(ext > 0):
        raise InputError(file, key, f"mesh {_shown(name)} is flat (extents {np.round(ext, 6).tolist()} mm)")
    if watertight:
        if not mesh.is_watertight:
            raise InputError(file, key, f"mesh {_shown(name)} is not watertight (open edges): a solid is needed here")
        if not mesh.is_winding_consistent:
            raise InputError(file, key, f"mesh {_shown(name)} has inconsistent face winding")
        if not mesh.volume > 0:
            raise InputError(file, key, f"mesh {_shown(name)} has non-positive volume {mesh.volume:.6g} mm^3 (faces inverted?)")
    return mesh
