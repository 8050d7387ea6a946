"""Toolpath files through the command line (issue 13): the round trip CSV = APT = Heidenhain,
``[toolpath] format`` / ``reference``, program.csv ``source_line``, summary.json ``warnings``."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from psk_verify.cli import main
from psk_verify.io.apt import write_apt_file
from psk_verify.io.case import load_case
from psk_verify.io.cl import write_cl_file
from psk_verify.io.heidenhain import write_heidenhain_file
from psk_verify.verify import load_toolpath

ROOT = Path(__file__).resolve().parents[1]
CAP = ROOT / "cases" / "paper-ellipsoid-cap.toml"
DATA = Path(__file__).parent / "data" / "toolpaths"


def run(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def _case(tmp_path, extra: str, name="case.toml"):
    """The cap case with ``extra`` added to its [toolpath] table."""
    text = CAP.read_text()
    anchor = 'pattern = "zigzag"\n'
    assert anchor in text
    p = tmp_path / name
    p.write_text(text.replace(anchor, anchor + extra, 1))
    return p


def _rows(path):
    with open(path) as f:
        return list(csv.reader(f))


def _without_source_line(rows):
    i = rows[0].index("source_line")
    assert i == len(rows[0]) - 1  # after every existing column
    return [r[:i] + r[i + 1:] for r in rows]


def test_round_trip_csv_apt_heidenhain_identical_program(tmp_path, capsys):
    """The cap case's raster written as CSV (centres), APT (centres) and Heidenhain (tips)
    and run with every check: the same program.csv apart from source_line, which is
    each file's own line of the step (counted here from the files' text)."""
    case = load_case(CAP)
    tp = load_toolpath(case)
    R = case.tool.radius
    files = {"csv": tmp_path / "cap.csv", "apt": tmp_path / "cap.apt", "h": tmp_path / "cap.h"}
    write_cl_file(files["csv"], tp)
    write_apt_file(files["apt"], tp, tool_radius=R)
    write_heidenhain_file(files["h"], tp, tool_radius=R, reference="tip")
    cases = {"csv": CAP, "apt": _case(tmp_path, 'reference = "centre"\n', "c.toml"),
             "h": _case(tmp_path, 'reference = "tip"\n', "t.toml")}
    progs = {}
    for k, f in files.items():
        code, _, err = run(["run", cases[k], "--toolpath", f, "--out", tmp_path / f"o-{k}", "--quiet"], capsys)
        assert code == 0, err
        progs[k] = _rows(tmp_path / f"o-{k}" / "program.csv")
    base = _without_source_line(progs["csv"])
    assert len(base) == len(tp) + 1
    for k in ("apt", "h"):
        assert _without_source_line(progs[k]) == base, k
    # source_line: the line of each step's record in its file
    want = {"csv": [n for n, t in enumerate(files["csv"].read_text().splitlines(), 1) if n > 1],
            "apt": [n for n, t in enumerate(files["apt"].read_text().splitlines(), 1) if t.startswith("GOTO/")],
            "h": [n for n, t in enumerate(files["h"].read_text().splitlines(), 1) if " LN " in t]}
    for k, rows in progs.items():
        assert [int(r[-1]) for r in rows[1:]] == want[k], k


def test_missing_reference_is_exit_2_naming_the_key(tmp_path, capsys):
    code, _, err = run(["run", CAP, "--toolpath", DATA / "finish-tip.h", "--out", tmp_path / "o", "--checks", "none"], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and f"{CAP}: toolpath.reference: required" in lines[0], err
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("extra, key", [('format = "gcode"\n', "toolpath.format"),
                                        ('reference = "nose"\n', "toolpath.reference")])
def test_bad_format_or_reference_is_exit_2(tmp_path, capsys, extra, key):
    p = _case(tmp_path, extra)
    code, _, err = run(["run", p, "--out", tmp_path / "o", "--checks", "none"], capsys)
    assert code == 2 and f"{p}: {key}: expected one of" in err.strip(), err


def test_format_key_decides_over_the_extension(tmp_path, capsys):
    """An APT file named .txt: read as CSV by its extension (refused at line 1's header),
    as APT with [toolpath] format = "apt"."""
    f = tmp_path / "job.txt"
    f.write_text("UNITS/MM\nCUTTER/5,2.5\nGOTO/0,0,22.5,0,0,1\nGOTO/1,0,22.5\n")
    code, _, err = run(["run", CAP, "--toolpath", f, "--out", tmp_path / "o1", "--checks", "none", "--quiet"], capsys)
    assert code == 2 and f"{f}: line 1: expected the header" in err
    p = _case(tmp_path, 'format = "apt"\nreference = "centre"\n')
    code, _, err = run(["run", p, "--toolpath", f, "--out", tmp_path / "o2", "--checks", "none", "--quiet"], capsys)
    assert code in (0, 1), err
    rows = _rows(tmp_path / "o2" / "program.csv")
    assert [r[-1] for r in rows[1:]] == ["3", "4"]
    assert [float(v) for v in rows[2][4:7]] == [0.0, 0.0, 1.0]  # the 3-value GOTO kept the axis


def test_unsupported_word_through_the_cli(tmp_path, capsys):
    f = tmp_path / "job.apt"
    f.write_text("UNITS/MM\nGOTO/0,0,22.5,0,0,1\nCIRCLE/0,0,22.5,0,0,1,3\nGOTO/1,0,22.5\n")
    p = _case(tmp_path, 'reference = "centre"\n')
    code, _, err = run(["run", p, "--toolpath", f, "--out", tmp_path / "o", "--checks", "none"], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith(f"psk-verify: error: {f}: line 3: CIRCLE:"), err
    assert not (tmp_path / "o").exists()


def test_normalised_axes_in_summary_warnings_and_stderr(tmp_path, capsys):
    f = tmp_path / "cl.csv"
    f.write_text("x,y,z,i,j,k\n0,0,22.5,0,0,1\n0.5,0,22.5,0.0000,0.2588,0.9659\n1,0,22.5,0,0,1.0004\n")
    code, _, err = run(["run", CAP, "--toolpath", f, "--out", tmp_path / "o", "--checks", "none", "--quiet"], capsys)
    assert code in (0, 1), err
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    w = [x for x in s["warnings"] if "tool axes" in x]
    assert len(w) == 1 and w[0].startswith(f"{f}: 2 tool axes") and "first on line 3" in w[0] and "0.0004, line 4" in w[0], s["warnings"]
    assert f"warning: {w[0]}" in err
    rows = _rows(tmp_path / "o" / "program.csv")
    t = np.array([[float(v) for v in r[4:7]] for r in rows[1:]])
    assert np.allclose(np.linalg.norm(t, axis=1), 1.0, atol=1e-11)  # written normalised (12 decimals)


def test_scene_command_reads_an_apt_file(tmp_path, capsys):
    case = load_case(CAP)
    tp = load_toolpath(case)
    f = tmp_path / "cap.cls"
    write_apt_file(f, tp, tool_radius=case.tool.radius)
    p = _case(tmp_path, 'reference = "centre"\n')
    code, out, err = run(["scene", p, "--toolpath", f, "--step", 5, "--out", tmp_path / "s.stl"], capsys)
    assert code == 0 and (tmp_path / "s.stl").stat().st_size > 0, err
