"""Toolpath: CC frame (eqs 2-4), tool axis (7-8), raster (5-6), CL files (SPEC 8).

Independent checks: the exact surface distance, scipy rotations, arc lengths by
scipy.integrate.quad from the points' own angles, brute-force plan grids.
"""
import math
import time

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.spatial.transform import Rotation

from psk_verify.io.casefile import CaseDocument
from psk_verify.errors import InputError
from psk_verify.geometry.surface import Ellipsoid, Plane
from psk_verify.geometry.toolpath import (
    RasterSpec,
    Toolpath,
    cc_frame,
    paper_binormal,
    raster,
    tool_axis,
)
from psk_verify.io.cl import read_cl_file, write_cl_file
from psk_verify.io.tables import read_raster

A, B, C = 25.0, 50.0, 20.0
E = Ellipsoid((A, B, C))
R = 2.5
PAPER = RasterSpec(stepover=1.0, spacing=0.5, lead_deg=15.0, turn_deg=0.0, max_surface_tilt_deg=12.0)


def _tilt_deg(n):
    return np.degrees(np.arccos(np.clip(n[..., 2], -1, 1)))


def _angle_deg(a, b):
    """Angle between unit vectors, well conditioned near 0 and 180 deg."""
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.einsum("...i,...i->...", a, b)))


def _implicit_normal(p):
    g = p / np.array([A * A, B * B, C * C])
    return g / np.linalg.norm(g, axis=-1, keepdims=True)


# ---- frames and tool axis ----------------------------------------------------------------
def test_cc_frame_is_right_handed_and_literal_eq4_is_left_handed():
    rng = np.random.default_rng(0)
    u = rng.uniform(0.1, 3.0, 50)
    v = rng.uniform(-45, 45, 50)
    for sign in (1.0, -1.0):
        tt, tp, n = cc_frame(E, u, v, sign)
        M = np.stack([tt, tp, n], axis=-1)  # columns
        assert np.allclose(np.linalg.det(M), 1.0)
        assert np.allclose(np.einsum("...ij,...ik->...jk", M, M), np.eye(3), atol=1e-12)
        lit = np.stack([tt, paper_binormal(tt, n), n], axis=-1)
        assert np.allclose(np.linalg.det(lit), -1.0)
        # tau_tt is the feed direction along the iso-v curve (increasing u for sign +1)
        fd = E.evaluate(u + 1e-6, v)[0] - E.evaluate(u - 1e-6, v)[0]
        assert np.all(np.einsum("ij,ij->i", tt, fd) * sign > 0)
        assert np.allclose(n, _implicit_normal(E.evaluate(u, v)[0]))


@pytest.mark.parametrize("beta_deg, theta_deg", [(0, 0), (15, 0), (15, 90), (30, -40), (60, 200)])
def test_tool_axis_lead_and_turn(beta_deg, theta_deg):
    rng = np.random.default_rng(1)
    tt, tp, n = cc_frame(E, rng.uniform(0.2, 2.9, 20), rng.uniform(-40, 40, 20), 1.0)
    b, th = math.radians(beta_deg), math.radians(theta_deg)
    t = tool_axis(tt, tp, n, b, th)
    assert np.allclose(np.linalg.norm(t, axis=1), 1.0)
    # angle(t, n) = beta
    assert np.allclose(_angle_deg(t, n), beta_deg, atol=1e-6)
    # R(n, theta) R(tau_tp, beta) n, by scipy rotations
    for k in range(len(n)):
        expect = Rotation.from_rotvec(th * n[k]).apply(Rotation.from_rotvec(b * tp[k]).apply(n[k]))
        assert np.allclose(t[k], expect, atol=1e-12)
    if beta_deg > 0:
        # the tilt's direction in the tangent plane makes the angle theta with the feed
        ang = np.degrees(np.arctan2(np.einsum("ij,ij->i", t, tp), np.einsum("ij,ij->i", t, tt)))
        assert np.allclose((ang - theta_deg + 180) % 360 - 180, 0, atol=1e-9)


# ---- raster on the ellipsoid -------------------------------------------------------------
@pytest.fixture(scope="module")
def paper_path():
    return raster(E, PAPER, R)


