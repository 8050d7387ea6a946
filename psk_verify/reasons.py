"""The reason codes (SPEC 8): one boolean table of which code failed at which step, and
everything the package knows about the codes themselves.

A code is ``family`` or ``family:argument`` -- ``stroke:3``, ``leg_leg:1-2``,
``collision:spindle-part``, ``gouge``. Every stage reports its findings as a
:class:`ReasonTable` (steps x codes, ``True`` = that code fails at that step): the
kinematics (:data:`KINEMATIC_CODES`, every column always present, in that order), the
scene (``psk_verify.scene.check.check_scene``) and the cut
(``psk_verify.cut.results.CutResult.reasons``), and the pipeline
(:func:`psk_verify.verify.verify`) merges them with :meth:`ReasonTable.extend`.

Column order is part of the output: program.csv's ``reasons`` column lists a step's
codes in the table's column order. The merged table is the kinematic codes in
:data:`KINEMATIC_CODES` order, then the scene's codes sorted, then the cut's sorted;
the scene and the cut list only the codes that occurred
(:meth:`ReasonTable.occurred`), so ``extend`` appending in order gives exactly that.

Also here, so that no other module keeps its own copy: the code builders
(:func:`stroke`, :func:`leg_leg`, :func:`collision`, :func:`pair_codes`), the
part-level codes (:data:`PART_LEVEL_CODES`, not per step), the stage that produces each
family (:data:`FAMILY_STAGE`) and the bodies a code names (:func:`bodies_of`).
Standard library and numpy only (the base layer).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping

import numpy as np

from .vocabulary import LEG_PAIRS

__all__ = [
    "ReasonTable",
    "family",
    "stroke",
    "base_cone",
    "platform_cone",
    "table_travel",
    "leg_leg",
    "collision",
    "pair_codes",
    "bodies_of",
    "KINEMATIC_CODES",
    "CUT_STEP_CODES",
    "RAPID_STOCK",
    "PART_LEVEL_CODES",
    "PAIR_FAMILIES",
    "FAMILY_STAGE",
    "NO_CLEAR_OFFSET",
]

LEGS = 6
_AXES = "xyz"
_LEG_PAIRS = tuple((j + 1, k + 1) for j, k in LEG_PAIRS)  # (1, 2), (1, 3), ... (5, 6): 15, 1-based


# ----------------------------------------------------------------------------- code builders
def family(code: str) -> str:
    """The code's family: ``stroke`` for ``stroke:3``, ``gouge`` for ``gouge``."""
    return code.partition(":")[0]


def _leg(j: int) -> int:
    if not 1 <= int(j) <= LEGS or int(j) != j:
        raise ValueError(f"leg number {j!r}: expected 1..{LEGS}")
    return int(j)


def stroke(j: int) -> str:
    """``stroke:<j>``: leg j (1-based) outside its stroke (eq 22)."""
    return f"stroke:{_leg(j)}"


def base_cone(j: int) -> str:
    """``base_cone:<j>``: leg j's base joint past its cone (eq 23)."""
    return f"base_cone:{_leg(j)}"


def platform_cone(j: int) -> str:
    """``platform_cone:<j>``: leg j's platform joint past its cone (eq 24)."""
    return f"platform_cone:{_leg(j)}"


def _axis(axis: str) -> str:
    if axis not in tuple(_AXES):
        raise ValueError(f"table axis {axis!r}: expected one of x, y, z")
    return axis


def table_travel(axis: str) -> str:
    """``table_travel:<axis>``, axis ``x``, ``y`` or ``z`` (eq 35)."""
    return f"table_travel:{_axis(axis)}"


def leg_leg(j: int, k: int) -> str:
    """``leg_leg:<j>-<k>``: legs j and k (1-based, j < k) closer than touching."""
    j, k = _leg(j), _leg(k)
    if not j < k:
        raise ValueError(f"leg pair {j}-{k}: the lower leg comes first (j < k)")
    return f"leg_leg:{j}-{k}"


