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
from ..reasons import PAIR_FAMILIES, bodies_of
from .charts import chart_records
from .meshes import deviation_scale, mesh_record, part_record, scene_bodies
from .records import (
    ROW_BLOCK,
    CHART_DECIMALS,
    MESH_FACES,
    PART_MESH_FACES,
    THIN_ABOVE,
    THIN_COLUMNS,
    json_safe,
    round_finite,
    round_nested,
    without_times,
)
from ..vocabulary import LEG_PAIR_NAMES

__all__ = ['report_model', 'SCHEMA', 'VIEW_STEPS_MAX', 'TABLE_ROWS_MAX']

SCHEMA = "psk_verify.report/1"
VIEW_STEPS_MAX = 20000  # per-step arrays for the 3D view: above this, every k-th step + failing ones
TABLE_ROWS_MAX = 10000  # failure table rows listed (all of them in every case we ship; program.csv has all); ~0.2-0.9 KB each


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
        out["fk_branch"] = (np.asarray(np.asarray(fpe)[rows], float), "mm off the commanded pose (FK of the written lengths)")
    pairs = getattr(scene, "pairs", None)
    at = getattr(scene, "distances_at", None)  # the scene keeps these where a pair carries a code
    if pairs is not None and at is not None:
        dist = np.asarray(at(rows), float)
        for c, p in enumerate(pairs):
            for kind in PAIR_FAMILIES:
                out[f"{kind}:{p}"] = (dist[:, c], "mm distance at the step")
    cut = result.cut
    gd = getattr(cut, "gouge_depth_mm", None)
    if gd is not None:
        out["gouge"] = (np.asarray(np.asarray(gd)[rows], float), "mm below surface")
    dyn = getattr(result, "dynamics", None)  # issue 14: the speed or acceleration behind each code
    if dyn is not None:
        for j in range(6):
            out[f"leg_speed:{j + 1}"] = (np.abs(dyn.leg_speed[rows, j]), "mm/s (mean over the move)")
            out[f"leg_accel:{j + 1}"] = (np.abs(dyn.leg_accel[rows, j]), "mm/s^2")
        for a, ax in enumerate("xyz"):
            out[f"table_speed:{ax}"] = (np.abs(dyn.table_speed[rows, a]), "mm/s")
            out[f"table_accel:{ax}"] = (np.abs(dyn.table_accel[rows, a]), "mm/s^2")
    acc = getattr(result, "accuracy", None)  # issue 16
    if acc is not None:
        out["accuracy"] = (np.asarray(np.asarray(acc.n)[rows], float), f"mm worst-case error along the {acc.direction}")
    return out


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
            for b in bodies_of(c):
                if b not in bodies:
                    bodies.append(b)
            v = values.get(c)
            details.append({"code": c, "value": None if v is None else round_finite(v[0][pos]), "unit": "" if v is None else v[1]})
        rows.append({"step": int(i), "reasons": cs, "bodies": bodies, "details": details})
    return {"count": int(len(failed_all)), "listed": len(rows), "rows": rows, "part_level": json_safe(dict(sorted(result.part_failures.items())))}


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
    legs = result.legs.min_margin_mm()
    travel = np.asarray(result.travel)
    sc = getattr(result.scene, "min_clearance", None)
    names = ["legs", "table travel"] + (["clearance"] if sc is not None else [])
    flags = np.asarray(result.reasons.flags, bool)

    def margins(a: int, b: int) -> np.ndarray:  # (b - a, len(names)), in mm, NaN as inf
        cand = [np.where(reach[a:b], legs[a:b], np.inf), np.asarray(travel[a:b], float).min(axis=1)]
        if sc is not None:
            cand.append(np.asarray(sc[a:b], float))
        return np.stack([np.nan_to_num(c, nan=np.inf) for c in cand], axis=1)

    i, best = 0, None  # numpy's argmin over all steps (the first of equal scores), a block of rows at a time
    for a in range(0, n, ROW_BLOCK):
        b = min(a + ROW_BLOCK, n)
        score = margins(a, b).min(axis=1)
        score = np.where(flags[a:b].any(axis=1), score - 1e12, score)
        score = np.where(~reach[a:b], -np.inf, score)
        k = int(np.argmin(score))
        if best is None or score[k] < best:
            i, best = a + k, score[k]
    M = margins(i, i + 1)
    i = int(i)
    if not reach[i]:
        return i, "unreachable (t = -t0)"
    k = names[int(np.argmin(M[0]))]
    return i, f"smallest margin: {k}, {M[0].min():.3f} mm"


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
        "base_joints": round_nested(m.base_joints),
        "platform_joints": round_nested(m.platform_joints),
        "base_origin": round_nested(m.base_origin),
        "ell": round_finite(m.ell),
        "leg_diameter": round_finite(m.leg_diameter),
        "twist_deg": round_finite(math.degrees(m.twist)),
        "workpiece_origin": round_nested(case.workpiece_origin),
        "tool_radius": round_finite(case.tool.radius),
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
    out = {
        "index": index,
        "cl": round_nested(np.asarray(result.cl_machine)[idx], 3),
        "axis": round_nested(np.asarray(result.axis)[idx], 6),
        "offset": round_nested(np.asarray(result.plan.offsets)[idx], 3),
        "ok": [int(v) for v in np.asarray(result.ok)[idx]],
    }
    if getattr(result, "twist", None) is not None:  # twist = "optimize": the platform's turn per step (issue 15)
        out["twist_deg"] = round_nested(np.degrees(np.asarray(result.twist))[idx], 6)
    return out


