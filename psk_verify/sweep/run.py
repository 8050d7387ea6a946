"""Running a sweep: every variant verified (serially or on Dask), one table, one folder.

:func:`run_variant` is the unit of work, the same function in this process
(``--executor serial``) and in a Dask worker (``--executor dask``, ``--scheduler``):
it loads the variant through :func:`psk_verify.io.case.load_case` (the case file's
validation; a refused variant becomes a row with its error and exit status 2, not a
crash), verifies it, writes its outputs through
:func:`psk_verify.report.outputs.write_outputs` into a private temporary folder and
hands back their bytes with the row, so that a worker on another machine needs no
shared file system. The parent writes each variant's folder as it arrives (through
:func:`psk_verify.io.outfolder.write_folder`) into a staging folder beside ``DIR``,
then ``DIR`` whole: ``sweep.csv``, ``sweep.parquet``, ``sweep.html`` and
``variants/<variant>/`` (``DIR`` ends either as it was or complete, as for ``run``).

Dask: ``--executor dask`` starts a :class:`dask.distributed.LocalCluster` of
``--workers`` processes (default: the cores), one thread each, dashboard off unless
``--dashboard``; its workers are started non-daemonic (``distributed.worker.daemon:
False``) so that the cut's own worker processes can be forked inside them as in a
serial run. A cluster given by ``--scheduler`` may run daemonic workers (Dask's
default): there the cut unions its runs in-process, in the same split
(:class:`psk_verify.cut.unions.UnionJob`), so the numbers are the same.
"""
from __future__ import annotations

import os
import shutil
import tempfile
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

from ..errors import InputError, ManifoldError
from ..io.sweepfile import SweepSpec, read_sweep, swept_key_unread
from .table import METRICS, columns, complete_rows, row_from_summary, write_csv, write_parquet

__all__ = ["VariantTask", "VariantOutcome", "run_variant", "run_sweep", "prepare", "SWEEP_FILES", "DEFAULT_METRIC",
           "EXECUTORS", "load_variant"]

SWEEP_FILES = ("sweep.csv", "sweep.parquet", "sweep.html", "variants")
"""What a sweep writes in ``DIR`` (``sweep.parquet`` only when pyarrow is installed)."""
DEFAULT_METRIC = "failed_steps"
EXECUTORS = ("serial", "dask")


@dataclass(frozen=True)
class VariantTask:
    """Everything a worker needs to run one variant (picklable: plain data and paths)."""

    index: int
    name: str
    label: str
    values: tuple[tuple[str, Any], ...]
    base: Path
    data: dict
    toolpath: Path | None
    checks: tuple[str, ...]
    formats: tuple[str, ...]


@dataclass(frozen=True)
class VariantOutcome:
    """What a worker hands back: the variant's row (without its swept values) and its files."""

    index: int
    row: dict
    files: dict = field(default_factory=dict)  # name -> bytes
    unknown_keys: tuple[str, ...] = ()


def load_variant(task: VariantTask):
    """The variant's :class:`~psk_verify.io.case.Case`, validated as a case file is."""
    from ..io.case import load_case

    return load_case(task.base, task.data)


def run_variant(task: VariantTask) -> VariantOutcome:
    """Load, verify and write one variant (see the module docstring); never raises for bad input."""
    from ..report.outputs import write_outputs
    from ..report.summary import summary
    from ..verify import scene_exporter, verify

    t0 = time.perf_counter()
    unknown: tuple[str, ...] = ()
    try:
        case = load_variant(task)
        unknown = case.unknown_keys
        result = verify(case, toolpath_override=task.toolpath, checks=task.checks)
        row = row_from_summary(summary(result))
        row["error"] = ""
        tmp = Path(tempfile.mkdtemp(prefix=f"psk-sweep-{task.name}-"))
        try:
            out = write_outputs(result, tmp / task.name, formats=task.formats, scene_exporter=scene_exporter(result))
            files = {p.name: p.read_bytes() for p in sorted(out.iterdir()) if p.is_file() and p.name != ".psk_verify"}
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    except InputError as exc:
        row, files = {"verdict": "error", "exit_status": 2, "error": str(exc)}, {}
    except ManifoldError as exc:  # as the CLI: psk_verify's own solid refused, not verified (exit 1)
        row, files = {"verdict": "error", "exit_status": 1, "error": f"internal error: {exc}"}, {}
    row["time_s"] = round(time.perf_counter() - t0, 3)
    if row["verdict"] == "error":
        files = {"error.txt": (row["error"] + "\n").encode("utf-8")}
    return VariantOutcome(task.index, row, files, tuple(unknown))


