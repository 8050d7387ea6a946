"""The workspace map (issue 15): largest feasible tilt per point and azimuth, with and without
the table, checked against exhaustive evaluation with the reference constraint chain."""
from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from psk_verify.cli import main
from psk_verify.kinematics.constraints import evaluate_legs, travel_margin
from psk_verify.kinematics.hexapod import inverse_kinematics
from psk_verify.kinematics.table import Table
from psk_verify.kinematics.workspace import footprint_grid, max_tilt, max_tilt_with_table
from psk_verify.reasons import family
from psk_verify.tolerances import DEFAULT_TOLERANCES as TOL

ROOT = Path(__file__).resolve().parents[1]
CAP = ROOT / "cases" / "paper-ellipsoid-cap.toml"


def _axes(theta, phi):
    theta = np.asarray(theta, float)
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1)


def _reference_ok(machine, cl, axes):
    """Sigma-lambda by the reference chain: IK, then evaluate_legs (the plain form), (M,) bool,
    and each pose's failing codes."""
    cl = np.broadcast_to(np.asarray(cl, float), axes.shape)
    poses = inverse_kinematics(machine, cl, axes, TOL)
    lc = evaluate_legs(machine, poses.platform2machine, poses.legs, TOL)
    codes = []
    for i in range(len(axes)):
        c = [f"stroke:{j + 1}" for j in np.flatnonzero(lc.stroke_margin[i] < 0)]
        c += [f"base_cone:{j + 1}" for j in np.flatnonzero(lc.base_cone_margin[i] < 0)]
        c += [f"platform_cone:{j + 1}" for j in np.flatnonzero(lc.platform_cone_margin[i] < 0)]
        from psk_verify.vocabulary import LEG_PAIRS

        c += [f"leg_leg:{LEG_PAIRS[p][0] + 1}-{LEG_PAIRS[p][1] + 1}" for p in np.flatnonzero(lc.capsule_clearance[i] <= 0)]
        codes.append(c)
    return lc.hexapod_ok() & poses.reachable, codes


def test_platform_cone_binds_at_32_to_34_deg_at_cl0_for_every_azimuth(machine):
    """Hand value (issue 15; SPEC sec. 4's "38 deg fails at CL0"): at CL0 the platform cones
    bind at about 32-33 deg whatever the azimuth."""
    az = np.radians(np.arange(0.0, 360.0, 10.0))
    r = max_tilt(machine, np.repeat(machine.cl0[None], len(az), 0), az, TOL)
    deg = np.degrees(r.max_tilt)
    assert np.all((deg > 32.0) & (deg < 34.0)), deg
    assert {family(b) for b in r.binding} == {"platform_cone"}


@pytest.mark.parametrize("where", ["cl0", "low", "side"])
def test_max_tilt_matches_a_dense_scan_of_the_reference_chain(machine, rng, where):
    """Exhaustive check: a 0.01 deg scan from 0 with IK + evaluate_legs. Every dense sample up to
    the reported value passes, the first dense failure lies within scan resolution above it, and
    the reported binding code fails just above the reported value."""
    shift = {"cl0": [0, 0, 0], "low": [0, 0, -250.0], "side": [120.0, -80.0, -120.0]}[where]
    cl = machine.cl0 + np.array(shift)
    az = rng.uniform(0, 2 * np.pi, 6)
    r = max_tilt(machine, np.repeat(cl[None], len(az), 0), az, TOL)
    dense = np.radians(np.arange(0.0, 90.0, 0.01))
    for k, phi in enumerate(az):
        ok, codes = _reference_ok(machine, cl, _axes(dense, phi))
        val = r.max_tilt[k]
        bad = np.flatnonzero(~ok)
        assert len(bad), "every tilt up to 90 deg feasible: not this machine"
        first = dense[bad[0]]
        if bad[0] == 0:
            assert np.isnan(val)
            continue
        assert np.all(ok[dense <= val]), (where, math.degrees(val))
        assert first - math.radians(0.01) - 1e-12 <= val < first + 1e-12, (math.degrees(val), math.degrees(first))
        ok_hi, codes_hi = _reference_ok(machine, cl, _axes(np.array([val + r.refine]), phi))
        assert not ok_hi[0] and r.binding[k] in codes_hi[0], (r.binding[k], codes_hi[0])


def test_vertical_failing_is_empty_not_zero(machine):
    """A point out of reach (2 m below CL0): even theta = 0 fails, max tilt NaN, binding stroke."""
    r = max_tilt(machine, (machine.cl0 + [0, 0, -2000.0])[None], np.zeros(1), TOL)
    assert np.isnan(r.max_tilt[0]) and family(r.binding[0]) == "stroke"


