"""Fuzzed case files and CL files through ``psk_verify.cli.main`` (issue 7).

Properties, for every mutation:
- the exit status is 0, 1 or 2 and no exception escapes ``main`` (no traceback);
- exit 2 comes with exactly one ``psk-verify: error:`` line on stderr that names
  the file and the key (case files) or the 1-based line (CL files), and nothing
  is written (the output folder does not appear, no temporary folder is left);
- a mutation known to be invalid (a NaN or inf, a wrong type, a wrong array
  shape, a missing required key, a malformed CL row) is always exit 2, never
  swallowed into a verdict; the message names the mutated key;
- an unknown key is warned about on stderr (naming it), never silently ignored;
- exit 0/1 leaves complete outputs with no NaN/inf in them, and numpy raised no
  RuntimeWarning on the way (overflow / invalid value is where NaNs are born).

The default suite is bounded (examples and deadline); ``@pytest.mark.slow``
repeats the properties with many more examples (CI runs it: PSK_SLOW=1).
"""
from __future__ import annotations

import copy
import math
import re
import tempfile
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as st

from .helpers.fuzzing import (
    cl_case_data,
    cl_text,
    del_path,
    dump_toml,
    get_path,
    leaf_paths,
    non_finite_in_outputs,
    run_main,
    run_subprocess,
    set_path,
    small_cl_rows,
    tilted_axes,
    write_case,
    cap_data,
)
from .helpers.timing import cpu_seconds

FAST = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow], print_blob=True)
SLOW = settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow], print_blob=True)

BASE = cl_case_data()
ROWS = small_cl_rows(12)
PATHS = [p for p in leaf_paths(BASE) if p[0] != "expect"]  # [expect] is read raw by the plugin

# Keys SPEC sec. 8 and the readers' docstrings call optional (a default applies).
# Every other key of the base case is required: removing it must be exit 2.
OPTIONAL = {
    ("case", "name"),
    ("case", "description"),
    ("machine", "interpolation"),
    ("machine", "clearance"),
    ("machine", "table", "increment"),
    ("machine", "table", "planner"),
    ("workpiece", "stock_allowance"),
}
NUMERIC_PATHS = [p for p in PATHS if isinstance(get_path(BASE, p), (int, float, list))]
ARRAY_PATHS = [p for p in PATHS if isinstance(get_path(BASE, p), list)]
STRING_PATHS = [p for p in PATHS if isinstance(get_path(BASE, p), str)]


def dotted(path) -> str:
    return ".".join(path)


def _run_case(data: dict, rows=ROWS, extra_args=()):
    """Write the case (and CL file) into a fresh folder and run the CLI in-process."""
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        case = write_case(tmp / "in", data, rows=rows)
        out = tmp / "out" / "result"
        res = run_main(["run", str(case), "--out", str(out), "--quiet", *extra_args])
        written = out.exists()
        leftovers = sorted(p.name for p in out.parent.iterdir() if p.name != "result") if out.parent.exists() else []
        problems = non_finite_in_outputs(out) if written else []
        complete = written and all((out / f).exists() for f in ("program.csv", "summary.json", "report.html"))
    return res, case, written, leftovers, problems, complete


def check_common(res, case, written, leftovers, problems, complete):
    """The properties every run must have, whatever the input."""
    assert res.code in (0, 1, 2), res
    assert not res.other_stderr_lines, res.stderr
    assert not leftovers, f"temporary folders left beside --out: {leftovers}"
    if res.code == 2:
        assert len(res.error_lines) == 1, res.stderr
        assert len(res.error_lines[0]) < 400, "an error line echoes too much of the input"
        assert not written, "exit 2 but the output folder was written"
    else:
        assert not res.error_lines, res.stderr
        assert complete, "exit 0/1 without complete outputs"
        assert not problems, problems
        assert not res.runtime_warnings, res.runtime_warnings


def assert_names_key(res, case: Path, key: str):
    line = res.error_lines[0]
    assert str(case) in line, line
    assert re.search(rf"(^|[\s:]){re.escape(key)}(\b|:)", line), f"error does not name {key}: {line}"


def assert_names_some_key(res, case: Path):
    """``psk-verify: error: FILE: KEY: message`` with a dotted key from the case."""
    line = res.error_lines[0]
    assert re.match(rf"psk-verify: error: {re.escape(str(case))}: [a-z_]+(\.[a-z_0-9]+)*: \S", line), line


# --------------------------------------------------------------------------------------
# the writer used by these tests is itself checked
# --------------------------------------------------------------------------------------
def test_toml_writer_round_trips():
    data = cap_data()
    data["x"] = {"n": float("nan"), "i": float("inf"), "m": -float("inf"), "s": 'q"\\\n', "b": True, "big": 2**63 - 1}
    back = tomllib.loads(dump_toml(data))
    assert math.isnan(back["x"].pop("n"))
    data["x"].pop("n")
    assert back == data


def test_base_case_passes_cleanly():
    res, *rest = _run_case(copy.deepcopy(BASE))
    check_common(res, *rest)
    assert res.code == 0, res


# --------------------------------------------------------------------------------------
# case-file mutations
# --------------------------------------------------------------------------------------
NON_FINITE = st.sampled_from([float("nan"), float("inf"), -float("inf")])
EXTREME = st.sampled_from([10**400, -(10**30), 0, -0.0, 1e-300, -1e-300, 1e-9, 1e308, -1e308, 1.7976931348623157e308, 2**63 - 1, -(2**63), 1e15, -1e15, 1e6, -1e6,
                           5e-324, -5e-324, 1e-310, 2.2250738585072014e-308, 1e-7, 1e-6, 1e7, 1.0000001e7])
WRONG_TYPE = st.sampled_from(["text", "", True, [], [[]], {"a": 1}, [True, False], ["1", "2"]])


