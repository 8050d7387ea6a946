"""pytest plugin: case files are tests (registered through the ``pytest11`` entry point).

``pytest cases/`` collects every ``*.toml`` case under a directory named ``cases``
(below pytest's rootdir), under any directory given with ``--psk-cases DIR``, or
given to pytest by name, as one test item. The item loads and verifies the case
(:func:`psk_verify.io.case.load_case`, :func:`psk_verify.verify.verify`) and compares
the outcome with the case's ``[expect]`` table (keys: :data:`EXPECT_KEYS`,
documented in ``docs/cases.md``). A mismatch is reported as a readable summary
(expected vs got, the first failing steps), not a traceback; a malformed
``[expect]`` is a collection error naming the file and the key, and so is a case file
the CLI's guarded reader refuses (too large, keys nested too deep, not a regular
file), with the CLI's own line.

Failure codes are compared generically, as strings: a *pattern* is a code
(``stroke:3``), a code family (``stroke`` matches ``stroke:1`` ... ``stroke:6``
but not ``strokes``), or a glob (``leg_leg:*-3``). Any check that adds its codes
to the step ``ReasonTable`` or to ``part_failures`` is covered without changes
here.

Checks that need a later pipeline stage (codes of the collision scene, of the
cut, or the ``max_*_mm`` cut limits, or ``requires = [...]``) are run normally
when the stage produced its record (``result.scene`` / ``result.cut``); when it
did not, the item is reported as an expected failure (XFAIL) that says which
stage is missing and which expectations could not be checked, so that a check
that cannot run never passes.

Options: ``--psk-cases DIR`` (repeatable; with no other path given, only these
directories run), ``--psk-out DIR`` (keep each case's outputs: ``summary.json``,
``program.csv``, ``report.html`` and ``expect.txt``, the comparison, in
``DIR/<case name>/``).

Unknown case keys (a misspelt ``clearence``) fail the item, naming them, unless the
case sets ``[expect] allow_unknown_keys = true``; then they are shown as warnings.
The plugin registers its marks (:data:`MARKERS`). With pytest-html active (optional,
``--html PAGE``), each case item's row links to its report.html; without
``--psk-out`` the outputs are then kept in ``PAGE-cases/<case name>/`` beside the page.

Fixtures and helpers for users' own tests: :func:`psk_case` (a fixture returning a
function ``path -> Result``, cached per session), :func:`machine_variants`
(``@machine_variants("cases/variants")`` parametrizes a test's
``machine_variant`` argument over case files), :func:`check_case` (the items'
own logic, for running a case library from a test module).

The module holds the hooks and fixtures; the expectations are
:mod:`psk_verify.plugin.expect` and the case files :mod:`psk_verify.plugin.cases`,
whose names it re-exports (``psk_verify.pytest_plugin.check_case`` and the others
keep working).

This module imports only the standard library and pytest at load time: it is
loaded in every pytest session of an environment where psk_verify is installed.
"""
from __future__ import annotations

import inspect
import warnings
from pathlib import Path

import pytest

from .errors import InputError
# the helpers' names, re-exported: psk_verify.pytest_plugin.<name> is the documented API
from .plugin.cases import (  # noqa: F401
    FIRST_FAILURES_SHOWN,
    CaseFileInfo,
    CaseMismatch,
    CaseReport,
    StageMissing,
    check_case,
    find_cases,
    looks_like_case,
    read_case_file,
    unknown_keys_mismatch,
)
from .plugin.expect import (  # noqa: F401
    CUT_LIMITS,
    CUT_METRIC_NAMES,
    EXPECT_KEYS,
    STAGE_OF_FAMILY,
    STAGES,
    Expectation,
    code_matches,
    compare_result,
    iter_expect_docs,
    parse_expect,
)

__all__ = [
    "EXPECT_KEYS",
    "STAGE_OF_FAMILY",
    "Expectation",
    "CaseFileInfo",
    "CaseReport",
    "CaseMismatch",
    "StageMissing",
    "read_case_file",
    "parse_expect",
    "code_matches",
    "check_case",
    "machine_variants",
    "find_cases",
    "MARKERS",
    "CaseKeyWarning",
]


# ----------------------------------------------------------------------------- pytest hooks
def pytest_addoption(parser: pytest.Parser) -> None:
    g = parser.getgroup("psk_verify", "psk_verify case files")
    g.addoption("--psk-cases", action="append", default=[], metavar="DIR",
                help="collect the *.toml cases in DIR (repeatable); alone, only these run")
    g.addoption("--psk-out", default=None, metavar="DIR",
                help="keep each case's outputs and its expect.txt in DIR/<case name>/")


