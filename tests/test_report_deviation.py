"""The report's deviation map (issue 17): a colour scale symmetric about 0 (zero is the
neutral colour), set by the machined region's deviations and never by the untouched
stock or walls; what lies outside it is said on the page.

The limits are recomputed here without the report's code: from a stand-in whose
numbers are chosen by hand, and from a real cut, whose tool-made faces and machined
region are rebuilt from the mesh and the ball path.
"""
from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from psk_verify.report.html import render_report
from psk_verify.report.meshes import COLOUR_FLOOR_MM
from psk_verify.report.model import report_model

from .helpers.report_cases import CAP, cap_result, write_cl
from .helpers.report_standins import display_mesh_of, with_cut


def _with_walls(result, wall_height: float = 5.0):
    """The stand-in cut plus an untouched "wall" (a fan of faces ``wall_height`` above the
    crown, deviation ~ ``wall_height``) and samples outside the region with large excess."""
    r, delta = with_cut(result)
    cut = r.cut
    patch = cut.machined_trimesh()
    c = float(r.case.surface.semi_axes[2])
    ring = np.array([[2 * np.cos(a), 2 * np.sin(a), c + wall_height] for a in np.linspace(0, 2 * np.pi, 9)[:-1]])
    wall_v = np.vstack([[0, 0, c + wall_height], ring])
    wall_f = np.array([[0, 1 + k, 1 + (k + 1) % 8] for k in range(8)])
    V = np.vstack([patch.vertices, wall_v])
    F = np.vstack([patch.faces, wall_f + len(patch.vertices)])
    made = np.r_[np.ones(len(patch.faces), bool), np.zeros(len(wall_f), bool)]
    dev = np.asarray(cut.deviation_mm, float)
    region = np.ones(len(dev), bool)
    region[7:18] = False  # with_cut's 0.60..0.70 mm excess samples: outside the region
    fields = dict(vars(cut), machined_trimesh=lambda: trimesh.Trimesh(V, F, process=False), display_mesh=display_mesh_of(V, F, made),
                  machined_cut_face=made, deviation_in_region=region)
    return dataclasses.replace(r, cut=type(cut)(**fields)), delta, dev, region


def test_colour_limits_are_symmetric_and_set_by_the_machined_region_not_the_walls():
    r, delta, dev, region = _with_walls(cap_result())
    mesh = report_model(r)["cut"]["mesh"]
    cs = mesh["colour_scale"]
    lo, hi = cs["limits"]
    assert lo == -hi
    # by hand: the deepest sample below the design anywhere, the highest above it in the region
    want = max(-dev[dev < 0].min(), dev[region].max())
    assert hi == pytest.approx(want, abs=1e-9)
    assert hi < 0.6 < dev.max()  # the out-of-region excess did not set it
    # the wall: drawn after the tool-made faces, off the scale, its range reported
    assert mesh["machined_faces"] == mesh["faces"] - 8 and cs["untouched_vertices"] == 9
    assert cs["untouched_range"][0] == pytest.approx(5.0, abs=0.02) and cs["untouched_range"][1] == pytest.approx(5.0, abs=0.1)
    assert cs["machined_vertices"] == len(delta)
    d = np.asarray(mesh["deviation"][: cs["machined_vertices"]])
    assert cs["saturated_above"] == int((d > hi).sum()) and cs["saturated_below"] == int((d < -hi).sum())
    # the page says where the scale ends and what is outside it
    page = render_report(report_model(r))
    note = re.search(r'<p class="small" id="cut-scale">(.*?)</p>', page, re.S).group(1)
    assert f"{-hi:.4f} to {hi:.4f} mm" in note and "grey" in note and "9 vertices" in note


def test_a_perfect_part_still_has_a_scale():
    r, _, _, _ = _with_walls(cap_result())
    fields = dict(vars(r.cut), deviation_mm=np.zeros(len(r.cut.deviation_mm)))
    r = dataclasses.replace(r, cut=type(r.cut)(**fields))
    assert report_model(r)["cut"]["mesh"]["colour_scale"]["limits"] == [-COLOUR_FLOOR_MM, COLOUR_FLOOR_MM]


