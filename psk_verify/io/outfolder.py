"""The output folder, written as a whole: ``DIR`` is either as it was or complete.

:func:`write_folder` writes a run's files into a temporary folder beside ``DIR`` and
moves it into place at the end (one ``RENAME_EXCHANGE``, or two renames where the
file system has none; under ``--force`` into a folder holding other files, psk_verify's
files are replaced one by one). A folder holding a result carries the marker file
``.psk_verify`` listing what psk_verify wrote: only those entries are ever replaced or
removed, a non-empty folder without it is refused unless forced, and no input of the
run is ever an output. Every ``OSError`` becomes one :class:`OutputError` line.

Which files a run writes, and how each is formatted, is the report's business
(:func:`psk_verify.report.outputs.write_outputs`); this module knows only names and
the functions that write them.
"""
from __future__ import annotations
import contextlib
import errno
import os
import re
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Callable
from ..errors import InputError, OutputError
from .atomic import TEMP_NAME_EXTRA, current_umask


def safe_name(name: str) -> str:
    """``name`` (a case's name) as a folder name: characters other than letters, digits
    and ``-_.`` become ``_``, no leading or trailing dot or underscore; ``"case"`` when
    nothing is left. The default output folder of ``psk-verify run`` and the plugin's."""
    keep = "".join(c if c.isalnum() or c in "-_." else "_" for c in name).strip("._")
    return keep or "case"

__all__ = ['check_out_dir', 'input_files', 'output_names', 'written_outputs', 'check_out_file', 'write_folder',
           'output_error', 'safe_name', 'MARKER', 'OUTPUT_FILES', 'ALL_FORMATS', 'EXPORT_FILES']

MARKER = ".psk_verify"


_MARKER_TITLE = "psk_verify result folder"
_DEFAULT_OURS = frozenset({"program.csv", "summary.json", "report.html"})
OUTPUT_FILES = {"json": "summary.json", "csv": "program.csv", "html": "report.html", "stl": "machined.stl"}
"""The file each ``--format`` writes (``stl`` only when the cut ran)."""
ALL_FORMATS = tuple(OUTPUT_FILES)
EXPORT_FILES = {"ngc": ("program.ngc", "genhexkins.hal"), "ngc-joint": ("program-joint.ngc",)}
"""The LinuxCNC exports (``--format ngc``, ``ngc-joint``): written only when asked for."""
NAME_MAX = 255
"""Longest file name in bytes when the file system does not say (``pathconf``)."""
_TMP_EXTRA = len(".") + len(".tmp-") + 7 + len("-") + 8
"""Bytes the temporary folder's name ``.DIR.tmp-<pid>-<8 chars>`` adds to DIR's name
(a Linux pid has at most 7 digits); DIR's own name may be at most ``NAME_MAX`` minus this."""
PATH_MAX = 4096


def output_names(formats: tuple[str, ...] = ALL_FORMATS, cut: bool = True) -> list[str]:
    """The files a run with these ``--format`` values writes (``machined.stl`` only after a cut)."""
    return [OUTPUT_FILES[f] for f in ALL_FORMATS if f in formats and (f != "stl" or cut)] + [
        n for f, names in EXPORT_FILES.items() if f in formats for n in names]


def written_outputs(out_dir: str | Path) -> list[str]:
    """The files psk_verify wrote in ``out_dir``, as its marker lists them, in format order."""
    names = _ours(Path(out_dir)) or frozenset()
    order = {n: k for k, n in enumerate(OUTPUT_FILES.values())}
    return sorted(names, key=lambda n: (order.get(n, len(order)), n))


