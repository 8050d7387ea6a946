"""charts: split from model.py (issue 12). TODO: say what this module is and why."""
from __future__ import annotations
import math
import numpy as np
from ..kinematics.constraints import closest_pair
from .records import THIN_ABOVE, THIN_COLUMNS, round_finite, round_nested
from ..vocabulary import EQ34_PAIRS, LEG_PAIRS

__all__ = ['m4_indices']


def m4_indices(y: np.ndarray, columns: int = THIN_COLUMNS) -> np.ndarray:
    """Indices kept by M4 aggregation of the series ``y`` (N,) over ``columns`` columns.

    Column c holds steps ``floor(c N / columns) .. floor((c+1) N / columns) - 1``; each
    keeps its first, last, argmin and argmax (NaNs ignored; an all-NaN column keeps
    its ends, so a gap stays a gap). Sorted, unique. ``N <= 4 columns`` keeps all.
    """
    y = np.asarray(y, float)
    n = len(y)
    if n <= 4 * columns:
        return np.arange(n)
    edges = (np.arange(columns + 1) * n) // columns
    col = np.repeat(np.arange(columns), np.diff(edges))
    finite = np.isfinite(y)
    lo = np.where(finite, y, np.inf)
    hi = np.where(finite, -y, np.inf)
    # first index of each column after sorting by (column, value): the argmin
    amin = np.lexsort((np.arange(n), lo, col))[edges[:-1]]
    amax = np.lexsort((np.arange(n), hi, col))[edges[:-1]]
    keep = np.concatenate([edges[:-1], edges[1:] - 1, amin, amax])
    # NaN breaks: keep the NaN neighbours of finite points so plotly shows the gap
    brk = np.flatnonzero(finite[1:] != finite[:-1])
    keep = np.concatenate([keep, brk, brk + 1])
    return np.unique(keep)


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
        return _runs(flags[:, cols].any(axis=1)) if cols else []

    charts = []
    L = nan_unreach(lc.lengths)
    charts.append({
        "id": "legs",
        "title": "Leg lengths against the stroke (eq 22)",
        "yaxis": "leg length d_j, mm",
        "traces": [_series(f"d{j + 1}", L[:, j]) for j in range(6)],
        "limits": [_limit("d_min", m.stroke[0]), _limit("d_max", m.stroke[1])],
        "bands": runs_of("stroke"),
        "band_label": "stroke violated",
    })
    for key, arr, lim, title, prefix in (
        ("base_cone", lc.base_angle, m.base_cone, "Base joint angles against their cone (eqs 23-28)", "base_cone"),
        ("platform_cone", lc.platform_angle, m.platform_cone, "Platform joint angles against their cone (eqs 29-32)", "platform_cone"),
    ):
        A = nan_unreach(np.degrees(arr))
        charts.append({
            "id": key,
            "title": title,
            "yaxis": "angle to mounting axis, deg",
            "traces": [_series(f"leg {j + 1}", A[:, j]) for j in range(6)],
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
        names = np.asarray([str(p) for p in scene.min_pair]) if len(mc) else np.zeros(0, str)
        source = "collision scene (FCL, real shapes), every checked pair"
        limit = float(getattr(scene, "clearance", case.clearance))
    else:
        cc = np.asarray(lc.capsule_clearance, float)
        arg = closest_pair(cc)
        mc = np.where(reach, cc[np.arange(len(cc)), arg], np.nan) if len(cc) else np.zeros(0)
        names = np.array([f"leg{j + 1}-leg{k + 1}" for j, k in LEG_PAIRS])[arg]
        source = "legs only (capsule model); the collision scene did not run"
        limit = 0.0
    uniq, pair_index = np.unique(names, return_inverse=True)
    pair_names = [str(u) for u in uniq]
    pair_index = np.asarray(pair_index, int).reshape(-1)
    tr = _series("min clearance", mc)
    tr["pair"] = pair_index[tr["x"]].tolist() if len(pair_index) else []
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
        h = np.where(reach, lc.eq34_signed[:, c], np.nan)
        true = np.where(reach, np.asarray(scene_leg)[:, col] if scene_leg is not None else lc.capsule_clearance[:, col], np.nan)
        eq_ok = h > D
        true_ok = true > 0
        dis = reach & (eq_ok != true_ok)
        traces.append(_series(f"eq 34: h - D_c, legs {name}", h - D, pair=name, kind="eq34"))
        traces.append(_series(f"true clearance, legs {name}", true, pair=name, kind="true"))
        disagree_runs += _runs(dis)
        counts.append({"pair": name, "disagree_steps": int(dis.sum()), "eq34_fails": int((reach & ~eq_ok).sum()), "true_fails": int((reach & ~true_ok).sum())})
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
