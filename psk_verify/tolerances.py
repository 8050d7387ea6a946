"""The one tolerance record.

Every numeric threshold the verifier uses that is not a machine limit lives
here, with its unit. A case may override the user-facing ones in its
``[tolerance]`` table; the numerical ones are documented but fixed.
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Tolerances", "DEFAULT_TOLERANCES", "CASE_KEYS", "MIN_CHORD_MM", "MAX_ZMAP_NODES"]


@dataclass(frozen=True)
class Tolerances:
    # --- user-facing (case ``[tolerance]``) ---
    gouge_mm: float = 0.01
    """Machined surface below the design surface by more than this is a gouge."""
    excess_mm: float = 0.5
    """Machined surface above the design surface by more than this (inside the
    machined region) is excess."""
    scallop_mm: float | None = None
    """Largest allowed scallop height; ``None`` means no part-level scallop limit."""
    chord_mm: float = 0.02
    """Geometric error budget of the manifold cut (one-sided, adds excess only):
    merging straight path runs takes at most 1/4, the ball's tube faceting
    (measured) and the flute polytope the rest (``cut.py``, ``sweep.py``)."""
    zmap_grid_mm: float = 0.05
    """Node spacing of the z-map (second method and in-process stock)."""
    contact_mm: float = 0.01
    """A non-cutting tool part (neck, shank, holder) deeper than this in the
    in-process stock is a collision (``collision:shank-stock``, ``...holder-stock``)."""
    region_margin_mm: float | None = None
    """Machined region: design points within this of the contact path; ``None``:
    half the measured step-over (``deviation.estimate_region_margin``)."""
    max_condition: float = 1.0e3
    """A pose whose scaled leg Jacobian has condition number above this (or is
    rank deficient) is ``singular``. Scaling: see ``hexapod.leg_jacobian``."""

    # --- numerical (fixed, documented) ---
    unit_axis: float = 1.0e-6
    """A CL-file tool axis must satisfy ``| |t| - 1 | <= unit_axis`` (SPEC 8)."""
    antipodal: float = 1.0e-6
    """``1 + t.t0 <= antipodal`` means ``t = -t0``: no unique minimal rotation
    (``unreachable``). The minimal rotation's entries carry a rounding error of
    about ``2 eps / (1 + t.t0)``: at 1e-12 an axis 1e-8 from antipodal (drawn by
    the fuzz suite) broke the ``M t0 = t`` check at 8.6e-9; at 1e-6 (0.08 deg
    from flipped, far outside any joint cone) the error stays below 3e-10."""
    zero_angle: float = 1.0e-15
    """``|t x t0| <= zero_angle`` (and ``t.t0 > 0``) means ``alpha = 0``: M = I."""
    parallel: float = 1.0e-12
    """``|s_j x s_k| <= parallel`` means the two leg lines are parallel (eq 34)."""
    horizontal_offset_mm: float = 1.0e-6
    """Zero pose (eqs 9-10): the legs' horizontal offsets must agree to this."""
    coincident_mm: float = 1.0e-6
    """Two joints closer than this are the same joint: the machine is refused."""
    fk_residual_mm: float = 1.0e-11
    """Forward kinematics stops when every leg length matches to this."""
    fk_max_iterations: int = 50
    fk_branch_mm: float = 1.0e-4
    """``fk_branch``: forward kinematics of the leg lengths as written (program.csv,
    9 decimals), seeded from the commanded pose, must put CL and every platform
    joint within this of their commanded positions (``hexapod.commanded_assembly``).
    Far above what the rounding to 9 decimals moves a pose the conditioning check
    accepts (measured: at most 3e-9 mm on the passing cases, 1.5e-7 mm on the
    paper-ellipsoid steps with rcond >= 1e-3; the rounding reaches 1e-4 mm near
    rcond 6e-7), far below the scene's ``gjk_margin_mm`` and the ``gouge_mm``
    default, so a pose inside it is the commanded pose for every check; the other
    assemblies of the same lengths found after far steps were 136-255 mm away."""
    gjk_margin_mm: float = 2.0e-3
    """Subtracted from every FCL distance in the scene: FCL's GJK reads curved
    primitives high (optimistic), measured up to 1.3e-3 mm for sphere-ellipsoid and
    1.5e-4 mm for cylinder-cylinder, so scene distances stay lower bounds."""
    sweep_mm: float = 1.0e-3
    """Between steps the scene proves no pair penetrates deeper than this."""
    depth_certify_mm: float = 1.0e-6
    """Mesh penetration depth (``penetration.py``): convex pieces overlapping by less than
    this count as apart when a translation is checked to free two bodies (touching at the MTD)."""
    depth_bracket_mm: float = 1.0e-3
    """Mesh penetration depth: bisection of an uncertified upper bound stops at this bracket."""
    reflex_angle: float = 1.0e-4
    """Convex decomposition (``convex.py``): a dihedral turn below this (rad) is flat -- one planar
    face's triangles, or rounding (a float32 STL of a 96-segment revolve shows turns of ~1e-5 rad
    inside its planar trapezoids). Each piece is also checked against its hull (volume within 1e-6)."""
    sweep_items_per_move: int = 20_000
    """Work cap of the between-step proof, per move: at most this many (sub-interval
    midpoint, body pair) distance evaluations. A pair the proof has not settled when
    its move reaches the cap is ``unproven:<a>-<b>`` (a failing code, with a note),
    never clear. Set well above what hard moves need (a grazing shank, a long retract;
    counts in ``docs/scene.md``), so the cap stops only runaway refinement."""
    sweep_items_total: int = 500_000
    """Work cap of the between-step proof over the whole program: bounds its time (tens
    of seconds at most, docs/decisions.md) and its memory (the frontier is processed in
    chunks of ``scene.SWEEP_CHUNK``).
    Once reached, every pair still open is ``unproven:<a>-<b>``."""
    max_abs_mm: float = 1.0e7
    """Every length read from a case or CL file must satisfy ``|x| <= max_abs_mm``
    (10 km): far beyond any machine, and small enough that squared lengths and
    their differences keep the precision the checks need (no overflow to inf)."""
    min_length_mm: float = 1.0e-6
    """A size read from a case (a key that must be positive or >= 0, in mm) is 0 or at
    least this (a nanometre, below any machine's resolution): its square (1e-12) and
    its ratio to ``max_abs_mm`` (1e13, under 1/eps = 4.5e15) keep the checks finite
    and meaningful. 1e-300 mm semi-axes divided by zero (issue 18)."""
    max_abs_deg: float = 360.0
    """Every angle read from a case satisfies ``|angle| <= max_abs_deg``."""
    min_angle_deg: float = 1.0e-6
    """A positive angle (cones, ``max_surface_tilt_deg``) is at least this: ``tan^2`` of
    1e-300 deg is 0 and the tilt region's axes divided by it (issue 18)."""
    rank_rcond: float = 1.0e-12
    """Reciprocal condition below this is reported as rank deficient."""
    gouge_resolution_mm: float = 1.0e-4
    """Gouge attribution refines each move until its distance bound is this close (``deviation.py``)."""
    body_sample_mm: float = 0.5
    """Spacing of the surface points of neck/shank/holder and of their positions
    along a move, for the in-process stock check."""
    toolpath_axis_mm: float = 1.0e-3
    """A toolpath file's tool axis (CSV, APT, Heidenhain) within this of unit length,
    ``| |t| - 1 | <= toolpath_axis_mm``, is normalised (and counted in summary.json
    ``warnings`` when it is beyond ``unit_axis``); farther off it is refused naming the
    line. CAM posts print axes to 4 decimals (``|t| = 1.0000528``, issue 13). Unitless."""


