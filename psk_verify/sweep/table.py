"""The sweep's table: one row per variant, its columns, and sweep.csv / sweep.parquet.

Columns, in order: ``variant``; one column per swept key, named by its dotted path;
``verdict`` (``pass``, ``fail``, or ``error`` for a variant that could not run),
``exit_status`` (what ``psk-verify run`` would return for it: 0, 1, 2 bad input),
``steps``, ``failed_steps``; ``n_<kind>`` for every reason kind (:func:`reason_kinds`:
the steps failing any code of that family, e.g. ``n_leg_leg``, ``n_stroke``; for the
part-level codes ``excess``, ``scallop``, ``no_contact``, 1 when the part fails it);
the worst margins and the cut's numbers (:data:`METRICS`, read from the variant's
summary.json digest); ``time_s`` (the variant's wall time in its worker: the only
column that varies between identical runs); ``error`` (the refusal line, empty
otherwise). A value that does not apply (no scene, no cut, a refused variant) is
empty in sweep.csv and null in sweep.parquet.
"""
from __future__ import annotations

import csv
import io
import json
import math
from typing import Any

from .. import reasons

__all__ = ["reason_kinds", "METRICS", "row_from_summary", "columns", "write_csv", "write_parquet", "csv_text",
           "LEAD_COLUMNS", "COUNT_COLUMNS", "complete_rows"]

LEAD_COLUMNS = ("verdict", "exit_status", "steps", "failed_steps")
COUNT_COLUMNS = ("exit_status", "steps", "failed_steps")

METRICS: dict[str, tuple[str, ...]] = {
    "worst_stroke_margin_mm": ("worst", "stroke_margin_mm", "value"),
    "worst_base_cone_deg": ("worst", "base_cone_deg", "value"),
    "worst_platform_cone_deg": ("worst", "platform_cone_deg", "value"),
    "worst_leg_clearance_capsule_mm": ("worst", "leg_clearance_capsule_mm", "value"),
    "worst_leg_leg_mm": ("scene", "leg_leg_min", "value"),
    "worst_clearance_mm": ("scene", "min_clearance", "value"),
    "worst_rcond": ("worst", "rcond", "value"),
    "worst_travel_margin_mm": ("worst", "travel_margin_mm", "value"),
    "cut_max_gouge_mm": ("cut", "max_gouge_mm"),
    "cut_max_excess_mm": ("cut", "max_excess_mm"),
    "cut_scallop_max_mm": ("cut", "scallop_max_mm"),
    "cut_removed_volume_mm3": ("cut", "removed_volume_mm3"),
    "cut_methods_agree": ("cut", "methods_agree"),
}
"""Column -> its path in summary.json: ``worst_*`` the smallest margin (stroke, capsule
leg clearance, travel, rcond) or largest cone angle over the program; ``worst_leg_leg_mm``
and ``worst_clearance_mm`` the scene's real-shape leg-leg and body clearances (empty
without the scene); ``cut_*`` the cut's (empty without the cut)."""


def reason_kinds(extra: set[str] | frozenset[str] = frozenset()) -> tuple[str, ...]:
    """Every reason family :mod:`psk_verify.reasons` defines, in a fixed order (the
    kinematic codes' order, the pair families, ``gouge``, the part-level codes, then
    any other family the stages name), then ``extra`` families found in results
    (a stage's new code gets its column without a change here), sorted."""
    out: list[str] = []
    for code in (*reasons.KINEMATIC_CODES, *reasons.PAIR_FAMILIES, *reasons.CUT_STEP_CODES,
                 *reasons.PART_LEVEL_CODES, *reasons.FAMILY_STAGE):
        f = reasons.family(code)
        if f not in out:
            out.append(f)
    return tuple(out) + tuple(sorted(set(extra) - set(out)))


def _get(d: Any, path: tuple[str, ...]) -> Any:
    for p in path:
        if not isinstance(d, dict) or p not in d:
            return None
        d = d[p]
    return d


