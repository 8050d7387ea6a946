"""One file written atomically: a unique temporary sibling, renamed over the target.

Every single output file psk_verify writes on its own (report.html, ``scene --out``)
goes through :func:`write_atomic`, so a reader of ``path`` sees the previous file or
the complete new one, never a half-written one, and a failure (an ``OSError``, a
``KeyboardInterrupt``, an exception of the caller's ``write``) leaves no temporary
file behind. Whole result folders are written by :mod:`psk_verify.io.outfolder`.

Not ``fsync``-ed: the guarantee is against interruption of this process, not against
power loss (as ``os.replace`` over a freshly written file everywhere in psk_verify).
"""
from __future__ import annotations

import os
import secrets
import threading
from pathlib import Path
from typing import IO, Callable

__all__ = ["write_atomic", "current_umask", "PART_SUFFIX", "TEMP_NAME_EXTRA"]

PART_SUFFIX = ".part"
TEMP_NAME_EXTRA = len(".") + len(".") + 8 + len(PART_SUFFIX)
"""Bytes the temporary sibling ``.NAME.<8 hex digits>.part`` adds to the file's name."""


_UMASK_LOCK = threading.Lock()


def current_umask() -> int:
    """The process's umask, read without changing it where Linux tells it
    (``/proc/self/status``); elsewhere set and restored under a lock (``os.umask``
    is process-wide: two threads doing that unguarded can leave it changed)."""
    try:
        with open("/proc/self/status", "rb") as fh:
            for line in fh:
                if line.startswith(b"Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _UMASK_LOCK:
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


def _create_sibling(path: Path) -> tuple[int, Path]:
    """A new file (mode 0600 while it is written) beside ``path``, with a name no other
    writer uses (``O_EXCL``)."""
    while True:
        tmp = path.parent / f".{path.name}.{secrets.token_hex(4)}{PART_SUFFIX}"
        try:
            return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0), 0o600), tmp
        except FileExistsError:
            continue


def write_atomic(path: str | Path, write: Callable[[IO], None], *, binary: bool = False) -> Path:
    """Write ``path`` through ``write(fh)`` into a unique temporary sibling, then
    ``os.replace`` it over ``path``; returns ``path``.

    ``fh`` is a binary file (``binary=True``) or a UTF-8 text file writing ``\\n`` line
    ends. Two writers of the same path never mix their bytes: each writes its own
    sibling, and the last rename wins whole. On any failure the sibling is removed
    and the exception propagates; ``path`` is then as it was. The file's permissions
    are ``0o666 & ~umask`` (like any file the user writes, not ``mkstemp``'s 0600).
    """
    path = Path(path)
    fd, tmp = _create_sibling(path)
    try:
        if binary:
            fh = os.fdopen(fd, "wb")
        else:
            fh = os.fdopen(fd, "w", encoding="utf-8", newline="\n")
    except BaseException:
        os.close(fd)
        _unlink(tmp)
        raise
    try:
        with fh:
            write(fh)
        os.chmod(tmp, 0o666 & ~current_umask())  # an output is for reading, like any file the user writes
        os.replace(tmp, path)
    except BaseException:
        _unlink(tmp)
        raise
    return path


def _unlink(p: Path) -> None:
    try:
        os.unlink(p)
    except OSError:
        pass
