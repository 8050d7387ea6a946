"""Readers at the edge: case files (TOML, guarded), CL files, meshes. (The atomic output writer is still in report/outfolder.py: issue 12.)
The domain takes records, never TOML sections.

Public names are re-exported lazily (PEP 562): importing the package loads no
submodule; ``psk_verify.io.NAME`` loads the module that defines NAME on first use.
"""
from ..lazy import lazy_exports

_EXPORTS = {
    'Case': 'case',
    'CaseDocument': 'casefile',
    'INTERPOLATIONS': 'case',
    'MAX_MESH_BYTES': 'meshes',
    'MAX_MESH_COORD_MM': 'meshes',
    'PLANNERS': 'case',
    'REQUIRED': 'casefile',
    'SHIPPED_MESH_DIR': 'meshes',
    'Section': 'casefile',
    'StockSpec': 'case',
    'SCENE_SUFFIXES': 'scene_files',
    'UNITS_TO_MM': 'meshes',
    'load_case': 'case',
    'load_mesh': 'meshes',
    'resolve_mesh_path': 'meshes',
    'write_atomic': 'atomic',
    'write_scene': 'scene_files',
}
__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
