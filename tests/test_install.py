"""Reproducible installs: bounded version ranges, a fresh resolve in CI, versions in summary.json."""
from __future__ import annotations

import json
import re
import shlex
import tomllib
from importlib.metadata import version
from pathlib import Path

from packaging.requirements import Requirement
from packaging.utils import canonicalize_name

from psk_verify.cli import main
from psk_verify.report.summary import RUNTIME_DEPENDENCIES

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
RUNTIME = [Requirement(r) for r in PROJECT["dependencies"]]
TEST_EXTRA = [Requirement(r) for r in PROJECT["optional-dependencies"]["test"]]
CAP = ROOT / "cases" / "paper-ellipsoid-cap.toml"


def test_every_dependency_has_an_upper_bound_and_admits_the_installed_version():
    """A major release may change numbers (manifold3d 4.0 moved a cut ridge): every range is
    closed above, and the versions this suite runs on lie inside the ranges."""
    for req in RUNTIME + TEST_EXTRA:
        uppers = [s for s in req.specifier if s.operator in ("<", "<=", "~=", "==")]
        lowers = [s for s in req.specifier if s.operator in (">=", ">", "~=", "==")]
        assert uppers and lowers, f"{req}: expected a lower and an upper bound"
        installed = version(req.name)
        assert req.specifier.contains(installed, prereleases=True), f"{req.name} {installed} is outside {req.specifier}"


def test_summary_names_the_same_runtime_dependencies_as_pyproject():
    assert sorted(map(canonicalize_name, RUNTIME_DEPENDENCIES)) == sorted(canonicalize_name(r.name) for r in RUNTIME)


def test_summary_run_records_every_dependency_version(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["run", str(CAP), "--out", str(out), "--checks", "none", "--quiet"]) == 0
    run = json.loads((out / "summary.json").read_text())["run"]
    # read independently: pyproject's requirement names, the installed metadata
    want = {r.name: version(r.name) for r in RUNTIME}
    assert {canonicalize_name(k): v for k, v in run["dependencies"].items()} == {canonicalize_name(k): v for k, v in want.items()}
    assert run["psk_verify_version"] and re.fullmatch(r"\d+\.\d+\.\d+", run["python"])


def _pip_installs(text: str) -> list[list[str]]:
    """The argument lists of every ``pip install`` command in a shell script or README."""
    out = []
    for line in text.splitlines():
        line = line.split("#", 1)[0].strip()
        if not re.search(r"\bpip install\b", line) or line.startswith(("(", "`")):
            continue  # prose and inline code spans are not commands
        for cmd in re.split(r"&&|;", line):
            words = shlex.split(cmd)
            if "pip" in words and "install" in words[words.index("pip"):]:
                out.append(words)
    return out


def test_ci_installs_the_readme_way_with_a_fresh_resolve():
    """.ci/run runs README's install command in a new venv, with no package cache, so pip
    resolves the newest versions the ranges allow, as on a new user's machine."""
    readme = _pip_installs((ROOT / "README.md").read_text())
    ci_text = (ROOT / ".ci" / "run").read_text()
    ci = _pip_installs(ci_text)
    assert readme and ci
    project_install = [w for w in readme if "-e" in w]
    assert len(project_install) == 1
    strip = {"-q", "--no-cache-dir"}
    assert any([x for x in c if x not in strip] == project_install[0] for c in ci), (ci, project_install)
    assert all("--no-cache-dir" in c for c in ci), ci
    assert re.search(r"^python3 -m venv ", ci_text, re.M), "CI must install into a new virtual environment"