def _distance_to_polyline(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    a, b = path[:-1], path[1:]
    ab = b - a
    out = np.full(len(points), np.inf)
    for k in range(0, len(points), 2000):
        p = points[k:k + 2000, None, :]
        t = np.clip(np.einsum("psk,sk->ps", p - a, ab) / np.maximum(np.einsum("sk,sk->s", ab, ab), 1e-300), 0, 1)
        d = np.linalg.norm(p - (a + t[..., None] * ab), axis=2)
        out[k:k + 2000] = d.min(axis=1)
    return out


def test_real_cut_colour_scale_recomputed_from_the_mesh_and_the_path(tmp_path):
    """The cap case's first 200 steps, the real cut: the tool-made faces are on the ball's
    envelope and no untouched vertex is inside it; the limit equals the machined region's
    largest deviation rebuilt here (region: design points within the cut's margin of the
    contact path), and the allowance left on the untouched stock would have set another."""
    from psk_verify.io.case import load_case
    from psk_verify.verify import load_toolpath, verify

    case = load_case(CAP)
    tp = load_toolpath(case)
    cl = write_cl(tmp_path / "cap200.csv", np.asarray(tp.cl)[:200], np.asarray(tp.axis)[:200])
    r = verify(case, toolpath_override=cl, checks=("cut",))
    cut = r.cut
    R = case.tool.radius
    mesh = cut.machined_trimesh()
    V, F = np.asarray(mesh.vertices, float), np.asarray(mesh.faces)
    made = np.asarray(cut.machined_cut_face, bool)
    assert len(made) == len(F) and 0 < made.sum() < len(F)
    path = np.asarray(r.motion().steps.cl_workpiece, float)  # ball centres, straight between steps (pose interpolation)
    untouched = np.setdiff1d(np.unique(F[~made]), np.unique(F[made]))
    assert _distance_to_polyline(V[untouched], path).min() >= R - cut.chord_error_mm - 1e-4
    # the machined region, rebuilt: contact points of the densely sampled path
    seg = np.linspace(0, 1, 41)[:-1]
    dense = np.vstack([(path[:-1, None] + seg[None, :, None] * (path[1:] - path[:-1])[:, None]).reshape(-1, 3), path[-1:]])
    surf = case.surface
    cc = np.asarray(surf.surface_signed_distance(dense)[1], float)
    Fm = F[made]
    pts = np.vstack([V[np.unique(Fm)], V[Fm].mean(axis=1)])  # tool-made vertices and face centroids
    d, c, _ = surf.surface_signed_distance(pts)
    d, c = np.asarray(d, float), np.asarray(c, float)
    reg = cKDTree(cc).query(c, k=1)[0] <= cut.region_margin_mm
    want = max(-d.min(), d[reg].max(), COLOUR_FLOOR_MM)
    cs = report_model(r)["cut"]["mesh"]["colour_scale"]
    lo, hi = cs["limits"]
    assert lo == -hi
    assert hi == pytest.approx(want, abs=1e-6)
    # the walls and the allowance left where passes end are outside it
    assert cs["untouched_range"][1] > 3 * hi and cs["saturated_above"] > 0
    assert cs["untouched_range"][1] == pytest.approx(case.stock.allowance, abs=0.01)


@pytest.mark.browser
def test_deviation_map_in_the_browser_is_centred_on_zero(tmp_path):
    """In headless Chromium: plotly (decompressed by the page) draws the tool-made faces
    with cmin = -cmax = the model's limit on a diverging scale whose middle is white, and
    the untouched wall as a separate grey trace; no console error."""
    from psk_verify.report.html import write_report

    from .helpers.browser import Browser

    r, _, dev, region = _with_walls(cap_result())
    L = max(-dev[dev < 0].min(), dev[region].max())
    write_report(r, tmp_path / "report.html")
    b = Browser()
    try:
        page = b.open(tmp_path / "report.html", ready="document.body.getAttribute('data-rendered') === 'ok'")
        assert page.errors() == [] and page.offpage_requests() == []
        t = b.eval("(function(){var d=document.getElementById('cut3d').data;return d.map(function(x){return {name:x.name,cmin:x.cmin,cmax:x.cmax,cs:x.colorscale,color:x.color||null,n:x.i ? x.i.length : null};});})()")
        made, wall = t[0], t[1]
        assert made["cmin"] == pytest.approx(-L, abs=1e-9) and made["cmax"] == pytest.approx(L, abs=1e-9)
        cs = made["cs"]
        assert cs[0][0] == 0 and cs[-1][0] == 1 and [0.5, "#f7f7f7"] in cs
        assert all(abs(a[0] + b_[0] - 1) < 1e-12 for a, b_ in zip(cs, cs[::-1]))  # stops symmetric about the middle
        assert "untouched" in wall["name"] and wall["color"] == "#8c8c8c" and wall["n"] == 8
    finally:
        b.close()
