"""Untrusted input (issue 7): no code execution from data, paths relative to the case,
bad meshes are exit 2, user strings escaped in the report."""
from __future__ import annotations

import ast
import html
import json
import os
from pathlib import Path

import pytest

from .helpers.fuzzing import REPO, cl_case_data, run_main, small_cl_rows, write_case

PACKAGE = REPO / "psk_verify"
SOURCES = sorted(PACKAGE.rglob("*.py"))

# (module, attribute) calls and imports that execute or deserialize code from data
FORBIDDEN_CALLS = {"eval", "exec", "compile", "__import__", "execfile"}
FORBIDDEN_MODULES = {"pickle", "cPickle", "dill", "shelve", "marshal", "yaml", "ruamel", "jsonpickle", "toml", "tomli", "cloudpickle", "joblib"}


def _violations(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out = []
    for node in ast.walk(tree):
        where = f"{path.relative_to(REPO)}:{getattr(node, 'lineno', '?')}"
        if isinstance(node, ast.Import):
            out += [f"{where}: import {a.name}" for a in node.names if a.name.split(".")[0] in FORBIDDEN_MODULES]
        elif isinstance(node, ast.ImportFrom) and node.module and node.module.split(".")[0] in FORBIDDEN_MODULES:
            out.append(f"{where}: from {node.module} import")
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
            if name in FORBIDDEN_CALLS and (isinstance(f, ast.Name) or name != "compile"):  # re.compile is fine
                out.append(f"{where}: call {name}()")
            if name in ("system", "popen", "spawnl", "execv", "execvp") and isinstance(f, ast.Attribute):
                out.append(f"{where}: .{name}()")
            for kw in node.keywords:
                if kw.arg == "shell" and not (isinstance(kw.value, ast.Constant) and kw.value.value is False):
                    out.append(f"{where}: shell=")
                if kw.arg == "allow_pickle" and not (isinstance(kw.value, ast.Constant) and kw.value.value is False):
                    out.append(f"{where}: allow_pickle=")
            if name == "load" and isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and f.value.id in ("np", "numpy"):
                out.append(f"{where}: np.load() (pickles unless told not to)")
    return out


def test_the_scanner_sees_planted_violations(tmp_path):
    bad = tmp_path / "psk_verify" / "bad.py"
    bad.parent.mkdir()
    bad.write_text("import pickle\nfrom yaml import load\nimport subprocess\nx = eval('1')\nsubprocess.run('ls', shell=True)\nimport numpy as np\nnp.load('a')\n__import__('os').system('x')\n")
    global REPO
    saved = REPO
    try:
        REPO = tmp_path
        found = _violations(bad)
    finally:
        REPO = saved
    assert len(found) == 7, found  # pickle, yaml, eval, shell=, np.load, __import__, .system


def test_no_code_from_data_anywhere_in_the_package():
    assert len(SOURCES) > 10
    found = [v for p in SOURCES for v in _violations(p)]
    assert not found, found


def test_toml_is_read_by_tomllib_only():
    users = [p.name for p in SOURCES if "tomllib" in p.read_text()]
    assert "casefile.py" in users
    for p in SOURCES:
        tree = ast.parse(p.read_text())
        mods = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        mods |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        assert not mods & {"toml", "tomli", "tomlkit", "pytoml", "qtoml"}, (p, mods)


def test_cl_path_is_relative_to_the_case_file_not_the_cwd(tmp_path, monkeypatch):
    data = cl_case_data("sub/cl.csv")
    case = write_case(tmp_path / "cases", data)
    (tmp_path / "cases" / "sub").mkdir()
    (tmp_path / "cases" / "sub" / "cl.csv").write_text("x,y,z,i,j,k\n0,0,22.5,0,0,1\n")
    # a decoy where the cwd would find it
    elsewhere = tmp_path / "elsewhere"
    (elsewhere / "sub").mkdir(parents=True)
    (elsewhere / "sub" / "cl.csv").write_text("x,y,z,i,j,k\n0,0,22.5,0,0,-1\n")
    monkeypatch.chdir(elsewhere)
    res = run_main(["run", os.path.relpath(case, elsewhere), "--out", str(tmp_path / "out"), "--quiet"])
    assert res.code == 0, res  # the decoy's t = -t0 would have failed
    # and a missing file is named with its resolved path, exit 2
    (tmp_path / "cases" / "sub" / "cl.csv").unlink()
    res = run_main(["run", str(case), "--out", str(tmp_path / "out2"), "--quiet"])
    assert res.code == 2 and str(tmp_path / "cases" / "sub" / "cl.csv") in res.error_lines[0]


@pytest.mark.parametrize("name", ["<script>alert('x')</script>", "a&b \"q\" <i>", "</title><img src=x onerror=alert(1)>"])
def test_user_strings_are_escaped_in_the_report(tmp_path, name):
    data = cl_case_data()
    data["case"]["name"] = name
    data["case"]["description"] = name + " description"
    case = write_case(tmp_path / "in", data, rows=small_cl_rows(4))
    out = tmp_path / "out"
    res = run_main(["run", str(case), "--out", str(out), "--quiet"])
    assert res.code == 0, res
    page = (out / "report.html").read_text()
    assert name not in page
    as_json = json.dumps(name)[1:-1].replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")
    assert html.escape(name) in page or as_json in page, "the name is neither HTML-escaped text nor JSON data with <, >, & escaped"


# --------------------------------------------------------------------------------------
# meshes: whatever the bytes, InputError naming file and key, or a checked mesh
# --------------------------------------------------------------------------------------
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_CUBE_OBJ = "\n".join(
    [f"v {x} {y} {z}" for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    + ["f 2 4 3 1", "f 7 8 6 5", "f 5 6 2 1", "f 4 8 7 3", "f 3 7 5 1", "f 6 8 4 2"]
) + "\n"


@st.composite
def mangled_mesh(draw):
    suffix = draw(st.sampled_from([".obj", ".stl", ".ply", ".off", ".glb"]))
    how = draw(st.sampled_from(["bytes", "truncate", "nan", "drop_face", "text"]))
    if how == "bytes":
        blob = draw(st.binary(max_size=400))
    elif how == "truncate":
        blob = _CUBE_OBJ.encode()[: draw(st.integers(0, len(_CUBE_OBJ)))]
    elif how == "nan":
        blob = _CUBE_OBJ.replace("v 1 1 1", draw(st.sampled_from(["v nan 1 1", "v inf 1 1", "v 1e999 1 1", "v x 1 1"]))).encode()
    elif how == "drop_face":
        blob = _CUBE_OBJ.replace("f 2 4 3 1\n", "").encode()
    else:
        blob = draw(st.text(max_size=200)).encode()
    return suffix, blob


@given(mangled_mesh())
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
def test_mangled_meshes_are_input_errors(tmp_path, mesh):
    import trimesh

    from psk_verify.errors import InputError
    from psk_verify.io.meshes import load_mesh

    suffix, blob = mesh
    path = tmp_path / f"m{suffix}"
    path.write_bytes(blob)
    try:
        m = load_mesh(path.name, units="mm", file="case.toml", key="machine.table.fixture_mesh", case_dir=tmp_path)
    except InputError as exc:
        text = str(exc)
        assert text.startswith("case.toml: machine.table.fixture_mesh") and "\n" not in text
        return
    assert isinstance(m, trimesh.Trimesh) and m.is_watertight and m.volume > 0


def test_the_cube_itself_loads(tmp_path):
    from psk_verify.io.meshes import load_mesh

    (tmp_path / "c.obj").write_text(_CUBE_OBJ)
    m = load_mesh("c.obj", units="cm", file="case.toml", key="k", case_dir=tmp_path)
    assert abs(m.volume - 1000.0) < 1e-9  # 1 cm^3 in mm^3


@pytest.mark.parametrize("target", ["/dev/zero", "fifo", "dir"])
def test_case_or_cl_naming_a_device_fifo_or_folder_is_exit_2(tmp_path, target):
    """``/dev/zero`` would be read for ever, a FIFO would block: refused as not a regular file."""
    if target == "fifo":
        os.mkfifo(tmp_path / "fifo")
        target = str(tmp_path / "fifo")
    elif target == "dir":
        (tmp_path / "dir").mkdir()
        target = str(tmp_path / "dir")
    case = write_case(tmp_path / "in", cl_case_data(target))
    res = run_main(["run", str(case), "--out", str(tmp_path / "out"), "--quiet"])
    assert res.code == 2 and f"{target}: " in res.error_lines[0], res
    res = run_main(["run", target, "--out", str(tmp_path / "out"), "--quiet"])
    assert res.code == 2 and f"{target}: " in res.error_lines[0], res
