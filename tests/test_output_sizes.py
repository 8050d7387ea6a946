"""Outputs sized by what matters (issue 17): summary.json holds counts, worst values and
ranges, never one entry per step; its numbers are recomputed here from program.csv.

The recomputations read only program.csv (and the machine/travel from summary.json's
own SPEC 8 fields): an independent path from the rows to the digest.
"""
from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest

from psk_verify.io.case import load_case
from psk_verify.cli import main
from psk_verify.scene.results import LEG_PAIR_NAMES
from psk_verify.scene.check import eq34_disagreement
from psk_verify.geometry.toolpath import Toolpath
from psk_verify.io.cl import write_cl_file
from psk_verify.verify import load_toolpath

ROOT = Path(__file__).resolve().parents[1]
CAP = ROOT / "cases" / "paper-ellipsoid-cap.toml"
SUMMARY_MAX_BYTES = 256 * 1024
EQ34_COLS = {"1-2": ("eq34_h12", "leg_leg_12"), "3-4": ("eq34_h34", "leg_leg_34"), "5-6": ("eq34_h56", "leg_leg_56")}


def _cap_cl_file(path: Path, repeats: int, first: int | None = None) -> int:
    """The cap case's raster, run forward and back ``repeats`` times (a continuous path:
    each repeat starts where the last ended); ``first`` keeps its first steps only."""
    tp = load_toolpath(load_case(CAP))
    cl, ax = np.asarray(tp.cl, float), np.asarray(tp.axis, float)
    if first is not None:
        cl, ax = cl[:first], ax[:first]
    parts = [(cl, ax) if r % 2 == 0 else (cl[::-1], ax[::-1]) for r in range(repeats)]
    CL = np.concatenate([p[0] for p in parts])
    AX = np.concatenate([p[1] for p in parts])
    write_cl_file(path, Toolpath(CL, AX, np.zeros(len(CL), int), source=str(path)))
    return len(CL)


def _run(args, capsys) -> int:
    code = main([str(a) for a in args])
    capsys.readouterr()
    return code


def _rows(out: Path) -> list[dict]:
    with open(out / "program.csv", newline="") as f:
        return list(csv.DictReader(f))


def _col(rows, name) -> np.ndarray:
    return np.array([float(r[name]) if r[name] != "" else np.nan for r in rows])


def _assert_kinematic_digest(s: dict, rows: list[dict]) -> None:
    """summary.json's counts and worst values, recomputed from program.csv."""
    n = len(rows)
    assert s["steps"] == n == s["toolpath"]["steps"]
    ok = np.array([r["ok"] == "1" for r in rows])
    assert s["failed_steps"] == int((~ok).sum())
    counts: dict[str, int] = {}
    for r in rows:
        for c in filter(None, r["reasons"].split(";")):
            counts[c] = counts.get(c, 0) + 1
    step_failures = {k: v for k, v in s["failures"].items() if k not in ("excess", "scallop")}
    assert step_failures == counts
    first = next((i for i in range(n) if not ok[i]), None)
    assert (s["first_failure"] is None) == (first is None)
    if first is not None:
        assert s["first_failure"]["step"] == first
    w = s["worst"]
    # each worst value is the extreme of its program.csv column, and sits at the step it names
    for key, col, sense, nd in (("stroke_margin_mm", "stroke_margin_min", min, 6), ("base_cone_deg", "base_cone_max_deg", max, 6),
                                ("platform_cone_deg", "platform_cone_max_deg", max, 6),
                                ("leg_clearance_capsule_mm", "leg_capsule_clearance_min", min, 6), ("rcond", "rcond", min, 9)):
        v = _col(rows, col)
        assert w[key]["value"] == pytest.approx(sense(v[np.isfinite(v)]), abs=0.6 * 10**-nd), key
        assert v[w[key]["step"]] == pytest.approx(w[key]["value"], abs=0.6 * 10**-nd), key
    pair = rows[w["leg_clearance_capsule_mm"]["step"]]["leg_capsule_pair"]
    assert pair == w["leg_clearance_capsule_mm"]["pair"]
    # table: offsets range, steps moved, travel margin (from dx, dy, dz and the travel)
    off = np.stack([_col(rows, c) for c in ("dx", "dy", "dz")], axis=1)
    np.testing.assert_allclose(s["table"]["offset_min"], off.min(axis=0), atol=1e-9)
    np.testing.assert_allclose(s["table"]["offset_max"], off.max(axis=0), atol=1e-9)
    assert s["table"]["steps_moved"] == sum(r["case"] == "2" for r in rows)
    trav = np.array(s["table"]["travel"], float)
    margin = np.minimum(off - trav[:, 0], trav[:, 1] - off).min(axis=1)
    assert w["travel_margin_mm"]["value"] == pytest.approx(margin.min(), abs=1e-8)
    # eq 34 literal failures and the forward-kinematics check
    eq_ok = np.array([r["eq34_ok"] for r in rows])
    assert s["eq34"]["literal_fail_steps"] == int((eq_ok == "0").sum())
    fk = _col(rows, "fk_error_mm")
    assert s["forward_kinematics"]["max_position_error_mm"] == pytest.approx(np.nanmax(fk), abs=1e-9)


