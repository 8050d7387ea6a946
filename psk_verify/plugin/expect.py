"""What a case file expects: the ``[expect]`` table, validated, and its comparison with a result.

:data:`EXPECT_KEYS` is the table's vocabulary (documented in ``docs/cases.md``);
:func:`parse_expect` turns a raw table into a frozen :class:`Expectation` or raises
:class:`~psk_verify.errors.InputError` naming ``expect.<key>``; :func:`compare_result`
lists the expectations a verification result misses, each as one readable line.

Failure codes are compared generically, as strings (:func:`code_matches`): a
*pattern* is a code (``stroke:3``), a code family (``stroke`` matches ``stroke:1``
... ``stroke:6`` but not ``strokes``), or a glob (``leg_leg:*-3``). Any check that
adds its codes to the step ``ReasonTable`` or to ``part_failures`` is covered
without changes here. A pattern whose family a later stage produces
(:data:`STAGE_OF_FAMILY`) makes the expectation need that stage
(:meth:`Expectation.stages`), so that a check that cannot run never passes.

Standard library only at load: the pytest plugin imports this module in every
pytest session of an environment where psk_verify is installed.
"""
from __future__ import annotations

import fnmatch
import math
from dataclasses import dataclass
from typing import Any, Iterable

from ..errors import InputError

__all__ = [
    "EXPECT_KEYS",
    "STAGE_OF_FAMILY",
    "STAGES",
    "CUT_LIMITS",
    "CUT_METRIC_NAMES",
    "Expectation",
    "parse_expect",
    "code_matches",
    "compare_result",
    "iter_expect_docs",
]

EXPECT_KEYS: dict[str, str] = {
    "verdict": '"pass" or "fail": the verdict of summary.json',
    "exit_status": "0 (pass), 1 (fail) or 2 (input refused), as psk-verify run would exit",
    "error_contains": "string or list of strings the refusal message must contain (needs exit_status = 2)",
    "must_include": "patterns: each must match at least one failure code that occurred",
    "must_exclude": "patterns: none may match a failure code that occurred",
    "counts": "table pattern = n or [lo, hi]: steps with a matching code (plus matching part-level counts)",
    "steps": "n or [lo, hi]: number of toolpath steps",
    "failed_steps": "n or [lo, hi]: number of failed steps",
    "first_failure_step": "n or [lo, hi]: the first failed step (0-based); a failure must exist",
    "first_failure_includes": "patterns each matching a reason of the first failed step",
    "table_moves": "n or [lo, hi]: number of table moves the planner made",
    "max_gouge_mm": "upper bound of the cut's deepest gouge, mm (needs the cut)",
    "max_excess_mm": "upper bound of the cut's largest excess, mm (needs the cut)",
    "max_scallop_mm": "upper bound of the cut's highest scallop, mm (needs the cut)",
    "requires": 'stages the case needs besides the core: "scene", "cut"',
    "marks": 'pytest marks for the item, e.g. ["slow"]',
    "allow_unknown_keys": "true: keys nobody reads are warnings only (default false: the item fails on them)",
}
"""Every key of ``[expect]``; any other key is a collection error."""

STAGE_OF_FAMILY: dict[str, str] = {
    "collision": "scene",
    "swept": "scene",
    "unproven": "scene",
    "near_miss": "scene",
    "gouge": "cut",
    "excess": "cut",
    "scallop": "cut",
    "no_contact": "cut",
    "no_clear_offset": "scene",  # the collision-aware planner's (issue 15)
    "rapid_stock": "cut",
}
"""Code families produced by a later stage: a pattern naming one requires that stage."""

STAGES = ("scene", "cut")
CUT_LIMITS = ("max_gouge_mm", "max_excess_mm", "max_scallop_mm")
CUT_METRIC_NAMES = {  # expect key -> names the cut's summary may use for it
    "max_gouge_mm": ("max_gouge_mm",),
    "max_excess_mm": ("max_excess_mm",),
    "max_scallop_mm": ("max_scallop_mm", "scallop_max_mm"),
}


