"""pytest plugin: case files are tests (registered through the ``pytest11`` entry point).

``pytest cases/`` collects every ``*.toml`` case under a directory named ``cases``
(below pytest's rootdir), under any directory given with ``--psk-cases DIR``, or
given to pytest by name, as one test item. The item loads and verifies the case
(:func:`psk_verify.io.case.load_case`, :func:`psk_verify.verify.verify`) and compares
the outcome with the case's ``[expect]`` table (keys: :data:`EXPECT_KEYS`,
documented in ``docs/cases.md``). A mismatch is reported as a readable summary
(expected vs got, the first failing steps), not a traceback; a malformed
``[expect]`` is a collection error naming the file and the key.

Failure codes are compared generically, as strings: a *pattern* is a code
(``stroke:3``), a code family (``stroke`` matches ``stroke:1`` ... ``stroke:6``
but not ``strokes``), or a glob (``leg_leg:*-3``). Any check that adds its codes
to the step ``ReasonTable`` or to ``part_failures`` is covered without changes
here.

Checks that need a later pipeline stage (codes of the collision scene, of the
cut, or the ``max_*_mm`` cut limits, or ``requires = [...]``) are run normally
when the stage produced its record (``result.scene`` / ``result.cut``); when it
did not, the item is reported as an expected failure (XFAIL) that says which
stage is missing and which expectations could not be checked, so that a check
that cannot run never passes.

Options: ``--psk-cases DIR`` (repeatable; with no other path given, only these
directories run), ``--psk-out DIR`` (keep each case's outputs: ``summary.json``,
``program.csv``, ``report.html`` and ``expect.txt``, the comparison, in
``DIR/<case name>/``).

Unknown case keys (a misspelt ``clearence``) fail the item, naming them, unless the
case sets ``[expect] allow_unknown_keys = true``; then they are shown as warnings.
The plugin registers its marks (:data:`MARKERS`). With pytest-html active (optional,
``--html PAGE``), each case item's row links to its report.html; without
``--psk-out`` the outputs are then kept in ``PAGE-cases/<case name>/`` beside the page.

Fixtures and helpers for users' own tests: :func:`psk_case` (a fixture returning a
function ``path -> Result``, cached per session), :func:`machine_variants`
(``@machine_variants("cases/variants")`` parametrizes a test's
``machine_variant`` argument over case files), :func:`check_case` (the items'
own logic, for running a case library from a test module).

This module imports only the standard library and pytest at load time: it is
loaded in every pytest session of an environment where psk_verify is installed.
"""
from __future__ import annotations

import fnmatch
import glob
import inspect
import math
import tomllib
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import pytest

from .errors import InputError

__all__ = [
    "EXPECT_KEYS",
    "STAGE_OF_FAMILY",
    "Expectation",
    "CaseFileInfo",
    "CaseReport",
    "CaseMismatch",
    "StageMissing",
    "read_case_file",
    "parse_expect",
    "code_matches",
    "check_case",
    "machine_variants",
    "find_cases",
    "MARKERS",
    "CaseKeyWarning",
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
}
"""Code families produced by a later stage: a pattern naming one requires that stage."""

STAGES = ("scene", "cut")
CUT_LIMITS = ("max_gouge_mm", "max_excess_mm", "max_scallop_mm")
CUT_METRIC_NAMES = {  # expect key -> names the cut's summary may use for it
    "max_gouge_mm": ("max_gouge_mm",),
    "max_excess_mm": ("max_excess_mm",),
    "max_scallop_mm": ("max_scallop_mm", "scallop_max_mm"),
}
FIRST_FAILURES_SHOWN = 5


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


# ----------------------------------------------------------------------------- case files
@dataclass(frozen=True)
class CaseFileInfo:
    """A case file, read (TOML only) and its ``[expect]`` validated; cheap, for collection."""

    path: Path
    name: str
    description: str
    expect: Expectation

    def __str__(self) -> str:  # pytest ids and messages
        return self.name


