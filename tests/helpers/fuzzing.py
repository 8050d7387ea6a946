"""Helpers for the reliability suites: a small TOML writer, key paths, CLI runs.

Not a test module. The TOML writer covers what case files use (tables, strings,
numbers including nan/inf, booleans, arrays); it is checked against ``tomllib``
by round trip in ``test_reliability_inputs.py``.
"""
from __future__ import annotations

import contextlib
import io
import json
import math
import os
import re
import subprocess
import sys
import tomllib
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]
CASES = REPO / "cases"
CAP_CASE = CASES / "paper-ellipsoid-cap.toml"


# --------------------------------------------------------------------------------------
# TOML writing (tomllib reads only)
# --------------------------------------------------------------------------------------
def _scalar(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        # a JSON string is a TOML basic string, but for characters beyond the BMP (JSON
        # escapes them as surrogate pairs, TOML refuses those) and DEL (TOML escapes it)
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_scalar(x) for x in v) + "]"
    if isinstance(v, dict):  # inline table (inside arrays only)
        return "{" + ", ".join(f"{_key(k)} = {_scalar(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def _key(k: str) -> str:
    return k if re.fullmatch(r"[A-Za-z0-9_-]+", k) else json.dumps(k)


def dump_toml(data: dict) -> str:
    """TOML text for ``data``; key order is the dict's order (tables after values)."""
    out: list[str] = []

    def table(d: dict, prefix: list[str]) -> None:
        values = [(k, v) for k, v in d.items() if not isinstance(v, dict)]
        tables = [(k, v) for k, v in d.items() if isinstance(v, dict)]
        if prefix and (values or not tables):
            out.append("[" + ".".join(_key(p) for p in prefix) + "]")
        for k, v in values:
            out.append(f"{_key(k)} = {_scalar(v)}")
        for k, v in tables:
            table(v, prefix + [k])

    table(data, [])
    return "\n".join(out) + "\n"


# --------------------------------------------------------------------------------------
# key paths
# --------------------------------------------------------------------------------------
def leaf_paths(d: dict, prefix: tuple = ()) -> list[tuple[str, ...]]:
    """Every non-table key as a tuple path, in document order."""
    out = []
    for k, v in d.items():
        if isinstance(v, dict):
            out += leaf_paths(v, prefix + (k,))
        else:
            out.append(prefix + (k,))
    return out


def get_path(d: dict, path: tuple):
    for p in path:
        d = d[p]
    return d


def set_path(d: dict, path: tuple, value) -> None:
    for p in path[:-1]:
        d = d.setdefault(p, {})
    d[path[-1]] = value


def del_path(d: dict, path: tuple) -> None:
    for p in path[:-1]:
        d = d[p]
    del d[path[-1]]


def shuffled(d: dict, rng) -> dict:
    """A copy of ``d`` with every table's keys in a random order."""
    keys = list(d)
    rng.shuffle(keys)
    return {k: shuffled(d[k], rng) if isinstance(d[k], dict) else d[k] for k in keys}


# --------------------------------------------------------------------------------------
# small, fast cases
# --------------------------------------------------------------------------------------
def cap_data() -> dict:
    return tomllib.loads(CAP_CASE.read_text())


def tilted_axes(tilts_deg, azimuths_deg) -> np.ndarray:
    a = np.radians(np.asarray(tilts_deg, float))
    b = np.radians(np.asarray(azimuths_deg, float))
    return np.stack([np.sin(a) * np.cos(b), np.sin(a) * np.sin(b), np.cos(a)], axis=1)


def small_cl_rows(n: int = 12) -> np.ndarray:
    """``n`` feasible steps on the paper machine: CL over the ellipsoid cap, tilts <= 20 deg."""
    s = np.linspace(0.0, 1.0, n)
    cl = np.stack([10.0 * np.sin(2 * np.pi * s), 20.0 * (s - 0.5), np.full(n, 22.5)], axis=1)
    ax = tilted_axes(20.0 * np.abs(np.sin(3 * s)), 360.0 * s)
    return np.hstack([cl, ax])


def cl_text(rows, header: str = "x,y,z,i,j,k") -> str:
    lines = [header]
    for r in rows:
        lines.append(",".join(x if isinstance(x, str) else repr(float(x)) for x in r))
    return "\n".join(lines) + "\n"


def cl_case_data(cl_name: str = "cl.csv") -> dict:
    """The paper cap case, its toolpath replaced by a CL file next to the case."""
    d = cap_data()
    d["toolpath"] = {"file": cl_name}
    return d


def write_case(folder: Path, data: dict, name: str = "case.toml", rows=None, cl_name: str = "cl.csv") -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / name
    path.write_text(dump_toml(data))
    if rows is not None:
        (folder / cl_name).write_text(cl_text(rows) if not isinstance(rows, str) else rows)
    return path


# --------------------------------------------------------------------------------------
# running the CLI
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Run:
    code: int
    stdout: str
    stderr: str
    runtime_warnings: tuple[str, ...] = ()

    @property
    def error_lines(self) -> list[str]:
        return [ln for ln in self.stderr.splitlines() if ln.startswith("psk-verify: error:")]

    @property
    def other_stderr_lines(self) -> list[str]:
        """stderr lines that are neither the error line nor unknown-key warnings."""
        return [ln for ln in self.stderr.splitlines() if ln.strip() and not ln.startswith(("psk-verify: error:", "psk-verify: warning:"))]


def _with_checks(argv: list[str], checks: str | None) -> list[str]:
    """Input-handling tests judge exit codes, messages and files, not the collision
    scene or the cut: a ``run`` without ``--checks`` gets ``--checks none`` unless the
    caller asks for the full run (``checks=None``)."""
    argv = [str(a) for a in argv]
    if checks and argv and argv[0] == "run" and "--checks" not in argv:
        argv = argv + ["--checks", checks]
    return argv


def run_main(argv: list[str], checks: str | None = "none") -> Run:
    """``psk_verify.cli.main(argv)`` in-process; stdout/stderr captured.

    Exceptions other than SystemExit propagate (a traceback is a failed test).
    numpy RuntimeWarnings (overflow, invalid value: where NaNs are born) are
    recorded so that a test can insist there are none.
    """
    from psk_verify.cli import main

    argv = _with_checks(argv, checks)
    out, err = io.StringIO(), io.StringIO()
    with warnings.catch_warnings(record=True) as caught, contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        warnings.simplefilter("always")
        try:
            code = main(argv)
        except SystemExit as exc:  # argparse
            code = exc.code if isinstance(exc.code, int) else 2
    rw = tuple(f"{w.category.__name__}: {w.message} ({w.filename}:{w.lineno})" for w in caught if issubclass(w.category, RuntimeWarning))
    return Run(code, out.getvalue(), err.getvalue(), rw)


def run_subprocess(argv: list[str], *, cwd=None, env_extra: dict | None = None, timeout: float = 300, checks: str | None = "none") -> Run:
    argv = _with_checks(argv, checks)
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO) + os.pathsep + env.get("PYTHONPATH", "")
    env.update(env_extra or {})
    p = subprocess.run([sys.executable, "-m", "psk_verify", *argv], cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    return Run(p.returncode, p.stdout, p.stderr)


# --------------------------------------------------------------------------------------
# scanning outputs for NaN / inf
# --------------------------------------------------------------------------------------
_BAD_TOKEN = re.compile(r"^[+-]?(nan|inf|infinity)$", re.IGNORECASE)
_BAD_WORD = re.compile(r"(?<![A-Za-z0-9_])[+-]?(nan|inf|infinity)(?![A-Za-z0-9_])", re.IGNORECASE)


def _strict_json(text: str, what: str):
    def bad(const):
        raise AssertionError(f"{what}: non-finite JSON constant {const}")

    return json.loads(text, parse_constant=bad)


def non_finite_in_outputs(out_dir: Path) -> list[str]:
    """Every NaN/inf found in program.csv, summary.json and report.html (empty = clean).

    program.csv: every field must be empty, an integer, a finite decimal, or text
    that is not a spelling of NaN/inf. summary.json: parsed with NaN/Infinity
    refused. report.html: JSON data islands are parsed strictly; the visible text
    (scripts and styles removed) must not contain the words nan/inf/infinity.
    """
    problems: list[str] = []
    csv = out_dir / "program.csv"
    if csv.exists():
        with open(csv) as fh:
            header = fh.readline().rstrip("\n").split(",")
            for lineno, line in enumerate(fh, start=2):
                for name, field in zip(header, line.rstrip("\n").split(",")):
                    f = field.strip()
                    if _BAD_TOKEN.match(f):
                        problems.append(f"program.csv line {lineno} column {name}: {f}")
                    elif re.fullmatch(r"[+-]?[0-9.eE+-]+", f):
                        try:
                            if not math.isfinite(float(f)):
                                problems.append(f"program.csv line {lineno} column {name}: {f}")
                        except ValueError:
                            pass
                if len(problems) > 20:
                    return problems
    js = out_dir / "summary.json"
    if js.exists():
        try:
            _strict_json(js.read_text(), "summary.json")
        except AssertionError as exc:
            problems.append(str(exc))
    html = out_dir / "report.html"
    if html.exists():
        text = html.read_text()
        for m in re.finditer(r"<script[^>]*type=[\"']application/(?:ld\+)?json[\"'][^>]*>(.*?)</script>", text, re.S | re.I):
            try:
                _strict_json(m.group(1), "report.html JSON data")
            except AssertionError as exc:
                problems.append(str(exc))
            except json.JSONDecodeError:
                pass
        visible = re.sub(r"<(script|style)\b.*?</\1>", " ", text, flags=re.S | re.I)
        visible = re.sub(r"<[^>]+>", " ", visible)
        for m in _BAD_WORD.finditer(visible):
            problems.append(f"report.html text: {visible[max(0, m.start() - 40):m.end() + 40]!r}")
    return problems
