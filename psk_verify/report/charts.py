"""charts: split from model.py (issue 12). TODO: say what this module is and why."""
from __future__ import annotations
import math
import numpy as np
from ..kinematics.constraints import closest_pair
from .records import ROW_BLOCK, THIN_ABOVE, THIN_COLUMNS, any_columns, round_finite, round_nested
from ..vocabulary import EQ34_PAIRS, LEG_PAIRS

__all__ = ['m4_indices']


def m4_indices(y: np.ndarray, columns: int = THIN_COLUMNS, block: int = ROW_BLOCK) -> np.ndarray:
    """Indices kept by M4 aggregation of the series ``y`` (N,) over ``columns`` columns.

    Column c holds steps ``floor(c N / columns) .. floor((c+1) N / columns) - 1``; each
    keeps its first, last, argmin and argmax (NaNs ignored, the first of equal values; an
    all-NaN column keeps its ends, so a gap stays a gap). Sorted, unique. ``N <= 4
    columns`` keeps all. The columns are taken a group of about ``block`` steps at a time
    (a column is never split), so the sort's temporaries are one group's, not N's; the
    indices are those of the whole series at once.
    """
    y = np.asarray(y, float)
    n = len(y)
    if n <= 4 * columns:
        return np.arange(n)
    edges = (np.arange(columns + 1) * n) // columns
    finite = np.isfinite(y)
    keep = [edges[:-1], edges[1:] - 1]
    c0 = 0
    while c0 < columns:  # groups of whole columns, about ``block`` steps each
        c1 = max(c0 + 1, int(np.searchsorted(edges, edges[c0] + max(1, int(block)), side="right")) - 1)
        c1 = min(c1, columns)
        a, b = int(edges[c0]), int(edges[c1])
        e = edges[c0:c1 + 1] - a
        col = np.repeat(np.arange(c1 - c0), np.diff(e))
        yy, ff = y[a:b], finite[a:b]
        lo = np.where(ff, yy, np.inf)
        hi = np.where(ff, -yy, np.inf)
        # first index of each column after sorting by (column, value, index): the argmin
        pos = np.arange(b - a)
        keep.append(a + np.lexsort((pos, lo, col))[e[:-1]])
        keep.append(a + np.lexsort((pos, hi, col))[e[:-1]])
        c0 = c1
    # NaN breaks: keep the NaN neighbours of finite points so plotly shows the gap
    brk = np.flatnonzero(finite[1:] != finite[:-1])
    keep += [brk, brk + 1]
    return np.unique(np.concatenate(keep))


def _series(name: str, y: np.ndarray, **style) -> dict:
    """One chart trace, thinned by M4 when long; ``x`` are step numbers."""
    y = np.asarray(y, float)
    idx = m4_indices(y) if len(y) > THIN_ABOVE else np.arange(len(y))
    tr = {"name": name, "x": idx.tolist(), "y": round_nested(y[idx])}
    tr.update(style)
    return tr


def _runs(mask: np.ndarray) -> list[list[int]]:
    """Maximal runs of True as ``[first, last]`` step pairs.

    For a series long enough to be thinned, runs closer than half an M4 column
    (``N / (2 THIN_COLUMNS)`` steps, less than a pixel) are merged: the shading
    looks the same and stays a few thousand shapes at most.
    """
    m = np.asarray(mask, bool).astype(np.int8)
    d = np.diff(np.concatenate([[0], m, [0]]))
    starts = np.flatnonzero(d == 1)
    ends = np.flatnonzero(d == -1) - 1
    n = len(m)
    if n > THIN_ABOVE and len(starts) > 1:
        gap = n // (2 * THIN_COLUMNS)
        keep = np.concatenate([[True], starts[1:] - ends[:-1] - 1 > gap])
        starts, ends = starts[keep], np.concatenate([ends[:-1][keep[1:]], ends[-1:]])
    return [[int(a), int(b)] for a, b in zip(starts, ends)]


class _Lookup:
    """``names[arg[i]]`` on indexing, with the distinct names: the capsule fallback's labels."""

    def __init__(self, names: list[str], arg: np.ndarray):
        self.names, self.arg = names, np.asarray(arg, int)

    def distinct(self) -> set[str]:
        return {self.names[int(k)] for k in np.unique(self.arg)}

    def __getitem__(self, i: int) -> str:
        return self.names[int(self.arg[i])]


def _pair_codes(labels, n: int, kept: list[int]) -> tuple[list[str], list[int]]:
    """The clearance chart's pair names (every distinct one, sorted by code point as
    ``numpy.unique`` sorts) and each kept step's index into them. Only the kept steps'
    labels are looked up: no (N,) array of strings is built."""
    if not n:
        return [], []
    distinct = labels.distinct() if isinstance(labels, _Lookup) else {str(p) for p in labels}
    names = sorted(distinct)
    where = {p: k for k, p in enumerate(names)}
    return names, [where[str(labels[i])] for i in kept]


# ----------------------------------------------------------------------------- charts
def _limit(name: str, y: float) -> dict:
    return {"name": name, "y": round_finite(y)}