def read_case_file(path: str | Path) -> CaseFileInfo:
    """Read a case file's name and ``[expect]`` (not the machine: that is the item's job).

    Raises :class:`InputError` for unreadable TOML, a missing or malformed ``[expect]``.
    """
    path = Path(path)
    file = str(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise InputError(file, None, f"cannot read file ({exc.strerror or exc})") from None
    except UnicodeDecodeError:
        raise InputError(file, None, "not UTF-8 text") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(file, None, f"invalid TOML ({exc})") from None
    if "expect" not in data:
        raise InputError(file, "expect", 'missing table: a case under test states what it expects (at least verdict = "pass" or "fail")')
    cs = data.get("case", {})
    name = cs.get("name", path.stem) if isinstance(cs, dict) else path.stem
    desc = cs.get("description", "") if isinstance(cs, dict) else ""
    name = name if isinstance(name, str) and name.strip() else path.stem
    return CaseFileInfo(path, name, desc if isinstance(desc, str) else "", parse_expect(data["expect"], file))


def _looks_like_case(path: Path) -> bool:
    """A TOML file is a case if it has a ``[machine]`` or an ``[expect]`` table (cheap peek)."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return True  # let the collector report it
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("[") and (s.startswith("[machine") or s.startswith("[expect")):
            return True
    return False


def find_cases(*sources: str | Path) -> list[Path]:
    """Case files from files, directories (their ``*.toml``, not recursive) and globs, sorted per source."""
    out: list[Path] = []
    for src in sources:
        p = Path(src)
        if p.is_dir():
            files = sorted(p.glob("*.toml"))
        elif p.is_file():
            files = [p]
        elif any(c in str(p) for c in "*?["):
            files = sorted(Path(f) for f in glob.glob(str(p)))
        else:
            raise FileNotFoundError(f"no case file or directory at {src}")
        out += [f for f in files if _looks_like_case(f)]
    return out


# ----------------------------------------------------------------------------- running one case
class CaseMismatch(Exception):
    """The outcome differs from ``[expect]``; ``str()`` is the readable report."""

    def __init__(self, report: "CaseReport"):
        self.report = report
        super().__init__(report.text())


class StageMissing(Exception):
    """The expectations need a stage (scene, cut) that did not run."""

    def __init__(self, report: "CaseReport"):
        self.report = report
        super().__init__(report.text())


@dataclass(frozen=True)
class CaseReport:
    """What one case gave, compared with what it expects."""

    info: CaseFileInfo
    outcome: str  # "pass" | "fail" | "refused"
    error: str | None = None  # the refusal message
    summary: dict | None = None  # summary.json's content
    step_counts: dict = field(default_factory=dict)  # code -> number of steps
    part_counts: dict = field(default_factory=dict)  # part-level code -> count
    first_failures: tuple[tuple[int, tuple[str, ...]], ...] = ()
    mismatches: tuple[str, ...] = ()
    missing_stages: tuple[str, ...] = ()
    out_dir: Path | None = None
    warnings: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        return not self.mismatches and not self.missing_stages

    @property
    def exit_status(self) -> int:
        return {"pass": 0, "fail": 1, "refused": 2}[self.outcome]

    def text(self) -> str:
        i = self.info
        lines = [f"case {i.name} ({i.path})"]
        if i.description:
            lines.append(f"  {i.description}")
        if self.missing_stages:
            lines.append(
                "  needs " + " and ".join(self.missing_stages) + ", which did not run in this build "
                "(result." + "/".join(self.missing_stages) + " is None): these expectations cannot be checked yet"
            )
        if self.mismatches:
            lines.append("expected vs got:")
            lines += [f"  {m}" for m in self.mismatches]
        else:
            lines.append("expected (all met):" if not self.missing_stages else "expected:")
            lines += [f"  {d}" for d in i.expect.describe()]
        lines.append("got:")
        if self.outcome == "refused":
            lines.append(f"  refused (exit status 2): {self.error}")
        else:
            s = self.summary or {}
            lines.append(f"  verdict {s.get('verdict')}, {s.get('steps')} steps, {s.get('failed_steps')} failed, "
                         f"{(s.get('table') or {}).get('moves')} table move(s), planner {s.get('planner')}")
            if self.step_counts or self.part_counts:
                lines.append("  failures (steps per code): " + ", ".join(f"{c} {n}" for c, n in sorted(self.step_counts.items())))
                if self.part_counts:
                    lines.append("  part-level failures: " + ", ".join(f"{c} {n}" for c, n in sorted(self.part_counts.items())))
            if self.first_failures:
                lines.append("  first failing steps:")
                lines += [f"    step {k}: {';'.join(r)}" for k, r in self.first_failures]
        if self.warnings:
            lines.append("warnings:")
            lines += [f"  {w}" for w in self.warnings]
        if self.out_dir is not None:
            lines.append(f"outputs: {self.out_dir}")
        return "\n".join(lines)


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
    from .report.summary import summary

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


def check_case(case: str | Path | CaseFileInfo, out_dir: str | Path | None = None) -> CaseReport:
    """Load, verify and compare one case with its ``[expect]``; the plugin items' logic.

    Returns the :class:`CaseReport` when every expectation holds; raises
    :class:`StageMissing` when a needed stage did not run, :class:`CaseMismatch`
    otherwise. ``out_dir``: keep the outputs (summary.json, program.csv,
    report.html) and ``expect.txt`` (this comparison) there.
    """
    from .io.case import load_case
    from .verify import verify

    info = case if isinstance(case, CaseFileInfo) else read_case_file(case)
    e = info.expect
    result = None
    error = None
    warnings: tuple[str, ...] = ()
    unknown: tuple[str, ...] = ()
    try:
        c = load_case(info.path)
        warnings, unknown = c.warnings, c.unknown_keys
        result = verify(c)
    except InputError as exc:
        error = str(exc)
    if result is None:
        bad = []
        if not e.refused:
            bad.append(f"the input was refused (exit status 2), expected {'exit_status = ' + str(e.exit_status) if e.exit_status is not None else 'verdict = ' + repr(e.verdict)}")
        for s in e.error_contains:
            if s not in error:
                bad.append(f"error_contains {s!r}: not in the message")
        report = CaseReport(info, "refused", error=error, mismatches=tuple(bad), warnings=warnings)
    else:
        from .report.summary import summary

        s = summary(result)
        bad = []
        if e.refused:
            bad.append(f"exit_status: expected 2 (input refused), got {0 if result.verdict == 'pass' else 1}: the case loaded and ran")
        else:
            bad = compare_result(e, result)
        if unknown and not e.allow_unknown_keys:
            bad.append(unknown_keys_mismatch(unknown))
        available = {"scene": result.scene is not None, "cut": result.cut is not None}
        missing = tuple(st for st in e.stages() if not available[st])
        failed = [int(i) for i in (~result.ok).nonzero()[0][:FIRST_FAILURES_SHOWN]]
        report = CaseReport(
            info,
            result.verdict,
            summary=s,
            step_counts=dict(result.reasons.counts()),
            part_counts=dict(result.part_failures),
            first_failures=tuple((i, tuple(result.reasons.step(i))) for i in failed),
            mismatches=tuple(bad),
            missing_stages=missing,
            warnings=warnings,
        )
    if out_dir is not None:
        report = _keep_outputs(report, result, Path(out_dir))
    if report.missing_stages:
        raise StageMissing(report)
    if report.mismatches:
        raise CaseMismatch(report)
    return report


def unknown_keys_mismatch(keys) -> str:
    """The mismatch line for case keys nobody reads (a misspelt key would otherwise pass unseen)."""
    return (f"unknown key{'s' if len(keys) > 1 else ''} {', '.join(keys)} (ignored by psk_verify): "
            "fix the spelling, or set [expect] allow_unknown_keys = true")


def _keep_outputs(report: CaseReport, result: Any, out_dir: Path) -> CaseReport:
    from dataclasses import replace

    from .report.outfolder import MARKER
    from .report.outputs import write_outputs
    from .verify import scene_exporter

    report = replace(report, out_dir=out_dir)
    text = report.text() + "\n"
    if result is not None:
        write_outputs(result, out_dir, extra_writers={"expect.txt": lambda p: p.write_text(text)}, scene_exporter=scene_exporter(result))
    else:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / MARKER).write_text("psk_verify result folder\n")
        (out_dir / "expect.txt").write_text(text)
    return report


# ----------------------------------------------------------------------------- pytest hooks
def pytest_addoption(parser: pytest.Parser) -> None:
    g = parser.getgroup("psk_verify", "psk_verify case files")
    g.addoption("--psk-cases", action="append", default=[], metavar="DIR",
                help="collect the *.toml cases in DIR (repeatable); alone, only these run")
    g.addoption("--psk-out", default=None, metavar="DIR",
                help="keep each case's outputs and its expect.txt in DIR/<case name>/")


MARKERS = {
    "psk_case": "a psk_verify case file collected as a test",
    "slow": "a long case or suite (a case sets it with [expect] marks = [\"slow\"]); deselect with -m 'not slow'",
}
"""The marks this plugin puts on items, registered in every session that loads it (so that
``--strict-markers`` and ``-m`` work outside this repository). Other names in ``[expect]
marks`` are the user's: register them in the project's pytest configuration."""


def pytest_configure(config: pytest.Config) -> None:
    for name, text in MARKERS.items():
        config.addinivalue_line("markers", f"{name}: {text}")
    dirs = []
    for d in config.getoption("psk_cases") or []:
        p = Path(d).expanduser().resolve()
        if not p.is_dir():
            raise pytest.UsageError(f"--psk-cases {d}: not a directory")
        dirs.append(p)
    config.stash[_DIRS] = dirs
    config.stash[_OUT_NAMES] = {}
    if dirs:
        src = getattr(config, "args_source", None)
        given = src == pytest.Config.ArgsSource.ARGS
        config.args = (list(config.args) if given else []) + [str(p) for p in dirs]


_DIRS = pytest.StashKey[list]()
_OUT_NAMES = pytest.StashKey[dict]()


def _is_collected_case(file_path: Path, config: pytest.Config) -> bool:
    if file_path.suffix != ".toml":
        return False
    fp = file_path.resolve()
    for d in config.stash.get(_DIRS, []):
        if fp.is_relative_to(d):
            return _looks_like_case(fp)
    try:
        rel = fp.relative_to(config.rootpath.resolve())
    except ValueError:
        rel = None
    if rel is not None and "cases" in rel.parts[:-1]:
        return _looks_like_case(fp)
    # a case file named on the command line
    for a in config.args:
        if Path(a.split("::")[0]).resolve() == fp:
            return True
    return False


def pytest_collect_file(file_path: Path, parent: pytest.Collector):
    if _is_collected_case(file_path, parent.config):
        return CaseFile.from_parent(parent, path=file_path)
    return None


class CaseFile(pytest.File):
    """One case file; yields one :class:`CaseItem`. A bad ``[expect]`` is a collection error."""

    def collect(self):
        info = read_case_file(self.path)
        marks = [pytest.mark.psk_case] + [getattr(pytest.mark, m) for m in info.expect.marks]
        item = CaseItem.from_parent(self, name=info.name, info=info)
        for m in marks:
            item.add_marker(m)
        yield item

    def repr_failure(self, excinfo, style=None):
        if excinfo.errisinstance(InputError):
            return f"malformed case: {excinfo.value}"
        return super().repr_failure(excinfo, style)


class CaseKeyWarning(UserWarning):
    """A case key nobody reads, in a case that allows them (``[expect] allow_unknown_keys``)."""


class CaseItem(pytest.Item):
    """Verify one case and compare with its ``[expect]``."""

    def __init__(self, *, info: CaseFileInfo, **kw):
        super().__init__(**kw)
        self.info = info
        self.psk_out_dir: Path | None = None  # where runtest kept the outputs, if it did

    def runtest(self) -> None:
        out = self.config.getoption("psk_out") or _html_side_dir(self.config)
        out_dir = None
        if out:
            names = self.config.stash[_OUT_NAMES]
            base = _safe_name(self.info.name)
            k = names.get(base, 0)
            names[base] = k + 1
            out_dir = Path(out) / (base if k == 0 else f"{base}-{k + 1}")
        self.psk_out_dir = out_dir
        try:
            report = check_case(self.info, out_dir)
        except StageMissing as exc:
            pytest.xfail(str(exc))
        for w in report.warnings:  # allowed (allow_unknown_keys), still shown
            warnings.warn(CaseKeyWarning(w))

    def repr_failure(self, excinfo, style=None):
        if excinfo.errisinstance(CaseMismatch):
            return str(excinfo.value)
        return super().repr_failure(excinfo, style)

    def reportinfo(self):
        return self.path, None, f"psk case {self.info.name}"


def _safe_name(name: str) -> str:
    keep = "".join(c if c.isalnum() or c in "-_." else "_" for c in name).strip("._")
    return keep or "case"


# ----------------------------------------------------------------------------- pytest-html (optional)
def _html_path(config: pytest.Config) -> Path | None:
    """pytest-html's page (``--html PATH``) when that plugin is active, else None
    (the option exists only when pytest-html added it, under any plugin name)."""
    path = getattr(config.option, "htmlpath", None)
    return Path(path).expanduser().resolve() if path else None


def _html_side_dir(config: pytest.Config) -> Path | None:
    """With ``--html PAGE`` and no ``--psk-out``, the cases' outputs go to ``PAGE-cases/``
    beside the page, so that its link to each case's report.html has something to open."""
    page = _html_path(config)
    return page.with_name(page.stem + "-cases") if page is not None else None


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call):
    """Add a link to the case's report.html to pytest-html's row of a case item (to its
    expect.txt for a refused case, which has no report).

    Only when pytest-html is active and the outputs were kept; the href is relative to
    the page's folder, so that the page and the outputs can be moved together."""
    rep = yield
    if rep.when != "call" or not isinstance(item, CaseItem) or item.psk_out_dir is None:
        return rep
    page = _html_path(item.config)
    target = next((t.resolve() for t in (item.psk_out_dir / "report.html", item.psk_out_dir / "expect.txt") if t.is_file()), None)
    if page is None or target is None:
        return rep
    import os

    import pytest_html  # present: its plugin is active

    try:
        href = Path(os.path.relpath(target, page.parent)).as_posix()
    except ValueError:  # another drive: an absolute link
        href = target.as_uri()
    rep.extras = [*getattr(rep, "extras", []), pytest_html.extras.url(href, name=f"{item.info.name}: {target.name}")]
    return rep


