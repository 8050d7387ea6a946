"""The report's data model and the page's text: thinning, meshes, failures, escaping, gold."""
from __future__ import annotations

import csv
import dataclasses
import html.parser
import json
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest
import trimesh

from psk_verify.report.html import json_for_script, render_report, write_report
from psk_verify.report.records import CHART_DECIMALS, MESH_FACES
from psk_verify.report.meshes import decimate_mesh
from psk_verify.report.charts import m4_indices
from psk_verify.report.model import report_model

from .helpers.report_cases import cap_result, paper_subset_result
from .helpers.report_standins import SCENE_PAIRS, scene_exporter, with_cut, with_scene

GOLD = Path(__file__).parent / "gold" / "report_model_paper_subset.json"


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    return paper_subset_result(str(tmp_path_factory.mktemp("paper")))


# ----------------------------------------------------------------------------- thinning
def _m4_brute(y, columns):
    n = len(y)
    keep = set()
    for c in range(columns):
        a, b = c * n // columns, (c + 1) * n // columns
        seg = y[a:b]
        keep |= {a, b - 1}
        fin = np.isfinite(seg)
        if fin.any():
            vals = np.where(fin, seg, np.inf)
            keep.add(a + int(np.argmin(vals)))
            vals = np.where(fin, seg, -np.inf)
            keep.add(a + int(np.argmax(vals)))
    return keep


@pytest.mark.parametrize("n, columns", [(10_000, 1200), (4_801, 1200), (997, 50), (12_345, 777)])
def test_m4_keeps_each_columns_first_last_min_max(n, columns):
    rng = np.random.default_rng(n)
    y = np.cumsum(rng.normal(size=n))
    y[rng.choice(n, 20, replace=False)] = np.nan
    idx = m4_indices(y, columns)
    assert np.all(np.diff(idx) > 0)
    assert _m4_brute(y, columns) <= set(idx.tolist())
    assert len(idx) <= 4 * columns + 2 * int(np.isnan(y).sum()) * 2
    # drawn as columns, the thinned series has the same extremes in every column
    assert np.nanmax(y[idx]) == np.nanmax(y) and np.nanmin(y[idx]) == np.nanmin(y)


def test_m4_short_series_is_kept_whole():
    assert m4_indices(np.arange(100.0), 50).tolist() == list(range(100))


# ----------------------------------------------------------------------------- meshes
def test_decimation_keeps_budget_and_shape():
    sphere = trimesh.creation.icosphere(subdivisions=5, radius=10.0)  # 20480 faces
    v, f = decimate_mesh(sphere.vertices, sphere.faces, 2000)
    assert 500 < len(f) <= 2000
    assert f.min() >= 0 and f.max() < len(v)
    r = np.linalg.norm(v, axis=1)
    # cluster means of points on the sphere: inside it, within one cell of it
    cell = math.sqrt(4 * math.pi * 100 / 1000)
    assert r.max() <= 10.0 + 1e-9 and r.min() > 10.0 - cell
    v2, f2 = decimate_mesh(sphere.vertices, sphere.faces, 2000)
    assert np.array_equal(v, v2) and np.array_equal(f, f2)


def test_small_mesh_is_not_touched():
    box = trimesh.creation.box()
    v, f = decimate_mesh(box.vertices, box.faces, 100)
    assert np.array_equal(v, box.vertices) and np.array_equal(f, box.faces)


# ----------------------------------------------------------------------------- the model
def test_model_is_json_deterministic_and_nan_free(paper):
    a = report_model(paper)
    b = report_model(paper)
    sa = json.dumps(a, allow_nan=False, sort_keys=True)
    assert sa == json.dumps(b, allow_nan=False, sort_keys=True)