def _leg_number(body: str) -> int | None:
    if body.startswith("leg") and body[3:].isdigit():
        return _leg(int(body[3:]))
    return None


def collision(pair: str) -> str:
    """The code of a body pair found overlapping at a step: ``collision:<a>-<b>``, except
    two legs, whose collision is ``leg_leg:<j>-<k>`` (SPEC 8)."""
    a, b = pair.split("-")
    ja, jb = _leg_number(a), _leg_number(b)
    if ja is not None and jb is not None:
        return leg_leg(ja, jb)
    return f"collision:{pair}"


PAIR_FAMILIES = ("collision", "near_miss", "swept", "unproven")
"""The families whose argument is a body pair ``<a>-<b>`` (``collision`` of two legs is
``leg_leg:<j>-<k>`` instead, :func:`collision`)."""


def pair_codes(kind: str, pairs) -> tuple[str, ...]:
    """The ``kind`` code of each body pair (``"spindle-part"``...), in the pairs' order."""
    if kind not in PAIR_FAMILIES:
        raise ValueError(f"{kind!r} is not a pair family: expected one of {', '.join(PAIR_FAMILIES)}")
    if kind == "collision":
        return tuple(collision(p) for p in pairs)
    return tuple(f"{kind}:{p}" for p in pairs)


# ----------------------------------------------------------------------------- the vocabulary
STROKE_CODES = tuple(stroke(j) for j in range(1, LEGS + 1))
BASE_CONE_CODES = tuple(base_cone(j) for j in range(1, LEGS + 1))
PLATFORM_CONE_CODES = tuple(platform_cone(j) for j in range(1, LEGS + 1))
TABLE_TRAVEL_CODES = tuple(table_travel(a) for a in _AXES)
LEG_LEG_CODES = tuple(leg_leg(j, k) for j, k in _LEG_PAIRS)  # the kinematic core's LEG_PAIRS order

KINEMATIC_CODES = (("unreachable",) + STROKE_CODES + BASE_CONE_CODES + PLATFORM_CONE_CODES + TABLE_TRAVEL_CODES
                   + ("orientation",) + LEG_LEG_CODES + ("singular", "fk_branch"))
"""The kinematic table's columns, in program.csv's order: ``unreachable`` (t = -t0, no pose),
``stroke:<j>``, ``base_cone:<j>``, ``platform_cone:<j>`` (legs 1..6), ``table_travel:<x|y|z>``,
``orientation`` (no table position inside the travel makes the step feasible), the 15
``leg_leg:<j>-<k>`` (capsule; replaced by the scene's real shape when it runs), ``singular``,
``fk_branch``."""

CUT_STEP_CODES = ("gouge", "collision:shank-stock", "collision:holder-stock")
"""The cut's per-step codes (``CutResult.gouge``, ``shank_stock``, ``holder_stock``)."""

NO_CLEAR_OFFSET = "no_clear_offset"
"""The collision-aware planner's code (issue 15, ``[machine.table] collision_aware``): the
step collides (or comes nearer than the clearance) at every feasible table offset it
tried; it stands beside the step's scene codes, after them in the table."""
RAPID_STOCK = "rapid_stock"
"""The cut's code of a rapid move (APT ``RAPID``/``FROM``, Heidenhain ``FMAX``) whose ball
enters the initial stock (issue 13, ``psk_verify.cut.rapid``); a column only in a
program with rapid moves."""

PART_LEVEL_CODES = ("excess", "scallop", "no_contact")
"""Part-level failure codes (summary.json ``failures``; no step is to blame)."""