def chart_records(result) -> list[dict]:
    case = result.case
    m = case.machine
    lc = result.legs
    reach = np.asarray(result.poses.reachable, bool)
    nan_unreach = lambda a: np.where(reach[:, None] if np.ndim(a) == 2 else reach, a, np.nan)  # noqa: E731
    failed = np.asarray(result.reasons.flags, bool).any(axis=1)
    fail_runs = _runs(failed)
    codes = result.reasons.codes
    flags = np.asarray(result.reasons.flags, bool)

    def runs_of(prefix: str) -> list[list[int]]:
        cols = [c for c, code in enumerate(codes) if code.split(":")[0] == prefix]
        return _runs(any_columns(flags, cols)) if cols else []

    charts = []
    charts.append({
        "id": "legs",
        "title": "Leg lengths against the stroke (eq 22)",
        "yaxis": "leg length d_j, mm",
        "traces": [_series(f"d{j + 1}", nan_unreach(np.asarray(lc.lengths)[:, j])) for j in range(6)],
        "limits": [_limit("d_min", m.stroke[0]), _limit("d_max", m.stroke[1])],
        "bands": runs_of("stroke"),
        "band_label": "stroke violated",
    })
    for key, arr, lim, title, prefix in (
        ("base_cone", lc.base_angle, m.base_cone, "Base joint angles against their cone (eqs 23-28)", "base_cone"),
        ("platform_cone", lc.platform_angle, m.platform_cone, "Platform joint angles against their cone (eqs 29-32)", "platform_cone"),
    ):
        charts.append({
            "id": key,
            "title": title,
            "yaxis": "angle to mounting axis, deg",
            "traces": [_series(f"leg {j + 1}", nan_unreach(np.degrees(np.asarray(arr)[:, j]))) for j in range(6)],
            "limits": [_limit("cone half-angle", math.degrees(lim))],
            "bands": runs_of(prefix),
            "band_label": "cone violated",
        })
    off = np.asarray(result.plan.offsets, float)
    trav = np.asarray(case.table.travel, float)
    charts.append({
        "id": "table",
        "title": f"Table offsets against the travel (eq 35), planner '{case.table.planner}'",
        "yaxis": "offset, mm",
        "traces": [_series(f"d{ax}", off[:, a], axis=ax) for a, ax in enumerate("xyz")],
        "limits": [_limit(f"{ax} {side}", trav[a, s]) for a, ax in enumerate("xyz") for s, side in enumerate(("min", "max"))],
        "bands": runs_of("table_travel") + runs_of("orientation"),
        "band_label": "travel violated / no table position",
    })
    # minimum clearance and the pair holding it
    scene = result.scene
    if scene is not None and getattr(scene, "min_clearance", None) is not None:
        mc = np.asarray(scene.min_clearance, float)
        labels = scene.min_pair  # (N,) pair names: never copied into an (N,) string array
        source = "collision scene (FCL, real shapes), every checked pair"
        limit = float(getattr(scene, "clearance", case.clearance))
    else:
        cc = np.asarray(lc.capsule_clearance, float)
        arg = closest_pair(cc)
        mc = np.where(reach, cc[np.arange(len(cc)), arg], np.nan) if len(cc) else np.zeros(0)
        leg_names = [f"leg{j + 1}-leg{k + 1}" for j, k in LEG_PAIRS]
        labels = _Lookup(leg_names, arg)
        source = "legs only (capsule model); the collision scene did not run"
        limit = 0.0
    tr = _series("min clearance", mc)
    pair_names, tr["pair"] = _pair_codes(labels, len(mc), tr["x"])
    charts.append({
        "id": "clearance",
        "title": "Minimum clearance and the pair that holds it",
        "subtitle": source,
        "yaxis": "clearance, mm",
        "traces": [tr],
        "pair_names": pair_names,
        "limits": [_limit("contact", 0.0)] + ([_limit("near-miss clearance", limit)] if limit > 0 else []),
        "bands": runs_of("collision") + runs_of("swept") + runs_of("unproven") + runs_of("leg_leg") + runs_of("near_miss"),
        "band_label": "collision / near miss",
    })
    # eq 34 against the true distance, pairs (1,2), (3,4), (5,6)
    D = m.leg_diameter
    scene_leg = getattr(scene, "leg_leg", None)
    traces = []
    disagree_runs = []
    counts = []
    for c, (j, k) in enumerate(EQ34_PAIRS):
        name = f"{j + 1}-{k + 1}"
        col = LEG_PAIRS.index((j, k))
        eq = lc.eq34_signed[:, c]
        tv = np.asarray(scene_leg)[:, col] if scene_leg is not None else lc.capsule_clearance[:, col]
        dis = np.zeros(len(reach), bool)
        eq_fails = true_fails = 0
        for a in range(0, len(reach), ROW_BLOCK):  # the verdicts a block at a time: one (N,) series held at once
            r = reach[a:a + ROW_BLOCK]
            eq_ok = np.where(r, eq[a:a + ROW_BLOCK], np.nan) > D
            true_ok = np.where(r, tv[a:a + ROW_BLOCK], np.nan) > 0
            dis[a:a + ROW_BLOCK] = r & (eq_ok != true_ok)
            eq_fails += int((r & ~eq_ok).sum())
            true_fails += int((r & ~true_ok).sum())
        traces.append(_series(f"eq 34: h - D_c, legs {name}", np.where(reach, eq, np.nan) - D, pair=name, kind="eq34"))
        traces.append(_series(f"true clearance, legs {name}", np.where(reach, tv, np.nan), pair=name, kind="true"))
        disagree_runs += _runs(dis)
        counts.append({"pair": name, "disagree_steps": int(dis.sum()), "eq34_fails": eq_fails, "true_fails": true_fails})
    charts.append({
        "id": "eq34",
        "title": "Eq 34 (signed line distance, as printed) beside the true leg-leg distance",
        "subtitle": ("true: " + ("real strut shape (FCL)" if scene_leg is not None else "capsule model (segment distance - D_c)"))
        + "; both as clearance (> 0 passes); shaded: steps where they disagree. Eq 34 never decides ok.",
        "yaxis": "clearance, mm",
        "traces": traces,
        "limits": [_limit("0 (h = D_c)", 0.0)],
        "bands": sorted(disagree_runs),
        "band_label": "eq 34 and true distance disagree",
        "disagreements": counts,
    })
    for ch in charts:
        ch["failed_runs"] = fail_runs
    return charts