def test_failures_are_every_failing_step_with_reasons(paper):
    m = report_model(paper)
    ok = np.asarray(paper.ok)
    rows = m["failures"]["rows"]
    assert [r["step"] for r in rows] == np.flatnonzero(~ok).tolist()
    assert m["failed_steps"] == int((~ok).sum()) == m["failures"]["count"] > 0
    for r in rows:
        assert r["reasons"] == paper.reasons.step(r["step"])
        for d in r["details"]:
            code = d["code"]
            if code.startswith("platform_cone:"):
                j = int(code.split(":")[1]) - 1
                assert d["value"] == pytest.approx(math.degrees(paper.legs.platform_cone_margin[r["step"], j]), abs=1e-6)
                assert d["value"] < 0
            if code.startswith("stroke:"):
                j = int(code.split(":")[1]) - 1
                assert d["value"] == pytest.approx(paper.legs.stroke_margin[r["step"], j], abs=1e-6)
                assert "leg%d" % (j + 1) in r["bodies"]


def test_charts_match_the_result(paper):
    m = report_model(paper)
    charts = {c["id"]: c for c in m["charts"]}
    assert set(charts) == {"legs", "base_cone", "platform_cone", "table", "clearance", "eq34"}
    legs = charts["legs"]
    reach = np.asarray(paper.poses.reachable)
    for j, tr in enumerate(legs["traces"]):
        x = np.asarray(tr["x"])
        y = np.array([np.nan if v is None else v for v in tr["y"]])
        want = np.where(reach, paper.legs.lengths[:, j], np.nan)[x]
        np.testing.assert_allclose(y, want, atol=0.5 * 10**-CHART_DECIMALS)
    assert [l["y"] for l in legs["limits"]] == list(paper.case.machine.stroke)
    # disagreement counts: eq 34's literal verdict against the capsule verdict, by hand
    D = paper.case.machine.leg_diameter
    for c, d in enumerate(charts["eq34"]["disagreements"]):
        col = [(0, 1), (2, 3), (4, 5)][c]
        pair_col = [(j, k) for j in range(6) for k in range(j + 1, 6)].index(col)
        eq_ok = paper.legs.eq34_signed[:, c] > D
        true_ok = paper.legs.capsule_clearance[:, pair_col] > 0
        assert d["disagree_steps"] == int((reach & (eq_ok != true_ok)).sum())


def test_long_case_is_thinned_but_keeps_extremes(paper):
    """A 12k-step result built by repeating the paper subset: charts thinned, failures whole."""
    reps = 160
    r = paper
    tile = lambda a: np.concatenate([np.asarray(a)] * reps)  # noqa: E731
    per_step = lambda obj: [f.name for f in dataclasses.fields(obj) if np.ndim(getattr(obj, f.name)) >= 1]  # noqa: E731 (not .machine)
    legs = dataclasses.replace(r.legs, **{f: tile(getattr(r.legs, f)) for f in per_step(r.legs)})
    poses = dataclasses.replace(r.poses, **{f: tile(getattr(r.poses, f)) for f in per_step(r.poses)})
    plan = dataclasses.replace(r.plan, offsets=tile(r.plan.offsets), case=tile(r.plan.case), orientation=tile(r.plan.orientation))
    reasons = dataclasses.replace(r.reasons, flags=tile(r.reasons.flags))
    big = dataclasses.replace(
        r, legs=legs, poses=poses, plan=plan, reasons=reasons, cl_machine=tile(r.cl_machine), axis=tile(r.axis), travel=tile(r.travel),
        rcond=tile(r.rcond), program_lengths=tile(r.program_lengths), fk_position_error=tile(r.fk_position_error), fk_angle_error=tile(r.fk_angle_error), fk_pose_error=tile(r.fk_pose_error),
        fk=dataclasses.replace(r.fk, **{f.name: tile(getattr(r.fk, f.name)) for f in dataclasses.fields(r.fk) if np.ndim(getattr(r.fk, f.name)) >= 1}),
    )
    n = big.steps
    assert n > 12_000
    m = report_model(big)
    assert m["thinning"]["thinned"]
    assert m["failures"]["count"] == int((~np.asarray(big.ok)).sum())
    legs_chart = next(c for c in m["charts"] if c["id"] == "legs")
    for j, tr in enumerate(legs_chart["traces"]):
        assert len(tr["x"]) < n / 2
        full = np.where(np.asarray(big.poses.reachable), big.legs.lengths[:, j], np.nan)
        ys = [v for v in tr["y"] if v is not None]
        assert max(ys) == pytest.approx(np.nanmax(full), abs=1e-3) and min(ys) == pytest.approx(np.nanmin(full), abs=1e-3)
    assert len(m["steps"]["cl"]) == n  # the 3D view can show any step


