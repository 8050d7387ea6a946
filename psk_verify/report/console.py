"""The console summary of a run: a few plain-text tables on stdout (``psk-verify run``
without ``--quiet``): the verdict, the worst margins, the failures by kind, the cut's
numbers with their bounds, and the outputs written.

Built from :func:`psk_verify.report.summary.summary`, the digest summary.json holds, so
the console and the files never disagree.
"""
from __future__ import annotations

import sys
from pathlib import Path

__all__ = ["console_summary", "cut_lines", "table", "dash", "vec", "PART_LEVEL_CODES"]


def table(headers: list[str], rows: list[list[str]], right: set[int] = frozenset()) -> list[str]:
    """A plain-text table: columns padded to their widest cell, ``right`` right-aligned."""
    cells = [headers] + rows
    widths = [max(len(r[c]) for r in cells) for c in range(len(headers))]

    def line(r):
        return "  ".join(v.rjust(w) if c in right else v.ljust(w) for c, (v, w) in enumerate(zip(r, widths))).rstrip()

    return [line(headers), "  ".join("-" * w for w in widths)] + [line(r) for r in rows]


def console_summary(result, out: Path, written: list[str] | None = None) -> str:
    """The run in a few plain-text tables: verdict, worst margins, failures by kind;
    last the outputs, exactly those written (``written``, default: as the marker in
    ``out`` lists them)."""
    from ..reasons import PART_LEVEL_CODES

    from ..io.outfolder import written_outputs
    from .summary import summary, verdict_scope

    s = summary(result)
    scope = verdict_scope(s["checks_run"])
    lines = [
        f"{s['case']}: {s['verdict'].upper()}" + (f" {dash()} {scope}" if scope else ""),
        f"  {s['steps']} steps, {s['failed_steps']} failed; planner {s['planner']}, interpolation {s['interpolation']}; "
        f"table {s['table']['moves']} move(s), offsets {vec(s['table']['offset_min'])} .. {vec(s['table']['offset_max'])} mm",
    ]
    if s["first_failure"]:
        ff = s["first_failure"]
        lines.append(f"  first failure: step {ff['step']}: {';'.join(ff['reasons'])}")
    dev = s.get("interpolation_deviation")
    if dev and s["interpolation"] == "rpy":  # what choosing LinuxCNC's model changed
        lines.append(f"  rpy (LinuxCNC's linear A, B, C) against slerp: up to {dev['max_angle_arcsec']:.1f} arcsec "
                     f"(move into step {dev['max_angle_step']}), platform joints up to {dev['max_platform_joint_mm']:.4f} mm")
    w = s.get("worst", {})
    if w:
        def row(name, rec, unit, limit, where, fmt="{:.3f}"):
            return [name, fmt.format(rec["value"]) + (" " + unit if unit else ""), limit, str(rec["step"]), where]

        rows = [
            row("stroke margin", w["stroke_margin_mm"], "mm", ">= 0", f"leg {w['stroke_margin_mm']['leg']}"),
            row("base joint angle", w["base_cone_deg"], "deg", f"<= {w['base_cone_deg']['limit']:g}", f"leg {w['base_cone_deg']['leg']}"),
            row("platform joint angle", w["platform_cone_deg"], "deg", f"<= {w['platform_cone_deg']['limit']:g}", f"leg {w['platform_cone_deg']['leg']}"),
            row("leg clearance (capsule)", w["leg_clearance_capsule_mm"], "mm", "> 0", f"legs {w['leg_clearance_capsule_mm']['pair']}"),
            row("table travel margin", w["travel_margin_mm"], "mm", "> 0", ""),
            row("Jacobian rcond", w["rcond"], "", f">= {w['rcond']['limit']:g}", "", fmt="{:.3g}"),
        ]
        sc = s.get("scene") or {}
        mc = sc.get("min_clearance") if isinstance(sc, dict) else None
        if isinstance(mc, dict) and isinstance(mc.get("value"), (int, float)) and "step" in mc:
            rows.append(row("min clearance (scene)", sc["min_clearance"], "mm", "> 0", str(sc["min_clearance"].get("pair", ""))))
        lm = sc.get("leg_leg_min") if isinstance(sc, dict) else None
        if isinstance(lm, dict) and isinstance(lm.get("value"), (int, float)):
            rows.append(row("leg clearance (real)", lm, "mm", "> 0", f"legs {lm.get('pair', '')}"))
        lines.append("")
        lines += ["  " + x for x in table(["worst", "value", "limit", "step", "where"], rows, right={1, 3})]
    failures = dict(s["failures_by_kind"])
    for k, v in s["failures"].items():
        if k in PART_LEVEL_CODES:
            failures[k] = v
    if failures:
        lines.append("")
        lines += ["  " + x for x in table(["failure", "steps"], [[k, str(v)] for k, v in failures.items()], right={1})]
    cut = s.get("cut") or {}
    if cut:
        lines += cut_lines(cut)
    eq = s["eq34"]
    lines.append("")
    lines.append(f"  eq 34 (as printed) fails on {eq['literal_fail_steps']} step(s); the true distance on those pairs on {eq['true_fail_steps_same_pairs']} (reported, never decides)")
    for n in s["notes"]:
        lines.append(f"  note: {n}")
    lines.append(f"  outputs: {out}/ ({', '.join(written_outputs(out) if written is None else written)})")
    if s["verdict"] != "pass":  # a failing run ends with what to change (issue 15)
        from .explain import what_to_change

        lines += what_to_change(s)
    return "\n".join(lines) + "\n"


