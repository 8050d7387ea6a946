"""The kinematic core, numpy only: the machine, IK/FK (eqs 9-21), the constraints
(eqs 22-35), the fused program evaluation, the table planner (Tables 2-3) and the
motion between steps. Never imports fcl, manifold3d or trimesh.

Public names are re-exported lazily (PEP 562): importing the package loads no
submodule; ``psk_verify.kinematics.NAME`` loads the module that defines NAME on first use.
"""
from ..lazy import lazy_exports

_EXPORTS = {
    'AssemblyCheck': 'hexapod',
    'BLOCK': 'program',
    'EQ34_PAIRS': 'constraints',
    'ForwardSolutions': 'hexapod',
    'LEG_PAIRS': 'constraints',
    'LegConstraints': 'constraints',
    'LegMargins': 'constraints',
    'MAX_CELLS': 'table',
    'MAX_LATTICE_STEPS': 'table',
    'Machine': 'hexapod',
    'MachineError': 'hexapod',
    'Motion': 'motion',
    'Plan': 'table',
    'PoseSamples': 'motion',
    'Poses': 'hexapod',
    'ProgramKinematics': 'program',
    'Table': 'table',
    'build_machine': 'hexapod',
    'closest_pair': 'constraints',
    'commanded_assembly': 'hexapod',
    'compose_incremental_rotations': 'hexapod',
    'cone_angle_components': 'constraints',
    'cone_angles': 'constraints',
    'cones_disjoint': 'table',
    'eq34': 'constraints',
    'eq34_components': 'constraints',
    'evaluate_legs': 'constraints',
    'evaluate_program': 'program',
    'feasible_offsets': 'table',
    'forward_kinematics': 'hexapod',
    'inverse_kinematics': 'hexapod',
    'jacobian_rcond': 'hexapod',
    'joints_on_circle': 'hexapod',
    'leg_jacobian': 'hexapod',
    'leg_margins': 'constraints',
    'leg_pair_distances': 'constraints',
    'leg_pair_distances_components': 'constraints',
    'nearest_feasible_offset': 'table',
    'paper_eq18_platform_joints': 'hexapod',
    'paper_eq21_leg_lengths': 'hexapod',
    'paper_incremental_angles': 'hexapod',
    'paper_rotation': 'hexapod',
    'paper_rotation_axis': 'hexapod',
    'plan_offsets': 'table',
    'platform_rotation': 'hexapod',
    'travel_margin': 'constraints',
}
__all__ = sorted(_EXPORTS)

__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
