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

import contextlib
import errno
import io
import json
import math
import os
import re
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .. import __version__
from ..kinematics.constraints import EQ34_PAIRS, LEG_PAIRS, closest_pair
from ..errors import InputError, OutputError
from ..verify import ALL_CHECKS, LENGTH_DECIMALS, Result

__all__ = ["program_header", "write_program_csv", "summary", "write_outputs", "check_out_dir", "input_files",
           "output_names", "written_outputs", "check_out_file", "MARKER", "OUTPUT_FILES",
           "RUNTIME_DEPENDENCIES", "dependency_versions", "verdict_scope"]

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
# with the scene: real-shape leg-leg distance (mm, surface to surface) on eq 34's pairs,
# the per-step data behind summary.json's scene.eq34_vs_true digest
SCENE_EQ34_COLUMNS = ["leg_leg_12", "leg_leg_34", "leg_leg_56"]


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
        cols += SCENE_EQ34_COLUMNS  # the true distance beside eq34_h12.. (SPEC 8)
    return cols


def _nanmax(values) -> float:
    """Largest finite value (0.0 when there is none): NaN marks a value not computed."""
    v = np.asarray(values if values is not None else [], float)
    v = v[np.isfinite(v)]
    return float(v.max()) if v.size else 0.0


def _column(values: np.ndarray, nd: int, blank: np.ndarray | None = None) -> list[str]:
    """``values`` as fixed-decimal strings (``_fmt``'s format, vectorized): empty where
    not finite or ``blank``, never ``-0.000``."""
    v = np.asarray(values, float)
    out = list(map(f"%.{nd}f".__mod__, v.tolist()))
    bad = ~np.isfinite(v)
    if blank is not None:
        bad |= blank
    for i in np.flatnonzero(bad).tolist():
        out[i] = ""
    neg_zero = "-0." + "0" * nd if nd else "-0"
    for i in np.flatnonzero(np.signbit(v) & (v > -(10.0**-nd))).tolist():
        if out[i] == neg_zero:
            out[i] = neg_zero[1:]
    return out


def _reason_column(codes: tuple[str, ...], flags: np.ndarray) -> list[str]:
    """The ``;``-joined codes of each row (one join per distinct pattern)."""
    n = flags.shape[0]
    out = [""] * n
    failing = np.flatnonzero(flags.any(axis=1))
    if failing.size:
        packed = np.packbits(flags[failing], axis=1)
        patterns, inverse = np.unique(packed, axis=0, return_inverse=True)
        texts = [";".join(codes[c] for c in np.flatnonzero(np.unpackbits(p)[: len(codes)])) for p in patterns]
        for i, k in zip(failing.tolist(), np.asarray(inverse).ravel().tolist()):
            out[i] = texts[k]
    return out


CSV_CHUNK = 32768  # rows formatted at a time: memory stays bounded for any N


