"""APT / CLDATA toolpath files (``.apt``, ``.cls``): the reader and a writer (issue 13).

What CAM posts for 5-axis finishing: one statement per record, ``WORD/arg,arg,...``,
``$$`` starting a comment, a ``$`` at the end of a line continuing the record on the
next line. The reader is strict: it handles the words listed in :data:`MOTION_WORDS`
and :data:`NO_MOTION_WORDS`, and refuses every other word by name and line (``CIRCLE``,
``CYCLE``, ``CUTCOM``, a non-identity ``TRACUT`` or ``CSYS``, anything unknown): a word
skipped would be a motion, a frame or a compensation the check never saw.

Words (case-insensitive; numbers as Python reads them, no ``_``, finite):

``UNITS/MM`` | ``UNITS/INCHES``
    lengths (and a ``FEDRAT`` without a unit) in mm or inches (x 25.4) from here on.
``MULTAX/ON`` | ``MULTAX/OFF`` | ``MULTAX``
    multi-axis GOTOs (6 values) allowed; OFF: a 6-value GOTO is refused.
``TLAXIS/i,j,k``
    the modal tool axis (initially +z, APT's default).
``CUTTER/d,r[,e,f,a,b,h]``
    must be the case's ball end: ``r = d/2 = [tool] radius`` (within
    :data:`CUTTER_TOLERANCE_MM`), ``e = a = b = 0``, ``f = r`` when given.
``FEDRAT/f[,MMPM|IPM]`` (or ``FEDRAT/MMPM|IPM,f``)
    the modal feed rate, > 0; without a unit in the ``UNITS`` of the file (mm/min or
    in/min).
``RAPID``
    one-shot, as APT: the next motion (GOTO or FROM) is a rapid move.
``GOTO/x,y,z[,i,j,k]``
    a step; the 3-value form keeps the modal axis, the 6-value form sets it.
``FROM/x,y,z[,i,j,k]``
    the start point: a step too (the machine must reach it), a positioning move (rapid).
``TRACUT/NOMORE``, ``TRACUT/<12 numbers>``, ``CSYS/<12 numbers>``
    accepted only as the identity (``NOMORE`` or the 3x4 matrix ``[I | 0]``).
"""
from __future__ import annotations

import math
import re
import numpy as np

from .atomic import write_atomic
from ..errors import InputError
from ..geometry.toolpath import Toolpath
from ..tolerances import DEFAULT_TOLERANCES
from .steps import StepArrays, check_axis, finish_toolpath, number_text, numbered_lines, open_toolpath_file

__all__ = ["read_apt_file", "write_apt_file", "MOTION_WORDS", "NO_MOTION_WORDS", "CUTTER_TOLERANCE_MM"]

MOTION_WORDS = ("UNITS", "MULTAX", "TLAXIS", "CUTTER", "FEDRAT", "RAPID", "GOTO", "FROM", "TRACUT", "CSYS")
"""The words the reader interprets."""

NO_MOTION_WORDS = ("PARTNO", "PPRINT", "MACHIN", "SPINDL", "COOLNT", "LOADTL", "SELCTL", "FINI", "END", "STOP", "OPSTOP")
"""Words accepted and ignored: text, spindle, coolant, tool change, program end. None
moves the tool or changes a frame (``LOADTL`` loads the tool that ``CUTTER`` describes)."""

REFUSED = {
    "CIRCLE": "circular interpolation is not supported: post the arc as GOTO points",
    "CYCLE": "canned cycles are not supported",
    "CUTCOM": "cutter compensation is not supported: the file must give the compensated path",
    "INSERT": "raw controller code cannot be checked",
}

CUTTER_TOLERANCE_MM = 1.0e-3
"""``CUTTER`` matches ``[tool] radius`` when ``|d/2 - R|``, ``|r - R|`` (and the other
parameters' deviations) are at most this (a micron: a CAM post prints 4 decimals)."""

_WORD = re.compile(r"[A-Z][A-Z0-9_]*\Z")
_UNITS = {"MM": 1.0, "INCHES": 25.4, "INCH": 25.4}
_FEED_UNITS = {"MMPM": 1.0, "IPM": 25.4}


def _statements(lines, file, last=None):
    """``(lineno, text)`` of each record: ``$$`` comments dropped, ``$`` continuations
    joined, the line being the record's first. ``last[0]`` is set to each line's number
    as it is read (the file's last line at the end)."""
    pending: list[str] = []
    start = 0
    for lineno, text in lines:
        if last is not None:
            last[0] = lineno
        t = text.split("$$", 1)[0].strip()
        if t.endswith("$"):
            if not pending:
                start = lineno
            pending.append(t[:-1])
            continue
        if pending:
            t = "".join(pending) + t
            ln = start
            pending = []
        else:
            ln = lineno
        if t.strip():
            yield ln, t.strip()
    if pending:
        raise InputError(file, f"line {start}", "the record is continued ($) past the end of the file")


