"""What the toolpath-file readers share (issue 13): the checked opening of a file, its lines
read in chunks, the steps gathered in numpy blocks, and the last step into a
:class:`~psk_verify.geometry.toolpath.Toolpath` (axes normalised, tips moved to centres).

Used by :mod:`psk_verify.io.cl` (CSV), :mod:`psk_verify.io.apt` and
:mod:`psk_verify.io.heidenhain`; :mod:`psk_verify.io.toolpath_files` picks among them.
"""
from __future__ import annotations

import math
import os
import stat

import numpy as np

from ..errors import InputError
from ..geometry.rotations import unit_axes
from ..geometry.toolpath import Toolpath

__all__ = ["REFERENCES", "STEP_BLOCK", "MAX_LINE_BYTES", "CHUNK_BYTES", "open_toolpath_file", "line_chunks",
           "numbered_lines", "StepArrays", "check_axis", "finish_toolpath", "number_text"]

REFERENCES = ("centre", "tip")
"""``[toolpath] reference``: what a file's coordinates are, the ball centre CL or the tool
tip (CL = tip + R t)."""

STEP_BLOCK = 65536
"""Rows per numpy block of :class:`StepArrays`."""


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

CHUNK_BYTES = 1 << 22
"""Toolpath files are read 4 MiB at a time: memory is one chunk and its lines, whatever
the file's size."""


def _decode(parts, file, first):
    """The byte lines ``parts`` (line ``first`` is the first) as text lines; a bad byte is
    named by its line."""
    try:
        text = b"\n".join(parts).decode("utf-8")
    except UnicodeDecodeError:
        for k, b in enumerate(parts):
            try:
                b.decode("utf-8")
            except UnicodeDecodeError as exc:
                raise InputError(file, f"line {first + k}", f"not UTF-8 text (byte 0x{b[exc.start]:02x} at column {exc.start + 1})") from None
        raise  # pragma: no cover - a join of valid lines is valid
    if first == 1 and text.startswith("\ufeff"):  # a UTF-8 byte-order mark
        text = text[1:]
    return text.replace("\r\n", "\n").split("\n")


def line_chunks(fh, file, chunk_bytes: int | None = None):
    """``(first, lines)`` for the open binary file ``fh``: the text lines of each chunk of
    about :data:`CHUNK_BYTES` (``\n`` or ``\r\n`` ends stripped; a BOM on line 1
    dropped) and the 1-based number of the first. A line over :data:`MAX_LINE_BYTES` or
    not UTF-8 is an InputError naming it."""
    size = CHUNK_BYTES if chunk_bytes is None else chunk_bytes
    carry = b""
    lineno = 1
    while True:
        buf = fh.read(size)
        if not buf:
            if carry:
                if len(carry) > MAX_LINE_BYTES:
                    raise InputError(file, f"line {lineno}", f"a line longer than {MAX_LINE_BYTES} bytes")
                lines = _decode([carry], file, lineno)
                yield lineno, [lines[0].rstrip("\r")]
            return
        parts = (carry + buf).split(b"\n")
        carry = parts.pop()
        if parts and max(map(len, parts)) > MAX_LINE_BYTES:
            k = next(k for k, p in enumerate(parts) if len(p) > MAX_LINE_BYTES)
            raise InputError(file, f"line {lineno + k}", f"a line longer than {MAX_LINE_BYTES} bytes")
        if len(carry) > MAX_LINE_BYTES:
            raise InputError(file, f"line {lineno + len(parts)}", f"a line longer than {MAX_LINE_BYTES} bytes")
        if parts:
            yield lineno, _decode(parts, file, lineno)
            lineno += len(parts)


def numbered_lines(fh, file):
    """``(lineno, text)`` of each line of the open binary file ``fh``, 1-based (read by
    :func:`line_chunks`). Lazy: memory is one chunk, whatever the file's size."""
    for first, lines in line_chunks(fh, file):
        yield from enumerate(lines, start=first)


class StepArrays:
    """The steps of a toolpath file as read, gathered in numpy blocks of
    :data:`STEP_BLOCK` rows (never a Python list per step): columns x, y, z, i, j, k
    (mm, the file's point and axis), feed (mm/min, NaN = none), line (1-based), rapid
    (0/1)."""

    COLS = 9

    def __init__(self):
        self._blocks: list[np.ndarray] = []
        self._buf = np.empty((STEP_BLOCK, self.COLS))
        self._k = 0

    def add(self, row) -> None:
        if self._k == len(self._buf):
            self._blocks.append(self._buf)
            self._buf = np.empty((STEP_BLOCK, self.COLS))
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
    norm = math.hypot(i, j, k)  # no overflow for huge components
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
    with np.errstate(over="ignore", invalid="ignore"):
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




def number_text(v: float) -> str:
    """Shortest positional text that reads back as the same float (no exponent: APT
    and Heidenhain controllers read none), for the writers."""
    return np.format_float_positional(float(v), unique=True, trim="-")