def row_from_summary(s: dict) -> dict[str, Any]:
    """A variant's numbers from its summary.json content (:func:`psk_verify.report.summary.summary`):
    ``verdict``, ``exit_status``, ``steps``, ``failed_steps``, ``n_<kind>`` (only the kinds that
    occurred; the table fills the others with 0) and :data:`METRICS`."""
    row: dict[str, Any] = {
        "verdict": s["verdict"],
        "exit_status": 0 if s["verdict"] == "pass" else 1,
        "steps": s["steps"],
        "failed_steps": s["failed_steps"],
    }
    part = set(reasons.PART_LEVEL_CODES)
    for kind, k in (s.get("failures_by_kind") or {}).items():
        row[f"n_{kind}"] = int(k)
    for code, k in (s.get("failures") or {}).items():
        if code in part:
            row[f"n_{code}"] = int(k)
    for col, path in METRICS.items():
        row[col] = _get(s, path)
    return row


def columns(keys: tuple[str, ...], rows: list[dict]) -> tuple[str, ...]:
    """The table's columns for these swept keys and rows (see the module docstring)."""
    found = {c[2:] for r in rows for c in r if c.startswith("n_")}
    kinds = reason_kinds(found)
    return ("variant", *keys, *LEAD_COLUMNS, *(f"n_{k}" for k in kinds), *METRICS, "time_s", "error")


def complete_rows(rows: list[dict], cols: tuple[str, ...]) -> list[dict]:
    """Rows with every column: a variant that ran has 0 for a kind that did not occur;
    a refused one has no counts (None)."""
    out = []
    for r in rows:
        ran = r.get("verdict") in ("pass", "fail")
        full = {}
        for c in cols:
            v = r.get(c)
            if v is None and ran and c.startswith("n_"):
                v = 0
            full[c] = v
        out.append(full)
    return out


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if math.isfinite(v) else ""
    if isinstance(v, (list, dict)):
        return json.dumps(v, separators=(",", ":"))
    return str(v)


def csv_text(rows: list[dict], cols: tuple[str, ...]) -> str:
    """sweep.csv's text: a header of ``cols``, one line per row (floats in their shortest
    exact form, empty where a value does not apply, lists as JSON)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in complete_rows(rows, cols):
        w.writerow([_cell(r[c]) for c in cols])
    return buf.getvalue()


def write_csv(path, rows: list[dict], cols: tuple[str, ...]) -> None:
    with open(path, "w", newline="") as f:
        f.write(csv_text(rows, cols))


def _arrow_type(values: list, pa):
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return pa.bool_(), values
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return pa.int64(), values
    if present and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return pa.float64(), [None if v is None else float(v) for v in values]
    return pa.string(), [None if v is None else (v if isinstance(v, str) else _cell(v)) for v in values]


def write_parquet(path, rows: list[dict], cols: tuple[str, ...]) -> None:
    """sweep.parquet: the same table, typed (int64 counts, float64 numbers, bool, strings;
    a swept value that is an array as its JSON text), nulls where sweep.csv is empty."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    full = complete_rows(rows, cols)
    arrays, fields = [], []
    for c in cols:
        typ, vals = _arrow_type([r[c] for r in full], pa)
        if c in ("variant", "verdict", "error"):
            typ, vals = pa.string(), [None if v is None else str(v) for v in vals]
        elif c.startswith("n_") or c in COUNT_COLUMNS:
            typ = pa.int64()
        elif c == "cut_methods_agree":
            typ = pa.bool_()
        elif c == "time_s" or c in METRICS:
            typ, vals = pa.float64(), [None if v is None else float(v) for v in vals]
        arrays.append(pa.array(vals, type=typ))
        fields.append(pa.field(c, typ))
    pq.write_table(pa.Table.from_arrays(arrays, schema=pa.schema(fields)), path)
