"""CL files (SPEC 8): the reader and the writer of a toolpath as ``x,y,z,i,j,k`` rows.

A CL file is the edge where a toolpath comes in from CAM: one header line
``x,y,z,i,j,k``, then one row per step, the ball centre CL and the unit tool axis t
(tip -> spindle) in the workpiece frame P, mm. :func:`read_cl_file` gives the domain a
:class:`~psk_verify.geometry.toolpath.Toolpath` record, or an
:class:`~psk_verify.errors.InputError` naming the file and the 1-based line;
:func:`write_cl_file` writes one back at repr precision. (The toolpath record and the
raster stay in :mod:`psk_verify.geometry.toolpath`, which reads no files.)

Also here, shared by the APT and Heidenhain readers (issue 13): the checked opening
and lazy numbered lines of a toolpath file, the block-wise step arrays, the last step
(axes normalised, tip to centre), and :func:`read_toolpath_file`, which picks the reader
by ``[toolpath] format`` or the extension.
"""
from __future__ import annotations

import itertools
import math
import os
import stat
import warnings
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..geometry.rotations import unit_axes
from ..geometry.toolpath import Toolpath
from ..tolerances import DEFAULT_TOLERANCES

__all__ = ["read_cl_file", "write_cl_file", "CL_HEADER", "read_toolpath_file", "format_of", "FORMATS", "REFERENCES",
           "EXTENSIONS"]

CL_HEADER = ("x", "y", "z", "i", "j", "k")


CL_FEED_HEADER = CL_HEADER + ("feed",)
REFERENCES = ("centre", "tip")
"""``[toolpath] reference``: what a file's coordinates are, the ball centre CL or the tool
tip (CL = tip + R t)."""


def _header_cols(line: str):
    """The header's columns when it is ``x,y,z,i,j,k`` or ``x,y,z,i,j,k,feed`` (any case,
    spaces around names), else None."""
    cols = tuple(f.strip().lower() for f in line.rstrip("\r\n").split(","))
    return cols if cols in (CL_HEADER, CL_FEED_HEADER) else None


def _short(text: str) -> str:
    """``repr`` of a field or header as echoed in a message: at most 60 characters."""
    r = repr(text)
    return r if len(r) <= 60 else r[:57] + "..."


def _is_comment(text: str) -> bool:
    return text.lstrip().startswith("#")


def _check_row(fields, file, lineno, tol, ncol=6):
    """Parse one data row; raise InputError naming the file and the 1-based line."""
    where = f"line {lineno}"
    if len(fields) != ncol:
        names = ",".join(CL_FEED_HEADER[:ncol])
        raise InputError(file, where, f"expected {ncol} comma-separated numbers {names}, got {len(fields)} field{'s' * (len(fields) != 1)}")
    vals = []
    for name, f in zip(CL_FEED_HEADER, fields):
        if name == "feed" and not f.strip():
            vals.append(math.nan)  # no feed on this row
            continue
        try:
            if "_" in f:  # Python's float() takes "1_0"; a CSV number does not
                raise ValueError
            x = float(f)
        except ValueError:
            raise InputError(file, where, f"expected a number in column {name}, got {_short(f.strip())}") from None
        if not math.isfinite(x):
            raise InputError(file, where, f"expected a finite number in column {name}, got {_short(f.strip())}")
        if name in "xyz" and not abs(x) <= DEFAULT_TOLERANCES.max_abs_mm:
            raise InputError(file, where, f"expected a coordinate within +-{DEFAULT_TOLERANCES.max_abs_mm:g} mm in column {name}, got {_short(f.strip())}")
        if name == "feed" and not 0 < x <= DEFAULT_TOLERANCES.max_abs_mm:
            raise InputError(file, where, f"expected a feed rate > 0 mm/min (or an empty field) in column feed, got {_short(f.strip())}")
        vals.append(x)
    norm = math.sqrt(vals[3] ** 2 + vals[4] ** 2 + vals[5] ** 2)
    if not abs(norm - 1.0) <= tol:
        raise InputError(file, where, f"expected a unit tool axis (i, j, k) with | |t| - 1 | <= {tol:g}, got |t| = {norm:.9g}")
    return vals


