"""The scene check's result records and the names all parts of the scene share.

:class:`SceneResult` (per-step minima, the distances where a pair carries a code, reasons,
depths; the full per-pair tables on request: :class:`SceneTables`), :class:`SceneTiming`
and :class:`SweepWork` (what the between-step proof did and where it stopped), returned by
:func:`~psk_verify.scene.check.check_scene`. Records only: the pipeline and the report read
them without the fcl world. ``SWEEP_TOLERANCE_MM`` and ``GJK_MARGIN_MM`` are the default
record's ``sweep_mm`` and ``gjk_margin_mm`` (documented values; a check uses the record it is
given).
"""
from __future__ import annotations
import operator
from collections.abc import Sequence
from dataclasses import dataclass
import numpy as np
from ..reasons import ReasonTable
from ..tolerances import DEFAULT_TOLERANCES
from ..vocabulary import LEG_PAIR_NAMES

__all__ = ['SceneResult', 'SceneTiming', 'SweepWork', 'SWEEP_TOLERANCE_MM', 'PairEntries', 'PairNames', 'SceneTables',
           'TableNotKept']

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


def pair_index_dtype(n: int):
    """The smallest signed integer type holding indices below ``n`` (pair columns, 1-2 bytes)."""
    return np.int16 if n < 2 ** 15 else np.int32


class PairNames(Sequence):
    """The pair name of every step, read from a small integer index (``SceneResult.min_pair``).

    Behaves as the tuple of names it stands for (indexing, slices give tuples, iteration,
    ``==`` with any sequence of names) while holding one small integer per step instead of
    one Python reference (8 B) per step.
    """

    def __init__(self, names: tuple[str, ...], index: np.ndarray):
        self.names = tuple(names)
        self.index = np.asarray(index)

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i):
        if isinstance(i, slice):
            names = self.names
            return tuple(names[j] for j in self.index[i].tolist())
        return self.names[int(self.index[operator.index(i)])]

    def __iter__(self):
        names = self.names
        return (names[j] for j in self.index.tolist())

    def __eq__(self, other):
        if isinstance(other, PairNames) and self.names == other.names:
            return np.array_equal(self.index, other.index)
        if isinstance(other, Sequence) and not isinstance(other, str):
            return len(other) == len(self) and tuple(self) == tuple(other)
        return NotImplemented

    __hash__ = None

    def __repr__(self) -> str:
        return f"PairNames({len(self)} steps of {len(self.names)} pairs)"


@dataclass(frozen=True)
class PairEntries:
    """Distances at chosen (step, pair) entries, sparse (COO), sorted by step then pair.

    The scene keeps, besides its per-step minima, the distance of every (step, pair) where
    the pair carries a code at that step (``collision``/``leg_leg``, ``near_miss``, ``swept``,
    ``unproven``): the values the report's failure table and explanations print.
    """

    step: np.ndarray  # (M,) int64
    pair: np.ndarray  # (M,) column in SceneResult.pairs
    value: np.ndarray  # (M,) float64 mm, as the full table holds it
    exact: np.ndarray  # (M,) bool, as the full table holds it

    def __len__(self) -> int:
        return len(self.step)


@dataclass(frozen=True)
class SceneTables:
    """The full per-step tables, kept only by ``check_scene(..., keep_tables=True)`` (tests
    that compare every pair at every step with an independent computation): (N, P)
    ``distance`` (exact where ``exact``, else a lower bound), ``exact``, ``unproven`` (the
    between-step proof stopped at its cap) and (N, 15) ``leg_leg_capsule``."""

    distance: np.ndarray
    exact: np.ndarray
    unproven: np.ndarray
    leg_leg_capsule: np.ndarray


class TableNotKept(AttributeError):
    """A full (N, P) table was asked of a SceneResult made without ``keep_tables=True``."""


