"""Readers at the edge: case files (TOML, guarded), CL files, meshes; and the writers:
one file atomically (atomic), a result folder whole (outfolder), a posed scene (scene_files).
The domain takes records, never TOML sections.

Public names are re-exported lazily (PEP 562): importing the package loads no
submodule; ``psk_verify.io.NAME`` loads the module that defines NAME on first use.
"""
from ..lazy import lazy_exports

_EXPORTS = {
    'Case': 'case',
    'CaseDocument': 'casefile',
    'INTERPOLATIONS': 'case',
    'MARKER': 'outfolder',
    'MAX_MESH_BYTES': 'meshes',
    'MAX_MESH_COORD_MM': 'meshes',
    'PLANNERS': 'case',
    'REQUIRED': 'casefile',
    'SCENE_SUFFIXES': 'scene_files',
    'SHIPPED_MESH_DIR': 'meshes',
    'Section': 'casefile',
    'StockSpec': 'case',
    'UNITS_TO_MM': 'meshes',
    'check_out_dir': 'outfolder',
    'check_out_file': 'outfolder',
    'input_files': 'outfolder',
    'load_case': 'case',
    'load_mesh': 'meshes',
    'output_error': 'outfolder',
    'resolve_mesh_path': 'meshes',
    'write_atomic': 'atomic',
    'write_folder': 'outfolder',
    'write_scene': 'scene_files',
}
__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
