"""summary: split from outputs.py (issue 12). TODO: say what this module is and why."""
from __future__ import annotations
import math
import sys
from typing import Any
import numpy as np
from .. import __version__
from ..vocabulary import EQ34_PAIR_NAMES, EQ34_PAIRS, LEG_PAIR_NAMES, LEG_PAIRS
from ..result import ALL_CHECKS, LENGTH_DECIMALS, Result
from .records import ROW_BLOCK, any_columns

__all__ = ['summary', 'RUNTIME_DEPENDENCIES', 'dependency_versions', 'verdict_scope']


def _nanmax(values, block: int = ROW_BLOCK) -> float:
    """Largest finite value (0.0 when there is none): NaN marks a value not computed.
    Taken ``block`` rows at a time (the finite values' copy is one block's)."""
    v = np.asarray(values if values is not None else [])
    v = v.reshape(1) if v.ndim == 0 else v
    best = None
    for a in range(0, len(v), max(1, int(block))):
        x = np.asarray(v[a:a + max(1, int(block))], float)
        x = x[np.isfinite(x)]
        if x.size:
            m = float(x.max())
            best = m if best is None else max(best, m)
    return 0.0 if best is None else best


def _finite(x: Any) -> Any:
    """JSON-safe: floats rounded to 9 decimals, never NaN/inf (None instead)."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, np.ndarray):
        return _finite(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        if not math.isfinite(v):
            return None
        v = round(v, 9)
        return 0.0 if v == 0 else v
    return x


RUNTIME_DEPENDENCIES = ("numpy", "python-fcl", "trimesh", "manifold3d", "jinja2", "plotly", "scipy")
"""The distributions psk_verify runs on: pyproject.toml's ``dependencies`` (a test keeps them equal)."""


def dependency_versions() -> dict[str, str | None]:
    """Installed version of every runtime dependency (package metadata; ``None`` if absent).

    summary.json's ``run`` records them: the cut's numbers move between manifold3d
    releases by up to its faceting (4.0 moved a ridge vertex by 4.5 um), so a result
    names the libraries that produced it."""
    from importlib.metadata import PackageNotFoundError, version

    out: dict[str, str | None] = {}
    for name in RUNTIME_DEPENDENCIES:
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def verdict_scope(checks_run) -> str:
    """What a verdict does not cover, in words: ``""`` when every check ran, else
    e.g. ``"kinematics only; scene and cut not run"`` or ``"cut not run"``.

    The console, the report and the plugin all say it next to the verdict, so that a
    PASS of the kinematics alone never reads as "every step is feasible and safe"."""
    ran = [c for c in ALL_CHECKS if c in set(checks_run)]
    missing = [c for c in ALL_CHECKS if c not in ran]
    if not missing:
        return ""
    text = " and ".join(missing) + " not run"
    return f"{ran[0]} only; {text}" if len(ran) == 1 else text


def masked_extreme(values, rows: np.ndarray, fill: float, arg=np.argmin, block: int = ROW_BLOCK) -> tuple[int, int, Any]:
    """``(i, j, value)`` of ``arg`` (``numpy.argmin`` or ``argmax``) over the (N, k) table
    ``values`` with the rows where ``rows`` is False set to ``fill``: the first such entry
    in row-major order, NaN first as numpy has it. Taken ``block`` rows at a time, so that
    the masked copy is one block's, not (N, k)."""
    values = np.asarray(values)
    rows = np.asarray(rows, bool)
    best = None
    b = max(1, int(block))
    for a in range(0, len(values), b):
        v = np.where(rows[a:a + b, None], values[a:a + b], fill)
        f = int(arg(v))
        i, j = np.unravel_index(f, v.shape)
        x = v[i, j]
        if best is None or (not np.isnan(best[2]) and (np.isnan(x) or arg([best[2], x]) == 1 and x != best[2])):
            best = (a + int(i), int(j), x)
    return best


def _explained(result: Result) -> dict:
    """summary.json's ``failure_ranges``, ``failure_ranges_unlisted`` and ``suggestions``
    (:mod:`psk_verify.report.explain`): the pipeline's record, or computed for a result
    built without one."""
    ex = getattr(result, "explained", None)
    if ex is None:
        from .explain import explain

        ex = explain(result)
    return {k: ex[k] for k in ("failure_ranges", "failure_ranges_unlisted", "suggestions")}