def _number(text, file, ln, word, k):
    s = text.strip()
    try:
        if "_" in s or not s or not s.isascii():  # float() reads "1_0" and Arabic-Indic digits; APT does not
            raise ValueError
        x = float(s)
    except ValueError:
        raise InputError(file, f"line {ln}", f"{word}: expected a number as value {k + 1}, got {s[:40]!r}") from None
    if not math.isfinite(x):
        raise InputError(file, f"line {ln}", f"{word}: expected a finite number as value {k + 1}, got {s[:40]!r}")
    return x


def _numbers(args, file, ln, word):
    """The values of a record as numbers: one ``float`` each when the record is plain
    ASCII without ``_`` and all are finite, else value by value to name the bad one."""
    try:
        if all(a.isascii() and "_" not in a for a in args):
            vals = [float(a) for a in args]
            if all(map(math.isfinite, vals)):
                return vals
    except ValueError:
        pass
    return [_number(a, file, ln, word, k) for k, a in enumerate(args)]


def _identity(vals) -> bool:
    ref = (1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0)
    return len(vals) == 12 and all(abs(a - b) <= 1e-9 for a, b in zip(vals, ref))


def read_apt_file(path, *, reference: str, tool_radius: float | None, tol=DEFAULT_TOLERANCES) -> Toolpath:
    """Read an APT/CLDATA file (module docstring) into a :class:`Toolpath`.

    ``reference``: ``"centre"`` (the GOTO points are ball centres) or ``"tip"`` (tool
    tips; CL = tip + R t). ``tool_radius``: the case's ball radius R (``CUTTER`` is
    checked against it; None skips that check, and "tip" then cannot be used). Per step:
    ``source_line`` (the record's first line), ``rapid`` (RAPID before it, or FROM),
    ``feed_mm_min`` (the modal FEDRAT in mm/min, NaN before any and on rapid moves).
    Every error is an :class:`InputError` naming the file and the 1-based line.
    Streaming: lines are read one at a time, steps stored in numpy blocks.
    """
    file = str(path)
    if reference == "tip" and tool_radius is None:
        raise ValueError("reference 'tip' needs the ball radius")
    atol = tol.toolpath_axis_mm
    lim = tol.max_abs_mm
    scale = 1.0
    multax = True  # a 6-value GOTO is allowed unless MULTAX/OFF says otherwise
    axis = (0.0, 0.0, 1.0)
    feed = math.nan
    rapid_next = False
    steps = StepArrays()
    last = [0]
    fh = open_toolpath_file(path)
    try:
        with fh:
            for ln, stmt in _statements(numbered_lines(fh, file), file, last):
                head, sep, rest = stmt.partition("/")
                word = head.strip().upper()
                where = f"line {ln}"
                if not _WORD.match(word):
                    raise InputError(file, where, f"expected an APT record WORD/values, got {stmt[:40]!r}")
                args = [a.strip() for a in rest.split(",")] if sep else []
                if word in ("GOTO", "FROM"):
                    vals = _numbers(args, file, ln, word)
                    if len(vals) not in (3, 6):
                        raise InputError(file, where, f"{word}: expected x,y,z or x,y,z,i,j,k, got {len(vals)} values")
                    if len(vals) == 6:
                        if not multax:
                            raise InputError(file, where, f"{word}: a tool axis (6 values) under MULTAX/OFF")
                        check_axis(file, ln, vals[3], vals[4], vals[5], atol)
                        axis = (vals[3], vals[4], vals[5])
                    x, y, z = (v * scale for v in vals[:3])
                    if not max(abs(x), abs(y), abs(z)) <= lim:
                        raise InputError(file, where, f"{word}: expected coordinates within +-{lim:g} mm")
                    rapid = rapid_next or word == "FROM"
                    steps.add((x, y, z, axis[0], axis[1], axis[2], math.nan if rapid else feed, ln, 1.0 if rapid else 0.0))
                    rapid_next = False
                elif word == "RAPID":
                    if args:
                        raise InputError(file, where, f"RAPID: expected no values, got {rest.strip()[:40]!r}")
                    rapid_next = True
                elif word == "FEDRAT":
                    units = [a.upper() for a in args if a.upper() in _FEED_UNITS]
                    nums = [a for a in args if a.upper() not in _FEED_UNITS]
                    if len(nums) != 1 or len(units) > 1:
                        raise InputError(file, where, f"FEDRAT: expected f[,MMPM|IPM], got {rest.strip()[:40]!r}")
                    f = _number(nums[0], file, ln, word, 0)
                    if not 0 < f <= lim:
                        raise InputError(file, where, f"FEDRAT: expected a feed rate > 0, got {nums[0]!r}")
                    feed = f * (_FEED_UNITS[units[0]] if units else scale)
                elif word == "UNITS":
                    u = args[0].upper() if len(args) == 1 else None
                    if u not in _UNITS:
                        raise InputError(file, where, f"UNITS: expected MM or INCHES, got {rest.strip()[:40]!r}")
                    scale = _UNITS[u]
                elif word == "MULTAX":
                    u = args[0].upper() if len(args) == 1 else ("ON" if not args else None)
                    if u not in ("ON", "OFF"):
                        raise InputError(file, where, f"MULTAX: expected ON or OFF, got {rest.strip()[:40]!r}")
                    multax = u == "ON"
                elif word == "TLAXIS":
                    vals = _numbers(args, file, ln, word)
                    if len(vals) != 3:
                        raise InputError(file, where, f"TLAXIS: expected i,j,k, got {rest.strip()[:40]!r}")
                    check_axis(file, ln, *vals, atol)
                    axis = tuple(vals)
                elif word == "CUTTER":
                    _check_cutter(_numbers(args, file, ln, word), scale, tool_radius, file, ln)
                elif word in ("TRACUT", "CSYS"):
                    if word == "TRACUT" and len(args) == 1 and args[0].upper() == "NOMORE":
                        continue
                    if not _identity(_numbers(args, file, ln, word)):
                        raise InputError(file, where, f"{word}: a transformation other than the identity is not supported "
                                                      "(post the toolpath in the workpiece frame)")
                elif word in NO_MOTION_WORDS:
                    continue
                elif word in REFUSED:
                    raise InputError(file, where, f"{word}: {REFUSED[word]} (refused, not skipped)")
                else:
                    raise InputError(file, where, f"{word}: not a word this reader handles (refused, not skipped)")
    except OSError as exc:
        raise InputError(file, None, f"cannot read file ({exc.strerror or exc})") from None
    if len(steps) == 0:
        raise InputError(file, f"line {max(last[0], 1)}", "the end of the file, and no GOTO or FROM: the file has no steps")
    return finish_toolpath(steps.array(), file, reference, tool_radius, tol)