# ----------------------------------------------------------------------------- fixtures / helpers
@pytest.fixture(scope="session")
def _psk_case_cache() -> dict:
    return {}


@pytest.fixture
def psk_case(request, _psk_case_cache):
    """``psk_case(path) -> Result``: load and verify a case file (cached per session).

    ``path`` (str, Path or the ``machine_variant`` parameter) is resolved as given,
    else against the requesting test's directory, else against pytest's rootdir.
    A refused input raises :class:`psk_verify.errors.InputError`, as ``load_case`` does.
    """
    cache = _psk_case_cache
    root = request.config.rootpath

    def run(path: str | Path | CaseFileInfo):
        from .io.case import load_case
        from .verify import verify

        p = path.path if isinstance(path, CaseFileInfo) else Path(path)
        if not p.is_absolute() and not p.exists():
            here = Path(request.node.path).parent
            for base in (here, root):
                if (base / p).exists():
                    p = base / p
                    break
        p = p.resolve()
        if p not in cache:
            cache[p] = verify(load_case(p))
        return cache[p]

    return run


@pytest.fixture
def machine_variant():
    """Parametrize this argument with ``@machine_variants(...)``; alone it is an error."""
    raise pytest.UsageError("machine_variant is a parameter: decorate the test with @psk_verify.pytest_plugin.machine_variants(DIR_OR_FILES...)")