MARKERS = {
    "psk_case": "a psk_verify case file collected as a test",
    "slow": "a long case or suite (a case sets it with [expect] marks = [\"slow\"]); deselect with -m 'not slow'",
}
"""The marks this plugin puts on items, registered in every session that loads it (so that
``--strict-markers`` and ``-m`` work outside this repository). Other names in ``[expect]
marks`` are the user's: register them in the project's pytest configuration."""


def pytest_configure(config: pytest.Config) -> None:
    for name, text in MARKERS.items():
        config.addinivalue_line("markers", f"{name}: {text}")
    dirs = []
    for d in config.getoption("psk_cases") or []:
        p = Path(d).expanduser().resolve()
        if not p.is_dir():
            raise pytest.UsageError(f"--psk-cases {d}: not a directory")
        dirs.append(p)
    config.stash[_DIRS] = dirs
    config.stash[_OUT_NAMES] = {}
    _refuse_named_non_files(config.args)
    if dirs:
        src = getattr(config, "args_source", None)
        given = src == pytest.Config.ArgsSource.ARGS
        config.args = (list(config.args) if given else []) + [str(p) for p in dirs]


_DIRS = pytest.StashKey[list]()
_OUT_NAMES = pytest.StashKey[dict]()


def _refuse_named_non_files(args: list[str]) -> None:
    """A ``*.toml`` named on the command line that exists but is neither a directory nor a
    regular file (a FIFO, a device) is refused with the line ``psk-verify run`` gives for it:
    pytest never collects such a path, and its "not found" would hide the reason."""
    for a in args:
        path = Path(a.split("::")[0])
        if path.suffix == ".toml" and path.exists() and not path.is_dir() and not path.is_file():
            try:
                read_case_file(path)
            except InputError as exc:
                raise pytest.UsageError(f"malformed case: {exc}") from None


def _is_collected_case(file_path: Path, config: pytest.Config, looks=looks_like_case) -> bool:
    if file_path.suffix != ".toml":
        return False
    fp = file_path.resolve()
    for d in config.stash.get(_DIRS, []):
        if fp.is_relative_to(d):
            return looks(fp)
    try:
        rel = fp.relative_to(config.rootpath.resolve())
    except ValueError:
        rel = None
    if rel is not None and "cases" in rel.parts[:-1]:
        return looks(fp)
    # a case file named on the command line
    for a in config.args:
        if Path(a.split("::")[0]).resolve() == fp:
            return True
    return False


def pytest_collect_file(file_path: Path, parent: pytest.Collector):
    if file_path.suffix == ".toml":  # a sweep file where cases are collected: one item per variant
        from .plugin.sweeps import SweepFile, looks_like_sweep

        if looks_like_sweep(file_path) and _is_collected_case(file_path, parent.config, looks_like_sweep):
            return SweepFile.from_parent(parent, path=file_path)
    if _is_collected_case(file_path, parent.config):
        return CaseFile.from_parent(parent, path=file_path)
    return None


class CaseFile(pytest.File):
    """One case file; yields one :class:`CaseItem`. A bad ``[expect]`` is a collection error."""

    def collect(self):
        info = read_case_file(self.path)
        marks = [pytest.mark.psk_case] + [getattr(pytest.mark, m) for m in info.expect.marks]
        item = CaseItem.from_parent(self, name=info.name, info=info)
        for m in marks:
            item.add_marker(m)
        yield item

    def repr_failure(self, excinfo, style=None):
        if excinfo.errisinstance(InputError):
            return f"malformed case: {excinfo.value}"
        return super().repr_failure(excinfo, style)


class CaseKeyWarning(UserWarning):
    """A case key nobody reads, in a case that allows them (``[expect] allow_unknown_keys``)."""


class CaseItem(pytest.Item):
    """Verify one case and compare with its ``[expect]``."""

    def __init__(self, *, info: CaseFileInfo, **kw):
        super().__init__(**kw)
        self.info = info
        self.psk_out_dir: Path | None = None  # where runtest kept the outputs, if it did

    def runtest(self) -> None:
        out = self.config.getoption("psk_out") or _html_side_dir(self.config)
        out_dir = None
        if out:
            names = self.config.stash[_OUT_NAMES]
            from .io.outfolder import safe_name

            base = safe_name(self.info.name)
            k = names.get(base, 0)
            names[base] = k + 1
            out_dir = Path(out) / (base if k == 0 else f"{base}-{k + 1}")
        self.psk_out_dir = out_dir
        try:
            report = check_case(self.info, out_dir)
        except StageMissing as exc:
            pytest.xfail(str(exc))
        for w in report.warnings:  # allowed (allow_unknown_keys), still shown
            warnings.warn(CaseKeyWarning(w))

    def repr_failure(self, excinfo, style=None):
        if excinfo.errisinstance(CaseMismatch):
            return str(excinfo.value)
        return super().repr_failure(excinfo, style)

    def reportinfo(self):
        return self.path, None, f"psk case {self.info.name}"


