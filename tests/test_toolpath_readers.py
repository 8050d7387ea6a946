"""Toolpath readers (issue 13): APT/CLDATA, Heidenhain, CSV; strict, every error by line.

The expected steps of the real-style files in tests/data/toolpaths are written out by
hand from the files (units converted by hand: 1 in = 25.4 mm), and each source line is
found by searching the file's text, not by the parser.
"""
from __future__ import annotations

import math
import string
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from psk_verify.errors import InputError
from psk_verify.geometry.toolpath import Toolpath
from psk_verify.io.apt import read_apt_file, write_apt_file
from psk_verify.io.cl import read_cl_file, write_cl_file
from psk_verify.io.toolpath_files import format_of, read_toolpath_file
from psk_verify.io.heidenhain import read_heidenhain_file, write_heidenhain_file
from psk_verify.tolerances import DEFAULT_TOLERANCES as TOL

DATA = Path(__file__).parent / "data" / "toolpaths"
R = 2.5
IN = 25.4


def _line(path: Path, fragment: str) -> int:
    """1-based line of the first line containing ``fragment`` (text search)."""
    for k, text in enumerate(path.read_text().splitlines(), start=1):
        if fragment in text:
            return k
    raise AssertionError(fragment)


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


# ------------------------------------------------------------------------------ real-style files
def test_apt_real_style_inches_comments_continuation_modal_words():
    p = DATA / "finish-inch.apt"
    tp = read_apt_file(p, reference="centre", tool_radius=R, tol=TOL)
    a = _unit([0, 0.2588, 0.9659])  # 4 decimals: |t| = 0.99997
    b = _unit([0.6, 0, 0.8])
    z = np.array([0, 0, 1.0])
    want_pts = np.array([[0, 0, 2], [0.1, 0.2, 1], [0.1, 0.2, 0.9], [0.15, 0.2, 0.9], [0.2, 0.2, 0.91],
                         [0.25, 0.2, 0.92], [0.25, 0.2, 2]]) * IN
    want_axes = np.array([z, z, a, a, a, b, b])  # the 3-value GOTOs keep the modal axis
    assert np.allclose(tp.cl, want_pts, atol=1e-12) and np.allclose(tp.axis, want_axes, atol=1e-15)
    assert tp.rapid.tolist() == [True, True, False, False, False, False, True]  # FROM, then RAPID one-shot
    feed = tp.feed_mm_min
    assert np.isnan(feed[[0, 1, 6]]).all() and np.allclose(feed[2:5], 40 * IN) and feed[5] == 1000.0
    lines = [_line(p, "FROM/"), _line(p, "GOTO/0.1000, 0.2000, 1.0000"), _line(p, "0.9659   $$"),
             _line(p, "GOTO/0.1500"), _line(p, "GOTO/0.2000"), _line(p, "goto/0.2500"), _line(p, "GOTO/0.2500, 0.2000, 2.0")]
    assert tp.source_line.tolist() == lines
    assert len(tp.warnings) == 1 and tp.warnings[0].startswith(f"{p}: 3 tool axes"), tp.warnings


def test_apt_tip_reference_moves_to_the_centre():
    p = DATA / "finish-inch.apt"
    c = read_apt_file(p, reference="centre", tool_radius=R, tol=TOL)
    t = read_apt_file(p, reference="tip", tool_radius=R, tol=TOL)
    assert np.allclose(t.cl, c.cl + R * c.axis, atol=1e-12)  # CL = tip + R t


