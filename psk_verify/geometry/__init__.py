"""Geometry that needs numpy only: rotations, segment distances, the design surface,
the tool, toolpaths on the surface (eqs 1-8), mesh decimation for display. Imports only the base layer.

Public names are re-exported lazily (PEP 562): importing the package loads no
submodule; ``psk_verify.geometry.NAME`` loads the module that defines NAME on first use.
"""
from ..lazy import lazy_exports

_EXPORTS = {
    'DisplayMesh': 'decimate',
    'E_Z': 'rotations',
    'Ellipsoid': 'surface',
    'FEED_AXES': 'toolpath',
    'MAX_RASTER_STEPS': 'toolpath',
    'MESH_KIND': 'meshsurface',
    'MeshSurface': 'meshsurface',
    'NonUnitAxisError': 'rotations',
    'PATTERNS': 'toolpath',
    'Plane': 'surface',
    'RasterSpec': 'toolpath',
    'SURFACE_KINDS': 'surface',
    'SolidMesh': 'surface',
    'Surface': 'surface',
    'TOOL_KEYS': 'tool',
    'Tool': 'tool',
    'ToolSegment': 'tool',
    'Toolpath': 'toolpath',
    'axis_angle': 'rotations',
    'cc_frame': 'toolpath',
    'decimate_apart': 'decimate',
    'decimate_mesh': 'decimate',
    'display_mesh': 'decimate',
    'clip_segments_to_box': 'segments',
    'ellipsoid_closest_point': 'ellipsoid',
    'minimal_rotation_from_z': 'rotations',
    'paper_binormal': 'toolpath',
    'point_segment_distance': 'segments',
    'raster': 'toolpath',
    'rodrigues': 'rotations',
    'rotation_angle': 'rotations',
    'segment_distance': 'segments',
    'skew': 'rotations',
    'slerp': 'rotations',
    'tool_axis': 'toolpath',
    'unit_axes': 'rotations',
}
__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
