"""Outputs: no NaN/inf anywhere, NaN never reads as a pass, deterministic bytes (issue 7)."""
from __future__ import annotations

import copy
import dataclasses
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from psk_verify import verify as verify_module
from psk_verify.io.case import load_case
from psk_verify.io.casefile import CaseDocument
from psk_verify.errors import InputError
from psk_verify.tolerances import DEFAULT_TOLERANCES

from .helpers.fuzzing import CASES, cl_case_data, dump_toml, non_finite_in_outputs, run_main, shuffled, small_cl_rows, write_case

ALL_CASES = sorted(p for p in CASES.rglob("*.toml") if "sweep" not in tomllib.loads(p.read_text()))  # sweep files: tests/test_variant_sweep.py


def _expect(path: Path) -> dict:
    return tomllib.loads(path.read_text()).get("expect", {})


RUNNABLE = [p for p in ALL_CASES if _expect(p).get("exit_status") != 2]
# a case that marks itself slow ([expect] marks = ["slow"], the plugin's convention) is
# scanned in the slow suite (CI) only; so are cases/variants/ (each run whole by
# tests/test_case_library.py in the default run)
PARAMS = [pytest.param(p, id=str(p.relative_to(CASES)),
                       marks=[pytest.mark.slow] if ("slow" in _expect(p).get("marks", [])
                                                    or p.relative_to(CASES).parts[0] == "variants") else [])
          for p in RUNNABLE]


def test_cases_folder_is_not_empty():
    assert len(RUNNABLE) >= 3, ALL_CASES


@pytest.mark.parametrize("case", PARAMS)
def test_every_case_writes_no_nan_or_inf(case, tmp_path):
    """Every output of every case in cases/ (recursively) is free of NaN and inf."""
    out = tmp_path / "out"
    res = run_main(["run", str(case), "--out", str(out), "--quiet"], checks=None)  # every stage's outputs
    assert res.code in (0, 1), res
    for f in ("program.csv", "summary.json", "report.html"):
        assert (out / f).exists(), f
    assert non_finite_in_outputs(out) == []
    s = json.loads((out / "summary.json").read_text())
    assert s["verdict"] == ("pass" if res.code == 0 else "fail")


def test_scanner_finds_planted_nan(tmp_path):
    """The scanner itself can fail: plant NaN/inf in each output and see it reported."""
    (tmp_path / "program.csv").write_text("step,x,reasons\n0,1.5,\n1,nan,\n2,-inf,\n")
    (tmp_path / "summary.json").write_text('{"a": NaN}')
    (tmp_path / "report.html").write_text("<p>margin Infinity mm</p><script type='application/json'>{\"v\": -Infinity}</script>")
    found = non_finite_in_outputs(tmp_path)
    assert any("line 3" in f for f in found) and any("line 4" in f for f in found)
    assert any("summary.json" in f for f in found)
    assert sum("report.html" in f for f in found) == 2


def test_nan_margin_never_reads_as_a_pass(monkeypatch, tmp_path):
    """If a constraint margin were NaN, the step fails (the tests are NaN-failing)."""
    real = verify_module.evaluate_program

    def poisoned(*a, **k):
        kin = real(*a, **k)
        lc = kin.legs
        sm = lc.stroke_margin.copy()
        ba = lc.base_angle.copy()  # the base cone margin is derived from it: NaN there too
        cc = lc.capsule_clearance.copy()
        sm[1, 2] = np.nan
        ba[2, 0] = np.nan
        cc[3, 4] = np.nan
        poisoned = dataclasses.replace(lc, stroke_margin=sm, base_angle=ba, capsule_clearance=cc)
        assert np.isnan(poisoned.base_cone_margin[2, 0])
        return dataclasses.replace(kin, legs=poisoned)

    monkeypatch.setattr(verify_module, "evaluate_program", poisoned)
    case_path = write_case(tmp_path, cl_case_data(), rows=small_cl_rows(5))
    r = verify_module.verify(load_case(case_path), checks=())  # the kinematic flags
    assert r.ok.tolist() == [True, False, False, False, True]
    assert "stroke:3" in r.reasons.step(1)
    assert "base_cone:1" in r.reasons.step(2)
    assert any(c.startswith("leg_leg:") for c in r.reasons.step(3))
    assert r.verdict == "fail"


@pytest.mark.parametrize("value", [1.0e7 * 1.000001, -2.0e7, 1e300])
def test_lengths_beyond_10_km_are_refused(tmp_path, value):
    doc = CaseDocument(tmp_path / "c.toml", {"t": {"x": value, "v": [0.0, value, 1.0]}})
    with pytest.raises(InputError, match=r"c.toml: t.x: expected a length within"):
        doc.section("t").number("x", unit="mm")
    with pytest.raises(InputError, match=r"t.v: .* at \[1\]"):
        doc.section("t").array("v", (3,), unit="mm")
    assert doc.section("t").number("x") == value  # not a length: no bound
    assert DEFAULT_TOLERANCES.max_abs_mm == 1.0e7


