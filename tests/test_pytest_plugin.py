"""The pytest plugin, run inside pytester: collection, comparison, readable failures, options.

Each inner run disables plugin autoloading and loads the plugin with ``-p``, so the
tests behave the same whether or not psk_verify is installed (its entry point).
The outcomes asserted here are known independently of the plugin: the cap case
passes on the paper machine (``cases/paper-ellipsoid-cap.toml``'s own argument),
so any expectation of failure on it is wrong and must be reported.
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

# pytester's in-process runs drop the modules first imported inside them; re-importing a
# nanobind extension (manifold3d, via trimesh) in the same process aborts it. Import
# them here, once, so that they stay loaded across the inner runs.
import fcl  # noqa: F401
import manifold3d  # noqa: F401
import trimesh  # noqa: F401

import psk_verify.cut.simulate  # noqa: F401
import psk_verify.report.outputs  # noqa: F401
import psk_verify.report.html  # noqa: F401
import psk_verify.scene.check  # noqa: F401
from psk_verify.errors import InputError
from psk_verify.pytest_plugin import code_matches, parse_expect

pytest_plugins = ["pytester"]

REPO = Path(__file__).resolve().parents[1]
CAP = (REPO / "cases" / "paper-ellipsoid-cap.toml").read_text()
PRINTED = (REPO / "cases" / "paper-table-as-printed.toml").read_text()


def with_expect(text: str, expect: str) -> str:
    """The case text with its [expect] table replaced (it is the last table)."""
    head = text[: text.index("[expect]")]
    return head + "[expect]\n" + expect.strip() + "\n"


@pytest.fixture
def run(pytester, monkeypatch):
    monkeypatch.setenv("PYTEST_DISABLE_PLUGIN_AUTOLOAD", "1")

    def go(*args):
        return pytester.runpytest_inprocess("-p", "psk_verify.pytest_plugin", "-p", "no:cacheprovider", *args)

    return go


def write(pytester, rel: str, text: str) -> Path:
    p = pytester.path / rel
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    return p


def test_passing_case_passes(pytester, run):
    write(pytester, "cases/cap.toml", CAP)
    r = run("cases", "-v")
    r.assert_outcomes(passed=1)
    r.stdout.fnmatch_lines(["*cases/cap.toml::paper-ellipsoid-cap PASSED*"])


def test_wrong_expectation_fails_with_a_readable_message(pytester, run):
    write(pytester, "cases/cap.toml", with_expect(CAP, """
verdict = "fail"
must_include = ["stroke"]
counts = { "platform_cone" = [1, 5000] }
"""))
    r = run("cases")
    r.assert_outcomes(failed=1)
    out = r.stdout.str()
    assert 'verdict: expected "fail", got "pass"' in out
    assert "must_include 'stroke': no such failure occurred" in out
    assert "counts 'platform_cone': expected [1, 5000], got 0" in out
    assert "verdict pass, 1019 steps, 0 failed" in out  # the 'got' part
    assert "Traceback" not in out and "def runtest" not in out and "raise CaseMismatch" not in out


def test_wrong_exclusion_names_the_codes_and_first_failures(pytester, run):
    # the radial layout is singular at every step (cases/radial-singular.toml's argument)
    radial = (REPO / "cases" / "radial-singular.toml").read_text()
    write(pytester, "cases/radial.toml", with_expect(radial, """
