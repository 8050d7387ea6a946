"""Which reader reads a toolpath file (issue 13): ``[toolpath] format`` or the extension.

:func:`read_toolpath_file` is what the pipeline calls (``verify.load_toolpath``) for
``[toolpath] file`` and ``--toolpath``: CSV (:mod:`psk_verify.io.cl`), APT/CLDATA
(:mod:`psk_verify.io.apt`) or Heidenhain (:mod:`psk_verify.io.heidenhain`).
"""
from __future__ import annotations

from pathlib import Path

from ..errors import InputError
from ..geometry.toolpath import Toolpath
from .apt import read_apt_file
from .cl import read_cl_file
from .heidenhain import read_heidenhain_file

__all__ = ["FORMATS", "EXTENSIONS", "format_of", "read_toolpath_file"]


FORMATS = ("csv", "apt", "heidenhain")
"""``[toolpath] format``: the toolpath file's format (absent: from the extension)."""

EXTENSIONS = {".csv": "csv", ".apt": "apt", ".cls": "apt", ".h": "heidenhain"}
"""The format a file's extension (any case) means; any other extension is read as CSV
(the CL file, the only format before issue 13)."""


def format_of(path, fmt: str | None = None) -> str:
    """The format ``fmt`` (``[toolpath] format``) when given, else the one of the extension."""
    if fmt is not None:
        return fmt
    return EXTENSIONS.get(Path(str(path)).suffix.lower(), "csv")


def read_toolpath_file(path, *, fmt: str | None, reference: str | None, tool_radius: float,
                       tol, case_file: str = "case") -> Toolpath:
    """Read a toolpath file in its format (:func:`format_of`): CSV (:func:`read_cl_file`),
    APT/CLDATA (:func:`psk_verify.io.apt.read_apt_file`) or Heidenhain
    (:func:`psk_verify.io.heidenhain.read_heidenhain_file`). ``reference`` (``"centre"`` or
    ``"tip"``) is required for APT and Heidenhain: None is an InputError naming
    ``case_file`` and ``toolpath.reference``; for CSV it defaults to ``"centre"``."""
    kind = format_of(path, fmt)
    if kind == "csv":
        return read_cl_file(path, reference=reference or "centre", tool_radius=tool_radius, tol=tol)
    if reference is None:
        raise InputError(case_file, "toolpath.reference", f"required for a {kind} toolpath file ({path}): "
                         "\"centre\" (the file gives ball centres) or \"tip\" (tool tips: CL = tip + R t)")
    if kind == "apt":
        return read_apt_file(path, reference=reference, tool_radius=tool_radius, tol=tol)
    return read_heidenhain_file(path, reference=reference, tool_radius=tool_radius, tol=tol)