DEFAULT_TOLERANCES = Tolerances()


MIN_CHORD_MM = 0.002
"""Smallest ``chord_mm`` a case may set. The cut's sphere and ring facets grow as
``1/sqrt(chord_mm)``, and with them its time and memory: at this budget the cap
case's cut already takes over a minute, far below it it does not finish (issue 18;
timings in docs/decisions.md).
Its upper limit is the tool radius (``case.load_case``): a budget larger than the
ball means nothing, and ``acos(1 - chord/R)`` has no value beyond 2R."""
MAX_ZMAP_NODES = 60_000_000
"""Most nodes the z-map may have over the stock's plan footprint (``footprint area /
zmap_grid_mm^2``): time and memory grow with the nodes, and a tiny grid would ask for
petabytes (issue 18; the cap case's peaks in docs/decisions.md). A finer grid is refused naming ``tolerance.zmap_grid_mm``; its upper
limit is the tool radius (a coarser grid cannot see the ball's scallops)."""

CASE_KEYS = ("gouge_mm", "excess_mm", "scallop_mm", "chord_mm", "zmap_grid_mm", "contact_mm", "region_margin_mm")
"""The ``[tolerance]`` keys (mm, each > 0) a case may set, named as the fields; plus ``max_condition`` (>= 1).
Read by :func:`psk_verify.io.tables.read_tolerances`."""