# ----------------------------------------------------------------------------- pytest-html (optional)
def _html_path(config: pytest.Config) -> Path | None:
    """pytest-html's page (``--html PATH``) when that plugin is active, else None
    (the option exists only when pytest-html added it, under any plugin name)."""
    path = getattr(config.option, "htmlpath", None)
    return Path(path).expanduser().resolve() if path else None


def _html_side_dir(config: pytest.Config) -> Path | None:
    """With ``--html PAGE`` and no ``--psk-out``, the cases' outputs go to ``PAGE-cases/``
    beside the page, so that its link to each case's report.html has something to open."""
    page = _html_path(config)
    return page.with_name(page.stem + "-cases") if page is not None else None


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call):
    """Add a link to the case's report.html to pytest-html's row of a case item (to its
    expect.txt for a refused case, which has no report).

    Only when pytest-html is active and the outputs were kept; the href is relative to
    the page's folder, so that the page and the outputs can be moved together."""
    rep = yield
    if rep.when != "call" or not isinstance(item, CaseItem) or item.psk_out_dir is None:
        return rep
    page = _html_path(item.config)
    target = next((t.resolve() for t in (item.psk_out_dir / "report.html", item.psk_out_dir / "expect.txt") if t.is_file()), None)
    if page is None or target is None:
        return rep
    import os

    import pytest_html  # present: its plugin is active

    try:
        href = Path(os.path.relpath(target, page.parent)).as_posix()
    except ValueError:  # another drive: an absolute link
        href = target.as_uri()
    rep.extras = [*getattr(rep, "extras", []), pytest_html.extras.url(href, name=f"{item.info.name}: {target.name}")]
    return rep


# ----------------------------------------------------------------------------- fixtures / helpers
@pytest.fixture(scope="session")
def _psk_case_cache() -> dict:
    return {}


@pytest.fixture
def psk_case(request, _psk_case_cache):
    """``psk_case(path) -> Result``: load and verify a case file (cached per session).

    ``path`` (str, Path or the ``machine_variant`` parameter) is resolved as given,
    else against the requesting test's directory, else against pytest's rootdir.
    A refused input raises :class:`psk_verify.errors.InputError`, as ``load_case`` does.
    """
    cache = _psk_case_cache
    root = request.config.rootpath

    def run(path: str | Path | CaseFileInfo):
        from .io.case import load_case
        from .verify import verify

        p = path.path if isinstance(path, CaseFileInfo) else Path(path)
        if not p.is_absolute() and not p.exists():
            here = Path(request.node.path).parent
            for base in (here, root):
                if (base / p).exists():
                    p = base / p
                    break
        p = p.resolve()
        if p not in cache:
            cache[p] = verify(load_case(p))
        return cache[p]

    return run


@pytest.fixture
def machine_variant():
    """Parametrize this argument with ``@machine_variants(...)``; alone it is an error."""
    raise pytest.UsageError("machine_variant is a parameter: decorate the test with @psk_verify.pytest_plugin.machine_variants(DIR_OR_FILES...)")


def machine_variants(*sources: str | Path, argname: str = "machine_variant"):
    """``pytest.mark.parametrize`` over case files, one :class:`CaseFileInfo` per case.

    ``sources``: case files, directories (their ``*.toml``) or globs; relative paths
    are resolved against the directory of the file that calls this (so the result
    does not depend on where pytest is started). Each parameter carries the case's
    ``[expect] marks`` (e.g. ``slow``) and is named after the case. A malformed
    case file fails at import, naming the key.

    >>> @machine_variants("../cases/variants")                      # doctest: +SKIP
    ... def test_variant(machine_variant, psk_case):
    ...     result = psk_case(machine_variant)
    """
    caller = inspect.stack()[1].filename
    base = Path(caller).resolve().parent if caller and not caller.startswith("<") else Path.cwd()
    paths = find_cases(*((Path(p) if Path(p).is_absolute() else (base / p).resolve()) for p in sources))
    params = []
    for p in paths:
        info = read_case_file(p)
        marks = [getattr(pytest.mark, m) for m in info.expect.marks]
        params.append(pytest.param(info, id=info.name, marks=marks))
    if not params:
        raise FileNotFoundError(f"machine_variants: no case files in {', '.join(map(str, sources))}")
    return pytest.mark.parametrize(argname, params)