def _check_cutter(vals, scale, R, file, ln):
    """``CUTTER/d,r,e,f,a,b,h`` against the ball end of radius R."""
    where = f"line {ln}"
    if not vals:
        raise InputError(file, where, "CUTTER: expected d,r[,e,f,a,b,h]")
    if len(vals) > 7:
        raise InputError(file, where, f"CUTTER: expected at most 7 values d,r,e,f,a,b,h, got {len(vals)}")
    d = vals[0] * scale
    r = vals[1] * scale if len(vals) > 1 else 0.0
    tolc = CUTTER_TOLERANCE_MM
    if not abs(r - d / 2) <= tolc:
        raise InputError(file, where, f"CUTTER: d = {d:g} mm, r = {r:g} mm is not a ball end (r = d/2); psk_verify checks ball-end tools")
    if R is not None and not abs(d / 2 - R) <= tolc:
        raise InputError(file, where, f"CUTTER: a ball of radius {d / 2:g} mm, but [tool] radius = {R:g} mm")
    extra = dict(zip("efab", [v * scale if k < 2 else v for k, v in enumerate(vals[2:6])]))
    expected = {"e": 0.0, "f": r, "a": 0.0, "b": 0.0}
    for k, v in extra.items():
        if not abs(v - expected[k]) <= tolc:
            raise InputError(file, where, f"CUTTER: {k} = {v:g}, a ball end has {k} = {expected[k]:g}")


def write_apt_file(path, toolpath: Toolpath, *, tool_radius: float, reference: str = "centre",
                   partno: str = "PSK_VERIFY") -> None:
    """Write ``toolpath`` as APT/CLDATA that :func:`read_apt_file` reads back: ``UNITS/MM``,
    ``MULTAX/ON``, ``CUTTER/2R,R``, then a 6-value ``GOTO`` per step (``RAPID`` before a
    rapid step, ``FEDRAT/f,MMPM`` where the feed changes). ``reference = "tip"`` writes
    tool tips ``CL - R t``. Numbers at full precision (shortest round-trip text), so
    reading back gives the same centres (for "tip", to rounding: ~1e-15 mm). Written
    whole or not at all (:func:`~psk_verify.io.atomic.write_atomic`)."""
    R = float(tool_radius)
    cl = np.asarray(toolpath.cl, float)
    ax = np.asarray(toolpath.axis, float)
    pts = cl - R * ax if reference == "tip" else cl
    feed = toolpath.feed_mm_min
    rapid = toolpath.rapid

    def write(fh) -> None:
        fh.write(f"$$ written by psk_verify (reference = {reference})\n")
        fh.write(f"PARTNO/{partno}\nUNITS/MM\nMULTAX/ON\nCUTTER/{number_text(2 * R)},{number_text(R)}\n")
        last = math.nan
        for n in range(len(cl)):
            if rapid is not None and rapid[n]:
                fh.write("RAPID\n")
            elif feed is not None and math.isfinite(feed[n]) and feed[n] != last:
                fh.write(f"FEDRAT/{number_text(feed[n])},MMPM\n")
                last = float(feed[n])
            fh.write("GOTO/" + ",".join(number_text(v) for v in (*pts[n], *ax[n])) + "\n")
        fh.write("FINI\n")

    write_atomic(path, write)
