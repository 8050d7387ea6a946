"""Long programs stream through the cut (issue 13, "programs of 10^6 steps"; branch ``stream``).

Each stage that used to hold a whole program's temporaries now takes the steps in chunks;
these tests check that the chunked result is the unchunked one (where the method is
chunk-free) or that it keeps its stated guarantee against an independent computation
(dense exact samples) where the chunking may change the work done.
"""
from __future__ import annotations

import numpy as np
import pytest

from psk_verify.cut.deviation import gouge_bounds
from psk_verify.geometry.surface import Ellipsoid

from .helpers.cut_paths import motion_from_cl

R = 2.5
E = Ellipsoid((25.0, 50.0, 20.0))


def _dipping_path(n_moves: int, seed: int) -> np.ndarray:
    """Chords across the ellipsoid crown at heights that make some moves dip below ``R`` (a
    gouge) between their samples and others stay clear: ends up to 0.02 mm off the contact
    height, the chord's sagitta over the crown (~1e-2 mm at 1.2 mm) doing the rest."""
    rng = np.random.default_rng(seed)
    rho = 25.0**2 / 20.0 + R
    x = np.linspace(-6.0, 6.0, n_moves + 1)
    zc = 20.0 + R - x**2 / (2 * rho)  # about the contact height along x (y = 0)
    z = zc + rng.uniform(-0.02, 0.02, n_moves + 1)
    return np.c_[x, np.zeros(n_moves + 1), z]


def _dense_truth(mo, n_steps: int, per_move: int = 4001) -> np.ndarray:
    """The deepest depth ``R - d`` of each move by exact signed distances at ``per_move`` fractions."""
    s = np.linspace(0.0, 1.0, per_move)
    out = np.empty(n_steps)
    out[0] = R - E.surface_signed_distance(mo.steps.cl_workpiece[:1])[0][0]
    for m in range(1, n_steps):
        P = mo.between(np.full(per_move, m), s).cl_workpiece
        out[m] = R - E.surface_signed_distance(P)[0].min()
    return out


@pytest.mark.parametrize("chunk", [1, 3, 7, 10_000])
def test_chunked_gouge_bounds_keep_their_guarantees(chunk):
    """At every chunk size: each move flagged as a gouge truly comes within ``R - gouge_tol`` and
    every move that comes within ``R - gouge_tol - resolution`` is flagged (per-move guarantee);
    the path's deepest depth (dense exact samples) lies in ``[max_depth, max_depth_bound]``, the
    two within the resolution."""
    cl = _dipping_path(24, seed=13)
    mo = motion_from_cl(cl)
    truth = _dense_truth(mo, len(cl))
    tol = 0.01
    gb = gouge_bounds(mo, E, R, tol, initial_samples=1, chunk_moves=chunk)
    res = gb.resolution
    assert gb.complete
    assert np.all(truth[gb.gouge] > tol - 1e-9)  # no false alarm (dense samples only find deeper)
    assert np.all(gb.gouge[truth > tol + res + 1e-9])  # none missed
    assert gb.gouge.any() and not gb.gouge.all()  # the path tests both sides
    deepest = max(0.0, truth.max())
    assert gb.max_depth - 1e-9 <= deepest <= gb.max_depth_bound + 1e-9
    assert gb.max_depth_bound - gb.max_depth <= res + 1e-12
    assert np.all(gb.depth <= truth + 1e-9) and np.all(gb.depth_bound >= truth - 1e-9)


def test_one_chunk_is_the_unchunked_method():
    """A program of at most ``chunk_moves`` moves is one chunk: every array is bit-identical to a
    much larger chunk (the method as before chunking)."""
    mo = motion_from_cl(_dipping_path(24, seed=5))
    a = gouge_bounds(mo, E, R, 0.01, initial_samples=2, chunk_moves=24)
    b = gouge_bounds(mo, E, R, 0.01, initial_samples=2, chunk_moves=1 << 30)
    for f in ("gouge", "depth", "depth_bound"):
        assert np.array_equal(getattr(a, f), getattr(b, f))
    assert (a.max_depth, a.max_depth_bound, a.complete) == (b.max_depth, b.max_depth_bound, b.complete)


def test_the_scene_measures_the_same_in_any_chunk_of_steps():
    """The scene measures each step on its own: the cap case's distances, exactness, proof and
    reason codes are identical whether its 1,019 steps are taken 97 at a time (11 chunks, the
    last one short) or all at once."""
    from psk_verify.io.case import load_case
    from psk_verify.scene.bodies import MachineArrays
    from psk_verify.scene.check import check_scene
    from psk_verify.verify import verify

    from .helpers.fuzzing import CASES

    case = load_case(CASES / "paper-ellipsoid-cap.toml")
    res = verify(case, checks=())
    machine = MachineArrays.coerce(case.machine, case.workpiece_origin)
    runs = [check_scene(case.scene_geometry, machine, res.motion(), chunk=c, eq34_signed=res.legs.eq34_signed,
                        tolerances=case.tolerances, keep_tables=True) for c in (97, 1 << 20)]
    a, b = runs
    assert res.steps > 10 * 97
    for f in ("distance", "exact", "unproven", "leg_leg", "leg_leg_capsule", "min_clearance"):
        assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True), f
    assert a.min_pair == b.min_pair and a.reasons.codes == b.reasons.codes
    assert np.array_equal(a.reasons.flags, b.reasons.flags)
    # the slim record (no (N, P) table), 7 steps at a time, keeps the same values
    c = check_scene(case.scene_geometry, machine, res.motion(), chunk=7, eq34_signed=res.legs.eq34_signed,
                    tolerances=case.tolerances)
    assert c.tables is None
    for f in ("leg_leg", "min_clearance", "min_pair_index", "pair_min", "pair_min_step"):
        assert np.array_equal(getattr(c, f), getattr(b, f), equal_nan=True), f
    assert c.reasons.codes == b.reasons.codes and np.array_equal(c.reasons.flags, b.reasons.flags)
    assert (c.eq34, c.sweep, c.leg_leg_capsule_min, c.leg_leg_min) == (
        b.eq34, b.sweep, b.leg_leg_capsule_min, b.leg_leg_min)


