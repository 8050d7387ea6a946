"""Time to a first result: ``psk-verify run CASE`` end to end, in fresh processes.

Prints, per run: wall time, CPU time (user + system of the run and of the worker
processes it waited for, from ``getrusage(RUSAGE_CHILDREN)``), the stage timings of
summary.json ``run.timings_s`` and the machine's load average at the start; then the
start-up cost of ``psk-verify --help`` (the imports). No number here is asserted:
the machine's load is printed beside each.

    PYTHONPATH=. python benchmarks/bench_first_result.py [CASE.toml] [--runs 3]
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _timed(cmd: list[str], env: dict) -> tuple[float, float, int]:
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    # cwd: a folder without a psk_verify package (python -m would import the one in cwd first)
    p = subprocess.run(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=tempfile.gettempdir())
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if p.returncode not in (0, 1):
        sys.exit(f"run failed ({p.returncode}): {p.stderr.strip()}")
    return wall, cpu, p.returncode


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("case", nargs="?", default=str(REPO / "cases" / "paper-ellipsoid-cap.toml"))
    ap.add_argument("--out-dir", help="keep the outputs here (default: a temporary folder)")
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    env = dict(os.environ, PYTHONPATH=os.environ.get("PYTHONPATH", str(REPO)))
    print(f"case {args.case}")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = args.out_dir or tmp
        for k in range(args.runs):
            out = Path(tmp) / f"run{k}"
            load = os.getloadavg()[0]
            wall, cpu, rc = _timed([sys.executable, "-m", "psk_verify", "run", str(Path(args.case).resolve()), "--out", str(out), "--quiet"], env)
            s = json.loads((out / "summary.json").read_text())
            stages = s.get("run", {}).get("timings_s", {})
            print(f"run {k}: wall {wall:.2f} s, CPU {cpu:.2f} s, exit {rc}, steps {s.get('steps')}, "
                  f"load {load:.1f}; stages {json.dumps(stages)}")
        for k in range(args.runs):
            load = os.getloadavg()[0]
            wall, cpu, _ = _timed([sys.executable, "-m", "psk_verify", "--help"], env)
            print(f"--help {k}: wall {wall:.3f} s, CPU {cpu:.3f} s, load {load:.1f}")


if __name__ == "__main__":
    main()