def dash() -> str:
    """An em dash where stdout can encode it (a C-locale terminal may not), else a hyphen."""
    try:
        "\u2014".encode(getattr(sys.stdout, "encoding", None) or "ascii")
        return "\u2014"
    except (UnicodeEncodeError, LookupError):
        return "-"


def __getattr__(name: str):
    """``PART_LEVEL_CODES`` as before; it lives in :mod:`psk_verify.reasons`, imported on
    demand so that the CLI (which imports this module) starts without numpy."""
    if name == "PART_LEVEL_CODES":
        from ..reasons import PART_LEVEL_CODES

        return PART_LEVEL_CODES
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def cut_lines(cut: dict) -> list[str]:
    """The console's cut table: the headline numbers with their bounds, each method's reading, and
    whether the two methods agree within their stated errors (issue 17)."""
    def num(k):
        v = cut.get(k)
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None

    meth = cut.get("methods") or {}
    man, zm = meth.get("manifold") or {}, meth.get("zmap") or {}

    def reading(d, k):
        v = d.get(k)
        return f"{v:.4f}" if isinstance(v, (int, float)) else ""

    rows = []
    g = num("max_gouge_mm")
    if g is not None:
        ge = num("max_gouge_error_mm") or 0.0
        rows.append(["max gouge", f"{g:.4f}", f"upper bound (truth >= {max(0.0, g - ge):.4f})",
                     reading(man, "max_gouge_mm"), reading(zm, "max_gouge_mm")])
    sc = num("scallop_max_mm")
    if sc is not None:
        se = num("scallop_error_mm")
        rows.append(["max excess / scallop", f"{sc:.4f}", f"upper bound (truth >= {max(0.0, sc - se):.4f})" if se is not None else "",
                     reading(man, "max_excess_mm"), reading(zm, "max_excess_mm")])
    if not rows:
        return []
    out = [""] + ["  " + x for x in table(["cut", "mm", "bound", "manifold", "z-map"], rows, right={1, 3, 4})]
    if isinstance(cut.get("methods_agree"), bool):
        a, b = num("agreement_mm"), num("agreement_bound_mm")
        diff = f" (differ by {a:.4f} mm, allowed {b:.4f})" if a is not None and b is not None else ""
        frac = (cut.get("compared_region") or {}).get("fraction")
        where = f" where the design slope is within 60 deg ({100 * frac:.0f} % of the region)" if isinstance(frac, (int, float)) else ""
        verdict = "agree" if cut["methods_agree"] else "DISAGREE"
        out.append(f"  cut methods {verdict}{diff}{where}")
    return out


def vec(v) -> str:
    return "(" + ", ".join(f"{x:g}" for x in v) + ")"