_CHUNK_LINES = 65536


def _parse_chunk(lines, tol, ncol):
    """Fast parse of a list of data lines; None if anything is wrong with them."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            arr = np.loadtxt(lines, delimiter=",", comments=None, dtype=float, ndmin=2)
    except ValueError:
        return None
    if arr.size == 0:
        return arr.reshape(0, ncol)
    if arr.shape[1] != ncol or not np.isfinite(arr).all() or not np.all(np.abs(arr[:, :3]) <= DEFAULT_TOLERANCES.max_abs_mm):
        return None
    if ncol == 7 and not np.all((arr[:, 6] > 0) & (arr[:, 6] <= DEFAULT_TOLERANCES.max_abs_mm)):
        return None
    norm = np.sqrt(np.einsum("ij,ij->i", arr[:, 3:6], arr[:, 3:6]))
    return arr if np.all(np.abs(norm - 1.0) <= tol) else None


def _printable(name: str) -> str:
    """A file name as shown in a message: control characters escaped, so the error stays one line."""
    return name.encode("unicode_escape").decode("ascii") if not name.isprintable() else name


def open_toolpath_file(path):
    """Open a toolpath file for reading in binary (checked: no NUL in the name, a regular
    file, readable); raises InputError naming the file."""
    file = str(path)
    if "\x00" in file:
        raise InputError(_printable(file), None, "a file name cannot contain a NUL byte")
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):  # /dev/zero or a FIFO would never end
            raise InputError(file, None, "not a regular file")
        return open(path, "rb")
    except OSError as exc:
        raise InputError(file, None, f"cannot read file ({exc.strerror or exc})") from None


MAX_LINE_BYTES = 1 << 16
"""A toolpath file line longer than this (64 KiB) is refused naming it: a CL record is
a few dozen characters, and a file of one endless line would be read whole."""


def numbered_lines(fh, file):
    """``(lineno, text)`` of each line of the open binary file ``fh``, 1-based, decoded
    one line at a time (a bad byte is named by its line; a UTF-8 BOM on line 1 is
    dropped), line ends stripped. Lazy: memory is one line, whatever the file's size."""
    lineno = 0
    while True:
        b = fh.readline(MAX_LINE_BYTES + 1)
        if not b:
            return
        lineno += 1
        if len(b) > MAX_LINE_BYTES and not b.endswith(b"\n"):
            raise InputError(file, f"line {lineno}", f"a line longer than {MAX_LINE_BYTES} bytes")
        try:
            text = b.decode("utf-8-sig" if lineno == 1 else "utf-8")
        except UnicodeDecodeError as exc:
            raise InputError(file, f"line {lineno}", f"not UTF-8 text (byte 0x{b[exc.start]:02x} at column {exc.start + 1})") from None
        yield lineno, text.rstrip("\r\n")


class StepArrays:
    """The steps of a toolpath file as read, gathered in numpy blocks of
    :data:`_CHUNK_LINES` rows (never a Python list per step): columns x, y, z, i, j, k
    (mm, the file's point and axis), feed (mm/min, NaN = none), line (1-based), rapid
    (0/1)."""

    COLS = 9

    def __init__(self):
        self._blocks: list[np.ndarray] = []
        self._buf = np.empty((_CHUNK_LINES, self.COLS))
        self._k = 0

    def add(self, row) -> None:
        if self._k == len(self._buf):
            self._blocks.append(self._buf)
            self._buf = np.empty((_CHUNK_LINES, self.COLS))
            self._k = 0
        self._buf[self._k] = row
        self._k += 1

    def add_block(self, arr: np.ndarray) -> None:
        if self._k:
            self._blocks.append(self._buf[: self._k].copy())
            self._k = 0
        if len(arr):
            self._blocks.append(np.asarray(arr, float))

    def __len__(self) -> int:
        return sum(len(b) for b in self._blocks) + self._k

    def array(self) -> np.ndarray:
        parts = self._blocks + [self._buf[: self._k]]
        return np.concatenate(parts) if parts else np.zeros((0, self.COLS))


