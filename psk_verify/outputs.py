"""Writing a result: program.csv, summary.json, report.html, atomically.

Outputs are written into a temporary folder beside the target and moved into
place at the end, so that ``DIR`` is either as it was or complete. A folder
holding a previous result carries the marker file ``.psk_verify``; ``--out``
refuses a non-empty folder without it unless forced, and only ever removes
what psk_verify wrote.

Formats are deterministic: fixed decimals, sorted keys where order carries no
meaning, no timestamps except under ``summary.json``'s ``run`` field.
"""
from __future__ import annotations

import io
import json
import math
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any, Callable

import numpy as np

from . import __version__
from .constraints import EQ34_PAIRS, LEG_PAIRS
from .errors import InputError
from .verify import LENGTH_DECIMALS, Result

__all__ = ["program_header", "write_program_csv", "summary", "write_outputs", "MARKER"]

MARKER = ".psk_verify"
PROGRAM_COLUMNS = ["step", "x", "y", "z", "i", "j", "k", "dx", "dy", "dz", "d1", "d2", "d3", "d4", "d5", "d6", "ok", "reasons"]
EXTRA_COLUMNS = [
    "case",  # 1 hexapod only, 2 table moved, 0 infeasible (Table 2)
    "stroke_margin_min",  # mm
    "base_cone_max_deg",
    "platform_cone_max_deg",
    "leg_capsule_clearance_min",  # mm, true (capsule) leg-leg clearance, all 15 pairs
    "leg_capsule_pair",
    "eq34_h12", "eq34_h34", "eq34_h56",  # eq 34 as printed (signed), mm
    "eq34_ok",  # 1 when all three literal tests h > D_c hold
    "rcond",  # scaled Jacobian sigma_min/sigma_max
    "fk_error_mm",  # |CL(FK of the written lengths) - CL|
]


def _fmt(x: float, nd: int) -> str:
    if not math.isfinite(x):
        return ""
    s = f"{x:.{nd}f}"
    return "0." + "0" * nd if s.startswith("-") and float(s) == 0.0 else s


def program_header(result: Result) -> list[str]:
    cols = PROGRAM_COLUMNS + EXTRA_COLUMNS
    if result.case.machine.twist != 0.0:
        cols.append("twist_deg")
    if result.scene is not None:
        cols += ["min_clearance", "min_clearance_pair"]
    return cols


