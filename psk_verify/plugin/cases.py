"""Case files under test: reading them for collection, and running one against its ``[expect]``.

:func:`read_case_file` reads a case's name and ``[expect]`` (cheap: the machine is not
built) through the CLI's guarded reader; :func:`find_cases` lists the case files of
files, directories and globs; :func:`check_case` loads and verifies one case
(:func:`psk_verify.io.case.load_case`, :func:`psk_verify.verify.verify`), compares the
outcome (:func:`psk_verify.plugin.expect.compare_result`) and returns a
:class:`CaseReport` or raises :class:`CaseMismatch` (a readable report, not a
traceback) or :class:`StageMissing` (a stage the expectations need did not run).

Standard library only at load; psk_verify's readers, pipeline and writers are imported
inside the functions that use them (the pytest plugin imports this module in every
pytest session of an environment where psk_verify is installed).
"""
from __future__ import annotations

import glob
import os
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import InputError
from .expect import Expectation, compare_result, parse_expect

__all__ = [
    "FIRST_FAILURES_SHOWN",
    "CaseFileInfo",
    "CaseReport",
    "CaseMismatch",
    "StageMissing",
    "read_case_file",
    "looks_like_case",
    "find_cases",
    "check_case",
    "unknown_keys_mismatch",
]

FIRST_FAILURES_SHOWN = 5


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

    The file is read by :class:`psk_verify.io.casefile.CaseDocument`, the guarded reader
    of ``psk-verify run``, so a file the CLI refuses before reading a key (over its size
    limit, a key nested deeper than its depth limit, not a regular file, not UTF-8,
    invalid TOML) is refused here with the same line. Raises :class:`InputError` for
    those and for a missing or malformed ``[expect]``.
    """
    from ..io.casefile import CaseDocument

    path = Path(path)
    file = str(path)
    data = CaseDocument(path).data
    if "expect" not in data:
        raise InputError(file, "expect", 'missing table: a case under test states what it expects (at least verdict = "pass" or "fail")')
    cs = data.get("case", {})
    name = cs.get("name", path.stem) if isinstance(cs, dict) else path.stem
    desc = cs.get("description", "") if isinstance(cs, dict) else ""
    name = name if isinstance(name, str) and name.strip() else path.stem
    return CaseFileInfo(path, name, desc if isinstance(desc, str) else "", parse_expect(data["expect"], file))


def looks_like_case(path: Path) -> bool:
    """A TOML file is a case if it has a ``[machine]`` or an ``[expect]`` table (a cheap peek).

    The peek never opens what is not a regular file (a FIFO would block it) and reads no
    more than the case reader would: such a file, one over the reader's size limit and
    one that cannot be read are taken for cases, so that :func:`read_case_file` refuses
    them with the CLI's message instead of their being skipped unseen.
    """
    from ..io.casefile import MAX_CASE_BYTES

    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            return True
        with open(path, "rb") as fh:
            raw = fh.read(MAX_CASE_BYTES + 1)
        text = raw.decode("utf-8")
    except (OSError, UnicodeDecodeError, ValueError):
        return True  # let the collector report it
    if len(raw) > MAX_CASE_BYTES:
        return True
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("[") and (s.startswith("[machine") or s.startswith("[expect")):
            return True
    return False


def find_cases(*sources: str | Path) -> list[Path]:
    """Case files from files, directories (their ``*.toml``, not recursive) and globs, sorted per source.

    A path that exists but is neither a directory nor a regular file (a FIFO, a device)
    is returned as a case, for :func:`read_case_file` to refuse as the CLI does."""
    out: list[Path] = []
    for src in sources:
        p = Path(src)
        if p.is_dir():
            files = sorted(p.glob("*.toml"))
        elif p.is_file() or p.exists():
            files = [p]
        elif any(c in str(p) for c in "*?["):
            files = sorted(Path(f) for f in glob.glob(str(p)))
        else:
            raise FileNotFoundError(f"no case file or directory at {src}")
        out += [f for f in files if looks_like_case(f)]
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


def check_case(case: str | Path | CaseFileInfo, out_dir: str | Path | None = None, *, loader=None,
               checks: tuple[str, ...] | None = None, toolpath: str | Path | None = None) -> CaseReport:
    """Load, verify and compare one case with its ``[expect]``; the plugin items' logic.

    Returns the :class:`CaseReport` when every expectation holds; raises
    :class:`StageMissing` when a needed stage did not run, :class:`CaseMismatch`
    otherwise. ``out_dir``: keep the outputs (summary.json, program.csv,
    report.html) and ``expect.txt`` (this comparison) there. A sweep's variant
    (:mod:`psk_verify.plugin.sweeps`) gives ``loader()`` (its Case), its ``checks``
    and its ``toolpath`` instead of a case file.
    """
    from ..io.case import load_case
    from ..verify import verify

    info = case if isinstance(case, CaseFileInfo) else read_case_file(case)
    e = info.expect
    result = None
    error = None
    warnings: tuple[str, ...] = ()
    unknown: tuple[str, ...] = ()
    try:
        c = load_case(info.path) if loader is None else loader()
        warnings, unknown = c.warnings, c.unknown_keys
        result = verify(c, toolpath_override=toolpath, **({} if checks is None else {"checks": checks}))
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
        from ..report.summary import summary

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

    from ..io.outfolder import write_folder
    from ..report.outputs import write_outputs
    from ..verify import scene_exporter

    report = replace(report, out_dir=out_dir)
    text = report.text() + "\n"
    expect = {"expect.txt": lambda p: p.write_text(text)}
    if result is not None:
        write_outputs(result, out_dir, extra_writers=expect, scene_exporter=scene_exporter(result))
    else:  # a refused case: only what was expected, written whole like any result folder
        write_folder(out_dir, expect)
    return report