def check_axis(file, lineno, i, j, k, tol, what="tool axis"):
    """``| |t| - 1 | <= tol`` or InputError naming the line (NaN fails)."""
    norm = math.sqrt(i * i + j * j + k * k)
    if not abs(norm - 1.0) <= tol:
        raise InputError(file, f"line {lineno}", f"expected a unit {what} with | |t| - 1 | <= {tol:g}, got |t| = {norm:.9g}")


def finish_toolpath(data: np.ndarray, file: str, reference: str, tool_radius, tol, *, rapid: bool = True,
                    warnings_: tuple = (), notes: tuple = ()) -> Toolpath:
    """The :class:`Toolpath` of the steps ``data`` (:class:`StepArrays` columns) read from ``file``.

    Axes off unit length by more than ``tol.unit_axis`` (they are all within
    ``tol.toolpath_axis_mm``: the readers refuse the rest by line) are normalised and
    counted in a warning naming the first line; ``reference = "tip"`` moves each point
    to the ball centre, ``CL = tip + R t`` with the normalised t."""
    axis = data[:, 3:6]
    norm = np.sqrt(np.einsum("ij,ij->i", axis, axis))
    off = np.abs(norm - 1.0)
    bad = np.flatnonzero(~(off <= tol.toolpath_axis_mm))
    if bad.size:  # the readers check each row; this is the guard of the guarantee
        k = int(bad[0])
        raise InputError(file, f"line {int(data[k, 7])}", f"expected a unit tool axis with | |t| - 1 | <= {tol.toolpath_axis_mm:g}, got |t| = {norm[k]:.9g}")
    fixed = np.flatnonzero(off > tol.unit_axis)
    notes_w = list(warnings_)
    if fixed.size:
        k = int(fixed[np.argmax(off[fixed])])
        notes_w.append(f"{file}: {fixed.size} tool axes off unit length by more than {tol.unit_axis:g} (first on line "
                       f"{int(data[fixed[0], 7])}; at most {off[k]:.3g}, line {int(data[k, 7])}) normalised "
                       f"(within {tol.toolpath_axis_mm:g} they are taken as printed to few decimals)")
    t = unit_axes(axis, tol.toolpath_axis_mm)  # the one normalisation (rows unit to a few ulp unchanged)
    pts = data[:, :3]
    if reference == "tip":
        pts = pts + float(tool_radius) * t
    return Toolpath(cl=pts, axis=t, pass_index=np.zeros(len(data), np.int64), source=file,
                    feed_mm_min=data[:, 6], rapid=(data[:, 8] > 0) if rapid else np.zeros(len(data), bool),
                    source_line=data[:, 7].astype(np.int64), warnings=tuple(notes_w), notes=tuple(notes))