# ----------------------------------------------------------------------------- scene, cut stand-ins
def test_scene_section_and_meshes(paper):
    r = with_scene(paper, collide_steps=(3, 4))
    m = report_model(r, scene_exporter=scene_exporter(r))
    assert m["scene"]["pairs"] == list(SCENE_PAIRS)
    # the scene's timing varies between runs: it is left out, so pages are byte-identical
    assert m["scene"]["summary"] == {"collision_steps": 2, "checked_pairs": len(SCENE_PAIRS)}
    assert render_report(m) == render_report(report_model(r, scene_exporter=scene_exporter(r)))
    mc = np.asarray(r.scene.min_clearance)
    assert m["scene"]["min_clearance"]["value"] == pytest.approx(mc.min())
    assert m["scene"]["min_clearance"]["step"] == int(np.argmin(mc))
    rows = {x["step"]: x for x in m["failures"]["rows"]}
    for s in (3, 4):
        assert "collision:spindle-part" in rows[s]["reasons"]
        assert {"spindle", "part"} <= set(rows[s]["bodies"])
        d = next(d for d in rows[s]["details"] if d["code"] == "collision:spindle-part")
        assert d["value"] == pytest.approx(-1.25)
    clearance = next(c for c in m["charts"] if c["id"] == "clearance")
    tr = clearance["traces"][0]
    names = [clearance["pair_names"][k] for k in tr["pair"]]
    assert names == [r.scene.min_pair[i] for i in tr["x"]]
    # the worst step is a colliding (failing) step with the smallest margin; its bodies are exported
    w = m["view"]["worst_step"]
    assert not r.ok[w]
    bodies = {b["name"]: b for b in m["view"]["scene"]["bodies"]}
    assert bodies["spindle_0"]["group"] == "platform" and bodies["part_0"]["group"] == "table" and bodies["leg3_0"]["group"] == "legs"
    assert bodies["base_0"]["group"] == "fixed"
    sp = scene_exporter(r)(w).geometry["spindle"]
    got = np.stack([bodies["spindle_0"]["x"], bodies["spindle_0"]["y"], bodies["spindle_0"]["z"]], 1)
    np.testing.assert_allclose(np.sort(got, axis=0), np.sort(np.asarray(sp.vertices), axis=0), atol=1e-3)
    assert all(b["faces"] <= MESH_FACES for b in bodies.values())


def test_cut_section_deviation_and_marks(paper):
    r, delta = with_cut(paper, n_gouge=7, n_excess=11, gouge_steps=(5,))
    m = report_model(r)
    cut = m["cut"]
    assert [x["method"] for x in cut["methods"]] == ["manifold", "zmap"]
    assert cut["numbers"]["max_gouge_mm"] == 0.11 and cut["methods"][1]["max_excess_mm"] == 0.69
    # the machined patch is the design surface moved by delta along its normal: deviation = delta
    assert cut["mesh"]["faces"] == cut["mesh"]["faces_in"]  # under the budget: vertices not moved
    np.testing.assert_allclose(cut["mesh"]["deviation"], delta, atol=2e-3)
    assert cut["marks"]["gouge"]["count"] == 7 and cut["marks"]["excess"]["count"] == 11
    assert all(v < -r.case.tolerances.gouge_mm for v in cut["marks"]["gouge"]["deviation"])
    rows = {x["step"]: x for x in m["failures"]["rows"]}
    assert "gouge" in rows[5]["reasons"]
    assert next(d for d in rows[5]["details"] if d["code"] == "gouge")["value"] == pytest.approx(0.04)
    assert m["verdict"] == "fail" and m["failures"]["part_level"] == {"excess": 1}