@st.composite
def element_path(draw, paths):
    """(key path, index tuple into the array or ()) of a numeric scalar."""
    path = draw(st.sampled_from(paths))
    v = get_path(BASE, path)
    idx = ()
    while isinstance(v, list):
        i = draw(st.integers(0, len(v) - 1))
        idx += (i,)
        v = v[i]
    return path, idx


def _set_element(data, path, idx, value):
    if not idx:
        set_path(data, path, value)
        return
    arr = get_path(data, path)
    for i in idx[:-1]:
        arr = arr[i]
    arr[idx[-1]] = value


@given(element_path(NUMERIC_PATHS), NON_FINITE)
@FAST
def test_non_finite_number_is_exit_2_naming_key(where, value):
    path, idx = where
    data = copy.deepcopy(BASE)
    _set_element(data, path, idx, value)
    res, case, *rest = _run_case(data)
    check_common(res, case, *rest)
    assert res.code == 2, f"{dotted(path)}{list(idx)} = {value} was swallowed: exit {res.code}"
    assert_names_key(res, case, dotted(path))


@given(st.sampled_from(PATHS), WRONG_TYPE)
@FAST
def test_wrong_type_is_exit_2_naming_key(path, value):
    original = get_path(BASE, path)
    assume(not (isinstance(original, str) and isinstance(value, str)))
    data = copy.deepcopy(BASE)
    set_path(data, path, value)
    res, case, *rest = _run_case(data)
    check_common(res, case, *rest)
    assert res.code == 2, f"{dotted(path)} = {value!r} was accepted: exit {res.code}"
    assert_names_key(res, case, dotted(path))


@given(st.sampled_from(NUMERIC_PATHS), st.sampled_from(["text", True, {"a": 1}]))
@FAST
def test_number_replaced_by_non_number_is_exit_2(path, value):
    data = copy.deepcopy(BASE)
    set_path(data, path, value)
    res, case, *rest = _run_case(data)
    check_common(res, case, *rest)
    assert res.code == 2
    assert_names_key(res, case, dotted(path))


@st.composite
def reshaped(draw):
    path = draw(st.sampled_from(ARRAY_PATHS))
    v = copy.deepcopy(get_path(BASE, path))
    how = draw(st.sampled_from(["drop", "add", "wrap", "flatten", "empty", "ragged", "scalar_row"]))
    if how == "drop":
        v = v[:-1]
    elif how == "add":
        v = v + [copy.deepcopy(v[-1])]
    elif how == "wrap":
        v = [v]
    elif how == "flatten":
        v = list(np.ravel(v).tolist()) if isinstance(v[0], list) else [[x] for x in v]
    elif how == "empty":
        v = []
    elif how == "ragged":
        v = [v[0], [v[0]] if not isinstance(v[0], list) else v[0][:-1]] + v[2:]
    elif how == "scalar_row":
        v = [1.0] + v[1:] if isinstance(v[0], list) else [[1.0]] + v[1:]
    return path, how, v


@given(reshaped())
@FAST
def test_wrong_array_shape_is_exit_2_naming_key(mutation):
    path, how, value = mutation
    data = copy.deepcopy(BASE)
    set_path(data, path, value)
    res, case, *rest = _run_case(data)
    check_common(res, case, *rest)
    assert res.code == 2, f"{dotted(path)} {how} = {value!r}: exit {res.code}"
    assert_names_key(res, case, dotted(path))


@given(st.sampled_from(PATHS))
@FAST
def test_removed_key(path):
    data = copy.deepcopy(BASE)
    del_path(data, path)
    res, case, *rest = _run_case(data)
    check_common(res, case, *rest)
    if path not in OPTIONAL:
        assert res.code == 2, f"required key {dotted(path)} removed: exit {res.code}"
    if res.code == 2:
        assert_names_some_key(res, case)


@given(st.sampled_from(sorted(({p[:-1] for p in leaf_paths(BASE)} | {()}) - {("expect",)})), st.from_regex(r"[a-z][a-z0-9_]{0,12}", fullmatch=True), st.sampled_from([1, 2.5, "x", True, [1, 2]]))
@FAST
@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_unknown_key_is_warned_not_ignored(table, name, value):
    data = copy.deepcopy(BASE)
    holder = get_path(data, table) if table else data
    if name in holder:
        name = name + "_zz"
    holder[name] = value
    res, case, *rest = _run_case(data)
    # the warnings go to stderr unless --quiet: run once more without --quiet
    check_common(res, case, *rest)
    assert res.code == 0
    with tempfile.TemporaryDirectory() as tmp:
        c = write_case(Path(tmp), data, rows=ROWS)
        loud = run_main(["run", str(c), "--out", str(Path(tmp) / "o")])
    key = ".".join(table + (name,))
    assert loud.code == 0
    warned = [ln for ln in loud.stderr.splitlines() if ln.startswith("psk-verify: warning:")]
    assert any(key in ln and "unknown key" in ln for ln in warned), loud.stderr


@given(element_path(NUMERIC_PATHS), EXTREME)
@FAST
def test_extreme_numbers_never_crash(where, value):
    path, idx = where
    data = copy.deepcopy(BASE)
    _set_element(data, path, idx, value)
    res, case, *rest = _run_case(data)
    check_common(res, case, *rest)
    if res.code == 2:
        assert_names_some_key(res, case)


@given(st.sampled_from(STRING_PATHS), st.text(max_size=30))
@FAST
def test_any_string_value_never_crashes(path, value):
    # a name such as "INF" is the user's text, shown (escaped) in the report: the output
    # scan for the words nan/inf/infinity would read it as a non-finite number
    assume(not re.search(r"(?i)\b(nan|inf|infinity)\b", value))
    data = copy.deepcopy(BASE)
    set_path(data, path, value)
    rows = ROWS
    if path == ("toolpath", "file"):
        rows = None  # the named file does not exist (or is the case itself)
    res, *rest = _run_case(data, rows=rows)
    check_common(res, *rest)


