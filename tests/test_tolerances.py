"""[tolerance] reading."""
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
