"""Atomic outputs (issue 7): a killed run leaves ``--out`` as it was or complete;
``--out`` never deletes what psk_verify did not write.

Real ``python -m psk_verify run`` processes on a big CL file are sent SIGINT or
SIGTERM in the middle of the computation and in the middle of writing (when the
temporary folder beside DIR has appeared); DIR must then hold exactly the
previous result, byte for byte, or a complete new one, and no temporary folder
may be left beside it.
"""
from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from psk_verify.io.outfolder import MARKER, check_out_dir
from psk_verify.errors import InputError

from .helpers.fuzzing import REPO, cl_case_data, run_main, small_cl_rows, write_case


def _snapshot(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


def _big_cl(path: Path, n: int) -> None:
    rows = np.tile(small_cl_rows(50), (n // 50 + 1, 1))[:n]
    with open(path, "w") as fh:
        fh.write("x,y,z,i,j,k\n")
        np.savetxt(fh, rows, fmt="%.12f", delimiter=",")


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """A case with a small CL file (the previous result) and a big one (the killed run)."""
    root = tmp_path_factory.mktemp("atomic")
    case = write_case(root, cl_case_data(), rows=small_cl_rows(7))
    big = root / "big.csv"
    _big_cl(big, int(os.environ.get("PSK_ATOMIC_STEPS", "60000")))
    return root, case, big


@pytest.fixture(scope="module")
def setup_writing(setup):
    """As ``setup``, with a CL file for the runs killed while writing: those must first
    compute the whole program, so 60,000 steps cost 12-17 s per test on the loaded
    machine; 6,000 still give a writing phase of program.csv, summary and report that
    the kill 0.05 s after the temporary folder appears falls into (the random-moment
    kills of the slow suite keep the big file)."""
    root, case, _ = setup
    mid = root / "mid.csv"
    _big_cl(mid, int(os.environ.get("PSK_ATOMIC_WRITE_STEPS", "6000")))
    return root, case, mid


def _start(case: Path, big: Path, out: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.Popen([sys.executable, "-m", "psk_verify", "run", str(case), "--toolpath", str(big), "--out", str(out), "--quiet", "--checks", "scene"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _wait_for_tmp(out: Path, proc: subprocess.Popen, timeout: float = 300.0) -> bool:
    """Wait until the temporary folder beside ``out`` appears (writing has started)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if any(p.name.startswith(f".{out.name}.tmp-") for p in out.parent.iterdir()):
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.002)
    return False


def _check_after_kill(out: Path, before: dict[str, str], proc: subprocess.Popen, n_big: int) -> str:
    stdout, stderr = proc.communicate(timeout=120)
    assert "Traceback" not in stderr, stderr
    leftovers = [p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]
    assert not leftovers, f"left beside DIR: {leftovers}"
    now = _snapshot(out)
    if now == before:
        assert proc.returncode in (130, 143), (proc.returncode, stderr)
        return "as before"
    # otherwise it must be complete: every file, the new run's step count
    assert set(now) == set(before), (sorted(now), sorted(before))
    s = json.loads((out / "summary.json").read_text())
    assert s["steps"] == n_big
    with open(out / "program.csv") as fh:
        assert sum(1 for _ in fh) == n_big + 1
    assert proc.returncode in (0, 1, 130, 143), proc.returncode
    return "complete"


def _previous_result(case: Path, out: Path) -> dict[str, str]:
    if out.exists():
        import shutil

        shutil.rmtree(out)
    assert run_main(["run", str(case), "--out", str(out), "--quiet"]).code == 0
    return _snapshot(out)


def _n(big: Path) -> int:
    with open(big) as fh:
        return sum(1 for _ in fh) - 1


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_kill_during_writing_leaves_dir_as_before_or_complete(setup_writing, sig):
    root, case, big = setup_writing
    out = root / f"result-w{int(sig)}"
    before = _previous_result(case, out)
    proc = _start(case, big, out)
    assert _wait_for_tmp(out, proc), "the run ended before it started writing"
    time.sleep(0.05)
    proc.send_signal(sig)
    state = _check_after_kill(out, before, proc, _n(big))
    assert state in ("as before", "complete")


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_kill_during_computation_leaves_dir_as_before(setup, sig):
    root, case, big = setup
    out = root / f"result-c{int(sig)}"
    before = _previous_result(case, out)
    proc = _start(case, big, out)
    time.sleep(2.0)
    assert proc.poll() is None, "the run finished too early to be interrupted"
    assert not any(p.name.startswith(f".{out.name}.tmp-") for p in out.parent.iterdir())
    proc.send_signal(sig)
    assert _check_after_kill(out, before, proc, _n(big)) == "as before"
    assert proc.returncode == 128 + int(sig)


@pytest.mark.slow
@pytest.mark.parametrize("k", range(8))
def test_kill_at_random_moments(setup, k):
    """Kills spread over the whole run (computation, writing, the final move)."""
    root, case, big = setup
    rng = np.random.default_rng(100 + k)
    out = root / f"result-r{k}"
    before = _previous_result(case, out)
    proc = _start(case, big, out)
    if k % 2:
        assert _wait_for_tmp(out, proc)
        time.sleep(rng.uniform(0.0, 4.0))
    else:
        time.sleep(rng.uniform(0.5, 8.0))
    proc.send_signal(signal.SIGINT if k % 4 < 2 else signal.SIGTERM)
    _check_after_kill(out, before, proc, _n(big))


def test_sigkill_leftovers_are_cleaned_by_the_next_run(setup_writing):
    """SIGKILL cannot be caught: DIR stays as before (the move is one rename), the
    temporary folder is left, and the next run beside it removes it."""
    root, case, big = setup_writing
    out = root / "result-k"
    before = _previous_result(case, out)
    proc = _start(case, big, out)
    assert _wait_for_tmp(out, proc)
    # kill once the marker is in: the folder exists a few microseconds before it (killed in
    # that window, the next run removes the empty folder too), and this test checks the marker
    t0 = time.monotonic()
    while not any((p / MARKER).exists() for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.tmp-")):
        assert proc.poll() is None and time.monotonic() - t0 < 60.0
        time.sleep(0.001)
    proc.kill()
    proc.communicate(timeout=60)
    assert _snapshot(out) == before
    stale = [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.tmp-")]
    assert stale and all((p / MARKER).exists() for p in stale)
    assert run_main(["run", str(case), "--out", str(out), "--quiet"]).code == 0
    assert not [p for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")], (proc.pid, stale, os.getpid())
    now = _snapshot(out)
    assert set(now) == set(before) and now["program.csv"] == before["program.csv"]  # the same small case again


# --------------------------------------------------------------------------------------
# --out never deletes what it did not write
# --------------------------------------------------------------------------------------
def test_foreign_folder_is_refused_and_untouched(tmp_path):
    case = write_case(tmp_path / "in", cl_case_data(), rows=small_cl_rows(5))
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    (out / "program.csv").write_text("my own program")
    before = _snapshot(out)
    res = run_main(["run", str(case), "--out", str(out), "--quiet"])
    assert res.code == 2 and str(out) in res.error_lines[0] and "--force" in res.error_lines[0]
    assert _snapshot(out) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in", "mine"]


def test_foreign_file_added_to_a_result_folder_is_refused(tmp_path):
    case = write_case(tmp_path / "in", cl_case_data(), rows=small_cl_rows(5))
    out = tmp_path / "out"
    assert run_main(["run", str(case), "--out", str(out), "--quiet"]).code == 0
    (out / "notes.txt").write_text("mine")
    before = _snapshot(out)
    res = run_main(["run", str(case), "--out", str(out), "--quiet"])
    assert res.code == 2 and "notes.txt" in res.error_lines[0]
    assert _snapshot(out) == before


def test_force_replaces_only_psk_verify_files(tmp_path):
    case = write_case(tmp_path / "in", cl_case_data(), rows=small_cl_rows(5))
    out = tmp_path / "out"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    (out / "sub").mkdir()
    (out / "sub" / "a.txt").write_text("kept")
    assert run_main(["run", str(case), "--out", str(out), "--quiet", "--force"]).code == 0
    assert (out / "thesis.tex").read_text() == "precious" and (out / "sub" / "a.txt").read_text() == "kept"
    for f in ("program.csv", "summary.json", "report.html", MARKER):
        assert (out / f).exists()
    # the folder now holds foreign files: refused again without --force, allowed with it
    assert run_main(["run", str(case), "--out", str(out), "--quiet"]).code == 2
    assert run_main(["run", str(case), "--out", str(out), "--quiet", "--force"]).code == 0
    assert (out / "thesis.tex").read_text() == "precious"


def test_rerun_replaces_a_previous_result_whole(tmp_path):
    """A folder holding only a previous result is replaced as a whole (stale files go)."""
    case = write_case(tmp_path / "in", cl_case_data(), rows=small_cl_rows(5))
    out = tmp_path / "out"
    assert run_main(["run", str(case), "--out", str(out), "--quiet"]).code == 0
    assert run_main(["run", str(case), "--out", str(out), "--quiet", "--format", "json"]).code == 0
    assert sorted(p.name for p in out.iterdir()) == sorted([MARKER, "summary.json"])
    assert oct(out.stat().st_mode & 0o777) == oct(0o777 & ~_umask())


def _umask() -> int:
    m = os.umask(0o022)
    os.umask(m)
    return m


@pytest.mark.parametrize("bad", [".", "/", "file"])
def test_out_that_is_not_a_result_folder(tmp_path, bad, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "file").write_text("x")
    (tmp_path / "other").write_text("y")
    with pytest.raises(InputError):
        check_out_dir(bad)
    case = write_case(tmp_path / "in", cl_case_data(), rows=small_cl_rows(5))
    res = run_main(["run", str(case), "--out", bad, "--quiet"])
    assert res.code == 2
    assert (tmp_path / "file").read_text() == "x"


def test_bad_out_is_refused_before_the_run(tmp_path):
    """A refused --out is exit 2 at once: the toolpath is not even read."""
    case = write_case(tmp_path / "in", cl_case_data(), rows="this is not a CL file")
    out = tmp_path / "foreign"
    out.mkdir()
    (out / "x").write_text("x")
    res = run_main(["run", str(case), "--out", str(out), "--quiet"])
    assert res.code == 2 and "--out" in res.error_lines[0]


def test_stale_cleanup_removes_only_dead_runs_folders(tmp_path):
    """Beside DIR: a dead run's folder (valid marker, or an empty one from a kill while
    the marker was being written) goes; a live run's, or one with a foreign file, stays."""
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True).stdout.strip()
    out = tmp_path / "r"
    a = tmp_path / f".r.tmp-{dead}-aaaa"
    b = tmp_path / f".r.tmp-{dead}-bbbb"
    c = tmp_path / f".r.tmp-{dead}-cccc"
    d = tmp_path / f".r.tmp-{os.getpid()}-dddd"
    e = tmp_path / f".other.tmp-{dead}-eeee"
    for p in (a, b, c, d, e):
        p.mkdir()
    (a / MARKER).write_text("psk_verify result folder\nprogram.csv\n")
    (a / "program.csv").write_text("x")
    (b / MARKER).write_text("")  # killed while writing the marker
    (c / "thesis.tex").write_text("not ours")
    (d / MARKER).write_text("psk_verify result folder\n")
    from psk_verify.io.outfolder import clean_stale

    clean_stale(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted([c.name, d.name, e.name])