def write_program_csv(result: Result, stream: io.TextIOBase) -> None:
    """The control program (the paper's Fig. 11), one row per step (SPEC 8).

    Formatted a column at a time in chunks of :data:`CSV_CHUNK` rows (a Python loop
    per field took ~150 s for 10^6 steps). Floats are fixed-decimal, an unknown or
    inapplicable value is an empty field, never ``nan``.
    """
    cols = program_header(result)
    stream.write(",".join(cols) + "\n")
    lc = result.legs
    pair_names = np.array([f"{j + 1}-{k + 1}" for j, k in LEG_PAIRS])
    twist = result.case.machine.twist
    scene = result.scene
    codes = result.reasons.codes
    for a in range(0, result.steps, CSV_CHUNK):
        sl = slice(a, min(a + CSV_CHUNK, result.steps))
        m = sl.stop - sl.start
        unreach = ~np.asarray(result.poses.reachable[sl], bool)
        columns: list[list[str]] = [list(map(str, range(sl.start, sl.stop)))]
        cl, t, off, L = result.cl_machine[sl], result.axis[sl], result.plan.offsets[sl], result.program_lengths[sl]
        columns += [_column(cl[:, c], 9) for c in range(3)]
        columns += [_column(t[:, c], 12) for c in range(3)]
        columns += [_column(off[:, c], 9) for c in range(3)]
        columns += [_column(L[:, c], LENGTH_DECIMALS, unreach) for c in range(6)]
        columns.append(np.where(result.ok[sl], "1", "0").tolist())
        columns.append(_reason_column(codes, result.reasons.flags[sl]))
        columns.append(list(map(str, np.asarray(result.plan.case[sl]).astype(np.int64).tolist())))
        cap = lc.capsule_clearance[sl]
        eq = lc.eq34_signed[sl]
        columns.append(_column(lc.stroke_margin[sl].min(axis=1), 6, unreach))
        columns.append(_column(np.degrees(lc.base_angle[sl].max(axis=1)), 6, unreach))
        columns.append(_column(np.degrees(lc.platform_angle[sl].max(axis=1)), 6, unreach))
        columns.append(_column(cap.min(axis=1), 6, unreach))
        columns.append(np.where(unreach, "", pair_names[closest_pair(cap)]).tolist())
        columns += [_column(eq[:, c], 6, unreach) for c in range(3)]
        columns.append(np.where(unreach, "", np.where(lc.eq34_ok[sl].all(axis=1), "1", "0")).tolist())
        columns.append(_column(result.rcond[sl], 9, unreach))
        columns.append(_column(result.fk_position_error[sl], 12, unreach))
        if twist != 0.0:
            columns.append([_fmt(math.degrees(twist), 6)] * m)
        if scene is not None:
            columns.append(_column(np.asarray(scene.min_clearance[sl], float), 6))
            columns.append([str(x) for x in list(scene.min_pair[sl])])
            ll = np.asarray(scene.leg_leg[sl], float)
            columns += [_column(ll[:, LEG_PAIRS.index(p)], 6) for p in EQ34_PAIRS]
        stream.write("\n".join(map(",".join, zip(*columns))) + "\n")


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


_MARKER_TITLE = "psk_verify result folder"
_DEFAULT_OURS = frozenset({"program.csv", "summary.json", "report.html"})
OUTPUT_FILES = {"json": "summary.json", "csv": "program.csv", "html": "report.html", "stl": "machined.stl"}
"""The file each ``--format`` writes (``stl`` only when the cut ran)."""
ALL_FORMATS = tuple(OUTPUT_FILES)
NAME_MAX = 255
"""Longest file name in bytes when the file system does not say (``pathconf``)."""
_TMP_EXTRA = len(".") + len(".tmp-") + 7 + len("-") + 8
"""Bytes the temporary folder's name ``.DIR.tmp-<pid>-<8 chars>`` adds to DIR's name
(a Linux pid has at most 7 digits); DIR's own name may be at most ``NAME_MAX`` minus this."""
PATH_MAX = 4096


def output_names(formats: tuple[str, ...] = ALL_FORMATS, cut: bool = True) -> list[str]:
    """The files a run with these ``--format`` values writes (``machined.stl`` only after a cut)."""
    return [OUTPUT_FILES[f] for f in ALL_FORMATS if f in formats and (f != "stl" or cut)]


def written_outputs(out_dir: str | Path) -> list[str]:
    """The files psk_verify wrote in ``out_dir``, as its marker lists them, in format order."""
    names = _ours(Path(out_dir)) or frozenset()
    order = {n: k for k, n in enumerate(OUTPUT_FILES.values())}
    return sorted(names, key=lambda n: (order.get(n, len(order)), n))