def test_cl_is_at_distance_R_and_cc_on_the_surface(paper_path):
    tp = paper_path
    d_cl, _, _ = E.surface_signed_distance(tp.cl)
    d_cc, _, n_cc = E.surface_signed_distance(tp.cc)
    assert np.max(np.abs(d_cl - R)) < 1e-9
    assert np.max(np.abs(d_cc)) < 1e-9
    assert np.allclose(tp.normal, n_cc, atol=1e-9)
    assert np.allclose(tp.normal, _implicit_normal(tp.cc), atol=1e-12)
    assert np.all(tp.cc[:, 2] > 0)


def test_axis_lead_angle_and_feed_frame(paper_path):
    tp = paper_path
    assert np.allclose(np.linalg.norm(tp.axis, axis=1), 1.0, atol=1e-15)
    ang = _angle_deg(tp.axis, tp.normal)
    assert np.allclose(ang, 15.0, atol=1e-7)
    # theta = 0: t leans toward the direction of travel, in the plane (feed, n)
    assert np.all(np.einsum("ij,ij->i", tp.axis, tp.feed) > 0)
    tpv = np.cross(tp.normal, tp.feed)
    assert np.allclose(np.einsum("ij,ij->i", tp.axis, tpv), 0, atol=1e-12)
    assert np.allclose(np.einsum("ij,ij->i", tp.feed, tp.normal), 0, atol=1e-12)
    assert np.allclose(np.linalg.norm(tp.feed, axis=1), 1.0)


def _passes(tp):
    return [np.nonzero(tp.pass_index == k)[0] for k in np.unique(tp.pass_index)]


def _arc_x_section(p, q):
    """Arc length along the section y = const of the ellipsoid between points p, q."""
    w = math.sqrt(1 - (p[1] / B) ** 2)
    u0 = math.atan2(p[2] / C, -p[0] / A)
    u1 = math.atan2(q[2] / C, -q[0] / A)
    val, _ = quad(lambda u: w * math.hypot(A * math.sin(u), C * math.cos(u)), min(u0, u1), max(u0, u1),
                  epsabs=1e-13, epsrel=1e-13)
    return val


def test_spacing_is_an_upper_bound_and_passes_are_split_evenly(paper_path):
    tp = paper_path
    for idx in _passes(tp):
        cc = tp.cc[idx]
        arcs = np.array([_arc_x_section(cc[i], cc[i + 1]) for i in range(len(cc) - 1)])
        chords = np.linalg.norm(np.diff(cc, axis=0), axis=1)
        assert np.all(arcs <= PAPER.spacing * (1 + 1e-9))
        assert np.all(chords <= arcs + 1e-12)
        assert np.allclose(arcs, arcs.mean(), rtol=1e-8)
        # and no fewer points would do: one segment less would exceed the spacing
        if len(arcs) > 1:
            assert arcs.sum() / (len(arcs) - 1) > PAPER.spacing


def test_passes_are_planar_stepover_apart_and_zigzag(paper_path):
    tp = paper_path
    levels = []
    for k, idx in enumerate(_passes(tp)):
        y = tp.cc[idx, 1]
        assert np.allclose(y, y[0], atol=1e-12)
        levels.append(y[0])
        travel = np.diff(tp.cc[idx], axis=0)
        sign = 1 if k % 2 == 0 else -1
        assert np.all(travel[:, 0] * sign > 0)                       # x up, then down
        assert np.all(tp.feed[idx, 0] * sign > 0)
        assert np.all(np.einsum("ij,ij->i", travel, tp.feed[idx[:-1]]) > 0)
    # consecutive passes one step-over apart in plan, in order of pass index
    assert np.allclose(np.diff(levels), PAPER.stepover, atol=1e-12)


def test_oneway_feeds_every_pass_the_same_way():
    tp = raster(E, RasterSpec(stepover=2.0, spacing=1.0, lead_deg=10.0, max_surface_tilt_deg=30.0,
                              pattern="oneway"), R)
    for idx in _passes(tp):
        assert np.all(np.diff(tp.cc[idx, 0]) > 0) and np.all(tp.feed[idx, 0] > 0)