def test_verdict_names_the_checks_that_did_not_run():
    """The banner names what a verdict does not cover; only with every check run does the
    page say that every step is feasible and safe."""
    base = cap_result()
    assert base.checks_run == ("kinematics",)
    both = with_scene(base, collide_steps=())
    both, _ = with_cut(both, n_gouge=0, n_excess=0, gouge_steps=())
    for r, scope in ((base, "kinematics only; scene and cut not run"), (with_scene(base, collide_steps=()), "cut not run"),
                     (with_cut(base, n_gouge=0, n_excess=0, gouge_steps=())[0], "scene not run"), (both, "")):
        m = report_model(r)
        assert m["verdict_scope"] == scope and m["summary"]["checks_run"] == list(r.checks_run)
        page = render_report(m)
        assert ('id="verdict-scope"' in page) == bool(scope)
        if scope:
            assert f'id="verdict-scope">{scope}<' in page
        header = page.split('<header id="verdict"')[1].split(">")[0]
        assert ("partial" in header) == bool(scope)
        assert m["failures"]["count"] == 0
        assert ("Every step is feasible and safe." in page) == (scope == "")


def test_without_scene_and_cut_the_page_says_so(paper):
    m = report_model(paper)
    assert m["scene"] is None and m["cut"] is None and m["view"]["scene"] is None
    ran = {c["check"].split(" (")[0]: c["ran"] for c in m["checked"]}
    assert ran["collision scene"] is False and ran["cut simulation"] is False
    page = render_report(m)
    assert "The cut simulation did not run" in page and "(did not run)" in page


# ----------------------------------------------------------------------------- the page's text
class _Scan(html.parser.HTMLParser):
    """Every element with a resource attribute, every script's text, every style's text."""

    RESOURCE_ATTRS = {"src", "href", "srcset", "action", "formaction", "poster", "data", "background", "xlink:href", "manifest", "icon", "ping"}

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.resources: list[tuple[str, str, str]] = []
        self.scripts: list[tuple[dict, str]] = []
        self.styles: list[str] = []
        self.inline_styles: list[str] = []
        self.tags: list[str] = []
        self._in: tuple[str, dict] | None = None
        self._text: list[str] = []
        self.body_text: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append(tag)
        for k, v in attrs:
            if k in self.RESOURCE_ATTRS:
                self.resources.append((tag, k, v or ""))
            if k == "style":
                self.inline_styles.append(v or "")
        if tag in ("script", "style"):
            self._in = (tag, a)
            self._text = []

    def handle_endtag(self, tag):
        if self._in and tag == self._in[0]:
            text = "".join(self._text)
            if tag == "script":
                self.scripts.append((self._in[1], text))
            else:
                self.styles.append(text)
            self._in = None

    def handle_data(self, data):
        if self._in:
            self._text.append(data)
        else:
            self.body_text.append(data)


def offpage_references(page: str) -> list[str]:
    """Every reference that would make a browser load something from outside the page:
    resource attributes that are not ``#fragment`` / ``data:`` / ``blob:``, ``<script src>``,
    ``<link>``, ``<base>``, ``<iframe>`` and CSS ``url(...)`` / ``@import`` not to data:."""
    scan = _Scan()
    scan.feed(page)
    bad = []
    for tag, attr, v in scan.resources:
        if not (v.startswith("#") or v.startswith("data:") or v.startswith("blob:")):
            bad.append(f"<{tag} {attr}={v!r}>")
    for tag in ("link", "base", "iframe", "embed", "object", "img", "audio", "video", "source"):
        if tag in scan.tags:
            bad.append(f"<{tag}>")
    for attrs, _ in scan.scripts:
        if "src" in attrs:
            bad.append(f"<script src={attrs['src']!r}>")
    for css in scan.styles + scan.inline_styles:
        for u in re.findall(r"url\(\s*['\"]?([^'\")]*)", css):
            if not u.startswith(("data:", "#")):
                bad.append(f"css url({u})")
        if "@import" in css:
            bad.append("css @import")
    return bad