def input_files(case, toolpath: str | Path | None = None) -> tuple[Path, ...]:
    """Every file a run of ``case`` reads: the case file, its CL file (or ``toolpath``),
    and each string in the case that names an existing file the way a mesh key is
    resolved (relative to the case, or a shipped mesh). ``--out`` never replaces one."""
    from .meshes import resolve_mesh_path

    found = [Path(case.path)]
    for p in (toolpath, getattr(case, "toolpath_file", None)):
        if p:
            found.append(Path(p))

    def walk(v) -> None:
        if isinstance(v, dict):
            for x in v.values():
                walk(x)
        elif isinstance(v, list):
            for x in v:
                walk(x)
        elif isinstance(v, str) and v and "\x00" not in v and len(v) < PATH_MAX:
            try:
                q = resolve_mesh_path(v, Path(case.path).parent)
            except (OSError, RuntimeError, ValueError):  # ~nosuchuser, bad names: not a file
                q = None
            if q is not None:
                found.append(q)

    doc = getattr(case, "document", None)
    if doc is not None:
        walk(doc.data)
    out = []
    for p in found:
        try:
            if os.path.isfile(p):
                out.append(p)
        except (OSError, ValueError):
            pass
    return tuple(out)



def write_folder(out_dir: str | Path, writers: dict[str, Callable[[Path], None]], *, force: bool = False,
                 inputs: tuple[Path, ...] = ()) -> Path:
    """Write the folder ``out_dir`` whole: ``writers[name](path)`` writes each file (in
    the dict's order) into a temporary folder beside it, which then takes its place.

    ``out_dir`` ends either as it was or complete, whatever interrupts the run
    (SIGINT, SIGTERM: the CLI turns both into exceptions; the final move is one
    ``rename``/``RENAME_EXCHANGE`` with those signals deferred) or fails (every
    ``OSError`` becomes one :class:`OutputError` saying what failed; the temporary
    folder is removed). Nothing that psk_verify did not write is ever deleted: the
    folder is checked again just before the move (a file saved into it during the
    run), the previous content is removed only as far as its marker lists it (a
    file that appeared after that check is moved back), a folder with foreign files
    is refused, or with ``force`` only psk_verify's files in it are replaced.
    ``inputs``: the files the run reads (:func:`input_files`), never replaced.
    """
    out_dir = Path(os.path.abspath(out_dir))
    names = list(writers)
    mode = _prepare_out(out_dir, force, names, inputs)
    step = "creating its parent folder"
    try:
        if not out_dir.parent.is_dir():
            out_dir.parent.mkdir(parents=True, exist_ok=True)
        clean_stale(out_dir)
        step = "creating a temporary folder beside it"
        tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-{os.getpid()}-", dir=out_dir.parent))
    except OSError as exc:
        raise output_error(out_dir, step, exc) from None
    old: Path | None = None  # where the previous content is once the new result is in place
    try:
        try:
            step = "the temporary folder"
            os.chmod(tmp, 0o777 & ~current_umask())  # mkdtemp makes it 0700; a result folder is ordinary
            step = MARKER
            (tmp / MARKER).write_text(_marker_text([]))
            for name, write in writers.items():
                step = name
                write(tmp / name)
            names = [e.name for e in tmp.iterdir() if e.name != MARKER]
            step = MARKER
            (tmp / MARKER).write_text(_marker_text(names))
        except OSError as exc:
            raise output_error(out_dir, f"writing {step}", exc) from None
        with _deferred_signals():
            try:  # again: files may have been saved into it meanwhile
                mode = _prepare_out(out_dir, force, names, inputs)
            except InputError as exc:
                raise type(exc)(exc.file, exc.where, f"{exc.message}; found just before the final move: this run's result was discarded, the folder is as it was") from None
            if mode == "swap":
                old = _swap_in(tmp, out_dir)
            else:
                _merge_in(tmp, out_dir, names)
    finally:
        with _deferred_signals():
            if old is None:
                _remove_tree(tmp)  # only what this run wrote (or gone, renamed into place)
            else:
                _remove_old(old, out_dir)
    return out_dir

def _marker_text(names: list[str]) -> str:
    """The marker: a title line, then the name of every entry psk_verify wrote."""
    return "\n".join([_MARKER_TITLE, *sorted(names)]) + "\n"


