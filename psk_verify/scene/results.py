"""The scene check's result records and the names all parts of the scene share.

:class:`SceneResult` (per step and per pair distances, reasons, depths), :class:`SceneTiming`
and :class:`SweepWork` (what the between-step proof did and where it stopped), returned by
:func:`~psk_verify.scene.check.check_scene`. Records only: the pipeline and the report read
them without the fcl world. ``SWEEP_TOLERANCE_MM`` and ``GJK_MARGIN_MM`` are the default
record's ``sweep_mm`` and ``gjk_margin_mm`` (documented values; a check uses the record it is
given).
"""
from __future__ import annotations
from dataclasses import dataclass
import numpy as np
from ..reasons import ReasonTable
from ..tolerances import DEFAULT_TOLERANCES
from ..vocabulary import LEG_PAIR_NAMES

__all__ = ['SceneResult', 'SceneTiming', 'SweepWork', 'SWEEP_TOLERANCE_MM']

SWEEP_TOLERANCE_MM = DEFAULT_TOLERANCES.sweep_mm
"""The default record's ``sweep_mm`` (documented value only: a check uses the record it is given)."""
GJK_MARGIN_MM = DEFAULT_TOLERANCES.gjk_margin_mm
"""The default record's ``gjk_margin_mm`` (documented value only, as ``SWEEP_TOLERANCE_MM``)."""
LEGS_MODEL_PIECES = 8
"""Legs interpolation: pieces per move whose chords estimate the speeds (first order)."""
SWEEP_CHUNK = 4096
"""Frontier items evaluated at once (bounds the poses' transforms held in memory)."""


@dataclass(frozen=True)
class SceneTiming:
    steps_s: float  # end-pose check, wall seconds
    sweep_s: float  # between-step check, wall seconds
    fcl_calls: int  # FCL distance calls at the steps
    sweep_fcl_calls: int  # FCL distance calls between steps
    sweep_samples: int  # intermediate poses evaluated


@dataclass(frozen=True)
class SweepWork:
    """What the between-step proof did, and where it stopped (deterministic counts)."""

    items: int  # (sub-interval midpoint, body pair) distance evaluations
    samples: int  # intermediate poses evaluated
    fcl_calls: int
    items_per_move_cap: int
    items_total_cap: int
    unproven_moves: tuple[int, ...] = ()  # steps whose move into them has an unproven pair
    total_cap_reached: bool = False

    def summary(self) -> dict:
        return {"items": self.items, "samples": self.samples, "items_per_move_cap": self.items_per_move_cap,
                "items_total_cap": self.items_total_cap, "unproven_moves": len(self.unproven_moves),
                "first_unproven_step": self.unproven_moves[0] if self.unproven_moves else None,
                "total_cap_reached": self.total_cap_reached}

    def note(self) -> str | None:
        if not self.unproven_moves:
            return None
        k = len(self.unproven_moves)
        why = ("the program's cap was reached" if self.total_cap_reached else "the per-move cap was reached")
        return (f"between-step collision proof not finished on {k} move(s) (first: into step {self.unproven_moves[0]}): "
                f"{why} (sweep_items_per_move = {self.items_per_move_cap}, sweep_items_total = {self.items_total_cap} "
                f"distance evaluations); their open pairs are reported unproven:<a>-<b>, not clear")


@dataclass(frozen=True)
class SceneResult:
    """Per-step scene verdict. Distances mm, signed (negative = penetration)."""

    pairs: tuple[str, ...]  # the checked body pairs (P), SPEC 8 order
    distance: np.ndarray  # (N, P): exact where ``exact``, else a lower bound (AABB)
    exact: np.ndarray  # (N, P) bool
    min_clearance: np.ndarray  # (N,) smallest distance of any checked pair
    min_pair: tuple[str, ...]  # (N,) the pair holding it
    reasons: ReasonTable  # (N, codes): the codes that occur, sorted (psk_verify.reasons)
    leg_leg: np.ndarray  # (N, 15) real strut shape, pairs LEG_PAIR_NAMES
    leg_leg_capsule: np.ndarray  # (N, 15) capsule lower bound of the whole strut
    leg_pairs: tuple[str, ...] = LEG_PAIR_NAMES
    clearance: float = 1.0
    timing: SceneTiming | None = None
    eq34: dict | None = None  # eq34_disagreement(...) when check_scene got the core's eq 34 values
    legs: str = ""  # the leg model used, for the report
    mesh_depth: dict | None = None  # penetration depths of mesh pieces: how many, how many exact, widest bracket
    unproven: np.ndarray | None = None  # (N, P) bool: the between-step proof stopped at its work cap
    sweep: SweepWork | None = None
    notes: tuple[str, ...] = ()  # for summary.json ``notes`` (e.g. moves left unproven)
    gjk_margin_mm: float = GJK_MARGIN_MM  # the record's the check used (check_scene sets both)
    sweep_tolerance_mm: float = SWEEP_TOLERANCE_MM

    @property
    def ok(self) -> np.ndarray:
        return self.reasons.ok

    def column(self, pair: str) -> np.ndarray:
        return self.distance[:, self.pairs.index(pair)]

    def summary(self) -> dict:
        """JSON-ready digest for summary.json (``scene`` key)."""
        N = self.reasons.steps
        out: dict = {"pairs_checked": len(self.pairs), "clearance_mm": self.clearance, "legs": self.legs,
                     "gjk_margin_mm": self.gjk_margin_mm, "sweep_tolerance_mm": self.sweep_tolerance_mm}
        if N and np.any(np.isfinite(self.min_clearance)):
            i = int(np.nanargmin(self.min_clearance))
            out["min_clearance"] = {"value": float(self.min_clearance[i]), "step": i, "pair": self.min_pair[i]}
            n, c = np.unravel_index(int(np.nanargmin(self.leg_leg)), self.leg_leg.shape)
            out["leg_leg_min"] = {"value": float(self.leg_leg[n, c]), "step": int(n), "pair": self.leg_pairs[c],
                                  "capsule": float(self.leg_leg_capsule[n, c])}
            n, c = np.unravel_index(int(np.nanargmin(self.leg_leg_capsule)), self.leg_leg_capsule.shape)
            out["leg_leg_capsule_min"] = {"value": float(self.leg_leg_capsule[n, c]), "step": int(n), "pair": self.leg_pairs[c]}
        out["failures"] = dict(sorted(self.reasons.counts().items()))
        if self.timing is not None:
            t = self.timing
            out["timing"] = {"steps_s": t.steps_s, "sweep_s": t.sweep_s, "fcl_calls": t.fcl_calls,
                             "sweep_fcl_calls": t.sweep_fcl_calls, "sweep_samples": t.sweep_samples}
        if self.eq34 is not None:
            out["eq34_vs_true"] = self.eq34
        if self.mesh_depth is not None:
            out["mesh_depth"] = self.mesh_depth
        if self.sweep is not None:
            out["sweep"] = self.sweep.summary()
        return out