def test_no_offpage_reference_in_the_page(paper):
    page = render_report(report_model(paper))
    assert offpage_references(page) == []
    # and the checker itself catches each kind
    probe = '<img src="http://x/y.png"><link rel=stylesheet href="https://x/s.css"><script src="//x/a.js"></script><style>a{background:url(http://x/b.png)}</style><a href="https://x">x</a>'
    assert len(offpage_references(probe)) >= 5
    # outside the inlined plotly bundle, no http(s) URL appears at all
    plotly_start = page.index("<script>\n", page.index('id="report-data"'))
    plotly_end = page.index("</script>", plotly_start)
    rest = page[:plotly_start] + page[plotly_end:]
    assert not re.search(r"https?://", rest), re.findall(r".{40}https?://.{40}", rest)[:3]


def test_a_script_in_the_case_name_is_text(paper):
    name = '<script>window.__pwned = 1</script><img src=x onerror="window.__pwned=2">'
    case = dataclasses.replace(paper.case, name=name, description="a & b <b>bold</b>")
    r = dataclasses.replace(paper, case=case)
    page = render_report(report_model(r))
    scan = _Scan()
    scan.feed(page)
    assert not any("__pwned" in text for _, text in scan.scripts if "id" not in _)
    assert "img" not in scan.tags
    assert name in "".join(scan.body_text)  # shown, as text
    assert "&lt;script&gt;window.__pwned = 1&lt;/script&gt;" in page
    # the JSON block carries it escaped: it cannot close its script element
    data = next(t for a, t in scan.scripts if a.get("id") == "report-data")
    assert "</script" not in data and "<" not in data
    assert json.loads(data)["case"]["name"] == name


def test_json_for_script_roundtrip():
    v = {"a": "</script><!-- & \u2028", "b": [1.5, None]}
    s = json_for_script(v)
    assert "<" not in s and ">" not in s and "&" not in s and "\u2028" not in s
    assert json.loads(s) == v
    with pytest.raises(ValueError):
        json_for_script({"x": float("nan")})


def test_write_report_cap_case(tmp_path):
    r = cap_result()
    p = write_report(r, tmp_path / "report.html")
    page = p.read_text(encoding="utf-8")
    assert 'id="verdict-text">PASS<' in page
    # the cap result ran the kinematics alone: the page says so and never claims every step is safe
    assert 'id="verdict-scope">kinematics only; scene and cut not run<' in page
    assert "Every step is feasible and safe." not in page and "No step failed the checks that ran" in page
    assert [f.name for f in tmp_path.iterdir()] == ["report.html"]  # no temporary left
    umask = os.umask(0)
    os.umask(umask)
    assert p.stat().st_mode & 0o777 == 0o666 & ~umask  # like any file the user writes, not 0600


# ----------------------------------------------------------------------------- gold
def _scrub(model: dict) -> dict:
    """Remove what varies between runs and installs (version), shrink meshes to digests."""
    m = json.loads(json.dumps(model))
    m["generator"] = {"psk_verify": "<version>"}
    m["case"]["file"] = Path(m["case"]["file"]).name
    m["summary"]["case_file"] = Path(m["summary"]["case_file"]).name
    m["case"]["toolpath"] = Path(m["case"]["toolpath"]).name
    m["summary"]["toolpath"]["source"] = Path(m["summary"]["toolpath"]["source"]).name

    def digest(rec):
        out = {}
        for k in ("x", "y", "z"):
            a = np.asarray(rec[k], float)
            out[k] = [len(a), round(float(a.min()), 3), round(float(a.max()), 3), round(float(a.sum()), 1)]
        out["faces"] = rec["faces"]
        out["faces_in"] = rec["faces_in"]
        return out

    if m["view"]["part"]:
        m["view"]["part"] = digest(m["view"]["part"])
    return m


def test_gold_report_model(paper):
    got = _scrub(report_model(paper))
    text = json.dumps(got, indent=1, sort_keys=True) + "\n"
    if os.environ.get("PSK_REGOLD") == "1" or not GOLD.exists():
        GOLD.parent.mkdir(parents=True, exist_ok=True)
        GOLD.write_text(text)
        if os.environ.get("PSK_REGOLD") != "1":
            pytest.fail(f"gold file {GOLD} was missing: written; check it in")
    want = GOLD.read_text()
    if text != want:
        a, b = json.loads(want), got
        diffs = [k for k in sorted(set(a) | set(b)) if a.get(k) != b.get(k)]
        pytest.fail(f"report model differs from {GOLD.name} in {diffs}; rerun with PSK_REGOLD=1 if the change is intended")