# ----------------------------------------------------------------------------- scene, cut
def _scene_section(result) -> dict | None:
    sc = result.scene
    if sc is None:
        return None
    out: dict[str, Any] = {}
    if hasattr(sc, "summary"):
        out["summary"] = without_times(json_safe(sc.summary()))
    mc = getattr(sc, "min_clearance", None)
    if mc is not None and len(mc):
        mc = np.asarray(mc, float)
        i = int(np.nanargmin(mc))
        out["min_clearance"] = {"value": round_finite(mc[i]), "step": i, "pair": str(sc.min_pair[i])}
    pairs = getattr(sc, "pairs", None)
    if pairs is not None:
        out["pairs"] = [str(p) for p in pairs]
    return out


def _cut_section(result) -> dict | None:
    cut = result.cut
    if cut is None:
        return None
    tol = result.case.tolerances
    out: dict[str, Any] = {"numbers": {}, "methods": [], "part_failures": json_safe(list(getattr(cut, "part_failures", ()) or ()))}
    for k in ("max_gouge_mm", "max_gouge_error_mm", "max_excess_mm", "scallop_max_mm", "scallop_error_mm", "scallop_mean_mm", "removed_volume_mm3", "chord_error_mm", "agreement_mm", "agreement_bound_mm", "methods_agree"):
        if hasattr(cut, k):
            out["numbers"][k] = json_safe(getattr(cut, k))
    for label in ("manifold", "zmap"):
        mn = getattr(cut, label, None)
        if mn is None:
            continue
        rec = {"method": str(getattr(mn, "method", label))}
        for k in ("max_gouge_mm", "max_excess_mm", "scallop_max_mm", "scallop_mean_mm", "removed_volume_mm3", "samples", "error_bound_mm"):
            if hasattr(mn, k):
                rec[k] = json_safe(getattr(mn, k))
        out["methods"].append(rec)
    out["tolerances"] = {"gouge_mm": round_finite(tol.gouge_mm), "excess_mm": round_finite(tol.excess_mm), "scallop_mm": None if tol.scallop_mm is None else round_finite(tol.scallop_mm)}
    out["mesh"] = None
    if hasattr(cut, "display_mesh"):
        dm = cut.display_mesh(result.case.surface, max_faces=PART_MESH_FACES, decimals=3)
        rec = part_record(dm)
        rec["frame"] = "P"
        rec["deviation_source"] = "exact signed distance of each (decimated) vertex to the design surface, + above"
        rec["colour_scale"] = deviation_scale(cut, dm.deviation, dm.machined_vertices)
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
            marks[name] = {"count": int(sel.sum()), "shown": int(len(idx)), "x": round_nested(pts[idx, 0]), "y": round_nested(pts[idx, 1]), "z": round_nested(pts[idx, 2]), "deviation": round_nested(dev[idx], 4)}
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
    result : psk_verify.result.Result
    scene_exporter : callable, optional
        ``f(step) -> trimesh.Scene`` (or ``{name: (vertices, faces)}``) of every body at
        that step, in H0. Defaults to ``result.export_scene`` or ``result.scene.export``
        when present; without one the 3D view draws the kinematic skeleton only.
    """
    from .summary import summary, verdict_scope

    case = result.case
    s = summary(result)
    s.pop("run", None)
    view = json_safe(_view(result, scene_exporter))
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
        "summary": without_times(json_safe(s)),
        "failures": json_safe(_failures(result)),
        "thinning": {
            "method": f"M4 (first, last, min, max per column) over {THIN_COLUMNS} columns when a series has more than {THIN_ABOVE} steps; values rounded to {CHART_DECIMALS} decimals",
            "thinned": result.steps > THIN_ABOVE,
            "failures": f"every failing step is listed (up to {TABLE_ROWS_MAX}; program.csv has them all)",
            "view_steps": f"the 3D view stores every step up to {VIEW_STEPS_MAX} steps; beyond, every k-th step and the failing ones",
            "meshes": f"vertex clustering to at most {MESH_FACES} faces per body, {PART_MESH_FACES} for the machined part",
        },
        "charts": json_safe(chart_records(result)),
        "view": view,
        "steps": json_safe(_steps(result, view["worst_step"])),
        "scene": _scene_section(result),
        "cut": json_safe(_cut_section(result)),
        "notes": list(result.notes),
        "warnings": list(case.warnings),
    }
    model["explained"] = _explained_section(result, s)
    # the large sections were made JSON-safe as each was built (its raw form then dropped), so
    # that the record is never held twice; json_safe maps every value once, as on the whole
    return {k: v if k in _SAFE_SECTIONS else json_safe(v) for k, v in model.items()}


_SAFE_SECTIONS = frozenset({"failures", "charts", "view", "steps", "cut"})


MAP_POINTS_MAX = 5000  # failure map: failing steps up to this (evenly thinned beyond), passing steps thinned to fill the rest; ~25 bytes each


def _explained_section(result, s: dict) -> dict:
    """Failures explained (issue 15): the summary's ranges and suggestions, and the XY map of the
    steps on the part (CL in P; failing steps coloured by the family of their first code)."""
    ok = np.asarray(result.ok, bool)
    bad = np.flatnonzero(~ok)
    if len(bad) > MAP_POINTS_MAX:
        bad = bad[np.linspace(0, len(bad) - 1, MAP_POINTS_MAX).astype(int)]
    good = np.flatnonzero(ok)
    room = max(MAP_POINTS_MAX - len(bad), 0)
    if len(good) > room:
        good = good[np.linspace(0, len(good) - 1, room).astype(int)] if room else good[:0]
    flags = np.asarray(result.reasons.flags, bool)
    fam_of = [c.partition(":")[0] for c in result.reasons.codes]
    names = sorted({fam_of[int(np.argmax(flags[i]))] for i in bad})
    fam = [names.index(fam_of[int(np.argmax(flags[i]))]) for i in bad]

    def xy(idx, a):  # CL in P at the mapped steps only (not an (N, 3) copy); a plan view: 0.01 mm
        cl = (np.asarray(np.asarray(result.cl_machine)[idx, a], float) - float(np.asarray(result.case.workpiece_origin, float)[a])
              - np.asarray(np.asarray(result.plan.offsets)[idx, a], float))
        return [round(float(v), 2) for v in cl]
    return {
        "ranges": s["failure_ranges"],
        "unlisted": s["failure_ranges_unlisted"],
        "suggestions": s["suggestions"],
        "map": {
            "families": names,
            "fail": {"step": bad.tolist(), "x": xy(bad, 0), "y": xy(bad, 1), "family": fam},
            "ok": {"step": good.tolist(), "x": xy(good, 0), "y": xy(good, 1)},
            "thinned": bool(len(good) < int(ok.sum()) or len(bad) < int((~ok).sum())),
        },
    }