@given(st.binary(max_size=300))
@FAST
def test_garbage_case_file_is_exit_2(blob):
    with tempfile.TemporaryDirectory() as tmp:
        case = Path(tmp) / "case.toml"
        case.write_bytes(blob)
        out = Path(tmp) / "out"
        res = run_main(["run", str(case), "--out", str(out), "--quiet"])
        assert res.code == 2, res
        assert len(res.error_lines) == 1 and str(case) in res.error_lines[0]
        assert not out.exists()


# --------------------------------------------------------------------------------------
# CL-file mutations
# --------------------------------------------------------------------------------------
BAD_FIELDS = st.sampled_from(["", "abc", "nan", "NaN", "inf", "-inf", "1e999", "0x10", "1,0", "1;2", " ", "1.0.0", "--1", "\x00"])


@st.composite
def bad_cl(draw):
    """A CL text with one malformed data row; returns (text, 1-based bad line)."""
    rows = [[repr(float(x)) for x in r] for r in ROWS]
    i = draw(st.integers(0, len(rows) - 1))
    how = draw(st.sampled_from(["field", "short", "long", "non_unit", "zero_axis", "blank_fields", "huge"]))
    if how == "field":
        rows[i][draw(st.integers(0, 5))] = draw(BAD_FIELDS)
    elif how == "short":
        rows[i] = rows[i][: draw(st.integers(1, 5))]
    elif how == "long":
        rows[i] = rows[i] + ["0.0"] * draw(st.integers(1, 3))
    elif how == "non_unit":
        scale = draw(st.sampled_from([0.5, 0.998, 1.002, 2.0, 1e6]))  # beyond toolpath_axis_mm (1e-3, issue 13)
        rows[i][3:] = [repr(float(x) * scale) for x in ROWS[i][3:]]
    elif how == "zero_axis":
        rows[i][3:] = ["0", "0", "0"]
    elif how == "blank_fields":
        rows[i] = [""] * 6
    elif how == "huge":  # beyond Tolerances.max_abs_mm (10 km): squares would overflow
        rows[i][draw(st.integers(0, 2))] = draw(st.sampled_from(["1e300", "-1.0000001e7", "1e8", "x" * 5000]))
    return cl_text(rows), i + 2, how


@given(bad_cl())
@FAST
def test_malformed_cl_row_is_exit_2_naming_line(mutation):
    text, line, how = mutation
    res, case, *rest = _run_case(copy.deepcopy(BASE), rows=text)
    check_common(res, case, *rest)
    assert res.code == 2, f"{how} at line {line} swallowed: exit {res.code}"
    msg = res.error_lines[0]
    assert str(case.parent / "cl.csv") in msg and f"line {line}:" in msg, msg


@given(st.sampled_from(["", "x,y,z,i,j\n1,2,3,0,0,1\n", "x,y,z,i,j,k\n", "k,j,i,z,y,x\n1,0,0,22.5,0,0\n", "\xff\xfe"]))
@FAST
def test_bad_cl_header_or_empty_is_exit_2(text):
    res, case, *rest = _run_case(copy.deepcopy(BASE), rows=text)
    check_common(res, case, *rest)
    assert res.code == 2
    assert str(case.parent / "cl.csv") in res.error_lines[0]


@st.composite
def odd_but_valid_cl(draw):
    """Valid CL files that stress the pipeline: repeats, zero-length moves, -t0, big jumps."""
    n = draw(st.integers(1, 20))
    kind = draw(st.lists(st.sampled_from(["repeat", "down", "far", "horizontal", "tilt", "near_down", "jump"]), min_size=1, max_size=4))
    base = small_cl_rows(max(n, 2))[:n].copy()
    if "repeat" in kind:  # repeated points: zero-length moves
        k = draw(st.integers(1, 5))
        base = np.repeat(base, k, axis=0)
    if "down" in kind:  # axis opposite to the home axis t0 = +z: no minimal rotation
        j = draw(st.integers(0, len(base) - 1))
        base[j, 3:] = [0.0, 0.0, -1.0]
    if "near_down" in kind:
        j = draw(st.integers(0, len(base) - 1))
        base[j, 3:] = tilted_axes([draw(st.floats(170.0, 179.9999999))], [draw(st.floats(0, 360))])[0]
    if "horizontal" in kind:
        j = draw(st.integers(0, len(base) - 1))
        base[j, 3:] = tilted_axes([90.0], [draw(st.floats(0, 360))])[0]
    if "tilt" in kind:
        j = draw(st.integers(0, len(base) - 1))
        base[j, 3:] = tilted_axes([draw(st.floats(0, 180))], [draw(st.floats(0, 360))])[0]
    if "far" in kind:  # far out of reach of every leg and the table
        j = draw(st.integers(0, len(base) - 1))
        base[j, :3] = draw(st.sampled_from([[1e6, 0, 0], [0, 0, -1e6], [0, 0, 9.99e6], [9e6, -9e6, 9e6], [0, 0, 800]]))
    if "jump" in kind:
        j = draw(st.integers(0, len(base) - 1))
        base[j, :3] += draw(st.floats(-500, 500))
    return base, kind


@given(odd_but_valid_cl())
@FAST
@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_odd_valid_cl_files_give_a_verdict_not_a_crash(mutation):
    rows, kind = mutation
    res, case, written, leftovers, problems, complete = _run_case(copy.deepcopy(BASE), rows=rows)
    check_common(res, case, written, leftovers, problems, complete)
    assert res.code in (0, 1), res
    down = np.isclose(rows[:, 5], -1.0, atol=0, rtol=0) | (1.0 + rows[:, 5] <= 1e-12)
    if down.any():
        assert res.code == 1


