"""program.csv streamed in blocks of rows (outmem, issue 13's memory target): the bytes do not
depend on the block size, on every column set the writer has.

Each result is written unblocked (one block of all rows) and in blocks of 1, 7 and 1000
rows; all four must be byte-identical. The cap case (scene and cut) is also compared with
the per-field reference writer (tests/helpers/program_csv.py), which knows nothing of blocks.
"""
from __future__ import annotations

import io

import numpy as np
import pytest

from psk_verify.io.case import load_case
from psk_verify.report import program_csv
from psk_verify.report.program_csv import program_header, write_program_csv
from psk_verify.verify import load_toolpath, verify

from .helpers.dynamics_cases import CAP, CL0, write_case
from .helpers.fuzzing import tilted_axes
from .helpers.program_csv import reference_program_csv
from .helpers.report_cases import write_cl

BLOCKS = (1, 7, 1000)


def _text(r, block) -> str:
    buf = io.StringIO()
    write_program_csv(r, buf, block=block)
    return buf.getvalue()


def _same_at_every_block(r) -> str:
    whole = _text(r, max(r.steps, 1))
    assert len(whole.splitlines()) == r.steps + 1
    for b in BLOCKS:
        assert _text(r, b) == whole, f"block {b}"
    return whole


@pytest.fixture(scope="module")
def cap_result():
    return verify(load_case(CAP))  # every check: scene (min_clearance, leg_leg_*) and the cut


def test_cap_case_with_scene_and_cut_is_the_same_at_every_block(cap_result):
    r = cap_result
    assert r.scene is not None and r.cut is not None and r.steps > 1000  # more than one block of 1000
    whole = _same_at_every_block(r)
    ref = io.StringIO()
    reference_program_csv(r, ref)
    assert whole == ref.getvalue()
    assert _text(r, None) == whole  # the default block (CSV_CHUNK)


def test_default_block_is_module_chunk(cap_result, monkeypatch):
    """``block=None`` reads :data:`CSV_CHUNK` when called (the reliability test sets it to 7)."""
    seen = []
    real = program_csv._column

    def spy(values, nd, blank=None):
        seen.append(len(values))
        return real(values, nd, blank)

    monkeypatch.setattr(program_csv, "CSV_CHUNK", 300)
    monkeypatch.setattr(program_csv, "_column", spy)
    write_program_csv(cap_result, io.StringIO())
    assert max(seen) == 300 and set(seen) == {300, cap_result.steps % 300}


def _feature_case(tmp_path):
    """A CL file (source_line) with a feed (dynamics columns), an [accuracy] table (error
    columns), a constant twist (twist_deg), an unreachable step and a step out of stroke."""
    n = 23
    cl = CL0 + np.c_[np.linspace(-20, 20, n), np.linspace(5, -5, n), np.zeros(n)]
    axes = tilted_axes(np.linspace(0.0, 25.0, n), np.linspace(0.0, 330.0, n))
    axes[4] = [0.0, 0.0, -1.0]  # no pose: empty fields
    cl[9, 2] += 700.0  # out of stroke
    path = write_case(tmp_path, cl, axes, toolpath_extra="feed_mm_min = 900.0\n",
                      tables="[accuracy]\nleg_error_mm = 0.001\ntable_error_mm = 0.002\n")
    text = path.read_text().replace("ell = 150.0\n", "ell = 150.0\ntwist_deg = 12.5\n")
    assert "twist_deg = 12.5" in text
    path.write_text(text)
    return load_case(path)


def test_twist_dynamics_accuracy_and_source_line_are_the_same_at_every_block(tmp_path):
    r = verify(_feature_case(tmp_path), checks=())
    cols = program_header(r)
    for c in ("twist_deg", "feed_mm_min", "time_s", "feed_limit_mm_min", "error_n_mm", "source_line"):
        assert c in cols, c
    whole = _same_at_every_block(r)
    rows = [ln.split(",") for ln in whole.splitlines()[1:]]
    src = [int(x[cols.index("source_line")]) for x in rows]
    assert src == list(range(2, r.steps + 2))  # the CL file's header is line 1
    assert rows[4][cols.index("d1")] == "" and rows[9][cols.index("ok")] == "0"


def test_collision_aware_column_is_the_same_at_every_block(tmp_path):
    from .test_planner_pipeline import _ring_case

    case = _ring_case(tmp_path, True)
    full = load_toolpath(case)
    idx = np.arange(0, len(full.cl), 60)[:12]
    cl_file = write_cl(tmp_path / "ring-steps.csv", np.asarray(full.cl)[idx], np.asarray(full.axis)[idx])
    r = verify(case, toolpath_override=cl_file, checks=("scene",))
    assert "clear_offsets_tried" in program_header(r) and r.scene is not None
    whole = _same_at_every_block(r)
    col = program_header(r).index("clear_offsets_tried")
    assert [int(ln.split(",")[col]) for ln in whole.splitlines()[1:]] == np.asarray(r.plan.clear_tries).tolist()


def test_ngc_exports_are_the_same_at_every_block(tmp_path, monkeypatch):
    """program.ngc and program-joint.ngc stream their move lines NGC_BLOCK steps at a time
    (outmem): the same text at any block, F only where the feed changes, the unreachable step
    left out with its comment."""
    from psk_verify.report import ngc

    r = verify(_feature_case(tmp_path), checks=())
    texts = {}
    for b in (1 << 30,) + BLOCKS:
        monkeypatch.setattr(ngc, "NGC_BLOCK", b)
        for fn in (ngc.write_program_ngc, ngc.write_joint_ngc):
            buf = io.StringIO()
            fn(r, buf)
            texts.setdefault(fn.__name__, set()).add(buf.getvalue())
    for name, got in texts.items():
        assert len(got) == 1, name
        (text,) = got
        lines = text.splitlines()
        assert lines[-2:] == ["M2", "%"] and text.endswith("%\n")
        assert sum(ln.startswith("G1 ") for ln in lines) == r.steps - 1  # every step with a pose
        assert sum(" F" in ln for ln in lines if ln.startswith("G1 ")) == 1  # one feed: one F
        assert "(step 4: unreachable, no pose: not written)" in lines
