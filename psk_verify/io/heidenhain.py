"""Heidenhain conversational programs with vector blocks (``.h``): reader and writer (issue 13).

The form CAM posts for 5-axis finishing on a TNC: ``LN X.. Y.. Z.. [NX.. NY.. NZ..] TX.. TY..
TZ.. [F..|FMAX] [M..]``, one block per line, optionally numbered (``12 LN ...``). The
reader follows the controller's modal rules:

* ``X``, ``Y``, ``Z`` missing from a block keep their previous value; a move made
  before all three are known (``L Z+100 FMAX`` first: from wherever the machine
  stands) is not a step and is counted in the notes, "not checked"; ``TX TY TZ``
  missing keep the previous tool axis (initially +z); ``NX NY NZ`` (the surface normal, for 3D tool compensation) are read and
  checked (all three or none, unit within ``toolpath_axis_mm``) but not used;
* ``F`` is modal (mm/min); ``FMAX`` is a rapid move for its own block only (the TNC
  returns to the last programmed F after it); ``F`` before any is NaN;
* ``L X.. Y.. Z..`` (a straight line without vectors) keeps the modal tool axis;
* ``R0`` is accepted; ``RL``/``RR`` (radius compensation) are refused;
* ``BEGIN PGM name MM`` / ``END PGM``: inch programs (``INCH``) are refused; after
  ``END PGM`` only blank or comment lines may follow;
* ``M128`` and ``FUNCTION TCPM`` (tool centre point management) are noted in the
  toolpath's ``notes`` (summary.json): the points are read as tool points in the
  workpiece frame, which is what TCPM makes the controller do; ``M129`` and
  ``FUNCTION RESET TCPM`` likewise;
* ``;`` starts a comment; a block ``* ...`` is a structure comment; ``TOOL CALL`` is
  accepted (the tool is the case's ``[tool]``);
* M functions other than :data:`ACCEPTED_M` and every other block (``CYCL``, ``CC``,
  ``C``, ``CR``, ``CT``, ``PLANE``, ``IX`` incremental words, ...) are refused by name
  and line, never skipped.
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

__all__ = ["read_heidenhain_file", "write_heidenhain_file", "ACCEPTED_M"]

ACCEPTED_M = (0, 1, 2, 3, 4, 5, 6, 8, 9, 13, 14, 30, 126, 127, 128, 129)
"""M functions accepted: program stop/end, spindle, coolant, tool change, shortest-path
rotary traverse (M126/M127) and TCPM on/off (M128/M129, noted). Any other (M91/M92
machine coordinates, M140 retract...) is refused."""

_TOKEN = re.compile(r"(NX|NY|NZ|TX|TY|TZ|X|Y|Z|F|M|R)(.*)\Z")
_NUMBER = re.compile(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)\Z")


_N = r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)"
_FAST_LN = re.compile(
    rf"\s*(?:[0-9]+\s+)?LN(?:\s+X(?P<X>{_N}))?(?:\s+Y(?P<Y>{_N}))?(?:\s+Z(?P<Z>{_N}))?"
    rf"(?:\s+NX(?P<NX>{_N})\s+NY(?P<NY>{_N})\s+NZ(?P<NZ>{_N}))?"
    rf"(?:\s+TX(?P<TX>{_N})\s+TY(?P<TY>{_N})\s+TZ(?P<TZ>{_N}))?"
    rf"(?:\s+(?:F(?P<F>{_N})|(?P<FMAX>FMAX)))?(?:\s+R0)?\s*(?:;.*)?\Z")
"""The LN block as posts write it (upper case, words in this order, no M function): read
by one match; any other block goes through the general word-by-word parse, whose rules
it follows (``test_fast_ln_path_agrees_with_the_general_parse``)."""


def _m_number(text: str) -> int | None:
    """The number of an M function's digits, None if they are not 1 to 4 ASCII digits."""
    return int(text) if 1 <= len(text) <= 4 and text.isascii() and text.isdigit() else None


def _value(tok, text, file, ln):
    if not _NUMBER.match(text):
        raise InputError(file, f"line {ln}", f"{tok}: expected a number, got {text[:40]!r}")
    return float(text)