verdict = "fail"
must_exclude = ["singular"]
first_failure_step = 5
"""))
    r = run("cases")
    r.assert_outcomes(failed=1)
    out = r.stdout.str()
    assert re.search(r"must_exclude 'singular': occurred: singular \(\d+\)", out)
    # every step is also fk_branch: the self-motion means the lengths do not pin the pose
    assert "first_failure_step: expected 5, got 0 (singular;fk_branch)" in out
    assert "first failing steps:" in out and "step 0: singular;fk_branch" in out


@pytest.mark.parametrize(
    "expect, key",
    [
        ('verdict = "pass"\nmust_incude = ["stroke"]', "expect.must_incude"),
        ('verdict = "maybe"', "expect.verdict"),
        ('verdict = "fail"\ncounts = { "stroke" = [5, 1] }', "expect.counts.stroke"),
        ('verdict = "fail"\nmust_include = ["stroke 3"]', "expect.must_include"),
        ('exit_status = 2\nverdict = "fail"', "expect.verdict"),
        ('verdict = "pass"\nfirst_failure_step = 3', "expect.first_failure_step"),
        ('verdict = "pass"\nerror_contains = "x"', "expect.error_contains"),
        ('max_gouge_mm = "deep"\nverdict = "pass"', "expect.max_gouge_mm"),
    ],
)
def test_malformed_case_is_a_collection_error_naming_the_key(pytester, run, expect, key):
    write(pytester, "cases/bad.toml", with_expect(CAP, expect))
    r = run("cases")
    r.assert_outcomes(errors=1)
    out = r.stdout.str()
    assert f"malformed case: {pytester.path / 'cases' / 'bad.toml'}: {key}:" in out
    assert "Traceback" not in out


def test_case_without_expect_is_a_collection_error(pytester, run):
    write(pytester, "cases/none.toml", CAP[: CAP.index("[expect]")])
    r = run("cases")
    r.assert_outcomes(errors=1)
    assert "none.toml: expect: missing table" in r.stdout.str()


def test_plugin_loads_only_the_standard_library_and_pytest():
    """The plugin is loaded in every pytest session of an environment with psk_verify
    installed: its three modules (hooks, plugin/expect, plugin/cases) load nothing but
    the standard library and pytest, and of psk_verify only the error types."""
    code = ("import sys; import pytest; before = set(sys.modules); import psk_verify.pytest_plugin; "
            "print(' '.join(sorted(set(sys.modules) - before)))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert p.returncode == 0, p.stderr
    new = p.stdout.split()
    ours = {m for m in new if m.split(".")[0] == "psk_verify"}
    assert ours == {"psk_verify", "psk_verify.errors", "psk_verify.plugin", "psk_verify.plugin.cases",
                    "psk_verify.plugin.expect", "psk_verify.pytest_plugin"}
    others = [m for m in new if m.split(".")[0] not in sys.stdlib_module_names and m not in ours]
    assert not others, others


def cli_error(path: Path, out: Path) -> str:
    """The line ``psk-verify run PATH`` writes on stderr for a refused input, less its prefix."""
    import contextlib
    import io

    from psk_verify.cli import main

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["run", str(path), "--out", str(out), "--quiet", "--checks", "none"])
    lines = err.getvalue().splitlines()
    assert code == 2 and len(lines) == 1 and lines[0].startswith("psk-verify: error: "), lines
    return lines[0].removeprefix("psk-verify: error: ")


@pytest.fixture
def alarm():
    """Fail, instead of hanging the suite, if a FIFO is ever opened for reading."""
    import signal

    def stop(*_):
        raise TimeoutError("blocked: a FIFO was opened")

    old = signal.signal(signal.SIGALRM, stop)
    signal.alarm(60)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


@pytest.mark.parametrize(
    "text, where",
    [
        (CAP + "# padding\n" * 120000, None),  # over the reader's 1 MiB
        ("a" + ".a" * 100 + " = 1\n" + CAP, "line 1"),  # a dotted key 101 levels deep
        ("[" + "t." * 100 + "t]\nx = 1\n" + CAP, "line 1"),  # a table header as deep
    ],
    ids=["huge-file", "deep-dotted-key", "deep-table-header"],
)
def test_case_file_the_cli_refuses_is_refused_with_the_cli_line(pytester, run, text, where):
    """The plugin reads case files through the CLI's guarded reader: a file ``psk-verify
    run`` refuses before reading a key is a collection error with the CLI's own line."""
    p = write(pytester, "cases/hostile.toml", text)
    line = cli_error(p, pytester.path / "out")
    assert line.startswith(f"{p}: " + (f"{where}: " if where else ""))
    r = run("cases")
    r.assert_outcomes(errors=1)
    out = r.stdout.str()
    assert f"malformed case: {line}" in out
    assert "Traceback" not in out