def test_bom_and_crlf_cl_files_read_like_plain_ones():
    """A UTF-8 byte-order mark and CRLF line ends (spreadsheet exports) change nothing."""
    rows = small_cl_rows(6)
    plain = cl_text(rows)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        outs = []
        for k, text in enumerate([plain, "\ufeff" + plain, plain.replace("\n", "\r\n")]):
            c = write_case(tmp / str(k), copy.deepcopy(BASE), rows=text)
            res = run_main(["run", "--quiet", str(c), "--out", str(tmp / f"o{k}")])
            assert res.code == 0, res
            outs.append((tmp / f"o{k}" / "program.csv").read_bytes())
        assert outs[0] == outs[1] == outs[2]


def test_axis_opposite_to_home_is_unreachable_with_empty_lengths():
    """t = -t0 has no unique minimal rotation: step code ``unreachable``, d1..d6 empty."""
    rows = small_cl_rows(5)
    rows[2, 3:] = [0.0, 0.0, -1.0]
    with tempfile.TemporaryDirectory() as tmp:
        case = write_case(Path(tmp), copy.deepcopy(BASE), rows=rows)
        out = Path(tmp) / "o"
        res = run_main(["run", str(case), "--out", str(out), "--quiet"])
        assert res.code == 1, res
        lines = (out / "program.csv").read_text().splitlines()
        header = lines[0].split(",")
        row = dict(zip(header, lines[3].split(",")))
        assert row["step"] == "2" and row["ok"] == "0"
        assert "unreachable" in row["reasons"].split(";")
        assert all(row[f"d{j}"] == "" for j in range(1, 7))
        for k in (1, 2, 4):  # the other steps are unaffected
            other = dict(zip(header, lines[k].split(",")))
            assert other["ok"] == "1", other
        assert not non_finite_in_outputs(out)


def test_repeated_points_match_the_single_point():
    """Zero-length moves: every repeat of a step gets the same row as the step alone."""
    rows = small_cl_rows(4)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        c1 = write_case(tmp / "a", copy.deepcopy(BASE), rows=rows)
        c2 = write_case(tmp / "b", copy.deepcopy(BASE), rows=np.repeat(rows, 3, axis=0))
        assert run_main(["run", str(c1), "--out", str(tmp / "o1"), "--quiet"]).code == 0
        assert run_main(["run", str(c2), "--out", str(tmp / "o2"), "--quiet"]).code == 0
        # every column but step and source_line (the last: each repeat is its own line of the file, issue 13)
        one = [ln.split(",", 1)[1].rsplit(",", 1)[0] for ln in (tmp / "o1" / "program.csv").read_text().splitlines()[1:]]
        three = [ln.split(",", 1)[1].rsplit(",", 1)[0] for ln in (tmp / "o2" / "program.csv").read_text().splitlines()[1:]]
        assert (tmp / "o2" / "program.csv").read_text().splitlines()[0].endswith(",source_line")
        assert three == [r for r in one for _ in range(3)]


# --------------------------------------------------------------------------------------
# a few through a real process (the installed entry point's code path)
# --------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "mutate, expect",
    [
        (lambda d: set_path(d, ("machine", "hexapod", "ell"), float("nan")), ("machine.hexapod.ell", 2)),
        (lambda d: set_path(d, ("machine", "hexapod", "stroke"), [250.0]), ("machine.hexapod.stroke", 2)),
        (lambda d: del_path(d, ("tool", "radius")), ("tool.radius", 2)),
        (lambda d: None, (None, 0)),
    ],
)
def test_subprocess_exit_codes_and_one_line(tmp_path, mutate, expect):
    key, code = expect
    data = copy.deepcopy(BASE)
    mutate(data)
    case = write_case(tmp_path, data, rows=ROWS)
    out = tmp_path / "out"
    res = run_subprocess(["run", str(case), "--out", str(out), "--quiet"])
    assert res.code == code, res
    assert "Traceback" not in res.stderr
    if code == 2:
        lines = res.stderr.splitlines()
        assert len(lines) == 1 and lines[0].startswith("psk-verify: error: ") and str(case) in lines[0] and key in lines[0], res.stderr
        assert not out.exists()
    else:
        assert res.stderr == ""


def test_subprocess_bad_cl_line(tmp_path):
    rows = [[repr(float(x)) for x in r] for r in ROWS]
    rows[4][2] = "12,5"  # decimal comma: 7 fields on line 6
    case = write_case(tmp_path, copy.deepcopy(BASE), rows=cl_text(rows))
    res = run_subprocess(["run", str(case), "--out", str(tmp_path / "out"), "--quiet"])
    assert res.code == 2 and res.stderr.count("\n") == 1, res
    assert f"{tmp_path / 'cl.csv'}: line 6:" in res.stderr


# --------------------------------------------------------------------------------------
# the slow suite: the same properties, many more examples
# --------------------------------------------------------------------------------------
@pytest.mark.slow
@given(element_path(NUMERIC_PATHS), st.one_of(NON_FINITE, EXTREME, st.floats(allow_nan=True, allow_infinity=True), st.integers(-(2**63), 2**63 - 1)))
@SLOW
def test_slow_any_number_anywhere(where, value):
    path, idx = where
    data = copy.deepcopy(BASE)
    _set_element(data, path, idx, value)
    res, case, *rest = _run_case(data)
    check_common(res, case, *rest)
    if isinstance(value, float) and not math.isfinite(value):
        assert res.code == 2
        assert_names_key(res, case, dotted(path))


@pytest.mark.slow
@given(odd_but_valid_cl())
@SLOW
def test_slow_odd_valid_cl_files(mutation):
    rows, kind = mutation
    res, *rest = _run_case(copy.deepcopy(BASE), rows=rows)
    check_common(res, *rest)
    assert res.code in (0, 1)


@pytest.mark.slow
@given(bad_cl())
@SLOW
def test_slow_malformed_cl_rows(mutation):
    text, line, how = mutation
    res, case, *rest = _run_case(copy.deepcopy(BASE), rows=text)
    check_common(res, case, *rest)
    assert res.code == 2 and f"line {line}:" in res.error_lines[0]