def summary(result: Result) -> dict:
    """summary.json's content (SPEC 8 fields and more); deterministic except ``run``."""
    case = result.case
    m = case.machine
    lc = result.legs
    reach = result.poses.reachable
    ok = result.ok
    failures = result.reasons.counts()
    failures.update(result.part_failures)
    failed = np.flatnonzero(~ok)
    first = None
    if len(failed):
        first = {"step": int(failed[0]), "reasons": result.reasons.step(int(failed[0]))}
    kinds: dict[str, int] = {}  # steps failing each kind of check
    for kind in {c.split(":")[0] for c in result.reasons.codes}:
        cols = [i for i, c in enumerate(result.reasons.codes) if c.split(":")[0] == kind]
        k = int(any_columns(result.reasons.flags, cols).sum())
        if k:
            kinds[kind] = k
    r = reach
    worst: dict[str, Any] = {}
    if r.any():
        i, j, v = masked_extreme(lc.stroke_margin, r, np.inf, np.argmin)
        worst["stroke_margin_mm"] = {"value": v, "step": int(i), "leg": int(j + 1)}
        for name, arr, lim in (("base_cone_deg", lc.base_angle, m.base_cone), ("platform_cone_deg", lc.platform_angle, m.platform_cone)):
            i, j, v = masked_extreme(arr, r, -np.inf, np.argmax)
            worst[name] = {"value": math.degrees(v), "limit": math.degrees(lim), "step": int(i), "leg": int(j + 1)}
        i, j, v = masked_extreme(lc.capsule_clearance, r, np.inf, np.argmin)
        worst["leg_clearance_capsule_mm"] = {"value": v, "step": int(i), "pair": LEG_PAIR_NAMES[j]}
        rc = np.where(r, result.rcond, np.inf)
        i = int(np.argmin(rc))
        worst["rcond"] = {"value": rc[i], "step": i, "limit": 1.0 / case.tolerances.max_condition}
        worst["travel_margin_mm"] = {"value": float(result.travel.min()), "step": int(np.argmin(result.travel.min(axis=1)))}
    eq_ok = lc.eq34_ok.all(axis=1) & r
    true_ok = np.array(r, bool)  # the three eq-34 pairs' capsule clearance > 0, a column at a time (no (N, 3) copy)
    for p in EQ34_PAIRS:
        true_ok &= lc.capsule_clearance[:, LEG_PAIRS.index(p)] > 0
    fk_ok = result.fk.converged | ~reach
    out = {
        "case": case.name,
        "case_file": str(case.path),
        "verdict": result.verdict,
        "checks_run": list(result.checks_run),
        "steps": result.steps,
        "failed_steps": int(len(failed)),
        "failures": dict(sorted(failures.items())),
        "failures_by_kind": dict(sorted(kinds.items())),
        "first_failure": first,
        "planner": case.table.planner,
        "interpolation": case.interpolation,
        "toolpath": {"source": str(result.toolpath.source), "steps": result.steps},
        "table": {
            "travel": case.table.travel,
            "increment": case.table.increment,
            "moves": result.plan.moves,
            "steps_moved": int((result.plan.case == 2).sum()),
            "searches": result.plan.searches,
            "search_cells": result.plan.cells,
            "search_truncated": result.plan.truncated,
            "offset_min": result.plan.offsets.min(axis=0) if result.steps else [0, 0, 0],
            "offset_max": result.plan.offsets.max(axis=0) if result.steps else [0, 0, 0],
        },
        "worst": worst,
        "eq34": {
            "pairs": list(EQ34_PAIR_NAMES),
            "literal_fail_steps": int((~eq_ok & r).sum()),
            "true_fail_steps_same_pairs": int((~true_ok & r).sum()),
            "literal_fails_true_ok": int((~eq_ok & true_ok).sum()),
            "literal_ok_true_fails": int((eq_ok & ~true_ok & r).sum()),
            "note": "eq 34 is the signed distance of the legs' infinite lines; it never decides ok",
        },
        "forward_kinematics": {
            "converged_steps": int((result.fk.converged & reach).sum()),
            "failed_steps": int((~fk_ok).sum()),
            "max_position_error_mm": _nanmax(result.fk_position_error),
            "max_angle_error_rad": _nanmax(result.fk_angle_error),
            "max_pose_error_mm": _nanmax(result.fk_pose_error),
            "branch_tolerance_mm": case.tolerances.fk_branch_mm,
            "seed": "commanded pose",
            "max_iterations": int(result.fk.iterations.max()) if result.steps else 0,
            "leg_length_decimals": LENGTH_DECIMALS,
        },
        "machine": {
            "base_joints": m.base_joints,
            "platform_joints": m.platform_joints,
            "base_origin": m.base_origin,
            "cl0": m.cl0,
            "ell": m.ell,
            "stroke": list(m.stroke),
            "leg_diameter": m.leg_diameter,
            "base_cone_deg": math.degrees(m.base_cone),
            "platform_cone_deg": math.degrees(m.platform_cone),
            "base_mount_axes": m.base_mount_axes,
            "platform_mount_axes": m.platform_mount_axes,
            "clearance": case.clearance,
            "twist": _twist_text(result) or ("zero" if m.twist == 0.0 else f"constant {math.degrees(m.twist):.6f} deg"),
            "horizontal_offset": m.horizontal_offset,
            "jacobian_scale_mm": m.characteristic_length,
        },
        "workpiece_origin": case.workpiece_origin,
        "tolerance": {
            "gouge_mm": case.tolerances.gouge_mm,
            "excess_mm": case.tolerances.excess_mm,
            "scallop_mm": case.tolerances.scallop_mm,
            "max_condition": case.tolerances.max_condition,
        },
        "notes": list(result.notes),
        "warnings": list(case.warnings),
    }
    # issue 13: what the toolpath reader normalised (warnings) or took note of (notes)
    out["warnings"] += list(getattr(result.toolpath, "warnings", ()) or ())
    out["notes"] += list(getattr(result.toolpath, "notes", ()) or ())
    scene_timing = None
    if result.scene is not None and hasattr(result.scene, "summary"):
        out["scene"] = dict(result.scene.summary())
        scene_timing = out["scene"].pop("timing", None)  # wall clock: belongs to "run"
    if result.cut is not None and hasattr(result.cut, "summary"):
        out["cut"] = result.cut.summary()
    if getattr(result, "interpolation_deviation", None) is not None:
        out["interpolation_deviation"] = result.interpolation_deviation.summary()
    out["cycle_time_s"] = result.dynamics.cycle_time_s if getattr(result, "dynamics", None) is not None else None
    out["dynamics"] = dynamics_summary(result)
    out["accuracy"] = accuracy_summary(result)
    out.update(_planner_extras(result))
    out.update(_explained(result))  # issue 15: after the existing keys, so that their order is unchanged
    out = _finite(out)
    out["run"] = {
        "psk_verify_version": __version__,
        "python": sys.version.split()[0],
        "dependencies": dependency_versions(),
        "timings_s": {k: round(v, 3) for k, v in result.timings.items()},
        "scene_timing": _finite(scene_timing),
        "note": "this field alone varies between identical runs",
    }
    return out