def test_heidenhain_real_style_modal_words_fmax_tcpm():
    p = DATA / "finish-tip.h"
    tp = read_heidenhain_file(p, reference="tip", tool_radius=R, tol=TOL)
    a = _unit([0, 0.2588, 0.9659])
    b = _unit([0.6, 0, 0.8])
    z = np.array([0, 0, 1.0])
    tips = np.array([[10, 20, 100], [10, 20, 5], [11, 20, 5], [11, 21, 5.5], [12, 21, 5.5], [12, 21, 6], [12, 21, 100]], float)
    axes = np.array([z, a, a, a, b, b, b])
    assert np.allclose(tp.axis, axes, atol=1e-15)
    assert np.allclose(tp.cl, tips + R * axes, atol=1e-12)
    assert tp.rapid.tolist() == [True, False, False, False, True, False, True]  # FMAX for its block only
    f = tp.feed_mm_min
    assert np.isnan(f[[0, 4, 6]]).all() and f[1] == f[2] == 800 and f[3] == f[5] == 1200  # F modal across FMAX
    assert tp.source_line.tolist() == [_line(p, "6 L X+10"), _line(p, "7 LN"), _line(p, "8 LN"), _line(p, "9 LN"),
                                       _line(p, "10 LN"), _line(p, "11 LN"), _line(p, "12 L Z")]
    notes = " | ".join(tp.notes)
    assert "FUNCTION TCPM" in notes and "M128" in notes and "M129" in notes, notes
    assert f"line {_line(p, '4 L Z+100')}: 1 move(s) before X, Y and Z" in notes  # not a step, said so
    assert len(tp.warnings) == 1 and "3 tool axes" in tp.warnings[0]


def test_csv_real_style_header_case_comments_feed():
    p = DATA / "finish.csv"
    tp = read_cl_file(p)
    assert np.allclose(tp.cl, [[0, 0, 30], [1, 0, 29.5], [1.5, 0.5, 29]])
    assert np.allclose(tp.axis[1], _unit([0, 0.2588, 0.9659]), atol=1e-15)
    assert np.isnan(tp.feed_mm_min[0]) and tp.feed_mm_min[1:].tolist() == [800, 1200]
    assert tp.rapid.tolist() == [False] * 3
    assert tp.source_line.tolist() == [_line(p, "0.0000,0.0000,30"), _line(p, "1.0000,0.0000"), _line(p, "1.5000")]
    assert len(tp.warnings) == 1 and "1 tool axes" in tp.warnings[0]


def test_format_from_extension_and_key():
    assert [format_of(n) for n in ("a.csv", "a.APT", "a.cls", "p.H", "x.txt", "noext")] == \
        ["csv", "apt", "apt", "heidenhain", "csv", "csv"]
    assert format_of("a.csv", "apt") == "apt"


def test_reference_required_for_apt_and_heidenhain_names_the_key():
    for p in (DATA / "finish-inch.apt", DATA / "finish-tip.h"):
        with pytest.raises(InputError) as ei:
            read_toolpath_file(p, fmt=None, reference=None, tool_radius=R, tol=TOL, case_file="case.toml")
        assert str(ei.value).startswith("case.toml: toolpath.reference: required"), str(ei.value)
    assert len(read_toolpath_file(DATA / "finish.csv", fmt=None, reference=None, tool_radius=R, tol=TOL)) == 3


# ------------------------------------------------------------------------------ writers: round trip
def _random_path(n, seed=3, feeds=True):
    rng = np.random.default_rng(seed)
    ax = rng.normal(size=(n, 3))
    ax[:, 2] = np.abs(ax[:, 2]) + 0.5
    ax /= np.linalg.norm(ax, axis=1, keepdims=True)
    feed = rng.choice([800.0, 1200.0, np.nan], n) if feeds else None
    rapid = rng.random(n) < 0.2
    if feeds:
        feed[rapid] = np.nan
    return Toolpath(cl=rng.uniform(-60, 60, (n, 3)), axis=ax, pass_index=np.zeros(n, int), feed_mm_min=feed, rapid=rapid)


