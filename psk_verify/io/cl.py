"""CL files (SPEC 8): the reader and the writer of a toolpath as ``x,y,z,i,j,k`` rows.

A CL file is the edge where a toolpath comes in from CAM: one header line
``x,y,z,i,j,k``, then one row per step, the ball centre CL and the unit tool axis t
(tip -> spindle) in the workpiece frame P, mm. :func:`read_cl_file` gives the domain a
:class:`~psk_verify.geometry.toolpath.Toolpath` record, or an
:class:`~psk_verify.errors.InputError` naming the file and the 1-based line;
:func:`write_cl_file` writes one back at repr precision. (The toolpath record and the
raster stay in :mod:`psk_verify.geometry.toolpath`, which reads no files.)
"""
from __future__ import annotations

import io
import itertools
import math
import os
import stat
import warnings

import numpy as np

from .atomic import write_atomic
from ..errors import InputError
from ..geometry.toolpath import Toolpath
from ..tolerances import DEFAULT_TOLERANCES

__all__ = ["read_cl_file", "write_cl_file", "CL_HEADER"]

CL_HEADER = ("x", "y", "z", "i", "j", "k")


def _header_ok(line: str) -> bool:
    return tuple(f.strip() for f in line.rstrip("\r\n").split(",")) == CL_HEADER


def _short(text: str) -> str:
    """``repr`` of a field or header as echoed in a message: at most 60 characters."""
    r = repr(text)
    return r if len(r) <= 60 else r[:57] + "..."


def _check_row(fields, file, lineno, tol):
    """Parse one data row; raise InputError naming the file and the 1-based line."""
    where = f"line {lineno}"
    if len(fields) != 6:
        raise InputError(file, where, f"expected 6 comma-separated numbers x,y,z,i,j,k, got {len(fields)} field{'s' * (len(fields) != 1)}")
    vals = []
    for name, f in zip(CL_HEADER, fields):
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
        vals.append(x)
    norm = math.sqrt(vals[3] ** 2 + vals[4] ** 2 + vals[5] ** 2)
    if not abs(norm - 1.0) <= tol:
        raise InputError(file, where, f"expected a unit tool axis (i, j, k) with | |t| - 1 | <= {tol:g}, got |t| = {norm:.9g}")
    return vals


_CHUNK_LINES = 65536


