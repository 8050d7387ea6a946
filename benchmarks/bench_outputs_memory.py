"""Memory of the outputs stage, one writer or report record at a time (branch outmem, issue 13).

Runs the case through :func:`psk_verify.verify.verify` (all checks), then each piece of
``write_outputs`` under ``tracemalloc``: the peak it adds over what the Result holds (MB
and B/step) and its time. Pieces that hold a bounded record or one block of rows show a
constant; what still grows with N shows as B/step that stays the same from one N to the
next. Nothing is asserted.

    PYTHONPATH=. python benchmarks/bench_outputs_memory.py CASE [CASE ...]
    (cases of N steps: python -c "from bench_long import long_case; ..." in benchmarks/)
"""
from __future__ import annotations

import gc
import importlib
import io
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path


class _Null(io.TextIOBase):
    def write(self, s: str) -> int:
        return len(s)


def profile(case_path: Path) -> None:
    from psk_verify.io.case import load_case
    from psk_verify.verify import scene_exporter, verify

    res = verify(load_case(case_path))
    n = max(res.steps, 1)
    program_csv, S, M, C, ngc, E, outputs = (importlib.import_module("psk_verify.report." + m) for m in (
        "program_csv", "summary", "model", "charts", "ngc", "explain", "outputs"))
    tracemalloc.start(1)

    def prof(name, fn):
        gc.collect()
        base = tracemalloc.get_traced_memory()[0]
        tracemalloc.reset_peak()
        t = time.perf_counter()
        fn()
        dt = time.perf_counter() - t
        peak = tracemalloc.get_traced_memory()[1] - base
        print(f"{res.steps:9d} {name:22s} +{peak / 2**20:8.1f} MB {peak / n:8.0f} B/step {dt:7.1f} s", flush=True)

    exporter = scene_exporter(res)
    prof("program.csv", lambda: program_csv.write_program_csv(res, _Null()))
    prof("summary", lambda: S.summary(res))
    prof("explain", lambda: E.explain(res))
    prof("charts", lambda: C.chart_records(res))
    prof("model._worst_step", lambda: M._worst_step(res))
    prof("model._steps", lambda: M._steps(res, 0))
    prof("model._failures", lambda: M._failures(res))
    prof("report_model", lambda: M.report_model(res, scene_exporter=exporter))
    prof("program.ngc", lambda: ngc.write_program_ngc(res, _Null()))
    prof("program-joint.ngc", lambda: ngc.write_joint_ngc(res, _Null()))
    with tempfile.TemporaryDirectory() as tmp:
        prof("write_outputs", lambda: outputs.write_outputs(res, Path(tmp) / "out", formats=("csv", "json", "html"),
                                                            scene_exporter=exporter))
    tracemalloc.stop()


if __name__ == "__main__":
    for arg in sys.argv[1:]:
        profile(Path(arg))