def test_region_tilt_respected_ends_on_the_boundary_and_just_outside_excluded(paper_path):
    tp = paper_path
    tilt = _tilt_deg(_implicit_normal(tp.cc))
    assert tilt.max() <= 12.0 + 1e-9
    for idx in _passes(tp):
        for end in (idx[0], idx[-1]):
            p = tp.cc[end]
            assert abs(tilt[end] - 12.0) < 1e-8
            # a point just beyond the end, along the same section, is outside the region
            u = math.atan2(p[2] / C, -p[0] / A)
            direction = 1 if p[0] > 0 else -1
            beyond = E.evaluate(u + direction * 1e-4, p[1])[0]
            assert _tilt_deg(_implicit_normal(beyond)) > 12.0
    # coverage in the cross direction, from a brute-force plan grid of the tilt region
    x, y = np.meshgrid(np.linspace(-A, A, 801), np.linspace(-B, B, 2001))
    z, ok = E.height(x, y)
    inreg = ok & (_tilt_deg(_implicit_normal(np.stack([x, y, z], -1))) <= 12.0)
    ymax = np.abs(y[inreg]).max()
    levels = np.array([tp.cc[idx[0], 1] for idx in _passes(tp)])
    assert levels.max() <= ymax + 0.05 and levels.min() >= -ymax - 0.05
    assert ymax - levels.max() <= PAPER.stepover / 2 + 0.05


def test_region_box_and_feed_y():
    box = [[-10.0, -30.0], [15.0, 20.0]]
    spec = RasterSpec(stepover=0.5, spacing=0.25, lead_deg=15.0, max_surface_tilt_deg=30.0,
                      feed_axis="y", region_box=box)
    tp = raster(E, spec, R)
    assert np.all(tp.cc[:, 0] >= -10 - 1e-12) and np.all(tp.cc[:, 0] <= 15 + 1e-12)
    assert np.all(tp.cc[:, 1] >= -30 - 1e-12) and np.all(tp.cc[:, 1] <= 20 + 1e-12)
    assert _tilt_deg(tp.normal).max() <= 30 + 1e-9
    assert np.max(np.abs(E.surface_signed_distance(tp.cl)[0] - R)) < 1e-9
    for k, idx in enumerate(_passes(tp)):
        assert np.allclose(tp.cc[idx, 0], tp.cc[idx[0], 0])           # sections x = const
        sign = 1 if k % 2 == 0 else -1
        assert np.all(np.diff(tp.cc[idx, 1]) * sign > 0)               # fed along y
        cc = tp.cc[idx]
        # each end is either on the box edge or on the tilt boundary
        for p in (cc[0], cc[-1]):
            on_box = min(abs(p[1] + 30), abs(p[1] - 20)) < 1e-9
            on_tilt = abs(_tilt_deg(_implicit_normal(p)) - 30.0) < 1e-8
            assert on_box or on_tilt
        # spacing along the section x = const (y = -b w cos u, z = c w sin u)
        w = math.sqrt(1 - (cc[0, 0] / A) ** 2)
        u = np.arctan2(cc[:, 2] / C, -cc[:, 1] / B)
        arcs = [quad(lambda s: w * math.hypot(B * math.sin(s), C * math.cos(s)), *sorted((u[i], u[i + 1])))[0]
                for i in range(len(u) - 1)]
        assert max(arcs) <= 0.25 * (1 + 1e-9)


def test_whole_surface_raster_skips_poles_and_is_fast():
    spec = RasterSpec(stepover=1.0, spacing=0.5, lead_deg=15.0)  # no tilt limit: whole upper half
    t0 = time.perf_counter()
    tp = raster(E, spec, R)
    dt = time.perf_counter() - t0
    assert len(tp) > 10_000, (len(tp), dt)  # timing: benchmarks/
    assert np.all(np.isfinite(tp.cl)) and np.all(np.abs(tp.cc[:, 1]) < B)
    assert np.max(np.abs(E.surface_signed_distance(tp.cl)[0] - R)) < 1e-9
    # the ends of each pass are on the rim z = 0
    for idx in _passes(tp):
        assert abs(tp.cc[idx[0], 2]) < 1e-9 and abs(tp.cc[idx[-1], 2]) < 1e-9


def test_empty_region_is_a_clear_error():
    with pytest.raises(ValueError, match="region"):
        raster(E, RasterSpec(stepover=1, spacing=1, region_box=[[100, 100], [110, 110]]), R)
    # read from a case, the error names the case file and the [toolpath] table
    spec = read_raster(_tp_sec({"stepover": 1, "spacing": 1, "region_box": [[100, 100], [110, 110]]}))
    with pytest.raises(InputError) as ei:
        raster(E, spec, R)
    assert str(ei.value).startswith("case.toml: toolpath: the raster region")