def _no_per_step_lists(x, steps: int, path: str = "") -> list[str]:
    """Paths of every list in ``x`` at least as long as the program (a per-step list)."""
    found = []
    if isinstance(x, dict):
        for k, v in x.items():
            found += _no_per_step_lists(v, steps, f"{path}.{k}")
    elif isinstance(x, list):
        if len(x) >= min(steps, 100):
            found.append(path)
        for i, v in enumerate(x):
            found += _no_per_step_lists(v, steps, f"{path}[{i}]")
    return found


@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_long_kinematic_program_summary_is_small_and_recomputes_from_program_csv(tmp_path, capsys):
    """>= 50,000 passing steps, --checks none: summary.json <= 256 KB, no per-step list,
    its numbers equal program.csv's, and two runs give the same bytes except ``run``."""
    cl = tmp_path / "long.csv"
    n = _cap_cl_file(cl, 50)
    assert n >= 50_000
    outs = []
    for name in ("a", "b"):
        out = tmp_path / name
        assert _run(["run", CAP, "--toolpath", cl, "--out", out, "--checks", "none", "--quiet", "--format", "json", "--format", "csv"], capsys) == 0
        outs.append(out)
    size = (outs[0] / "summary.json").stat().st_size
    assert size <= SUMMARY_MAX_BYTES, size
    s = json.loads((outs[0] / "summary.json").read_text())
    assert s["verdict"] == "pass" and s["steps"] == n
    assert _no_per_step_lists(s, n) == []
    _assert_kinematic_digest(s, _rows(outs[0]))
    a, b = (json.loads((o / "summary.json").read_text()) for o in outs)
    a.pop("run"), b.pop("run")
    assert json.dumps(a) == json.dumps(b)


def _eq34_rows_from_csv(rows: list[dict], leg_diameter: float) -> dict[tuple[str, str], list[tuple[int, float | None, float | None]]]:
    """(pair, kind) -> [(step, eq34_h, true_mm)]: eq 34's pairs from their h and true
    distance columns; the other pairs from their ``leg_leg`` reason codes (eq 34 does not
    look at them, so every real collision there is ``true_only``)."""
    out: dict[tuple[str, str], list] = {}
    for i, r in enumerate(rows):
        codes = set(filter(None, r["reasons"].split(";")))
        for pair in LEG_PAIR_NAMES:
            if pair in EQ34_COLS:
                hc, tc = EQ34_COLS[pair]
                if r[tc] == "" or r[hc] == "":
                    continue
                h, t = float(r[hc]), float(r[tc])
                eq_ok, true_ok = h > leg_diameter, t >= 0
                if eq_ok != true_ok:
                    out.setdefault((pair, "true_only" if eq_ok else "eq34_only"), []).append((i, h, t))
            elif f"leg_leg:{pair}" in codes:
                out.setdefault((pair, "true_only"), []).append((i, None, None))
    return out


