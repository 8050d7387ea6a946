"""The report's "What to change" section in a real headless Chromium (issue 15): the
suggested placement's snippet, one row per failure range, and the XY failure map drawn
with exactly the failing steps of program.csv."""
from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from psk_verify.cli import main

from .helpers.browser import Browser

pytestmark = pytest.mark.browser

ROOT = Path(__file__).resolve().parents[1]
CAP = ROOT / "cases" / "paper-ellipsoid-cap.toml"
READY = "document.body.getAttribute('data-rendered') === 'ok'"


def test_what_to_change_section_and_failure_map(tmp_path):
    case = tmp_path / "low.toml"
    case.write_text(CAP.read_text().replace("origin = [0.0, 0.0, 300.0]", "origin = [0.0, 0.0, -200.0]"))
    out = tmp_path / "out"
    assert main(["run", str(case), "--out", str(out), "--quiet", "--checks", "none"]) == 1
    s = json.loads((out / "summary.json").read_text())
    with open(out / "program.csv", newline="") as fh:
        failing = sorted(int(r["step"]) for r in csv.DictReader(fh) if r["ok"] == "0")
    b = Browser()
    try:
        page = b.open(out / "report.html", ready=READY)
        assert page.errors() == [] and page.offpage_requests() == []
        assert b.eval("document.querySelector('pre.snippet').textContent") == s["suggestions"][0]["snippet"]
        assert b.eval("document.querySelectorAll('#range-table tbody tr').length") == len(s["failure_ranges"])
        drawn = b.eval("[].concat.apply([], document.getElementById('failure-map').data.filter(t => t.name !== 'ok').map(t => t.customdata))")
        assert sorted(drawn) == failing
    finally:
        b.close()
