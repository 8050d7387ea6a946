"""The package's architecture, held by a test (issue 12).

Read from the source with :mod:`ast`, never by importing it, so that the rules hold for
code paths no other test runs:

* no import cycle between modules, counting imports inside functions (``if
  TYPE_CHECKING:`` imports are not executed and are not counted);
* the layers import only downward: base (errors, tolerances, vocabulary, reasons,
  parallel, progress) < geometry < kinematics < scene, cut (siblings: neither imports
  the other) < io < result (the pipeline's records) < report < verify, cli, pytest
  plugin (the base modules may import each other, so may the top ones; the cycle test
  keeps them acyclic);
* no module of geometry/ or kinematics/ imports fcl, manifold3d or trimesh, not even
  through another psk_verify module;
* nothing in report/ imports the scene or the cut, directly or through another module;
* no ``from .x import _private`` across modules;
* no module is longer than :data:`MAX_LINES` lines.

The violations still present when the rules landed (issue 12's remaining work) are listed
by name in the ``KNOWN_*`` sets: each rule fails on a violation not listed, and on a listed
one that has gone, so the lists only shrink.

The checker itself is tested first on a small package with one of each violation, so
that a rule that has stopped seeing anything fails here rather than passing.
"""
from __future__ import annotations

import ast
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PKG = "psk_verify"
MAX_LINES = 750  # "no module longer than about 700 lines"
HEAVY = ("fcl", "manifold3d", "trimesh")
BASE = ("__init__", "errors", "tolerances", "vocabulary", "reasons", "parallel", "progress", "lazy")
LAYERS = {"geometry": 1, "kinematics": 2, "scene": 3, "cut": 3, "io": 4, "result": 5, "report": 6}
TOP = 7  # verify, cli, pytest_plugin, the plugin's helpers, sweep (runs verify), __main__
TOP_GROUPS = ("verify", "cli", "pytest_plugin", "plugin", "sweep", "__main__")


# ----------------------------------------------------------------------------- the checker
@dataclass
class Module:
    name: str  # dotted, e.g. psk_verify.kinematics.hexapod (a package: psk_verify.kinematics)
    path: Path
    rel: str  # path from the repository root, for messages
    is_package: bool
    lines: int
    internal: list[tuple[str, int, list[str]]] = field(default_factory=list)  # (target, line, names)
    external: list[tuple[str, int]] = field(default_factory=list)  # (top-level distribution, line)
    exports: dict[str, str] = field(default_factory=dict)  # lazy __init__: name -> submodule


def _type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _imports(tree: ast.AST):
    """Import nodes that run (any depth, functions included; not under ``if TYPE_CHECKING``)."""
    stack = [tree]
    while stack:
        node = stack.pop()
        for ch in ast.iter_child_nodes(node):
            if isinstance(ch, ast.If) and _type_checking(ch.test):
                stack.extend(ch.orelse)
                continue
            if isinstance(ch, (ast.Import, ast.ImportFrom)):
                yield ch
            stack.append(ch)


def load_package(root: Path, pkg: str = PKG) -> dict[str, Module]:
    mods: dict[str, Module] = {}
    base = root / pkg
    for path in sorted(base.rglob("*.py")):
        rel = path.relative_to(root).with_suffix("")
        parts = list(rel.parts)
        is_pkg = parts[-1] == "__init__"
        if is_pkg:
            parts = parts[:-1]
        text = path.read_text(encoding="utf-8")
        mods[".".join(parts)] = Module(".".join(parts), path, str(path.relative_to(root)), is_pkg, text.count("\n") + (not text.endswith("\n")))
    for m in mods.values():
        tree = ast.parse(m.path.read_text(encoding="utf-8"))
        if m.is_package:
            for node in tree.body:
                if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "_EXPORTS" for t in node.targets):
                    m.exports = {str(k): str(v) for k, v in ast.literal_eval(node.value).items()}
        here = m.name.split(".") if m.is_package else m.name.split(".")[:-1]
        for node in _imports(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.split(".")[0] == pkg:
                        m.internal.append((a.name, node.lineno, []))
                    else:
                        m.external.append((a.name.split(".")[0], node.lineno))
                continue
            if node.level:
                up = here[: len(here) - (node.level - 1)]
                target = ".".join(up + (node.module.split(".") if node.module else []))
            elif node.module and node.module.split(".")[0] == pkg:
                target = node.module
            else:
                if node.module:
                    m.external.append((node.module.split(".")[0], node.lineno))
                continue
            m.internal.append((target, node.lineno, [a.name for a in node.names]))
    return mods


def edges(mods: dict[str, Module]) -> dict[str, set[str]]:
    """Module -> modules whose code an import of it runs (parents' __init__ included; a
    name taken from a lazy package counts as its defining module, and a lazy __init__
    imports nothing until a name is asked for)."""
    out: dict[str, set[str]] = {n: set() for n in mods}

    def parents(t: str):
        parts = t.split(".")
        return [".".join(parts[:i]) for i in range(1, len(parts))]

    for m in mods.values():
        for target, _, names in m.internal:
            hit = []
            if names:
                for n in names:
                    sub = f"{target}.{n}"
                    if sub in mods:
                        hit.append(sub)
                    elif target in mods and mods[target].exports.get(n):
                        hit.append(f"{target}.{mods[target].exports[n]}")
                    else:
                        hit.append(target)
            else:
                hit.append(target)
            for h in hit:
                for t in parents(h) + [h]:
                    if t in mods and t != m.name:
                        out[m.name].add(t)
    return out


def cycles(g: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan, iterative)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on: set[str] = set()
    stack: list[str] = []
    found = []
    counter = 0
    for root in sorted(g):
        if root in index:
            continue
        work = [(root, iter(sorted(g[root])))]
        index[root] = low[root] = counter
        counter += 1
        stack.append(root)
        on.add(root)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter
                    counter += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(g.get(w, ())))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    x = stack.pop()
                    on.discard(x)
                    comp.append(x)
                    if x == v:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return found


