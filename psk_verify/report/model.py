"""The report's data model: one JSON-able record built from a verification :class:`Result`.

``report_model(result)`` is everything report.html shows, as plain dicts, lists,
strings, ints, floats, bools and ``None``: deterministic (same result, same
record), NaN-free (a value that does not exist, e.g. at an unreachable step, is
``None``), independent of any geometry library (meshes arrive as arrays).

Sections (``None`` when the stage did not run)
----------------------------------------------
``case``, ``verdict``, ``verdict_scope``, ``checked``
    the case, the verdict, the checks it does not cover in words ("" when all
    ran, else e.g. "kinematics only; scene and cut not run") and what was checked.
``failures``
    one row per failing step, **every** failing step (never thinned): step, reason
    codes, the bodies they name and each code's value (margin, distance) and unit.
``charts``
    line charts over the steps (leg lengths vs stroke, joint angles vs cones,
    table offsets vs travel, minimum clearance with its pair, eq 34 vs the true
    leg-leg distance with their disagreements).
``steps``
    CL, tool axis and table offset at every step (for the 3D view at any step).
``view``
    the machine skeleton (joints, ell, leg diameter), the worst step, and the
    scene meshes at the worst step when a scene exporter is available.
``scene`` / ``cut``
    the collision scene's and the cut's numbers when those stages ran; the cut
    carries the machined part (decimated) coloured by deviation from the design
    surface, with gouges and excess marked.

Thinning (charts only)
----------------------
A series longer than :data:`THIN_ABOVE` steps is reduced by M4 aggregation
(Jugel et al., "M4: a visualization-oriented time series data aggregation",
PVLDB 7(10), 2014) over :data:`THIN_COLUMNS` columns: in each column of
consecutive steps it keeps the first, last, smallest and largest value. A line
chart drawn at up to that many pixels wide is then pixel-identical to the full
series; extremes (where limits are crossed) are always kept. Chart values are
rounded to :data:`CHART_DECIMALS` decimals (1 µm, 0.001°). The failure table
and the per-step arrays for the 3D view are never thinned. Meshes are decimated
by vertex clustering to at most :data:`MESH_FACES` faces each.
"""
from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np

from .. import __version__
from ..kinematics.constraints import closest_pair

__all__ = [
    "report_model",
    "m4_indices",
    "decimate_mesh",
    "mesh_record",
    "part_record",
    "deviation_scale",
    "scene_bodies",
    "SCHEMA",
    "THIN_ABOVE",
    "THIN_COLUMNS",
    "CHART_DECIMALS",
    "MESH_FACES",
    "VIEW_STEPS_MAX",
    "TABLE_ROWS_MAX",
]

SCHEMA = "psk_verify.report/1"
THIN_ABOVE = 4000  # steps; shorter series are kept whole
THIN_COLUMNS = 1200  # M4 columns: pixel-exact up to this chart width
CHART_DECIMALS = 3
MESH_FACES = 6000  # per body / machined part, after decimation
PART_MESH_FACES = 20000
VIEW_STEPS_MAX = 20000  # per-step arrays for the 3D view: above this, every k-th step + failing ones
TABLE_ROWS_MAX = 10000  # failure table rows listed (all of them in every case we ship; program.csv has all); ~0.2-0.9 KB each

LEG_PAIRS = tuple((j, k) for j in range(6) for k in range(j + 1, 6))
LEG_PAIR_NAMES = tuple(f"{j + 1}-{k + 1}" for j, k in LEG_PAIRS)
EQ34_PAIRS = ((0, 1), (2, 3), (4, 5))
PLATFORM_BODIES = ("platform", "spindle", "holder", "shank", "ball")
TABLE_BODIES = ("table", "fixture", "stock", "part")


# ----------------------------------------------------------------------------- helpers
def _r(a: Any, nd: int = CHART_DECIMALS) -> Any:
    """Round to ``nd`` decimals as nested lists; NaN/inf -> None; -0.0 -> 0.0."""
    a = np.asarray(a, float)
    r = np.round(a, nd) + 0.0
    out = r.tolist()
    if np.isfinite(r).all():
        return out
    mask = ~np.isfinite(r)
    flat = r.ravel().tolist()
    for i in np.flatnonzero(mask.ravel()):
        flat[i] = None
    return np.asarray(flat, dtype=object).reshape(r.shape).tolist()


