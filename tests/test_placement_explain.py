"""Suggested placement and failures explained (issue 15)."""
from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from psk_verify.cli import main
from psk_verify.io.case import load_case
from psk_verify.kinematics.constraints import evaluate_legs
from psk_verify.kinematics.hexapod import inverse_kinematics
from psk_verify.kinematics.placement import placement_scores, suggest_origin
from psk_verify.kinematics.hexapod import platform_rotation
from psk_verify.report.explain import MAX_RANGES, explain, failure_ranges
from psk_verify.verify import load_toolpath, verify

ROOT = Path(__file__).resolve().parents[1]
CAP = ROOT / "cases" / "paper-ellipsoid-cap.toml"


def _low_case(tmp_path, dz=-500.0, name="low.toml"):
    text = CAP.read_text()
    old = "origin = [0.0, 0.0, 300.0]"
    assert old in text
    p = tmp_path / name
    p.write_text(text.replace(old, f"origin = [0.0, 0.0, {300.0 + dz}]").replace('verdict = "pass"', 'verdict = "fail"'))
    return p


@pytest.fixture(scope="module")
def low_run(tmp_path_factory):
    """The paper case with the workpiece 500 mm too low, run by the CLI (all checks)."""
    tmp = tmp_path_factory.mktemp("low")
    case = _low_case(tmp)
    out = tmp / "out"
    import contextlib
    import io

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = main(["run", str(case), "--out", str(out)])
    return code, buf.getvalue(), json.loads((out / "summary.json").read_text()), out


def test_low_workpiece_gets_a_suggestion_that_pasted_passes(low_run, tmp_path, capsys):
    code, console, s, _ = low_run
    assert code == 1 and s["verdict"] == "fail"
    assert s["failures"].get("orientation", 0) > 0 and any(k.startswith("stroke:") for k in s["failures"])
    (sg,) = s["suggestions"]
    assert sg["key"] == "workpiece.origin" and sg["feasible_steps"] == s["steps"] and sg["current_feasible_steps"] == 0
    # paste the snippet into the failing case: the full verification (scene and cut) passes
    text = _low_case(tmp_path).read_text()
    origin_line = re.search(r"^origin = .*$", sg["snippet"], re.M).group(0)
    pasted = tmp_path / "pasted.toml"
    pasted.write_text(re.sub(r"^origin = \[0\.0, 0\.0, -200\.0\]$", origin_line, text, count=1, flags=re.M).replace('verdict = "fail"', 'verdict = "pass"'))
    assert origin_line in pasted.read_text()
    code2 = main(["run", str(pasted), "--out", str(tmp_path / "pasted-out"), "--quiet"])
    assert code2 == 0, json.loads((tmp_path / "pasted-out" / "summary.json").read_text())["failures"]
    # the console ends with what to change: the snippet
    tail = console.rstrip().splitlines()
    assert any(origin_line in l for l in tail[-10:]) and "to change" in console.split("outputs:")[-1]


def test_placement_count_is_the_reference_chains(tmp_path):
    """The suggested origin's feasible count, recomputed by IK + evaluate_legs at zero offset."""
    case = load_case(_low_case(tmp_path))
    tp = load_toolpath(case)
    p = suggest_origin(case.machine, case.table, tp.cl, tp.axis, case.workpiece_origin, case.tolerances)
    poses = inverse_kinematics(case.machine, tp.cl + p.origin, tp.axis, case.tolerances)
    lc = evaluate_legs(case.machine, poses.platform2machine, poses.legs, case.tolerances)
    ok = lc.hexapod_ok() & poses.reachable
    assert np.array_equal(ok, p.feasible) and p.feasible_steps == len(tp)
    assert np.isclose(p.min_margin_mm, lc.min_margin_mm().min())
    poses0 = inverse_kinematics(case.machine, tp.cl + case.workpiece_origin, tp.axis, case.tolerances)
    assert p.current_feasible == int((evaluate_legs(case.machine, poses0.platform2machine, poses0.legs, case.tolerances).hexapod_ok()).sum()) == 0
    assert np.allclose(p.shift, np.round(p.shift))  # whole millimetres, as the snippet prints


def test_placement_scores_against_brute_force(tmp_path, rng):
    """placement_scores (vectorised over origins) against one reference evaluation per origin."""
    case = load_case(CAP)
    tp = load_toolpath(case)
    idx = rng.choice(len(tp), 12, replace=False)
    R, _ = platform_rotation(tp.axis[idx], case.machine.twist, tol=case.tolerances)
    origins = case.workpiece_origin + rng.uniform(-350, 350, (40, 3))
    count, worst = placement_scores(case.machine, R, tp.cl[idx], origins, True)
    for c, o in enumerate(origins):
        poses = inverse_kinematics(case.machine, tp.cl[idx] + o, tp.axis[idx], case.tolerances)
        lc = evaluate_legs(case.machine, poses.platform2machine, poses.legs, case.tolerances)
        assert count[c] == int(lc.hexapod_ok().sum())
        if count[c] == len(idx):
            assert np.isclose(worst[c], lc.min_margin_mm().min())


def test_failure_ranges_by_hand():
    ok = np.array([1, 0, 0, 1, 0, 1, 1, 0], bool)
    assert failure_ranges(ok) == [(1, 2), (4, 4), (7, 7)]
    assert failure_ranges(np.ones(4, bool)) == []


