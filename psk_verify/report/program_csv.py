"""program_csv: split from outputs.py (issue 12). TODO: say what this module is and why."""
from __future__ import annotations
import io
import math
import numpy as np
from ..kinematics.constraints import closest_pair
from ..vocabulary import EQ34_PAIRS, LEG_PAIR_NAMES, LEG_PAIRS
from ..result import LENGTH_DECIMALS, Result

__all__ = ['program_header', 'write_program_csv']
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
# with a feed (issue 14): the move into the step's feed (mm/min), the cumulative time (s) and the
# largest feed the [machine.limits] allow on that move (empty: step 0, or no limit set or binding)
DYNAMICS_COLUMNS = ["feed_mm_min", "time_s", "feed_limit_mm_min"]
# with [accuracy] (issue 16): worst-case tool error along x, y, z and the surface normal (mm)
ACCURACY_COLUMNS = ["error_x_mm", "error_y_mm", "error_z_mm", "error_n_mm"]


def fixed_decimals(x: float, nd: int) -> str:
    if not math.isfinite(x):
        return ""
    s = f"{x:.{nd}f}"
    return "0." + "0" * nd if s.startswith("-") and float(s) == 0.0 else s


def program_header(result: Result) -> list[str]:
    cols = PROGRAM_COLUMNS + EXTRA_COLUMNS
    if result.case.machine.twist != 0.0 or getattr(result, "twist", None) is not None:
        cols.append("twist_deg")  # the constant twist, or the one chosen per step (twist = "optimize")
    if result.scene is not None:
        cols += ["min_clearance", "min_clearance_pair"]
        cols += SCENE_EQ34_COLUMNS  # the true distance beside eq34_h12.. (SPEC 8)
    if getattr(result, "dynamics", None) is not None:
        cols += DYNAMICS_COLUMNS
    if getattr(result, "accuracy", None) is not None:
        cols += ACCURACY_COLUMNS
    if getattr(result.plan, "clear_tries", None) is not None:
        cols.append("clear_offsets_tried")  # collision-aware planner: feasible offsets judged by the scene at the step
    if getattr(result.toolpath, "source_line", None) is not None:
        cols.append("source_line")  # issue 13: the input file's 1-based line (a raster has none: no column)
    return cols


def _column(values: np.ndarray, nd: int, blank: np.ndarray | None = None) -> list[str]:
    """``values`` as fixed-decimal strings (``fixed_decimals``'s format, vectorized): empty where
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


CSV_CHUNK = 8192
"""Rows formatted and written at a time. A row costs ~3.2 KB while its block is held (its
~45 fields as Python strings, then the joined line), so a block of 8,192 rows holds ~26 MB
whatever N is (32,768 held ~100 MB; docs/decisions.md, outmem). The rows are the same at
any block size (a test writes 1, 7, 1000 and unblocked)."""


def write_program_csv(result: Result, stream: io.TextIOBase, *, block: int | None = None) -> None:
    """The control program (the paper's Fig. 11), one row per step (SPEC 8).

    Formatted a column at a time in blocks of ``block`` rows (default :data:`CSV_CHUNK`),
    each block written to ``stream`` before the next is formatted, so the memory held is
    one block's, not N rows': a Python loop per field is far too slow for 10^6 steps
    (docs/decisions.md). Every field of a row depends on that row's step alone, so the
    bytes do not depend on ``block``. Floats are fixed-decimal, an unknown or inapplicable
    value is an empty field, never ``nan``.
    """
    cols = program_header(result)
    stream.write(",".join(cols) + "\n")
    lc = result.legs
    pair_names = np.array(LEG_PAIR_NAMES)
    twist = result.case.machine.twist
    scene = result.scene
    codes = result.reasons.codes
    n = result.steps
    size = max(1, int(CSV_CHUNK if block is None else block))
    for a in range(0, n, size):
        sl = slice(a, min(a + size, n))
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
        if getattr(result, "twist", None) is not None:
            columns.append(_column(np.degrees(result.twist[sl]), 6))
        elif twist != 0.0:
            columns.append([fixed_decimals(math.degrees(twist), 6)] * m)
        if scene is not None:
            columns.append(_column(np.asarray(scene.min_clearance[sl], float), 6))
            columns.append([str(x) for x in list(scene.min_pair[sl])])
            ll = np.asarray(scene.leg_leg[sl], float)
            columns += [_column(ll[:, LEG_PAIRS.index(p)], 6) for p in EQ34_PAIRS]
        dyn = getattr(result, "dynamics", None)
        if dyn is not None:
            columns += [_column(dyn.feed[sl], 6), _column(dyn.time[sl], 9), _column(dyn.feed_limit[sl], 6)]
        acc = getattr(result, "accuracy", None)
        if acc is not None:
            columns += [_column(acc.xyz[sl, c], 9, unreach) for c in range(3)] + [_column(acc.n[sl], 9, unreach)]
        if getattr(result.plan, "clear_tries", None) is not None:
            columns.append(list(map(str, np.asarray(result.plan.clear_tries[sl]).astype(np.int64).tolist())))
        src = getattr(result.toolpath, "source_line", None)
        if src is not None:
            columns.append(list(map(str, np.asarray(src[sl]).tolist())))
        stream.write("\n".join(map(",".join, zip(*columns))) + "\n")