@pytest.mark.parametrize("writer, reader", [(write_apt_file, read_apt_file), (write_heidenhain_file, read_heidenhain_file)])
def test_writers_round_trip_centre_exact_and_tip_to_rounding(tmp_path, writer, reader):
    tp = _random_path(500)
    f = tmp_path / "p.out"
    writer(f, tp, tool_radius=R)
    back = reader(f, reference="centre", tool_radius=R, tol=TOL)
    assert np.array_equal(back.cl, tp.cl) and np.array_equal(back.axis, tp.axis)
    assert np.array_equal(back.rapid, tp.rapid)
    # a feed the file can give: the last feed rate programmed (modal), NaN on rapids and before any
    want = np.full(len(tp), np.nan)
    last = np.nan
    for k in range(len(tp)):
        if not tp.rapid[k]:
            if math.isfinite(tp.feed_mm_min[k]):
                last = tp.feed_mm_min[k]
            want[k] = last
    assert np.array_equal(back.feed_mm_min, want, equal_nan=True)
    writer(f, tp, tool_radius=R, reference="tip")
    tip = reader(f, reference="tip", tool_radius=R, tol=TOL)
    assert np.allclose(tip.cl, tp.cl, atol=1e-12, rtol=0) and np.array_equal(tip.axis, tp.axis)


def test_csv_writer_feed_column_round_trip(tmp_path):
    tp = _random_path(300)
    f = tmp_path / "p.csv"
    write_cl_file(f, tp)
    back = read_cl_file(f)
    assert np.array_equal(back.cl, tp.cl) and np.array_equal(back.feed_mm_min, tp.feed_mm_min, equal_nan=True)
    assert f.read_text().splitlines()[0] == "x,y,z,i,j,k,feed"


# ------------------------------------------------------------------------------ every error, by line
APT_HEAD = ["$$ test", "UNITS/MM", "MULTAX/ON", "CUTTER/5,2.5", "GOTO/0,0,10,0,0,1"]


@pytest.mark.parametrize("bad, fragment", [
    ("CIRCLE/0,0,0,0,0,1,5", "CIRCLE: circular interpolation"),
    ("CYCLE/DRILL,5,100", "CYCLE: canned cycles"),
    ("CUTCOM/LEFT", "CUTCOM: cutter compensation"),
    ("INSERT/G41", "INSERT"),
    ("TRACUT/1,0,0,5,0,1,0,0,0,0,1,0", "TRACUT: a transformation other than the identity"),
    ("CSYS/0,1,0,0,1,0,0,0,0,0,1,0", "CSYS: a transformation other than the identity"),
    ("GODLTA/1,0,0", "GODLTA: not a word this reader handles"),
    ("INDIRV/1,0,0", "INDIRV: not a word"),
    ("GOTO/1,2,abc", "GOTO: expected a number as value 3"),
    ("GOTO/1,2,1_0", "GOTO: expected a number as value 3"),
    ("GOTO/1,2,nan", "expected a finite number"),
    ("GOTO/1,2,3,4", "expected x,y,z or x,y,z,i,j,k, got 4 values"),
    ("GOTO/1,2,3,0,0,1.0011", "unit tool axis"),
    ("GOTO/1,2,3,0,0,0", "|t| = 0"),
    ("GOTO/1e8,2,3", "within"),
    ("TLAXIS/0,0", "TLAXIS: expected i,j,k"),
    ("TLAXIS/0,0,2", "unit tool axis"),
    ("CUTTER/6,3", "CUTTER: a ball of radius 3 mm, but [tool] radius = 2.5 mm"),
    ("CUTTER/5,0", "not a ball end"),
    ("CUTTER/5,2.5,1,2.5,0,0,10", "CUTTER: e = 1"),
    ("FEDRAT/0", "FEDRAT: expected a feed rate > 0"),
    ("FEDRAT/100,FOO", "FEDRAT: expected"),
    ("FEDRAT/100,MMPM,IPM", "FEDRAT: expected"),
    ("UNITS/FEET", "UNITS: expected MM or INCHES"),
    ("MULTAX/MAYBE", "MULTAX: expected ON or OFF"),
    ("RAPID/5", "RAPID: expected no values"),
    ("= 5", "expected an APT record"),
])
def test_apt_refuses_by_name_and_line(tmp_path, bad, fragment):
    p = tmp_path / "bad.apt"
    p.write_text("\n".join(APT_HEAD + [bad, "GOTO/1,1,10"]) + "\n")
    with pytest.raises(InputError) as ei:
        read_apt_file(p, reference="centre", tool_radius=R, tol=TOL)
    msg = str(ei.value)
    assert msg.startswith(f"{p}: line {len(APT_HEAD) + 1}: "), msg
    assert fragment in msg, msg


