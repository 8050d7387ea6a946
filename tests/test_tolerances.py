"""[tolerance] reading."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from psk_verify.io.casefile import CaseDocument
from psk_verify.errors import InputError
from psk_verify.io.tables import read_tolerances
from psk_verify.tolerances import DEFAULT_TOLERANCES


def _sec(table):
    return CaseDocument("case.toml", {"tolerance": table}).root().table("tolerance")


def test_defaults_and_overrides():
    assert read_tolerances(_sec({})) == DEFAULT_TOLERANCES
    t = read_tolerances(_sec({"gouge_mm": 0.02, "scallop_mm": 0.06, "chord_mm": 0.01, "region_margin_mm": 0.5}))
    assert (t.gouge_mm, t.scallop_mm, t.chord_mm, t.region_margin_mm) == (0.02, 0.06, 0.01, 0.5)
    assert t.excess_mm == DEFAULT_TOLERANCES.excess_mm


@pytest.mark.parametrize("key, value", [("gouge_mm", 0), ("chord_mm", -1.0), ("zmap_grid_mm", "fine"), ("max_condition", 0.5)])
def test_bad_values_name_the_key(key, value):
    with pytest.raises(InputError, match=f"case.toml: tolerance.{key}:"):
        read_tolerances(_sec({key: value}))


# ----------------------------------------------------------------------------- the case's record reaches the machine
CAP = Path(__file__).resolve().parents[1] / "cases" / "paper-ellipsoid-cap.toml"


def _closest_joints(points: np.ndarray) -> float:
    """Smallest distance between two of the joints, by brute force over the 15 pairs."""
    return min(float(np.linalg.norm(points[j] - points[k])) for j in range(6) for k in range(j + 1, 6))


def test_the_cases_tolerance_record_builds_the_machine(monkeypatch, tmp_path):
    """``load_case`` reads ``[tolerance]`` first and builds the machine with that record:
    its ``coincident_mm`` decides which joints count as one (issue 12, plan 5b: it was
    silently the default). A case cannot set ``coincident_mm`` in TOML, so the reader is
    wrapped to raise it just above / just below the paper machine's closest joint pair
    (computed here from the loaded machine, not by the library's check)."""
    import psk_verify.io.case as case_mod

    text = CAP.read_text(encoding="utf-8")
    assert "[tolerance]" not in text and "file" not in text  # self-contained: no CL file or mesh to copy
    case_file = tmp_path / "cap.toml"
    case_file.write_text(text + "\n[tolerance]\nexcess_mm = 0.75\n", encoding="utf-8")
    seen = []
    real_build = case_mod.build_machine

    def spy(*args, **kw):
        seen.append(kw.get("tol"))
        return real_build(*args, **kw)

    monkeypatch.setattr(case_mod, "build_machine", spy)
    case = case_mod.load_case(case_file)
    assert case.tolerances.excess_mm == 0.75  # the case's value ...
    assert seen == [case.tolerances]  # ... in the very record the machine was built with
    assert seen[0] is case.tolerances

    base = np.asarray(case.machine.base_joints, float)
    plat = np.asarray(case.machine.platform_joints, float)
    closest = min(_closest_joints(base), _closest_joints(plat))
    which = "base" if _closest_joints(base) <= _closest_joints(plat) else "platform"
    real_read = case_mod.read_tolerances
    for factor, refused in ((0.999, False), (1.001, True)):
        monkeypatch.setattr(case_mod, "read_tolerances",
                            lambda sec, f=factor: replace(real_read(sec), coincident_mm=f * closest))
        if refused:
            # the case gives its joints on a circle: the key it wrote is the angles
            with pytest.raises(InputError, match=rf"machine\.hexapod\.{which}_angles_deg: {which} joints \d and \d coincide"):
                case_mod.load_case(case_file)
        else:
            assert case_mod.load_case(case_file).tolerances.coincident_mm == factor * closest


def test_coincident_joints_name_the_key_the_case_wrote(tmp_path):
    """Joints given on a circle (``base_radius`` + ``base_angles_deg``) coincide through
    their angles: the error names ``base_angles_deg``, a key of the file, not the
    ``base_joints`` array the machine builder checks (the joints form keeps its key:
    ``cases/variants/table4-as-printed.toml``)."""
    from psk_verify.io.case import load_case

    text = CAP.read_text(encoding="utf-8")
    line = "base_angles_deg = [-15, 15, 105, 135, 225, 255]"
    assert line in text
    case_file = tmp_path / "same-angle.toml"
    case_file.write_text(text.replace(line, "base_angles_deg = [-15, 15, 105, 135, 225, -135]"), encoding="utf-8")  # -135 = 225 - 360
    with pytest.raises(InputError, match=r"same-angle\.toml: machine\.hexapod\.base_angles_deg: base joints 5 and 6 coincide"):
        load_case(case_file)
