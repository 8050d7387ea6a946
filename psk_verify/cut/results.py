"""The cut's result records: what :func:`~psk_verify.cut.simulate.simulate_cut` returns.

:class:`CutResult` holds both methods' numbers (:class:`MethodNumbers`, manifold and z-map),
the headline deviations, gouge and excess with their error bounds, the per-step reasons and
the machined solid; :class:`SweepPlan` what the manifold cut swept (pieces, chord errors). A
module of records only, so the pipeline and the report read a cut without importing how it
was made.
"""
from __future__ import annotations

from typing import TYPE_CHECKING
from dataclasses import dataclass, field
import numpy as np
import manifold3d as m3d
from .deviation import ZMAP_MAX_SLOPE_DEG
from ..geometry.decimate import DisplayMesh, display_mesh
from ..reasons import CUT_STEP_CODES, RAPID_STOCK, ReasonTable
from ..tolerances import Tolerances
from .unions import ManifoldCut

if TYPE_CHECKING:
    from .sweep import TubeSpec

__all__ = ['SweepPlan', 'CutResult']


# ----------------------------------------------------------------------------- result
@dataclass(frozen=True)
class MethodNumbers:
    """One method's part-level numbers (mm)."""

    method: str
    max_gouge_mm: float
    max_excess_mm: float
    scallop_max_mm: float
    scallop_mean_mm: float
    removed_volume_mm3: float
    samples: int
    error_bound_mm: float
    """How far this method's maxima may lie from the true machined surface's, one-sided:
    manifold reads high by at most the chord error; the z-map reads low by at most its sampling error."""