def test_apt_more_errors(tmp_path):
    def err(lines):
        p = tmp_path / "e.apt"
        p.write_text("\n".join(lines) + "\n")
        with pytest.raises(InputError) as ei:
            read_apt_file(p, reference="centre", tool_radius=R, tol=TOL)
        return str(ei.value).removeprefix(f"{p}: ")

    assert err(["MULTAX/OFF", "GOTO/0,0,1,0,0,1"]).startswith("line 2: GOTO: a tool axis (6 values) under MULTAX/OFF")
    assert err(["UNITS/MM", "GOTO/0,0,1, $", "0,0,$"]).startswith("line 2: the record is continued ($) past the end")
    assert err(["GOTO/0,0,1, $", "  0,0,2"]).startswith("line 1: expected a unit tool axis")  # the record's first line
    assert err(["$$ nothing", "UNITS/MM"]) == "line 2: the end of the file, and no GOTO or FROM: the file has no steps"
    assert err(["UNITS/INCHES", "CUTTER/0.25,0.125"]).startswith("line 2: CUTTER: a ball of radius 3.175 mm")


H_HEAD = ["0 BEGIN PGM T MM", "1 LN X+0 Y+0 Z+10 TX+0 TY+0 TZ+1 F500"]


@pytest.mark.parametrize("bad, fragment", [
    ("2 CYCL DEF 200 BOHREN", "CYCL: not a block this reader handles"),
    ("2 CC X+0 Y+0", "CC: not a block"),
    ("2 C X+5 Y+0 DR+", "C: not a block"),
    ("2 PLANE SPATIAL SPA+0 SPB+45 SPC+0", "PLANE: not a block"),
    ("2 LN X+1 RL", "RL: radius compensation"),
    ("2 L IX+5", "IX+5: not a word of an L block"),
    ("2 L X+1 M91", "M91: an M function this reader does not handle"),
    ("2 M140 MB MAX", "not a block"),
    ("2 M92", "M92: an M function"),
    ("2 LN X+1 TX+0 TY+0", "TX TY TZ: give all three or none"),
    ("2 LN X+1 NX+1 NY+0", "NX NY NZ: give all three or none"),
    ("2 LN X+1 TX+0 TY+0 TZ+2", "unit tool axis (TX TY TZ)"),
    ("2 LN X+1 NX+0 NY+0 NZ+1.5", "unit surface normal"),
    ("2 LN X+abc", "X+abc: expected a number"),
    ("2 L X+1e5", "X+1e5: expected a number"),  # a controller reads no exponent
    ("2 L X+1 X+2", "X given twice"),
    ("2 L X+1 F100 FMAX", "F and FMAX"),
    ("2 L X+1 F0", "F: expected a feed rate > 0"),
    ("2 L X+1 F AUTO", "F: expected a number"),
    ("2 L X+1 TX+0 TY+0 TZ+1", "vectors belong to LN blocks"),
    ("2 FUNCTION PARAXCOMP DISPLAY Z", "FUNCTION PARAXCOMP: not a block"),
    ("2 BEGIN PGM AGAIN MM", "a second program start"),
])
def test_heidenhain_refuses_by_name_and_line(tmp_path, bad, fragment):
    p = tmp_path / "bad.h"
    p.write_text("\n".join(H_HEAD + [bad, "3 L X+2"]) + "\n")
    with pytest.raises(InputError) as ei:
        read_heidenhain_file(p, reference="centre", tool_radius=R, tol=TOL)
    msg = str(ei.value)
    assert msg.startswith(f"{p}: line 3: "), msg
    assert fragment in msg, msg


