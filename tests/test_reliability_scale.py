"""Scale (issue 7): a 1,000,000-step CL file verified with bounded memory.

A real ``python -m psk_verify run`` process verifies the paper cap case with a
10^6-step CL file (kinematics, constraints, forward kinematics, all outputs); its
peak RSS is read by the process itself (``getrusage(RUSAGE_SELF)``) and its wall time measured,
and both are written to ``test-artifacts/scale.json`` and printed.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from .helpers.fuzzing import REPO, cl_case_data, tilted_axes, write_case

STEPS = 1_000_000
PEAK_LIMIT_MB = 4000  # measured 1.7 GB (1.7 KB per step); 2.8 GB with 65,536-step blocks, 5.7 GB in one block


def _big_cl(path: Path, n: int) -> np.ndarray:
    """A zig-zag over the cap, tool tilt sweeping 0-20 deg round the compass."""
    s = np.linspace(0.0, 1.0, n)
    cl = np.stack([20.0 * np.sin(40 * np.pi * s), 40.0 * (s - 0.5), np.full(n, 22.5)], axis=1)
    ax = tilted_axes(20.0 * np.abs(np.sin(7 * np.pi * s)), 360.0 * 13 * s)
    with open(path, "w") as fh:
        fh.write("x,y,z,i,j,k\n")
        np.savetxt(fh, np.hstack([cl, ax]), fmt="%.10f", delimiter=",")
    return ax


@pytest.mark.slow
def test_million_steps_bounded_memory(tmp_path):
    case = write_case(tmp_path, cl_case_data("big.csv"))
    _big_cl(tmp_path / "big.csv", STEPS)
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    code = (
        "import resource, sys, time\n"
        "from psk_verify.cli import main\n"
        "t = time.perf_counter()\n"
        f"rc = main(['run', {str(case)!r}, '--out', {str(out)!r}, '--quiet', '--checks', 'none'])\n"
        "sys.stderr.write('WALL %.3f\\n' % (time.perf_counter() - t))\n"
        "sys.stderr.write('PEAK_KB %d\\n' % resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
        "raise SystemExit(rc)\n"
    )
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=3000)
    wall = time.perf_counter() - t0
    tail = dict(ln.split(" ", 1) for ln in p.stderr.splitlines() if ln.startswith(("WALL ", "PEAK_KB ")))
    peak_mb = int(tail["PEAK_KB"]) / 1024  # the child's own peak (getrusage RUSAGE_SELF, Linux: KiB)
    assert p.returncode in (0, 1), p.stderr[-2000:]
    assert "Traceback" not in p.stderr
    s = json.loads((out / "summary.json").read_text())
    assert s["steps"] == STEPS
    with open(out / "program.csv") as fh:
        n_lines = sum(1 for _ in fh)
    assert n_lines == STEPS + 1
    record = {
        "steps": STEPS,
        "exit_status": p.returncode,
        "verdict": s["verdict"],
        "peak_rss_mb": round(peak_mb, 1),
        "wall_s": round(wall, 1),
        "main_s": float(tail["WALL"]),
        "timings_s": s["run"]["timings_s"],
        "program_csv_mb": round((out / "program.csv").stat().st_size / 2**20, 1),
    }
    art = REPO / "test-artifacts"
    art.mkdir(exist_ok=True)
    (art / "scale.json").write_text(json.dumps(record, indent=2) + "\n")
    print("\nscale:", json.dumps(record))
    assert peak_mb < PEAK_LIMIT_MB, record