@pytest.mark.parametrize(
    "text, where",
    [
        ("x = " + "[" * 2000 + "]" * 2000 + "\n", None),  # tomllib: RecursionError
        ("x = " + "9" * 5000 + "\n", None),  # tomllib: ValueError (int digits limit)
        ("a" + ".a" * 20000 + " = 1\n", "line 1"),  # tomllib: quadratic in the depth
        ("[" + "t." * 100 + "t]\nx = 1\n", "line 1"),
        ("# padding\n" * 120000, None),  # over 1 MiB
    ],
    ids=["deep-arrays", "5000-digit-int", "deep-dotted-key", "deep-table-header", "huge-file"],
)
def test_toml_bombs_are_exit_2_quickly(tmp_path, text, where):
    case = tmp_path / "case.toml"
    case.write_text(text)
    t = cpu_seconds()
    res = run_main(["run", str(case), "--out", str(tmp_path / "out"), "--quiet"])
    assert cpu_seconds() - t < 5.0  # CPU, not wall: bounded work, whatever the load
    assert res.code == 2 and len(res.error_lines) == 1, res
    assert res.error_lines[0].startswith(f"psk-verify: error: {case}: " + (f"{where}: " if where else ""))


def test_integer_beyond_the_float_range_is_exit_2_naming_key(tmp_path):
    text = dump_toml(copy.deepcopy(BASE)).replace("ell = 150.0", "ell = " + "9" * 400)
    case = tmp_path / "case.toml"
    case.write_text(text)
    (tmp_path / "cl.csv").write_text(cl_text(ROWS))
    res = run_main(["run", str(case), "--out", str(tmp_path / "out"), "--quiet"])
    assert res.code == 2 and "machine.hexapod.ell: expected a finite number" in res.error_lines[0], res
    assert len(res.error_lines[0]) < 300


@pytest.mark.parametrize("argv", [[], ["run"], ["run", "a.toml", "--bogus"], ["run", "--format", "pdf", "a.toml"], ["fly"]])
def test_usage_errors_are_one_line_exit_2(argv):
    res = run_main(argv)
    assert res.code == 2
    lines = res.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("psk-verify: error: ") and "--help" in lines[0], res.stderr


# --------------------------------------------------------------------------------------
# issue 18 / 17: every key judged by the numbers it implies (after normalisation, squaring,
# unit scaling) and by the work it implies; mesh, path and environment errors
# --------------------------------------------------------------------------------------
import os

from psk_verify.tolerances import DEFAULT_TOLERANCES, MAX_ZMAP_NODES, MIN_CHORD_MM

IMPLIED = settings(max_examples=int(os.environ.get("PSK_IMPLIED_EXAMPLES", "300" if os.environ.get("PSK_SLOW") else "15")),
                   deadline=None, suppress_health_check=[HealthCheck.too_slow], print_blob=True)
TIME_LIMIT_S = 30.0
"""No input, valid or not, may keep the loader and kinematics (``--checks none``) longer than this."""


@st.composite
def magnitudes(draw, signed: bool = True):
    """Numbers across the whole float range: 10^e for e in -300..308 (log-uniform), the
    subnormals, 0, NaN and inf, with either sign."""
    kind = draw(st.sampled_from(["log", "log", "log", "subnormal", "special"]))
    if kind == "log":
        x = draw(st.floats(0.0, 1.0)) * 10.0 ** draw(st.integers(-300, 307))
    elif kind == "subnormal":
        x = draw(st.sampled_from([5e-324, 1e-320, 2.2e-308, 1e-310]))
    else:
        x = draw(st.sampled_from([0.0, float("nan"), float("inf"), 1.7976931348623157e308]))
    if signed and draw(st.booleans()):
        x = -x
    return x


def _timed_case(data, rows=ROWS, extra_args=()):
    t = cpu_seconds()
    out = _run_case(data, rows=rows, extra_args=extra_args)
    elapsed = cpu_seconds() - t  # CPU, not wall: bounded work, whatever the load
    assert elapsed < TIME_LIMIT_S, f"{elapsed:.1f} s"
    return out


def _direction_case(scale: float) -> dict:
    data = copy.deepcopy(BASE)
    data["machine"]["hexapod"]["base_mount_axes"] = [[-1.0 * scale, -1.0 * scale, -0.3 * scale]] * 6
    return data


def test_mount_axes_of_1e308_fail_like_their_direction():
    """Components of 1e308 overflowed the norm: the axis became (0, 0, 0) and a case that
    fails every base cone at 96 deg passed (issue 18). The same direction at any scale must
    give the same program.csv, byte for byte, as the direction at scale 1, and fail."""
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        outs = {}
        for scale in (1.0, 1e308, 1e-300):
            case = write_case(tmp / f"in{scale}", _direction_case(scale), rows=ROWS)
            res = run_main(["run", str(case), "--out", str(tmp / f"o{scale}"), "--quiet"])
            assert res.code == 1, (scale, res)
            outs[scale] = (tmp / f"o{scale}" / "program.csv").read_text()
        assert outs[1.0] == outs[1e308] == outs[1e-300]
        # independent: the angle between every zero-pose leg and the axis is over 90 deg
        rows = [ln.split(",") for ln in outs[1.0].splitlines()]
        reasons = rows[0].index("reasons")
        assert all(any(c.startswith("base_cone:") for c in r[reasons].split(";")) for r in rows[1:]), rows[1]
        case = write_case(tmp / "x", _direction_case(1.0), rows=ROWS)
        one = run_main(["run", str(case), "--out", str(tmp / "ox"), "--quiet", "--format", "json"])
        import json

        axes = np.array(json.loads((tmp / "ox" / "summary.json").read_text())["machine"]["base_mount_axes"])
        want = np.array([-1.0, -1.0, -0.3]) / math.sqrt(2.09)
        assert one.code == 1 and np.allclose(axes, want, atol=1e-12)
        data = copy.deepcopy(BASE)
        data["machine"]["hexapod"]["base_mount_axes"] = [[1e308, 0.0, 0.0]] * 6
        c2 = write_case(tmp / "y", data, rows=ROWS)
        res = run_main(["run", str(c2), "--out", str(tmp / "oy"), "--quiet", "--format", "json"])
        axes = np.array(json.loads((tmp / "oy" / "summary.json").read_text())["machine"]["base_mount_axes"])
        assert np.array_equal(axes, np.tile([1.0, 0.0, 0.0], (6, 1))), axes


