"""The cut's headline numbers are bounds of the truth (issue 19 items 5-6, issue 18, issue 17).

- ``max_gouge_mm`` is never below the true gouge and at most ``max_gouge_error_mm`` above it:
  planted gouges of 0.005-0.2 mm on a flat design plane (true depth = R - ball-centre height,
  exact) and a dip between samples over the ellipsoid crown (true depth by dense exact samples).
- ``scallop_max_mm`` is an upper bound at most ``scallop_error_mm`` above the analytic flat-raster
  scallop ``h = R - sqrt(R^2 - s^2/4)`` (``scallop_bounds_mm`` hold it from both sides), and the
  ``scallop`` verdict follows the truth whenever the truth is farther than that error from the limit (step-overs chosen just below and just above it,
  ridges on and between the z-map's nodes).
- A program that never touches the stock fails with the part-level code ``no_contact`` and a note.
"""
import json
import math

import numpy as np
import pytest

from psk_verify.cli import main
from psk_verify.report.console import cut_lines
from psk_verify.cut.stock import Stock
from psk_verify.cut.simulate import simulate_cut
from psk_verify.cut.deviation import gouge_bounds
from psk_verify.geometry.surface import Ellipsoid, Plane
from psk_verify.tolerances import Tolerances
from psk_verify.geometry.tool import Tool

from .helpers.cut_paths import flat_raster, motion_from_cl

R = 2.5
PLANE = Plane(((-40.0, -40.0), (40.0, 40.0)), 10.0)


def scallop(s, r=R):
    return r - math.sqrt(r * r - s * s / 4)


def stepover_for(h, r=R):
    """The flat-raster step-over whose analytic scallop is h (inverse of ``scallop``)."""
    return 2 * math.sqrt(r * r - (r - h) ** 2)


# ------------------------------------------------------------------ gouge: an upper bound
@pytest.mark.parametrize("planted", [0.005, 0.01, 0.02, 0.05, 0.2])
def test_planted_gouge_is_never_under_reported(planted):
    """Steps 10-14 of a flat pass run ``planted`` mm too deep: the true gouge is exactly that
    (ball bottom below z = 0). The headline is >= it and within its stated error above it; the
    manifold alone reads low (inscribed facets), which is why it is not the headline."""
    cl = flat_raster(0.0, 12.0, [0.0], 0.5, R)
    cl[10:15, 2] -= planted
    res = simulate_cut(motion_from_cl(cl), PLANE, Tool(radius=R), Stock(box=np.array([[-4, -4, -5], [16, 4, 0.5]])),
                       Tolerances(), workers=1)
    assert res.max_gouge_mm >= planted - 1e-12
    assert res.max_gouge_mm <= planted + res.max_gouge_error_mm + 1e-9
    assert res.max_gouge_error_mm <= Tolerances().gouge_resolution_mm + 1e-9
    assert res.manifold.max_gouge_mm <= planted + 1e-5  # a lower bound (float32 corners)
    assert (res.max_gouge_mm > Tolerances().gouge_mm) == (planted > Tolerances().gouge_mm) == bool(res.gouge.any())
    s = json.loads(json.dumps(res.summary()))
    assert s["max_gouge_mm"] == res.max_gouge_mm and s["max_gouge_error_mm"] == res.max_gouge_error_mm


def test_several_planted_gouges_under_a_tilted_tool_read_the_deepest():
    """Random depths planted at random runs of two passes, the tool tilted 20 deg (the ball is the
    same; the flutes stay above it): the headline brackets the deepest planted depth."""
    rng = np.random.default_rng(19)
    cl = flat_raster(0.0, 12.0, [0.0, 1.0], 0.5, R)
    depths = rng.uniform(0.005, 0.2, 4)
    starts = rng.choice(np.arange(2, len(cl) - 4), 4, replace=False)
    for d, s0 in zip(depths, starts):
        cl[s0:s0 + 3, 2] = np.minimum(cl[s0:s0 + 3, 2], R - d)
    truth = R - cl[:, 2].min()
    axis = np.tile([np.sin(np.radians(20.0)), 0.0, np.cos(np.radians(20.0))], (len(cl), 1))
    res = simulate_cut(motion_from_cl(cl, axis), PLANE, Tool(radius=R),
                       Stock(box=np.array([[-4, -4, -5], [16, 5, 0.5]])), Tolerances(), workers=1)
    assert truth - 1e-12 <= res.max_gouge_mm <= truth + res.max_gouge_error_mm + 1e-9
    assert res.max_gouge_error_mm <= Tolerances().gouge_resolution_mm + 1e-9