def test_program_with_every_check_summary_is_small_and_its_eq34_digest_recomputes(tmp_path, capsys):
    """All checks (scene and cut) on a part of the cap path run forward and back: summary.json
    <= 256 KB, and the eq 34 vs true digest equals what program.csv's columns give."""
    cl = tmp_path / "short.csv"
    n = _cap_cl_file(cl, 2, first=150)
    out = tmp_path / "all"
    code = _run(["run", CAP, "--toolpath", cl, "--out", out, "--quiet", "--format", "json", "--format", "csv"], capsys)
    assert code in (0, 1)
    assert (out / "summary.json").stat().st_size <= SUMMARY_MAX_BYTES
    s = json.loads((out / "summary.json").read_text())
    rows = _rows(out)
    assert s["steps"] == n and "scene" in s and "cut" in s
    assert _no_per_step_lists(s, n) == []
    _assert_kinematic_digest(s, rows)
    # the scene's minimum clearance is program.csv's min_clearance column's minimum
    mc = _col(rows, "min_clearance")
    assert s["scene"]["min_clearance"]["value"] == pytest.approx(np.nanmin(mc), abs=6e-7)
    assert rows[s["scene"]["min_clearance"]["step"]]["min_clearance_pair"] == s["scene"]["min_clearance"]["pair"]
    # eq 34 vs true: every count, step range and worst value
    d = s["scene"]["eq34_vs_true"]
    got = _eq34_rows_from_csv(rows, s["machine"]["leg_diameter"])
    assert sum(len(v) for (p, k), v in got.items() if k == "eq34_only") == d["counts"]["eq34_only"] > 0
    assert sum(len(v) for (p, k), v in got.items() if k == "true_only") == d["counts"]["true_only"]
    for kind in ("eq34_only", "true_only"):
        assert d["steps"][kind] == len({i for (p, k), v in got.items() if k == kind for i, _, _ in v})
    assert {(p, k) for p, v in d["pairs"].items() for k in v} == set(got)
    for (pair, kind), v in got.items():
        e = d["pairs"][pair][kind]
        steps = [i for i, _, _ in v]
        assert (e["count"], e["first_step"], e["last_step"]) == (len(v), min(steps), max(steps))
        if pair in EQ34_COLS:
            key = 1 if kind == "eq34_only" else 2
            best = min(x[key] for x in v)
            assert (e["worst"]["eq34_h"] if kind == "eq34_only" else e["worst"]["true_mm"]) == pytest.approx(best, abs=6e-7)
            w = rows[e["worst"]["step"]]
            assert float(w[EQ34_COLS[pair][0]]) == pytest.approx(e["worst"]["eq34_h"], abs=6e-7)
            assert float(w[EQ34_COLS[pair][1]]) == pytest.approx(e["worst"]["true_mm"], abs=6e-7)


def _brute_rows(h, true, D):
    """The disagreement rows, one Python loop per step and pair (the former table's rule)."""
    rows = []
    for n in range(true.shape[0]):
        for c, pair in enumerate(LEG_PAIR_NAMES):
            t = true[n, c]
            if not math.isfinite(t):
                continue
            e = h[n, ("1-2", "3-4", "5-6").index(pair)] if pair in EQ34_COLS else None
            eq_ok = True if e is None else e > D
            if eq_ok != (t >= 0):
                rows.append((n, pair, e, t, "true_only" if eq_ok else "eq34_only"))
    return rows