def _f(x: Any, nd: int = 6) -> float | None:
    x = float(x)
    if not math.isfinite(x):
        return None
    return round(x, nd) + 0.0


def _clean(x: Any) -> Any:
    """JSON-safe copy: numpy scalars/arrays to Python, NaN/inf to None, tuples to lists."""
    if isinstance(x, dict):
        return {str(k): _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return _f(x, 9)
    if x is None or isinstance(x, str):
        return x
    return str(x)


_TIME_KEYS = frozenset({"timing", "timings", "timings_s", "seconds", "run"})


def _without_times(x: Any) -> Any:
    """A copy without wall-clock figures (keys ``timing``, ``timings``, ``seconds``,
    ``run`` or ending in ``_s``): the report is byte-identical across identical runs."""
    if isinstance(x, dict):
        return {k: _without_times(v) for k, v in x.items() if not (k in _TIME_KEYS or str(k).endswith("_s"))}
    if isinstance(x, list):
        return [_without_times(v) for v in x]
    return x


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
    tr = {"name": name, "x": idx.tolist(), "y": _r(y[idx])}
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


# ----------------------------------------------------------------------------- meshes
def decimate_mesh(vertices: np.ndarray, faces: np.ndarray, max_faces: int = MESH_FACES) -> tuple[np.ndarray, np.ndarray]:
    """Vertex-clustering decimation (Rossignac & Borrel 1993) to at most ``max_faces``.

    Vertices are snapped to a cubic grid, each occupied cell becomes one vertex (the
    mean of its members), faces that collapse are dropped, duplicates removed. The
    cell starts at the size that would give about ``max_faces`` faces on a closed
    surface and grows by 1.25x until the budget holds. Deterministic. The error is
    at most one cell diagonal (reported by :func:`mesh_record`).
    """
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    if len(f) <= max_faces or len(v) == 0:
        return v, f
    lo, hi = v.min(axis=0), v.max(axis=0)
    ext = np.maximum(hi - lo, 1e-9)
    area = 2.0 * (ext[0] * ext[1] + ext[1] * ext[2] + ext[0] * ext[2])
    cell = math.sqrt(area / max(max_faces / 2.0, 1.0))
    while True:
        key = np.floor((v - lo) / cell).astype(np.int64)
        _, inv = np.unique(key, axis=0, return_inverse=True)
        inv = inv.reshape(-1)
        ff = inv[f]
        good = (ff[:, 0] != ff[:, 1]) & (ff[:, 1] != ff[:, 2]) & (ff[:, 0] != ff[:, 2])
        ff = ff[good]
        if len(ff):
            srt = np.sort(ff, axis=1)
            _, first = np.unique(srt, axis=0, return_index=True)
            ff = ff[np.sort(first)]
        if len(ff) <= max_faces:
            break
        cell *= 1.25
    counts = np.bincount(inv).astype(float)
    nv = np.stack([np.bincount(inv, weights=v[:, c]) for c in range(3)], axis=1) / counts[:, None]
    used = np.unique(ff)
    remap = np.full(len(nv), -1, np.int64)
    remap[used] = np.arange(len(used))
    return nv[used], remap[ff]


def mesh_record(vertices: np.ndarray, faces: np.ndarray, max_faces: int = MESH_FACES, decimals: int = 3) -> dict:
    """A decimated mesh as plain lists: ``x, y, z, i, j, k`` (plotly mesh3d's layout)."""
    v0 = np.asarray(vertices, float)
    f0 = np.asarray(faces, np.int64)
    v, f = decimate_mesh(v0, f0, max_faces)
    return {
        "x": _r(v[:, 0], decimals),
        "y": _r(v[:, 1], decimals),
        "z": _r(v[:, 2], decimals),
        "i": f[:, 0].tolist(),
        "j": f[:, 1].tolist(),
        "k": f[:, 2].tolist(),
        "faces_in": int(len(f0)),
        "faces": int(len(f)),
    }


def scene_bodies(scene: Any, max_faces: int = MESH_FACES) -> list[dict]:
    """Bodies of a ``trimesh.Scene``-like object, in world coordinates, decimated.

    Accepts a trimesh Scene (``graph.nodes_geometry``, ``graph[node]``, ``geometry``)
    or a mapping ``name -> (vertices, faces)`` / ``name -> mesh``. Returns one
    record per node, sorted by name: ``name``, ``body`` (the SPEC body name the node
    belongs to), ``group`` (``platform``, ``table``, ``legs`` or ``fixed``: how the
    body moves from step to step), ``colour`` and the mesh lists.
    """
    items: list[tuple[str, np.ndarray, np.ndarray, Any]] = []
    if hasattr(scene, "graph") and hasattr(scene, "geometry"):
        for node in sorted(scene.graph.nodes_geometry):
            T, gname = scene.graph[node]
            g = scene.geometry[gname]
            v = np.asarray(g.vertices, float) @ np.asarray(T)[:3, :3].T + np.asarray(T)[:3, 3]
            items.append((str(node), v, np.asarray(g.faces), g))
    else:
        for name in sorted(scene):
            g = scene[name]
            if isinstance(g, (tuple, list)):
                items.append((str(name), np.asarray(g[0], float), np.asarray(g[1]), None))
            else:
                items.append((str(name), np.asarray(g.vertices, float), np.asarray(g.faces), g))
    out = []
    for name, v, f, g in items:
        body = name.rsplit("_", 1)[0] if name.rsplit("_", 1)[-1].isdigit() else name
        group = "legs" if body.startswith("leg") else "platform" if body in PLATFORM_BODIES else "table" if body in TABLE_BODIES else "fixed"
        colour = None
        try:
            fc = np.asarray(g.visual.face_colors)
            if len(fc):
                colour = [int(c) for c in fc[0][:4]]
        except Exception:  # no colour: the page chooses
            colour = None
        rec = {"name": name, "body": body, "group": group, "colour": colour}
        rec.update(mesh_record(v, f, max_faces))
        out.append(rec)
    return out


def part_record(vertices: np.ndarray, faces: np.ndarray, machined: np.ndarray, max_faces: int = PART_MESH_FACES) -> dict:
    """The machined part for the deviation map: the tool-made faces and the untouched
    ones decimated apart, the tool-made first (``machined_faces`` of them, on the first
    ``machined_vertices`` vertices), in :func:`mesh_record`'s layout.

    Apart, so that the face budget goes where the scallops are: decimated as one,
    the cap case's part (mostly untouched sides and base) got cells of about 1.3 mm,
    more than its 1 mm step-over. The untouched faces get at most a quarter of
    ``max_faces`` (all of what the tool-made ones leave)."""
    v0 = np.asarray(vertices, float)
    f0 = np.asarray(faces, np.int64)
    made = np.asarray(machined, bool)
    fm, fu = f0[made], f0[~made]
    bu = min(len(fu), max_faces // 4)
    bm = max_faces - bu
    if len(fm) < bm:
        bm, bu = len(fm), max_faces - len(fm)
    parts = []
    for f, budget in ((fm, bm), (fu, bu)):
        used = np.unique(f)
        remap = np.full(len(v0), -1, np.int64)
        remap[used] = np.arange(len(used))
        parts.append(decimate_mesh(v0[used], remap[f], max(budget, 1)) if len(f) else (np.zeros((0, 3)), np.zeros((0, 3), np.int64)))
    (vm, fm2), (vu, fu2) = parts
    v = np.concatenate([vm, vu])
    f = np.concatenate([fm2, fu2 + len(vm)]).astype(np.int64)
    return {
        "x": _r(v[:, 0], 3), "y": _r(v[:, 1], 3), "z": _r(v[:, 2], 3),
        "i": f[:, 0].tolist(), "j": f[:, 1].tolist(), "k": f[:, 2].tolist(),
        "faces_in": int(len(f0)), "faces": int(len(f)),
        "machined_faces": int(len(fm2)), "machined_vertices": int(len(vm)),
    }


COLOUR_FLOOR_MM = 1e-3  # the deviation map's smallest half-range: a perfect part still gets a scale


def deviation_scale(cut: Any, vertex_dev: np.ndarray, machined_vertices: int) -> dict:
    """The deviation map's colour scale: symmetric about 0, ``[-L, L]``.

    ``L`` is the largest deviation the cut found in the machined region (at least
    :data:`COLOUR_FLOOR_MM`): over its deviation samples (the tool-made faces), the
    deepest point below the design anywhere and the highest above it inside the
    region (``cut.deviation_in_region``; every sample when the cut gives no region),
    the rule of the manifold method's own max gouge and max excess (the cut's headline
    numbers are upper bounds above those readings; the map draws the manifold's mesh, so
    its scale ends at what that mesh holds). Untouched stock and walls never set it
    (issue 17: they did, and the scallops vanished).

    Returns ``limits``, ``source`` and what lies outside: tool-made vertices of the
    drawn mesh beyond ``±L`` (drawn saturated: where a pass ends the ball's flank
    rises to the allowance) and the untouched vertices (drawn grey) with their range.
    """
    d = np.asarray(getattr(cut, "deviation_mm", np.zeros(0)), float).reshape(-1)
    reg = getattr(cut, "deviation_in_region", None)
    reg = np.ones(len(d), bool) if reg is None or len(reg) != len(d) else np.asarray(reg, bool)
    judged = np.isfinite(d) & ((d < 0) | reg)
    L = max(float(np.max(np.abs(d[judged]), initial=0.0)), COLOUR_FLOOR_MM)
    vd = np.asarray(vertex_dev, float)
    dm, du = vd[:machined_vertices], vd[machined_vertices:]
    def rng(x):
        return [_f(x.min(), 4), _f(x.max(), 4)] if len(x) else None
    return {
        "limits": [-L, L],
        "source": "largest deviation of the drawn (manifold) cut in the machined region: deepest gouge on any tool-made face, highest excess inside the region",
        "samples": int(judged.sum()),
        "machined_vertices": int(len(dm)),
        "saturated_below": int((dm < -L).sum()),
        "saturated_above": int((dm > L).sum()),
        "machined_range": rng(dm),
        "untouched_vertices": int(len(du)),
        "untouched_range": rng(du),
    }


# ----------------------------------------------------------------------------- failures
def _code_values(result, rows: np.ndarray) -> dict[str, tuple[np.ndarray, str]]:
    """For each reason code, the number that explains it at the steps ``rows`` (in that
    order) and its unit. Only those rows are taken, so a huge case costs no copies."""
    lc = result.legs
    out: dict[str, tuple[np.ndarray, str]] = {}
    stroke = np.asarray(lc.stroke_margin)[rows]
    base = np.degrees(np.asarray(lc.base_cone_margin)[rows])
    plat = np.degrees(np.asarray(lc.platform_cone_margin)[rows])
    for j in range(6):
        out[f"stroke:{j + 1}"] = (stroke[:, j], "mm margin")
        out[f"base_cone:{j + 1}"] = (base[:, j], "deg margin")
        out[f"platform_cone:{j + 1}"] = (plat[:, j], "deg margin")
    trav = np.asarray(result.travel)[rows]
    for a, ax in enumerate("xyz"):
        out[f"table_travel:{ax}"] = (trav[:, a], "mm margin")
    scene = result.scene
    scene_leg = getattr(scene, "leg_leg", None)
    legs = np.asarray(scene_leg if scene_leg is not None else lc.capsule_clearance)[rows]
    unit = "mm distance" if scene_leg is not None else "mm clearance (capsule)"
    for c, name in enumerate(LEG_PAIR_NAMES):
        out[f"leg_leg:{name}"] = (legs[:, c], unit)
    out["singular"] = (np.asarray(result.rcond)[rows], "rcond")
    fpe = getattr(result, "fk_pose_error", None)
    if fpe is not None:
        out["fk_branch"] = (np.asarray(fpe, float)[rows], "mm off the commanded pose (FK of the written lengths)")
    pairs = getattr(scene, "pairs", None)
    dist = getattr(scene, "distance", None)
    if pairs is not None and dist is not None:
        dist = np.asarray(dist, float)[rows]
        for c, p in enumerate(pairs):
            for kind in ("collision", "near_miss", "swept", "unproven"):
                out[f"{kind}:{p}"] = (dist[:, c], "mm distance at the step")
    cut = result.cut
    gd = getattr(cut, "gouge_depth_mm", None)
    if gd is not None:
        out["gouge"] = (np.asarray(gd, float)[rows], "mm below surface")
    return out


def _bodies(code: str) -> list[str]:
    kind, _, arg = code.partition(":")
    if kind in ("stroke", "base_cone", "platform_cone"):
        return [f"leg{arg}"]
    if kind == "leg_leg":
        return [f"leg{a}" for a in arg.split("-")]
    if kind in ("collision", "swept", "near_miss", "unproven"):
        return arg.split("-")
    if kind == "table_travel":
        return ["table"]
    if kind == "gouge":
        return ["ball", "part"]
    if kind == "fk_branch":
        return ["platform"]
    return []


def _failures(result) -> dict:
    codes = result.reasons.codes
    flags = np.asarray(result.reasons.flags, bool)
    failed_all = np.flatnonzero(flags.any(axis=1))
    failed = failed_all[:TABLE_ROWS_MAX]
    values = _code_values(result, failed)
    rows = []
    for pos, i in enumerate(failed.tolist()):
        cs = [codes[c] for c in np.flatnonzero(flags[i])]
        bodies: list[str] = []
        details = []
        for c in cs:
            for b in _bodies(c):
                if b not in bodies:
                    bodies.append(b)
            v = values.get(c)
            details.append({"code": c, "value": None if v is None else _f(v[0][pos]), "unit": "" if v is None else v[1]})
        rows.append({"step": int(i), "reasons": cs, "bodies": bodies, "details": details})
    return {"count": int(len(failed_all)), "listed": len(rows), "rows": rows, "part_level": _clean(dict(sorted(result.part_failures.items())))}


# ----------------------------------------------------------------------------- charts
def _limit(name: str, y: float) -> dict:
    return {"name": name, "y": _f(y)}


def _charts(result) -> list[dict]:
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


# ----------------------------------------------------------------------------- view
def _worst_step(result) -> tuple[int, str]:
    """The step shown first in 3D: the smallest margin of any kind, in mm.

    Per step: the legs' smallest margin (cones in mm as ``margin * d_j``,
    :meth:`LegConstraints.min_margin_mm`), the table's travel margin and, when the
    scene ran, its minimum clearance. A failing step always beats a passing one.
    """
    n = result.steps
    if n == 0:
        return 0, "no steps"
    reach = np.asarray(result.poses.reachable, bool)
    cand = {"legs": np.where(reach, result.legs.min_margin_mm(), np.inf), "table travel": np.asarray(result.travel, float).min(axis=1)}
    sc = getattr(result.scene, "min_clearance", None)
    if sc is not None:
        cand["clearance"] = np.asarray(sc, float)
    names = list(cand)
    M = np.stack([np.nan_to_num(cand[k], nan=np.inf) for k in names], axis=1)
    score = M.min(axis=1)
    failed = np.asarray(result.reasons.flags, bool).any(axis=1)
    score = np.where(failed, score - 1e12, score)
    score = np.where(~reach, -np.inf, score)
    i = int(np.argmin(score))
    if not reach[i]:
        return i, "unreachable (t = -t0)"
    k = names[int(np.argmin(M[i]))]
    return i, f"smallest margin: {k}, {M[i].min():.3f} mm"


def _export_scene(result, step: int, exporter: Callable | None):
    """Scene meshes at one step, from ``exporter(step)``, ``result.export_scene(step)``
    or ``result.scene.export(step)``, whichever exists; None otherwise."""
    fn = exporter or getattr(result, "export_scene", None) or getattr(result.scene, "export", None)
    if fn is None:
        return None
    return fn(step)


def _view(result, exporter: Callable | None) -> dict:
    case = result.case
    m = case.machine
    worst, why = _worst_step(result)
    view = {
        "worst_step": worst,
        "worst_reason": why,
        "base_joints": _r(m.base_joints),
        "platform_joints": _r(m.platform_joints),
        "base_origin": _r(m.base_origin),
        "ell": _f(m.ell),
        "leg_diameter": _f(m.leg_diameter),
        "twist_deg": _f(math.degrees(m.twist)),
        "workpiece_origin": _r(case.workpiece_origin),
        "tool_radius": _f(case.tool.radius),
        "part": None,
        "scene": None,
    }
    surf = case.surface
    if surf is not None and hasattr(surf, "solid_mesh"):
        try:
            lo, hi = surf.bounds()
            tol = max(float(np.max(np.asarray(hi) - np.asarray(lo))) / 200.0, 0.01)
            mesh = surf.solid_mesh(tol)
            view["part"] = mesh_record(mesh.vertices, mesh.faces, MESH_FACES)
            view["part"]["frame"] = "P"
        except (NotImplementedError, ValueError):
            view["part"] = None
    sc = _export_scene(result, worst, exporter)
    if sc is not None:
        view["scene"] = {"step": worst, "bodies": scene_bodies(sc), "frame": "H0"}
    return view


def _steps(result, worst: int) -> dict:
    """CL, axis, offset and ok at the steps the 3D view can show: every step up to
    :data:`VIEW_STEPS_MAX`; beyond, every k-th step plus the failing steps (the first
    VIEW_STEPS_MAX of them) and the worst one (``index`` lists them; the page shows
    the nearest stored step)."""
    n = result.steps
    index = None
    if n > VIEW_STEPS_MAX:
        k = -(-n // VIEW_STEPS_MAX)
        fail = np.flatnonzero(~np.asarray(result.ok))[:VIEW_STEPS_MAX]
        idx = np.unique(np.concatenate([np.arange(0, n, k), fail, [worst, n - 1]]))
        index = idx.tolist()
    else:
        idx = np.arange(n)
    return {
        "index": index,
        "cl": _r(np.asarray(result.cl_machine)[idx], 3),
        "axis": _r(np.asarray(result.axis)[idx], 6),
        "offset": _r(np.asarray(result.plan.offsets)[idx], 3),
        "ok": [int(v) for v in np.asarray(result.ok)[idx]],
    }


# ----------------------------------------------------------------------------- scene, cut
def _scene_section(result) -> dict | None:
    sc = result.scene
    if sc is None:
        return None
    out: dict[str, Any] = {}
    if hasattr(sc, "summary"):
        out["summary"] = _without_times(_clean(sc.summary()))
    mc = getattr(sc, "min_clearance", None)
    if mc is not None and len(mc):
        mc = np.asarray(mc, float)
        i = int(np.nanargmin(mc))
        out["min_clearance"] = {"value": _f(mc[i]), "step": i, "pair": str(sc.min_pair[i])}
    pairs = getattr(sc, "pairs", None)
    if pairs is not None:
        out["pairs"] = [str(p) for p in pairs]
    return out


def _cut_mesh(cut):
    if hasattr(cut, "machined_trimesh"):
        m = cut.machined_trimesh()
        return np.asarray(m.vertices, float), np.asarray(m.faces)
    mm = getattr(cut, "machined_mesh", None)
    if mm is not None:
        if isinstance(mm, (tuple, list)):
            return np.asarray(mm[0], float), np.asarray(mm[1])
        return np.asarray(mm.vertices, float), np.asarray(mm.faces)
    return None


def _cut_section(result) -> dict | None:
    cut = result.cut
    if cut is None:
        return None
    tol = result.case.tolerances
    out: dict[str, Any] = {"numbers": {}, "methods": [], "part_failures": _clean(list(getattr(cut, "part_failures", ()) or ()))}
    for k in ("max_gouge_mm", "max_gouge_error_mm", "max_excess_mm", "scallop_max_mm", "scallop_error_mm", "scallop_mean_mm", "removed_volume_mm3", "chord_error_mm", "agreement_mm", "agreement_bound_mm", "methods_agree"):
        if hasattr(cut, k):
            out["numbers"][k] = _clean(getattr(cut, k))
    for label in ("manifold", "zmap"):
        mn = getattr(cut, label, None)
        if mn is None:
            continue
        rec = {"method": str(getattr(mn, "method", label))}
        for k in ("max_gouge_mm", "max_excess_mm", "scallop_max_mm", "scallop_mean_mm", "removed_volume_mm3", "samples", "error_bound_mm"):
            if hasattr(mn, k):
                rec[k] = _clean(getattr(mn, k))
        out["methods"].append(rec)
    out["tolerances"] = {"gouge_mm": _f(tol.gouge_mm), "excess_mm": _f(tol.excess_mm), "scallop_mm": None if tol.scallop_mm is None else _f(tol.scallop_mm)}
    mesh = _cut_mesh(cut)
    out["mesh"] = None
    if mesh is not None:
        V, F = mesh
        made = getattr(cut, "machined_cut_face", None)
        made = np.ones(len(F), bool) if made is None or len(made) != len(F) else np.asarray(made, bool)
        rec = part_record(V, F, made)
        v = np.stack([rec["x"], rec["y"], rec["z"]], axis=1).astype(float)
        surf = result.case.surface
        dev = np.asarray(surf.surface_signed_distance(v)[0], float) if len(v) else np.zeros(0)
        rec["deviation"] = _r(dev, 4)
        rec["frame"] = "P"
        rec["deviation_source"] = "exact signed distance of each (decimated) vertex to the design surface, + above"
        rec["colour_scale"] = deviation_scale(cut, dev, rec["machined_vertices"])
        out["mesh"] = rec
    pts = getattr(cut, "deviation_points", None)
    dev = getattr(cut, "deviation_mm", None)
    out["marks"] = None
    if pts is not None and dev is not None:
        pts = np.asarray(pts, float).reshape(-1, 3)
        dev = np.asarray(dev, float).reshape(-1)
        gouge = dev < -tol.gouge_mm
        excess = dev > tol.excess_mm
        marks = {}
        for name, sel in (("gouge", gouge), ("excess", excess)):
            idx = np.flatnonzero(sel)
            if len(idx) > 5000:  # keep the worst 5000 of each kind
                order = np.argsort(-np.abs(dev[idx]), kind="stable")[:5000]
                idx = np.sort(idx[order])
            marks[name] = {"count": int(sel.sum()), "shown": int(len(idx)), "x": _r(pts[idx, 0]), "y": _r(pts[idx, 1]), "z": _r(pts[idx, 2]), "deviation": _r(dev[idx], 4)}
        marks["samples"] = int(len(dev))
        out["marks"] = marks
    gouge_steps = getattr(cut, "gouge", None)
    if gouge_steps is not None:
        out["gouge_steps"] = int(np.asarray(gouge_steps, bool).sum())
    return out


# ----------------------------------------------------------------------------- the record
def _checked(result) -> list[dict]:
    m = result.case.machine
    items = [
        {"check": "leg strokes (eq 22)", "ran": True},
        {"check": "base and platform joint cones (eqs 23-32)", "ran": True},
        {"check": "table travel (eq 35)", "ran": True},
        {"check": "leg-leg distance, capsule model (all 15 pairs); eq 34 reported beside it", "ran": True},
        {"check": f"Jacobian conditioning (rotation columns scaled by {m.characteristic_length:g} mm)", "ran": True},
        {"check": "forward kinematics of the written leg lengths", "ran": True},
        {"check": "collision scene (FCL): bodies at the steps and between them", "ran": result.scene is not None},
        {"check": "cut simulation (manifold3d and z-map): gouge, excess, scallop", "ran": result.cut is not None},
    ]
    return items


def report_model(result, *, scene_exporter: Callable[[int], Any] | None = None) -> dict:
    """The report's data model (see the module docstring).

    Parameters
    ----------
    result : psk_verify.verify.Result
    scene_exporter : callable, optional
        ``f(step) -> trimesh.Scene`` (or ``{name: (vertices, faces)}``) of every body at
        that step, in H0. Defaults to ``result.export_scene`` or ``result.scene.export``
        when present; without one the 3D view draws the kinematic skeleton only.
    """
    from .outputs import summary, verdict_scope

    case = result.case
    s = summary(result)
    s.pop("run", None)
    view = _view(result, scene_exporter)
    model = {
        "schema": SCHEMA,
        "generator": {"psk_verify": __version__},
        "case": {
            "name": case.name,
            "description": case.description,
            "file": str(case.path),
            "planner": case.table.planner,
            "interpolation": case.interpolation,
            "twist": s["machine"]["twist"],
            "toolpath": str(getattr(result.toolpath, "source", "")),
        },
        "verdict": result.verdict,
        "verdict_scope": verdict_scope(result.checks_run),
        "steps_total": result.steps,
        "failed_steps": int((~np.asarray(result.ok)).sum()),
        "checked": _checked(result),
        "summary": _without_times(_clean(s)),
        "failures": _failures(result),
        "thinning": {
            "method": f"M4 (first, last, min, max per column) over {THIN_COLUMNS} columns when a series has more than {THIN_ABOVE} steps; values rounded to {CHART_DECIMALS} decimals",
            "thinned": result.steps > THIN_ABOVE,
            "failures": f"every failing step is listed (up to {TABLE_ROWS_MAX}; program.csv has them all)",
            "view_steps": f"the 3D view stores every step up to {VIEW_STEPS_MAX} steps; beyond, every k-th step and the failing ones",
            "meshes": f"vertex clustering to at most {MESH_FACES} faces per body, {PART_MESH_FACES} for the machined part",
        },
        "charts": _charts(result),
        "view": view,
        "steps": _steps(result, view["worst_step"]),
        "scene": _scene_section(result),
        "cut": _cut_section(result),
        "notes": list(result.notes),
        "warnings": list(case.warnings),
    }
    return _clean(model)