# --------------------------------------------------------------------------------------
# determinism
# --------------------------------------------------------------------------------------
def _outputs(out: Path) -> tuple[bytes, dict]:
    s = json.loads((out / "summary.json").read_text())
    run = s.pop("run")
    assert "timings_s" in run
    return (out / "program.csv").read_bytes(), s


def _summary_bytes_without_run(out: Path) -> bytes:
    """summary.json's bytes with the ``run`` field cut out textually (not re-serialized)."""
    text = (out / "summary.json").read_text()
    i = text.index('\n  "run": {')
    j = text.index("\n  }", i) + 4
    return (text[:i] + text[j:]).encode()


CAP = CASES / "paper-ellipsoid-cap.toml"


@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_two_runs_are_byte_identical(tmp_path):
    for k in (1, 2):
        assert run_main(["run", str(CAP), "--out", str(tmp_path / f"o{k}"), "--quiet"], checks=None).code == 0
    a, b = tmp_path / "o1", tmp_path / "o2"
    assert (a / "program.csv").read_bytes() == (b / "program.csv").read_bytes()
    assert _summary_bytes_without_run(a) == _summary_bytes_without_run(b)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_shuffled_key_order_gives_the_same_bytes(tmp_path, seed, monkeypatch):
    """Every table's keys in a random order: the same program.csv and summary.json."""
    data = tomllib.loads(CAP.read_text())
    rng = np.random.default_rng(seed)
    monkeypatch.chdir(tmp_path)
    for k, d in enumerate([data, shuffled(copy.deepcopy(data), rng)]):
        (tmp_path / str(k)).mkdir()
        (tmp_path / str(k) / "case.toml").write_text(dump_toml(d))
    texts = [(tmp_path / str(k) / "case.toml").read_text() for k in (0, 1)]
    assert texts[0] != texts[1]
    for k in (0, 1):
        monkeypatch.chdir(tmp_path / str(k))
        assert run_main(["run", "case.toml", "--out", "out", "--quiet"]).code == 0
    a, b = tmp_path / "0" / "out", tmp_path / "1" / "out"
    assert (a / "program.csv").read_bytes() == (b / "program.csv").read_bytes()
    assert _summary_bytes_without_run(a) == _summary_bytes_without_run(b)


@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_thread_and_core_count_do_not_change_the_bytes(tmp_path):
    """BLAS/OpenMP thread counts 1 vs 2, and the process pinned to one core vs all
    (real processes, CPU affinity set before exec): byte-identical outputs."""
    import os
    import subprocess
    import sys

    from .helpers.fuzzing import REPO

    outs = []
    for threads, pin in (("1", False), ("2", False), ("1", True)):
        env = dict(os.environ, PYTHONPATH=str(REPO))
        env.update({v: threads for v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS")})
        out = tmp_path / f"t{threads}{'-pinned' if pin else ''}"
        pre = (lambda: os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})) if pin else None
        # the bytes compared are program.csv and summary.json: the report and the STL are not written
        p = subprocess.run([sys.executable, "-m", "psk_verify", "run", str(CAP), "--out", str(out), "--quiet",
                            "--format", "csv", "--format", "json"], env=env, capture_output=True, text=True,
                           preexec_fn=pre, timeout=600)
        assert p.returncode == 0, p.stderr
        outs.append(out)
    for other in outs[1:]:
        assert (outs[0] / "program.csv").read_bytes() == (other / "program.csv").read_bytes(), other.name
        assert _summary_bytes_without_run(outs[0]) == _summary_bytes_without_run(other), other.name


def test_blocked_evaluation_gives_the_same_values(monkeypatch, tmp_path):
    """Constraints and forward kinematics run in blocks (bounded memory) on two
    threads: blocks of 7 steps give exactly what one block gives."""
    from psk_verify.kinematics import hexapod, program as kinematics

    rows = np.tile(small_cl_rows(50), (3, 1))
    case = load_case(write_case(tmp_path, cl_case_data(), rows=rows))
    whole = verify_module.verify(case, checks=())
    monkeypatch.setattr(kinematics, "BLOCK", 7)
    monkeypatch.setenv("PSK_VERIFY_THREADS", "2")
    monkeypatch.setattr(hexapod, "FK_BLOCK", 7)
    blocked = verify_module.verify(case, checks=())
    derived = ("base_cone_margin", "platform_cone_margin", "segment_distance", "eq34_ok")  # properties
    for f in [f.name for f in dataclasses.fields(whole.legs) if f.name != "machine"] + list(derived):
        assert np.array_equal(getattr(whole.legs, f), getattr(blocked.legs, f)), f
    for f in [f.name for f in dataclasses.fields(whole.fk)] + ["reason"]:
        assert np.array_equal(getattr(whole.fk, f), getattr(blocked.fk, f)), f
    for f in ("platform_joints", "legs"):
        assert np.array_equal(getattr(whole.poses, f), getattr(blocked.poses, f)), f
    assert np.array_equal(whole.reasons.flags, blocked.reasons.flags)