# ----------------------------------------------------------------------------- preparing
@dataclass(frozen=True)
class Prepared:
    spec: SweepSpec
    tasks: tuple[VariantTask, ...]
    checks: tuple[str, ...]
    formats: tuple[str, ...]
    metric: str
    inputs: tuple[Path, ...]
    warnings: tuple[str, ...]


def _checks(spec: SweepSpec) -> tuple[str, ...]:
    from ..result import CHECKS

    items = tuple(x.strip() for x in spec.checks.split(",") if x.strip())
    if items == ("none",):
        return ()
    bad = [x for x in items if x not in CHECKS]
    if bad or not items:
        raise InputError(spec.file, "sweep.checks", f"unknown check {bad[0] if bad else spec.checks!r}; expected a comma list of {', '.join(CHECKS)} or 'none'")
    return items


def prepare(path: str | Path) -> Prepared:
    """Read the sweep file and check everything that can be checked before any variant runs:
    the keys of ``[sweep]``, and that the base case reads every swept key (in the first
    variant that loads; a misspelt key would otherwise sweep nothing). Raises InputError."""
    from ..io.outfolder import ALL_FORMATS, input_files

    spec = read_sweep(path)
    checks = _checks(spec)
    formats = spec.formats or ALL_FORMATS
    bad = [f for f in formats if f not in ALL_FORMATS]
    if bad:
        raise InputError(spec.file, "sweep.formats", f"unknown format {bad[0]!r}; expected some of {', '.join(ALL_FORMATS)}")
    metric = spec.metric or DEFAULT_METRIC
    tasks = tuple(VariantTask(v.index, v.name, v.label(), v.values, spec.base, spec.variant_data(v), spec.toolpath, checks,
                              tuple(formats)) for v in spec.variants)
    inputs = [spec.path, spec.base] + ([spec.toolpath] if spec.toolpath else [])
    warnings = list(spec.warnings)
    for t in tasks:
        try:
            case = load_variant(t)
        except (InputError, ManifoldError):
            continue
        key = swept_key_unread(spec, case.unknown_keys)
        if key is not None:
            raise InputError(spec.file, spec.key_where(key), f"the base case {spec.base.name} reads no key {key} (misspelt?): sweeping it would change nothing")
        inputs += list(input_files(case, spec.toolpath))
        warnings += list(case.warnings)
        break
    allowed = set(columns(spec.keys, [])) - {"variant", "error"}
    if metric not in allowed:
        raise InputError(spec.file, "sweep.metric", f"unknown column {metric!r}; expected one of the table's numeric columns "
                                                    f"(e.g. failed_steps, n_leg_leg, {', '.join(list(METRICS)[:3])})")
    return Prepared(spec, tasks, checks, tuple(formats), metric, tuple(dict.fromkeys(inputs)), tuple(warnings))


# ----------------------------------------------------------------------------- executors
def _serial(tasks: Iterable[VariantTask]):
    for t in tasks:
        yield run_variant(t)


class _Dask:
    """A Dask client, on a LocalCluster it started or on ``scheduler``'s cluster."""

    def __init__(self, scheduler: str | None, workers: int | None, dashboard: str | None):
        try:
            import dask
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise InputError("--executor", None, "dask is not installed: install the [dask] extra (pip install 'psk-verify[dask]')") from None
        self.cluster = None
        self._config = None
        if scheduler:
            try:
                self.client = Client(scheduler, timeout="10s")
            except (OSError, TimeoutError, ValueError) as exc:
                raise InputError("--scheduler", None, f"cannot connect to {scheduler}: {' '.join(str(exc).split())[:200]}") from None
            return
        from ..parallel import default_threads

        n = workers or default_threads()
        # non-daemonic workers may fork (the cut's worker processes); the nanny reads this
        # whenever it (re)starts a worker, so it stays set while the cluster lives
        self._config = dask.config.set({"distributed.worker.daemon": False})
        self._config.__enter__()
        self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                    dashboard_address=dashboard, silence_logs=40)
        self.client = Client(self.cluster)

    def run(self, tasks: list[VariantTask]):
        from dask.distributed import as_completed

        run_id = uuid.uuid4().hex[:12]  # keys unique to this sweep: a shared scheduler never hands back another's result
        futures = self.client.map(run_variant, tasks, pure=False, key=[f"psk-variant-{t.name}-{run_id}" for t in tasks])
        try:
            for fut in as_completed(futures):
                out = fut.result()
                fut.release()
                yield out
        finally:
            for f in futures:
                f.cancel()

    def close(self) -> None:
        try:
            self.client.close()
            if self.cluster is not None:
                self.cluster.close()
        finally:
            if self._config is not None:
                self._config.__exit__(None, None, None)


