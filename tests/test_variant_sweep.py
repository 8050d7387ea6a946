"""``psk-verify sweep`` (issue 16): the variants, the table, the folder, bad input.

The headline check: a sweep of leg diameters across the closest leg-pair distance turns
``leg_leg`` on at exactly the steps where the legs' axes, as segments from B_j to A_j at
the program's poses (program.csv and summary.json only), are closer than the diameter --
the segment distance computed here by a method of its own (the convex quadratic's
interior stationary point and its four clamped edges), not by the library's.
"""
from __future__ import annotations

import csv
import itertools
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from psk_verify.errors import InputError
from psk_verify.io.sweepfile import read_sweep
from psk_verify.sweep.table import reason_kinds

REPO = Path(__file__).resolve().parents[1]
CAP = (REPO / "cases" / "paper-ellipsoid-cap.toml").read_text()
TRAVEL = "travel = [[-300, 300], [-300, 300], [-200, 200]]"
PINNED = "travel = [[-0.5, 0.5], [-0.5, 0.5], [-0.5, 0.5]]"  # only the zero offset: the planner cannot part the legs


def cli(*args, cwd=None):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "psk_verify", *map(str, args)], capture_output=True, text=True, cwd=cwd, env=env,
                          timeout=900)


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def pinned_base(tmp_path: Path) -> Path:
    assert TRAVEL in CAP
    p = tmp_path / "base.toml"
    p.write_text(CAP.replace(TRAVEL, PINNED))
    return p