@dataclass(frozen=True)
class CutResult:
    """Everything the cut check found. Per-step arrays have length N (steps).

    Per step: ``gouge`` (the move into the step, or the step pose for step 0,
    brings the ball centre closer to the design surface than R - gouge_tol),
    ``gouge_depth_mm`` (R minus the smallest centre distance on that move, > 0
    means the ball went below the surface; may be <= gouge_tol where not
    flagged), ``shank_stock`` / ``holder_stock`` (collision of the non-cutting
    parts with the in-process stock at the step or during the move into it)
    and their penetrations.

    Part level, the headline numbers (each a bound of the truth):

    - ``max_gouge_mm``: an **upper bound** of the deepest point the tool left
      below the design surface: the largest of the ball's analytic bound
      (:func:`psk_verify.cut.deviation.gouge_bounds`) and both methods' readings
      (each a real machined point: lower bounds); where the manifold reads
      deeper than the ball can reach (the flutes' own gouge), its reading
      plus its chord error. A flute gouge shallower than the ball's bound
      plus the chord error can go unseen by that rule, by at most the chord
      error (only the manifold models the flutes). The truth lies in
      ``[max_gouge_mm - max_gouge_error_mm, max_gouge_mm]``. (The manifold
      alone reads low by up to its chord error: a true 0.020 mm gouge read
      0.0067 mm, issue 19.)
    - ``max_excess_mm`` = ``scallop_max_mm``: an **upper bound** of the highest
      machined point above the design surface inside the machined region, the
      top of ``scallop_bounds_mm``, a two-sided bracket of the truth (the
      intersection of the manifold's interval ``[m - chord error / cos, m]``
      and the z-map's ``[z, z + sampling error]``, the z-map refined locally
      where a limit falls inside it: :func:`excess_bounds`,
      :func:`refine_zmap_excess`); ``scallop_error_mm`` is its width: the truth
      lies within it below ``scallop_max_mm``. The ``excess`` and ``scallop``
      verdicts compare the upper bound with ``excess_mm`` / ``scallop_mm``: never
      a wrong pass, and the verdict follows the truth whenever the truth is
      farther than that error from the limit (a false alarm needs a truth
      within ``scallop_error_mm`` below the limit, after refinement).
    - ``scallop_mean_mm`` (the manifold's, reads high), both methods' numbers,
      their agreement, ``chord_error_mm`` (the manifold's faceting + path
      merging, one-sided), ``removed_volume_mm3`` (manifold).

    ``part_failures`` lists the part-level codes: ``excess``, ``scallop``, and
    ``no_contact`` (neither method removed any material: the program never
    touches the stock, so nothing of the part was machined or checked).
    """

    gouge: np.ndarray
    gouge_depth_mm: np.ndarray
    shank_stock: np.ndarray
    holder_stock: np.ndarray
    shank_penetration_mm: np.ndarray
    holder_penetration_mm: np.ndarray
    max_gouge_mm: float
    max_excess_mm: float
    scallop_max_mm: float
    scallop_mean_mm: float
    removed_volume_mm3: float
    chord_error_mm: float
    tube_sides: int  # corners of the ball tube's rings (psk_verify.cut.sweep.TubeSpec.sides)
    region_margin_mm: float
    manifold: MethodNumbers
    zmap: MethodNumbers
    agreement_mm: float
    """Largest difference of max gouge / max excess between the methods."""
    agreement_bound_mm: float
    """Sum of the two methods' stated error bounds: ``agreement_mm`` must not exceed it."""
    methods_agree: bool
    tolerances: Tolerances
    part_failures: tuple[str, ...]
    machined: m3d.Manifold = field(repr=False)
    deviation_points: np.ndarray = field(repr=False)  # (S, 3) decimated samples on the machined surface
    deviation_mm: np.ndarray = field(repr=False)  # (S,) signed deviation (+ above design)
    timings_s: dict = field(default_factory=dict)
    worker_peak_rss_mb: tuple[float, ...] = ()
    """Peak resident set of each union worker process (MB; empty when the unions ran in-process)."""
    compared_fraction: float = 1.0
    """Share of the machined region where the two methods are compared (design slope within
    ``deviation.ZMAP_MAX_SLOPE_DEG``; steeper parts are the manifold's alone)."""
    max_gouge_error_mm: float = 0.0
    """``max_gouge_mm`` minus the deepest gouge actually seen (the largest lower bound): the truth
    lies within this below ``max_gouge_mm`` (the ball's bound is refined to ``gouge_resolution_mm``)."""
    scallop_error_mm: float = 0.0
    """Width of ``scallop_bounds_mm``: the truth lies within this below ``scallop_max_mm``."""
    scallop_bounds_mm: tuple[float, float] = (0.0, 0.0)
    """Lower and upper bound of the true highest excess in the machined region (mm)."""
    scallop_refinement: dict = field(default_factory=dict)
    """What the local z-map refinement did (empty when no limit fell inside the bounds)."""
    machined_cut_face: np.ndarray | None = field(default=None, repr=False)
    """(F,) bool per face of :meth:`machined_trimesh`: made by the tool (else the stock's own
    surface, untouched). The report draws and scales its deviation map by it."""
    deviation_in_region: np.ndarray | None = field(default=None, repr=False)
    """(S,) bool per ``deviation_points`` sample: inside the machined region, where excess
    is judged (gouge is judged at every sample). The report's colour scale comes from it."""
    rapid_stock: np.ndarray | None = field(default=None, repr=False)
    """(N,) bool: the rapid move into the step takes the ball into the initial stock
    (``rapid_stock``, :mod:`psk_verify.cut.rapid`); None when the program has no rapid."""

    @property
    def reasons(self) -> ReasonTable:
        """The cut's reason table (SPEC 8; the codes that occur, sorted): ``gouge``,
        ``collision:shank-stock``, ``collision:holder-stock`` from :attr:`gouge`,
        :attr:`shank_stock`, :attr:`holder_stock`."""
        found = (self.gouge, self.shank_stock, self.holder_stock)
        columns = dict(zip(CUT_STEP_CODES, found, strict=True))
        if self.rapid_stock is not None:
            columns[RAPID_STOCK] = self.rapid_stock
        return ReasonTable.occurred(columns, steps=len(self.gouge))

    def step_reasons(self) -> list[list[str]]:
        """Reason codes per step, in :attr:`reasons`' column order (sorted)."""
        return [list(r) for r in self.reasons.per_step()]

    def machined_trimesh(self):
        """The machined part as a ``trimesh.Trimesh`` (for ``DIR/machined.stl``)."""
        import trimesh

        me = self.machined.to_mesh()
        return trimesh.Trimesh(np.asarray(me.vert_properties)[:, :3], np.asarray(me.tri_verts), process=False)

    def display_mesh(self, surface, *, max_faces: int, decimals: int) -> DisplayMesh:
        """The machined part as the report draws it: decimated to ``max_faces`` (the
        tool-made faces, :attr:`machined_cut_face`, apart from the stock's own and
        first), vertices rounded to ``decimals``, each with its exact signed distance
        to the design ``surface`` (:func:`psk_verify.geometry.decimate.display_mesh`).
        Handed to the report as data, so that the report never reaches into the cut."""
        me = self.machined.to_mesh()
        V = np.asarray(me.vert_properties, float)[:, :3]
        F = np.asarray(me.tri_verts, np.int64).reshape(-1, 3)
        made = self.machined_cut_face
        made = np.ones(len(F), bool) if made is None or len(made) != len(F) else np.asarray(made, bool)
        return display_mesh(V, F, made, surface, max_faces=max_faces, decimals=decimals)

    def summary(self) -> dict:
        """The ``cut`` section of summary.json (plain floats)."""
        def meth(mn: MethodNumbers):
            return {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in mn.__dict__.items()}

        return {
            "max_gouge_mm": self.max_gouge_mm,
            "max_gouge_error_mm": self.max_gouge_error_mm,
            "max_excess_mm": self.max_excess_mm,
            "scallop_max_mm": self.scallop_max_mm,
            "scallop_error_mm": self.scallop_error_mm,
            "scallop_bounds_mm": [float(x) for x in self.scallop_bounds_mm],
            "bounds": {"max_gouge_mm": "upper bound (true gouge in [max_gouge_mm - max_gouge_error_mm, max_gouge_mm])",
                       "scallop_max_mm": "upper bound (true scallop in [scallop_max_mm - scallop_error_mm, scallop_max_mm] = scallop_bounds_mm)",
                       "max_excess_mm": "the same upper bound as scallop_max_mm"},
            "scallop_mean_mm": self.scallop_mean_mm,
            "removed_volume_mm3": self.removed_volume_mm3,
            "chord_error_mm": self.chord_error_mm,
            "region_margin_mm": self.region_margin_mm,
            "gouge_steps": int(np.count_nonzero(self.gouge)),
            "shank_stock_steps": int(np.count_nonzero(self.shank_stock)),
            "holder_stock_steps": int(np.count_nonzero(self.holder_stock)),
            "tolerance": {"gouge_mm": self.tolerances.gouge_mm, "excess_mm": self.tolerances.excess_mm,
                          "scallop_mm": self.tolerances.scallop_mm, "chord_mm": self.tolerances.chord_mm,
                          "zmap_grid_mm": self.tolerances.zmap_grid_mm},
            "methods": {"manifold": meth(self.manifold), "zmap": meth(self.zmap)},
            "agreement_mm": self.agreement_mm,
            "agreement_bound_mm": self.agreement_bound_mm,
            "methods_agree": self.methods_agree,
            "compared_region": {"max_slope_deg": ZMAP_MAX_SLOPE_DEG, "fraction": self.compared_fraction},
            "part_failures": list(self.part_failures),
            "scallop_refinement": dict(self.scallop_refinement),
            **({} if self.rapid_stock is None else {"rapid_stock_steps": int(np.count_nonzero(self.rapid_stock))}),
        }


@dataclass(frozen=True)
class SweepPlan:
    """What :func:`start_sweep` decided: the tube faceting, the path merging and the flute hulls."""

    spec: "TubeSpec"  # psk_verify.cut.sweep.TubeSpec
    ball_shrink_mm: float  # straight runs of the ball path merged within this
    flute_shrink_mm: float
    flute_error_mm: float
    flute_hulls: int  # moves whose flutes reach under their clip plane
    tube_pieces: int

    def faceting(self, mc: ManifoldCut) -> float:
        """The cut's one-sided chord error: tubes (measured) or flutes, each with its merging."""
        return max(self.ball_shrink_mm + mc.tube_error_mm,
                   self.flute_shrink_mm + self.flute_error_mm if self.flute_hulls else 0.0)
