"""program.csv's vectorized writer against the first, per-field writer (tests/helpers/program_csv.py).

The chunked column writer in ``report/program_csv.py`` exists for scale (10^6 steps); this
reference is the straightforward per-row, per-field version it replaced. Both
must give the same bytes on results that exercise every column: unreachable
steps (empty fields), failing steps (reason codes), a table that moves, twist.
"""
from __future__ import annotations

import io

import numpy as np

from psk_verify.report import program_csv
from psk_verify.io.case import load_case
from psk_verify.report.program_csv import fixed_decimals, write_program_csv
from psk_verify.verify import verify

from .helpers.fuzzing import CASES, cl_case_data, small_cl_rows, tilted_axes, write_case
from .helpers.program_csv import reference_program_csv


def _odd_rows():
    rows = small_cl_rows(40)
    rows[3, 3:] = [0.0, 0.0, -1.0]  # unreachable
    rows[5, 3:] = tilted_axes([60.0], [30.0])[0]  # the table must move or it fails
    rows[6, :3] = [0.0, 0.0, 900.0]  # out of stroke
    rows[7, 3:] = tilted_axes([120.0], [200.0])[0]
    rows[8, :3] = [-1e-12, 0.0, 22.5]  # rounds to -0.000000000
    rows[9, 3:] = [0.0, 0.0, 1.0]
    return rows


def _cases(tmp_path):
    out = [load_case(CASES / "paper-ellipsoid-cap.toml")]
    out.append(load_case(write_case(tmp_path / "odd", cl_case_data(), rows=_odd_rows())))
    d = cl_case_data()
    d["machine"]["hexapod"]["twist_deg"] = 12.5
    out.append(load_case(write_case(tmp_path / "twist", d, rows=_odd_rows())))
    out.append(load_case(CASES / "radial-singular.toml"))
    return out


def test_vectorized_writer_matches_the_reference(tmp_path, monkeypatch):
    monkeypatch.setattr(program_csv, "CSV_CHUNK", 7)  # many chunks, a short last one
    for k, case in enumerate(_cases(tmp_path)):
        r = verify(case, checks=())  # the kinematic columns (the scene on far-off steps is slow)
        a, b = io.StringIO(), io.StringIO()
        write_program_csv(r, a)
        reference_program_csv(r, b)
        assert a.getvalue() == b.getvalue(), case.name
        assert len(a.getvalue().splitlines()) == r.steps + 1


def test_the_odd_rows_exercise_every_kind_of_field(tmp_path):
    case = load_case(write_case(tmp_path / "odd", cl_case_data(), rows=_odd_rows()))
    r = verify(case, checks=())
    text = io.StringIO()
    write_program_csv(r, text)
    lines = text.getvalue().splitlines()
    header = lines[0].split(",")
    rows = [dict(zip(header, ln.split(","))) for ln in lines[1:]]
    assert rows[3]["d1"] == "" and "unreachable" in rows[3]["reasons"]
    assert rows[6]["ok"] == "0" and rows[6]["reasons"]
    assert rows[8]["x"].startswith("0.000000000") or not rows[8]["x"].startswith("-0.000000000")
    assert any(r_["case"] == "2" for r_ in rows)  # the table moved at least once
    assert "-0.000000000," not in text.getvalue()


def test_column_formatting_edge_values():
    v = np.array([-0.0, -1e-13, -4.9e-10, -5.1e-10, 1.5, np.nan, np.inf, -np.inf, 2.0])
    got = program_csv._column(v, 9, np.array([0, 0, 0, 0, 0, 0, 0, 0, 1], bool))
    want = [fixed_decimals(float(x), 9) for x in v[:-1]] + [""]
    assert got == want
    assert got[:4] == ["0.000000000", "0.000000000", "0.000000000", "-0.000000001"]
