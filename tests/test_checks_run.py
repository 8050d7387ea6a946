"""A verdict says what was checked: ``checks_run`` in summary.json, the console names the
checks that did not run, and unknown case keys always reach stderr (also under --quiet)."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from psk_verify.cli import main

ROOT = Path(__file__).resolve().parents[1]
CAP = (ROOT / "cases" / "paper-ellipsoid-cap.toml").read_text()
# 18 steps at the crown of the cap case: every check runs in seconds, and the part passes
SMALL = CAP.replace("max_surface_tilt_deg = 12.0", "region_box = [[-1.0, -1.0], [1.0, 1.0]]", 1)
assert SMALL != CAP


@pytest.mark.parametrize(
    "checks, ran, scope",
    [
        ("none", ["kinematics"], "kinematics only; scene and cut not run"),
        ("scene", ["kinematics", "scene"], "cut not run"),
        ("cut", ["kinematics", "cut"], "scene not run"),
        ("cut,scene", ["kinematics", "scene", "cut"], ""),
    ],
)
def test_verdict_names_the_checks_that_did_not_run(tmp_path, capsys, checks, ran, scope):
    case = tmp_path / "small.toml"
    case.write_text(SMALL)
    out = tmp_path / "o"
    code = main(["run", str(case), "--out", str(out), "--checks", checks])
    stdout, _ = capsys.readouterr()
    s = json.loads((out / "summary.json").read_text())
    assert s["checks_run"] == ran
    assert ("scene" in s) == ("scene" in ran) and ("cut" in s) == ("cut" in ran)
    assert code == 0 and s["verdict"] == "pass"
    first = stdout.splitlines()[0]
    if scope:
        assert first in (f"paper-ellipsoid-cap: PASS {d} {scope}" for d in ("\u2014", "-")), first
    else:
        assert first == "paper-ellipsoid-cap: PASS"
    assert "feasible and safe" not in stdout
    report = (out / "report.html").read_text()
    assert (f'id="verdict-scope">{scope}<' in report) if scope else ('id="verdict-scope"' not in report)
    assert ("Every step is feasible and safe." in report) == (scope == "")


def test_unknown_key_reaches_stderr_under_quiet(tmp_path, capsys):
    case = tmp_path / "typo.toml"
    case.write_text(SMALL.replace("clearance = 1.0", "clearance = 1.0\nclearence = 5.0", 1))
    code = main(["run", str(case), "--out", str(tmp_path / "o"), "--checks", "none", "--quiet"])
    stdout, stderr = capsys.readouterr()
    assert code == 0 and stdout == ""
    assert stderr.splitlines() == [f"psk-verify: warning: {case}: unknown key machine.clearence (ignored)"]