def read_heidenhain_file(path, *, reference: str, tool_radius: float | None, tol=DEFAULT_TOLERANCES) -> Toolpath:
    """Read a Heidenhain program of ``L``/``LN`` blocks (module docstring) into a :class:`Toolpath`.

    ``reference``: ``"centre"`` or ``"tip"`` (CL = tip + R t). Per step: ``source_line``
    (the block's line), ``rapid`` (``FMAX``), ``feed_mm_min`` (modal F, NaN before any
    and on FMAX blocks). Every error is an :class:`InputError` naming the file and the
    1-based line. Streaming: one line at a time, steps in numpy blocks.
    """
    file = str(path)
    if reference == "tip" and tool_radius is None:
        raise ValueError("reference 'tip' needs the ball radius")
    atol = tol.toolpath_axis_mm
    lim = tol.max_abs_mm
    pos = [None, None, None]
    axis = (0.0, 0.0, 1.0)
    feed = math.nan
    ended = False
    begun = False
    notes: list[str] = []
    steps = StepArrays()

    noted: set[str] = set()
    unknown: list[int] = []  # lines of moves made before X, Y and Z were all programmed
    last_line = 0

    def note_tcpm(on: bool, what: str, ln: int):
        if what in noted:  # the first of each: a post may repeat M128 on every block
            return
        noted.add(what)
        notes.append(f"{file}: line {ln}: {what} (tool centre point management {'on' if on else 'off'}): "
                     "the points are read as tool points in the workpiece frame, as TCPM has the controller move them")

    fh = open_toolpath_file(path)
    try:
        with fh:
            for ln, raw in numbered_lines(fh, file):
                last_line = ln
                m = None if ended else _FAST_LN.match(raw)
                if m is not None:  # the common LN block, by one match
                    g = m.groupdict()
                    for k, name in enumerate("XYZ"):
                        if g[name] is not None:
                            v = float(g[name])
                            if not abs(v) <= lim:
                                raise InputError(file, f"line {ln}", f"{name}: expected a coordinate within +-{lim:g} mm")
                            pos[k] = v
                    if g["NX"] is not None:
                        check_axis(file, ln, float(g["NX"]), float(g["NY"]), float(g["NZ"]), atol, what="surface normal (NX NY NZ)")
                    if g["TX"] is not None:
                        vec = (float(g["TX"]), float(g["TY"]), float(g["TZ"]))
                        check_axis(file, ln, *vec, atol, what="tool axis (TX TY TZ)")
                        axis = vec
                    rapid = g["FMAX"] is not None
                    if g["F"] is not None:
                        f = float(g["F"])
                        if not 0 < f <= lim:
                            raise InputError(file, f"line {ln}", f"F: expected a feed rate > 0 mm/min, got {f:g}")
                        feed = f
                    if None in pos:
                        unknown.append(ln)
                        continue
                    steps.add((pos[0], pos[1], pos[2], axis[0], axis[1], axis[2], math.nan if rapid else feed, ln,
                               1.0 if rapid else 0.0))
                    continue
                text = raw.split(";", 1)[0].strip()
                if not text:
                    continue
                where = f"line {ln}"
                toks = text.split()
                if toks[0].isascii() and toks[0].isdigit():  # the block number
                    toks = toks[1:]
                    if not toks:
                        continue
                if toks[0].startswith("*"):
                    continue
                if ended:
                    raise InputError(file, where, f"a block after END PGM: {text[:40]!r}")
                head = toks[0].upper()
                up = [t.upper() for t in toks]
                if head == "BEGIN" and up[1:2] == ["PGM"]:
                    if begun or len(steps):
                        raise InputError(file, where, "BEGIN PGM: a second program start")
                    if len(up) < 4 or up[-1] not in ("MM", "INCH"):
                        raise InputError(file, where, "BEGIN PGM: expected BEGIN PGM <name> MM")
                    if up[-1] == "INCH":
                        raise InputError(file, where, "BEGIN PGM ... INCH: inch programs are not supported (post in MM)")
                    begun = True
                    continue
                if head == "END" and up[1:2] == ["PGM"]:
                    ended = True
                    continue
                if head == "TOOL" and up[1:2] == ["CALL"]:
                    continue
                if head == "FUNCTION":
                    if up[1:2] == ["TCPM"]:
                        note_tcpm(True, "FUNCTION TCPM", ln)
                        continue
                    if up[1:3] == ["RESET", "TCPM"]:
                        note_tcpm(False, "FUNCTION RESET TCPM", ln)
                        continue
                    raise InputError(file, where, f"{' '.join(toks[:2])}: not a block this reader handles (refused, not skipped)")
                if head in ("L", "LN"):
                    got: dict[str, float] = {}
                    rapid = False
                    for tok, t in zip(toks[1:], up[1:]):
                        if t == "FMAX":
                            rapid = True
                            continue
                        if t == "R0":
                            continue
                        if t in ("RL", "RR"):
                            raise InputError(file, where, f"{tok}: radius compensation is not supported (post the compensated path)")
                        m = _TOKEN.match(t)
                        if m is None or m.group(1) == "R":
                            raise InputError(file, where, f"{tok}: not a word of an {head} block this reader handles (refused, not skipped)")
                        name, val = m.group(1), m.group(2)
                        if head == "L" and name[0] in "NT":
                            raise InputError(file, where, f"{tok}: vectors belong to LN blocks, not L")
                        if name == "M":
                            if _m_number(val) not in ACCEPTED_M:
                                raise InputError(file, where, f"{tok}: an M function this reader does not handle (refused, not skipped)")
                            if int(val) in (128, 129):
                                note_tcpm(int(val) == 128, f"M{int(val)}", ln)
                            continue
                        if name in got or (name == "F" and rapid):
                            raise InputError(file, where, f"{tok}: {name} given twice in one block")
                        got[name] = _value(tok, val, file, ln)
                    if "F" in got:
                        if rapid:
                            raise InputError(file, where, "F and FMAX in one block")
                        if not 0 < got["F"] <= lim:
                            raise InputError(file, where, f"F: expected a feed rate > 0 mm/min, got {got['F']:g}")
                        feed = got["F"]
                    for k, name in enumerate("XYZ"):
                        if name in got:
                            if not abs(got[name]) <= lim:
                                raise InputError(file, where, f"{name}: expected a coordinate within +-{lim:g} mm")
                            pos[k] = got[name]
                    for v in ("N", "T"):
                        have = [f"{v}{c}" in got for c in "XYZ"]
                        if any(have) and not all(have):
                            raise InputError(file, where, f"{v}X {v}Y {v}Z: give all three or none")
                        if all(have):
                            vec = tuple(got[f"{v}{c}"] for c in "XYZ")
                            check_axis(file, ln, *vec, atol, what="tool axis (TX TY TZ)" if v == "T" else "surface normal (NX NY NZ)")
                            if v == "T":
                                axis = vec
                    if None in pos:  # a move from the unknown position the program starts at
                        unknown.append(ln)
                        continue
                    steps.add((pos[0], pos[1], pos[2], axis[0], axis[1], axis[2], math.nan if rapid else feed, ln,
                               1.0 if rapid else 0.0))
                    continue
                if all(re.fullmatch(r"M[0-9]+", t) for t in up):  # a block of M functions only
                    for t in up:
                        if _m_number(t[1:]) not in ACCEPTED_M:
                            raise InputError(file, where, f"{t}: an M function this reader does not handle (refused, not skipped)")
                        if int(t[1:]) in (128, 129):
                            note_tcpm(int(t[1:]) == 128, t, ln)
                    continue
                raise InputError(file, where, f"{toks[0]}: not a block this reader handles (refused, not skipped)")
    except OSError as exc:
        raise InputError(file, None, f"cannot read file ({exc.strerror or exc})") from None
    if unknown:
        notes.append(f"{file}: line {unknown[0]}: {len(unknown)} move(s) before X, Y and Z were all programmed "
                     "(from the position the program starts at, which the file does not give): not steps, not checked")
    if len(steps) == 0:
        raise InputError(file, f"line {max(last_line, 1)}", "the end of the file, and no L or LN block with X, Y and Z known: the program has no steps")
    return finish_toolpath(steps.array(), file, reference, tool_radius, tol, notes=tuple(notes))