@given(st.sampled_from(["base_mount_axes", "platform_mount_axes"]), st.integers(0, 5), st.lists(magnitudes(), min_size=3, max_size=3))
@IMPLIED
def test_mount_axes_any_magnitude(key, row, comps):
    """Exit 0/1 with outputs that do not depend on the scale, or exit 2 naming the key."""
    data = copy.deepcopy(BASE)
    axes = np.tile([0.0, 0.0, 1.0], (6, 1)).tolist()  # straight up: a valid default-like axis
    axes[row] = comps
    data["machine"]["hexapod"][key] = axes
    res, case, *rest = _timed_case(data)
    check_common(res, case, *rest)
    big = max(abs(c) for c in comps)
    if not all(math.isfinite(c) for c in comps) or not big >= 2.2250738585072014e-308:
        assert res.code == 2
        assert_names_key(res, case, f"machine.hexapod.{key}")


POSITIVE_MM = [
    ("machine", "hexapod", "ell"), ("machine", "hexapod", "leg_diameter"), ("machine", "hexapod", "base_radius"),
    ("tool", "radius"), ("toolpath", "stepover"), ("toolpath", "spacing"), ("machine", "clearance"),
    ("workpiece", "stock_allowance"), ("tolerance", "gouge_mm"), ("tolerance", "chord_mm"), ("tolerance", "zmap_grid_mm"),
    ("tolerance", "excess_mm"), ("tolerance", "contact_mm"), ("machine", "spindle", "diameter"),
    ("machine", "base", "plate_thickness"), ("machine", "platform", "plate_radius"),
]


@given(st.sampled_from(POSITIVE_MM), magnitudes())
@IMPLIED
def test_sizes_any_magnitude(path, value):
    """A size anywhere from 1e-300 to 1e308 (and subnormal, NaN, inf, negative): a verdict
    with finite outputs, or exit 2 naming the key; never a traceback, never slow."""
    data = cap_data() if path[0] == "toolpath" else copy.deepcopy(BASE)
    set_path(data, path, value)
    res, case, *rest = _timed_case(data)
    check_common(res, case, *rest)
    if not math.isfinite(value) or value < 0 or 0 < abs(value) < DEFAULT_TOLERANCES.min_length_mm or abs(value) > DEFAULT_TOLERANCES.max_abs_mm:
        assert res.code == 2, f"{dotted(path)} = {value!r}: exit {res.code}"
        assert_names_key(res, case, dotted(path))
    elif res.code == 2:
        assert_names_some_key(res, case)


@given(st.sampled_from([("toolpath", "max_surface_tilt_deg"), ("machine", "hexapod", "base_cone_deg"), ("toolpath", "lead_deg"),
                        ("toolpath", "turn_deg"), ("machine", "hexapod", "twist_deg")]), magnitudes())
@IMPLIED
def test_angles_any_magnitude(path, value):
    data = cap_data()
    set_path(data, path, value)
    res, case, *rest = _timed_case(data)
    check_common(res, case, *rest)
    if not math.isfinite(value) or abs(value) > DEFAULT_TOLERANCES.max_abs_deg:
        assert res.code == 2
        assert_names_key(res, case, dotted(path))
    elif res.code == 2:
        assert_names_some_key(res, case)


@pytest.mark.parametrize("path, value, key", [
    (("toolpath", "stepover"), 1e-9, "toolpath.stepover"),
    (("toolpath", "stepover"), 1e-5, "toolpath.stepover"),
    (("toolpath", "spacing"), 5e-324, "toolpath.spacing"),
    (("toolpath", "spacing"), 1e-4, "toolpath.spacing"),
    (("toolpath", "max_surface_tilt_deg"), 1e-300, "toolpath.max_surface_tilt_deg"),
    (("workpiece", "semi_axes"), [1e-300, 50.0, 20.0], "workpiece.semi_axes"),
    (("tolerance", "zmap_grid_mm"), 1e-6, "tolerance.zmap_grid_mm"),
    (("tolerance", "zmap_grid_mm"), 1e3, "tolerance.zmap_grid_mm"),
    (("tolerance", "chord_mm"), 1e-9, "tolerance.chord_mm"),
    (("tolerance", "chord_mm"), MIN_CHORD_MM / 2, "tolerance.chord_mm"),
    (("tolerance", "chord_mm"), 1e7, "tolerance.chord_mm"),
    (("machine", "table", "increment"), [1e-9, 1.0, 1.0], "machine.table.increment"),
    (("machine", "spindle", "diameter"), 5e6, "machine.spindle.diameter"),
    (("machine", "spindle", "diameter"), 2001.0, "machine.spindle.diameter"),
    (("machine", "table", "slab_size"), [8000.0, 800.0, 50.0], "machine.table.slab_size"),
    (("machine", "platform", "plate_radius"), 1e6, "machine.platform.plate_radius"),
])
def test_known_failures_are_one_line_exit_2_quickly(path, value, key):
    """The issue 18 attack's inputs: tracebacks (MemoryError, OverflowError,
    ZeroDivisionError, math domain error), minutes of work or a segfault inside FCL
    before; now exit 2 within seconds, one line naming the key."""
    data = cap_data()
    set_path(data, path, value)
    t = cpu_seconds()
    res, case, *rest = _run_case(data)
    assert cpu_seconds() - t < 10.0
    check_common(res, case, *rest)
    assert res.code == 2, res
    assert_names_key(res, case, key)


