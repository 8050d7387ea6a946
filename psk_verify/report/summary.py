"""summary: split from outputs.py (issue 12). TODO: say what this module is and why."""
from __future__ import annotations
import math
import sys
from typing import Any
import numpy as np
from .. import __version__
from ..vocabulary import EQ34_PAIR_NAMES, EQ34_PAIRS, LEG_PAIR_NAMES, LEG_PAIRS
from ..result import ALL_CHECKS, LENGTH_DECIMALS, Result

__all__ = ['summary', 'RUNTIME_DEPENDENCIES', 'dependency_versions', 'verdict_scope']


def _nanmax(values) -> float:
    """Largest finite value (0.0 when there is none): NaN marks a value not computed."""
    v = np.asarray(values if values is not None else [], float)
    v = v[np.isfinite(v)]
    return float(v.max()) if v.size else 0.0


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
        k = int(result.reasons.flags[:, cols].any(axis=1).sum())
        if k:
            kinds[kind] = k
    r = reach
    worst: dict[str, Any] = {}
    if r.any():
        sm = np.where(r[:, None], lc.stroke_margin, np.inf)
        i, j = np.unravel_index(np.argmin(sm), sm.shape)
        worst["stroke_margin_mm"] = {"value": sm[i, j], "step": int(i), "leg": int(j + 1)}
        for name, arr, lim in (("base_cone_deg", lc.base_angle, m.base_cone), ("platform_cone_deg", lc.platform_angle, m.platform_cone)):
            a = np.where(r[:, None], arr, -np.inf)
            i, j = np.unravel_index(np.argmax(a), a.shape)
            worst[name] = {"value": math.degrees(a[i, j]), "limit": math.degrees(lim), "step": int(i), "leg": int(j + 1)}
        cc = np.where(r[:, None], lc.capsule_clearance, np.inf)
        i, j = np.unravel_index(np.argmin(cc), cc.shape)
        worst["leg_clearance_capsule_mm"] = {"value": cc[i, j], "step": int(i), "pair": LEG_PAIR_NAMES[j]}
        rc = np.where(r, result.rcond, np.inf)
        i = int(np.argmin(rc))
        worst["rcond"] = {"value": rc[i], "step": i, "limit": 1.0 / case.tolerances.max_condition}
        worst["travel_margin_mm"] = {"value": float(result.travel.min()), "step": int(np.argmin(result.travel.min(axis=1)))}
    eq_ok = lc.eq34_ok.all(axis=1) & r
    true_ok = (lc.capsule_clearance[:, [LEG_PAIRS.index(p) for p in EQ34_PAIRS]] > 0).all(axis=1) & r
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
            "twist": "zero" if m.twist == 0.0 else f"constant {math.degrees(m.twist):.6f} deg",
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