class _CubicPlane(Plane):
    """A plane whose section parameter is s = x^(1/3): dS/ds = 3 s² vanishes at s = 0."""

    def section_interval(self, feed_axis, level, max_tilt_rad, region_box):
        iv = super().section_interval(feed_axis, level, max_tilt_rad, region_box)
        return None if iv is None else tuple(np.cbrt(iv))

    def section_eval(self, feed_axis, level, s):
        S, dS, n = super().section_eval(feed_axis, level, np.asarray(s, float) ** 3)
        return S, dS * 3 * np.asarray(s, float)[..., None] ** 2, n


def test_vanishing_tangent_falls_back_to_the_chord_or_fails_clearly():
    surf = _CubicPlane(((0.0, 0.0), (8.0, 2.0)), 1.0)
    tp = raster(surf, RasterSpec(stepover=1.0, spacing=0.5), R)
    assert np.allclose(tp.feed[tp.pass_index == 0], [1, 0, 0])   # incl. s = 0, from the chord
    assert np.allclose(tp.feed[tp.pass_index == 1], [-1, 0, 0])  # reversed pass
    # a pass that is the single point s = 0 has neither tangent nor chord
    single = _CubicPlane(((0.0, 0.0), (8.0, 2.0)), 1.0)
    with pytest.raises(ValueError, match="feed direction"):
        raster(single, RasterSpec(stepover=1.0, spacing=0.5, region_box=[[-1.0, -1.0], [0.0, 3.0]]), R)


# ---- raster on the plane -----------------------------------------------------------------
def test_plane_raster_is_flat_with_exact_stepover():
    pl = Plane(((0.0, 0.0), (20.0, 10.0)), 5.0)
    tp = raster(pl, RasterSpec(stepover=0.8, spacing=0.3, lead_deg=20.0, turn_deg=90.0), R)
    assert np.allclose(tp.cl[:, 2], R) and np.allclose(tp.cc[:, 2], 0)
    levels = np.array([tp.cc[idx[0], 1] for idx in _passes(tp)])
    assert np.allclose(np.diff(levels), 0.8)
    assert len(levels) == math.floor(10 / 0.8) + 1
    assert abs((levels.min() - 0) - (10 - levels.max())) < 1e-12  # centred
    for idx in _passes(tp):
        x = tp.cc[idx, 0]
        assert {round(x.min(), 12), round(x.max(), 12)} == {0.0, 20.0}
        assert np.allclose(np.abs(np.diff(x)), 20 / math.ceil(20 / 0.3))
    # theta = 90: the axis leans sideways (toward tau_tp = n x tau_tt), beta = 20 from +z
    assert np.allclose(tp.axis[:, 2], math.cos(math.radians(20)))
    side = np.cross(tp.normal, tp.feed)
    assert np.allclose(np.einsum("ij,ij->i", tp.axis, side), math.sin(math.radians(20)))


# ---- [toolpath] reading --------------------------------------------------------------------
def _tp_sec(table):
    return CaseDocument("case.toml", {"toolpath": table}).root().table("toolpath")


def test_read_raster_defaults_and_values():
    s = read_raster(_tp_sec({"stepover": 1.0, "spacing": 0.5}))
    assert s == RasterSpec(stepover=1.0, spacing=0.5, lead_deg=0.0, turn_deg=0.0,
                           max_surface_tilt_deg=None, region_box=None, feed_axis="x", pattern="zigzag")
    s = read_raster(_tp_sec({"stepover": 1, "spacing": 0.5, "lead_deg": 15, "turn_deg": 5,
                                       "max_surface_tilt_deg": 12, "region_box": [[-5, -6], [5, 6]],
                                       "feed_axis": "y", "pattern": "oneway"}))
    assert (s.lead_deg, s.turn_deg, s.max_surface_tilt_deg, s.feed_axis, s.pattern) == (15, 5, 12, "y", "oneway")
    assert s.region_box == ((-5.0, -6.0), (5.0, 6.0))