def test_fifo_or_folder_named_as_a_case_is_refused_with_the_cli_line(pytester, run, alarm):
    """A FIFO would block the reader and a folder is no case: named as a case (to
    ``check_case``, ``find_cases``, ``machine_variants`` or on pytest's command line),
    each is refused with the line ``psk-verify run`` gives for it; none is opened."""
    import os

    from psk_verify.pytest_plugin import check_case, find_cases, read_case_file

    lib = pytester.path / "library"
    lib.mkdir()
    os.mkfifo(lib / "fifo.toml")
    (lib / "folder.toml").mkdir()
    write(pytester, "library/cap.toml", CAP)
    for name in ("fifo.toml", "folder.toml"):
        p = lib / name
        line = cli_error(p, pytester.path / "out")
        assert line == f"{p}: not a regular file"
        for reader in (read_case_file, check_case):
            with pytest.raises(InputError) as exc:
                reader(p)
            assert str(exc.value) == line
    # listed as cases (not skipped unseen, not opened), so that reading them names them
    assert find_cases(lib) == [lib / "cap.toml", lib / "fifo.toml", lib / "folder.toml"]
    assert find_cases(lib / "fifo.toml") == [lib / "fifo.toml"]
    # machine_variants over the folder: the test module fails to collect, with that line
    pytester.makepyfile(test_user="""
        from psk_verify.pytest_plugin import machine_variants

        @machine_variants("library")
        def test_variant(machine_variant):
            pass
    """)
    r = run("test_user.py")
    r.assert_outcomes(errors=1)
    assert f"{lib / 'fifo.toml'}: not a regular file" in r.stdout.str()
    # on pytest's command line (pytest never collects a FIFO: "not found" would hide why)
    r = run("library/fifo.toml")
    assert r.ret == pytest.ExitCode.USAGE_ERROR
    assert "malformed case: library/fifo.toml: not a regular file" in r.stderr.str()
    assert cli_error(Path("library/fifo.toml"), pytester.path / "out") == "library/fifo.toml: not a regular file"


@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_psk_cases_picks_another_directory(pytester, run):
    write(pytester, "library/cap.toml", CAP)
    write(pytester, "cases/radial.toml", (REPO / "cases" / "radial-singular.toml").read_text())
    # a directory not named cases is not collected by default...
    r = run("library", "--collect-only", "-q")
    assert "cap.toml" not in r.stdout.str()
    # ...with --psk-cases it is, and alone it is the only thing collected
    r = run("--psk-cases", "library", "--collect-only", "-q")
    out = r.stdout.str()
    assert "library/cap.toml::paper-ellipsoid-cap" in out and "radial" not in out
    r = run("--psk-cases", "library")
    r.assert_outcomes(passed=1)
    # with paths given, --psk-cases adds to them
    r = run("cases", "--psk-cases", "library", "--collect-only", "-q")
    out = r.stdout.str()
    assert "library/cap.toml::paper-ellipsoid-cap" in out and "cases/radial.toml::radial-singular" in out


def test_psk_cases_rejects_a_missing_directory(pytester, run):
    r = run("--psk-cases", "nowhere")
    assert r.ret == pytest.ExitCode.USAGE_ERROR
    assert "--psk-cases nowhere: not a directory" in r.stderr.str()


def test_psk_out_keeps_outputs_and_the_comparison(pytester, run):
    write(pytester, "cases/cap.toml", CAP)
    write(pytester, "cases/printed.toml", PRINTED)
    r = run("cases", "--psk-out", "kept")
    r.assert_outcomes(passed=2)
    kept = pytester.path / "kept"
    s = json.loads((kept / "paper-ellipsoid-cap" / "summary.json").read_text())
    assert s["verdict"] == "pass" and s["steps"] == 1019
    assert (kept / "paper-ellipsoid-cap" / "program.csv").read_text().startswith("step,x,y,z,i,j,k,dx,dy,dz,d1")
    assert "expected (all met):" in (kept / "paper-ellipsoid-cap" / "expect.txt").read_text()
    refused = (kept / "paper-table-as-printed" / "expect.txt").read_text()
    assert "refused (exit status 2)" in refused and "base joints 4 and 5 coincide" in refused


@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_psk_out_keeps_cases_of_the_same_name_apart(pytester, run):
    write(pytester, "cases/a/cap.toml", CAP)
    write(pytester, "cases/b/cap.toml", CAP)
    run("cases", "--psk-out", "kept").assert_outcomes(passed=2)
    kept = pytester.path / "kept"
    assert sorted(p.name for p in kept.iterdir()) == ["paper-ellipsoid-cap", "paper-ellipsoid-cap-2"]
    cases = {json.loads((d / "summary.json").read_text())["case_file"] for d in kept.iterdir()}
    assert len(cases) == 2


