"""Readers at the edge: case files (TOML, guarded), CL files, meshes; and the writers:
one file atomically (atomic), a result folder whole (outfolder), a posed scene (scene_files).
The domain takes records, never TOML sections.

Public names are re-exported lazily (PEP 562): importing the package loads no
submodule; ``psk_verify.io.NAME`` loads the module that defines NAME on first use.
"""
from ..lazy import lazy_exports

_EXPORTS = {
    'CL_HEADER': 'cl',
    'Case': 'case',
    'CaseDocument': 'casefile',
    'DEFAULT_STOCK_ALLOWANCE_MM': 'tables',
    'INTERPOLATIONS': 'case',
    'MARKER': 'outfolder',
    'MAX_MESH_BYTES': 'meshes',
    'MAX_MESH_COORD_MM': 'meshes',
    'PLANNERS': 'case',
    'REQUIRED': 'casefile',
    'SCENE_SUFFIXES': 'scene_files',
    'SHIPPED_MESH_DIR': 'meshes',
    'Section': 'casefile',
    'UNITS_TO_MM': 'meshes',
    'check_out_dir': 'outfolder',
    'check_out_file': 'outfolder',
    'input_files': 'outfolder',
    'load_case': 'case',
    'load_mesh': 'meshes',
    'output_error': 'outfolder',
    'read_cl_file': 'cl',
    'read_raster': 'tables',
    'read_stock': 'tables',
    'read_surface': 'tables',
    'read_tolerances': 'tables',
    'read_tool': 'tables',
    'resolve_mesh_path': 'meshes',
    'safe_name': 'outfolder',
    'scene_geometry_for': 'scene_keys',
    'scene_geometry_from_case': 'scene_keys',
    'write_atomic': 'atomic',
    'write_cl_file': 'cl',
    'write_folder': 'outfolder',
    'write_scene': 'scene_files',
    'read_toolpath_file': 'toolpath_files',
    'read_apt_file': 'apt',
    'write_apt_file': 'apt',
    'read_heidenhain_file': 'heidenhain',
    'write_heidenhain_file': 'heidenhain',
}
__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