@pytest.mark.parametrize("table, key", [
    ({"spacing": 0.5}, "toolpath.stepover"),
    ({"stepover": 0, "spacing": 0.5}, "toolpath.stepover"),
    ({"stepover": 1, "spacing": -1}, "toolpath.spacing"),
    ({"stepover": 1, "spacing": 0.5, "lead_deg": 90}, "toolpath.lead_deg"),
    ({"stepover": 1, "spacing": 0.5, "lead_deg": -1}, "toolpath.lead_deg"),
    ({"stepover": 1, "spacing": 0.5, "max_surface_tilt_deg": 0}, "toolpath.max_surface_tilt_deg"),
    ({"stepover": 1, "spacing": 0.5, "max_surface_tilt_deg": 91}, "toolpath.max_surface_tilt_deg"),
    ({"stepover": 1, "spacing": 0.5, "region_box": [[5, 0], [0, 5]]}, "toolpath.region_box"),
    ({"stepover": 1, "spacing": 0.5, "feed_axis": "z"}, "toolpath.feed_axis"),
    ({"stepover": 1, "spacing": 0.5, "pattern": "spiral"}, "toolpath.pattern"),
])
def test_raster_spec_errors_name_the_key(table, key):
    with pytest.raises(InputError) as ei:
        read_raster(_tp_sec(table))
    assert str(ei.value).startswith(f"case.toml: {key}:")


# ---- CL files ------------------------------------------------------------------------------
GOOD = ["x,y,z,i,j,k", "0,0,10,0,0,1", "1.5,-2,10,0.6,0,0.8", "2,0,9.5,0,0.6,0.8"]


def _write(tmp_path, lines, name="cl.csv"):
    p = tmp_path / name
    p.write_text("\n".join(lines) + "\n")
    return p


def test_crlf_bom_and_trailing_blank_lines_are_accepted(tmp_path):
    p = tmp_path / "win.csv"
    p.write_bytes(b"\xef\xbb\xbfx,y,z,i,j,k\r\n0,0,10,0,0,1\r\n1e-3,+2, -0 ,0,0.6,0.8\r\n\r\n")
    tp = read_cl_file(p)
    assert tp.cl.tolist() == [[0, 0, 10], [0.001, 2, 0]] and np.allclose(tp.axis[1], [0, 0.6, 0.8])


def test_read_good_file_and_spaces(tmp_path):
    p = _write(tmp_path, [" x , y,z ,i,j, k "] + [" 0, 0 ,10, 0,0,1", *GOOD[2:]])
    tp = read_cl_file(p)
    assert len(tp) == 3 and tp.cc is None and tp.feed is None and tp.normal is None
    assert np.allclose(tp.cl[1], [1.5, -2, 10]) and np.allclose(tp.axis[1], [0.6, 0, 0.8])
    assert tp.source == str(p) and np.all(tp.pass_index == 0)


@pytest.mark.parametrize("lines, line, fragment", [
    ([], 1, "empty file"),
    (["x,y,z,i,j"] + GOOD[1:], 1, "header"),
    (["x,y,z,i,j,k,extra"] + GOOD[1:], 1, "header"),
    (["a,b,c,d,e,f"] + GOOD[1:], 1, "header"),
    (GOOD[:1], 2, "at least one row"),
    (GOOD + ["1,2,3,0,0"], 5, "got 5 fields"),
    (GOOD + ["1,2,3,0,0,1,7"], 5, "got 7 fields"),
    (GOOD[:2] + ["1,2,abc,0,0,1"] + GOOD[2:], 3, "column z"),
    (GOOD[:3] + ["1,2,1_0,0,0,1"], 4, "column z"),
    (GOOD[:3] + ["1,2,1 0,0,0,1"], 4, "column z"),
    (GOOD + ["1,2,3,0,0,1,"], 5, "got 7 fields"),
    (GOOD[:3] + ["1,2,nan,0,0,1"], 4, "finite"),
    (GOOD[:3] + ["1,inf,3,0,0,1"], 4, "finite"),
    (GOOD + ["1,2,3,0,0,0"], 5, "|t| = 0"),
    (GOOD + ["1,2,3,0,0,1.0011"], 5, "unit tool axis"),  # beyond Tolerances.toolpath_axis_mm (issue 13)
    (GOOD + ["1,2,3,0.6,0.6,0.6"], 5, "unit tool axis"),
    (GOOD[:2] + ["", "1,2,3,0,0,2"], 4, "unit tool axis"),   # blank line still counted
])
def test_bad_cl_files_name_file_and_line(tmp_path, lines, line, fragment):
    p = tmp_path / "cl.csv"
    p.write_text("\n".join(lines) + ("\n" if lines else ""))
    with pytest.raises(InputError) as ei:
        read_cl_file(p)
    msg = str(ei.value)
    assert msg.startswith(f"{p}: line {line}: "), msg
    assert fragment in msg, msg