def input_files(case, toolpath: str | Path | None = None) -> tuple[Path, ...]:
    """Every file a run of ``case`` reads: the case file, its CL file (or ``toolpath``),
    and each string in the case that names an existing file the way a mesh key is
    resolved (relative to the case, or a shipped mesh). ``--out`` never replaces one."""
    from ..io.meshes import resolve_mesh_path

    found = [Path(case.path)]
    for p in (toolpath, getattr(case, "toolpath_file", None)):
        if p:
            found.append(Path(p))

    def walk(v) -> None:
        if isinstance(v, dict):
            for x in v.values():
                walk(x)
        elif isinstance(v, list):
            for x in v:
                walk(x)
        elif isinstance(v, str) and v and "\x00" not in v and len(v) < PATH_MAX:
            try:
                q = resolve_mesh_path(v, Path(case.path).parent)
            except (OSError, RuntimeError, ValueError):  # ~nosuchuser, bad names: not a file
                q = None
            if q is not None:
                found.append(q)

    doc = getattr(case, "document", None)
    if doc is not None:
        walk(doc.data)
    out = []
    for p in found:
        try:
            if os.path.isfile(p):
                out.append(p)
        except (OSError, ValueError):
            pass
    return tuple(out)


def _marker_text(names: list[str]) -> str:
    """The marker: a title line, then the name of every entry psk_verify wrote."""
    return "\n".join([_MARKER_TITLE, *sorted(names)]) + "\n"


def _ours(out_dir: Path) -> frozenset[str] | None:
    """Names psk_verify wrote in ``out_dir`` (from its marker), or None without a marker."""
    try:
        with open(out_dir / MARKER, "rb") as fh:
            lines = fh.read(1 << 20).decode("utf-8", errors="replace").splitlines()
    except OSError:  # absent, a folder, unreadable: no marker
        return None
    if not lines or lines[0].strip() != _MARKER_TITLE:
        return None
    names = frozenset(n for n in lines[1:] if n and "/" not in n and n not in (".", "..", MARKER))
    return names or _DEFAULT_OURS


def check_out_dir(out_dir: str | Path, force: bool = False, *, names: list[str] | None = None,
                  inputs: tuple[Path, ...] = ()) -> None:
    """Raise :class:`InputError` now if ``write_outputs`` would refuse ``out_dir``
    (the CLI calls it before the run, so that a bad ``--out`` costs no time).
    ``names``: the files the run will write (default: all formats); ``inputs``: the
    files it reads (:func:`input_files`), which are never replaced."""
    _prepare_out(Path(os.path.abspath(out_dir)), force, output_names() if names is None else names, inputs)


def _nearest_existing(p: Path) -> Path:
    while not os.path.lexists(p) and p.parent != p:
        p = p.parent
    return p


def _name_max(folder: Path) -> int:
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (OSError, ValueError):
        return NAME_MAX


def _inside(path: str, folder: str) -> bool:
    return path == folder or path.startswith(folder.rstrip(os.sep) + os.sep)


def _cannot_write(folder: Path) -> str | None:
    """Why no file can be created in ``folder`` (None when one can)."""
    if os.access(folder, os.W_OK | os.X_OK):  # access(2) reports EROFS even for root
        return None
    try:
        if os.statvfs(folder).f_flag & os.ST_RDONLY:
            return "read-only file system"
    except OSError:
        pass
    return "permission denied"