def test_refused_input_is_checked_by_message(pytester, run):
    write(pytester, "cases/printed.toml", PRINTED)
    write(pytester, "cases/printed-wrong.toml", with_expect(PRINTED, 'exit_status = 2\nerror_contains = "legs 1 and 2 cross"'))
    write(pytester, "cases/cap-refused.toml", with_expect(CAP, 'exit_status = 2\nerror_contains = "anything"'))
    r = run("cases")
    r.assert_outcomes(passed=1, failed=2)
    out = r.stdout.str()
    assert "error_contains 'legs 1 and 2 cross': not in the message" in out
    assert "exit_status: expected 2 (input refused), got 0: the case loaded and ran" in out


def test_unexpected_refusal_is_reported_not_raised(pytester, run):
    write(pytester, "cases/printed.toml", with_expect(PRINTED, 'verdict = "fail"'))
    r = run("cases")
    r.assert_outcomes(failed=1)
    out = r.stdout.str()
    assert "the input was refused (exit status 2), expected verdict = 'fail'" in out
    assert "Traceback" not in out


def test_stage_codes_need_their_stage(pytester, run):
    """Scene codes in [expect] are checked when the scene ran, else the item is XFAIL."""
    from psk_verify.io.case import load_case
    from psk_verify.verify import verify

    p = write(pytester, "cases/cap.toml", with_expect(CAP, 'verdict = "fail"\nmust_include = ["collision:spindle-fixture"]'))
    scene_ran = verify(load_case(p), checks=("scene",)).scene is not None
    r = run("cases", "-rxX")
    if scene_ran:  # the cap is clear of the fixture: the expectation is wrong
        r.assert_outcomes(failed=1)
    else:
        r.assert_outcomes(xfailed=1)
        assert "needs scene, which did not run" in r.stdout.str()


def test_repo_root_run_collects_no_case_twice():
    """``python -m pytest`` from the repo root (testpaths = tests, psk_verify: the tests and
    the package's doctests) collects no case file and not pyproject.toml; ``pytest cases``
    collects each case exactly once."""
    env_cmd = [sys.executable, "-m", "pytest", "-p", "psk_verify.pytest_plugin", "--collect-only", "-q", "-p", "no:cacheprovider"]
    env = {"PYTEST_DISABLE_PLUGIN_AUTOLOAD": "1", "PATH": "/usr/bin:/bin"}
    out = subprocess.run(env_cmd, cwd=REPO, capture_output=True, text=True, env=env, timeout=300).stdout
    ids = [ln for ln in out.splitlines() if "::" in ln]
    ours = [i for i in ids if i.startswith("tests/") or (i.startswith("psk_verify/") and i.split("::")[0].endswith(".py"))]
    assert ids and ours == ids, [i for i in ids if i not in ours][:3]
    out = subprocess.run(env_cmd + ["cases"], cwd=REPO, capture_output=True, text=True, env=env, timeout=300).stdout
    ids = [ln for ln in out.splitlines() if "::" in ln]
    from psk_verify.io.sweepfile import read_sweep
    from psk_verify.plugin.sweeps import looks_like_sweep

    tomls = sorted(p.relative_to(REPO).as_posix() for p in (REPO / "cases").rglob("*.toml"))
    per_file = {t: (len(read_sweep(REPO / t).variants) if looks_like_sweep(REPO / t) else 1) for t in tomls}
    assert sorted(i.split("::")[0] for i in ids) == sorted(t for t, n in per_file.items() for _ in range(n))  # each case once, each sweep once per variant, nothing else


@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_user_fixtures_psk_case_and_machine_variants(pytester, run):
    write(pytester, "cases/cap.toml", CAP)
    write(pytester, "cases/radial.toml", (REPO / "cases" / "radial-singular.toml").read_text())
    pytester.makepyfile(test_user="""
        from psk_verify.pytest_plugin import machine_variants

        @machine_variants("cases")
        def test_variant(machine_variant, psk_case):
            result = psk_case(machine_variant)
            assert result.verdict == machine_variant.expect.verdict

        def test_by_path(psk_case):
            assert psk_case("cases/cap.toml").steps == 1019
    """)
    r = run("test_user.py", "-v")
    r.assert_outcomes(passed=3)
    r.stdout.fnmatch_lines(["*test_variant?paper-ellipsoid-cap? PASSED*", "*test_variant?radial-singular? PASSED*"])


def test_code_patterns():
    assert code_matches("stroke", "stroke:3") and code_matches("stroke:3", "stroke:3")
    assert not code_matches("stroke", "strokes:3") and not code_matches("stroke:3", "stroke:30")
    assert not code_matches("leg_leg:2", "leg_leg:2-3")
    assert code_matches("leg_leg:*-3", "leg_leg:2-3") and not code_matches("leg_leg:*-3", "leg_leg:3-4")
    assert code_matches("excess", "excess") and code_matches("collision", "collision:spindle-fixture")