def test_zmap_grid_limit_is_the_node_count():
    """Independent count: the cap stock's footprint (the half-ellipsoid's plan box grown by
    the allowance) over the grid, squared; just inside the limit runs, just outside is refused."""
    a, b, allow = 25.0, 50.0, 0.3
    area = (2 * a + 2 * allow) * (2 * b + 2 * allow)
    g_edge = math.sqrt(area / MAX_ZMAP_NODES)
    for g, code in ((g_edge * 0.98, 2), (g_edge * 1.05, 0)):
        data = copy.deepcopy(BASE)
        data["tolerance"] = {"zmap_grid_mm": g}
        res, case, *rest = _run_case(data)
        check_common(res, case, *rest)
        assert res.code == code, (g, res)


@given(st.sampled_from(["file", "mesh"]),
       st.text(alphabet=st.characters(codec="utf-8"), min_size=0, max_size=40) | st.sampled_from(["a\x00b.csv", "~nosuchuser/x.csv", "~/x", "x" * 300, "/" * 5000, "\n", "..", "/dev/zero", "/proc/self/fd/0", ".\x7f"]))
@IMPLIED
def test_odd_paths_are_exit_2_naming_the_key(which, name):
    """A path with a NUL byte, an unknown ~user, control characters, a name over 255
    bytes, a device or a folder: one line naming the key, never a traceback."""
    data = copy.deepcopy(BASE)
    if which == "file":
        data["toolpath"] = {"file": name}
        key = "toolpath.file"
    else:
        data["machine"]["table"]["fixture_mesh"] = name
        data["machine"]["table"]["fixture_mesh_units"] = "mm"
        key = "machine.table.fixture_mesh"
    res, case, *rest = _timed_case(data, rows=None)
    check_common(res, case, *rest)
    assert res.code == 2, res
    line = res.error_lines[0]
    assert key in line or (which == "file" and "cl.csv" not in line and "line" not in line), line


def _mesh_case(tmp: Path, mesh_name: str, units: str = "mm") -> Path:
    data = copy.deepcopy(BASE)
    data["machine"]["table"]["fixture_mesh"] = mesh_name
    data["machine"]["table"]["fixture_mesh_units"] = units
    return write_case(tmp, data, rows=ROWS)


def _run_with_deadline(argv, seconds=30.0):
    """run_main in a thread; a blocked open (a FIFO) fails the test instead of hanging it."""
    import threading

    box = {}
    th = threading.Thread(target=lambda: box.setdefault("res", run_main(argv)), daemon=True)
    th.start()
    th.join(seconds)
    assert not th.is_alive(), f"still running after {seconds} s: {argv}"
    return box["res"]


def _box_mesh(scale=1.0):
    import trimesh

    m = trimesh.creation.box((40.0, 40.0, 30.0))
    m.vertices = m.vertices * scale
    return m


@pytest.mark.parametrize("kind", ["ply_index", "obj_overflow_m", "stl_1e12", "gltf_fifo_buffer", "obj_fifo_mtl", "fifo_mesh", "folder_mesh"])
def test_bad_meshes_are_one_line_exit_2(tmp_path, kind):
    name, units = "m.stl", "mm"
    if kind == "ply_index":
        _box_mesh().export(tmp_path / "m.ply", encoding="ascii")
        lines = (tmp_path / "m.ply").read_text().splitlines()
        i = next(k for k, ln in enumerate(lines) if ln.startswith("3 "))
        lines[i] = "3 0 1 99"
        (tmp_path / "m.ply").write_text("\n".join(lines) + "\n")
        name, want = "m.ply", "face index"
    elif kind == "obj_overflow_m":
        _box_mesh(1e306).export(tmp_path / "m.obj")
        name, units, want = "m.obj", "m", "vertex coordinate reaches"
    elif kind == "stl_1e12":
        _box_mesh(1e12 / 20.0).export(tmp_path / "m.stl")
        want = "vertex coordinate reaches"
    elif kind == "gltf_fifo_buffer":
        _box_mesh().export(tmp_path / "m.gltf")
        import json

        uri = json.loads((tmp_path / "m.gltf").read_text())["buffers"][0]["uri"]
        (tmp_path / uri).unlink()
        os.mkfifo(tmp_path / uri)
        name, want = "m.gltf", "not a regular file"
    elif kind == "obj_fifo_mtl":
        obj = "mtllib f.mtl\nusemtl a\n" + _box_mesh().export(file_type="obj")
        (tmp_path / "m.obj").write_text(obj)
        os.mkfifo(tmp_path / "f.mtl")
        name, want = "m.obj", ""
    elif kind == "fifo_mesh":
        os.mkfifo(tmp_path / "m.stl")
        want = "not a regular file"
    else:
        (tmp_path / "m.stl").mkdir()
        want = "cannot be read"
    case = _mesh_case(tmp_path, name, units)
    res = _run_with_deadline(["run", str(case), "--out", str(tmp_path / "out"), "--quiet", "--checks", "none"])
    if kind == "obj_fifo_mtl":  # the material is optional: refused or skipped, never waited on
        assert res.code in (0, 1, 2), res
        if res.code != 2:
            return
    assert res.code == 2 and len(res.error_lines) == 1 and not res.other_stderr_lines, res
    assert "machine.table.fixture_mesh" in res.error_lines[0] and want in res.error_lines[0], res.error_lines[0]
    assert not (tmp_path / "out").exists()


