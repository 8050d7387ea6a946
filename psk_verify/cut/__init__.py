"""Material removal (manifold3d) checked by a z-map: tubes, unions, z-map, deviation
of the machined part from the design surface, the cut simulation.

Public names are re-exported lazily (PEP 562): importing the package loads no
submodule; ``psk_verify.cut.NAME`` loads the module that defines NAME on first use.
"""
from ..lazy import lazy_exports

_EXPORTS = {
    'CONTACT_POINT_BUDGET': 'contacts',
    'CutResult': 'results',
    'DeviationStats': 'deviation',
    'GougeBounds': 'deviation',
    'MAX_RINGS': 'sweep',
    'RangeMax': 'zmap',
    'Stock': 'stock',
    'SweepPlan': 'results',
    'TubeSpec': 'sweep',
    'ZMap': 'zmap',
    'ball_path': 'pieces',
    'band_inradius': 'sweep',
    'body_contacts': 'contacts',
    'body_surface_points': 'zmap',
    'capsule_bottom': 'zmap',
    'capsule_bottom_cross': 'contacts',
    'cc_samples': 'deviation',
    'contact_sample_plan': 'contacts',
    'cut_region': 'simulate',
    'dedupe': 'sweep',
    'dilated_max': 'zmap',
    'estimate_region_margin': 'deviation',
    'excess_bounds': 'bounds',
    'finish_manifold_cut': 'unions',
    'flute_items': 'pieces',
    'flute_polytope': 'polytopes',
    'flute_reach': 'pieces',
    'gentle_region_deviation': 'deviation',
    'gouge_attribution': 'deviation',
    'gouge_bounds': 'deviation',
    'manifold_cut': 'unions',
    'merge_straight_runs': 'pieces',
    'mesh_deviation': 'deviation',
    'mesh_precision_mm': 'unions',
    'near_path_mask': 'zmap',
    'plane_clips': 'pieces',
    'refine_zmap_excess': 'bounds',
    'ring_normals': 'sweep',
    'simulate_cut': 'simulate',
    'sphere_polytope': 'polytopes',
    'split_pieces': 'sweep',
    'start_capsule_unions': 'unions',
    'start_sweep': 'simulate',
    'start_sweep_unions': 'unions',
    'stock_reach_box': 'contacts',
    'submit_flute_hulls': 'unions',
    'tube_error': 'sweep',
    'tube_mesh': 'sweep',
    'tube_spec': 'sweep',
    'zmap_deviation': 'deviation',
    'zmap_sampling_error': 'zmap',
}
__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
