"""Operating-system errors, lost user files and signals around the outputs (issue 18),
and the CLI's habits (issue 17): every failure is one line and exit 2, the previous
result stays as it was, no temporary file is left, and nothing psk_verify did not
write is ever replaced or deleted.

Failures are injected (the file-system calls of a run are counted and call number k
fails with a chosen errno: hypothesis picks k and the errno), and also made real as
root: a read-only and a full tmpfs, a mount point.
"""
from __future__ import annotations

import builtins
import contextlib
import errno
import hashlib
import io
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from psk_verify.io import outfolder
from psk_verify.report import outputs
from psk_verify.io.outfolder import MARKER

from .helpers.fuzzing import REPO, cl_case_data, run_main, small_cl_rows, write_case

FAST = settings(max_examples=int(os.environ.get("PSK_OS_EXAMPLES", "40")), deadline=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture], print_blob=True)
ERRNOS = [errno.ENOSPC, errno.EROFS, errno.EACCES, errno.ENAMETOOLONG, errno.EBUSY, errno.EIO, errno.EDQUOT, errno.EPERM]
ALL_OUTPUTS = ["machined.stl", "program.csv", "report.html", "summary.json"]


def _snapshot(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir()) if p.is_file()}


def _one_error_line(res) -> str:
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("psk-verify: error: "), res.stderr
    assert "Traceback" not in res.stderr
    return lines[0]


def _nothing_beside(out: Path) -> list[str]:
    """Temporary files or folders of psk_verify beside ``out`` (or inside it)."""
    beside = [p.name for p in out.parent.iterdir() if p.name.startswith(f".{out.name}.")]
    inside = [p.name for p in out.iterdir() if ".tmp-" in p.name or p.name.endswith(".part")] if out.is_dir() else []
    return beside + inside


# --------------------------------------------------------------------------------------
# fault injection: count the run's file-system calls, fail number k
# --------------------------------------------------------------------------------------
class Faults:
    """Counts the writing file-system calls made under ``root`` (mkdir, opening for
    writing, the first write of each such file, chmod, rename, replace, the
    RENAME_EXCHANGE, unlink, rmdir) and makes call number ``fail_at`` raise
    ``OSError(err)``, once. Calls with a ``dir_fd`` (shutil.rmtree) count as under root."""

    def __init__(self, root: Path, fail_at: int | None = None, err: int = errno.ENOSPC):
        self.root = os.path.realpath(root)
        self.fail_at, self.err = fail_at, err
        self.calls: list[tuple[str, str]] = []
        self.failed: tuple[str, str] | None = None
        self.fds: set[int] = set()

    def _under(self, path, kw) -> bool:
        if isinstance(path, int):
            return path in self.fds
        if kw.get("dir_fd") is not None:
            return True
        try:
            return os.path.realpath(os.fsdecode(path)).startswith(self.root)
        except (TypeError, ValueError):
            return False

    def _name(self, path) -> str:
        """The path relative to root, temporary names' random parts as ``*``: the same
        step has the same name in every run."""
        if isinstance(path, int):
            return "<fd>"
        s = os.fsdecode(path)
        if os.path.isabs(s):
            s = os.path.relpath(os.path.realpath(s), self.root)
        s = re.sub(r"\.tmp-\d+-[a-z0-9_]{8}", ".tmp-*", s)
        return re.sub(r"(^|/)(\.[^/]+?\.)[a-z0-9_]{8}(\.part)?$", r"\1\2*\3", s)

    def hit(self, kind: str, path, kw=None) -> None:
        if not self._under(path, kw or {}):
            return
        k = len(self.calls)
        self.calls.append((kind, self._name(path)))
        if k == self.fail_at:
            self.failed = self.calls[-1]
            raise OSError(self.err, os.strerror(self.err), str(path))

    def install(self, monkeypatch) -> "Faults":
        real = {n: getattr(os, n) for n in ("mkdir", "open", "rename", "replace", "chmod", "unlink", "rmdir")}
        real_open = io.open
        real_exchange = outfolder._exchange
        faults = self

        def simple(name):
            def f(path, *a, **kw):
                faults.hit(name, path, kw)
                return real[name](path, *a, **kw)
            return f

        def two(name):
            def f(src, dst, *a, **kw):
                faults.hit(name, dst, kw)
                return real[name](src, dst, *a, **kw)
            return f

        def os_open(path, flags, *a, **kw):
            writing = flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT)
            if writing:
                faults.hit("open", path, kw)
            fd = real["open"](path, flags, *a, **kw)
            if writing and faults._under(path, kw):
                faults.fds.add(fd)
            return fd

        class Writes:  # a file whose first write can fail (ENOSPC is met at write time)
            def __init__(self, f, path):
                self._f, self._path, self._first = f, path, True

            def write(self, data):
                if self._first:
                    self._first = False
                    faults.hit("write", self._path)
                return self._f.write(data)

            def __getattr__(self, n):
                return getattr(self._f, n)

            def __enter__(self):
                self._f.__enter__()
                return self

            def __exit__(self, *a):
                return self._f.__exit__(*a)

            def __iter__(self):
                return iter(self._f)

        def io_open(file, mode="r", *a, **kw):
            if any(c in mode for c in "wax+"):
                faults.hit("open", file, {})
                f = real_open(file, mode, *a, **kw)
                return Writes(f, file) if faults._under(file, {}) else f
            return real_open(file, mode, *a, **kw)

        def exchange(a, b):
            faults.hit("exchange", b)
            return real_exchange(a, b)

        for name in ("mkdir", "chmod", "unlink", "rmdir"):
            monkeypatch.setattr(os, name, simple(name))
        for name in ("rename", "replace"):
            monkeypatch.setattr(os, name, two(name))
        monkeypatch.setattr(os, "open", os_open)
        monkeypatch.setattr(io, "open", io_open)
        monkeypatch.setattr(builtins, "open", io_open)
        monkeypatch.setattr(outfolder, "_exchange", exchange)
        return self