@dataclass(frozen=True)
class SceneResult:
    """Per-step scene verdict. Distances mm, signed (negative = penetration).

    What is kept per step (issue 13: bounded memory on long programs) is what the outputs
    print: ``min_clearance`` and its pair (program.csv), ``leg_leg`` (program.csv's
    ``leg_leg_12``.., the report's ``leg_leg`` codes, the eq 34 digest) and the reason table;
    plus the distance of every (step, pair) entry that carries a code (:attr:`flagged`, read
    with :meth:`distances_at`), each pair's minimum over the program (:attr:`pair_min`) and the
    capsule bound's minima for the summary. The full (N, P) ``distance``, ``exact``,
    ``unproven`` and (N, 15) ``leg_leg_capsule`` are kept only when ``check_scene`` is called
    with ``keep_tables=True`` (``tables``); asking for them otherwise raises
    :class:`TableNotKept`. Every value is the same either way.
    """

    pairs: tuple[str, ...]  # the checked body pairs (P), SPEC 8 order
    min_clearance: np.ndarray  # (N,) smallest distance of any checked pair (NaN: step without a pose)
    min_pair_index: np.ndarray  # (N,) its column in ``pairs`` (min_pair: the names)
    reasons: ReasonTable  # (N, codes): the codes that occur, sorted (psk_verify.reasons)
    leg_leg: np.ndarray  # (N, 15) real strut shape, pairs LEG_PAIR_NAMES
    flagged: PairEntries  # distances where a pair carries a code
    pair_min: np.ndarray  # (P,) each pair's smallest distance over the measured steps
    pair_min_step: np.ndarray  # (P,) the first step holding it
    leg_leg_capsule_min: tuple[float, int, int] | None = None  # (value, step, leg pair column) of the capsule bound
    leg_leg_min: tuple[float, int, int, float] | None = None  # (value, step, leg pair column, capsule bound there) of ``leg_leg``
    leg_pairs: tuple[str, ...] = LEG_PAIR_NAMES
    clearance: float = 1.0
    timing: SceneTiming | None = None
    eq34: dict | None = None  # eq34_disagreement(...) when check_scene got the core's eq 34 values
    legs: str = ""  # the leg model used, for the report
    mesh_depth: dict | None = None  # penetration depths of mesh pieces: how many, how many exact, widest bracket
    sweep: SweepWork | None = None
    notes: tuple[str, ...] = ()  # for summary.json ``notes`` (e.g. moves left unproven)
    gjk_margin_mm: float = GJK_MARGIN_MM  # the record's the check used (check_scene sets both)
    sweep_tolerance_mm: float = SWEEP_TOLERANCE_MM
    tables: SceneTables | None = None  # the full tables, with keep_tables=True only

    @property
    def ok(self) -> np.ndarray:
        return self.reasons.ok

    @property
    def min_pair(self) -> PairNames:
        """(N,) the pair holding ``min_clearance`` at each step, as names (a tuple-like view)."""
        return PairNames(self.pairs, self.min_pair_index)

    def _table(self, name: str) -> np.ndarray:
        if self.tables is None:
            raise TableNotKept(f"SceneResult.{name}: the full table is kept only by check_scene(..., keep_tables=True); "
                               "this record holds the distances where a pair carries a code (distances_at) and the per-step minima")
        return getattr(self.tables, name)

    @property
    def distance(self) -> np.ndarray:
        """(N, P) every pair's distance at every step (``keep_tables=True`` only)."""
        return self._table("distance")

    @property
    def exact(self) -> np.ndarray:
        """(N, P) bool, where ``distance`` is exact, not only a lower bound (``keep_tables=True`` only)."""
        return self._table("exact")

    @property
    def unproven(self) -> np.ndarray:
        """(N, P) bool, the between-step proof stopped at its work cap (``keep_tables=True`` only)."""
        return self._table("unproven")

    @property
    def leg_leg_capsule(self) -> np.ndarray:
        """(N, 15) capsule lower bound of the whole strut (``keep_tables=True`` only)."""
        return self._table("leg_leg_capsule")

    def column(self, pair: str) -> np.ndarray:
        """(N,) one pair's distance at every step (``keep_tables=True`` only)."""
        return self.distance[:, self.pairs.index(pair)]

    def distances_at(self, rows, pairs=None) -> np.ndarray:
        """(len(rows), len(pairs)) distances at steps ``rows`` of ``pairs`` (names; default
        every pair, in ``self.pairs`` order): every value with ``keep_tables``; else the
        entries of :attr:`flagged` (every (step, pair) carrying a code there: the values the
        report prints), NaN elsewhere. Sized by the rows asked, never by the program."""
        rows = np.asarray(rows, np.int64).reshape(-1)
        cols = np.arange(len(self.pairs)) if pairs is None else np.array([self.pairs.index(p) for p in pairs], int)
        if self.tables is not None:
            return np.asarray(self.tables.distance, float)[np.ix_(rows, cols)]
        u, inv = np.unique(rows, return_inverse=True)
        where = np.full(len(self.pairs), -1)
        where[cols] = np.arange(len(cols))
        out = np.full((len(u), len(cols)), np.nan)
        f = self.flagged
        if len(u) and len(f):
            pos = np.minimum(np.searchsorted(u, f.step), len(u) - 1)
            hit = (u[pos] == f.step) & (where[f.pair] >= 0)
            out[pos[hit], where[f.pair[hit]]] = f.value[hit]
        return out[inv.reshape(-1)]

    def summary(self) -> dict:
        """JSON-ready digest for summary.json (``scene`` key)."""
        N = self.reasons.steps
        out: dict = {"pairs_checked": len(self.pairs), "clearance_mm": self.clearance, "legs": self.legs,
                     "gjk_margin_mm": self.gjk_margin_mm, "sweep_tolerance_mm": self.sweep_tolerance_mm}
        if N and np.any(np.isfinite(self.min_clearance)):
            i = int(np.nanargmin(self.min_clearance))
            out["min_clearance"] = {"value": float(self.min_clearance[i]), "step": i, "pair": self.min_pair[i]}
            v, n, c, cap = self.leg_leg_min
            out["leg_leg_min"] = {"value": float(v), "step": int(n), "pair": self.leg_pairs[c], "capsule": float(cap)}
            v, n, c = self.leg_leg_capsule_min
            out["leg_leg_capsule_min"] = {"value": float(v), "step": int(n), "pair": self.leg_pairs[c]}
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

