"""Writing a result: program.csv, summary.json, report.html, atomically.

Outputs are written into a temporary folder beside the target and moved into
place at the end, so that ``DIR`` is either as it was or complete. A folder
holding a previous result carries the marker file ``.psk_verify``; ``--out``
refuses a non-empty folder without it unless forced, and only ever removes
what psk_verify wrote.

Formats are deterministic: fixed decimals, sorted keys where order carries no
meaning, no timestamps except under ``summary.json``'s ``run`` field.
"""
from __future__ import annotations
import json
import os
import tempfile
from pathlib import Path
from typing import Callable
from ..errors import InputError
from ..result import Result
from .outfolder import (
    ALL_FORMATS,
    MARKER,
    _clean_stale,
    _deferred_signals,
    _marker_text,
    _merge_in,
    output_error,
    _prepare_out,
    _remove_old,
    _remove_tree,
    _swap_in,
    _umask,
    input_files,
    output_names,
)
from .program_csv import write_program_csv
from .summary import summary

__all__ = ['write_outputs']


def _source_path(result) -> str | None:
    tp = getattr(result, "toolpath", None)
    src = getattr(tp, "source", None)
    return str(src) if src else None


def write_outputs(
    result: Result,
    out_dir: str | Path,
    *,
    force: bool = False,
    formats: tuple[str, ...] = ALL_FORMATS,
    extra_writers: dict[str, Callable[[Path], None]] | None = None,
) -> Path:
    """Write the outputs into a temporary folder beside ``out_dir``, then move them in.

    ``out_dir`` ends either as it was or complete, whatever interrupts the run
    (SIGINT, SIGTERM: the CLI turns both into exceptions; the final move is one
    ``rename``/``RENAME_EXCHANGE`` with those signals deferred) or fails (every
    ``OSError`` becomes one :class:`OutputError` saying what failed; the temporary
    folder is removed). Nothing that psk_verify did not write is ever deleted: the
    folder is checked again just before the move (a file saved into it during the
    run), the previous content is removed only as far as its marker lists it (a
    file that appeared after that check is moved back), a folder with foreign files
    is refused, or with ``force`` only psk_verify's files in it are replaced.
    """
    out_dir = Path(os.path.abspath(out_dir))
    names = output_names(formats, result.cut is not None) + list(extra_writers or {})
    inputs = input_files(result.case, _source_path(result))
    mode = _prepare_out(out_dir, force, names, inputs)
    step = "creating its parent folder"
    try:
        if not out_dir.parent.is_dir():
            out_dir.parent.mkdir(parents=True, exist_ok=True)
        _clean_stale(out_dir)
        step = "creating a temporary folder beside it"
        tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.tmp-{os.getpid()}-", dir=out_dir.parent))
    except OSError as exc:
        raise output_error(out_dir, step, exc) from None
    old: Path | None = None  # where the previous content is once the new result is in place
    try:
        try:
            step = "the temporary folder"
            os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes it 0700; a result folder is ordinary
            step = MARKER
            (tmp / MARKER).write_text(_marker_text([]))
            if "csv" in formats:
                step = "program.csv"
                with open(tmp / "program.csv", "w", newline="\n") as f:
                    write_program_csv(result, f)
            if "json" in formats:
                step = "summary.json"
                text = json.dumps(summary(result), indent=2, sort_keys=False) + "\n"
                (tmp / "summary.json").write_text(text)
            if "html" in formats:
                from .html import write_report

                step = "report.html"
                write_report(result, tmp / "report.html")
            if result.cut is not None and "stl" in formats:
                step = "machined.stl"
                result.cut.machined_trimesh().export(tmp / "machined.stl")
            for name, writer in (extra_writers or {}).items():
                step = name
                writer(tmp / name)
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