def write_program_csv(result: Result, stream: io.TextIOBase) -> None:
    """The control program (the paper's Fig. 11), one row per step (SPEC 8)."""
    n = result.steps
    cols = program_header(result)
    stream.write(",".join(cols) + "\n")
    lc = result.legs
    reach = result.poses.reachable
    ok = result.ok
    cap_min = lc.capsule_clearance.min(axis=1)
    cap_arg = lc.capsule_clearance.argmin(axis=1)
    pair_names = [f"{j + 1}-{k + 1}" for j, k in LEG_PAIRS]
    stroke_min = lc.stroke_margin.min(axis=1)
    bmax = np.degrees(lc.base_angle.max(axis=1))
    pmax = np.degrees(lc.platform_angle.max(axis=1))
    eq = lc.eq34_signed
    eq_ok = lc.eq34_ok.all(axis=1)
    cl, t, off, L = result.cl_machine, result.axis, result.plan.offsets, result.program_lengths
    twist = math.degrees(result.case.machine.twist)
    scene = result.scene
    flags = result.reasons.flags
    codes = result.reasons.codes
    buf = []
    for i in range(n):
        r = bool(reach[i])
        row = [str(i)]
        row += [_fmt(v, 9) for v in cl[i]]
        row += [_fmt(v, 12) for v in t[i]]
        row += [_fmt(v, 9) for v in off[i]]
        row += [_fmt(v, LENGTH_DECIMALS) for v in L[i]] if r else [""] * 6
        row.append("1" if ok[i] else "0")
        row.append(";".join(codes[c] for c in np.flatnonzero(flags[i])))
        row.append(str(int(result.plan.case[i])))
        if r:
            row += [
                _fmt(stroke_min[i], 6),
                _fmt(bmax[i], 6),
                _fmt(pmax[i], 6),
                _fmt(cap_min[i], 6),
                pair_names[cap_arg[i]],
                _fmt(eq[i, 0], 6),
                _fmt(eq[i, 1], 6),
                _fmt(eq[i, 2], 6),
                "1" if eq_ok[i] else "0",
                _fmt(result.rcond[i], 9),
                _fmt(result.fk_position_error[i], 12),
            ]
        else:
            row += [""] * len(EXTRA_COLUMNS[1:])
        if result.case.machine.twist != 0.0:
            row.append(_fmt(twist, 6))
        if scene is not None:
            row += [_fmt(float(scene.min_clearance[i]), 6), str(scene.min_pair[i])]
        buf.append(",".join(row))
        if len(buf) >= 4096:
            stream.write("\n".join(buf) + "\n")
            buf.clear()
    if buf:
        stream.write("\n".join(buf) + "\n")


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
        pj, pk = LEG_PAIRS[j]
        worst["leg_clearance_capsule_mm"] = {"value": cc[i, j], "step": int(i), "pair": f"{pj + 1}-{pk + 1}"}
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
            "pairs": [f"{j + 1}-{k + 1}" for j, k in EQ34_PAIRS],
            "literal_fail_steps": int((~eq_ok & r).sum()),
            "true_fail_steps_same_pairs": int((~true_ok & r).sum()),
            "literal_fails_true_ok": int((~eq_ok & true_ok).sum()),
            "literal_ok_true_fails": int((eq_ok & ~true_ok & r).sum()),
            "note": "eq 34 is the signed distance of the legs' infinite lines; it never decides ok",
        },
        "forward_kinematics": {
            "converged_steps": int((result.fk.converged & reach).sum()),
            "failed_steps": int((~fk_ok).sum()),
            "max_position_error_mm": float(result.fk_position_error.max()) if result.steps else 0.0,
            "max_angle_error_rad": float(result.fk_angle_error.max()) if result.steps else 0.0,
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
    if result.scene is not None and hasattr(result.scene, "summary"):
        out["scene"] = result.scene.summary()
    if result.cut is not None and hasattr(result.cut, "summary"):
        out["cut"] = result.cut.summary()
    out = _finite(out)
    out["run"] = {
        "psk_verify_version": __version__,
        "python": sys.version.split()[0],
        "timings_s": {k: round(v, 3) for k, v in result.timings.items()},
        "note": "this field alone varies between identical runs",
    }
    return out


def _prepare_out(out_dir: Path, force: bool) -> None:
    if out_dir.exists():
        if not out_dir.is_dir():
            raise InputError(str(out_dir), None, "--out exists and is not a folder")
        entries = list(out_dir.iterdir())
        if entries and not (out_dir / MARKER).exists() and not force:
            raise InputError(str(out_dir), None, "--out is a non-empty folder that holds no psk_verify result; refusing to overwrite it (use --force)")


def write_outputs(
    result: Result,
    out_dir: str | Path,
    *,
    force: bool = False,
    formats: tuple[str, ...] = ("json", "csv", "html"),
    extra_writers: dict[str, Callable[[Path], None]] | None = None,
) -> Path:
    """Write the outputs into a temporary folder beside ``out_dir``, then swap it in."""
    out_dir = Path(out_dir)
    _prepare_out(out_dir, force)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-", dir=out_dir.parent))
    try:
        (tmp / MARKER).write_text("psk_verify result folder\n")
        if "csv" in formats:
            with open(tmp / "program.csv", "w", newline="\n") as f:
                write_program_csv(result, f)
        if "json" in formats:
            text = json.dumps(summary(result), indent=2, sort_keys=False) + "\n"
            (tmp / "summary.json").write_text(text)
        if "html" in formats:
            from .report import write_report

            write_report(result, tmp / "report.html")
        for name, writer in (extra_writers or {}).items():
            writer(tmp / name)
        _swap_in(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out_dir


def _swap_in(tmp: Path, out_dir: Path) -> None:
    """Replace out_dir by tmp: rename the old one aside, rename tmp in, delete the old."""
    old = None
    if out_dir.exists():
        old = out_dir.parent / f".{out_dir.name}.old-{os.getpid()}"
        os.replace(out_dir, old)
    os.replace(tmp, out_dir)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