def _worst_abs(values: np.ndarray, name: str, labels) -> dict | None:
    """The largest |value| of an (N, k) array and where (NaN ignored; inf kept: a move of no time)."""
    values = np.asarray(values)
    best = None  # (value, step, column): numpy's argmax over the whole table, a block of rows at a time
    for a in range(0, len(values), ROW_BLOCK):
        v = np.abs(np.asarray(values[a:a + ROW_BLOCK], float))
        if v.size == 0 or not np.any(~np.isnan(v)):
            continue
        v = np.where(np.isnan(v), -1.0, v)
        i, j = np.unravel_index(np.argmax(v), v.shape)
        if best is None or v[i, j] > best[0]:
            best = (float(v[i, j]), a + int(i), int(j))
    if best is None:
        return None
    return {"value": best[0], "step": best[1], name: labels[best[2]]}


def dynamics_summary(result: Result) -> dict:
    """summary.json ``dynamics`` (issue 14): which limits were checked, the worst speeds and
    accelerations, the smallest feed limit and the feed override the whole program allows."""
    from ..kinematics.dynamics import LIMIT_KEYS

    case = result.case
    dyn = getattr(result, "dynamics", None)
    limits = getattr(case, "limits", None)
    if dyn is None:
        return {"timed": False, "checked": [], "unchecked": list(LIMIT_KEYS),
                "note": "no feed: the program has no time ([toolpath] feed_mm_min or feeds in the toolpath)"}
    moves = np.arange(result.steps) >= 1
    fl = np.where(moves, dyn.feed_limit, np.nan)
    finite = np.isfinite(fl)
    lim_min = None
    override = None
    if finite.any():
        k = int(np.flatnonzero(finite)[np.argmin(fl[finite])])
        lim_min = {"value": fl[k], "step": k, "feed_mm_min": dyn.feed[k]}
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = fl[finite] / dyn.feed[finite]
        override = float(np.min(ratio)) if ratio.size else None
    legs = list(range(1, 7))
    dev = np.where(np.isfinite(dyn.speed_deviation), dyn.speed_deviation, np.nan)
    rapid = getattr(result.toolpath, "rapid", None)
    return {
        "timed": True,
        "checked": list(limits.checked),
        "unchecked": list(limits.unchecked),
        "limits": limits.as_dict(),
        "default_feed_mm_min": getattr(case, "feed_mm_min", None),
        "rapid_moves": int(np.asarray(rapid, bool)[1:].sum()) if rapid is not None else 0,
        "worst": {
            "leg_speed_mm_s": _worst_abs(dyn.leg_speed, "leg", legs),
            "leg_accel_mm_s2": _worst_abs(dyn.leg_accel, "leg", legs),
            "table_speed_mm_s": _worst_abs(dyn.table_speed, "axis", list("xyz")),
            "table_accel_mm_s2": _worst_abs(dyn.table_accel, "axis", list("xyz")),
        },
        "min_feed_limit_mm_min": lim_min,
        "max_feed_override": override,
        "leg_speed_peak_above_mean_max_mm_s": _nanmax(dev) if np.any(np.isfinite(dev)) else None,
        "leg_speed_peak_bound_unbounded_moves": int((~np.isfinite(dyn.speed_deviation[1:])).any(axis=1).sum()),
        "model": "move time = tool path length in P / feed; speed = mean over the move (delta / time); "
                 "acceleration at a step = change of mean speed / mean of the two move times; "
                 "worst step indices: speeds on the move into the step",
    }


