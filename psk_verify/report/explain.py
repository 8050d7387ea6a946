"""Failures explained: failing steps grouped into ranges, one sentence each of what binds and
what would help, and the suggested placement (issue 15).

:func:`explain` reads a :class:`~psk_verify.result.Result` and returns the record that
summary.json (``failure_ranges``, ``failure_ranges_unlisted``, ``suggestions``), the
console and the report read. The pipeline computes it once (``Result.explained``); it is
recomputed here only for a result built without it.

- A *range* is a maximal run of consecutive failing steps: ``start``, ``end`` (inclusive,
  step numbers), ``steps``, ``codes`` (every code failing in it, in the reason table's
  order), ``source_lines`` (first and last 1-based line of the input file, when the
  toolpath was read from one), ``binding`` (the code failing on most of its steps, first in
  table order on ties), ``worst_step`` (where that code is worst) and ``explanation``.
  Only the first :data:`MAX_RANGES` are listed; ``failure_ranges_unlisted`` counts the
  rest (ranges and steps).
- The sentence names the binding constraint with its value and limit at the worst step,
  for kinematic codes the largest feasible tilt there (the workspace map's
  :func:`~psk_verify.kinematics.workspace.max_tilt` at the step's table offset and tool
  azimuth) and, where a reach code (``stroke``, ``orientation``) fails, the move of the part
  that makes the most of the range feasible (:func:`~psk_verify.kinematics.placement.suggest_origin`
  on the range's steps, for the first :data:`MAX_RANGE_SEARCHES` such ranges that the
  whole program's suggestion does not already cover; where it does, its shift is the hint). Collisions,
  gouges and the rest are named with their numbers; no kinematic hint is offered for them.
- ``suggestions``: when any step fails for reach, the whole program's placement search;
  listed when it makes more steps feasible than the current placement does (judged the
  same way: table at zero offset). It carries the case-file snippet to paste.
"""
from __future__ import annotations

import math

import numpy as np

from ..kinematics.placement import suggest_origin
from ..kinematics.workspace import max_tilt
from ..reasons import family
from .records import any_columns
from ..vocabulary import LEG_PAIR_NAMES

__all__ = ["explain", "failure_ranges", "MAX_RANGES", "MAX_RANGE_SEARCHES", "REACH_FAMILIES", "origin_snippet", "what_to_change"]

MAX_RANGES = 20
"""Ranges listed in summary.json (the rest are counted): summary.json stays bounded."""
MAX_RANGE_SEARCHES = 3
"""Ranges that get their own placement search (each costs a few seconds)."""
REACH_FAMILIES = ("stroke", "orientation")
"""Codes that a different placement of the part can cure, and that start the search."""