def _ours(out_dir: Path) -> frozenset[str] | None:
    """Names psk_verify wrote in ``out_dir`` (from its marker), or None without a marker."""
    try:
        with open(out_dir / MARKER, "rb") as fh:
            lines = fh.read(1 << 20).decode("utf-8", errors="replace").splitlines()
    except OSError:  # absent, a folder, unreadable: no marker
        return None
    if not lines or lines[0].strip() != _MARKER_TITLE:
        return None
    names = frozenset(n for n in lines[1:] if n and "/" not in n and n not in (".", "..", MARKER))
    return names or _DEFAULT_OURS


def check_out_dir(out_dir: str | Path, force: bool = False, *, names: list[str] | None = None,
                  inputs: tuple[Path, ...] = ()) -> None:
    """Raise :class:`InputError` now if ``write_outputs`` would refuse ``out_dir``
    (the CLI calls it before the run, so that a bad ``--out`` costs no time).
    ``names``: the files the run will write (default: all formats); ``inputs``: the
    files it reads (:func:`input_files`), which are never replaced."""
    _prepare_out(Path(os.path.abspath(out_dir)), force, output_names() if names is None else names, inputs)


def _nearest_existing(p: Path) -> Path:
    while not os.path.lexists(p) and p.parent != p:
        p = p.parent
    return p


def _name_max(folder: Path) -> int:
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (OSError, ValueError):
        return NAME_MAX


def _inside(path: str, folder: str) -> bool:
    return path == folder or path.startswith(folder.rstrip(os.sep) + os.sep)


def _cannot_write(folder: Path) -> str | None:
    """Why no file can be created in ``folder`` (None when one can)."""
    if os.access(folder, os.W_OK | os.X_OK):  # access(2) reports EROFS even for root
        return None
    try:
        if os.statvfs(folder).f_flag & os.ST_RDONLY:
            return "read-only file system"
    except OSError:
        pass
    return "permission denied"