def closure(g: dict[str, set[str]], start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        for w in g.get(todo.pop(), ()):
            if w not in seen:
                seen.add(w)
                todo.append(w)
    return seen


def group(name: str, pkg: str = PKG) -> str:
    """The top-level part of psk_verify a module belongs to (``kinematics``, ``errors``...)."""
    parts = name.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def rank(name: str, pkg: str = PKG) -> int:
    g = group(name, pkg)
    return 0 if g in BASE else LAYERS.get(g, TOP)


def layer_violations(mods, g) -> list[str]:
    out = []
    for a in sorted(g):
        for b in sorted(g[a]):
            ga, gb = group(a), group(b)
            if ga == gb:
                continue
            if not (rank(b) < rank(a) or rank(a) == rank(b) in (0, TOP)):  # base and top: among themselves
                out.append(f"{a} (layer {rank(a)}) imports {b} (layer {rank(b)})")
    return out


def heavy_violations(mods, g, packages=("geometry", "kinematics")) -> list[str]:
    out = []
    for name, m in sorted(mods.items()):
        if group(name) not in packages:
            continue
        for dep in sorted({name} | closure(g, name)):
            for lib, line in mods[dep].external:
                if lib in HEAVY:
                    via = "" if dep == name else f" through {dep}"
                    out.append(f"{name} imports {lib}{via} ({mods[dep].rel}:{line})")
    return out


def report_violations(mods, g) -> list[str]:
    """Each scene/cut module a report module reaches, with the first path to it."""
    out = []
    for name in sorted(mods):
        if group(name) != "report":
            continue
        parent = {name: None}
        todo = [name]
        while todo:
            v = todo.pop(0)
            for w in sorted(g.get(v, ())):
                if w in parent:
                    continue
                parent[w] = v
                if group(w) in ("scene", "cut"):
                    path, x = [], v
                    while x is not None and x != name:
                        path.append(x)
                        x = parent[x]
                    via = f" (through {' -> '.join(reversed(path))})" if path else ""
                    out.append(f"{name} imports {w}{via}")
                else:
                    todo.append(w)
    return out


def private_violations(mods) -> list[str]:
    out = []
    for m in mods.values():
        for target, line, names in m.internal:
            for n in names:
                if n.startswith("_") and not (n.startswith("__") and n.endswith("__")) and f"{target}.{n}" not in mods:
                    out.append(f"{m.rel}:{line} imports {n} from {target}")
    return out


def long_modules(mods) -> list[str]:
    return [f"{m.name}: {m.lines} lines" for m in mods.values() if m.lines > MAX_LINES]


# ----------------------------------------------------------------------------- the checker, checked
def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)