def _prepare_out(out_dir: Path, force: bool, names: list[str] | tuple[str, ...] = tuple(_DEFAULT_OURS),
                 inputs: tuple[Path, ...] = ()) -> str:
    """Check ``--out`` and choose how to write: ``"swap"`` (the whole folder is ours or
    new) or ``"merge"`` (``--force`` on a folder holding files psk_verify did not
    write: our files are replaced one by one, nothing else is touched).

    Refused (InputError, exit 2), all before any work: a NUL byte; the root; a name
    too long for the file system once the temporary folder's suffix is added; the
    working folder or one holding it (replacing it would leave the shell in a
    deleted folder); a symbolic link or non-folder; a path below a regular file; a
    place where no file can be created (read-only, no permission); a mount point
    (it cannot be renamed); foreign files unless ``force``; under ``force``, a
    foreign entry bearing the name of an output (only files psk_verify wrote, as its
    marker lists them, are ever replaced); an input file that an output would replace."""
    text = str(out_dir)
    if "\x00" in text:
        raise InputError("--out", None, "the folder name contains a NUL byte")
    if not out_dir.name or out_dir.name in (".", ".."):
        raise InputError(text, None, "--out must name a folder (not the file-system root)")
    anc = _nearest_existing(out_dir)
    limit = _name_max(anc if anc.is_dir() else anc.parent)
    for part in out_dir.parts[1:]:
        if len(os.fsencode(part)) > limit:
            raise InputError(text[:80] + "...", None, f"--out has a name of {len(os.fsencode(part))} bytes; the file system allows {limit}")
    n = len(os.fsencode(out_dir.name))
    if n + _TMP_EXTRA > limit:
        raise InputError(text[:80] + "...", None, f"--out's name is {n} bytes; at most {limit - _TMP_EXTRA} (the file system allows {limit}, and the result is first written beside it into .NAME.tmp-<pid>-<8 chars>)")
    if len(os.fsencode(text)) + _TMP_EXTRA + 64 >= PATH_MAX:
        raise InputError(text[:80] + "...", None, f"--out is a path of {len(os.fsencode(text))} bytes; at most {PATH_MAX - _TMP_EXTRA - 65}")
    real = os.path.realpath(out_dir)
    try:
        cwd = os.getcwd()
    except OSError:
        cwd = None
    if cwd is not None and _inside(cwd, real):
        raise InputError(text, None, "--out is the working folder (or holds it); the result replaces its folder as a whole, so name a folder inside it (e.g. --out result)")
    if out_dir.is_symlink() or (out_dir.exists() and not out_dir.is_dir()):
        raise InputError(text, None, "--out exists and is not a folder (or is a symbolic link)")
    if not anc.is_dir():
        raise InputError(text, None, f"--out lies below {anc}, which is not a folder")
    where = out_dir.parent if out_dir.parent.is_dir() else anc
    why = _cannot_write(where)
    if why is None and out_dir.is_dir():
        why = _cannot_write(out_dir)
        where = out_dir
    if why:
        raise OutputError(text, None, f"cannot create files in {where} ({why})")
    if out_dir.is_dir() and os.path.ismount(out_dir):
        raise InputError(text, None, "--out is a mount point, which cannot be replaced as a whole; name a folder inside it")
    try:
        entries = {e.name for e in os.scandir(out_dir)} if out_dir.exists() else set()
    except OSError as exc:
        raise _output_error(out_dir, "reading the folder", exc) from None
    ours = _ours(out_dir)
    owned = (ours | {MARKER}) if ours is not None else frozenset()
    foreign = sorted(entries - owned)
    mode = "merge" if foreign else "swap"
    replaced = set(names) | set(ours or ()) | {MARKER}
    for p in inputs:
        rp = os.path.realpath(p)
        if (mode == "swap" and _inside(rp, real)) or any(_inside(rp, os.path.join(real, x)) for x in replaced):
            raise InputError(str(p), None, f"is an input of this run and an output in {out_dir} would replace it; an input file is never an output (choose another --out)")
    if mode == "swap":
        return mode
    shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
    if not force:
        if ours is None:
            raise InputError(text, None, f"--out is a non-empty folder that holds no psk_verify result ({shown}); refusing to overwrite it (use --force to write the outputs into it and leave the other files alone)")
        raise InputError(text, None, f"--out holds files psk_verify did not write ({shown}); refusing to replace the folder (move them, or use --force to replace only psk_verify's files)")
    clash = sorted(set(foreign) & (set(names) | {MARKER}))
    if clash:
        raise InputError(text, None, f"--out holds {', '.join(clash)}, which psk_verify did not write (its marker {MARKER} does not list it); --force replaces only psk_verify's own files: move it or choose another --out")
    return mode