def _signed(v: float) -> str:
    t = number_text(v)
    return t if t.startswith("-") else "+" + t


def write_heidenhain_file(path, toolpath: Toolpath, *, tool_radius: float, reference: str = "centre",
                          name: str = "PSK_VERIFY") -> None:
    """Write ``toolpath`` as a Heidenhain program :func:`read_heidenhain_file` reads back:
    ``BEGIN PGM``, ``M128``, one numbered ``LN X Y Z TX TY TZ`` block per step (``FMAX``
    on rapid steps, ``F`` where the feed changes), ``END PGM``. ``reference = "tip"``
    writes tool tips ``CL - R t``. Full precision (shortest round-trip text); written whole
    or not at all (:func:`~psk_verify.io.atomic.write_atomic`)."""
    R = float(tool_radius)
    cl = np.asarray(toolpath.cl, float)
    ax = np.asarray(toolpath.axis, float)
    pts = cl - R * ax if reference == "tip" else cl
    feed = toolpath.feed_mm_min
    rapid = toolpath.rapid

    def write(fh) -> None:
        fh.write(f"0 BEGIN PGM {name} MM\n1 ; written by psk_verify (reference = {reference})\n2 M128\n")
        last = math.nan
        for n in range(len(cl)):
            x, y, z = pts[n]
            i, j, k = ax[n]
            f = ""
            if rapid is not None and rapid[n]:
                f = " FMAX"
            elif feed is not None and math.isfinite(feed[n]) and feed[n] != last:
                f = f" F{number_text(feed[n])}"
                last = float(feed[n])
            fh.write(f"{n + 3} LN X{_signed(x)} Y{_signed(y)} Z{_signed(z)} TX{_signed(i)} TY{_signed(j)} TZ{_signed(k)}{f}\n")
        fh.write(f"{len(cl) + 3} END PGM {name} MM\n")

    write_atomic(path, write)