@contextlib.contextmanager
def faults_installed(root: Path, fail_at=None, err=errno.ENOSPC):
    mp = pytest.MonkeyPatch()
    try:
        yield Faults(root, fail_at, err).install(mp)
    finally:
        mp.undo()


@pytest.fixture(scope="module")
def prepared(tmp_path_factory):
    """A case, a previous result (7 steps) and the CL file of the new run (9 steps)."""
    root = tmp_path_factory.mktemp("faults")
    case = write_case(root / "in", cl_case_data(), rows=small_cl_rows(7))
    new_cl = root / "in" / "new.csv"
    new_cl.write_text("x,y,z,i,j,k\n" + "\n".join(",".join(repr(float(v)) for v in r) for r in small_cl_rows(9)) + "\n")
    previous = root / "previous"
    assert run_main(["run", case, "--out", previous, "--quiet"]).code == 0
    return root, case, new_cl, previous


def _fresh(prepared, extra: dict[str, str] | None = None) -> tuple[Path, Path]:
    root = prepared[0]
    work = Path(tempfile.mkdtemp(dir=root, prefix="w"))
    out = work / "out"
    shutil.copytree(prepared[3], out)
    for name, text in (extra or {}).items():
        (out / name).write_text(text)
    return work, out


def _clean_calls(prepared, argv_extra=(), extra=None) -> list[tuple[str, str]]:
    work, out = _fresh(prepared, extra)
    with faults_installed(work) as f:
        res = run_main(["run", prepared[1], "--toolpath", prepared[2], "--out", out, "--quiet", *argv_extra])
    assert res.code == 0, res.stderr
    shutil.rmtree(work)
    return f.calls


@pytest.fixture(scope="module")
def swap_calls(prepared):
    calls = _clean_calls(prepared)
    kinds = [k for k, _ in calls]
    assert {"mkdir", "open", "write", "chmod", "exchange", "unlink", "rmdir"} <= set(kinds), kinds
    return calls


def test_injector_counts_the_same_calls_twice(prepared, swap_calls):
    """The injection is deterministic: the calls of a clean run are the same each time,
    so that 'call number k' names the same step in every example."""
    assert _clean_calls(prepared) == swap_calls