def test_heidenhain_more_errors(tmp_path):
    def err(lines):
        p = tmp_path / "e.h"
        p.write_text("\n".join(lines) + "\n")
        with pytest.raises(InputError) as ei:
            read_heidenhain_file(p, reference="centre", tool_radius=R, tol=TOL)
        return str(ei.value).removeprefix(f"{p}: ")

    assert err(["0 BEGIN PGM T INCH"]).startswith("line 1: BEGIN PGM ... INCH: inch programs are not supported")
    assert err(H_HEAD + ["2 END PGM T MM", "3 L X+1"]).startswith("line 4: a block after END PGM")
    assert err(["0 BEGIN PGM T MM", "1 L Z+100 FMAX", "2 END PGM T MM"]).startswith("line 3: the end of the file, and no L or LN block")


CSV_GOOD = ["x,y,z,i,j,k", "0,0,10,0,0,1"]


@pytest.mark.parametrize("lines, line, fragment", [
    (["# only a comment", "X,Y,Z,I,J,K,FEED,extra", "0,0,1,0,0,1,5,5"], 2, "header"),
    (["x,y,z,i,j,k,feed", "0,0,1,0,0,1,-5"], 2, "feed rate > 0"),
    (["x,y,z,i,j,k,feed", "0,0,1,0,0,1,abc"], 2, "column feed"),
    (["x,y,z,i,j,k,feed", "0,0,1,0,0,1"], 2, "got 6 fields"),
    (["# c", "x,y,z,i,j,k"], 3, "at least one row"),
    (["# c", "", "# d"], 1, "only blank or comment lines"),
    (CSV_GOOD + ["# note", "1,2,3,0,0,0.998"], 4, "unit tool axis"),
])
def test_csv_errors_name_the_line(tmp_path, lines, line, fragment):
    p = tmp_path / "c.csv"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError) as ei:
        read_cl_file(p)
    msg = str(ei.value)
    assert msg.startswith(f"{p}: line {line}: ") and fragment in msg, msg


# ------------------------------------------------------------------------------ fuzz: never a traceback
_ALPHABET = string.ascii_letters + string.digits + " ,./$;#*+-_\t" + "éΩ\x00\u0661"


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(kind=st.sampled_from(["apt", "h", "csv"]), data=st.data())
def test_readers_never_crash(tmp_path, kind, data):
    """Real-style files with random edits (lines replaced, inserted, cut, random bytes):
    a Toolpath or one InputError naming the file; never another exception."""
    base = {"apt": DATA / "finish-inch.apt", "h": DATA / "finish-tip.h", "csv": DATA / "finish.csv"}[kind]
    lines = base.read_bytes().split(b"\n")
    for _ in range(data.draw(st.integers(1, 4))):
        op = data.draw(st.sampled_from(["replace", "insert", "cut", "bytes", "mangle"]))
        k = data.draw(st.integers(0, len(lines) - 1))
        if op == "replace":
            lines[k] = data.draw(st.text(_ALPHABET, max_size=60)).encode()
        elif op == "insert":
            lines.insert(k, data.draw(st.text(_ALPHABET, max_size=60)).encode())
        elif op == "cut":
            lines[k] = lines[k][: data.draw(st.integers(0, max(0, len(lines[k]))))]
        elif op == "bytes":
            lines[k] = data.draw(st.binary(max_size=20))
        else:  # a number replaced by something number-like
            word = data.draw(st.sampled_from([b"1e999", b"-0", b"nan", b"+", b".", b"1.2.3", b"9" * 400, b""]))
            lines[k] = lines[k].replace(b"0", word, 1)
    p = tmp_path / f"fuzz.{kind}"
    p.write_bytes(b"\n".join(lines))
    try:
        tp = read_toolpath_file(p, fmt=None, reference="tip", tool_radius=R, tol=TOL, case_file="case.toml")
    except InputError as exc:
        msg = str(exc)
        assert msg.startswith(str(p)) and "\n" not in msg, msg
        assert msg.startswith(f"{p}: line "), msg
        return
    assert len(tp) >= 1 and np.all(np.isfinite(tp.cl)) and np.allclose(np.linalg.norm(tp.axis, axis=1), 1)
    assert tp.source_line.min() >= 1 and np.all(np.diff(tp.source_line) > 0)