def _prepare_out(out_dir: Path, force: bool, names: list[str] | tuple[str, ...] = tuple(_DEFAULT_OURS),
                 inputs: tuple[Path, ...] = ()) -> str:
    """Check ``--out`` and choose how to write: ``"swap"`` (the whole folder is ours or
    new) or ``"merge"`` (``--force`` on a folder holding files psk_verify did not
    write: our files are replaced one by one, nothing else is touched).

    Refused (InputError, exit 2), all before any work: a NUL byte; the root; a name
    too long for the file system once the temporary folder's suffix is added; the
    working folder or one holding it (replacing it would leave the shell in a
    deleted folder); a symbolic link or non-folder; a path below a regular file; a
    place where no file can be created (read-only, no permission); a mount point
    (it cannot be renamed); foreign files unless ``force``; under ``force``, a
    foreign entry bearing the name of an output (only files psk_verify wrote, as its
    marker lists them, are ever replaced); an input file that an output would replace."""
    text = str(out_dir)
    if "\x00" in text:
        raise InputError("--out", None, "the folder name contains a NUL byte")
    if not out_dir.name or out_dir.name in (".", ".."):
        raise InputError(text, None, "--out must name a folder (not the file-system root)")
    anc = _nearest_existing(out_dir)
    limit = _name_max(anc if anc.is_dir() else anc.parent)
    for part in out_dir.parts[1:]:
        if len(os.fsencode(part)) > limit:
            raise InputError(text[:80] + "...", None, f"--out has a name of {len(os.fsencode(part))} bytes; the file system allows {limit}")
    n = len(os.fsencode(out_dir.name))
    if n + _TMP_EXTRA > limit:
        raise InputError(text[:80] + "...", None, f"--out's name is {n} bytes; at most {limit - _TMP_EXTRA} (the file system allows {limit}, and the result is first written beside it into .NAME.tmp-<pid>-<8 chars>)")
    if len(os.fsencode(text)) + _TMP_EXTRA + 64 >= PATH_MAX:
        raise InputError(text[:80] + "...", None, f"--out is a path of {len(os.fsencode(text))} bytes; at most {PATH_MAX - _TMP_EXTRA - 65}")
    real = os.path.realpath(out_dir)
    try:
        cwd = os.getcwd()
    except OSError:
        cwd = None
    if cwd is not None and _inside(cwd, real):
        raise InputError(text, None, "--out is the working folder (or holds it); the result replaces its folder as a whole, so name a folder inside it (e.g. --out result)")
    if out_dir.is_symlink() or (out_dir.exists() and not out_dir.is_dir()):
        raise InputError(text, None, "--out exists and is not a folder (or is a symbolic link)")
    if not anc.is_dir():
        raise InputError(text, None, f"--out lies below {anc}, which is not a folder")
    where = out_dir.parent if out_dir.parent.is_dir() else anc
    why = _cannot_write(where)
    if why is None and out_dir.is_dir():
        why = _cannot_write(out_dir)
        where = out_dir
    if why:
        raise OutputError(text, None, f"cannot create files in {where} ({why})")
    if out_dir.is_dir() and os.path.ismount(out_dir):
        raise InputError(text, None, "--out is a mount point, which cannot be replaced as a whole; name a folder inside it")
    try:
        entries = {e.name for e in os.scandir(out_dir)} if out_dir.exists() else set()
    except OSError as exc:
        raise output_error(out_dir, "reading the folder", exc) from None
    ours = _ours(out_dir)
    owned = (ours | {MARKER}) if ours is not None else frozenset()
    foreign = sorted(entries - owned)
    mode = "merge" if foreign else "swap"
    replaced = set(names) | set(ours or ()) | {MARKER}
    for p in inputs:
        rp = os.path.realpath(p)
        if (mode == "swap" and _inside(rp, real)) or any(_inside(rp, os.path.join(real, x)) for x in replaced):
            raise InputError(str(p), None, f"is an input of this run and an output in {out_dir} would replace it; an input file is never an output (choose another --out)")
    if mode == "swap":
        return mode
    shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
    if not force:
        if ours is None:
            raise InputError(text, None, f"--out is a non-empty folder that holds no psk_verify result ({shown}); refusing to overwrite it (use --force to write the outputs into it and leave the other files alone)")
        raise InputError(text, None, f"--out holds files psk_verify did not write ({shown}); refusing to replace the folder (move them, or use --force to replace only psk_verify's files)")
    clash = sorted(set(foreign) & (set(names) | {MARKER}))
    if clash:
        raise InputError(text, None, f"--out holds {', '.join(clash)}, which psk_verify did not write (its marker {MARKER} does not list it); --force replaces only psk_verify's own files: move it or choose another --out")
    return mode


def check_out_file(path: str | Path, *, inputs: tuple[Path, ...] = ()) -> None:
    """Raise :class:`InputError` now if one output file (``scene --out``) cannot be
    written there: a NUL byte, a name too long for its temporary sibling, a folder in
    its place, a path below a regular file, a place where no file can be created, or
    an input of the run. Missing parent folders are fine (they are created)."""
    text = str(path)
    if "\x00" in text:
        raise InputError("--out", None, "the file name contains a NUL byte")
    p = Path(os.path.abspath(path))
    anc = _nearest_existing(p.parent)
    limit = _name_max(anc if anc.is_dir() else anc.parent)
    n = len(os.fsencode(p.name))
    for part in p.parts[1:-1]:
        if len(os.fsencode(part)) > limit:
            raise InputError(text[:80] + "...", None, f"--out has a folder name of {len(os.fsencode(part))} bytes; the file system allows {limit}")
    if n + _PART_EXTRA > limit:
        raise InputError(text[:80] + "...", None, f"--out's name is {n} bytes; at most {limit - _PART_EXTRA} (the file system allows {limit}, and the file is first written beside it as .NAME.<8 chars>.part)")
    if len(os.fsencode(str(p))) + _PART_EXTRA >= PATH_MAX:
        raise InputError(text[:80] + "...", None, f"--out is a path of {len(os.fsencode(str(p)))} bytes; at most {PATH_MAX - _PART_EXTRA - 1}")
    if p.is_dir():
        raise InputError(text, None, "--out is a folder; expected a file name")
    if not anc.is_dir():
        raise InputError(text, None, f"--out lies below {anc}, which is not a folder")
    why = _cannot_write(anc)
    if why:
        raise OutputError(text, None, f"cannot create files in {anc} ({why})")
    rp = os.path.realpath(p)
    for q in inputs:
        if os.path.realpath(q) == rp:
            raise InputError(str(q), None, "is an input of this run and --out would replace it; an input file is never an output (choose another --out)")