# ----------------------------------------------------------------------------- 10^6 steps, all checks
TARGET_MB = 2048.0  # issue 13: peak RSS <= 2 GB at 10^6 steps, all checks
TARGET_STEPS = 1_000_000


def _cap_variant(tmp_path, stepover: float, spacing: float):
    """The paper cap case with a finer raster (the same part, stock and area; only the density
    of the program grows), its expectations dropped (they are the cap's)."""
    import re

    from .helpers.fuzzing import CASES

    text = (CASES / "paper-ellipsoid-cap.toml").read_text()
    text = re.sub(r"(?m)^stepover = .*$", f"stepover = {stepover}", text)
    text = re.sub(r"(?m)^spacing = .*$", f"spacing = {spacing}", text)
    path = tmp_path / f"cap-{stepover}-{spacing}.toml"
    path.write_text(text.split("\n[expect]")[0] + "\n")
    return path


def _run_measured(case, out) -> dict:
    """``python -m psk_verify run CASE --out OUT --quiet`` as a child of a fresh process that reads
    ``getrusage(RUSAGE_CHILDREN).ru_maxrss`` once it has waited for it: the peak RSS of the run's
    process (or of one of its union workers, if larger), nothing else's."""
    import os
    import subprocess
    import sys

    from .helpers.fuzzing import REPO

    code = ("import resource, subprocess, sys, time\n"
            "t = time.perf_counter()\n"
            "p = subprocess.run([sys.executable, '-m', 'psk_verify', 'run', sys.argv[1], '--out', sys.argv[2], '--quiet'],"
            " stderr=subprocess.PIPE, text=True)\n"
            "sys.stderr.write(p.stderr)\n"
            "print('RESULT', p.returncode, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss, time.perf_counter() - t)\n")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    p = subprocess.run([sys.executable, "-c", code, str(case), str(out)], env=env, capture_output=True, text=True,
                       timeout=5400, cwd=str(out.parent))
    line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
    assert line, p.stderr[-2000:]
    _, rc, kb, wall = line[-1].split()
    assert int(rc) in (0, 1) and "Traceback" not in p.stderr, p.stderr[-2000:]
    return {"rc": int(rc), "peak_mb": int(kb) / 1024, "wall_s": float(wall)}


@pytest.mark.slow
def test_a_million_step_program_runs_all_checks_inside_2_gb(tmp_path):
    """Issue 13's target measured, not extrapolated: the cap case's part and stock with its raster
    made ~32x finer each way (step-over 0.031 mm, spacing 0.0154 mm: 999,052 steps, the largest
    raster under its 10^6-point limit) runs the
    kinematics, the scene (with the between-step proof) and both cuts, and writes every output,
    in a real process; its peak RSS (the run's process, or one of its workers if larger) must be
    <= 2 GB. A line through two shorter runs is no substitute: the peak grows more slowly than
    any line through runs below ~10^5 steps (chunks and blocks that fill up to their size, the
    part-sized maps), so such a line over-states it (measured: 2.36 GB at 10^6 by the line
    through 1,019 and 101,962 steps, 1.92 GB through 101,962 and 200,960, 1.73 GB measured at
    936,208). ~17 min on 2 cores. Recorded in ``test-artifacts/stream.json``."""
    import json

    from .helpers.fuzzing import REPO

    out = tmp_path / "out-1e6"
    rec = _run_measured(_cap_variant(tmp_path, 0.031, 0.0154), out)
    s = json.loads((out / "summary.json").read_text())
    assert s["checks_run"] == ["kinematics", "scene", "cut"]
    assert "cut" in s and "scene" in s
    with open(out / "program.csv") as fh:
        assert sum(1 for _ in fh) == s["steps"] + 1
    rec.update(steps=int(s["steps"]), verdict=s["verdict"], timings_s=s["run"]["timings_s"],
               per_step_ms=round(1000 * rec["wall_s"] / max(1, int(s["steps"])), 3), target_mb=TARGET_MB)
    art = REPO / "test-artifacts"
    art.mkdir(exist_ok=True)
    (art / "stream.json").write_text(json.dumps(rec, indent=2) + "\n")
    print("\nstream:", json.dumps(rec))
    assert rec["steps"] >= 0.999 * TARGET_STEPS
    assert rec["peak_mb"] <= TARGET_MB, rec