# ----------------------------------------------------------------------------- expectations
@dataclass(frozen=True)
class Expectation:
    """A validated ``[expect]`` table. Ranges are inclusive ``(lo, hi)`` integer pairs."""

    verdict: str | None = None
    exit_status: int | None = None
    error_contains: tuple[str, ...] = ()
    must_include: tuple[str, ...] = ()
    must_exclude: tuple[str, ...] = ()
    counts: tuple[tuple[str, tuple[int, int]], ...] = ()
    steps: tuple[int, int] | None = None
    failed_steps: tuple[int, int] | None = None
    first_failure_step: tuple[int, int] | None = None
    first_failure_includes: tuple[str, ...] = ()
    table_moves: tuple[int, int] | None = None
    cut_limits: tuple[tuple[str, float], ...] = ()
    requires: tuple[str, ...] = ()
    marks: tuple[str, ...] = ()
    allow_unknown_keys: bool = False

    @property
    def refused(self) -> bool:
        return self.exit_status == 2

    def patterns(self) -> list[str]:
        return [*self.must_include, *self.must_exclude, *(p for p, _ in self.counts), *self.first_failure_includes]

    def stages(self) -> tuple[str, ...]:
        """The later stages these expectations need (explicit ``requires`` and inferred)."""
        need = set(self.requires)
        for p in self.patterns():
            fam = p.split(":", 1)[0]
            if fam in STAGE_OF_FAMILY:
                need.add(STAGE_OF_FAMILY[fam])
        if self.cut_limits:
            need.add("cut")
        return tuple(s for s in STAGES if s in need)

    def describe(self) -> list[str]:
        """One line per expectation, as the case states it."""
        out = []
        if self.exit_status is not None:
            out.append(f"exit_status = {self.exit_status}")
        for s in self.error_contains:
            out.append(f"error_contains {s!r}")
        if self.verdict is not None:
            out.append(f'verdict = "{self.verdict}"')
        if self.must_include:
            out.append("must_include " + ", ".join(self.must_include))
        if self.must_exclude:
            out.append("must_exclude " + ", ".join(self.must_exclude))
        for p, r in self.counts:
            out.append(f"counts {p} in {_range_text(r)}")
        for name in ("steps", "failed_steps", "first_failure_step", "table_moves"):
            r = getattr(self, name)
            if r is not None:
                out.append(f"{name} in {_range_text(r)}")
        if self.first_failure_includes:
            out.append("first_failure_includes " + ", ".join(self.first_failure_includes))
        for k, v in self.cut_limits:
            out.append(f"{k} <= {v:g}")
        return out


