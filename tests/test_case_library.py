"""The case library (cases/ and cases/variants/) run through the plugin's own item logic.

Each case's ``[expect]`` was derived from an argument written in the case file (see
cases/variants/hand_values.py for the hand values); :func:`check_case` is exactly what
``pytest cases/`` runs per item. Cases that need a stage which did not run (the
collision scene, the cut) are XFAIL with the reason; long cases carry
``[expect] marks = ["slow"]`` and run when PSK_SLOW=1 (CI) or with ``-m slow``.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

from psk_verify.pytest_plugin import CaseMismatch, StageMissing, check_case, find_cases, machine_variants, read_case_file
from psk_verify.tolerances import DEFAULT_TOLERANCES

CASES = Path(__file__).resolve().parents[1] / "cases"
VARIANTS = CASES / "variants"


@machine_variants("../cases", "../cases/variants")
def test_case(machine_variant):
    try:
        check_case(machine_variant)
    except StageMissing as exc:
        pytest.xfail(str(exc))
    except CaseMismatch as exc:
        pytest.fail(str(exc), pytrace=False)


def test_variant_library_covers_every_kind_of_failure():
    """The issue's list: each variant exists and its expectation names what it shows."""
    want = {
        "paper-reconstruction": lambda e: e.verdict == "pass" and e.table_moves == (0, 0),
        "radial-singular": lambda e: "singular" in dict(e.counts),
        "table4-as-printed": lambda e: e.refused and e.error_contains,
        "thick-legs": lambda e: {"leg_leg:2-3", "leg_leg:4-5", "leg_leg:1-6"} <= set(dict(e.counts)),
        "short-stroke": lambda e: "stroke" in dict(e.counts),
        "tilted-mounts": lambda e: "platform_cone" in dict(e.counts),
        "tall-fixture": lambda e: "scene" in e.stages() and any(p.startswith("collision:") for p in e.patterns()),
        "off-centre": lambda e: e.verdict == "pass" and e.table_moves[0] >= 1,
        "gouge": lambda e: "cut" in e.stages() and any(p.startswith("gouge") for p in e.patterns()),
    }
    have = {p.stem: read_case_file(p).expect for p in find_cases(VARIANTS)}
    assert set(want) <= set(have), set(want) - set(have)
    for name, ok in want.items():
        assert ok(have[name]), name


@pytest.mark.parametrize("path", find_cases(VARIANTS), ids=lambda p: p.stem)
def test_each_variant_states_what_it_shows_and_why(path):
    text = path.read_text()
    assert "# WHAT IT SHOWS:" in text and "# INDEPENDENT ARGUMENT" in text


def test_hand_values_are_independent_of_psk_verify():
    """hand_values.py may import numpy and the standard library only."""
    tree = ast.parse((VARIANTS / "hand_values.py").read_text())
    mods = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    mods |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert mods <= {"__future__", "math", "numpy"}, mods


def test_hand_values_model_agrees_with_the_core():
    """The hand script's machine and IK (its own formulas) and the core's give the same
    leg lengths and cone angles on the cap's poses: the hand values describe the machine
    the cases verify, by a second implementation."""
    import importlib.util

    import numpy as np

    from psk_verify.io.case import load_case
    from psk_verify.kinematics.constraints import evaluate_legs
    from psk_verify.kinematics.hexapod import inverse_kinematics

    spec = importlib.util.spec_from_file_location("hand_values", VARIANTS / "hand_values.py")
    hv = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(hv)
    m = hv.machine()
    S, nrm, ax = hv.region()
    cl, t = hv.tool(S[::40], nrm[::40], ax, +1)
    d, ang_b, ang_p, _ = hv.ik(m, cl, t)
    core = load_case(VARIANTS / "paper-reconstruction.toml").machine
    poses = inverse_kinematics(core, cl, t, tol=DEFAULT_TOLERANCES)
    lc = evaluate_legs(core, poses.platform2machine, poses.legs, tol=DEFAULT_TOLERANCES)
    assert np.allclose(poses.lengths, d, atol=1e-9, rtol=0)
    assert np.allclose(np.degrees(lc.base_angle), ang_b, atol=1e-6)
    assert np.allclose(np.degrees(lc.platform_angle), ang_p, atol=1e-6)
    assert np.allclose(core.cl0, m["cl0"], atol=1e-9)
