"""CL files (SPEC 8): the reader and the writer of a toolpath as ``x,y,z,i,j,k`` rows.

A CL file is the edge where a toolpath comes in from CAM: one header line
``x,y,z,i,j,k``, then one row per step, the ball centre CL and the unit tool axis t
(tip -> spindle) in the workpiece frame P, mm. :func:`read_cl_file` gives the domain a
:class:`~psk_verify.geometry.toolpath.Toolpath` record, or an
:class:`~psk_verify.errors.InputError` naming the file and the 1-based line;
:func:`write_cl_file` writes one back at repr precision. (The toolpath record and the
raster stay in :mod:`psk_verify.geometry.toolpath`, which reads no files.)

Since issue 13 one of three toolpath readers (:mod:`psk_verify.io.toolpath_files`
picks one), sharing :mod:`psk_verify.io.steps` with the APT and Heidenhain readers.
"""
from __future__ import annotations

import math
import warnings
import numpy as np

from .atomic import write_atomic
from ..errors import InputError
from ..geometry.toolpath import Toolpath
from ..tolerances import DEFAULT_TOLERANCES
from .steps import REFERENCES, StepArrays, finish_toolpath, line_chunks, open_toolpath_file

__all__ = ["read_cl_file", "write_cl_file", "CL_HEADER", "CL_FEED_HEADER"]

CL_HEADER = ("x", "y", "z", "i", "j", "k")


CL_FEED_HEADER = CL_HEADER + ("feed",)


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
    norm = math.hypot(vals[3], vals[4], vals[5])  # no overflow: 1e308 ** 2 raised OverflowError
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
    with np.errstate(over="ignore", invalid="ignore"):  # a huge component: inf, refused below by line
        norm = np.sqrt(np.einsum("ij,ij->i", arr[:, 3:6], arr[:, 3:6]))
    return arr if np.all(np.abs(norm - 1.0) <= tol) else None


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
    ncol = None
    header_line = seen = 0
    try:
        with fh:
            for first, lines in line_chunks(fh, file):
                seen = first + len(lines) - 1
                if ncol is None:  # the header: the first line neither blank nor a comment
                    for k, text in enumerate(lines):
                        if not text.strip() or _is_comment(text):
                            continue
                        cols = _header_cols(text)
                        if cols is None:
                            raise InputError(file, f"line {first + k}", f"expected the header 'x,y,z,i,j,k' (or 'x,y,z,i,j,k,feed'), got {_short(text.strip())}")
                        ncol, header_line = len(cols), first + k
                        lines, first = lines[k + 1:], first + k + 1
                        break
                    else:
                        continue
                for a in range(0, len(lines), _CHUNK_LINES):
                    part = lines[a:a + _CHUNK_LINES]
                    nums = np.arange(first + a, first + a + len(part))
                    rows = [k for k, t in enumerate(part) if not t.strip() or _is_comment(t)]
                    if rows:  # comments or blank lines: not rows
                        keep = np.ones(len(part), bool)
                        keep[rows] = False
                        part = [t for t, k in zip(part, keep) if k]
                        nums = nums[keep]
                    if not part:
                        continue
                    arr = _parse_chunk(part, atol, ncol)
                    if arr is None:
                        arr = np.array([_check_row(t.split(","), file, int(n), atol, ncol) for n, t in zip(nums, part)],
                                       dtype=float).reshape(-1, ncol)
                    block = np.empty((len(arr), StepArrays.COLS))
                    block[:, :6] = arr[:, :6]
                    block[:, 6] = arr[:, 6] if ncol == 7 else np.nan
                    block[:, 7] = nums
                    block[:, 8] = 0.0
                    steps.add_block(block)
    except OSError as exc:
        raise InputError(file, None, f"cannot read file ({exc.strerror or exc})") from None
    if ncol is None:
        raise InputError(file, "line 1", "expected the header 'x,y,z,i,j,k', got an empty file" if seen == 0
                         else "expected the header 'x,y,z,i,j,k', got an empty line" if seen == 1
                         else "expected the header 'x,y,z,i,j,k', got only blank or comment lines")
    if len(steps) == 0:
        raise InputError(file, f"line {header_line + 1}", "expected at least one row x,y,z,i,j,k after the header, got none")
    data = steps.array()
    del steps
    return finish_toolpath(data, file, reference, tool_radius, tol, rapid=False)


def _cl_toolpath(data, file):
    return Toolpath(cl=data[:, :3], axis=data[:, 3:6], pass_index=np.zeros(len(data), np.int64),
                    source=file)


def write_cl_file(path, toolpath: Toolpath) -> None:
    """Write ``toolpath`` as a CL file; floats at repr precision (``%.17g``), so
    :func:`read_cl_file` gives back the same numbers bit for bit. A ``feed`` column is
    written when the toolpath has a feed on any step (empty where it has none); a CSV
    cannot say rapid. Written whole or not at all
    (:func:`~psk_verify.io.atomic.write_atomic`)."""
    data = np.hstack([np.asarray(toolpath.cl, float), np.asarray(toolpath.axis, float)])
    feed = getattr(toolpath, "feed_mm_min", None)
    with_feed = feed is not None and bool(np.isfinite(feed).any())

    def write(fh) -> None:
        fh.write(",".join(CL_FEED_HEADER if with_feed else CL_HEADER) + "\n")
        if not with_feed:
            np.savetxt(fh, data, fmt="%.17g", delimiter=",")
            return
        for a in range(0, len(data), _CHUNK_LINES):  # a step without a feed is an empty field
            rows = data[a:a + _CHUNK_LINES].tolist()
            fr = np.asarray(feed[a:a + _CHUNK_LINES], float).tolist()
            fh.write("".join(",".join("%.17g" % v for v in r) + "," + ("%.17g" % f if math.isfinite(f) else "") + "\n"
                             for r, f in zip(rows, fr)))

    write_atomic(path, write)
