"""The one atomic file writer (issue 12, plan §4.4): :func:`psk_verify.io.atomic.write_atomic`.

Checked from the outside, by what is on disk: a failure at any point leaves the target
as it was and no temporary sibling; the permissions follow the umask; two writers of
one path never mix their bytes, and a reader never sees a partial file.
"""
from __future__ import annotations

import os
import threading
import time

import pytest

from psk_verify.io.atomic import write_atomic


def _entries(folder):
    return sorted(p.name for p in folder.iterdir())


class Boom(Exception):
    pass


@pytest.mark.parametrize("exc", [Boom, OSError, KeyboardInterrupt])
@pytest.mark.parametrize("before", [None, "the previous file\n"])
def test_a_failure_mid_write_leaves_no_file_and_no_temporary(tmp_path, exc, before):
    target = tmp_path / "report.html"
    if before is not None:
        target.write_text(before)

    def write(fh):
        fh.write("half of the new")
        fh.flush()  # the bytes are on disk in the sibling when it fails
        assert len(_entries(tmp_path)) == (2 if before is not None else 1)
        raise exc("disk on fire")

    with pytest.raises(exc):
        write_atomic(target, write)
    if before is None:
        assert _entries(tmp_path) == []
    else:
        assert _entries(tmp_path) == ["report.html"] and target.read_text() == before


def test_a_failing_rename_leaves_the_target_and_no_temporary(tmp_path, monkeypatch):
    target = tmp_path / "a.glb"
    target.write_bytes(b"old")
    real = os.replace

    def replace(src, dst, *a, **kw):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(OSError):
        write_atomic(target, lambda fh: fh.write(b"new"), binary=True)
    monkeypatch.setattr(os, "replace", real)
    assert _entries(tmp_path) == ["a.glb"] and target.read_bytes() == b"old"


def test_text_is_utf8_with_newline_line_ends_and_binary_is_bytes(tmp_path):
    p = write_atomic(tmp_path / "t.txt", lambda fh: fh.write("é\nb\n"))
    assert p == tmp_path / "t.txt" and p.read_bytes() == "é\nb\n".encode("utf-8")
    b = write_atomic(tmp_path / "b.bin", lambda fh: fh.write(bytes(range(256))), binary=True)
    assert b.read_bytes() == bytes(range(256))
    assert _entries(tmp_path) == ["b.bin", "t.txt"]


@pytest.mark.parametrize("mask", [0o022, 0o027, 0o002, 0o077])
def test_permissions_follow_the_umask(tmp_path, mask):
    old = os.umask(mask)
    try:
        p = write_atomic(tmp_path / f"m{mask:o}.html", lambda fh: fh.write("x"))
    finally:
        os.umask(old)
    assert p.stat().st_mode & 0o777 == 0o666 & ~mask


def test_replacing_an_existing_file_gives_the_umask_permissions_not_the_old_ones(tmp_path):
    p = tmp_path / "r.html"
    p.write_text("old")
    os.chmod(p, 0o600)
    old = os.umask(0o022)
    try:
        write_atomic(p, lambda fh: fh.write("new"))
    finally:
        os.umask(old)
    assert p.read_text() == "new" and p.stat().st_mode & 0o777 == 0o644


def test_two_concurrent_writers_never_interleave(tmp_path):
    """Two threads write the same path over and over, each a file of one repeated
    letter written in many small pieces (yielding between them); a third reads it
    meanwhile. Every read, and the final file, is one writer's whole file."""
    target = tmp_path / "shared.txt"
    size, piece, rounds = 1 << 18, 1 << 12, 12
    errors: list[BaseException] = []
    done = threading.Event()

    def writer(letter):
        def write(fh):
            chunk = letter * piece
            for _ in range(size // piece):
                fh.write(chunk)
                time.sleep(0)  # let the other writer run between our pieces
        try:
            for _ in range(rounds):
                write_atomic(target, write)
        except BaseException as e:  # pragma: no cover - reported below
            errors.append(e)

    seen: set[str] = set()

    def reader():
        while not done.is_set():
            try:
                text = target.read_text()
            except FileNotFoundError:
                continue
            seen.add(text[:1])
            assert len(text) == size and text == text[0] * size, "a reader saw a mixed or partial file"

    threads = [threading.Thread(target=writer, args=(c,)) for c in "ab"]
    r = threading.Thread(target=lambda: _record(reader, errors))
    r.start()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    done.set()
    r.join()
    assert not errors, errors
    final = target.read_text()
    assert len(final) == size and final in ("a" * size, "b" * size)
    assert _entries(tmp_path) == ["shared.txt"]  # no sibling left by either
    assert seen  # the reader did read while they wrote


def _record(fn, errors):
    try:
        fn()
    except BaseException as e:
        errors.append(e)


@pytest.mark.parametrize("proc", [True, False], ids=["/proc/self/status", "os.umask under a lock"])
def test_current_umask_reads_the_umask_and_leaves_it(monkeypatch, proc):
    from psk_verify.io import atomic

    if not proc:
        def no_proc(*a, **kw):
            raise OSError("no /proc here")
        monkeypatch.setattr(atomic, "open", no_proc, raising=False)
    old = os.umask(0o037)
    try:
        assert atomic.current_umask() == 0o037
        assert os.umask(0o037) == 0o037  # unchanged by reading it
    finally:
        os.umask(old)


def test_write_cl_file_is_atomic_and_leaves_nothing_on_failure(tmp_path, monkeypatch):
    """write_cl_file goes through write_atomic: a failure mid-write keeps the old file
    and leaves no temporary (the old fixed ``NAME.part`` did both wrong)."""
    import numpy as np

    from psk_verify.geometry.toolpath import Toolpath
    from psk_verify.io import cl

    tp = Toolpath(cl=np.array([[1.0, 2.0, 3.0]]), axis=np.array([[0.0, 0.0, 1.0]]), pass_index=[0])
    path = tmp_path / "p.csv"
    cl.write_cl_file(path, tp)
    before = path.read_bytes()
    assert cl.read_cl_file(path).cl.tolist() == [[1.0, 2.0, 3.0]]

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(cl.np, "savetxt", boom)
    with pytest.raises(OSError, match="disk full"):
        cl.write_cl_file(path, tp)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.csv"]