_PART_EXTRA = TEMP_NAME_EXTRA
"""Bytes the temporary sibling ``.NAME.<8 chars>.part`` of one output file adds to its name
(:func:`psk_verify.io.atomic.write_atomic`)."""


def output_error(out_dir: Path, what: str, exc: OSError, state: str = "the folder is as it was") -> OutputError:
    """The one line for an ``OSError`` while writing ``out_dir``: what failed, the
    system's reason and errno name, and the state it leaves (``state``)."""
    reason = exc.strerror or str(exc) or type(exc).__name__
    code = errno.errorcode.get(exc.errno, "") if exc.errno else ""
    return OutputError(str(out_dir), None, f"cannot write the outputs: {what}: {reason}{f' ({code})' if code else ''}; {state}")


def clean_stale(out_dir: Path) -> None:
    """Tidy what a killed run (SIGKILL, power loss) left beside ``out_dir``: its
    temporary folders (named by this module, their process gone) are removed when
    they hold only what psk_verify wrote; a previous result set aside by the
    two-rename fallback is put back when ``out_dir`` is missing."""
    pat = re.compile(rf"^\.{re.escape(out_dir.name)}\.(tmp|old)-(\d+)-")
    try:
        siblings = list(out_dir.parent.iterdir())
    except OSError:
        return
    for p in siblings:
        m = pat.match(p.name)
        if not m or not p.is_dir() or p.is_symlink() or _alive(int(m.group(2))):
            continue
        try:
            if m.group(1) == "old" and not os.path.lexists(out_dir):
                os.rename(p, out_dir)
                continue
            names = {e.name for e in p.iterdir()}
        except OSError:
            continue
        ours = _ours(p)
        # a valid marker, or killed while writing it (then only outputs can be there)
        owned = (ours | {MARKER}) if ours is not None else {MARKER, *OUTPUT_FILES.values()}
        if names <= owned:
            shutil.rmtree(p, ignore_errors=True)


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _remove_tree(p: Path) -> None:
    """Remove a folder that holds only what this run wrote (a second try after a transient error)."""
    for _ in range(2):
        shutil.rmtree(p, ignore_errors=True)
        if not os.path.lexists(p):
            return


def _remove_entry(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p)
    else:
        p.unlink()


def _remove_old(old: Path, out_dir: Path) -> None:
    """Remove the previous result set aside by the final move, but only what its marker
    lists: an entry it does not list (a file saved into DIR after the last check) is
    moved into the new DIR, or, if that name is taken, kept where it is with a warning."""
    ours = _ours(old)
    owned = set(ours) if ours is not None else set()
    for _ in range(2):
        try:
            for e in sorted(os.scandir(old), key=lambda e: e.name == MARKER):  # the marker last
                if e.name in owned or (ours is not None and e.name == MARKER):
                    _remove_entry(old / e.name)
            os.rmdir(old)
            return
        except FileNotFoundError:
            return
        except OSError:
            continue
    kept = []
    try:
        for name in sorted(os.listdir(old)):
            if name in owned or name == MARKER:
                kept.append(name)
            elif not os.path.lexists(out_dir / name):
                os.rename(old / name, out_dir / name)
            else:
                kept.append(name)
        os.rmdir(old)
    except OSError:
        sys.stderr.write(f"psk-verify: warning: {out_dir}: the new result is in place; the previous one could not all be removed, and is kept in {old} ({', '.join(kept[:3]) or 'see there'})\n")


_NO_EXCHANGE = {errno.EINVAL, errno.ENOSYS, errno.ENOTSUP, errno.EOPNOTSUPP}
"""Errors by which ``renameat2`` says RENAME_EXCHANGE is not supported here (then two renames)."""