def test_max_tilt_with_table_against_brute_force_over_the_lattice(machine):
    """With the table's help on a coarse lattice (50 mm), checked by brute force over every
    lattice point with the reference chain: some offset works at tilts up to the reported value
    (sampled every 2 deg and just below it), none works just above the refined bracket."""
    table = Table(travel=np.array([[-300.0, 300.0], [-300.0, 300.0], [-200.0, 200.0]]), increment=np.array([50.0, 50.0, 50.0]))
    g = [np.arange(lo + 50.0, hi, 50.0) for lo, hi in table.travel]
    lattice = np.stack(np.meshgrid(*g, indexing="ij"), axis=-1).reshape(-1, 3)
    assert (travel_margin(lattice, table.travel) > 0).all()
    az = np.radians([0.0, 100.0])
    cl = np.repeat(machine.cl0[None], 2, 0)
    r = max_tilt_with_table(machine, table, cl, az, TOL, scan_step=math.radians(1.0), refine=math.radians(0.05))
    alone = max_tilt(machine, cl, az, TOL)
    for k, phi in enumerate(az):
        val = r.max_tilt[k]
        assert val > alone.max_tilt[k] + math.radians(10)  # the table helps a lot here (SPEC sec. 4: 55-66 deg)

        def some_offset(theta):
            ok, _ = _reference_ok(machine, cl[k] + lattice, np.repeat(_axes(np.array([theta]), phi), len(lattice), 0))
            return ok.any()

        for theta in list(np.arange(0.0, val, math.radians(2.0))) + [val]:
            assert some_offset(theta), math.degrees(theta)
        assert not some_offset(val + r.refine + 1e-9), math.degrees(val)


def test_footprint_grid_points_are_ball_centres_on_the_ellipsoid():
    from psk_verify.geometry.surface import Ellipsoid

    s = Ellipsoid(semi_axes=(25.0, 50.0, 20.0))
    cl, cc = footprint_grid(s, 2.5, 5)
    assert len(cl) == 21  # cell centres (+-0.8, +-0.4, 0) of the semi-axes inside the ellipse, by hand
    assert np.allclose((cc / [25.0, 50.0, 20.0]) ** 2 @ np.ones(3), 1.0)
    # brute force: distance from CL to a dense sampling of the ellipsoid is R
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 720), np.linspace(0, np.pi / 2, 360))
    pts = np.stack([25 * np.cos(u) * np.sin(v), 50 * np.sin(u) * np.sin(v), 20 * np.cos(v)], -1).reshape(-1, 3)
    d = np.array([np.linalg.norm(pts - p, axis=1).min() for p in cl])
    assert np.allclose(d, 2.5, atol=0.05)


def test_cli_workspace_writes_the_columns_and_a_self_contained_page(tmp_path, capsys):
    out = tmp_path / "ws"
    code = main(["workspace", str(CAP), "--out", str(out), "--grid", "2", "--azimuths", "3", "--no-table", "--quiet"])
    assert code == 0
    rows = list(csv.reader((out / "workspace.csv").open()))
    assert rows[0] == ["x", "y", "z", "azimuth_deg", "max_tilt_deg", "binding", "max_tilt_with_table_deg"]
    assert len(rows) == 1 + 4 * 3  # a 2 x 2 grid: the four cell centres (+-a/2, +-b/2) are on the ellipse's inside
    assert [r[3] for r in rows[1:4]] == ["0.000000", "120.000000", "240.000000"]
    assert all(r[6] == "" for r in rows[1:])
    page = (out / "workspace.html").read_text()
    assert "Content-Security-Policy" in page and "<script" not in page and "src=" not in page and "http://" not in page.replace('xmlns="http://www.w3.org/2000/svg"', "")


@pytest.mark.parametrize("args,key", [(["--grid", "0"], "--grid"), (["--azimuths", "x"], "--azimuths")])
def test_cli_workspace_bad_options_are_exit_2(tmp_path, capsys, args, key):
    with pytest.raises(SystemExit) as exc:  # argparse's usage errors exit through the parser
        main(["workspace", str(CAP), "--out", str(tmp_path / "ws")] + args)
    code = exc.value.code
    _, err = capsys.readouterr()
    assert code == 2 and len(err.strip().splitlines()) == 1 and key in err
    assert not (tmp_path / "ws").exists()


def test_cli_workspace_bad_case_is_exit_2_naming_file_and_key(tmp_path, capsys):
    p = tmp_path / "case.toml"
    p.write_text(CAP.read_text().replace("radius = 2.5", 'radius = "big"', 1))
    code = main(["workspace", str(p), "--out", str(tmp_path / "ws")])
    _, err = capsys.readouterr()
    assert code == 2 and len(err.strip().splitlines()) == 1 and str(p) in err and "tool.radius" in err, err
    assert not (tmp_path / "ws").exists()


def test_non_monotone_ray_reports_the_first_boundary_not_a_later_one():
    """A short-stroke machine (d_min 560 mm) where a ray fails (stroke) and passes again at a
    larger tilt, as the dense reference scan shows: the map reports the first boundary, and a
    plain bisection on [0, 90 deg] (what the scan replaces) would have claimed failing tilts."""
    from .helpers.machines import paper_machine

    m = paper_machine(stroke=(560.0, 950.0))
    cl = np.array([279.8, -16.7, 336.3])  # found by a random search for such a ray
    phi = 3.1393
    dense = np.radians(np.arange(0.0, 90.0, 0.01))
    ok, _ = _reference_ok(m, cl, _axes(dense, phi))
    first = np.argmin(ok)
    assert ok[0] and not ok[first] and ok[first:].any(), "premise: pass, fail, pass again along the ray"
    r = max_tilt(m, cl[None], np.array([phi]), TOL)
    assert np.all(ok[dense <= r.max_tilt[0]]) and dense[first] - math.radians(0.01) <= r.max_tilt[0] < dense[first]
    lo, hi = 0.0, math.radians(90.0)  # the rejected design: bisection on pass/fail
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        p, _ = _reference_ok(m, cl, _axes(np.array([mid]), phi))
        lo, hi = (mid, hi) if p[0] else (lo, mid)
    assert lo > dense[first] + math.radians(1.0)  # it lands on a later boundary, past failing tilts
