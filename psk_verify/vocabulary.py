"""The names every layer shares: leg pairs, eq 34's pairs, the scene's bodies and their groups.

One definition of each (issue 12, plan sec. 4.1): the kinematics, the scene, the report
and the program table index the 15 leg pairs and name the 16 bodies in the same order,
so the order lives here once instead of in six copies that had to agree.

* Legs are 0-based inside (``0..5``), 1-based in names (``"1-2"``, ``"leg1"``).
* :data:`LEG_PAIRS` is ``itertools.combinations(range(6), 2)``: (0,1), (0,2), ... (4,5);
  every (N, 15) array of the package (segment distances, capsule clearances, the
  scene's leg-leg distances) has its columns in this order.
* :data:`EQ34_PAIRS` are the pairs eq 34 is printed for, (1,2), (3,4), (5,6); every
  (N, 3) eq 34 array has its columns in this order.
* :data:`BODY_NAMES` is SPEC sec. 8's body order: a body pair is named lower-ordered first.

Base layer: imports numpy only.
"""
from __future__ import annotations

from itertools import combinations

import numpy as np

__all__ = [
    "LEG_PAIRS",
    "LEG_PAIR_J",
    "LEG_PAIR_K",
    "LEG_PAIR_NAMES",
    "pair_label",
    "EQ34_PAIRS",
    "EQ34_PAIR_NAMES",
    "EQ34_J",
    "EQ34_K",
    "BODY_NAMES",
    "BODY_INDEX",
    "pair_name",
    "PLATFORM_GROUP",
    "TABLE_GROUP",
    "body_group",
]


def pair_label(j: int, k: int) -> str:
    """``"1-2"``: the name of the 0-based leg pair (j, k), legs numbered from 1."""
    return f"{j + 1}-{k + 1}"


LEG_PAIRS: tuple[tuple[int, int], ...] = tuple(combinations(range(6), 2))
"""The 15 leg pairs, 0-based, (0,1), (0,2), ... (4,5): the column order of every (N, 15) array."""
LEG_PAIR_J = np.array([j for j, _ in LEG_PAIRS])
"""First leg of each pair in :data:`LEG_PAIRS` (int array (15,)), for fancy indexing."""
LEG_PAIR_K = np.array([k for _, k in LEG_PAIRS])
"""Second leg of each pair in :data:`LEG_PAIRS` (int array (15,))."""
LEG_PAIR_NAMES: tuple[str, ...] = tuple(pair_label(j, k) for j, k in LEG_PAIRS)
"""``"1-2"``, ``"1-3"``, ... in :data:`LEG_PAIRS` order."""

EQ34_PAIRS: tuple[tuple[int, int], ...] = ((0, 1), (2, 3), (4, 5))
"""The pairs eq 34 is printed for, (1,2), (3,4), (5,6), 0-based: the column order of every (N, 3) eq 34 array."""
EQ34_PAIR_NAMES: tuple[str, ...] = tuple(pair_label(j, k) for j, k in EQ34_PAIRS)
"""``("1-2", "3-4", "5-6")``."""
EQ34_J = np.array([j for j, _ in EQ34_PAIRS])
EQ34_K = np.array([k for _, k in EQ34_PAIRS])

BODY_NAMES: tuple[str, ...] = (
    "leg1", "leg2", "leg3", "leg4", "leg5", "leg6",
    "base", "platform", "spindle", "holder", "shank", "ball",
    "table", "fixture", "stock", "part",
)
"""The scene's bodies in SPEC sec. 8 order: a pair names the lower-ordered body first."""
BODY_INDEX: dict[str, int] = {n: i for i, n in enumerate(BODY_NAMES)}

PLATFORM_GROUP: tuple[str, ...] = ("platform", "spindle", "holder", "shank", "ball")
"""Bodies rigidly carried by the platform (contacts among them are never reported)."""
TABLE_GROUP: tuple[str, ...] = ("table", "fixture", "stock", "part")
"""Bodies carried by the table (contacts among them are never reported)."""


def pair_name(a: str, b: str) -> str:
    """``"spindle-part"``: the lower-ordered body (SPEC 8 list order) first."""
    ia, ib = BODY_INDEX[a], BODY_INDEX[b]
    return f"{a}-{b}" if ia < ib else f"{b}-{a}"


def body_group(name: str) -> str:
    """The group a body moves with: ``"legs"``, ``"platform"``, ``"table"`` or ``"fixed"`` (the base)."""
    if name.startswith("leg"):
        return "legs"
    if name in PLATFORM_GROUP:
        return "platform"
    if name in TABLE_GROUP:
        return "table"
    return "fixed"