@pytest.mark.parametrize("reader, suffix, lines", [
    (read_apt_file, "apt", ["GOTO/\u0661,2,3"]),  # Arabic-Indic digit: float() reads it, APT does not
    (read_heidenhain_file, "h", ["1 L X+\u0661 Y+0 Z+0"]),
    (read_heidenhain_file, "h", ["1 L X+1 Y+0 Z+0 M" + "9" * 5000]),  # int() of 5000 digits raises
    (read_heidenhain_file, "h", ["1 L X+1 Y+0 Z+0", "2 M" + "9" * 5000]),
])
def test_odd_numbers_are_input_errors(tmp_path, reader, suffix, lines):
    p = tmp_path / f"odd.{suffix}"
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    with pytest.raises(InputError) as ei:
        reader(p, reference="centre", tool_radius=R, tol=TOL)
    assert str(ei.value).startswith(f"{p}: line {len(lines)}: ")


def test_long_line_and_bad_utf8_named_by_line(tmp_path):
    p = tmp_path / "long.apt"
    p.write_bytes(b"UNITS/MM\nPPRINT/" + b"x" * 70000 + b"\nGOTO/0,0,1\n")
    with pytest.raises(InputError, match=r"line 2: a line longer than"):
        read_apt_file(p, reference="centre", tool_radius=R, tol=TOL)
    p.write_bytes(b"UNITS/MM\nGOTO/0,0,1\n$$ caf\xe9\n")
    with pytest.raises(InputError, match=r"line 3: not UTF-8"):
        read_apt_file(p, reference="centre", tool_radius=R, tol=TOL)


def test_fast_ln_path_agrees_with_the_general_parse(tmp_path, monkeypatch):
    """The one-match LN reading against the word-by-word one (forced by a pattern that
    never matches), on a written program with feeds, rapids and modal words dropped."""
    import re

    import psk_verify.io.heidenhain as hh

    tp = _random_path(400, seed=8)
    f = tmp_path / "p.h"
    write_heidenhain_file(f, tp, tool_radius=R)
    lines = f.read_text().splitlines()
    rng = np.random.default_rng(2)
    for k in range(3, len(lines) - 1):  # drop modal words at random (X, Y, Z and the whole T vector)
        words = lines[k].split()
        drop = {w for w in ("X", "Y", "Z") if rng.random() < 0.3}
        t_drop = rng.random() < 0.3
        words = [w for w in words if w[0] not in drop and not (t_drop and w[:2] in ("TX", "TY", "TZ"))]
        lines[k] = " ".join(words) + ("  ; c" if rng.random() < 0.2 else "")
    f.write_text("\n".join(lines) + "\n")
    fast = read_heidenhain_file(f, reference="centre", tool_radius=R, tol=TOL)
    monkeypatch.setattr(hh, "_FAST_LN", re.compile(r"(?!)"))
    slow = read_heidenhain_file(f, reference="centre", tool_radius=R, tol=TOL)
    for name in ("cl", "axis", "feed_mm_min", "rapid", "source_line"):
        assert np.array_equal(getattr(fast, name), getattr(slow, name), equal_nan=name == "feed_mm_min"), name
    assert fast.notes == slow.notes


@pytest.mark.parametrize("suffix, text, line", [
    ("csv", "x,y,z,i,j,k\n0,0,0,0,0,1\n0,0,0,0,0,1e308\n", 3),  # main's reader: OverflowError (1e308 ** 2)
    ("apt", "GOTO/0,0,0,0,0,1e308\n", 1),
    ("apt", "TLAXIS/1e308,1e308,0\n", 1),
    ("h", "1 LN X+0 Y+0 Z+0 TX+0 TY+0 TZ+" + "9" * 400 + "\n", 1),
])
def test_huge_axis_components_are_refused_by_line(tmp_path, suffix, text, line):
    p = tmp_path / f"huge.{suffix}"
    p.write_text(text)
    with pytest.raises(InputError) as ei:
        read_toolpath_file(p, fmt=None, reference="centre", tool_radius=R, tol=TOL)
    assert str(ei.value).startswith(f"{p}: line {line}: ") and "unit" in str(ei.value), str(ei.value)
