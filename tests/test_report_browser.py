"""report.html in a real headless Chromium (Debian's ``chromium``), driven over CDP.

Each page must load with no console error, no uncaught exception and no
error-level log entry (CSP violations and failed loads are logged there), make
no request but for its own file, show the verdict, and list exactly the failing
steps of program.csv. Screenshots go to ``test-artifacts/`` (not compared).
"""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from psk_verify.cli import main
from psk_verify.report.html import write_report

from .helpers.browser import Browser
from .helpers.report_cases import CAP, PAPER, cap_result, paper_subset_cl, tiny_unreachable_result
from .helpers.report_standins import scene_exporter, with_cut, with_scene
from psk_verify.tolerances import DEFAULT_TOLERANCES as TOL  # the default record (issue 12: no signature defaults it)

pytestmark = pytest.mark.browser

ARTIFACTS = Path(__file__).resolve().parent.parent / "test-artifacts"
READY = "document.body.getAttribute('data-rendered') === 'ok'"


@pytest.fixture(scope="module")
def browser():
    b = Browser()
    yield b
    b.close()


def _failing_steps(program_csv: Path) -> list[int]:
    with open(program_csv, newline="") as fh:
        return [int(r["step"]) for r in csv.DictReader(fh) if r["ok"] == "0"]


def _table_steps(browser) -> list[int]:
    return browser.eval("Array.from(document.querySelectorAll('#failure-table tbody tr td:first-child')).map(td => parseInt(td.textContent, 10))")


def _check_clean(page):
    assert page.errors() == []
    assert page.offpage_requests() == []


def test_harness_sees_errors_and_requests(browser):
    """The checks below could fail: a throwing page and a page loading a URL are caught."""
    p = browser.open("data:text/html,<img src='http://127.0.0.1:9/x.png'><script>console.error('e1'); throw new Error('e2')</script>")
    assert any("e1" in e for e in p.errors()) and any("e2" in e for e in p.errors())
    assert p.offpage_requests() == ["http://127.0.0.1:9/x.png"]