def test_flute_gouge_deeper_than_the_ball_is_bounded_by_the_manifold_plus_its_chord_error():
    """The axis tipped below the horizontal (t_z = -0.2), the ball just touching the plane: the ball
    bound is 0, but the fluted cylinder's lowest point is ``R + F t_z - R sqrt(1 - t_z^2)`` below the
    plane. Only the manifold models the flutes; the headline is its reading plus its chord error."""
    tool = Tool(radius=R)
    F = tool.flute_length
    t = np.array([math.sqrt(1 - 0.04), 0.0, -0.2])
    truth = -(R + F * t[2] - R * math.sqrt(1 - t[2] ** 2))
    assert truth > 1.0
    cl = np.c_[np.zeros(9), np.linspace(0.0, 4.0, 9), np.full(9, R)]
    res = simulate_cut(motion_from_cl(cl, np.tile(t, (9, 1))), PLANE, tool,
                       Stock(box=np.array([[-4, -4, -5], [14, 8, 0.5]])), Tolerances(), workers=1)
    assert res.gouge_depth_mm.max() <= 1e-9 and not res.gouge.any()  # the ball is clear
    assert res.manifold.max_gouge_mm <= truth + 1e-4  # inscribed: a lower bound
    assert truth - 1e-9 <= res.max_gouge_mm <= truth + res.max_gouge_error_mm + 1e-9
    assert res.max_gouge_error_mm <= res.chord_error_mm + 1e-12


def test_issue_19_gouge_reads_above_the_tolerance():
    """The issue's figure: a true 0.020 mm gouge read 0.0067 mm (the manifold), below the 0.01
    tolerance, while its steps were flagged; the headline now reads >= 0.020."""
    cl = flat_raster(0.0, 12.0, [0.0], 0.5, R)
    cl[10:15, 2] -= 0.02
    res = simulate_cut(motion_from_cl(cl), PLANE, Tool(radius=R), Stock(box=np.array([[-4, -4, -5], [16, 4, 0.5]])),
                       Tolerances(), workers=1)
    assert res.manifold.max_gouge_mm < 0.02 - 0.005  # faceting: the reason for the issue
    assert res.gouge.any() and res.max_gouge_mm >= 0.02 > Tolerances().gouge_mm


@pytest.mark.parametrize("extra", [0.0, 0.005, 0.03])
def test_path_gouge_bound_brackets_a_dip_between_samples(extra):
    """A chord over the ellipsoid crown, ends clear, dipping in the middle (between samples): the
    path's deepest depth by 200,001 exact samples lies in [max_depth, max_depth_bound], and the two
    are within the resolution, whether or not the dip exceeds the gouge tolerance."""
    E = Ellipsoid((25.0, 50.0, 20.0))
    rho = 25.0**2 / 20.0 + R
    L = 1.2
    z_end = 20.0 + R + 0.001 - L**2 / (2 * rho) - extra
    cl = np.array([[-L - 1.0, 0.0, z_end + 0.5], [-L, 0.0, z_end], [L, 0.0, z_end + 1e-4]])
    mo = motion_from_cl(cl)
    s = np.linspace(0, 1, 200001)
    dense = E.surface_signed_distance(mo.between(np.full(len(s), 2), s).cl_workpiece)[0]
    truth = max(0.0, R - dense.min())
    gb = gouge_bounds(mo, E, R, 0.01, initial_samples=1)
    assert gb.complete
    assert gb.max_depth - 1e-9 <= truth <= gb.max_depth_bound + 1e-9
    assert gb.max_depth_bound - gb.max_depth <= gb.resolution + 1e-12
    assert np.all(gb.depth_bound >= gb.depth)


def test_path_gouge_bound_holds_when_its_work_cap_is_reached():
    """With no budget for the path bound (and the Lipschitz bound alone), the bound is looser but
    still above the truth, and says it is not complete."""
    E = Ellipsoid((25.0, 50.0, 20.0))

    class Lipschitz:
        convex = False

        def surface_signed_distance(self, p):
            return E.surface_signed_distance(p)

    rho = 25.0**2 / 20.0 + R
    z_end = 20.0 + R + 0.004 - 1.2**2 / (2 * rho)  # dips about 0.02, ends 0.004 clear
    mo = motion_from_cl(np.array([[-1.2, 0.0, z_end], [1.2, 0.0, z_end]]))
    s = np.linspace(0, 1, 200001)
    truth = R - E.surface_signed_distance(mo.between(np.ones(len(s), int), s).cl_workpiece)[0].min()
    gb = gouge_bounds(mo, Lipschitz(), R, 0.5, initial_samples=2, max_extra_samples=0)
    assert not gb.complete and gb.max_depth_bound >= truth >= gb.max_depth


# ------------------------------------------------------------------ scallop: bracketed from both sides
LIMIT = 0.12


def _raster_cut(h, y0=0.0, limit=LIMIT):
    s = stepover_for(h)
    cl = flat_raster(0.0, 8.0, y0 + np.arange(0.0, 8.01, s), 0.5, R)
    return simulate_cut(motion_from_cl(cl), PLANE, Tool(radius=R), Stock(box=np.array([[-5, -5, -5], [13, 13, 0.5]])),
                        Tolerances(scallop_mm=limit), workers=1)


@pytest.mark.parametrize("h,y0", [(0.115152, 0.0), (0.115152, 0.013), (0.1245, 0.0), (0.1245, 0.021), (0.105, 0.0)],
                         ids=["issue-19", "issue-19-off-node", "above", "above-off-node", "well-below"])