def _parse_chunk(lines, tol):
    """Fast parse of a list of data lines; None if anything is wrong with them."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            arr = np.loadtxt(lines, delimiter=",", comments=None, dtype=float, ndmin=2)
    except ValueError:
        return None
    if arr.size == 0:
        return arr.reshape(0, 6)
    if arr.shape[1] != 6 or not np.isfinite(arr).all() or not np.all(np.abs(arr[:, :3]) <= DEFAULT_TOLERANCES.max_abs_mm):
        return None
    norm = np.sqrt(np.einsum("ij,ij->i", arr[:, 3:], arr[:, 3:]))
    return arr if np.all(np.abs(norm - 1.0) <= tol) else None


def _scan(path, file, tol):
    """Chunked reading that names the first bad line: each chunk of 65,536 lines is
    parsed fast, and only a chunk that fails is read line by line."""
    out = []
    with open(path, "rb") as fh:
        fh.readline()  # the header, already checked
        lineno = 1  # lines consumed so far
        while True:
            raw = list(itertools.islice(fh, _CHUNK_LINES))
            if not raw:
                break
            lines = []
            for k, b in enumerate(raw):  # decoded line by line, so that a bad byte is named by its line
                try:
                    lines.append(b.decode("utf-8"))
                except UnicodeDecodeError as exc:
                    raise InputError(file, f"line {lineno + 1 + k}", f"not UTF-8 text (byte 0x{b[exc.start]:02x} at column {exc.start + 1})") from None
            arr = _parse_chunk(lines, tol)
            if arr is None:
                rows = [_check_row(line.rstrip("\r\n").split(","), file, lineno + 1 + k, tol)
                        for k, line in enumerate(lines) if line.strip()]
                arr = np.array(rows, dtype=float).reshape(-1, 6)
            out.append(arr)
            lineno += len(lines)
    return np.concatenate(out) if out else np.zeros((0, 6))


def _printable(name: str) -> str:
    """A file name as shown in a message: control characters escaped, so the error stays one line."""
    return name.encode("unicode_escape").decode("ascii") if not name.isprintable() else name


def read_cl_file(path) -> Toolpath:
    """Read a CL file (SPEC 8): header ``x,y,z,i,j,k``, one row per step.

    Each row: the ball centre CL and the unit tool axis t (tip -> spindle) in frame P,
    mm, six finite numbers with ``| |t| - 1 | <= Tolerances.unit_axis`` and
    ``|x|, |y|, |z| <= Tolerances.max_abs_mm`` (10 km). Spaces around
    fields are tolerated; blank lines are not rows. Any violation raises
    :class:`InputError` naming the file and the 1-based line (counting the header),
    e.g. ``cl.csv: line 7: expected a number in column z, got 'abc'``.

    Fast path: ``np.loadtxt`` streaming from the open file (memory ~ the result);
    on any problem the file is re-read in chunks, and the failing chunk line by
    line, to name the first bad line.
    """
    file = str(path)
    tol = DEFAULT_TOLERANCES.unit_axis
    if "\x00" in file:
        raise InputError(_printable(file), None, "a file name cannot contain a NUL byte")
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):  # /dev/zero or a FIFO would never end
            raise InputError(file, None, "not a regular file")
        fh = open(path, "rb")
    except OSError as exc:
        raise InputError(file, None, f"cannot read file ({exc.strerror or exc})") from None
    try:
        with fh:
            # the header is decoded alone: a text reader decodes 8 KB at a time, and a bad
            # byte on line 6 was reported on line 1 (issue 18)
            try:
                header = fh.readline(4096).decode("utf-8-sig")
            except UnicodeDecodeError:
                raise InputError(file, "line 1", "not UTF-8 text") from None
            if not header.strip():
                raise InputError(file, "line 1", "expected the header 'x,y,z,i,j,k', got an empty line"
                                 if header else "expected the header 'x,y,z,i,j,k', got an empty file")
            if not _header_ok(header):
                raise InputError(file, "line 1", f"expected the header 'x,y,z,i,j,k', got {_short(header.strip())}")
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", UserWarning)  # "input contained no data"
                    data = np.loadtxt(io.TextIOWrapper(fh, encoding="utf-8", newline=""), delimiter=",",
                                      comments=None, dtype=float, ndmin=2)
                fast_ok = data.shape[1] == 6 if data.size else True
            except (ValueError, UnicodeDecodeError):
                data, fast_ok = None, False
    except InputError:
        raise
    if fast_ok and data is not None:
        if data.size == 0:
            raise InputError(file, "line 2", "expected at least one row x,y,z,i,j,k after the header, got none")
        finite = np.isfinite(data).all() and bool(np.all(np.abs(data[:, :3]) <= DEFAULT_TOLERANCES.max_abs_mm))
        norm = np.sqrt(np.einsum("ij,ij->i", data[:, 3:], data[:, 3:]))
        unit = bool(np.all(np.abs(norm - 1.0) <= tol))
        if finite and unit:
            return _cl_toolpath(data, file)
    # slow path: name the first bad line
    try:
        rows = _scan(path, file, tol)
    except OSError as exc:
        raise InputError(file, None, f"cannot read file ({exc.strerror or exc})") from None
    if len(rows) == 0:
        raise InputError(file, "line 2", "expected at least one row x,y,z,i,j,k after the header, got none")
    return _cl_toolpath(rows, file)


def _cl_toolpath(data, file):
    return Toolpath(cl=data[:, :3], axis=data[:, 3:6], pass_index=np.zeros(len(data), np.int64),
                    source=file)


def write_cl_file(path, toolpath: Toolpath) -> None:
    """Write ``toolpath`` as a CL file; floats at repr precision (``%.17g``), so
    :func:`read_cl_file` gives back the same numbers bit for bit. Written whole or not
    at all (:func:`~psk_verify.io.atomic.write_atomic`): two writers never mix, a
    failure leaves no partial file."""
    data = np.hstack([np.asarray(toolpath.cl, float), np.asarray(toolpath.axis, float)])

    def write(fh) -> None:
        fh.write(",".join(CL_HEADER) + "\n")
        np.savetxt(fh, data, fmt="%.17g", delimiter=",")

    write_atomic(path, write)