@given(st.integers(2, len(ROWS) + 1), st.integers(0, 5), st.sampled_from([b"\xff", b"\xc3", b"\xe2\x82", b"\x80", b"\xed\xa0\x80"]))
@IMPLIED
def test_non_utf8_byte_is_reported_on_its_line(line, col, bad):
    """A bad byte on line N is reported on line N (it was line 1: the text reader decodes
    8 KB at a time)."""
    lines = cl_text(ROWS).encode().split(b"\n")
    fields = lines[line - 1].split(b",")
    fields[col] = fields[col][:1] + bad + fields[col][1:]
    lines[line - 1] = b",".join(fields)
    with tempfile.TemporaryDirectory() as tmp:
        case = write_case(Path(tmp), copy.deepcopy(BASE))
        (Path(tmp) / "cl.csv").write_bytes(b"\n".join(lines))
        res = run_main(["run", str(case), "--out", str(Path(tmp) / "o"), "--quiet"])
    assert res.code == 2 and len(res.error_lines) == 1, res
    assert f"cl.csv: line {line}: not UTF-8" in res.error_lines[0], res.error_lines[0]


@given(st.sampled_from(["100000", "0", "-1", "abc", "1e3", "257", "2.5", "\u0663", "99999999999999999999"]) | st.text(max_size=8))
@IMPLIED
def test_thread_variable_is_validated(value):
    """PSK_VERIFY_THREADS: an integer 1..256 or unset/empty; anything else exit 2 naming it."""
    from psk_verify.parallel import MAX_THREADS

    assume("\x00" not in value)
    old = os.environ.get("PSK_VERIFY_THREADS")
    os.environ["PSK_VERIFY_THREADS"] = value
    try:
        res, case, *rest = _run_case(copy.deepcopy(BASE))
    finally:
        if old is None:
            os.environ.pop("PSK_VERIFY_THREADS")
        else:
            os.environ["PSK_VERIFY_THREADS"] = old
    check_common(res, case, *rest)
    v = value.strip()
    ok = v == "" or (v.isascii() and v.isdigit() and 1 <= int(v) <= MAX_THREADS)
    assert res.code == (0 if ok else 2), (value, res)
    if not ok:
        assert res.error_lines[0].startswith("psk-verify: error: environment: PSK_VERIFY_THREADS: "), res.error_lines


def test_thread_variable_at_its_limit_gives_the_same_outputs(tmp_path):
    outs = []
    for v in ("1", "256"):
        res = run_subprocess(["run", str(write_case(tmp_path / v, copy.deepcopy(BASE), rows=small_cl_rows(5000))),
                              "--out", str(tmp_path / f"o{v}"), "--quiet"], env_extra={"PSK_VERIFY_THREADS": v})
        assert res.code == 0, res
        outs.append((tmp_path / f"o{v}" / "program.csv").read_bytes())
    assert outs[0] == outs[1]


@given(magnitudes(signed=False), st.sampled_from(["mm", "cm", "m", "in"]), st.sampled_from(["stl", "obj", "ply"]))
@example(4.890275696232835e37, "mm", "stl")  # CI found it: trimesh's normal check overflowed (a RuntimeWarning)
@IMPLIED
def test_mesh_scale_any_magnitude(scale, units, fmt):
    """A closed box mesh scaled by 10^-300..10^308 (and subnormal, 0, inf), in any unit:
    either a watertight mesh whose vertices, in mm, are finite and within the limit and
    equal the file's times the unit (independent product), or one line naming the key."""
    from psk_verify.errors import InputError
    from psk_verify.io.meshes import MAX_MESH_COORD_MM, UNITS_TO_MM, load_mesh

    m = _box_mesh()
    with np.errstate(over="ignore", invalid="ignore"):
        V = m.vertices * scale
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"m.{fmt}"
        import trimesh

        import warnings

        with warnings.catch_warnings(), np.errstate(all="ignore"):  # the writer's own overflow (float32 files)
            warnings.simplefilter("ignore", RuntimeWarning)
            trimesh.Trimesh(V, m.faces, process=False).export(path)

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                got = load_mesh(path.name, units=units, file="case.toml", key="machine.table.fixture_mesh", case_dir=tmp)
            except InputError as exc:
                msg = str(exc)
                assert "\n" not in msg and msg.startswith("case.toml: machine.table.fixture_mesh") and len(msg) < 300, msg
                got = None
        assert not [w for w in caught if issubclass(w.category, RuntimeWarning)], [str(w.message) for w in caught]
    if got is not None:
        assert np.all(np.isfinite(got.vertices)) and np.max(np.abs(got.vertices)) <= MAX_MESH_COORD_MM
        want = np.unique(np.round(np.abs(m.vertices * scale * UNITS_TO_MM[units]), 9))
        assert np.allclose(np.unique(np.round(np.abs(np.asarray(got.vertices)), 9)), want, rtol=1e-6, atol=1e-6)


@pytest.mark.slow
@given(st.sampled_from([("machine", "spindle", "diameter"), ("machine", "platform", "plate_radius"), ("machine", "base", "plate_thickness"),
                        ("machine", "table", "slab_size")]), st.floats(-6.0, 4.0).map(lambda e: 10.0 ** e))
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow], print_blob=True)
def test_slow_body_sizes_never_crash_the_collision_library(path, value):
    """In a real process with the scene on: a body of any accepted size gives a verdict (FCL
    segfaulted, exit 139, on a 1e6 mm spindle), a larger one exit 2 naming the key."""
    data = copy.deepcopy(BASE)
    set_path(data, path, [value, 800.0, 50.0] if path[-1] == "slab_size" else value)
    with tempfile.TemporaryDirectory() as tmp:
        case = write_case(Path(tmp), data, rows=ROWS)
        res = run_subprocess(["run", str(case), "--out", str(Path(tmp) / "o"), "--quiet"], checks="scene", timeout=600)
    assert res.code in (0, 1, 2), res
    assert "Traceback" not in res.stderr
    if res.code == 2:
        assert len(res.stderr.splitlines()) == 1 and str(case) in res.stderr, res.stderr