def test_scallop_verdict_follows_the_analytic_truth(h, y0):
    """The bounds hold the analytic scallop from both sides, the headline is their top (at most the
    stated error above the truth), and the verdict is the truth's whenever the truth is farther than
    that error from the limit (the issue's 0.115152 against 0.12 read 0.132 and failed)."""
    res = _raster_cut(h, y0)
    lo, hi = res.scallop_bounds_mm
    assert lo - 1e-6 <= h <= hi + 1e-6
    # an upper bound, at most its stated error above the truth
    assert h - 1e-6 <= res.scallop_max_mm <= h + res.scallop_error_mm + 1e-6
    assert res.max_excess_mm == res.scallop_max_mm == hi and res.scallop_error_mm == pytest.approx(hi - lo)
    # the verdict is owed the truth: either the limit lies outside the bounds, or the truth is
    # farther from the limit than the stated error (true for every case here, the issue's included)
    assert not (lo < LIMIT < hi) or abs(h - LIMIT) > res.scallop_error_mm
    assert ("scallop" in res.part_failures) == (h > LIMIT)
    s = json.loads(json.dumps(res.summary()))
    assert s["scallop_bounds_mm"] == [lo, hi] and s["scallop_error_mm"] == res.scallop_error_mm


def test_unrefined_scallop_bounds_still_hold():
    """Far from every limit no refinement runs; the bounds still hold the analytic scallop."""
    res = _raster_cut(0.105, limit=0.3)
    assert res.scallop_refinement == {}
    lo, hi = res.scallop_bounds_mm
    assert lo - 1e-6 <= 0.105 <= hi + 1e-6 and res.part_failures == ()


# ------------------------------------------------------------------ no contact: not a pass
def test_a_cut_that_removes_nothing_fails_with_no_contact():
    cl = flat_raster(0.0, 6.0, [0.0, 1.0], 0.5, R + 100.0)
    res = simulate_cut(motion_from_cl(cl), PLANE, Tool(radius=R), Stock(box=np.array([[-4, -4, -3], [10, 6, 0.5]])),
                       Tolerances(), workers=1)
    assert res.removed_volume_mm3 == 0.0 and res.zmap.removed_volume_mm3 == 0.0
    assert res.part_failures == ("no_contact",)
    touching = simulate_cut(motion_from_cl(flat_raster(0.0, 6.0, [0.0, 1.0], 0.5, R)), PLANE, Tool(radius=R),
                            Stock(box=np.array([[-4, -4, -3], [10, 6, 0.5]])), Tolerances(), workers=1)
    assert "no_contact" not in touching.part_failures and touching.removed_volume_mm3 > 0


def test_program_above_the_part_fails_everywhere_it_is_reported(tmp_path, capsys):
    """Issue 18: a program 100 mm above the part, all checks on, said PASS with 0 mm^3 removed."""
    from pathlib import Path

    case = Path(__file__).resolve().parents[1] / "cases" / "paper-ellipsoid-cap.toml"
    x = np.linspace(-3.0, 3.0, 13)
    rows = [f"{xi:.6f},0.000000,{120.0 + R:.6f},0.000000,0.000000,1.000000" for xi in x]
    cl = tmp_path / "high.csv"
    cl.write_text("x,y,z,i,j,k\n" + "\n".join(rows) + "\n")
    out = tmp_path / "out"
    code = main(["run", str(case), "--toolpath", str(cl), "--out", str(out)])
    stdout, _ = capsys.readouterr()
    assert code == 1
    s = json.loads((out / "summary.json").read_text())
    assert s["verdict"] == "fail" and s["failures"].get("no_contact") == 1
    assert s["cut"]["removed_volume_mm3"] == 0.0 and "no_contact" in s["cut"]["part_failures"]
    assert any("no_contact" in n for n in s["notes"])
    assert "no_contact" in stdout and "FAIL" in stdout
    assert "no_contact" in (out / "report.html").read_text()


# ------------------------------------------------------------------ console
def test_console_shows_the_headline_gouge_and_whether_the_methods_agree():
    cut = {"max_gouge_mm": 0.02, "max_gouge_error_mm": 0.0001, "scallop_max_mm": 0.1165, "scallop_error_mm": 0.0014,
           "methods": {"manifold": {"max_gouge_mm": 0.0067, "max_excess_mm": 0.132},
                       "zmap": {"max_gouge_mm": 0.02, "max_excess_mm": 0.1152}},
           "methods_agree": False, "agreement_mm": 1.361, "agreement_bound_mm": 0.083,
           "compared_region": {"fraction": 0.85}}
    text = "\n".join(cut_lines(cut))
    assert "0.0200" in text and "upper bound" in text and "0.0067" in text
    assert "truth >= 0.1151" in text and "DISAGREE" in text and "1.3610" in text
    cut["methods_agree"] = True
    assert "cut methods agree" in "\n".join(cut_lines(cut))