def machine_variants(*sources: str | Path, argname: str = "machine_variant"):
    """``pytest.mark.parametrize`` over case files, one :class:`CaseFileInfo` per case.

    ``sources``: case files, directories (their ``*.toml``) or globs; relative paths
    are resolved against the directory of the file that calls this (so the result
    does not depend on where pytest is started). Each parameter carries the case's
    ``[expect] marks`` (e.g. ``slow``) and is named after the case. A malformed
    case file fails at import, naming the key.

    >>> @machine_variants("../cases/variants")                      # doctest: +SKIP
    ... def test_variant(machine_variant, psk_case):
    ...     result = psk_case(machine_variant)
    """
    caller = inspect.stack()[1].filename
    base = Path(caller).resolve().parent if caller and not caller.startswith("<") else Path.cwd()
    paths = find_cases(*((Path(p) if Path(p).is_absolute() else (base / p).resolve()) for p in sources))
    params = []
    for p in paths:
        info = read_case_file(p)
        marks = [getattr(pytest.mark, m) for m in info.expect.marks]
        params.append(pytest.param(info, id=info.name, marks=marks))
    if not params:
        raise FileNotFoundError(f"machine_variants: no case files in {', '.join(map(str, sources))}")
    return pytest.mark.parametrize(argname, params)


def iter_expect_docs() -> Iterable[tuple[str, str]]:
    """``(key, meaning)`` for every ``[expect]`` key (for the docs)."""
    return EXPECT_KEYS.items()