def check_out_file(path: str | Path, *, inputs: tuple[Path, ...] = ()) -> None:
    """Raise :class:`InputError` now if one output file (``scene --out``) cannot be
    written there: a NUL byte, a name too long for its temporary sibling, a folder in
    its place, a path below a regular file, a place where no file can be created, or
    an input of the run. Missing parent folders are fine (they are created)."""
    text = str(path)
    if "\x00" in text:
        raise InputError("--out", None, "the file name contains a NUL byte")
    p = Path(os.path.abspath(path))
    anc = _nearest_existing(p.parent)
    limit = _name_max(anc if anc.is_dir() else anc.parent)
    n = len(os.fsencode(p.name))
    for part in p.parts[1:-1]:
        if len(os.fsencode(part)) > limit:
            raise InputError(text[:80] + "...", None, f"--out has a folder name of {len(os.fsencode(part))} bytes; the file system allows {limit}")
    if n + _PART_EXTRA > limit:
        raise InputError(text[:80] + "...", None, f"--out's name is {n} bytes; at most {limit - _PART_EXTRA} (the file system allows {limit}, and the file is first written beside it as .NAME.<8 chars>.part)")
    if len(os.fsencode(str(p))) + _PART_EXTRA >= PATH_MAX:
        raise InputError(text[:80] + "...", None, f"--out is a path of {len(os.fsencode(str(p)))} bytes; at most {PATH_MAX - _PART_EXTRA - 1}")
    if p.is_dir():
        raise InputError(text, None, "--out is a folder; expected a file name")
    if not anc.is_dir():
        raise InputError(text, None, f"--out lies below {anc}, which is not a folder")
    why = _cannot_write(anc)
    if why:
        raise OutputError(text, None, f"cannot create files in {anc} ({why})")
    rp = os.path.realpath(p)
    for q in inputs:
        if os.path.realpath(q) == rp:
            raise InputError(str(q), None, "is an input of this run and --out would replace it; an input file is never an output (choose another --out)")


_PART_EXTRA = len(".") + len(".") + 8 + len(".part")
"""Bytes the temporary sibling ``.NAME.<8 chars>.part`` of one output file adds to its name."""


def _output_error(out_dir: Path, what: str, exc: OSError, state: str = "the folder is as it was") -> OutputError:
    reason = exc.strerror or str(exc) or type(exc).__name__
    code = errno.errorcode.get(exc.errno, "") if exc.errno else ""
    return OutputError(str(out_dir), None, f"cannot write the outputs: {what}: {reason}{f' ({code})' if code else ''}; {state}")


def _clean_stale(out_dir: Path) -> None:
    """Tidy what a killed run (SIGKILL, power loss) left beside ``out_dir``: its
    temporary folders (named by this module, their process gone) are removed when
    they hold only what psk_verify wrote; a previous result set aside by the
    two-rename fallback is put back when ``out_dir`` is missing."""
    pat = re.compile(rf"^\.{re.escape(out_dir.name)}\.(tmp|old)-(\d+)-")
    try:
        siblings = list(out_dir.parent.iterdir())
    except OSError:
        return
    for p in siblings:
        m = pat.match(p.name)
        if not m or not p.is_dir() or p.is_symlink() or _alive(int(m.group(2))):
            continue
        try:
            if m.group(1) == "old" and not os.path.lexists(out_dir):
                os.rename(p, out_dir)
                continue
            names = {e.name for e in p.iterdir()}
        except OSError:
            continue
        ours = _ours(p)
        # a valid marker, or killed while writing it (then only outputs can be there)
        owned = (ours | {MARKER}) if ours is not None else {MARKER, *OUTPUT_FILES.values()}
        if names <= owned:
            shutil.rmtree(p, ignore_errors=True)


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _source_path(result) -> str | None:
    tp = getattr(result, "toolpath", None)
    src = getattr(tp, "source", None)
    return str(src) if src else None


