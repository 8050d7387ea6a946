"""Tool layout and [tool] reading."""
import pytest

from psk_verify.io.casefile import CaseDocument
from psk_verify.errors import InputError
from psk_verify.geometry.tool import Tool
from psk_verify.io.tables import read_tool


def _sec(tool_table):
    return CaseDocument("case.toml", {"tool": tool_table}).root().table("tool")


def test_defaults_for_r25_add_up():
    t = Tool(radius=2.5)
    # hand sums: flutes 3R = 7.5, shank 15, holder 40
    assert t.flute_length == 7.5 and t.shank_diameter == 5.0
    assert t.gauge_length == pytest.approx(22.5)
    assert t.stick_out_mm == pytest.approx(25.0)
    assert t.length_to_spindle_mm == pytest.approx(62.5)
    segs = t.segments()
    assert [s[0] for s in segs] == ["ball", "shank", "holder"]
    assert segs[0] == ("ball", -2.5, 7.5, 2.5)
    # contiguous along the axis
    for a, b in zip(segs, segs[1:]):
        assert a[2] == b[1]
    assert segs[-1][2] == t.length_to_spindle_mm


def test_neck_maps_to_shank_body():
    t = Tool(radius=2.5, flute_length=5.0, neck_diameter=4.6, neck_length=8.0, shank_diameter=6.0, shank_length=10.0)
    segs = t.segments()
    assert [s[0] for s in segs] == ["ball", "shank", "shank", "holder"]
    assert segs[1] == ("shank", 5.0, 13.0, 2.3)
    assert segs[2] == ("shank", 13.0, 23.0, 3.0)
    assert [p.part for p in t.non_cutting()] == ["neck", "shank", "holder"]
    assert t.length_to_spindle_mm == pytest.approx(5 + 8 + 10 + 40)


def test_read_tool_reads_and_validates():
    t = read_tool(_sec({"radius": 3.0, "holder_length": 50.0}))
    assert t.radius == 3.0 and t.shank_diameter == 6.0 and t.holder_length == 50.0
    cases = [
        ({}, "tool.radius"),
        ({"radius": -1.0}, "tool.radius"),
        ({"radius": 2.5, "shank_diameter": 4.0}, "tool.shank_diameter"),
        ({"radius": 2.5, "flute_length": 2.0}, "tool.flute_length"),
        ({"radius": 2.5, "holder_diameter": 4.9}, "tool.holder_diameter"),
        ({"radius": 2.5, "neck_length": 3.0, "neck_diameter": 6.0}, "tool.neck_diameter"),
        ({"radius": 2.5, "shank_length": "long"}, "tool.shank_length"),
        ({"radius": 2.5, "shank_length": -1}, "tool.shank_length"),
    ]
    for table, key in cases:
        with pytest.raises(InputError) as e:
            read_tool(_sec(table))
        assert f"case.toml: {key}:" in str(e.value), (table, str(e.value))


def test_direct_construction_validates():
    with pytest.raises(ValueError, match="tool.shank_diameter"):
        Tool(radius=2.5, shank_diameter=3.0)