def test_eq34_digest_equals_the_brute_force_rows_aggregated(rng):
    N, D = 400, 30.0
    h = rng.uniform(-40, 80, (N, 3))
    true = rng.uniform(-5, 40, (N, 15))
    true[rng.choice(N, 20, replace=False)] = np.nan  # steps without a pose: measured nowhere
    h[::7, 0] = D  # h = D_c exactly: the literal test h > D_c fails
    true[::11, 3] = 0.0  # touching counts as clear (true >= 0)
    d = eq34_disagreement(h, true, D)
    rows = _brute_rows(h, true, D)
    assert d["counts"] == {k: sum(r[4] == k for r in rows) for k in ("eq34_only", "true_only")}
    assert d["steps"] == {k: len({r[0] for r in rows if r[4] == k}) for k in ("eq34_only", "true_only")}
    groups: dict = {}
    for r in rows:
        groups.setdefault((r[1], r[4]), []).append(r)
    assert {(p, k) for p, v in d["pairs"].items() for k in v} == set(groups)
    for (pair, kind), rs in groups.items():
        e = d["pairs"][pair][kind]
        assert (e["count"], e["first_step"], e["last_step"]) == (len(rs), rs[0][0], rs[-1][0])
        key = 2 if kind == "eq34_only" else 3
        worst = min(rs, key=lambda r: (r[key], r[0]))  # smallest value, first step on ties
        assert e["worst"] == {"step": worst[0], "eq34_h": worst[2], "true_mm": worst[3]}
    assert json.loads(json.dumps(d)) == d  # JSON-ready as it is


REPORT_MAX_BYTES = 8 * 1024 * 1024


def test_report_of_a_long_failing_program_is_bounded(tmp_path, capsys):
    """50,950 steps, every one failing (``singular``: max_condition = 1 makes any pose
    fail, and leaves the table planner alone): report.html stays under 8 MB, lists the
    first TABLE_ROWS_MAX failing steps and says so, and the compressed plotly block is
    the installed bundle, byte for byte."""
    import base64
    import gzip
    import re

    from plotly.offline import get_plotlyjs

    from psk_verify.report.model import TABLE_ROWS_MAX

    cl = tmp_path / "long.csv"
    n = _cap_cl_file(cl, 50)
    case = tmp_path / "singular.toml"
    case.write_text(CAP.read_text().replace("[expect]", "[tolerance]\nmax_condition = 1.0\n\n[expect]", 1))
    out = tmp_path / "out"
    assert _run(["run", case, "--toolpath", cl, "--out", out, "--checks", "none", "--quiet", "--format", "html", "--format", "json"], capsys) == 1
    s = json.loads((out / "summary.json").read_text())
    assert s["failed_steps"] == n and s["failures"] == {"singular": n}
    size = (out / "report.html").stat().st_size
    assert size <= REPORT_MAX_BYTES, size
    page = (out / "report.html").read_text(encoding="utf-8")
    assert page.count('<tr id="fail-') == TABLE_ROWS_MAX < n
    assert f"The first {TABLE_ROWS_MAX} of {n} failing steps are listed" in page
    blob = re.search(r'<script type="application/octet-stream" id="plotly-gz">(.*?)</script>', page, re.S).group(1)
    assert gzip.decompress(base64.b64decode(blob)).decode("utf-8") == get_plotlyjs()


def test_scene_columns_match_the_reference_writer_and_the_scene(tmp_path):
    """With the scene, program.csv's leg_leg_12/34/56 are the scene's real-shape distances
    of those pairs (6 decimals), as the per-field reference writer writes them."""
    import io

    from psk_verify.report.program_csv import write_program_csv
    from psk_verify.verify import verify

    from .helpers.program_csv import reference_program_csv

    cl = tmp_path / "short.csv"
    _cap_cl_file(cl, 1, first=120)
    r = verify(load_case(CAP), toolpath_override=cl, checks=("scene",))
    a, b = io.StringIO(), io.StringIO()
    write_program_csv(r, a)
    reference_program_csv(r, b)
    assert a.getvalue() == b.getvalue()
    rows = list(csv.DictReader(io.StringIO(a.getvalue())))
    for pair, (_, col) in EQ34_COLS.items():
        want = r.scene.leg_leg[:, LEG_PAIR_NAMES.index(pair)]
        np.testing.assert_allclose(_col(rows, col), want, atol=5e-7)