def test_unit_axis_tolerance_is_the_shared_one(tmp_path):
    """Within Tolerances.unit_axis silently; within toolpath_axis_mm normalised and
    counted in the warnings (issue 13: CAM posts print 4 decimals); beyond, the line."""
    ok = _write(tmp_path, GOOD[:1] + ["0,0,0,0,0,1.0000009"])
    tp = read_cl_file(ok)
    assert len(tp) == 1 and tp.warnings == ()
    four = _write(tmp_path, GOOD[:1] + ["0,0,0,0,0,1.0000009", "0,0,0,0.6,0,0.8001", "0,0,0,0,0,1.0009"], "four.csv")
    tp = read_cl_file(four)
    assert np.allclose(np.linalg.norm(tp.axis, axis=1), 1, atol=1e-15, rtol=0)
    assert len(tp.warnings) == 1 and "2 tool axes" in tp.warnings[0] and "line 4" in tp.warnings[0], tp.warnings
    bad = _write(tmp_path, GOOD[:1] + ["0,0,0,0,0,1.0011"], "bad.csv")
    with pytest.raises(InputError, match="line 2"):
        read_cl_file(bad)


def test_missing_file_is_input_error(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        read_cl_file(tmp_path / "nope.csv")


def test_round_trip_is_exact(tmp_path, paper_path):
    p = tmp_path / "rt.csv"
    write_cl_file(p, paper_path)
    back = read_cl_file(p)
    assert np.array_equal(back.cl, paper_path.cl) and np.array_equal(back.axis, paper_path.axis)
    assert p.read_text().splitlines()[0] == "x,y,z,i,j,k"


@pytest.mark.parametrize("n", [2000, 2499, 2999])  # the bad line n + 2: first of the 3rd chunk, inside it, its last
def test_late_error_located_across_chunks(tmp_path, monkeypatch, n):
    """What the million-row test checks (exact round trip; a bad last line named by its
    1-based number), with chunks of 1,000 lines instead of 65,536: the same chunked scan
    crosses chunk boundaries at 1/400 of the work (the million rows: slow suite)."""
    import psk_verify.io.cl as cl_mod

    monkeypatch.setattr(cl_mod, "_CHUNK_LINES", 1000)
    rng = np.random.default_rng(6)
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    tp = Toolpath(cl=rng.uniform(-50, 50, (n, 3)), axis=axis, pass_index=np.zeros(n, int))
    p = tmp_path / "big.csv"
    write_cl_file(p, tp)
    back = read_cl_file(p)
    assert len(back) == n and np.array_equal(back.cl, tp.cl) and np.array_equal(back.axis, tp.axis)
    with open(p, "a") as fh:
        fh.write("1,2,3,0,0,0.5\n")
    with pytest.raises(InputError) as ei:
        read_cl_file(p)
    assert str(ei.value).startswith(f"{p}: line {n + 2}: ")


@pytest.mark.slow  # 52 s on the loaded 2-core machine; the chunk logic: test_late_error_located_across_chunks
def test_million_rows_fast_and_late_error_located(tmp_path):
    n = 1_000_000
    rng = np.random.default_rng(5)
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    tp = Toolpath(cl=rng.uniform(-50, 50, (n, 3)), axis=axis, pass_index=np.zeros(n, int))
    p = tmp_path / "big.csv"
    write_cl_file(p, tp)
    back = read_cl_file(p)
    assert len(back) == n and np.array_equal(back.cl, tp.cl) and np.array_equal(back.axis, tp.axis)
    with open(p, "a") as fh:
        fh.write("1,2,3,0,0,0.5\n")
    with pytest.raises(InputError) as ei:
        read_cl_file(p)
    assert str(ei.value).startswith(f"{p}: line {n + 2}: ")


def test_toolpath_arrays_are_read_only_copies():
    cl = np.zeros((2, 3))
    tp = Toolpath(cl=cl, axis=[[0, 0, 1], [0, 0, 1]], pass_index=[0, 0])
    cl[0, 0] = 5
    assert tp.cl[0, 0] == 0 and len(tp) == 2
    with pytest.raises(ValueError):
        tp.cl[0, 0] = 1
    with pytest.raises(ValueError):
        Toolpath(cl=np.zeros((2, 3)), axis=np.zeros((3, 3)), pass_index=[0, 0])


# ---- property test over random specs ---------------------------------------------------------
from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    stepover=st.floats(0.7, 8.0), spacing=st.floats(0.3, 5.0), lead=st.floats(0, 60), turn=st.floats(-180, 180),
    tilt=st.one_of(st.none(), st.floats(1.0, 90.0)), feed_axis=st.sampled_from(["x", "y"]),
    pattern=st.sampled_from(["zigzag", "oneway"]),
    box=st.one_of(st.none(), st.tuples(st.floats(-30, 20), st.floats(-55, 40), st.floats(0.5, 40), st.floats(0.5, 60))),
)
def test_raster_invariants_hold_for_random_specs(stepover, spacing, lead, turn, tilt, feed_axis, pattern, box):
    region = None if box is None else [[box[0], box[1]], [box[0] + box[2], box[1] + box[3]]]
    spec = RasterSpec(stepover=stepover, spacing=spacing, lead_deg=lead, turn_deg=turn, max_surface_tilt_deg=tilt,
                      region_box=region, feed_axis=feed_axis, pattern=pattern)
    try:
        tp = raster(E, spec, R)
    except ValueError as exc:
        assert "region" in str(exc)
        return
    fi = 0 if feed_axis == "x" else 1
    ci = 1 - fi
    assert np.max(np.abs(E.surface_signed_distance(tp.cl)[0] - R)) < 1e-9
    assert np.max(np.abs(E.surface_signed_distance(tp.cc)[0])) < 1e-9
    assert np.allclose(_angle_deg(tp.axis, tp.normal), lead, atol=1e-6)
    assert np.allclose(np.einsum("ij,ij->i", tp.feed, tp.normal), 0, atol=1e-9)
    if tilt is not None:
        assert _tilt_deg(tp.normal).max() <= tilt + 1e-8
    if region is not None:
        lo, hi = np.array(region)
        assert np.all(tp.cc[:, :2] >= lo - 1e-9) and np.all(tp.cc[:, :2] <= hi + 1e-9)
    levels = []
    for k, idx in enumerate(_passes(tp)):
        cc = tp.cc[idx]
        assert np.allclose(cc[:, ci], cc[0, ci])
        levels.append(cc[0, ci])
        if len(idx) > 1:
            sign = -1 if (pattern == "zigzag" and k % 2 == 1) else 1
            assert np.all(np.diff(cc[:, fi]) * sign > 0)
            assert np.all(np.linalg.norm(np.diff(cc, axis=0), axis=1) <= spacing * (1 + 1e-9))
    gaps = np.diff(levels)
    assert np.all(gaps > 0)
    assert np.allclose(gaps / stepover, np.round(gaps / stepover), atol=1e-9)  # on the stepover lattice