@FAST
@given(data=st.data())
def test_any_failing_file_system_call_is_one_line_and_leaves_the_previous_result(prepared, swap_calls, data):
    """Call k of the run's writing calls fails with errno e: before or at the final move
    it is exit 2, one line naming the folder and the reason, DIR byte for byte as it
    was; after it (removing the old copy) the new result stands, exit 0. Nothing is
    left beside DIR either way."""
    k = data.draw(st.integers(0, len(swap_calls) - 1), label="failing call")
    err = data.draw(st.sampled_from(ERRNOS), label="errno")
    work, out = _fresh(prepared)
    before = _snapshot(out)
    with faults_installed(work, k, err) as f:
        res = run_main(["run", prepared[1], "--toolpath", prepared[2], "--out", out, "--quiet"])
    assert f.failed == swap_calls[k], (f.failed, swap_calls[k])
    move = next(i for i, (kind, _) in enumerate(swap_calls) if kind == "exchange")
    if k <= move:
        assert res.code == 2, (swap_calls[k], res)
        line = _one_error_line(res)
        assert str(out) in line and os.strerror(err) in line and errno.errorcode[err] in line, line
        assert _snapshot(out) == before
    else:
        assert res.code == 0, (swap_calls[k], res)
        assert json.loads((out / "summary.json").read_text())["steps"] == 9
        assert sorted(_snapshot(out)) == sorted([MARKER, "program.csv", "report.html", "summary.json"])
    assert _nothing_beside(out) == []
    assert sorted(p.name for p in work.iterdir()) == ["out"]
    shutil.rmtree(work)


@FAST
@given(data=st.data())
def test_any_failing_call_under_force_never_touches_the_users_files(prepared, data):
    """``--force`` into a result folder holding a user's file: whichever call fails, the
    user's file is intact, each psk_verify file is whole (the old or the new one), one
    line on exit 2, nothing left beside."""
    calls = _CALLS_FORCE.setdefault("calls", _clean_calls(prepared, ["--force"], {"thesis.tex": "precious"}))
    k = data.draw(st.integers(0, len(calls) - 1), label="failing call")
    err = data.draw(st.sampled_from(ERRNOS), label="errno")
    work, out = _fresh(prepared, {"thesis.tex": "precious"})
    before = _snapshot(out)
    with faults_installed(work, k, err) as f:
        res = run_main(["run", prepared[1], "--toolpath", prepared[2], "--out", out, "--quiet", "--force"])
    assert f.failed == calls[k]
    assert res.code in (0, 2), res
    if res.code == 2:
        _one_error_line(res)
    assert (out / "thesis.tex").read_text() == "precious"
    now = _snapshot(out)
    new = {}
    for name in ("program.csv", "summary.json", "report.html"):
        assert name in now, sorted(now)
        if now[name] != before[name]:
            new[name] = now[name]
    if "summary.json" in new:  # a replaced file is a complete one of the new run
        assert json.loads((out / "summary.json").read_text())["steps"] == 9
    if "program.csv" in new:
        assert len((out / "program.csv").read_text().splitlines()) == 10
    assert _nothing_beside(out) == []
    shutil.rmtree(work)


_CALLS_FORCE: dict = {}


@pytest.fixture(scope="module")
def cut_result(prepared):
    """A result with the cut (machined.stl, the report's meshes), computed once."""
    from psk_verify.io.case import load_case
    from psk_verify.verify import verify

    return verify(load_case(prepared[1]))


