"""What a result becomes: the summary digest, program.csv, the output folder, the
HTML report's model and page. Never imports the scene or the cut.

Public names are re-exported lazily (PEP 562): importing the package loads no
submodule; ``psk_verify.report.NAME`` loads the module that defines NAME on first use.
"""
from ..lazy import lazy_exports

_EXPORTS = {
    'CHART_DECIMALS': 'records',
    'CSP': 'html',
    'MESH_FACES': 'records',
    'RUNTIME_DEPENDENCIES': 'summary',
    'SCHEMA': 'model',
    'TABLE_ROWS_MAX': 'model',
    'THIN_ABOVE': 'records',
    'THIN_COLUMNS': 'records',
    'VIEW_STEPS_MAX': 'model',
    'console_summary': 'console',
    'decimate_mesh': 'meshes',
    'dependency_versions': 'summary',
    'deviation_scale': 'meshes',
    'json_for_script': 'html',
    'm4_indices': 'charts',
    'mesh_record': 'meshes',
    'part_record': 'meshes',
    'plotly_gz_base64': 'html',
    'program_header': 'program_csv',
    'render_report': 'html',
    'report_model': 'model',
    'scene_bodies': 'meshes',
    'summary': 'summary',
    'verdict_scope': 'summary',
    'write_outputs': 'outputs',
    'write_program_csv': 'program_csv',
    'write_report': 'html',
}
__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
