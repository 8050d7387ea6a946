"""Long programs end to end: ``psk-verify run`` as a user runs it, at 10^3, 10^4, 10^5 steps.

The paper cap case (``cases/paper-ellipsoid-cap.toml``: paper machine, ellipsoid crown,
ball R 2.5, lead 15 deg, allowance 0.3 mm, all checks) with its raster made finer to reach
the step count: step-over and point spacing both scaled by ``sqrt(1019 / N)`` (the cap's
1 mm x 0.5 mm, 1,019 steps), so the part, the stock and the machined area stay the same
and only the density of the program grows (a long finishing program over one part).

Each size runs in a fresh process (``python -m psk_verify run CASE --out DIR --quiet``
through a small wrapper that reads its own ``getrusage``): wall time of the whole command,
CPU (the run's and its union workers'), peak RSS of the run's process (``RUSAGE_SELF``) and
of its largest worker (the workers' own ``getrusage``, read from the cut's result: they are
forked by multiprocessing's fork server, which reaps them, so ``RUSAGE_CHILDREN`` does not
see them; they share no pages with the run), the stage timings of summary.json
``run.timings_s`` as ms/step, and the outputs' time (wall minus the pipeline's stages and
the imports). The machine's load average is printed beside each: nothing is asserted.

    PYTHONPATH=. python benchmarks/bench_long.py [1000 10000 100000] [--keep DIR]
"""
from __future__ import annotations

import argparse
import json
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CAP = REPO / "cases" / "paper-ellipsoid-cap.toml"
CAP_STEPS = 1019

WRAPPER = r"""
import json, resource, sys, time
t = time.perf_counter()
from psk_verify.cli import main
t_import = time.perf_counter() - t
import psk_verify.cut.simulate as cut_simulate
workers = {"peak": 0.0, "cpu": 0.0}
_finish = cut_simulate.finish_manifold_cut
def finish(*a, **k):  # the workers' own figures (their fork server reaps them, not this process)
    mc = _finish(*a, **k)
    workers["peak"] = max(mc.worker_peak_rss_mb, default=0.0)
    workers["cpu"] = mc.worker_cpu_s
    return mc
cut_simulate.finish_manifold_cut = finish
t = time.perf_counter()
rc = main(["run", sys.argv[1], "--out", sys.argv[2], "--quiet"])
wall = time.perf_counter() - t
s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
print(json.dumps({"rc": rc, "main_s": wall, "import_s": t_import, "self_peak_mb": s.ru_maxrss / 1024,
                  "worker_peak_mb": max(workers["peak"], c.ru_maxrss / 1024),
                  "cpu_s": s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime + workers["cpu"]}))
"""


def long_case(n_target: int, folder: Path) -> Path:
    """The cap case with its raster scaled to about ``n_target`` steps (expectations dropped:
    they are the cap's)."""
    f = math.sqrt(CAP_STEPS / n_target)
    text = CAP.read_text()
    text = re.sub(r"(?m)^stepover = .*$", f"stepover = {1.0 * f:.6g}", text)
    text = re.sub(r"(?m)^spacing = .*$", f"spacing = {0.5 * f:.6g}", text)
    text = text.split("\n[expect]")[0] + "\n"
    path = folder / f"long-{n_target}.toml"
    path.write_text(text)
    return path


def run_one(case: Path, out: Path) -> dict:
    env = dict(os.environ, PYTHONPATH=os.environ.get("PYTHONPATH", str(REPO)))
    load = os.getloadavg()[0]
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", WRAPPER, str(case), str(out)], env=env, capture_output=True, text=True,
                       cwd=tempfile.gettempdir())
    wall = time.perf_counter() - t
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("{")]
    if p.returncode != 0 or not lines:
        sys.exit(f"run failed ({p.returncode}): {p.stderr.strip()[-2000:]}")
    rec = json.loads(lines[-1])
    s = json.loads((out / "summary.json").read_text())
    rec.update(wall_s=wall, load=load, steps=int(s["steps"]), timings_s=s["run"]["timings_s"], verdict=s["verdict"])
    return rec


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("sizes", nargs="*", type=int, default=[1000, 10_000, 100_000])
    ap.add_argument("--keep", help="keep the cases and outputs here (default: a temporary folder)")
    ap.add_argument("--json", help="also write the records to this file")
    args = ap.parse_args()
    records = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(args.keep or tmp)
        folder.mkdir(parents=True, exist_ok=True)
        for n in args.sizes:
            case = long_case(n, folder)
            rec = run_one(case, folder / f"out-{n}")
            steps = rec["steps"]
            stages = {k.removesuffix("_s"): 1000 * v / steps for k, v in rec["timings_s"].items()}
            outputs = rec["main_s"] - sum(rec["timings_s"].values())
            rec["ms_per_step"] = dict(stages, outputs=1000 * outputs / steps, whole=1000 * rec["wall_s"] / steps)
            records.append(rec)
            per = ", ".join(f"{k} {v:.3f}" for k, v in rec["ms_per_step"].items())
            print(f"{steps} steps (target {n}): wall {rec['wall_s']:.1f} s, CPU {rec['cpu_s']:.1f} s, exit {rec['rc']}, "
                  f"verdict {rec['verdict']}, peak RSS {rec['self_peak_mb']:.0f} MB (largest worker "
                  f"{rec['worker_peak_mb']:.0f} MB), load {rec['load']:.1f}", flush=True)
            print(f"  ms/step: {per}", flush=True)
    if len(records) > 1:
        a, b = records[-2], records[-1]
        print(f"time per step {b['steps']} / {a['steps']}: "
              f"{b['ms_per_step']['whole'] / a['ms_per_step']['whole']:.2f}x")
    if args.json:
        Path(args.json).write_text(json.dumps(records, indent=2) + "\n")


if __name__ == "__main__":
    main()