def _range_bounds(ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(starts, ends) of the maximal runs of failing steps, as int arrays (no Python list
    per range: a program failing every other step has N / 2 of them)."""
    bad = ~np.asarray(ok, bool)
    if not bad.any():
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    d = np.diff(bad.astype(np.int8), prepend=np.int8(0), append=np.int8(0))
    return np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1


def failure_ranges(ok: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs of consecutive failing steps, ``(start, end)`` inclusive."""
    starts, ends = _range_bounds(ok)
    return list(zip(starts.tolist(), ends.tolist()))


def origin_snippet(origin) -> str:
    """The case-file lines to paste (``[workpiece] origin``)."""
    return "[workpiece]\norigin = [" + ", ".join(f"{float(v):.1f}" for v in origin) + "]"


def _cl_p(result, idx=slice(None)) -> np.ndarray:
    """CL in frame P at the steps ``idx`` (all by default), from the result's own arrays:
    ``CL_H0 - workpiece_origin - offset`` (only those rows are taken)."""
    return (np.asarray(np.asarray(result.cl_machine)[idx], float) - np.asarray(result.case.workpiece_origin, float)
            - np.asarray(np.asarray(result.plan.offsets)[idx], float))


def _span(a: int, b: int) -> str:
    return f"step {a}" if a == b else f"steps {a}-{b}"


def _move(shift) -> str:
    parts = [f"{v:+.0f} mm in {a}" for v, a in zip(shift, "xyz") if abs(v) >= 0.5]
    return "move the part " + (", ".join(parts) if parts else "by less than 1 mm")


def _tilt_here(result, i: int) -> float:
    """Largest feasible tilt (deg) at step i's CL and table offset along its tool azimuth."""
    t = np.asarray(result.axis[i], float)
    phi = math.atan2(t[1], t[0])
    m = result.case.machine
    r = max_tilt(m, np.asarray(result.cl_machine[i], float)[None], np.array([phi]), result.case.tolerances, twist=m.twist)
    return float(np.degrees(r.max_tilt[0]))


def _describe(result, code: str, rows: np.ndarray) -> tuple[int, str]:
    """(worst step, "what binds" clause) for one code over the range's steps ``rows``."""
    m = result.case.machine
    lc = result.legs
    kind, _, arg = code.partition(":")
    if kind == "stroke":
        j = int(arg) - 1
        d = np.asarray(lc.lengths)[rows, j]
        marg = np.asarray(lc.stroke_margin)[rows, j]
        w = int(np.argmin(marg))
        lo, hi = m.stroke
        side = f"> {hi:g} mm" if d[w] > hi else f"< {lo:g} mm"
        return int(rows[w]), f"stroke of leg {arg} at {d[w]:.1f} mm {side}"
    if kind in ("base_cone", "platform_cone"):
        j = int(arg) - 1
        ang = np.degrees(np.asarray(lc.base_angle if kind == "base_cone" else lc.platform_angle)[rows, j])
        lim = math.degrees(m.base_cone if kind == "base_cone" else m.platform_cone)
        w = int(np.argmax(ang))
        return int(rows[w]), f"{kind.replace('_', ' ')} of leg {arg} at {ang[w]:.1f} deg > {lim:g} deg"
    if kind == "leg_leg":
        c = LEG_PAIR_NAMES.index(arg)
        scene_leg = getattr(result.scene, "leg_leg", None)
        vals = np.asarray(scene_leg if scene_leg is not None else lc.capsule_clearance)[rows, c]
        w = int(np.argmin(vals))
        model = "real shape" if scene_leg is not None else "capsule model"
        return int(rows[w]), f"legs {arg.replace('-', ' and ')} {'overlap by' if vals[w] < 0 else 'clear by only'} {abs(vals[w]):.1f} mm ({model})"
    if kind == "table_travel":
        a = "xyz".index(arg)
        off = np.asarray(result.plan.offsets)[rows, a]
        w = int(np.argmax(np.abs(off)))
        lo, hi = result.case.table.travel[a]
        return int(rows[w]), f"table {arg} at {off[w]:.1f} mm, travel ({lo:g}, {hi:g}) exclusive"
    if kind == "orientation":
        tilt = np.degrees(np.arccos(np.clip(np.asarray(result.axis)[rows, 2], -1, 1)))
        w = int(np.argmax(tilt))
        return int(rows[w]), f"no table offset inside the travel makes a {tilt[w]:.1f} deg tilt feasible here"
    pairs = getattr(result.scene, "pairs", None)
    at = getattr(result.scene, "distances_at", None)  # kept where a pair carries a code: at these rows
    if kind in ("collision", "swept", "near_miss", "unproven") and pairs is not None and at is not None and arg in list(pairs):
        vals = np.asarray(at(rows, (arg,)), float)[:, 0]
        w = int(np.nanargmin(vals)) if np.isfinite(vals).any() else 0
        what = {"collision": "collide", "swept": "collide between steps", "near_miss": "come closer than the clearance",
                "unproven": "are not proven apart between steps"}[kind]
        return int(rows[w]), f"{arg.replace('-', ' and ')} {what} ({vals[w]:.1f} mm at step {int(rows[w])}, collision scene)"
    text = {"gouge": "the cut goes below the design surface (gouge)", "singular": "the pose is singular or ill-conditioned",
            "unreachable": "the tool axis points straight down (t = -t0): no pose", "fk_branch": "the written leg lengths "
            "reach another assembly of the hexapod (fk_branch)"}.get(kind, f"{code} fails")
    return int(rows[0]), text


def _range_record(result, a: int, b: int, search: bool, glob) -> dict:
    """One range's record. ``glob``: the whole program's placement (or None); where it makes
    every step of a reach-failing range feasible it is the range's hint, else the range gets
    its own search when ``search``."""
    flags = np.asarray(result.reasons.flags, bool)[a:b + 1]
    codes = result.reasons.codes
    counts = flags.sum(axis=0)
    present = np.flatnonzero(counts)
    binding = codes[int(present[np.argmax(counts[present])])]
    rows = a + np.flatnonzero(flags[:, codes.index(binding)])
    worst, clause = _describe(result, binding, rows)
    rec = {"start": a, "end": b, "steps": b - a + 1, "codes": [codes[c] for c in present]}
    sl = getattr(result.toolpath, "source_line", None)
    if sl is not None and len(sl) == result.steps:
        rec["source_lines"] = [int(sl[a]), int(sl[b])]
    rec.update({"binding": binding, "worst_step": worst})
    fam = {family(codes[c]) for c in present}
    helps = []
    kinematic = family(binding) in ("stroke", "base_cone", "platform_cone", "leg_leg", "orientation")
    if kinematic and result.poses.reachable[worst]:
        here = _tilt_here(result, worst)
        tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(result.axis[worst][2])))))
        helps.append(f"largest feasible tilt here is {here:.1f} deg (this step tilts {tilt:.1f} deg)" if math.isfinite(here)
                     else "even a vertical tool is infeasible here")
    rec["placement"] = None
    if fam & set(REACH_FAMILIES):
        n = b - a + 1
        if glob is not None and bool(glob.feasible[a:b + 1].all()) and np.any(glob.shift):
            shift, k, whose = glob.shift, n, " (the suggested placement)"
        elif search:
            idx = np.arange(a, b + 1)
            p = suggest_origin(result.case.machine, result.case.table, _cl_p(result, idx),
                               np.asarray(result.axis)[idx], result.case.workpiece_origin, result.case.tolerances)
            shift, k, whose = (p.shift, p.feasible_steps, "") if p is not None and p.feasible_steps > p.current_feasible else (None, 0, "")
        else:
            shift, k, whose = None, 0, ""
        if shift is not None:
            helps.append(f"{_move(shift)}{whose} ({k} of {n} steps of this range feasible then, table at zero offset)")
            rec["placement"] = {"shift": [float(v) for v in shift], "feasible_steps": int(k)}
        elif search or glob is not None:
            helps.append("no placement of the part found that makes more of this range feasible: reduce the tilt or change the machine")
    elif not kinematic:
        helps.append("the kinematic hints (tilt, placement) do not address this; see the report's failure table")
    rec["explanation"] = f"{_span(a, b)}: {clause} (step {worst})" + ("; " + "; ".join(helps) if helps else "")
    return rec


