"""The collision scene (python-fcl): bodies, penetration depths, the per-step and
between-step checks, export of the posed bodies.

Public names are re-exported lazily (PEP 562): importing the package loads no
submodule; ``psk_verify.scene.NAME`` loads the module that defines NAME on first use.
"""
from ..lazy import lazy_exports

_EXPORTS = {
    'BODY_NAMES': 'bodies',
    'BRACKET_MM': 'penetration',
    'CERTIFY_MM': 'penetration',
    'ConvexDecomposition': 'convex',
    'DEFAULT_CLEARANCE_MM': 'bodies',
    'DepthBounds': 'penetration',
    'LEG_PAIRS': 'bodies',
    'LegStrut': 'bodies',
    'MAX_CONVEX_PARTS': 'convex',
    'MAX_DECOMPOSE_FACES': 'convex',
    'MachineArrays': 'bodies',
    'PairEntries': 'results',
    'PairNames': 'results',
    'Piece': 'bodies',
    'REFLEX_ANGLE': 'convex',
    'SWEEP_TOLERANCE_MM': 'results',
    'Scene': 'world',
    'SceneGeometry': 'bodies',
    'SceneResult': 'results',
    'SceneTables': 'results',
    'SceneTiming': 'results',
    'Solid': 'penetration',
    'SweepProof': 'sweep_proof',
    'SweepWork': 'results',
    'TableNotKept': 'results',
    'allowed_pairs': 'bodies',
    'check_scene': 'check',
    'clear_status': 'check',
    'offset_invariant_pairs': 'check',
    'contained': 'penetration',
    'convex_decomposition': 'convex',
    'convex_geometry': 'penetration',
    'eq34_disagreement': 'check',
    'eq34_disagreement_masks': 'check',
    'export_scene': 'export',
    'mtd_bounds': 'penetration',
    'pair_name': 'bodies',
    'slice_poses': 'sweep_proof',
    'sweep_between_steps': 'sweep_proof',
    'tool_pieces_from': 'bodies',
    'winding_inside': 'convex',
}
__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