def test_toolpath_per_step_program_fields_are_checked_frozen_copies():
    """feed_mm_min, rapid and source_line (issues 13, 14): optional, one entry per step,
    stored as read-only copies of the stated dtype."""
    import numpy as np
    import pytest as _pytest

    from psk_verify.geometry.toolpath import Toolpath

    cl = np.zeros((3, 3))
    ax = np.tile([0.0, 0.0, 1.0], (3, 1))
    feed = [100.0, np.nan, 200.0]
    tp = Toolpath(cl=cl, axis=ax, pass_index=[0, 0, 0], feed_mm_min=feed, rapid=[1, 0, 0], source_line=[3, 4, 7])
    assert tp.rapid.dtype == np.bool_ and tp.rapid.tolist() == [True, False, False]
    assert tp.source_line.dtype == np.int64 and tp.source_line.tolist() == [3, 4, 7]
    assert np.isnan(tp.feed_mm_min[1]) and not tp.feed_mm_min.flags.writeable
    feed[0] = -1.0
    assert tp.feed_mm_min[0] == 100.0
    plain = Toolpath(cl=cl, axis=ax, pass_index=[0, 0, 0])
    assert plain.feed_mm_min is None and plain.rapid is None and plain.source_line is None
    with _pytest.raises(ValueError, match="source_line has 2 entries"):
        Toolpath(cl=cl, axis=ax, pass_index=[0, 0, 0], source_line=[1, 2])