def accuracy_summary(result: Result) -> dict:
    """summary.json ``accuracy`` (issue 16): the errors assumed and the worst tool errors."""
    acc = getattr(result, "accuracy", None)
    if acc is None:
        return {"checked": False, "note": "no [accuracy] table"}
    reach = result.poses.reachable
    out: dict[str, Any] = {"checked": True, "leg_error_mm": acc.spec.leg_error_mm, "table_error_mm": acc.spec.table_error_mm,
                           "direction_n": acc.direction, "limit_n_mm": result.case.tolerances.gouge_mm}
    for name, v in (("error_x_mm", acc.xyz[:, 0]), ("error_y_mm", acc.xyz[:, 1]), ("error_z_mm", acc.xyz[:, 2]),
                    ("error_n_mm", acc.n)):
        v = np.where(reach, v, np.nan)
        ok = np.isfinite(v)
        out[name] = {"value": float(v[ok].max()), "step": int(np.flatnonzero(ok)[np.argmax(v[ok])])} if ok.any() else None
    out["unbounded_steps"] = int((reach & ~np.isfinite(acc.n)).sum())
    return out


def _twist_text(result: Result) -> str | None:
    """``machine.twist`` under ``twist = "optimize"`` (issue 15); None otherwise."""
    spec = getattr(result.case, "twist_spec", None)
    if spec is None or getattr(result, "twist", None) is None:
        return None
    return (f"optimized per step in [{math.degrees(spec.lo):g}, {math.degrees(spec.hi):g}] deg, "
            f"at most {math.degrees(spec.rate):g} deg per step (program.csv twist_deg)")


def _planner_extras(result: Result) -> dict:
    """summary.json's keys of issue 15, present only when their case keys are:
    ``twist_optimization`` (``twist = "optimize"``) and ``collision_aware_table``
    (``collision_aware``, on by default with the nearest planner, when the scene ran)."""
    out: dict = {}
    ch = getattr(result, "twist_choice", None)
    spec = getattr(result.case, "twist_spec", None)
    if ch is not None and spec is not None:
        tw = np.degrees(ch.twist)
        out["twist_optimization"] = {
            "range_deg": [math.degrees(spec.lo), math.degrees(spec.hi)],
            "rate_deg": math.degrees(spec.rate),
            "grid_deg": math.degrees(spec.grid),
            "objective": "most steps feasible (strokes, cones, capsule leg-leg), then the largest sum of the steps' "
                         "smallest normalised margins clipped to [-1, 1]; at the offsets planned with zero twist",
            "feasible_steps_zero_twist": int(np.sum(ch.feasible_zero)),
            "feasible_steps": int(np.sum(ch.feasible)),
            "min_margin_zero_twist": float(np.min(ch.margin_zero)) if len(tw) else None,
            "min_margin": float(np.min(ch.margin)) if len(tw) else None,
            "twist_min_deg": float(tw.min()) if len(tw) else None,
            "twist_max_deg": float(tw.max()) if len(tw) else None,
            "max_rate_deg": float(np.abs(np.diff(tw)).max()) if len(tw) > 1 else 0.0,
            "evaluations": int(ch.evaluations),
        }
    plan = result.plan
    if getattr(plan, "clear_tries", None) is not None:
        codes = result.reasons.codes
        flag = (result.reasons.flags[:, codes.index("no_clear_offset")] if "no_clear_offset" in codes
                else np.zeros(result.steps, bool))
        n_flag = int(flag.sum())
        out["collision_aware_table"] = {
            "clear_offset_tries": int(result.case.table.clear_offset_tries),
            "scene_moves": int(plan.clear_moves),
            "steps_judged_by_scene_search": int((plan.clear_tries > 0).sum()),
            "offsets_tried": int(plan.clear_tries.sum()),
            "no_clear_offset_steps": n_flag,
            "no_clear_offset_proven": int((flag & plan.clear_exhausted).sum()),
        }
    return out