def _swap_in(tmp: Path, out_dir: Path) -> Path | None:
    """Put ``tmp`` in place of ``out_dir`` in one step; returns where the old content is
    now (``tmp`` after an exchange), or None when there was no old folder.
    Raises :class:`OutputError` with ``out_dir`` as it was."""
    try:
        if not out_dir.exists():
            os.rename(tmp, out_dir)
            return None
        try:
            _exchange(tmp, out_dir)
            return tmp
        except OSError as exc:
            if exc.errno is not None and exc.errno not in _NO_EXCHANGE:
                raise
    except OSError as exc:
        raise output_error(out_dir, "moving the result into place", exc) from None
    # no RENAME_EXCHANGE here: rename the old folder aside, then the new one in
    old = out_dir.parent / f".{out_dir.name}.old-{os.getpid()}-{tmp.name[-8:]}"
    try:
        os.rename(out_dir, old)
    except OSError as exc:
        raise output_error(out_dir, "moving the previous result aside", exc) from None
    try:
        os.rename(tmp, out_dir)
    except BaseException as exc:
        try:
            os.rename(old, out_dir)
        except OSError:
            raise OutputError(str(out_dir), None, f"cannot write the outputs: moving the result into place failed, and so did putting the previous result back: it is in {old}") from None
        if isinstance(exc, OSError):
            raise output_error(out_dir, "moving the result into place", exc) from None
        raise
    return old


def _merge_in(tmp: Path, out_dir: Path, names: list[str]) -> None:
    """``--force`` into a folder with foreign files: replace psk_verify's entries only.

    Each file is replaced whole (``os.replace``), one after the other; the marker
    first lists both the previous and the new names (so that neither reads as
    foreign if the run stops half-way), and at the end this run's names only, once
    the previous result's files that this run did not write are removed."""
    before = _ours(out_dir) or frozenset()
    state = "psk_verify's files in it are partly replaced (--force into a folder with other files replaces them one by one); the other files are untouched"
    step = MARKER
    try:
        (tmp / MARKER).write_text(_marker_text(sorted(set(names) | set(before))))
        os.replace(tmp / MARKER, out_dir / MARKER)
        for name in sorted(names):
            step = name
            src, dst = tmp / name, out_dir / name
            if dst.is_dir() and not dst.is_symlink():
                shutil.rmtree(dst)  # a folder psk_verify wrote (its name is in the marker)
            os.replace(src, dst)
        for name in sorted(set(before) - set(names)):
            step = name
            if os.path.lexists(out_dir / name):
                _remove_entry(out_dir / name)
        step = MARKER
        (tmp / MARKER).write_text(_marker_text(names))
        os.replace(tmp / MARKER, out_dir / MARKER)
    except OSError as exc:
        raise output_error(out_dir, f"replacing {step}", exc, state) from None


_RENAME_EXCHANGE = 2


def _exchange(a: Path, b: Path) -> None:
    """Atomically swap two paths (Linux ``renameat2(RENAME_EXCHANGE)``); OSError if unsupported."""
    import ctypes

    libc = ctypes.CDLL(None, use_errno=True)
    fn = getattr(libc, "renameat2", None)
    if fn is None:
        raise OSError("renameat2 is not available")
    AT_FDCWD = -100
    if fn(AT_FDCWD, os.fsencode(a), AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))


@contextlib.contextmanager
def _deferred_signals():
    """Hold SIGINT/SIGTERM/SIGHUP until the block ends, then deliver them (main thread only)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield
        return
    got: list[int] = []
    sigs = [s for s in (signal.SIGINT, signal.SIGTERM, getattr(signal, "SIGHUP", None)) if s is not None]
    old = {s: signal.getsignal(s) for s in sigs}
    for s in sigs:
        signal.signal(s, lambda signum, frame: got.append(signum))
    try:
        yield
    finally:
        for s in sigs:
            signal.signal(s, old[s])
        for s in got[:1]:
            signal.raise_signal(s)