@settings(max_examples=int(os.environ.get("PSK_OS_EXAMPLES", "40")) // 2, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_write_outputs_with_the_cut_fails_cleanly_at_any_call(prepared, cut_result, data):
    """The same property for every output, machined.stl and the report included, at
    the library level: :class:`OutputError` (one line) with DIR as it was, or done."""
    from psk_verify.errors import OutputError

    work = Path(tempfile.mkdtemp(dir=prepared[0], prefix="c"))
    out = work / "out"
    calls = _CALLS_CUT.get("calls")
    if calls is None:
        outputs.write_outputs(cut_result, out)
        shutil.rmtree(out)
        outputs.write_outputs(cut_result, out, formats=("json",))  # the previous result
        with faults_installed(work) as f:
            outputs.write_outputs(cut_result, out)
        calls = _CALLS_CUT["calls"] = f.calls
        assert any(p.endswith("machined.stl") for _, p in calls)
        outputs.write_outputs(cut_result, out, formats=("json",))
    else:
        outputs.write_outputs(cut_result, out, formats=("json",))
    before = _snapshot(out)
    k = data.draw(st.integers(0, len(calls) - 1), label="failing call")
    err = data.draw(st.sampled_from(ERRNOS), label="errno")
    with faults_installed(work, k, err) as f:
        try:
            outputs.write_outputs(cut_result, out)
            raised = None
        except OutputError as exc:
            raised = str(exc)
    assert f.failed == calls[k]
    move = next(i for i, (kind, _) in enumerate(calls) if kind == "exchange")
    if k <= move:
        assert raised is not None and "\n" not in raised and os.strerror(err) in raised
        assert _snapshot(out) == before
    else:
        assert raised is None
        assert sorted(_snapshot(out)) == sorted([MARKER, *ALL_OUTPUTS])
    assert _nothing_beside(out) == []
    shutil.rmtree(work)


_CALLS_CUT: dict = {}


# --------------------------------------------------------------------------------------
# a user's file is never lost
# --------------------------------------------------------------------------------------
def test_file_saved_into_out_during_the_run_is_kept(prepared, monkeypatch):
    """A file saved into DIR while the outputs are written: the final check sees it,
    the folder is not replaced (exit 2, one line naming it), everything as it was."""
    work, out = _fresh(prepared)
    before = _snapshot(out)
    real = outputs.write_program_csv

    def while_writing(result, stream):
        (out / "notes.txt").write_text("saved meanwhile")
        return real(result, stream)

    monkeypatch.setattr(outputs, "write_program_csv", while_writing)
    res = run_main(["run", prepared[1], "--toolpath", prepared[2], "--out", out, "--quiet"])
    assert res.code == 2 and "notes.txt" in _one_error_line(res)
    assert (out / "notes.txt").read_text() == "saved meanwhile"
    before["notes.txt"] = _snapshot(out)["notes.txt"]
    assert _snapshot(out) == before and _nothing_beside(out) == []


@pytest.mark.parametrize("exchange", ["renameat2", "two renames"])
def test_file_saved_after_the_last_check_is_moved_into_the_new_result(prepared, monkeypatch, exchange):
    """The narrowest window: a file saved between the final check and the move. The
    old folder is then removed only as far as its marker lists it; the file is moved
    into the new DIR, which is complete (exit 0), and nothing is left beside."""
    work, out = _fresh(prepared)
    real = outfolder._exchange

    def late(a, b):
        (out / "late.txt").write_text("just in time")
        if exchange == "two renames":
            raise OSError(errno.EINVAL, os.strerror(errno.EINVAL))
        return real(a, b)

    monkeypatch.setattr(outfolder, "_exchange", late)
    res = run_main(["run", prepared[1], "--toolpath", prepared[2], "--out", out, "--quiet"])
    assert res.code == 0, res.stderr
    assert (out / "late.txt").read_text() == "just in time"
    assert json.loads((out / "summary.json").read_text())["steps"] == 9
    assert sorted(outfolder.written_outputs(out)) == ["program.csv", "report.html", "summary.json"]
    assert _nothing_beside(out) == []


@pytest.mark.parametrize("name", ["program.csv", "report.html", "summary.json"])
@pytest.mark.parametrize("kind", ["file", "folder"])
def test_force_never_replaces_a_users_file_bearing_an_output_name(tmp_path, name, kind):
    """The user's own program.csv (or a folder of that name) in DIR: refused even under
    --force, before the run, untouched."""
    case = write_case(tmp_path / "in", cl_case_data(), rows=small_cl_rows(5))
    out = tmp_path / "mine"
    out.mkdir()
    (out / "thesis.tex").write_text("precious")
    if kind == "file":
        (out / name).write_text("my own")
    else:
        (out / name).mkdir()
        (out / name / "inside.txt").write_text("mine")
    res = run_main(["run", case, "--out", out, "--quiet", "--force"])
    line = _one_error_line(res)
    assert res.code == 2 and name in line and "--force" in line
    assert (out / "thesis.tex").read_text() == "precious"
    assert (out / name).read_text() == "my own" if kind == "file" else (out / name / "inside.txt").read_text() == "mine"
    assert sorted(p.name for p in out.iterdir()) == sorted(["thesis.tex", name])


def test_input_cl_file_named_like_an_output_is_never_replaced(tmp_path):
    """The input CL file is DIR/program.csv (no marker): refused under --force."""
    out = tmp_path / "job"
    case = write_case(out, cl_case_data("program.csv"), rows=small_cl_rows(5), cl_name="program.csv")
    before = _snapshot(out)
    res = run_main(["run", case, "--out", out, "--quiet", "--force"])
    assert res.code == 2 and "program.csv" in _one_error_line(res)
    assert _snapshot(out) == before


def test_an_input_inside_a_previous_result_is_never_replaced(prepared):
    """``--toolpath DIR/program.csv`` of a previous result in DIR (listed in its marker:
    the swap would replace it): refused, exit 2, before the toolpath is read."""
    work, out = _fresh(prepared)
    before = _snapshot(out)
    res = run_main(["run", prepared[1], "--toolpath", out / "program.csv", "--out", out, "--quiet"])
    line = _one_error_line(res)
    assert res.code == 2 and "input file is never an output" in line and "program.csv" in line
    assert _snapshot(out) == before


def test_force_beside_a_case_file_writes_and_leaves_it(tmp_path):
    """--force into the case's own folder: the outputs are written, the inputs stay."""
    out = tmp_path / "job"
    case = write_case(out, cl_case_data(), rows=small_cl_rows(5))
    before = _snapshot(out)
    res = run_main(["run", case, "--out", out, "--quiet", "--force"])
    assert res.code == 0, res.stderr
    now = _snapshot(out)
    assert {k: now[k] for k in before} == before
    assert sorted(set(now) - set(before)) == sorted([MARKER, "program.csv", "report.html", "summary.json"])


@pytest.mark.parametrize("spelling", [".", "..", "here"])
def test_out_is_never_the_working_folder_or_one_holding_it(tmp_path, monkeypatch, spelling):
    """``--out .`` in an empty working folder (or its parent, or its own path) is
    refused: replacing it would leave the shell in a deleted folder."""
    here = tmp_path / "here"
    here.mkdir()
    case = write_case(tmp_path / "in", cl_case_data(), rows=small_cl_rows(5))
    monkeypatch.chdir(here)
    inode = os.stat(here).st_ino
    res = run_main(["run", case, "--out", here if spelling == "here" else spelling, "--quiet"])
    assert res.code == 2 and "working folder" in _one_error_line(res)
    assert os.stat(here).st_ino == inode and list(here.iterdir()) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["here", "in"]


# --------------------------------------------------------------------------------------
# refused before the run: one line, at once
# --------------------------------------------------------------------------------------
def _refused_quickly(tmp_path, out, *extra) -> str:
    """Exit 2 naming --out's problem, though the CL file is garbage: --out was checked first."""
    case = write_case(tmp_path / "in", cl_case_data(), rows="this is not a CL file")
    t0 = time.monotonic()
    res = run_main(["run", case, "--out", out, "--quiet", *extra])
    assert time.monotonic() - t0 < 10
    assert res.code == 2
    return _one_error_line(res)


@pytest.mark.parametrize("n", [234, 256, 300])
def test_out_name_too_long_is_refused_before_the_run(tmp_path, n):
    """NAME_MAX is 255 bytes; the temporary folder adds 22: a name of 234+ bytes is refused
    at once (before: found after the whole run, a traceback). Non-ASCII counts in bytes."""
    name = ("é" * (n // 2)) + ("x" * (n % 2))
    assert len(os.fsencode(name)) == n
    line = _refused_quickly(tmp_path, tmp_path / name)
    assert f"{n} bytes" in line
    assert sorted(p.name for p in tmp_path.iterdir()) == ["in"]


def test_longest_accepted_out_name_is_written(tmp_path):
    name = "r" * (255 - outfolder._TMP_EXTRA)
    case = write_case(tmp_path / "in", cl_case_data(), rows=small_cl_rows(5))
    res = run_main(["run", case, "--out", tmp_path / name, "--quiet"])
    assert res.code == 0, res.stderr
    assert (tmp_path / name / "summary.json").exists() and _nothing_beside(tmp_path / name) == []


def test_out_below_a_regular_file_is_refused_before_the_run(tmp_path):
    (tmp_path / "afile").write_text("x")
    line = _refused_quickly(tmp_path, tmp_path / "afile" / "sub" / "out")
    assert "not a folder" in line and "afile" in line
    assert (tmp_path / "afile").read_text() == "x"


def test_out_with_a_nul_byte_is_refused(tmp_path):
    assert "NUL" in _refused_quickly(tmp_path, "out\x00x")


def test_mount_point_is_refused_before_the_run(tmp_path, monkeypatch):
    """A mount point cannot be renamed: refused at once (here the check is injected;
    the test below mounts a real tmpfs)."""
    out = tmp_path / "mnt"
    out.mkdir()
    real = os.path.ismount
    monkeypatch.setattr(os.path, "ismount", lambda p: os.path.realpath(p) == os.path.realpath(out) or real(p))
    assert "mount point" in _refused_quickly(tmp_path, out)


def _mount(target: Path, options: str) -> None:
    target.mkdir(parents=True, exist_ok=True)
    p = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(target)], capture_output=True, text=True)
    assert p.returncode == 0, f"mount -t tmpfs -o {options}: {p.stderr.strip()} (these tests need root)"


def _umount(target: Path) -> None:
    subprocess.run(["umount", str(target)], capture_output=True)


needs_root = pytest.mark.skipif(os.geteuid() != 0, reason="mounting a tmpfs needs root")


@needs_root
def test_real_file_systems_read_only_full_and_a_mount_point(tmp_path):
    """As root: an empty tmpfs mount point as --out, --out on a read-only tmpfs (both
    refused before the run), and a full 64 KiB tmpfs (ENOSPC while writing: one line,
    the previous result intact, no temporary folder left)."""
    case = write_case(tmp_path / "in", cl_case_data(), rows=small_cl_rows(7))
    mnt, ro, full = tmp_path / "mnt", tmp_path / "ro", tmp_path / "full"
    try:
        _mount(mnt, "size=1m")
        res = run_main(["run", case, "--out", mnt, "--quiet"])
        assert res.code == 2 and "mount point" in _one_error_line(res) and list(mnt.iterdir()) == []

        _mount(ro, "ro,size=1m")
        res = run_main(["run", case, "--out", ro / "result", "--quiet"])
        assert res.code == 2 and "read-only file system" in _one_error_line(res)

        _mount(full, "size=64k")
        out = full / "result"
        assert run_main(["run", case, "--out", out, "--quiet", "--format", "json"]).code == 0
        before = _snapshot(out)
        res = run_main(["run", case, "--out", out, "--quiet"])  # report.html alone is > 5 MB
        line = _one_error_line(res)
        assert res.code == 2 and "No space left on device" in line and "as it was" in line
        assert _snapshot(out) == before and _nothing_beside(out) == []
        assert sorted(p.name for p in full.iterdir()) == ["result"]
    finally:
        for m in (mnt, ro, full):
            _umount(m)


# --------------------------------------------------------------------------------------
# the scene subcommand's output file
# --------------------------------------------------------------------------------------
CAP = REPO / "cases" / "paper-ellipsoid-cap.toml"


def test_scene_out_in_a_missing_folder_is_created_and_no_part_is_left(tmp_path):
    out = tmp_path / "views" / "deep" / "s.stl"
    res = run_main(["scene", CAP, "--step", 3, "--out", out])
    assert res.code == 0, res.stderr
    assert out.stat().st_size > 84 and sorted(p.name for p in out.parent.iterdir()) == ["s.stl"]


@pytest.mark.parametrize("where", ["below a file", "a folder", "too long"])
def test_scene_bad_out_is_one_line_before_the_work(tmp_path, where):
    (tmp_path / "afile").write_text("x")
    (tmp_path / "d.glb").mkdir()
    out = {"below a file": tmp_path / "afile" / "s.glb", "a folder": tmp_path / "d.glb", "too long": tmp_path / ("s" * 250 + ".glb")}[where]
    res = run_main(["scene", CAP, "--out", out])
    assert res.code == 2 and "--out" in _one_error_line(res)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "d.glb"] and list((tmp_path / "d.glb").iterdir()) == []