def test_cap_case_page(browser, tmp_path):
    out = tmp_path / "cap"
    assert main(["run", str(CAP), "--out", str(out), "--quiet"]) == 0
    page = browser.open(out / "report.html", ready=READY)
    _check_clean(page)
    assert browser.eval("document.getElementById('verdict-text').textContent") == "PASS"
    assert _table_steps(browser) == _failing_steps(out / "program.csv") == []
    cut_view = browser.eval("document.getElementById('cut3d') ? 1 : 0")  # the CLI runs the cut now
    assert browser.eval("document.querySelectorAll('.js-plotly-plot').length") == 7 + cut_view  # six charts + 3D machine (+ cut)
    # the page's own pose (JS: minimal rotation from t, A_j = CL + R(a_j + ell e_z)) equals
    # the kinematic core's platform joints
    r = cap_result()
    for i in (0, 17, r.steps // 2, r.steps - 1):
        A = np.array(browser.eval(f"window.pskPose({i}).A"))
        np.testing.assert_allclose(A, r.poses.platform_joints[i], atol=2e-3)  # CL rounded to 1e-3 mm in the page
    shot = browser.screenshot(ARTIFACTS / "report-cap.png")
    assert shot.stat().st_size > 10_000


@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_failing_paper_case_page(browser, tmp_path):
    cl = paper_subset_cl(tmp_path / "paper-subset.csv")
    out = tmp_path / "paper"
    assert main(["run", str(PAPER), "--toolpath", str(cl), "--out", str(out), "--quiet", "--checks", "none"]) == 1  # sparse steps: far-apart moves make the sweep and the cut slow; the cap page tests those sections
    page = browser.open(out / "report.html", ready=READY)
    _check_clean(page)
    assert browser.eval("document.getElementById('verdict-text').textContent") == "FAIL"
    want = _failing_steps(out / "program.csv")
    assert len(want) > 0
    assert _table_steps(browser) == want
    assert browser.eval("document.getElementById('failed-count').textContent") == str(len(want))
    # a step link selects the step: the 3D view and the table follow
    s = want[len(want) // 2]
    browser.eval(f"location.hash = 'step={s}'")
    browser.pump(1.0)
    assert browser.eval("document.getElementById('step-input').value") == str(s)
    assert browser.eval(f"document.getElementById('fail-{s}').classList.contains('selected')")
    assert browser.eval("document.getElementById('machine3d').layout.title.text").startswith(f"step {s} ")
    _check_clean(browser.page)
    browser.screenshot(ARTIFACTS / "report-paper-subset.png")


def test_script_in_case_name_is_text_in_the_browser(browser, tmp_path):
    """A case name holding markup shows as text and runs nothing; an unreachable step
    (t = -t0, no pose) can be shown without a script error."""
    import dataclasses

    name = "<script>window.__pwned = 1</script><img src=x onerror=\"window.__pwned = 2\">"
    r = tiny_unreachable_result(str(tmp_path))
    r = dataclasses.replace(r, case=dataclasses.replace(r.case, name=name))
    write_report(r, tmp_path / "report.html")
    page = browser.open(tmp_path / "report.html", ready=READY)
    _check_clean(page)
    assert browser.eval("typeof window.__pwned") == "undefined"
    assert browser.eval("document.getElementById('case-name').textContent") == name
    assert browser.eval("document.querySelectorAll('#case-name *').length") == 0
    assert browser.eval("document.title").startswith("psk_verify: " + name)
    assert _table_steps(browser) == [2]
    for s in (2, 3):
        browser.eval(f"location.hash = 'step={s}'")
        browser.pump(0.5)
        assert browser.eval("document.getElementById('step-input').value") == str(s)
    _check_clean(browser.page)


@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_scene_and_cut_sections_in_the_browser(browser, tmp_path):
    r = with_scene(cap_result(), collide_steps=(3, 4))
    r, _ = with_cut(r)
    export = scene_exporter(r)
    write_report(r, tmp_path / "report.html", scene_exporter=export)
    page = browser.open(tmp_path / "report.html", ready=READY)
    _check_clean(page)
    assert browser.eval("document.querySelectorAll('#cut-table tbody tr').length") == 2
    assert browser.eval("document.getElementById('cut3d').data.length") == 3  # part, gouges, excess
    assert _table_steps(browser) == np.flatnonzero(~np.asarray(r.ok)).tolist()
    # moving the exported spindle rigidly to another step in the page equals exporting it there
    w = browser.eval("JSON.parse(document.getElementById('report-data').textContent).view.worst_step")
    s = next(i for i in (10, 20, 30) if i != w and r.poses.reachable[i])
    browser.eval(f"location.hash = 'step={s}'")
    browser.pump(1.0)
    got = browser.eval("(function(){var d=document.getElementById('machine3d').data.find(t=>t.name==='spindle_0');return [d.x,d.y,d.z];})()")
    got = np.array(got, float).T
    want = np.asarray(export(s).geometry["spindle"].vertices)
    np.testing.assert_allclose(np.sort(got, axis=0), np.sort(want, axis=0), atol=5e-3)
    _check_clean(browser.page)
    browser.screenshot(ARTIFACTS / "report-scene-cut.png")


@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_real_scene_in_the_page(browser, tmp_path):
    """The collision scene as it is (psk_verify.scene on the cap case, no sweep): its
    clearances drive the clearance chart and its exported meshes the 3D view."""
    import dataclasses

    from psk_verify.io.scene_keys import scene_geometry_for
    from psk_verify.scene.bodies import MachineArrays
    from psk_verify.scene.world import Scene
    from psk_verify.scene.check import check_scene
    from psk_verify.scene.export import export_scene

    r = cap_result()
    machine = MachineArrays.coerce(r.case.machine, r.case.workpiece_origin)
    scene = Scene(scene_geometry_for(r.case), machine, tolerances=TOL)
    motion = r.motion()
    res = check_scene(scene, machine, motion, sweep=False, tolerances=TOL)
    r = dataclasses.replace(r, scene=res)
    write_report(r, tmp_path / "report.html", scene_exporter=lambda i: export_scene(scene, machine, motion.steps, i))
    page = browser.open(tmp_path / "report.html", ready=READY)
    _check_clean(page)
    data = browser.eval("JSON.parse(document.getElementById('report-data').textContent)")
    w = data["view"]["worst_step"]
    assert data["view"]["scene"]["step"] == w
    names = {b["body"] for b in data["view"]["scene"]["bodies"]}
    assert {"base", "platform", "spindle", "ball", "part", "leg1"} <= names
    # the chart's minimum is the scene's, held by the scene's pair
    ch = next(c for c in data["charts"] if c["id"] == "clearance")
    i = int(np.argmin(res.min_clearance))
    k = ch["traces"][0]["x"].index(i)
    assert ch["traces"][0]["y"][k] == pytest.approx(res.min_clearance[i], abs=1e-3)
    assert ch["pair_names"][ch["traces"][0]["pair"][k]] == res.min_pair[i]
    shown = browser.eval("document.getElementById('machine3d').data.map(t => t.name)")
    assert "ball_0" in shown and "spindle_0" in shown
    browser.screenshot(ARTIFACTS / "report-cap-scene.png")


@pytest.mark.slow
def test_real_cut_and_scene_in_the_page(browser, tmp_path):
    """The real cut (psk_verify.cut, both methods) and scene on the first 200 cap steps:
    the page shows both methods' numbers and the machined part coloured by deviation."""
    import dataclasses

    from psk_verify.io.scene_keys import scene_geometry_for
    from psk_verify.scene.bodies import MachineArrays
    from psk_verify.io.case import load_case
    from psk_verify.cut.simulate import simulate_cut
    from psk_verify.scene.world import Scene
    from psk_verify.scene.check import check_scene
    from psk_verify.scene.export import export_scene
    from psk_verify.verify import load_toolpath, verify

    from .helpers.report_cases import write_cl

    case = load_case(CAP)
    tp = load_toolpath(case)
    cl = write_cl(tmp_path / "cap200.csv", np.asarray(tp.cl)[:200], np.asarray(tp.axis)[:200])
    r = verify(case, toolpath_override=cl)
    motion = r.motion()
    cut = simulate_cut(motion, case.surface, case.tool, case.stock, case.tolerances)
    machine = MachineArrays.coerce(case.machine, case.workpiece_origin)
    scene = Scene(scene_geometry_for(case), machine, tolerances=TOL)
    r = dataclasses.replace(r, cut=cut, scene=check_scene(scene, machine, motion, sweep=False, tolerances=TOL))
    write_report(r, tmp_path / "report.html", scene_exporter=lambda i: export_scene(scene, machine, motion.steps, i))
    page = browser.open(tmp_path / "report.html", ready=READY)
    _check_clean(page)
    rows = browser.eval("Array.from(document.querySelectorAll('#cut-table tbody tr')).map(tr => Array.from(tr.cells).map(c => c.textContent))")
    assert [row[0] for row in rows] == ["manifold", "zmap"]
    assert float(rows[0][2]) == pytest.approx(cut.manifold.max_excess_mm, abs=1e-4)
    assert float(rows[1][2]) == pytest.approx(cut.zmap.max_excess_mm, abs=1e-4)
    # the trace's intensity covers every vertex; the tool-made faces use the first
    # machined_vertices of them (the untouched ones, e.g. the stock's floor inside the
    # part's outline, are far below the design and drawn grey)
    dev = browser.eval("(function () { var d = document.getElementById('cut3d').data[0]; "
                       "return d.intensity.slice(0, JSON.parse(document.getElementById('report-data').textContent).cut.mesh.machined_vertices); })()")
    assert len(dev) > 1000 and min(dev) > -case.tolerances.gouge_mm - 2e-3  # no gouge on the cap
    browser.screenshot(ARTIFACTS / "report-cap200-cut.png")


@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_view_of_a_huge_case_snaps_to_stored_steps(browser, tmp_path, monkeypatch):
    """Above VIEW_STEPS_MAX (lowered here to 30) the page stores every k-th step and the
    failing ones; asking for another step shows the nearest stored one, with its own pose."""
    import psk_verify.report.model as rm

    monkeypatch.setattr(rm, "VIEW_STEPS_MAX", 30)
    r = paper_subset_result_for_view(tmp_path)
    write_report(r, tmp_path / "report.html")
    page = browser.open(tmp_path / "report.html", ready=READY)
    _check_clean(page)
    index = browser.eval("JSON.parse(document.getElementById('report-data').textContent).steps.index")
    assert index is not None and len(index) < r.steps
    missing = next(i for i in range(1, r.steps) if i not in index)
    nearest = min(index, key=lambda j: (abs(j - missing), j))
    browser.eval(f"location.hash = 'step={missing}'")
    browser.pump(0.5)
    assert browser.eval("document.getElementById('step-input').value") == str(nearest)
    assert f"nearest stored step to {missing}" in browser.eval("document.getElementById('step-status').textContent")
    if r.poses.reachable[nearest]:
        A = np.array(browser.eval(f"window.pskPose({nearest}).A"))
        np.testing.assert_allclose(A, r.poses.platform_joints[nearest], atol=2e-3)
    _check_clean(browser.page)


def paper_subset_result_for_view(tmp_path):
    from .helpers.report_cases import paper_subset_result

    return paper_subset_result(str(tmp_path))


@pytest.mark.slow  # CI runs it (PSK_SLOW=1); the default run stays short (issue 17)
def test_optimized_twist_poses_in_the_page(browser, tmp_path):
    """twist = "optimize" (issue 15): the 3D view turns the platform by each step's own
    twist, so the page's platform joints are the kinematic core's."""
    from psk_verify.io.case import load_case
    from psk_verify.verify import verify

    text = PAPER.read_text().replace("platform_cone_deg = 45.0\n", 'platform_cone_deg = 45.0\ntwist = "optimize"\n'
                                     "twist_range_deg = 30.0\ntwist_rate_deg = 2.0\ntwist_grid_deg = 2.0\n", 1)
    case_file = tmp_path / "twist.toml"
    case_file.write_text(text)
    cl = paper_subset_cl(tmp_path / "paper-subset.csv")
    out = tmp_path / "twist"
    assert main(["run", str(case_file), "--toolpath", str(cl), "--out", str(out), "--quiet", "--checks", "none"]) == 1
    r = verify(load_case(case_file), toolpath_override=cl, checks=())
    assert np.abs(r.twist).max() > 0.02
    page = browser.open(out / "report.html", ready=READY)
    _check_clean(page)
    for i in np.flatnonzero(np.abs(r.twist) > 0.02)[:4]:
        A = np.array(browser.eval(f"window.pskPose({int(i)}).A"))
        np.testing.assert_allclose(A, r.poses.platform_joints[i], atol=2e-3)