FAMILY_STAGE: dict[str, str] = {
    "collision": "scene",
    "swept": "scene",
    "unproven": "scene",
    "near_miss": "scene",
    "gouge": "cut",
    "excess": "cut",
    "scallop": "cut",
    "no_contact": "cut",
    NO_CLEAR_OFFSET: "scene",
    "rapid_stock": "cut",
}
"""Code families produced by a stage after the kinematics (family -> ``"scene"`` or
``"cut"``): an expectation naming one requires that stage. ``collision`` is the scene's
(the cut's ``collision:shank-stock`` / ``holder-stock`` share the family)."""


def bodies_of(code: str) -> list[str]:
    """The bodies (SPEC 8 names) a code blames, in the code's order; ``[]`` for codes that
    name none (``unreachable``, ``orientation``, ``singular``, part-level codes)."""
    kind, _, arg = code.partition(":")
    if kind in ("stroke", "base_cone", "platform_cone"):
        return [f"leg{arg}"]
    if kind == "leg_leg":
        return [f"leg{a}" for a in arg.split("-")]
    if kind in PAIR_FAMILIES:
        return arg.split("-")
    if kind == "table_travel":
        return ["table"]
    if kind in ("leg_speed", "leg_accel"):
        return [f"leg{arg}"]
    if kind in ("table_speed", "table_accel"):
        return ["table"]
    if kind == "gouge":
        return ["ball", "part"]
    if kind == "rapid_stock":
        return ["ball", "stock"]
    if kind == "fk_branch":
        return ["platform"]
    return []


# ----------------------------------------------------------------------------- dynamics and accuracy (issues 14, 16)
def leg_speed(j: int) -> str:
    """``leg_speed:<j>``: leg j's mean speed on the move into the step above
    ``[machine.limits] leg_speed_mm_s`` (``psk_verify.kinematics.dynamics``)."""
    return f"leg_speed:{_leg(j)}"


def leg_accel(j: int) -> str:
    """``leg_accel:<j>``: leg j's acceleration at the step (between the move into it and
    the next) above ``leg_accel_mm_s2``."""
    return f"leg_accel:{_leg(j)}"


def table_speed(axis: str) -> str:
    """``table_speed:<x|y|z>``: the table axis' speed on the move into the step above ``table_speed_mm_s``."""
    return f"table_speed:{_axis(axis)}"


def table_accel(axis: str) -> str:
    """``table_accel:<x|y|z>``: the table axis' acceleration at the step above ``table_accel_mm_s2``."""
    return f"table_accel:{_axis(axis)}"



ACCURACY = "accuracy"
"""``accuracy``: the worst-case tool error along the surface normal (``error_n_mm``, from
``[accuracy]``) exceeds the gouge tolerance ``[tolerance] gouge_mm``."""

DYNAMICS_CODES = (tuple(leg_speed(j) for j in range(1, LEGS + 1)) + tuple(leg_accel(j) for j in range(1, LEGS + 1))
                  + tuple(table_speed(a) for a in _AXES) + tuple(table_accel(a) for a in _AXES))
"""The dynamics codes in their column order (after the kinematic codes; only those that
occur are columns, so a program without limits keeps its table as before)."""

__all__ += ["leg_speed", "leg_accel", "table_speed", "table_accel", "ACCURACY", "DYNAMICS_CODES"]


