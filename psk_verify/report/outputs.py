"""Writing a result: program.csv, summary.json, report.html (and machined.stl), as
one folder written whole by :func:`psk_verify.io.outfolder.write_folder`.

This module decides which files a run writes and how each is formatted; the folder
writer makes ``DIR`` either as it was or complete, and never touches what psk_verify
did not write.

Formats are deterministic: fixed decimals, sorted keys where order carries no
meaning, no timestamps except under ``summary.json``'s ``run`` field.
"""
from __future__ import annotations
import json
from pathlib import Path
from typing import Any, Callable
from ..io.outfolder import ALL_FORMATS, input_files, write_folder
from ..result import Result
from .program_csv import write_program_csv
from .summary import summary

__all__ = ['write_outputs']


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
    scene_exporter: Callable[[int], Any] | None = None,
) -> Path:
    """Write the outputs of ``result`` that ``formats`` asks for into ``out_dir``, whole
    (see :func:`psk_verify.io.outfolder.write_folder`: ``out_dir`` ends either as it
    was or complete; every ``OSError`` is one :class:`OutputError`).

    ``program.csv`` (``csv``), ``summary.json`` (``json``), ``report.html`` (``html``;
    ``scene_exporter(step)`` gives its 3D view the scene's meshes, see
    :func:`psk_verify.report.html.write_report`), ``machined.stl`` (``stl``, only when
    the cut ran), ``program.ngc`` + ``genhexkins.hal`` (``ngc``) and ``program-joint.ngc``
    (``ngc-joint``; :mod:`psk_verify.report.ngc`), then ``extra_writers``: ``name -> f(path)``.
    """
    writers: dict[str, Callable[[Path], None]] = {}
    if "csv" in formats:
        writers["program.csv"] = lambda p: _write_csv(result, p)
    if "json" in formats:
        writers["summary.json"] = lambda p: p.write_text(json.dumps(summary(result), indent=2, sort_keys=False) + "\n")
    if "html" in formats:
        writers["report.html"] = lambda p: _write_html(result, p, scene_exporter)
    if result.cut is not None and "stl" in formats:
        writers["machined.stl"] = lambda p: result.cut.machined_trimesh().export(p)
    if "ngc" in formats or "ngc-joint" in formats:
        writers.update(_ngc_writers(result, formats))
    writers.update(extra_writers or {})
    return write_folder(out_dir, writers, force=force, inputs=input_files(result.case, _source_path(result)))


def _write_csv(result, path: Path) -> None:
    with open(path, "w", newline="\n") as f:
        write_program_csv(result, f)


def _write_html(result, path: Path, scene_exporter) -> None:
    from .html import write_report  # jinja2 and plotly load only when a report is written

    write_report(result, path, scene_exporter=scene_exporter)


def _ngc_writers(result, formats) -> dict[str, Callable[[Path], None]]:
    """The LinuxCNC exports asked for (:mod:`psk_verify.report.ngc`)."""
    from . import ngc

    def text(fn):
        def write(path: Path) -> None:
            with open(path, "w", newline="\n") as f:
                fn(result, f)
        return write

    out: dict[str, Callable[[Path], None]] = {}
    if "ngc" in formats:
        out["program.ngc"] = text(ngc.write_program_ngc)
        out["genhexkins.hal"] = text(ngc.write_genhexkins_hal)
    if "ngc-joint" in formats:
        out["program-joint.ngc"] = text(ngc.write_joint_ngc)
    return out