def test_summary_failure_ranges_match_program_csv(low_run):
    """Ranges recomputed from program.csv's ok column; codes are the union of the rows' reasons."""
    import csv

    _, _, s, out = low_run
    rows = list(csv.DictReader((out / "program.csv").open()))
    bad = [int(r["ok"]) == 0 for r in rows]
    want = []
    for i, b in enumerate(bad):
        if b and (i == 0 or not bad[i - 1]):
            want.append([i, i])
        elif b:
            want[-1][1] = i
    got = [[r["start"], r["end"]] for r in s["failure_ranges"]]
    assert got == want[:MAX_RANGES]
    for r in s["failure_ranges"]:
        codes = set()
        for row in rows[r["start"]:r["end"] + 1]:
            codes |= {c for c in row["reasons"].split(";") if c}
        assert set(r["codes"]) == codes and r["binding"] in codes
        span = f"step {r['start']}" if r["start"] == r["end"] else f"steps {r['start']}-{r['end']}"
        assert r["explanation"].startswith(span + ": ")
    assert s["failure_ranges_unlisted"] == {"ranges": max(0, len(want) - MAX_RANGES),
                                            "steps": sum(b - a + 1 for a, b in want[MAX_RANGES:])}


def test_range_sentence_gives_the_largest_tilt_of_the_workspace_map(tmp_path):
    """A cone-bound range: the sentence's angle is the reference chain's, and its 'largest
    feasible tilt here' is where a dense scan at that step's CL and azimuth first fails."""
    # a CL file: vertical, then tilted 40 deg toward +x (past the ~33 deg the cones allow), then vertical
    cl = tmp_path / "cl.csv"
    th = np.radians(40.0)
    rows = ["x,y,z,i,j,k"] + ["0,0,72.139,0,0,1"] * 3 + [f"0,0,72.139,{np.sin(th):.9f},0,{np.cos(th):.9f}"] * 4 + ["0,0,72.139,0,0,1"] * 2
    cl.write_text("\n".join(rows) + "\n")
    text = CAP.read_text().replace('[[-300, 300], [-300, 300], [-200, 200]]', '[[-0.5, 0.5], [-0.5, 0.5], [-0.5, 0.5]]')
    case_p = tmp_path / "case.toml"
    case_p.write_text(text)
    case = load_case(case_p)
    from dataclasses import replace

    from psk_verify.io.cl import read_cl_file

    tp = read_cl_file(cl)
    if tp.source_line is None:  # the reader may not record lines yet: the record's field is what is tested
        tp = replace(tp, source_line=np.arange(2, len(tp) + 2))
    r = verify(case, toolpath=tp, checks=())
    ex = r.explained
    (rng,) = ex["failure_ranges"]
    assert (rng["start"], rng["end"]) == (3, 6) and rng["source_lines"] == [5, 8]
    assert rng["binding"].startswith("platform_cone:") or rng["binding"] == "orientation"
    m = re.search(r"largest feasible tilt here is ([0-9.]+) deg", rng["explanation"])
    assert m, rng["explanation"]
    i = rng["worst_step"]
    dense = np.radians(np.arange(0, 60, 0.01))
    axes = np.stack([np.sin(dense), np.zeros_like(dense), np.cos(dense)], -1)
    poses = inverse_kinematics(case.machine, np.repeat(r.cl_machine[i][None], len(dense), 0), axes, case.tolerances)
    ok = evaluate_legs(case.machine, poses.platform2machine, poses.legs, case.tolerances).hexapod_ok()
    first = np.degrees(dense[np.argmin(ok)])
    assert abs(float(m.group(1)) - first) <= 0.06, (m.group(1), first)


def test_passing_run_has_empty_explanations():
    r = verify(load_case(CAP), checks=())
    ex = explain(r)
    assert ex == {"failure_ranges": [], "failure_ranges_unlisted": {"ranges": 0, "steps": 0}, "suggestions": []}


@pytest.mark.parametrize("block", [7, 1000])
def test_placement_in_blocks_is_the_whole_programs(tmp_path, monkeypatch, block):
    """suggest_origin takes the program PLACEMENT_BLOCK steps at a time (outmem): the same
    origin, counts, per-step feasibility and margin as with one block of every step."""
    from psk_verify.kinematics import placement

    case = load_case(_low_case(tmp_path, dz=-380.0))  # part of the program reachable: a real ranking
    tp = load_toolpath(case)
    args = (case.machine, case.table, tp.cl, tp.axis, case.workpiece_origin, case.tolerances)
    monkeypatch.setattr(placement, "PLACEMENT_BLOCK", 1 << 30)
    whole = suggest_origin(*args)
    monkeypatch.setattr(placement, "PLACEMENT_BLOCK", block)
    got = suggest_origin(*args)
    assert whole is not None and len(tp) > block
    assert np.array_equal(got.origin, whole.origin) and np.array_equal(got.feasible, whole.feasible)
    assert (got.feasible_steps, got.current_feasible, got.candidates) == (whole.feasible_steps, whole.current_feasible, whole.candidates)
    assert got.min_margin_mm == whole.min_margin_mm


def test_failure_ranges_unlisted_are_counted_from_the_arrays():
    """Many ranges (every other step fails): the first MAX_RANGES listed, the rest counted."""
    from psk_verify.report.explain import MAX_RANGES, _range_bounds

    ok = np.ones(1001, bool)
    ok[1::2] = False
    starts, ends = _range_bounds(ok)
    assert list(zip(starts.tolist(), ends.tolist())) == failure_ranges(ok) == [(i, i) for i in range(1, 1001, 2)]
    assert len(starts) - MAX_RANGES == 500 - MAX_RANGES