def write_outputs(
    result: Result,
    out_dir: str | Path,
    *,
    force: bool = False,
    formats: tuple[str, ...] = ALL_FORMATS,
    extra_writers: dict[str, Callable[[Path], None]] | None = None,
) -> Path:
    """Write the outputs into a temporary folder beside ``out_dir``, then move them in.

    ``out_dir`` ends either as it was or complete, whatever interrupts the run
    (SIGINT, SIGTERM: the CLI turns both into exceptions; the final move is one
    ``rename``/``RENAME_EXCHANGE`` with those signals deferred) or fails (every
    ``OSError`` becomes one :class:`OutputError` saying what failed; the temporary
    folder is removed). Nothing that psk_verify did not write is ever deleted: the
    folder is checked again just before the move (a file saved into it during the
    run), the previous content is removed only as far as its marker lists it (a
    file that appeared after that check is moved back), a folder with foreign files
    is refused, or with ``force`` only psk_verify's files in it are replaced.
    """
    out_dir = Path(os.path.abspath(out_dir))
    names = output_names(formats, result.cut is not None) + list(extra_writers or {})
    inputs = input_files(result.case, _source_path(result))
    mode = _prepare_out(out_dir, force, names, inputs)
    step = "creating its parent folder"
    try:
        if not out_dir.parent.is_dir():
            out_dir.parent.mkdir(parents=True, exist_ok=True)
        _clean_stale(out_dir)
        step = "creating a temporary folder beside it"
        tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-{os.getpid()}-", dir=out_dir.parent))
    except OSError as exc:
        raise _output_error(out_dir, step, exc) from None
    old: Path | None = None  # where the previous content is once the new result is in place
    try:
        try:
            step = "the temporary folder"
            os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes it 0700; a result folder is ordinary
            step = MARKER
            (tmp / MARKER).write_text(_marker_text([]))
            if "csv" in formats:
                step = "program.csv"
                with open(tmp / "program.csv", "w", newline="\n") as f:
                    write_program_csv(result, f)
            if "json" in formats:
                step = "summary.json"
                text = json.dumps(summary(result), indent=2, sort_keys=False) + "\n"
                (tmp / "summary.json").write_text(text)
            if "html" in formats:
                from .html import write_report

                step = "report.html"
                write_report(result, tmp / "report.html")
            if result.cut is not None and "stl" in formats:
                step = "machined.stl"
                result.cut.machined_trimesh().export(tmp / "machined.stl")
            for name, writer in (extra_writers or {}).items():
                step = name
                writer(tmp / name)
            names = [e.name for e in tmp.iterdir() if e.name != MARKER]
            step = MARKER
            (tmp / MARKER).write_text(_marker_text(names))
        except OSError as exc:
            raise _output_error(out_dir, f"writing {step}", exc) from None
        with _deferred_signals():
            try:  # again: files may have been saved into it meanwhile
                mode = _prepare_out(out_dir, force, names, inputs)
            except InputError as exc:
                raise type(exc)(exc.file, exc.where, f"{exc.message}; found just before the final move: this run's result was discarded, the folder is as it was") from None
            if mode == "swap":
                old = _swap_in(tmp, out_dir)
            else:
                _merge_in(tmp, out_dir, names)
    finally:
        with _deferred_signals():
            if old is None:
                _remove_tree(tmp)  # only what this run wrote (or gone, renamed into place)
            else:
                _remove_old(old, out_dir)
    return out_dir


def _remove_tree(p: Path) -> None:
    """Remove a folder that holds only what this run wrote (a second try after a transient error)."""
    for _ in range(2):
        shutil.rmtree(p, ignore_errors=True)
        if not os.path.lexists(p):
            return


def _remove_entry(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p)
    else:
        p.unlink()


def _remove_old(old: Path, out_dir: Path) -> None:
    """Remove the previous result set aside by the final move, but only what its marker
    lists: an entry it does not list (a file saved into DIR after the last check) is
    moved into the new DIR, or, if that name is taken, kept where it is with a warning."""
    ours = _ours(old)
    owned = set(ours) if ours is not None else set()
    for _ in range(2):
        try:
            for e in sorted(os.scandir(old), key=lambda e: e.name == MARKER):  # the marker last
                if e.name in owned or (ours is not None and e.name == MARKER):
                    _remove_entry(old / e.name)
            os.rmdir(old)
            return
        except FileNotFoundError:
            return
        except OSError:
            continue
    kept = []
    try:
        for name in sorted(os.listdir(old)):
            if name in owned or name == MARKER:
                kept.append(name)
            elif not os.path.lexists(out_dir / name):
                os.rename(old / name, out_dir / name)
            else:
                kept.append(name)
        os.rmdir(old)
    except OSError:
        sys.stderr.write(f"psk-verify: warning: {out_dir}: the new result is in place; the previous one could not all be removed, and is kept in {old} ({', '.join(kept[:3]) or 'see there'})\n")


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