def _range_text(r: tuple[int, int]) -> str:
    return str(r[0]) if r[0] == r[1] else f"[{r[0]}, {r[1]}]"


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def parse_expect(data: Any, file: str, prefix: str = "expect") -> Expectation:
    """Validate a raw ``[expect]`` table; raise :class:`InputError` naming ``expect.<key>``."""
    if not isinstance(data, dict):
        raise InputError(file, prefix, f"expected a table, got {data!r}")

    def err(key: str, msg: str) -> InputError:
        return InputError(file, f"{prefix}.{key}", msg)

    for k in data:
        if k not in EXPECT_KEYS:
            close = [c for c in EXPECT_KEYS if c.split("_")[0] == k.split("_")[0]]
            hint = f" (did you mean {', '.join(close)}?)" if close else ""
            raise err(k, f"unknown key{hint}; known keys: {', '.join(EXPECT_KEYS)}")

    def rng(key: str, v: Any) -> tuple[int, int]:
        if _is_int(v) and v >= 0:
            return (v, v)
        if isinstance(v, list) and len(v) == 2 and all(_is_int(x) and x >= 0 for x in v) and v[0] <= v[1]:
            return (v[0], v[1])
        raise err(key, f"expected an integer >= 0 or [lo, hi] with 0 <= lo <= hi, got {v!r}")

    def patterns(key: str, v: Any) -> tuple[str, ...]:
        if isinstance(v, str):
            v = [v]
        if not isinstance(v, list) or not v:
            raise err(key, f"expected a non-empty list of code patterns, got {v!r}")
        for p in v:
            if not isinstance(p, str) or not p or p != p.strip() or any(c.isspace() or c == ";" for c in p):
                raise err(key, f"expected code patterns like \"stroke\", \"stroke:3\" or \"leg_leg:*-3\", got {p!r}")
        return tuple(v)

    kw: dict[str, Any] = {}
    if "verdict" in data:
        v = data["verdict"]
        if v not in ("pass", "fail"):
            raise err("verdict", f'expected "pass" or "fail", got {v!r}')
        kw["verdict"] = v
    if "exit_status" in data:
        v = data["exit_status"]
        if not _is_int(v) or v not in (0, 1, 2):
            raise err("exit_status", f"expected 0, 1 or 2, got {v!r}")
        kw["exit_status"] = v
    if "error_contains" in data:
        v = data["error_contains"]
        v = [v] if isinstance(v, str) else v
        if not isinstance(v, list) or not v or not all(isinstance(s, str) and s for s in v):
            raise err("error_contains", f"expected a non-empty string or list of strings, got {data['error_contains']!r}")
        kw["error_contains"] = tuple(v)
    for key in ("must_include", "must_exclude", "first_failure_includes"):
        if key in data:
            kw[key] = patterns(key, data[key])
    if "counts" in data:
        c = data["counts"]
        if not isinstance(c, dict) or not c:
            raise err("counts", f"expected a table of pattern = n or [lo, hi], got {c!r}")
        items = []
        for p, v in c.items():
            patterns(f"counts.{p}", [p])
            items.append((p, rng(f"counts.{p}", v)))
        kw["counts"] = tuple(items)
    for key in ("steps", "failed_steps", "first_failure_step", "table_moves"):
        if key in data:
            kw[key] = rng(key, data[key])
    limits = []
    for key in CUT_LIMITS:
        if key in data:
            v = data[key]
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise err(key, f"expected a number >= 0 (mm), got {v!r}")
            limits.append((key, float(v)))
    kw["cut_limits"] = tuple(limits)
    if "requires" in data:
        v = data["requires"]
        v = [v] if isinstance(v, str) else v
        if not isinstance(v, list) or not all(s in STAGES for s in v):
            raise err("requires", f"expected a list of stages from {', '.join(map(repr, STAGES))}, got {data['requires']!r}")
        kw["requires"] = tuple(v)
    if "marks" in data:
        v = data["marks"]
        if not isinstance(v, list) or not all(isinstance(s, str) and s.isidentifier() for s in v):
            raise err("marks", f"expected a list of pytest mark names, got {v!r}")
        kw["marks"] = tuple(v)
    if "allow_unknown_keys" in data:
        v = data["allow_unknown_keys"]
        if not isinstance(v, bool):
            raise err("allow_unknown_keys", f"expected true or false, got {v!r}")
        kw["allow_unknown_keys"] = v

    e = Expectation(**kw)
    # consistency between keys
    if e.error_contains and not e.refused:
        raise err("error_contains", "only meaningful with exit_status = 2 (a refused input)")
    if e.refused:
        extra = [k for k in data if k not in ("exit_status", "error_contains", "marks", "allow_unknown_keys")]
        if extra:
            raise err(extra[0], "a refused case (exit_status = 2) produces no result to compare: remove this key")
    if e.exit_status is not None and e.verdict is not None and not e.refused:
        if (e.exit_status == 0) != (e.verdict == "pass"):
            raise err("exit_status", f'exit_status = {e.exit_status} contradicts verdict = "{e.verdict}"')
    if e.verdict is None and e.exit_status is None:
        raise InputError(file, prefix, 'expected at least verdict = "pass" | "fail" or exit_status')
    expects_pass = e.verdict == "pass" or e.exit_status == 0
    if expects_pass:
        for key in ("must_include", "first_failure_step", "first_failure_includes"):
            if key in data:
                raise err(key, "contradicts a passing verdict (a passing case has no failure)")
    overlap = [p for p in e.must_include if p in e.must_exclude]
    if overlap:
        raise err("must_exclude", f"{overlap[0]!r} is also in must_include")
    return e


# ----------------------------------------------------------------------------- comparison
def code_matches(pattern: str, code: str) -> bool:
    """``stroke`` matches ``stroke:3``; ``stroke:3`` only itself; globs (``*?[``) by fnmatch."""
    if any(c in pattern for c in "*?["):
        return fnmatch.fnmatchcase(code, pattern)
    return code == pattern or code.startswith(pattern + ":")