def test_console_summary_tables(paper, tmp_path):
    """The console's failure table counts, per kind, the steps whose program.csv reasons
    hold a code of that kind (counted here from the CSV text)."""
    from psk_verify.cli import console_summary
    from psk_verify.report.outputs import write_outputs

    out = write_outputs(paper, tmp_path / "out", formats=("csv",))
    by_kind: dict[str, int] = {}
    with open(out / "program.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            for kind in {c.split(":")[0] for c in row["reasons"].split(";") if c}:
                by_kind[kind] = by_kind.get(kind, 0) + 1
    text = console_summary(paper, out)
    lines = text.splitlines()
    # the paper fixture ran the kinematics alone: the verdict line says so
    assert lines[0] in (f"{paper.case.name}: FAIL {d} kinematics only; scene and cut not run" for d in ("\u2014", "-"))
    start = next(i for i, l in enumerate(lines) if l.split() == ["failure", "steps"])
    assert set(lines[start + 1].strip()) <= {"-", " "}
    got = {}
    for l in lines[start + 2:]:
        if not l.strip():
            break
        k, v = l.split()
        got[k] = int(v)
    assert got == by_kind
    # the worst-margins table: columns line up under their header
    w = next(i for i, l in enumerate(lines) if l.split()[:2] == ["worst", "value"])
    col = lines[w].index("step") + len("step")  # right-aligned column ends under its header
    for l in lines[w + 2:w + 8]:
        assert l[col - 1].isdigit()


def _tiled(r, reps):
    """``r`` repeated ``reps`` times (a long result with the same per-step values)."""
    tile = lambda a: np.concatenate([np.asarray(a)] * reps)  # noqa: E731
    rep = lambda obj: dataclasses.replace(obj, **{f.name: tile(getattr(obj, f.name)) for f in dataclasses.fields(obj) if np.ndim(getattr(obj, f.name)) >= 1})  # noqa: E731
    return dataclasses.replace(
        r, legs=rep(r.legs), poses=rep(r.poses), plan=rep(r.plan), reasons=dataclasses.replace(r.reasons, flags=tile(r.reasons.flags)), fk=rep(r.fk),
        cl_machine=tile(r.cl_machine), axis=tile(r.axis), travel=tile(r.travel), rcond=tile(r.rcond), program_lengths=tile(r.program_lengths),
        fk_position_error=tile(r.fk_position_error), fk_angle_error=tile(r.fk_angle_error), fk_pose_error=tile(r.fk_pose_error),
    )


def test_huge_case_bounds_the_view_arrays_and_bands(paper):
    """Beyond VIEW_STEPS_MAX steps the 3D view keeps every k-th step, every failing step and
    the worst; the shaded bands merge sub-pixel gaps but still cover every failing step."""
    from psk_verify.report.records import THIN_COLUMNS
    from psk_verify.report.model import VIEW_STEPS_MAX

    big = _tiled(paper, 400)
    n = big.steps
    assert n > VIEW_STEPS_MAX
    m = report_model(big)
    idx = np.asarray(m["steps"]["index"])
    fail = np.flatnonzero(~np.asarray(big.ok))
    assert np.all(np.diff(idx) > 0) and idx[0] == 0 and idx[-1] == n - 1
    assert set(fail.tolist()) <= set(idx.tolist()) and m["view"]["worst_step"] in set(idx.tolist())
    k = -(-n // VIEW_STEPS_MAX)
    assert set(range(0, n, k)) <= set(idx.tolist())
    np.testing.assert_allclose(np.asarray(m["steps"]["cl"], float), np.asarray(big.cl_machine)[idx], atol=5e-4)
    assert m["steps"]["ok"] == np.asarray(big.ok)[idx].astype(int).tolist()
    bands = m["charts"][0]["failed_runs"]
    assert len(bands) <= 2 * THIN_COLUMNS
    covered = np.zeros(n, bool)
    for a, b in bands:
        covered[a:b + 1] = True
    assert covered[fail].all()
    from psk_verify.report.model import TABLE_ROWS_MAX

    assert m["failures"]["count"] == len(fail) and m["failures"]["listed"] == min(len(fail), TABLE_ROWS_MAX)
    assert [r["step"] for r in m["failures"]["rows"]] == fail[:TABLE_ROWS_MAX].tolist()  # the first ones


@pytest.mark.parametrize("block", [1, 7, 1000, 10**9])
def test_m4_in_column_groups_keeps_the_same_indices(block):
    """m4_indices takes whole columns about ``block`` steps at a time (outmem): the indices
    are the brute force's (first/last/argmin/argmax per column) plus the NaN breaks, at any block."""
    rng = np.random.default_rng(7)
    n, columns = 12_345, 777
    y = np.round(np.cumsum(rng.normal(size=n)), 1)  # rounded: ties, the first of equal values is kept
    y[rng.choice(n, 40, replace=False)] = np.nan
    y[3000:3100] = np.nan  # all-NaN columns keep their ends
    fin = np.isfinite(y)
    brk = np.flatnonzero(fin[1:] != fin[:-1])
    want = set()
    for c in range(columns):
        a, b = c * n // columns, (c + 1) * n // columns
        seg = y[a:b]
        want |= {a, b - 1, a + int(np.argmin(np.where(np.isfinite(seg), seg, np.inf))),
                 a + int(np.argmin(np.where(np.isfinite(seg), -seg, np.inf)))}
    want |= set(brk.tolist()) | set((brk + 1).tolist())
    assert m4_indices(y, columns, block=block).tolist() == sorted(want)


@pytest.mark.parametrize("block", [1, 7, 1000])
def test_worst_step_in_blocks_is_the_whole_programs(paper, monkeypatch, block):
    """_worst_step scores a block of rows at a time (outmem): the same step and sentence as
    one block of every step, and the step is numpy's argmin of the score built by hand."""
    from psk_verify.report import model

    monkeypatch.setattr(model, "ROW_BLOCK", 1 << 30)
    whole = model._worst_step(paper)
    monkeypatch.setattr(model, "ROW_BLOCK", block)
    assert model._worst_step(paper) == whole
    reach = np.asarray(paper.poses.reachable, bool)
    cand = [np.where(reach, paper.legs.min_margin_mm(), np.inf), np.asarray(paper.travel, float).min(axis=1)]
    if getattr(paper.scene, "min_clearance", None) is not None:
        cand.append(np.asarray(paper.scene.min_clearance, float))
    score = np.nan_to_num(np.stack(cand, axis=1), nan=np.inf).min(axis=1)
    score = np.where(paper.reasons.flags.any(axis=1), score - 1e12, score)
    assert whole[0] == int(np.argmin(np.where(reach, score, -np.inf))) and paper.steps > 7


@pytest.mark.parametrize("block", [1, 7, 1000])
def test_charts_in_blocks_are_the_whole_programs(paper, monkeypatch, block):
    """chart_records reduces the flags, the eq 34 verdicts and M4 a block of rows at a time
    (outmem): the same records as one block of every step; the disagreement counts are the
    hand-made whole-array ones."""
    from psk_verify.report import charts as C
    from psk_verify.vocabulary import EQ34_PAIRS, LEG_PAIRS

    monkeypatch.setattr(C, "ROW_BLOCK", 1 << 30)
    whole = C.chart_records(paper)
    monkeypatch.setattr(C, "ROW_BLOCK", block)
    assert C.chart_records(paper) == whole
    reach = np.asarray(paper.poses.reachable, bool)
    (eq34,) = [c for c in whole if c["id"] == "eq34"]
    for c, ((j, k), got) in enumerate(zip(EQ34_PAIRS, eq34["disagreements"])):
        h = np.where(reach, paper.legs.eq34_signed[:, c], np.nan)
        t = np.where(reach, paper.legs.capsule_clearance[:, LEG_PAIRS.index((j, k))], np.nan)
        assert got["disagree_steps"] == int((reach & ((h > paper.case.machine.leg_diameter) != (t > 0))).sum())
        assert got["true_fails"] == int((reach & ~(t > 0)).sum())