@pytest.mark.parametrize("err", [errno.ENOSPC, errno.EROFS, errno.EACCES])
def test_scene_write_failure_is_one_line_and_leaves_no_part(tmp_path, err):
    out = tmp_path / "s.glb"
    out.write_bytes(b"previous")
    with faults_installed(tmp_path) as f:  # count, then fail each call in turn
        assert run_main(["scene", CAP, "--out", out]).code == 0
    n = len(f.calls)
    assert [k for k, _ in f.calls] == ["open", "open", "write", "chmod", "replace"], f.calls
    for k in range(n):
        out.write_bytes(b"previous")
        with faults_installed(tmp_path, k, err):
            res = run_main(["scene", CAP, "--out", out])
        assert res.code == 2 and os.strerror(err) in _one_error_line(res)
        assert out.read_bytes() == b"previous" and sorted(p.name for p in tmp_path.iterdir()) == ["s.glb"]


# --------------------------------------------------------------------------------------
# signals: the workers end quietly, the parent says one line
# --------------------------------------------------------------------------------------
def _children(pid: int) -> list[int]:
    try:
        return [int(x) for x in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def _descendants(pid: int) -> list[int]:
    """Every process below ``pid``: the cut's workers are children of the fork server, a
    child of the run (psk_verify.parallel.worker_pool), beside the resource tracker."""
    out, todo = [], _children(pid)
    while todo:
        c = todo.pop()
        out.append(c)
        todo += _children(c)
    return out


@pytest.mark.parametrize("sig,to", [(signal.SIGINT, "group"), (signal.SIGTERM, "group"), (signal.SIGTERM, "parent"),
                                    (signal.SIGHUP, "group")],
                         ids=["ctrl-c", "sigterm-group", "sigterm-parent", "sighup-group"])
def test_signal_during_the_cut_is_one_line_and_no_worker_traceback(tmp_path, sig, to):
    """Ctrl-C (SIGINT to the whole process group, as a terminal sends it) or SIGTERM
    while the cut's worker processes run: exactly one line on stderr, exit 128 + signal,
    every worker gone, nothing written (before: ~50 lines of worker tracebacks)."""
    out = tmp_path / "o"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    p = subprocess.Popen([sys.executable, "-m", "psk_verify", "run", str(CAP), "--out", str(out), "--quiet"], env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        t0 = time.monotonic()
        # a worker: a grandchild (forked by the fork server, the run's child)
        while not any(_children(c) for c in _children(p.pid)) and p.poll() is None and time.monotonic() - t0 < 300:
            time.sleep(0.02)
        assert any(_children(c) for c in _children(p.pid)), "the cut's workers never started"
        time.sleep(0.3)
        workers = _descendants(p.pid)  # the workers, the fork server, the resource tracker
        assert len(workers) >= 3, workers
        if to == "group":
            os.killpg(p.pid, sig)
        else:
            p.send_signal(sig)
        stdout, stderr = p.communicate(timeout=120)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 128 + int(sig), (p.returncode, stderr)
    lines = [ln for ln in stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("psk-verify: interrupted"), stderr
    deadline = time.monotonic() + 10
    while any(Path(f"/proc/{w}").exists() and "zombie" not in Path(f"/proc/{w}/status").read_text() for w in workers if Path(f"/proc/{w}/status").exists()) and time.monotonic() < deadline:
        time.sleep(0.05)
    alive = [w for w in workers if Path(f"/proc/{w}/status").exists() and "zombie" not in Path(f"/proc/{w}/status").read_text()]
    assert not alive, alive
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == []


# --------------------------------------------------------------------------------------
# CLI habits (issue 17)
# --------------------------------------------------------------------------------------
def test_version_prints_the_package_version():
    from psk_verify import __version__

    res = run_main(["--version"])
    assert res.code == 0 and res.stdout.strip() == f"psk-verify {__version__}"


@pytest.mark.parametrize("argv", [["--help"], ["run", "--help"], ["scene", "--help"], ["sweep", "--help"]])
def test_help_states_exit_codes_environment_and_examples(argv):
    res = run_main(argv)
    assert res.code == 0
    text = res.stdout
    assert "exit status:" in text and "examples:" in text
    for code in ("0", "2", "130"):
        assert re.search(rf"^\s+{code}\s", text, re.M), (code, text)
    if argv[0] != "scene":
        assert re.search(r"^\s+1\s", text, re.M) and "PSK_VERIFY_THREADS" in text
    assert re.search(r"psk-verify (run|scene|sweep) \S+", text)


def _readme_command_line() -> str:
    text = (REPO / "README.md").read_text()
    i = text.index("## Command line")
    return text[i:text.index("\n## ", i + 1)]


def test_readme_documents_every_subcommand_and_option():
    """Every subcommand, each of its options, every exit status and the environment
    variable appear in the README's Command line section (read from the parser)."""
    import argparse

    from psk_verify.cli import build_parser

    section = _readme_command_line()
    parser = build_parser()
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert sorted(subs.choices) == ["run", "scene", "sweep", "workspace"]
    for name, sp in subs.choices.items():
        assert f"psk-verify {name}" in section, name
        for action in sp._actions:
            for opt in action.option_strings:
                if opt not in ("-h", "--help"):
                    assert re.search(rf"psk-verify {name}[^\n]*(\n[ \t]+[^\n]*)*{re.escape(opt)}\b", section), (name, opt)
    for opt in ("--version", "--help", "PSK_VERIFY_THREADS", "130", "143"):
        assert opt in section, opt


@pytest.mark.parametrize("formats,checks", [((), "none"), (("json",), "none"), (("csv", "html"), "none"), (("json", "stl"), "none"),
                                            ((), "scene,cut"), (("stl",), "cut"), (("html", "json"), "cut")])
def test_console_lists_exactly_the_outputs_written(tmp_path, formats, checks):
    """The console's outputs line names exactly the files in DIR (``--format json``
    used to list all four; ``machined.stl`` only when the cut ran)."""
    case = write_case(tmp_path / "in", cl_case_data(), rows=small_cl_rows(5))
    out = tmp_path / "o"
    argv = ["run", case, "--out", out, "--checks", checks]
    for f in formats:
        argv += ["--format", f]
    res = run_main(argv, checks=None)
    assert res.code == 0, res.stderr
    listed = re.search(r"^  outputs: (.*)/ \((.*)\)$", res.stdout, re.M)
    assert listed and Path(listed.group(1)) == out
    named = [x for x in listed.group(2).split(", ") if x]
    on_disk = sorted(p.name for p in out.iterdir() if p.name != MARKER)
    assert sorted(named) == on_disk
    expected = {"json": "summary.json", "csv": "program.csv", "html": "report.html", "stl": "machined.stl"}
    want = {expected[f] for f in (formats or expected)} - (set() if "cut" in checks else {"machined.stl"})
    assert set(on_disk) == want


def test_any_other_os_error_reaching_the_cli_is_one_line(tmp_path, monkeypatch):
    """The CLI's last net: an OSError no reader or writer turned into a message (here
    injected into the pipeline) is one line naming its file, exit 2, no traceback."""
    from psk_verify import verify as verify_module

    def broken(*a, **k):
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), "/some/where/mesh.stl")

    monkeypatch.setattr(verify_module, "verify", broken)
    case = write_case(tmp_path / "in", cl_case_data(), rows=small_cl_rows(5))
    res = run_main(["run", case, "--out", tmp_path / "o", "--quiet"])
    line = _one_error_line(res)
    assert res.code == 2 and "/some/where/mesh.stl" in line and "Permission denied" in line
    assert not (tmp_path / "o").exists()


def test_blocks_not_started_are_dropped_after_an_error():
    """Ctrl-C or an error in one block of the thread pool: the blocks not yet started
    are cancelled, not run to the end before the error reaches the caller."""
    import threading

    from psk_verify.parallel import for_blocks

    ran = []
    lock = threading.Lock()

    def fn(a, b):
        with lock:
            ran.append(a)
        if a == 0:
            raise KeyboardInterrupt
        time.sleep(0.01)

    with pytest.raises(KeyboardInterrupt):
        for_blocks(fn, 400, 1, threads=2)
    time.sleep(1.0)  # uncancelled, the other thread would run ~100 more blocks meanwhile
    assert len(ran) < 10, len(ran)