def test_expectation_infers_the_stages_it_needs():
    e = parse_expect({"verdict": "fail", "must_include": ["swept:holder-fixture"], "max_gouge_mm": 0.01}, "f.toml")
    assert e.stages() == ("scene", "cut")
    assert parse_expect({"verdict": "pass", "must_exclude": ["stroke"]}, "f.toml").stages() == ()
    with pytest.raises(InputError, match=r"f.toml: expect.exit_status: exit_status = 1 contradicts verdict"):
        parse_expect({"verdict": "pass", "exit_status": 1}, "f.toml")


class _FakeCut:
    """Stands in for a cut record: only the figures the plugin reads."""

    def __init__(self, **figures):
        self.figures = figures

    def summary(self):
        return dict(self.figures)


@pytest.fixture(scope="module")
def cap_result():
    from psk_verify.io.case import load_case
    from psk_verify.verify import verify

    return verify(load_case(REPO / "cases" / "paper-ellipsoid-cap.toml"))


def test_later_stages_join_through_their_codes(cap_result):
    """Codes a later stage adds to the ReasonTable / part_failures are compared like the
    core's: here steps 3 and 7 get a scene code and the part an ``excess`` count."""
    from dataclasses import replace

    import numpy as np

    from psk_verify.pytest_plugin import compare_result

    n = cap_result.steps
    flags = np.zeros((n, 2), bool)
    flags[[3, 7], 0] = True
    flags[7, 1] = True
    reasons = cap_result.reasons.extend(["collision:spindle-fixture", "swept:holder-fixture"], flags)
    r = replace(cap_result, reasons=reasons, part_failures={"excess": 4}, scene=object())
    e = parse_expect({
        "verdict": "fail", "must_include": ["collision", "excess"], "first_failure_step": 3,
        "counts": {"collision:*-fixture": 2, "swept": 1, "excess": 4, "collision:spindle-fixture": [2, 2]},
        "first_failure_includes": ["collision:spindle-fixture"],
    }, "f.toml")
    assert compare_result(e, r) == []
    e = parse_expect({"verdict": "fail", "must_exclude": ["swept"], "counts": {"collision": [3, 9]}}, "f.toml")
    assert compare_result(e, r) == ["must_exclude 'swept': occurred: swept:holder-fixture (1)", "counts 'collision': expected [3, 9], got 2"]


def test_cut_limits_read_the_cut_figures(cap_result):
    from dataclasses import replace

    from psk_verify.pytest_plugin import compare_result

    r = replace(cap_result, cut=_FakeCut(max_gouge_mm=0.4, max_excess_mm=0.05, scallop_max_mm=0.07))
    e = parse_expect({"verdict": "pass", "max_gouge_mm": 0.3, "max_excess_mm": 0.1, "max_scallop_mm": 0.0505}, "f.toml")
    assert compare_result(e, r) == ["max_gouge_mm: expected <= 0.3, got 0.4", "max_scallop_mm: expected <= 0.0505, got 0.07"]
    # without a cut record the limits are not compared here; check_case reports the stage missing
    assert compare_result(e, replace(cap_result, cut=None)) == []
    assert e.stages() == ("cut",)


# ----------------------------------------------------------------------------- unknown keys, marks, pytest-html
# a short toolpath on the cap machine (18 steps at the crown): every stage runs in seconds
SMALL = CAP.replace("max_surface_tilt_deg = 12.0", "region_box = [[-1.0, -1.0], [1.0, 1.0]]", 1)
assert SMALL != CAP


def test_unknown_key_fails_the_item_unless_allowed(pytester, run):
    """A misspelt key (clearence) would leave the default clearance in force unseen: the item
    fails naming it; a case that allows unknown keys passes with the key shown as a warning."""
    typo = SMALL.replace("clearance = 1.0", "clearance = 1.0\nclearence = 5.0", 1)
    write(pytester, "cases/typo.toml", typo)
    r = run("cases")
    r.assert_outcomes(failed=1)
    out = r.stdout.str()
    assert "unknown key machine.clearence (ignored by psk_verify)" in out and "allow_unknown_keys = true" in out
    (pytester.path / "cases" / "typo.toml").unlink()
    write(pytester, "cases/allowed.toml", with_expect(typo, 'verdict = "pass"\nallow_unknown_keys = true'))
    r = run("cases", "-W", "default")
    r.assert_outcomes(passed=1, warnings=1)
    assert "CaseKeyWarning" in r.stdout.str() and "unknown key machine.clearence" in r.stdout.str()