# ----------------------------------------------------------------------------- the run
def run_sweep(path: str | Path, out: str | Path | None = None, *, executor: str = "serial", scheduler: str | None = None,
              workers: int | None = None, dashboard: str | None = None, force: bool = False,
              progress: Callable[[str], None] | None = None, warn: Callable[[str], None] | None = None) -> tuple[Path, list[dict], Prepared]:
    """Run every variant of the sweep file ``path`` and write ``out`` whole (default
    ``out/<sweep file stem>``). Returns the folder, the rows (variant order, with every
    column) and the prepared sweep. ``progress(line)`` is called once per finished variant."""
    from ..io.atomic import current_umask
    from ..io.outfolder import check_out_dir, write_folder

    if executor not in EXECUTORS:
        raise InputError("--executor", None, f"expected one of {', '.join(EXECUTORS)}, got {executor!r}")
    if executor == "serial" and (scheduler or workers):
        raise InputError("--scheduler" if scheduler else "--workers", None, "only with --executor dask")
    if dashboard and (executor != "dask" or scheduler):
        raise InputError("--dashboard", None, "only for the LocalCluster of --executor dask (a --scheduler's cluster has its own)")
    if scheduler and workers:
        raise InputError("--workers", None, "the cluster at --scheduler has its own workers: give one of --scheduler, --workers")
    prep = prepare(path)
    for w in prep.warnings:
        (warn or (lambda s: None))(w)
    out = Path(out) if out else Path("out") / Path(path).stem
    names = list(SWEEP_FILES)
    check_out_dir(out, force, names=names, inputs=prep.inputs)
    parent = Path(os.path.abspath(out)).parent
    made = [] if parent.is_dir() else [q for q in (parent, *parent.parents) if not q.is_dir()]  # removed again unless the sweep ends
    parent.mkdir(parents=True, exist_ok=True)
    finished = False
    staging = Path(tempfile.mkdtemp(prefix=f".{Path(os.path.abspath(out)).name}.variants-{os.getpid()}-", dir=parent))
    os.chmod(staging, 0o777 & ~current_umask())  # mkdtemp makes it 0700; variants/ is an ordinary folder
    dask_exec = None
    try:
        if executor == "dask":
            dask_exec = _Dask(scheduler, workers, dashboard)
            stream = dask_exec.run(list(prep.tasks))
        else:
            stream = _serial(prep.tasks)
        rows: dict[int, dict] = {}
        total = len(prep.tasks)
        for done, o in enumerate(stream, start=1):
            task = prep.tasks[o.index]
            key = swept_key_unread(prep.spec, o.unknown_keys)
            if key is not None:  # a swept value changed which keys the case reads
                o = VariantOutcome(o.index, {"verdict": "error", "exit_status": 2, "time_s": o.row.get("time_s"),
                                             "error": f"{prep.spec.file}: {prep.spec.key_where(key)}: the variant's case reads no key {key}"},
                                   {"error.txt": f"the variant's case reads no key {key}\n".encode()})
            rows[o.index] = {"variant": task.name, **dict(task.values), **o.row}
            write_folder(staging / task.name, {n: (lambda p, b=b: p.write_bytes(b)) for n, b in o.files.items()})
            if progress:
                r = o.row
                what = r["verdict"] if r["verdict"] != "error" else f"error: {r['error']}"
                extra = f", {r.get('failed_steps')} failed step(s)" if r["verdict"] == "fail" else ""
                progress(f"[{done}/{total}] {task.label} {what} (exit {r['exit_status']}{extra}) {r.get('time_s') or 0.0:.1f} s")
        ordered = [rows[k] for k in sorted(rows)]
        cols = columns(prep.spec.keys, ordered)
        from .page import write_page
        full = complete_rows(ordered, cols)
        writers: dict[str, Callable[[Path], None]] = {
            "sweep.csv": lambda p: write_csv(p, ordered, cols),
        }
        if _have_pyarrow():
            writers["sweep.parquet"] = lambda p: write_parquet(p, ordered, cols)
        elif warn:
            warn("pyarrow is not installed: sweep.parquet not written (install the [dask] extra)")
        writers["sweep.html"] = lambda p: write_page(p, prep, full, cols)
        writers["variants"] = lambda p: os.rename(staging, p)
        write_folder(out, writers, force=force, inputs=prep.inputs)
        finished = True
        return Path(os.path.abspath(out)), full, prep
    finally:
        if dask_exec is not None:
            dask_exec.close()
        shutil.rmtree(staging, ignore_errors=True)
        if not finished:
            for q in made:  # the folders created for the staging folder, innermost first, if still empty
                try:
                    q.rmdir()
                except OSError:
                    break


def _have_pyarrow() -> bool:
    import importlib

    try:
        importlib.import_module("pyarrow.parquet")
    except ImportError:
        return False
    return True