def _pattern_count(pattern: str, result: Any) -> int:
    """Steps flagged by any code matching the pattern, plus matching part-level counts."""
    codes = result.reasons.codes
    cols = [k for k, c in enumerate(codes) if code_matches(pattern, c)]
    n = int(result.reasons.flags[:, cols].any(axis=1).sum()) if cols else 0
    return n + sum(int(v) for c, v in result.part_failures.items() if code_matches(pattern, c))


def _in(r: tuple[int, int], v: int) -> bool:
    return r[0] <= v <= r[1]


def _cut_metric(cut: Any, key: str) -> float | None:
    """A cut limit's measured value: ``cut.summary()[name]`` or ``cut.<name>``, for the
    names in :data:`CUT_METRIC_NAMES` (``max_scallop_mm`` is the cut's ``scallop_max_mm``)."""
    s = cut.summary() if hasattr(cut, "summary") else {}
    for name in CUT_METRIC_NAMES[key]:
        if isinstance(s, dict) and s.get(name) is not None:
            return float(s[name])
        v = getattr(cut, name, None)
        if v is not None:
            return float(v)
    return None


def compare_result(e: Expectation, result: Any) -> list[str]:
    """Mismatches between an expectation and a verification result (empty: all met)."""
    from ..report.summary import summary

    s = summary(result)
    bad: list[str] = []
    occurred = [c for c, n in result.reasons.counts().items() if n] + [c for c, n in result.part_failures.items() if n]
    if e.exit_status is not None and e.exit_status != (0 if result.verdict == "pass" else 1):
        bad.append(f"exit_status: expected {e.exit_status}, got {0 if result.verdict == 'pass' else 1} (verdict {result.verdict})")
    if e.verdict is not None and e.verdict != result.verdict:
        bad.append(f'verdict: expected "{e.verdict}", got "{result.verdict}"')
    for p in e.must_include:
        if not any(code_matches(p, c) for c in occurred):
            bad.append(f"must_include {p!r}: no such failure occurred")
    for p in e.must_exclude:
        hit = [c for c in occurred if code_matches(p, c)]
        if hit:
            bad.append(f"must_exclude {p!r}: occurred: " + ", ".join(f"{c} ({_pattern_count(c, result)})" for c in hit[:8]))
    for p, r in e.counts:
        n = _pattern_count(p, result)
        if not _in(r, n):
            bad.append(f"counts {p!r}: expected {_range_text(r)}, got {n}")
    if e.steps is not None and not _in(e.steps, result.steps):
        bad.append(f"steps: expected {_range_text(e.steps)}, got {result.steps}")
    if e.failed_steps is not None and not _in(e.failed_steps, s["failed_steps"]):
        bad.append(f"failed_steps: expected {_range_text(e.failed_steps)}, got {s['failed_steps']}")
    ff = s["first_failure"]
    if e.first_failure_step is not None:
        if ff is None:
            bad.append(f"first_failure_step: expected {_range_text(e.first_failure_step)}, got no failed step")
        elif not _in(e.first_failure_step, ff["step"]):
            bad.append(f"first_failure_step: expected {_range_text(e.first_failure_step)}, got {ff['step']} ({';'.join(ff['reasons'])})")
    for p in e.first_failure_includes:
        if ff is None or not any(code_matches(p, c) for c in ff["reasons"]):
            got = "no failed step" if ff is None else f"step {ff['step']}: {';'.join(ff['reasons'])}"
            bad.append(f"first_failure_includes {p!r}: got {got}")
    if e.table_moves is not None and not _in(e.table_moves, s["table"]["moves"]):
        bad.append(f"table_moves: expected {_range_text(e.table_moves)}, got {s['table']['moves']}")
    if e.cut_limits and result.cut is not None:
        for k, lim in e.cut_limits:
            v = _cut_metric(result.cut, k)
            if v is None:
                bad.append(f"{k}: the cut reports no {k}")
            elif not v <= lim:
                bad.append(f"{k}: expected <= {lim:g}, got {v:.6g}")
    return bad


def iter_expect_docs() -> Iterable[tuple[str, str]]:
    """``(key, meaning)`` for every ``[expect]`` key (for the docs)."""
    return EXPECT_KEYS.items()