def test_allow_unknown_keys_is_a_boolean():
    assert parse_expect({"verdict": "pass", "allow_unknown_keys": True}, "f.toml").allow_unknown_keys is True
    assert parse_expect({"verdict": "pass"}, "f.toml").allow_unknown_keys is False
    with pytest.raises(InputError, match=r"expect\.allow_unknown_keys: expected true or false"):
        parse_expect({"verdict": "pass", "allow_unknown_keys": "yes"}, "f.toml")


def test_plugin_registers_its_marks(pytester, run):
    """Outside this repository (no ini declaring markers) the plugin's marks work under
    --strict-markers, and -m selects on them."""
    assert not (pytester.path / "pyproject.toml").exists() and not (pytester.path / "pytest.ini").exists()
    write(pytester, "cases/slow.toml", with_expect(SMALL, 'verdict = "pass"\nmarks = ["slow"]'))
    r = run("cases", "--strict-markers", "-m", "not slow")
    assert r.ret == pytest.ExitCode.NO_TESTS_COLLECTED, r.stdout.str()
    r.assert_outcomes(deselected=1)
    r = run("cases", "--strict-markers", "-m", "psk_case and slow", "--collect-only", "-q")
    assert "cases/slow.toml::paper-ellipsoid-cap" in r.stdout.str() and "error" not in r.stdout.str().lower()
    r = run("--markers")
    r.stdout.fnmatch_lines(["@pytest.mark.psk_case: *", "@pytest.mark.slow: *"])


def test_pytest_html_page_links_each_case_report(pytester, run):
    """With pytest-html's --html PAGE, each case row links its report.html (relative to the
    page); without --psk-out the outputs are kept in PAGE-cases/ beside the page."""
    import html as html_mod

    write(pytester, "cases/small.toml", SMALL)
    write(pytester, "cases/printed.toml", PRINTED)  # refused: no report, its expect.txt is linked
    plugins = ("-p", "pytest_metadata.plugin", "-p", "pytest_html.plugin")
    r = run("cases", *plugins, "--html", "site/page.html")
    r.assert_outcomes(passed=2)
    target = pytester.path / "site" / "page-cases" / "paper-ellipsoid-cap" / "report.html"
    assert target.is_file() and 'id="verdict-text">PASS<' in target.read_text()
    page = html_mod.unescape((pytester.path / "site" / "page.html").read_text())
    assert '"content": "page-cases/paper-ellipsoid-cap/report.html"' in page
    assert '"content": "page-cases/paper-table-as-printed/expect.txt"' in page
    assert (pytester.path / "site" / "page-cases" / "paper-table-as-printed" / "expect.txt").is_file()
    (pytester.path / "cases" / "printed.toml").unlink()
    # an explicit --psk-out is where the link points
    r = run("cases", *plugins, "--html", "site/again.html", "--psk-out", "kept")
    r.assert_outcomes(passed=1)
    page = html_mod.unescape((pytester.path / "site" / "again.html").read_text())
    assert '"content": "../kept/paper-ellipsoid-cap/report.html"' in page
    assert not (pytester.path / "site" / "again-cases").exists()
    # pytest-html loaded but no page asked for: nothing kept
    before = sorted(p.relative_to(pytester.path) for p in pytester.path.rglob("*"))
    r = run("cases", *plugins)
    r.assert_outcomes(passed=1)
    assert sorted(p.relative_to(pytester.path) for p in pytester.path.rglob("*")) == before


def test_plugin_runs_where_pytest_html_cannot_be_imported(tmp_path):
    """pytest-html is optional: with its import blocked the plugin loads and a case passes."""
    import os

    (tmp_path / "cases").mkdir()
    (tmp_path / "cases" / "small.toml").write_text(SMALL)
    code = ("import sys; sys.modules['pytest_html'] = None; import pytest; "
            "sys.exit(pytest.main(['-p', 'psk_verify.pytest_plugin', '-p', 'no:cacheprovider', '-q', 'cases']))")
    env = dict(os.environ, PYTEST_DISABLE_PLUGIN_AUTOLOAD="1")
    p = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "1 passed" in p.stdout