def test_the_checker_sees_every_kind_of_violation(tmp_path):
    _write(tmp_path, {
        f"{PKG}/__init__.py": "",
        f"{PKG}/errors.py": "",
        f"{PKG}/parallel.py": "def f():\n    from .errors import InputError\n",  # base -> base: allowed
        f"{PKG}/kinematics/__init__.py": "_EXPORTS = {'Machine': 'machine'}\n",
        f"{PKG}/kinematics/machine.py": "from ..geometry.rot import turn\nclass Machine: pass\n",
        f"{PKG}/kinematics/fast.py": "def f():\n    import trimesh\n    from .machine import _helper\n",
        f"{PKG}/geometry/__init__.py": "",
        f"{PKG}/geometry/rot.py": "def turn():\n    from ..kinematics import Machine\n",  # cycle, upward
        f"{PKG}/scene/__init__.py": "",
        f"{PKG}/scene/check.py": "import fcl\n",
        f"{PKG}/report/__init__.py": "",
        f"{PKG}/report/page.py": "from typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    from ..cut import x\n"
                                 "def g():\n    from psk_verify.scene import check\n",
        f"{PKG}/report/ok.py": "x = 1\n" * (MAX_LINES + 1),
    })
    mods = load_package(tmp_path)
    g = edges(mods)
    assert cycles(g) == [[f"{PKG}.geometry.rot", f"{PKG}.kinematics.machine"]]
    layers = layer_violations(mods, g)
    assert f"{PKG}.geometry.rot (layer 1) imports {PKG}.kinematics.machine (layer 2)" in layers
    assert not [v for v in layers if v.startswith(f"{PKG}.parallel ")]
    assert heavy_violations(mods, g) == [f"{PKG}.kinematics.fast imports trimesh ({PKG}/kinematics/fast.py:2)"]
    assert report_violations(mods, g) == [f"{PKG}.report.page imports {PKG}.scene",  # not the TYPE_CHECKING one
                                          f"{PKG}.report.page imports {PKG}.scene.check"]
    assert [v.split(" imports ")[1] for v in private_violations(mods)] == [f"_helper from {PKG}.kinematics.machine"]
    assert long_modules(mods) == [f"{PKG}.report.ok: {MAX_LINES + 1} lines"]


# ----------------------------------------------------------------------------- the rules
# Known violations, by name: issue 12's remaining hand work (result.py out of verify, readers
# to io/, the report handed its meshes, the plugin split; the § numbers are those of issue
# 12's plan). Each rule is a ratchet: it fails on any violation not listed here, and on a
# listed one that has gone (delete it from the list, so the list only shrinks). Do not add
# to these lists; fix the import instead.
KNOWN_LAYER: set[str] = set()  # none left: keep it so
KNOWN_HEAVY: set[str] = set()  # none left: keep it so
KNOWN_REPORT: set[str] = set()  # none left: the pipeline hands the report its meshes (verify.scene_exporter, CutResult.display_mesh)
KNOWN_PRIVATE: set[str] = set()  # none left: keep it so
KNOWN_LONG: set[str] = set()


def ratchet(what: str, found: set[str], known: set[str]) -> None:
    """Fail on a violation not in ``known`` and on a ``known`` one that is gone."""
    new, gone = sorted(found - known), sorted(known - found)
    msg = []
    if new:
        msg.append(f"new {what} (fix the import; do not add it to the known list):\n  " + "\n  ".join(new))
    if gone:
        msg.append(f"fixed {what}, delete from the known list in tests/test_architecture.py:\n  " + "\n  ".join(gone))
    assert not msg, "\n".join(msg)


def test_ratchet_fails_both_ways():
    ratchet("x", {"a"}, {"a"})
    with pytest.raises(AssertionError, match="new x"):
        ratchet("x", {"a", "b"}, {"a"})
    with pytest.raises(AssertionError, match="fixed x"):
        ratchet("x", set(), {"a"})


@pytest.fixture(scope="module")
def package():
    mods = load_package(ROOT)
    return mods, edges(mods)


def test_no_import_cycles(package):
    mods, g = package
    assert not cycles(g), "import cycles (function-level imports counted):\n" + "\n".join(" -> ".join(c) for c in cycles(g))


def test_layers_import_only_downward(package):
    mods, g = package
    unknown = set(group(n) for n in mods) - set(LAYERS) - set(BASE) - set(TOP_GROUPS)
    assert not unknown, f"modules outside the known layers: {sorted(unknown)}; place them in LAYERS, BASE or TOP_GROUPS"
    ratchet("imports that go up or sideways", set(layer_violations(mods, g)), KNOWN_LAYER)


def test_geometry_and_kinematics_never_import_fcl_manifold3d_trimesh(package):
    mods, g = package
    found = {v.rsplit(" (", 1)[0] for v in heavy_violations(mods, g)}
    ratchet("heavy imports in geometry/kinematics", found, KNOWN_HEAVY)


def test_report_never_imports_the_scene_or_the_cut(package):
    mods, g = package
    found = {v.split(" (through ")[0] for v in report_violations(mods, g)}
    ratchet("report -> scene/cut imports", found, KNOWN_REPORT)


def test_no_private_names_across_modules(package):
    mods, _ = package
    found = set()
    for v in private_violations(mods):
        where, rest = v.split(" imports ", 1)
        found.add(f"{where.rsplit(':', 1)[0]} imports {rest}")
    ratchet("private imports across modules", found, KNOWN_PRIVATE)


def test_no_module_over_the_line_limit(package):
    mods, _ = package
    ratchet(f"modules over {MAX_LINES} lines", {v.split(":")[0] for v in long_modules(mods)}, KNOWN_LONG)