_NO_EXCHANGE = {errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EOPNOTSUPP}
"""Errors by which ``renameat2`` says RENAME_EXCHANGE is not supported here (then two renames)."""


def _swap_in(tmp: Path, out_dir: Path) -> Path | None:
    """Put ``tmp`` in place of ``out_dir`` in one step; returns where the old content is
    now (``tmp`` after an exchange), or None when there was no old folder.
    Raises :class:`OutputError` with ``out_dir`` as it was."""
    try:
        if not out_dir.exists():
            os.rename(tmp, out_dir)
            return None
        try:
            _exchange(tmp, out_dir)
            return tmp
        except OSError as exc:
            if exc.errno is not None and exc.errno not in _NO_EXCHANGE:
                raise
    except OSError as exc:
        raise _output_error(out_dir, "moving the result into place", exc) from None
    # no RENAME_EXCHANGE here: rename the old folder aside, then the new one in
    old = out_dir.parent / f".{out_dir.name}.old-{os.getpid()}-{tmp.name[-8:]}"
    try:
        os.rename(out_dir, old)
    except OSError as exc:
        raise _output_error(out_dir, "moving the previous result aside", exc) from None
    try:
        os.rename(tmp, out_dir)
    except BaseException as exc:
        try:
            os.rename(old, out_dir)
        except OSError:
            raise OutputError(str(out_dir), None, f"cannot write the outputs: moving the result into place failed, and so did putting the previous result back: it is in {old}") from None
        if isinstance(exc, OSError):
            raise _output_error(out_dir, "moving the result into place", exc) from None
        raise
    return old


def _merge_in(tmp: Path, out_dir: Path, names: list[str]) -> None:
    """``--force`` into a folder with foreign files: replace psk_verify's entries only.

    Each file is replaced whole (``os.replace``), one after the other; the marker
    first lists both the previous and the new names (so that neither reads as
    foreign if the run stops half-way), and at the end this run's names only, once
    the previous result's files that this run did not write are removed."""
    before = _ours(out_dir) or frozenset()
    state = "psk_verify's files in it are partly replaced (--force into a folder with other files replaces them one by one); the other files are untouched"
    step = MARKER
    try:
        (tmp / MARKER).write_text(_marker_text(sorted(set(names) | set(before))))
        os.replace(tmp / MARKER, out_dir / MARKER)
        for name in sorted(names):
            step = name
            src, dst = tmp / name, out_dir / name
            if dst.is_dir() and not dst.is_symlink():
                shutil.rmtree(dst)  # a folder psk_verify wrote (its name is in the marker)
            os.replace(src, dst)
        for name in sorted(set(before) - set(names)):
            step = name
            if os.path.lexists(out_dir / name):
                _remove_entry(out_dir / name)
        step = MARKER
        (tmp / MARKER).write_text(_marker_text(names))
        os.replace(tmp / MARKER, out_dir / MARKER)
    except OSError as exc:
        raise _output_error(out_dir, f"replacing {step}", exc, state) from None


_RENAME_EXCHANGE = 2


def _exchange(a: Path, b: Path) -> None:
    """Atomically swap two paths (Linux ``renameat2(RENAME_EXCHANGE)``); OSError if unsupported."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    fn = getattr(libc, "renameat2", None)
    if fn is None:
        raise OSError("renameat2 is not available")
    AT_FDCWD = -100
    if fn(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))


@contextlib.contextmanager
def _deferred_signals():
    """Hold SIGINT/SIGTERM/SIGHUP until the block ends, then deliver them (main thread only)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    sigs = [s for s in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)) if s is not None]
    old = {s: signal.getsignal(s) for s in sigs}
    for s in sigs:
        signal.signal(s, lambda signum, frame: got.append(signum))
    try:
        yield
    finally:
        for s in sigs:
            signal.signal(s, old[s])
        for s in got[:1]:
            signal.raise_signal(s)