def explain(result) -> dict:
    """``{"failure_ranges": [...], "failure_ranges_unlisted": {"ranges", "steps"}, "suggestions": [...]}``
    (see the module docstring); every number is JSON-ready."""
    starts, ends = _range_bounds(result.ok)
    listed = list(zip(starts[:MAX_RANGES].tolist(), ends[:MAX_RANGES].tolist()))
    reach_cols = [c for c, code in enumerate(result.reasons.codes) if family(code) in REACH_FAMILIES]
    flags = np.asarray(result.reasons.flags, bool)
    suggestions = []
    glob = None
    if reach_cols and any_columns(flags, reach_cols).any():
        glob = suggest_origin(result.case.machine, result.case.table, _cl_p(result), np.asarray(result.axis),
                              result.case.workpiece_origin, result.case.tolerances)
        if glob is not None and glob.feasible_steps > glob.current_feasible:
            suggestions.append({
                "key": "workpiece.origin",
                "origin": [float(v) for v in glob.origin],
                "shift": [float(v) for v in glob.shift],
                "feasible_steps": glob.feasible_steps,
                "steps": result.steps,
                "current_feasible_steps": glob.current_feasible,
                "min_margin_mm": round(glob.min_margin_mm, 3),
                "candidates": glob.candidates,
                "checked": "kinematics only (strokes, cones, leg-leg capsule), table at zero offset; the collision scene "
                           "and the cut have not judged this placement: run the pasted case",
                "snippet": origin_snippet(glob.origin),
            })
    out_ranges = []
    searches = 0
    for a, b in listed:
        reach_here = bool(reach_cols) and bool(flags[a:b + 1][:, reach_cols].any())
        covered = glob is not None and bool(glob.feasible[a:b + 1].all()) and bool(np.any(glob.shift))
        search = reach_here and not covered and searches < MAX_RANGE_SEARCHES
        searches += int(search)
        out_ranges.append(_range_record(result, a, b, search, glob))
    rest = slice(MAX_RANGES, None)
    return {
        "failure_ranges": out_ranges,
        "failure_ranges_unlisted": {"ranges": len(starts[rest]), "steps": int((ends[rest] - starts[rest] + 1).sum())},
        "suggestions": suggestions,
    }


def what_to_change(explained: dict) -> list[str]:
    """The console's closing lines: the suggestion to paste, then the first ranges' sentences."""
    lines = []
    for s in explained.get("suggestions", []):
        lines.append(f"  to change: {s['feasible_steps']} of {s['steps']} steps become feasible (now {s['current_feasible_steps']}; "
                     f"{s['checked']}) with")
        lines += ["    " + x for x in s["snippet"].splitlines()]
    rs = explained.get("failure_ranges", [])
    for r in rs[:5]:
        lines.append(f"  {r['explanation']}")
    more = len(rs) - 5 + explained.get("failure_ranges_unlisted", {}).get("ranges", 0)
    if more > 0:
        lines.append(f"  ... and {more} more failing range(s): summary.json failure_ranges, report.html")
    return lines