# ----------------------------------------------------------------------------- the independent leg distance
def minimal_rotation(t: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations taking +z to t about z x t (Rodrigues), written here."""
    z = np.array([0.0, 0.0, 1.0])
    out = np.empty((len(t), 3, 3))
    for n, v in enumerate(t):
        v = v / np.linalg.norm(v)
        k = np.cross(z, v)
        s, c = np.linalg.norm(k), float(z @ v)
        if s < 1e-15:
            out[n] = np.eye(3)
            continue
        k = k / s
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        out[n] = np.eye(3) + s * K + (1 - c) * K @ K
    return out


def segment_distance(p0, p1, q0, q1) -> np.ndarray:
    """min |P(s) - Q(u)| over s, u in [0, 1], for arrays of segments (..., 3): the
    quadratic is convex, so its minimum is the interior stationary point (when inside)
    or the smallest of the four edges' clamped 1D minima."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, b, c = (d1 * d1).sum(-1), (d1 * d2).sum(-1), (d2 * d2).sum(-1)
    rd1, rd2 = (r * d1).sum(-1), (r * d2).sum(-1)

    def f(s, u):
        v = r + s[..., None] * d1 - u[..., None] * d2
        return np.sqrt((v * v).sum(-1))

    cands = [
        f(np.zeros_like(a), np.clip(rd2 / c, 0, 1)),
        f(np.ones_like(a), np.clip((rd2 + b) / c, 0, 1)),
        f(np.clip(-rd1 / a, 0, 1), np.zeros_like(a)),
        f(np.clip((b - rd1) / a, 0, 1), np.ones_like(a)),
    ]
    det = a * c - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (-rd1 * c + b * rd2) / det  # a s - b u = -rd1, b s - c u = -rd2
        u = (a * rd2 - b * rd1) / det
    inside = (det > 1e-9 * a * c) & (s >= 0) & (s <= 1) & (u >= 0) & (u <= 1)
    cands.append(np.where(inside, f(np.where(inside, s, 0), np.where(inside, u, 0)), np.inf))
    return np.min(cands, axis=0)


def leg_axis_distances(folder: Path) -> np.ndarray:
    """(N, 15) axis distances of every leg pair at every step of a run's program.csv,
    from program.csv's CL and tool axis (H0) and summary.json's machine (SPEC 8's recipe)."""
    s = json.loads((folder / "summary.json").read_text())
    m = s["machine"]
    B = np.array(m["base_joints"])
    Ahd = np.array(m["platform_joints"]) + [0.0, 0.0, m["ell"]]
    rows = read_csv(folder / "program.csv")
    cl = np.array([[float(r[k]) for k in "xyz"] for r in rows])
    t = np.array([[float(r[k]) for k in "ijk"] for r in rows])
    A = cl[:, None, :] + np.einsum("nij,kj->nki", minimal_rotation(t), Ahd)  # (N, 6, 3)
    pairs = list(itertools.combinations(range(6), 2))
    j, k = np.array(pairs).T
    Bn = np.broadcast_to(B, A.shape)
    return segment_distance(Bn[:, j], A[:, j], Bn[:, k], A[:, k]), rows


def test_independent_segment_distance_on_known_segments():
    # crossing perpendicular segments 5 apart; parallel overlapping; end to end
    p0, p1 = np.array([[-1.0, 0, 0], [0, 0, 0], [0, 0, 0]]), np.array([[1.0, 0, 0], [10, 0, 0], [1, 0, 0]])
    q0, q1 = np.array([[0, -1.0, 5], [2, 3, 0], [4, 4, 0]]), np.array([[0, 1.0, 5], [8, 3, 0], [5, 4, 0]])
    assert np.allclose(segment_distance(p0, p1, q0, q1), [5.0, 3.0, 5.0])


# ----------------------------------------------------------------------------- leg_leg switches where it should
def test_leg_diameter_sweep_switches_leg_leg_where_the_segment_distance_says(tmp_path):
    base = pinned_base(tmp_path)
    r = cli("run", base, "--checks", "none", "--format", "csv", "--format", "json", "--out", tmp_path / "base-run", "--quiet")
    assert r.returncode == 0, r.stderr
    dist, _ = leg_axis_distances(tmp_path / "base-run")
    per_step = dist.min(axis=1)
    dmin = float(per_step.min())
    assert 95 < dmin < 100  # the cap's closest pair (legs 2-3) is about 98.85 mm apart
    # diameters below, just below, just above, and well above the closest distance; none
    # within 1e-3 mm of any step's distance (program.csv's six decimals cannot tip them)
    diameters = [dmin - 2.0, dmin - 0.002, dmin + 0.002, float(np.quantile(per_step, 0.3))]
    def clear_of_steps(d: float) -> float:  # the nearest 4-decimal value at least 4e-4 from every step's distance
        for k in range(200):
            c = round(d + (k // 2) * 1e-4 * (1 if k % 2 else -1), 4)
            if np.min(np.abs(per_step - c)) >= 4e-4:
                return c
        raise AssertionError(f"no diameter near {d} clear of the steps' distances")

    diameters = [clear_of_steps(d) for d in diameters]
    assert diameters[1] < dmin < diameters[2]
    sweep = tmp_path / "legs.toml"
    sweep.write_text(f'[sweep]\nbase = "base.toml"\nchecks = "none"\nformats = ["json", "csv"]\n'
                     f'[sweep.grid]\n"machine.hexapod.leg_diameter" = [{", ".join(repr(d) for d in diameters)}]\n')
    r = cli("sweep", sweep, "--out", tmp_path / "out")
    assert r.returncode == 1, r.stderr  # some variants fail
    rows = read_csv(tmp_path / "out" / "sweep.csv")
    assert [row["variant"] for row in rows] == ["v000", "v001", "v002", "v003"]
    assert [float(row["machine.hexapod.leg_diameter"]) for row in rows] == diameters
    for row, d in zip(rows, diameters):
        folder = tmp_path / "out" / "variants" / row["variant"]
        dist_v, prog = leg_axis_distances(folder)
        expected = dist_v.min(axis=1) < d  # steps where some pair's axes are closer than the diameter
        got = np.array(["leg_leg:" in p["reasons"] for p in prog])
        assert np.array_equal(got, expected), f"diameter {d}: leg_leg at {np.flatnonzero(got)[:5]}, expected {np.flatnonzero(expected)[:5]}"
        assert int(row["n_leg_leg"]) == int(expected.sum())
        assert float(row["worst_leg_clearance_capsule_mm"]) == pytest.approx(float(dist_v.min()) - d, abs=1e-5)
        assert row["verdict"] == ("fail" if expected.any() else "pass")
        assert int(row["exit_status"]) == (1 if expected.any() else 0)
    counts = [int(row["n_leg_leg"]) for row in rows]
    assert counts[0] == counts[1] == 0 and counts[2] >= 1 and counts[3] > counts[2]
    assert "[4/4]" in r.stderr and "v003[machine.hexapod.leg_diameter=" in r.stderr  # one progress line per variant


# ----------------------------------------------------------------------------- expansion
def test_grid_zip_sample_expand_to_their_product_with_a_latin_hypercube(tmp_path):
    (tmp_path / "base.toml").write_text(CAP)
    (tmp_path / "s.toml").write_text("""
[sweep]
base = "base.toml"
[sweep.grid]
"machine.hexapod.leg_diameter" = [20, 30]
"tool.radius" = [2.0, 2.5, 3.0]
[sweep.zip]
"machine.hexapod.ell" = [150, 160]
"machine.clearance" = [1.0, 0.5]
[sweep.sample]
n = 5
seed = 7
"machine.hexapod.base_cone_deg" = [40, 50]
"machine.hexapod.platform_cone_deg" = [30, 45]
""")
    spec = read_sweep(tmp_path / "s.toml")
    assert spec.keys == ("machine.hexapod.leg_diameter", "tool.radius", "machine.hexapod.ell", "machine.clearance",
                         "machine.hexapod.base_cone_deg", "machine.hexapod.platform_cone_deg")
    assert len(spec.variants) == 2 * 3 * 2 * 5
    assert [v.name for v in spec.variants[:2]] == ["v000", "v001"] and spec.variants[-1].name == "v059"
    vals = [dict(v.values) for v in spec.variants]
    samples = [(x["machine.hexapod.base_cone_deg"], x["machine.hexapod.platform_cone_deg"]) for x in vals[:5]]
    expected = [(d, r, e, c) + s for (d, r), (e, c), s in
                itertools.product(itertools.product([20, 30], [2.0, 2.5, 3.0]), [(150, 1.0), (160, 0.5)], samples)]
    assert [tuple(x.values()) for x in vals] == expected
    # Latin hypercube: each of the n equal strata of each range holds exactly one sample
    for k, (lo, hi) in enumerate([(40, 50), (30, 45)]):
        xs = np.array([s[k] for s in samples])
        assert np.all((xs >= lo) & (xs <= hi))
        assert sorted(np.floor((xs - lo) / (hi - lo) * 5).astype(int)) == [0, 1, 2, 3, 4]
    again = read_sweep(tmp_path / "s.toml")
    assert [v.values for v in again.variants] == [v.values for v in spec.variants]  # the seed fixes the samples
    data = spec.variant_data(spec.variants[7])
    assert data["machine"]["hexapod"]["leg_diameter"] == vals[7]["machine.hexapod.leg_diameter"]
    assert data["case"]["name"] == "paper-ellipsoid-cap-v007" and "expect" not in data
    assert spec.base_data["machine"]["hexapod"]["leg_diameter"] == 30.0  # the base is not changed


def test_reason_kinds_cover_every_family_of_the_reason_table():
    from psk_verify import reasons

    kinds = reason_kinds()
    fam = {reasons.family(c) for c in reasons.KINEMATIC_CODES} | set(reasons.PAIR_FAMILIES) | set(reasons.FAMILY_STAGE) | set(reasons.PART_LEVEL_CODES)
    assert set(kinds) == fam and len(kinds) == len(set(kinds))
    assert kinds[:3] == ("unreachable", "stroke", "base_cone")
    assert reason_kinds({"accuracy"})[-1] == "accuracy"  # a new stage's family gets a column


# ----------------------------------------------------------------------------- bad variants, bad sweeps
def test_a_bad_variant_is_a_row_with_its_error_not_a_crash(tmp_path):
    (tmp_path / "base.toml").write_text(CAP)
    (tmp_path / "s.toml").write_text('[sweep]\nbase = "base.toml"\nchecks = "none"\nformats = ["json"]\n'
                                     '[sweep.grid]\n"machine.hexapod.leg_diameter" = [30, -1]\n')
    r = cli("sweep", tmp_path / "s.toml", "--out", tmp_path / "out")
    assert r.returncode == 1, r.stderr
    rows = read_csv(tmp_path / "out" / "sweep.csv")
    assert rows[0]["verdict"] == "pass" and rows[0]["exit_status"] == "0" and rows[0]["error"] == ""
    bad = rows[1]
    assert bad["verdict"] == "error" and bad["exit_status"] == "2"
    assert "machine.hexapod.leg_diameter" in bad["error"] and "positive" in bad["error"]
    assert bad["n_leg_leg"] == "" and bad["failed_steps"] == ""  # nothing measured
    assert (tmp_path / "out" / "variants" / "v001" / "error.txt").read_text().strip() == bad["error"]
    assert (tmp_path / "out" / "variants" / "v000" / "summary.json").is_file()


@pytest.mark.parametrize("body, where", [
    ('[sweep]\nbase = "base.toml"\n[sweep.grid]\n"machine.hexapod.leg_diamter" = [30]\n', 'sweep.grid."machine.hexapod.leg_diamter"'),
    ('[sweep]\nbase = "base.toml"\n[sweep.zip]\n"tool.radius" = [2, 3]\n"machine.hexapod.ell" = [150]\n', 'sweep.zip."machine.hexapod.ell"'),
    ('[sweep]\nbase = "nosuch.toml"\n[sweep.grid]\n"tool.radius" = [2]\n', "nosuch.toml"),
    ('[sweep]\nbase = "base.toml"\nchecks = "scene,cutt"\n[sweep.grid]\n"tool.radius" = [2]\n', "sweep.checks"),
    ('[sweep]\nbase = "base.toml"\n[sweep.sample]\nn = 3\n"tool.radius" = [3, 2]\n', 'sweep.sample."tool.radius"'),
    ('[sweep]\nbase = "base.toml"\n', "sweep"),
    ('[sweep]\nbase = "base.toml"\n[sweep.sample]\nn = 3\n"tool.radius" = [2, "x"]\n', 'sweep.sample."tool.radius": expected a number at [1]'),
    ('[sweep]\nbase = "base.toml"\nmetric = "nosuch"\n[sweep.grid]\n"tool.radius" = [2]\n', "sweep.metric"),
    ('[sweep]\nbase = "base.toml"\n[sweep.grid]\n"tool.radius.x" = [2]\n', 'sweep.grid."tool.radius.x"'),
])
def test_a_bad_sweep_file_is_one_line_exit_2_and_nothing_written(tmp_path, body, where):
    (tmp_path / "base.toml").write_text(CAP)
    (tmp_path / "s.toml").write_text(body)
    r = cli("sweep", tmp_path / "s.toml", "--out", tmp_path / "out")
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and where in lines[0] and lines[0].startswith("psk-verify: error:"), r.stderr
    assert not (tmp_path / "out").exists()
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no staging left


def test_options_that_do_not_go_together_are_refused(tmp_path):
    (tmp_path / "base.toml").write_text(CAP)
    (tmp_path / "s.toml").write_text('[sweep]\nbase = "base.toml"\n[sweep.grid]\n"tool.radius" = [2]\n')
    for args, where in ((("--workers", "2"), "--workers"), (("--executor", "serial", "--scheduler", "tcp://127.0.0.1:1"), "--scheduler"),
                        (("--dashboard",), "--dashboard"), (("--executor", "dask", "--workers", "0"), "--workers")):
        r = cli("sweep", tmp_path / "s.toml", "--out", tmp_path / "out", *args)
        assert r.returncode == 2 and where in r.stderr and len(r.stderr.strip().splitlines()) == 1, (args, r.stderr)
    assert not (tmp_path / "out").exists()


def test_read_sweep_errors_name_the_sweep_file(tmp_path):
    (tmp_path / "base.toml").write_text(CAP)
    (tmp_path / "s.toml").write_text('[sweep]\nbase = "base.toml"\n[sweep.grid]\n"machine.hexapod" = [1]\n')
    (tmp_path / "t.toml").write_text('[sweep]\nbase = "base.toml"\n[sweep.grid]\n"tool.radius" = []\n')
    spec = read_sweep(tmp_path / "s.toml")
    with pytest.raises(InputError, match=r"machine.hexapod is a table in the base case"):
        spec.variant_data(spec.variants[0])
    with pytest.raises(InputError, match=r't.toml: sweep.grid."tool.radius": expected a non-empty array'):
        read_sweep(tmp_path / "t.toml")


# ----------------------------------------------------------------------------- the table's files and the page
def test_parquet_csv_and_page_hold_the_same_rows(tmp_path):
    import pyarrow.parquet as pq
    from html.parser import HTMLParser

    (tmp_path / "base.toml").write_text(CAP)
    (tmp_path / "s.toml").write_text('[sweep]\nbase = "base.toml"\nchecks = "none"\nformats = ["csv"]\nmetric = "worst_stroke_margin_mm"\n'
                                     '[sweep.grid]\n"machine.hexapod.ell" = [150, 155, 160]\n'
                                     '"machine.hexapod.stroke" = [[250.0, 950.0], [250.0, 900.0]]\n')
    r = cli("sweep", tmp_path / "s.toml", "--out", tmp_path / "out", "--quiet")
    assert r.returncode == 0, r.stderr
    assert r.stdout == "" and r.stderr == ""
    rows = read_csv(tmp_path / "out" / "sweep.csv")
    assert len(rows) == 6 and rows[1]["machine.hexapod.stroke"] == "[250.0,900.0]"
    t = pq.read_table(tmp_path / "out" / "sweep.parquet").to_pylist()
    assert [list(x) for x in t] == [list(x) for x in rows]  # same columns, same order
    for a, b in zip(rows, t):
        for c, v in a.items():
            w = b[c]
            if v == "":
                assert w is None or (c == "error" and w == ""), c
            elif isinstance(w, bool):
                assert v == ("true" if w else "false")
            elif isinstance(w, (int, float)):
                assert float(v) == w, c
            else:
                assert v == w, c
    assert t[0]["n_stroke"] == 0 and isinstance(t[0]["exit_status"], int) and isinstance(t[0]["machine.hexapod.ell"], int)
    # the page: self-contained, one point per variant per key, at the table's values
    page = (tmp_path / "out" / "sweep.html").read_text()
    assert "http://" not in page and "https://" not in page and "<script" not in page and "Content-Security-Policy" in page

    class Points(HTMLParser):
        def __init__(self):
            super().__init__()
            self.pts = []

        def handle_starttag(self, tag, attrs):
            if tag == "circle":
                self.pts.append(dict(attrs))

    p = Points()
    p.feed(page)
    assert len(p.pts) == 2 * 6
    by_variant = {row["variant"]: row for row in rows}
    for pt in p.pts:
        row = by_variant[pt["data-variant"]]
        assert float(pt["data-y"]) == pytest.approx(float(row["worst_stroke_margin_mm"]), rel=1e-5)
    # a longer ell with the same stroke pushes the legs toward their limits: margins differ per variant
    assert len({row["worst_stroke_margin_mm"] for row in rows}) == 6


def test_out_folder_rules_hold_for_a_sweep(tmp_path):
    (tmp_path / "base.toml").write_text(CAP)
    (tmp_path / "s.toml").write_text('[sweep]\nbase = "base.toml"\nchecks = "none"\nformats = ["json"]\n[sweep.grid]\n"tool.radius" = [2.5]\n')
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    r = cli("sweep", tmp_path / "s.toml", "--out", out)
    assert r.returncode == 2 and "holds no psk_verify result" in r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["mine.txt"]
    r = cli("sweep", tmp_path / "s.toml", "--out", tmp_path / "out2")
    assert r.returncode == 0, r.stderr
    first = (tmp_path / "out2" / "sweep.csv").read_text()
    r = cli("sweep", tmp_path / "s.toml", "--out", tmp_path / "out2")  # a sweep's folder is replaced whole
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "out2").iterdir()) == [".psk_verify", "sweep.csv", "sweep.html", "sweep.parquet", "variants"]
    assert first.splitlines()[0] == (tmp_path / "out2" / "sweep.csv").read_text().splitlines()[0]
    assert oct((tmp_path / "out2" / "variants").stat().st_mode & 0o777) == oct(0o777 & ~_umask())


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def test_an_interrupted_sweep_leaves_nothing(tmp_path):
    import signal

    (tmp_path / "base.toml").write_text(CAP)
    (tmp_path / "s.toml").write_text('[sweep]\nbase = "base.toml"\nchecks = "none"\nformats = ["csv"]\n'
                                     '[sweep.grid]\n"machine.hexapod.leg_diameter" = [20, 21, 22, 23, 24, 25, 26, 27]\n')
    env = dict(os.environ, PYTHONPATH=str(REPO))
    p = subprocess.Popen([sys.executable, "-m", "psk_verify", "sweep", str(tmp_path / "s.toml"), "--out", str(tmp_path / "new" / "out")],
                         stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env)
    first = p.stderr.readline()
    assert "[1/8]" in first, first
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=300)
    assert p.returncode == 130, (first, err)
    assert "interrupted" in err
    assert sorted(x.name for x in tmp_path.iterdir()) == ["base.toml", "s.toml"]  # no DIR, no staging folder, no parent made for them


def test_unknown_sweep_keys_are_warned_about(tmp_path):
    (tmp_path / "base.toml").write_text(CAP)
    (tmp_path / "s.toml").write_text('[sweep]\nbase = "base.toml"\nchecks = "none"\nformats = ["csv"]\nformat = "csv"\n'
                                     '[sweep.grid]\n"tool.radius" = [2.5]\n')
    r = cli("sweep", tmp_path / "s.toml", "--out", tmp_path / "out", "--quiet")
    assert r.returncode == 0, r.stderr
    assert r.stderr.strip() == f"psk-verify: warning: {tmp_path / 's.toml'}: unknown key sweep.format (ignored)"
