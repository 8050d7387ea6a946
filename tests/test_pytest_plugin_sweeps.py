"""A sweep file's variants as pytest items (issue 16), run inside pytester as tests/test_pytest_plugin.py does.

What each variant must give is known without the plugin: with the table held at zero
offset (travel of +-0.5 mm, increment 1 mm: no other lattice point inside), the legs'
closest axis distance over the cap's program is computed here by the independent segment
distance of tests/test_variant_sweep.py; a diameter below it must pass, one above it must
fail with ``leg_leg``.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

# as in tests/test_pytest_plugin.py: keep the nanobind extensions loaded across the inner runs
import fcl  # noqa: F401
import manifold3d  # noqa: F401
import trimesh  # noqa: F401

import psk_verify.cut.simulate  # noqa: F401
import psk_verify.report.outputs  # noqa: F401
import psk_verify.scene.check  # noqa: F401

from .test_variant_sweep import CAP, PINNED, TRAVEL, leg_axis_distances

pytest_plugins = ["pytester"]
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def closest(tmp_path_factory):
    """The closest leg-axis distance over the pinned cap's program (mm), computed here."""
    d = tmp_path_factory.mktemp("closest")
    (d / "base.toml").write_text(CAP.replace(TRAVEL, PINNED))
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-m", "psk_verify", "run", str(d / "base.toml"), "--checks", "none", "--format", "csv",
                        "--format", "json", "--out", str(d / "run"), "--quiet"], capture_output=True, text=True, env=env, timeout=600)
    assert r.returncode == 0, r.stderr
    dist, _ = leg_axis_distances(d / "run")
    return float(dist.min())


@pytest.fixture
def run(pytester, monkeypatch):
    monkeypatch.setenv("PYTEST_DISABLE_PLUGIN_AUTOLOAD", "1")

    def go(*args):
        return pytester.runpytest_inprocess("-p", "psk_verify.pytest_plugin", "-p", "no:cacheprovider", *args)

    return go


def sweep(pytester, body: str, diameters) -> Path:
    (pytester.path / "cases").mkdir(exist_ok=True)
    (pytester.path / "cases" / "base.toml").write_text(CAP.replace(TRAVEL, PINNED))
    p = pytester.path / "cases" / "legs.toml"
    p.write_text('[sweep]\nbase = "base.toml"\nchecks = "none"\n[sweep.grid]\n'
                 f'"machine.hexapod.leg_diameter" = [{", ".join(map(repr, diameters))}]\n' + body)
    return p


def test_each_variant_is_an_item_checked_against_its_expectation(pytester, run, closest):
    below, above = round(closest - 1.0, 3), round(closest + 0.5, 3)
    sweep(pytester, '[sweep.expect]\nverdict = "pass"\n[sweep.expect.variant.v001]\nverdict = "fail"\nmust_include = ["leg_leg"]\n',
          [below, above])
    r = run("cases", "-v")
    r.assert_outcomes(passed=3)  # the base case and the two variants
    r.stdout.fnmatch_lines([f"*cases/legs.toml::v000?machine.hexapod.leg_diameter={below}? PASSED*",
                            f"*cases/legs.toml::v001?machine.hexapod.leg_diameter={above}? PASSED*"])


def test_a_variant_that_misses_its_expectation_fails_readably(pytester, run, closest):
    above = round(closest + 0.5, 3)
    sweep(pytester, '[sweep.expect]\nverdict = "pass"\n', [above])
    r = run("cases/legs.toml")
    r.assert_outcomes(failed=1)
    r.stdout.fnmatch_lines(["*case v000?machine.hexapod.leg_diameter=*", "*expected vs got:*", "*verdict*", "*leg_leg:*"])
    assert "Traceback" not in r.stdout.str()


def test_a_refused_variant_can_be_expected(pytester, run):
    sweep(pytester, '[sweep.expect]\nverdict = "pass"\n[sweep.expect.variant.v001]\nexit_status = 2\nerror_contains = "leg_diameter"\n',
          [30.0, -1.0])
    r = run("cases/legs.toml", "-v")
    r.assert_outcomes(passed=2)


@pytest.mark.parametrize("body, message", [
    ("", "*malformed sweep*legs.toml: sweep.expect: missing table*"),
    ('[sweep.expect]\nverdict = "pass"\n[sweep.expect.variant.v009]\nverdict = "fail"\n', "*sweep.expect.variant.v009: no such variant (this sweep has v000..v001)*"),
    ('[sweep.expect]\nverdict = "maybe"\n', "*sweep.expect.verdict: expected \"pass\" or \"fail\"*"),
    ('[sweep.expect]\nmarks = ["slow"]\n', "*sweep.expect: expected at least verdict*"),
])
def test_a_sweep_without_a_valid_expectation_is_a_collection_error(pytester, run, body, message):
    sweep(pytester, body, [30.0, 40.0])
    r = run("cases/legs.toml")
    r.assert_outcomes(errors=1)
    r.stdout.fnmatch_lines([message])


def test_psk_out_keeps_each_variants_outputs(pytester, run, tmp_path):
    sweep(pytester, '[sweep.expect]\nverdict = "pass"\n', [30.0])
    r = run("cases/legs.toml", "--psk-out", str(tmp_path / "kept"))
    r.assert_outcomes(passed=1)
    folder = tmp_path / "kept" / "legs" / "v000"
    assert (folder / "program.csv").is_file() and "expected (all met):" in (folder / "expect.txt").read_text()
