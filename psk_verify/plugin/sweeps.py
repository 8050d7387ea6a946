"""Sweep files under test: each variant of a sweep is one pytest item (a design study is a regression suite).

A sweep file (a TOML file with a ``[sweep]`` table, :mod:`psk_verify.io.sweepfile`) found
where the plugin collects case files is collected as a :class:`SweepFile`, which yields
one :class:`SweepVariantItem` per variant, named by its label
(``v003[machine.hexapod.leg_diameter=99]``). The item loads the variant as ``psk-verify
sweep`` does (:func:`psk_verify.sweep.run.load_variant`), verifies it with the sweep's
``checks`` and ``toolpath``, and compares the outcome with its expectation, exactly as a
case item compares with ``[expect]`` (:func:`psk_verify.plugin.cases.check_case`).

The expectation of a variant is ``[sweep.expect]`` (the keys of ``[expect]``,
docs/cases.md) with ``[sweep.expect.variant.<name>]`` laid over it: an override replaces
the keys it names (one naming ``verdict`` or ``exit_status`` replaces both). A sweep
under test must give every variant an expectation: a missing one, a malformed one, or a
sweep file the CLI refuses is a collection error naming the file and the key. The base
case's own ``[expect]`` does not apply to the variants.

Only the standard library and pytest at load, as the rest of the plugin.
"""
from __future__ import annotations

import os
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from ..errors import InputError
from .cases import CaseFileInfo, CaseMismatch, StageMissing, check_case
from .expect import parse_expect

__all__ = ["looks_like_sweep", "read_sweep_items", "variant_expect", "SweepVariant", "SweepFile", "SweepVariantItem"]


def looks_like_sweep(path: Path) -> bool:
    """A TOML file is a sweep if a line opens its ``[sweep]`` table (a cheap peek; a file
    that cannot be peeked at is not one, and is left to the case collector)."""
    from ..io.casefile import MAX_CASE_BYTES

    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            return False
        with open(path, "rb") as fh:
            text = fh.read(MAX_CASE_BYTES + 1).decode("utf-8")
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return any(line.strip().startswith(("[sweep]", "[sweep.")) for line in text.splitlines())


def variant_expect(spec, name: str) -> tuple[dict, str]:
    """The raw expectation of variant ``name`` and the key its errors name (see the module docstring)."""
    base = dict(spec.expect or {})
    over = spec.variant_expect.get(name)
    if over is None:
        return base, "sweep.expect"
    if "verdict" in over or "exit_status" in over:
        base.pop("verdict", None)
        base.pop("exit_status", None)
    return {**base, **over}, f"sweep.expect.variant.{name}"


@dataclass(frozen=True)
class SweepVariant:
    """One variant under test: its task (what ``psk-verify sweep`` runs) and its expectation."""

    info: CaseFileInfo  # path: the sweep file; name: the variant's label
    task: Any  # psk_verify.sweep.run.VariantTask


def read_sweep_items(path: str | Path) -> list[SweepVariant]:
    """Every variant of a sweep file with its validated expectation; InputError on bad input."""
    from ..sweep.run import prepare

    prep = prepare(path)
    spec = prep.spec
    if spec.expect is None:
        raise InputError(spec.file, "sweep.expect", 'missing table: a sweep under test states what its variants expect '
                                                    '(at least verdict = "pass" or "fail", or per variant in [sweep.expect.variant.<name>])')
    out = []
    for task in prep.tasks:
        raw, where = variant_expect(spec, task.name)
        if not raw:
            raise InputError(spec.file, where, f"variant {task.name} has no expectation: give [sweep.expect] verdict or "
                                               f"[sweep.expect.variant.{task.name}]")
        expect = parse_expect(raw, spec.file, prefix=where)
        out.append(SweepVariant(CaseFileInfo(spec.path, task.label, f"variant {task.name} of {spec.base.name}", expect), task))
    return out


class SweepFile(pytest.File):
    """One sweep file; yields one :class:`SweepVariantItem` per variant. Bad input is a collection error."""

    def collect(self):
        for v in read_sweep_items(self.path):
            item = SweepVariantItem.from_parent(self, name=v.info.name, variant=v)
            item.add_marker(pytest.mark.psk_case)
            for m in v.info.expect.marks:
                item.add_marker(getattr(pytest.mark, m))
            yield item

    def repr_failure(self, excinfo, style=None):
        if excinfo.errisinstance(InputError):
            return f"malformed sweep: {excinfo.value}"
        return super().repr_failure(excinfo, style)


class SweepVariantItem(pytest.Item):
    """Verify one variant of a sweep and compare it with its expectation."""

    def __init__(self, *, variant: SweepVariant, **kw):
        super().__init__(**kw)
        self.variant = variant
        self.psk_out_dir: Path | None = None

    def runtest(self) -> None:
        from ..sweep.run import load_variant

        out = self.config.getoption("psk_out")
        task = self.variant.task
        out_dir = Path(out) / Path(self.path).stem / task.name if out else None
        self.psk_out_dir = out_dir
        try:
            check_case(self.variant.info, out_dir, loader=lambda: load_variant(task), checks=task.checks, toolpath=task.toolpath)
        except StageMissing as exc:
            pytest.xfail(str(exc))

    def repr_failure(self, excinfo, style=None):
        if excinfo.errisinstance(CaseMismatch):
            return str(excinfo.value)
        return super().repr_failure(excinfo, style)

    def reportinfo(self):
        return self.path, None, f"psk sweep {Path(self.path).name} {self.name}"