def read_cl_file(path, *, reference: str = "centre", tool_radius: float | None = None, tol=DEFAULT_TOLERANCES) -> Toolpath:
    """Read a CL file (SPEC 8): header ``x,y,z,i,j,k`` (optionally ``,feed``), one row per step.

    The header is case-insensitive (spaces around names tolerated); lines whose
    first non-blank character is ``#`` are comments, anywhere (before the header
    too); blank lines are not rows. Each row: the point (the ball centre CL, or the
    tool tip for ``reference = "tip"``) and the tool axis t (tip -> spindle) in frame
    P, mm, finite, ``|x|, |y|, |z| <= Tolerances.max_abs_mm`` (10 km), ``| |t| - 1 | <=
    Tolerances.toolpath_axis_mm`` (1e-3; normalised, and counted in the toolpath's
    warnings beyond ``unit_axis``); ``feed`` (mm/min) > 0 or empty (NaN). Any violation
    raises :class:`InputError` naming the file and the 1-based line (counting every
    line), e.g. ``cl.csv: line 7: expected a number in column z, got 'abc'``.

    Streaming: chunks of :data:`_CHUNK_LINES` lines are parsed by ``np.loadtxt`` into
    arrays; only a chunk that fails is read line by line, to name its first bad line.
    The toolpath's ``source_line`` is each row's line; ``rapid`` is all False (a CSV
    has no rapid moves); ``feed_mm_min`` the feed column or NaN.
    """
    file = str(path)
    if reference not in REFERENCES:
        raise ValueError(f"reference must be one of {REFERENCES}, got {reference!r}")
    if reference == "tip" and not (tool_radius is not None and tool_radius > 0):
        raise ValueError("reference 'tip' needs the ball radius")
    atol = tol.toolpath_axis_mm
    fh = open_toolpath_file(path)
    steps = StepArrays()
    try:
        with fh:
            lines = numbered_lines(fh, file)
            ncol = None
            header_line = seen = 0
            for lineno, text in lines:  # the header: the first line not blank nor a comment
                seen = lineno
                if not text.strip() or _is_comment(text):
                    continue
                cols = _header_cols(text)
                if cols is None:
                    raise InputError(file, f"line {lineno}", f"expected the header 'x,y,z,i,j,k' (or 'x,y,z,i,j,k,feed'), got {_short(text.strip())}")
                ncol, header_line = len(cols), lineno
                break
            if ncol is None:
                raise InputError(file, "line 1", "expected the header 'x,y,z,i,j,k', got an empty file" if seen == 0
                                 else "expected the header 'x,y,z,i,j,k', got an empty line" if seen == 1
                                 else "expected the header 'x,y,z,i,j,k', got only blank or comment lines")
            while True:
                chunk = list(itertools.islice(lines, _CHUNK_LINES))
                if not chunk:
                    break
                data = [(n, t) for n, t in chunk if t.strip() and not _is_comment(t)]
                if not data:
                    continue
                arr = _parse_chunk([t for _, t in data], atol, ncol)
                if arr is None:
                    arr = np.array([_check_row(t.split(","), file, n, atol, ncol) for n, t in data], dtype=float).reshape(-1, ncol)
                block = np.zeros((len(arr), StepArrays.COLS))
                block[:, :6] = arr[:, :6]
                block[:, 6] = arr[:, 6] if ncol == 7 else np.nan
                block[:, 7] = [n for n, _ in data]
                steps.add_block(block)
    except OSError as exc:
        raise InputError(file, None, f"cannot read file ({exc.strerror or exc})") from None
    if len(steps) == 0:
        raise InputError(file, f"line {header_line + 1}", "expected at least one row x,y,z,i,j,k after the header, got none")
    return finish_toolpath(steps.array(), file, reference, tool_radius, tol, rapid=False)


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
        from .apt import read_apt_file

        return read_apt_file(path, reference=reference, tool_radius=tool_radius, tol=tol)
    from .heidenhain import read_heidenhain_file

    return read_heidenhain_file(path, reference=reference, tool_radius=tool_radius, tol=tol)


def _cl_toolpath(data, file):
    return Toolpath(cl=data[:, :3], axis=data[:, 3:6], pass_index=np.zeros(len(data), np.int64),
                    source=file)


def write_cl_file(path, toolpath: Toolpath) -> None:
    """Write ``toolpath`` as a CL file; floats at repr precision (``%.17g``), so
    :func:`read_cl_file` gives back the same numbers bit for bit. A ``feed`` column is
    written when the toolpath has a feed on any step (empty where it has none); a CSV
    cannot say rapid."""
    data = np.hstack([np.asarray(toolpath.cl, float), np.asarray(toolpath.axis, float)])
    feed = getattr(toolpath, "feed_mm_min", None)
    with_feed = feed is not None and bool(np.isfinite(feed).any())
    path = Path(path)
    tmp = path.with_name(path.name + ".part")
    with open(tmp, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(",".join(CL_FEED_HEADER if with_feed else CL_HEADER) + "\n")
        if not with_feed:
            np.savetxt(fh, data, fmt="%.17g", delimiter=",")
        else:  # a step without a feed is an empty field
            for a in range(0, len(data), _CHUNK_LINES):
                rows = data[a:a + _CHUNK_LINES].tolist()
                fr = np.asarray(feed[a:a + _CHUNK_LINES], float).tolist()
                fh.write("".join(",".join("%.17g" % v for v in r) + "," + ("%.17g" % f if math.isfinite(f) else "") + "\n"
                                 for r, f in zip(rows, fr)))
    tmp.replace(path)