# ----------------------------------------------------------------------------- the table
@dataclass(frozen=True)
class ReasonTable:
    """Reason codes as a boolean table: ``flags[i, c]`` is code ``codes[c]`` at step i.

    Codes are unique; a step's codes (:meth:`step`) come in column order, which is the
    order program.csv writes them in.
    """

    codes: tuple[str, ...]
    flags: np.ndarray  # (N, C) bool

    def __post_init__(self):
        codes = tuple(self.codes)
        flags = np.asarray(self.flags)
        if flags.dtype != bool:
            flags = flags.astype(bool)
        if flags.ndim != 2 or flags.shape[1] != len(codes):
            raise ValueError(f"flags of shape {flags.shape} for {len(codes)} codes: expected (steps, {len(codes)})")
        if len(set(codes)) != len(codes):
            raise ValueError(f"repeated codes: {sorted({c for c in codes if codes.count(c) > 1})}")
        object.__setattr__(self, "codes", codes)
        object.__setattr__(self, "flags", flags)

    @classmethod
    def from_columns(cls, columns: Mapping[str, np.ndarray], *, steps: int | None = None) -> "ReasonTable":
        """A table from ``{code: (N,) bool}``, columns in the mapping's order. ``steps`` gives
        N when there are no columns (and is checked against them when there are)."""
        cols = [np.asarray(v, bool) for v in columns.values()]
        for code, c in zip(columns, cols):
            if c.ndim != 1 or (steps is not None and len(c) != steps) or len(c) != len(cols[0]):
                raise ValueError(f"column {code!r} has shape {c.shape}: expected ({steps if steps is not None else len(cols[0])},)")
        if not cols:
            if steps is None:
                raise ValueError("a table without columns needs its number of steps")
            return cls((), np.zeros((steps, 0), bool))
        return cls(tuple(columns), np.stack(cols, axis=1))

    @classmethod
    def occurred(cls, columns: Mapping[str, np.ndarray], *, steps: int) -> "ReasonTable":
        """The codes of ``columns`` that fail at some step, sorted: how the scene and the cut
        report (so that their columns follow the kinematic ones in a fixed order)."""
        found = {c: np.asarray(v, bool) for c, v in columns.items() if np.any(v)}
        return cls.from_columns({c: found[c] for c in sorted(found)}, steps=steps)

    @property
    def steps(self) -> int:
        return int(self.flags.shape[0])

    def step(self, i: int) -> list[str]:
        return [self.codes[c] for c in np.nonzero(self.flags[i])[0]]

    def per_step(self) -> tuple[tuple[str, ...], ...]:
        """Every step's codes, in column order (``()`` for a step without any)."""
        out: list[tuple[str, ...]] = [()] * self.steps
        rows, cols = np.nonzero(self.flags)
        for i in np.unique(rows):
            out[i] = tuple(self.codes[c] for c in cols[rows == i])
        return tuple(out)

    @property
    def ok(self) -> np.ndarray:
        return ~self.flags.any(axis=1)

    def counts(self) -> dict[str, int]:
        """Steps per code, for the codes that fail somewhere, in column order."""
        n = self.flags.sum(axis=0)
        return {c: int(k) for c, k in zip(self.codes, n) if k}

    def without(self, family_name: str) -> "ReasonTable":
        """The table without the columns of one family (e.g. ``"leg_leg"``)."""
        keep = [k for k, c in enumerate(self.codes) if family(c) != family_name]
        return ReasonTable(tuple(self.codes[k] for k in keep), self.flags[:, keep])

    def extend(self, other: "ReasonTable | list[str] | tuple[str, ...]", flags: np.ndarray | None = None) -> "ReasonTable":
        """A new table with ``other``'s codes after this one's; a code already present is
        OR-ed in its place. ``other`` is a :class:`ReasonTable`, or codes with their
        ``flags`` (N, len(codes))."""
        if isinstance(other, ReasonTable):
            if flags is not None:
                raise TypeError("extend(table) takes no flags")
            add = other
        else:
            add = ReasonTable(tuple(other), np.asarray(flags, bool).reshape(self.steps, len(other)))
        if add.steps != self.steps:
            raise ValueError(f"a table of {add.steps} steps cannot extend one of {self.steps}")
        index = {c: k for k, c in enumerate(self.codes)}
        codes = list(self.codes)
        for c in add.codes:
            if c not in index:
                index[c] = len(codes)
                codes.append(c)
        out = np.zeros((self.steps, len(codes)), bool)
        out[:, : len(self.codes)] = self.flags
        for k, c in enumerate(add.codes):
            out[:, index[c]] |= add.flags[:, k]
        return ReasonTable(tuple(codes), out)
