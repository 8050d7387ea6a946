"""Command line: a thin ``main(argv) -> int`` over the library.

Exit status: 0 the case verifies; 1 it does not (the outputs say where and
why); 2 the input is bad or the outputs cannot be written (one line on stderr
naming file and key or line, or the folder and the operating system's reason, and
nothing written); 128 + N when signal N interrupts the run (see ``EPILOG``).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import InputError, ManifoldError
from .report.console import console_summary

__all__ = ["main", "console_summary", "PART_LEVEL_CODES"]

EXIT_PASS, EXIT_FAIL, EXIT_INPUT = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # usage errors are bad input: exit 2, one line
        sys.stderr.write(f"psk-verify: error: {' '.join(message.split())} (see {self.prog} --help)\n")
        raise SystemExit(EXIT_INPUT)


EPILOG = """\
exit status:
  0    the case verifies (every step feasible and safe, the part within tolerance)
  1    it does not (summary.json, program.csv and report.html say where and why)
  2    bad input, or the outputs cannot be written: one line on stderr naming the
       file and the key (or 1-based line), and nothing written
  130  interrupted by SIGINT (Ctrl-C); 128 + N for signal N (SIGTERM 143, SIGHUP 129):
       the output folder is as it was, or complete if the run had finished

environment:
  PSK_VERIFY_THREADS=N  threads of the blocked kinematics and forward kinematics
                        (default: the cores this process may use; results do not
                        depend on it)

examples:
  psk-verify run cases/paper-ellipsoid-cap.toml
  psk-verify run case.toml --toolpath cl.csv --out result --checks scene
  psk-verify run case.toml --format json --quiet && echo verified
  psk-verify scene case.toml --step 120 --out step120.glb
"""


SCENE_EPILOG = """\
exit status:
  0    the file is written (its step's reason codes are printed: the scene is
       posed even where a check fails)
  2    bad input (or --step outside the program), or the file cannot be written:
       one line on stderr, and nothing written (no temporary file left)
  130  interrupted by SIGINT; 128 + N for signal N

examples:
  psk-verify scene cases/paper-ellipsoid-cap.toml --step 0 --out step0.glb
  psk-verify scene case.toml --toolpath cl.csv --step 57 --out views/step57.stl
"""


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    fmt = argparse.RawDescriptionHelpFormatter
    p = _Parser(prog="psk-verify", description="Verify a PSK (hexapod + 3-axis table) milling program.", epilog=EPILOG, formatter_class=fmt)
    p.add_argument("--version", action="version", version=f"psk-verify {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="{run,scene,sweep,workspace}")
    r = sub.add_parser("run", help="verify one case and write summary.json, program.csv, report.html", epilog=EPILOG, formatter_class=fmt,
                       description="Verify one case: kinematics and constraints at every step, then the collision scene and the cut.")
    r.add_argument("case", help="case file (TOML)")
    r.add_argument("--toolpath", help="toolpath file replacing the case's toolpath: CSV x,y,z,i,j,k[,feed], APT/CLDATA (.apt, .cls) or Heidenhain (.h); the format from [toolpath] format or the extension")
    r.add_argument("--out", help="output folder (default out/<case name>); replaced as a whole, never a folder holding other files unless --force")
    r.add_argument("--format", action="append", choices=("json", "csv", "html", "stl", "ngc", "ngc-joint"), help="write only these (repeatable; default all: summary.json, program.csv, report.html, machined.stl; ngc: program.ngc + genhexkins.hal, ngc-joint: program-joint.ngc for LinuxCNC, only when asked)")
    r.add_argument("--checks", default="scene,cut", help="checks after the kinematics: 'scene,cut' (default), 'scene', 'cut' or 'none'")
    r.add_argument("--force", action="store_true", help="write into a --out folder that holds other files too: replace only the files psk_verify wrote there (listed in its .psk_verify marker), leave the rest")
    r.add_argument("--quiet", action="store_true", help="no progress, no console summary (warnings, e.g. unknown case keys, and errors still go to stderr)")
    sc = sub.add_parser("scene", help="write the machine and part at one step as .glb or .stl (kinematics only)", epilog=SCENE_EPILOG, formatter_class=fmt,
                        description="Write the machine, tool and part posed at one step of the program (no scene or cut checks run).")
    sc.add_argument("case", help="case file (TOML)")
    sc.add_argument("--step", type=int, default=0, help="step number (0-based, as in program.csv; default 0)")
    sc.add_argument("--toolpath", help="toolpath file replacing the case's toolpath (CSV, .apt/.cls, .h; as for run)")
    sc.add_argument("--out", required=True, help="output file, .glb (bodies as named nodes) or .stl (one mesh); its folder is created if missing")
    _add_sweep_parser(sub, fmt)
    _workspace_parser(sub, fmt)
    return p


SWEEP_EPILOG = """\
exit status:
  0    every variant verifies; sweep.csv, sweep.parquet, sweep.html, variants/ written
  1    some variant does not verify, or was refused (its row says why: verdict
       "error", exit_status 2, and its error); the folder is written all the same
  2    the sweep file is bad (or its base case unreadable, or --out unusable): one line
       on stderr naming the file and the key, and nothing written
  130  interrupted by SIGINT; 128 + N for signal N: the output folder is as it was

environment:
  PSK_VERIFY_THREADS=N  threads of the blocked kinematics in each variant (as for run)

examples:
  psk-verify sweep cases/sweeps/leg-diameter.toml --out legs
  psk-verify sweep study.toml --executor dask --workers 8
  psk-verify sweep study.toml --scheduler tcp://10.0.0.5:8786 --out study
"""


def _add_sweep_parser(sub, fmt) -> None:
    """``psk-verify sweep``: every variant of a sweep file (README "Sweeps")."""
    sw = sub.add_parser("sweep", help="verify every variant of a sweep file; write sweep.csv, sweep.parquet, sweep.html, variants/",
                        epilog=SWEEP_EPILOG, formatter_class=fmt,
                        description="Verify every variant of a base case (keys varied by [sweep.grid], [sweep.zip], [sweep.sample]).")
    sw.add_argument("sweep", help="sweep file (TOML)")
    sw.add_argument("--executor", choices=("serial", "dask"), default=None, help="serial (default) or dask (a LocalCluster of --workers processes, one thread each)")
    sw.add_argument("--scheduler", metavar="ADDR", help="run on the existing Dask cluster at ADDR (tcp://host:port); implies --executor dask")
    sw.add_argument("--workers", type=int, metavar="N", help="the LocalCluster's worker processes (default: the cores)")
    sw.add_argument("--dashboard", nargs="?", const=":8787", default=None, metavar="ADDR", help="the LocalCluster's dashboard (default off; ADDR default :8787)")
    sw.add_argument("--out", help="output folder (default out/<sweep file name>), written whole")
    sw.add_argument("--force", action="store_true", help="as for run: write into a --out folder that holds other files, replacing only psk_verify's")
    sw.add_argument("--quiet", action="store_true", help="no progress lines, no closing summary (warnings and errors still go to stderr)")


WORKSPACE_EPILOG = """\
exit status:
  0    workspace.csv and workspace.html are written
  2    bad input (case file, --grid, --azimuths), or the folder cannot be written:
       one line on stderr, and nothing written
  130  interrupted by SIGINT; 128 + N for signal N

examples:
  psk-verify workspace cases/paper-ellipsoid-cap.toml
  psk-verify workspace case.toml --grid 9 --azimuths 24 --out ws --no-table
"""


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return v


def _workspace_parser(sub, fmt) -> None:
    """``psk-verify workspace``: the workspace map (issue 15)."""
    w = sub.add_parser("workspace", help="map the largest feasible tilt over the part's footprint (workspace.csv, workspace.html)",
                       epilog=WORKSPACE_EPILOG, formatter_class=fmt,
                       description="For a grid over the part's footprint on its surface and equally spaced azimuths: the largest tool "
                                   "tilt such that every tilt up to it passes strokes, cones and leg-leg (0.25 deg scan, refined), at "
                                   "the table's zero offset and with the table's help (kinematics only).")
    w.add_argument("case", help="case file (TOML)")
    w.add_argument("--out", help="output folder (default out/<case name>-workspace), written whole like run's")
    w.add_argument("--grid", type=_positive_int, default=5, help="grid points per side over the footprint's plan bounds (default 5)")
    w.add_argument("--azimuths", type=_positive_int, default=8, help="azimuths per point, equally spaced from +x (default 8)")
    w.add_argument("--no-table", action="store_true", help="skip max_tilt_with_table_deg (the slow column: an exact table search per tilt)")
    w.add_argument("--force", action="store_true", help="as for run: replace only psk_verify's files in a folder holding other files")
    w.add_argument("--quiet", action="store_true", help="no progress, no console lines")


class Interrupted(BaseException):
    """SIGTERM or SIGHUP, raised like KeyboardInterrupt so that cleanup code runs."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _raise_interrupted(signum, frame):
    raise Interrupted(signum)


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 pass, 1 fail, 2 bad input; 128 + signal
    number when interrupted, the output folder then being as it was or complete)."""
    previous = _install_signal_handlers()
    try:
        args = build_parser().parse_args(argv)
        if args.command == "run":
            return _run(args)
        if args.command == "scene":
            return _scene(args)
        if args.command == "sweep":
            return _sweep(args)
        if args.command == "workspace":
            return _workspace(args)
    except InputError as exc:
        sys.stderr.write(f"psk-verify: error: {exc}\n")
        return EXIT_INPUT
    except OSError as exc:  # an operating-system error no reader or writer turned into one line
        where = exc.filename if exc.filename is not None else "psk-verify"
        sys.stderr.write(f"psk-verify: error: {where}: {' '.join((exc.strerror or str(exc)).split())}\n")
        return EXIT_INPUT
    except ManifoldError as exc:  # a solid psk_verify built itself was refused: a bug, in one line, not verified
        sys.stderr.write(f"psk-verify: internal error: {exc}\n")
        return 1
    except KeyboardInterrupt:
        sys.stderr.write("psk-verify: interrupted (SIGINT); the output folder is as it was (or complete, if the run had finished)\n")
        return 128 + 2
    except Interrupted as exc:
        sys.stderr.write(f"psk-verify: interrupted (signal {exc.signum}); the output folder is as it was (or complete, if the run had finished)\n")
        return 128 + exc.signum
    finally:
        _restore_signal_handlers(previous)
    return EXIT_INPUT


def _install_signal_handlers() -> dict:
    """SIGTERM and SIGHUP become :class:`Interrupted` (default: die without cleanup)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return {}
    previous = {}
    for name in ("SIGTERM", "SIGHUP"):
        sig = getattr(signal, name, None)
        if sig is not None and signal.getsignal(sig) in (signal.SIG_DFL, None):
            previous[sig] = signal.signal(sig, _raise_interrupted)
    return previous


def _restore_signal_handlers(previous: dict) -> None:
    import signal

    for sig, handler in previous.items():
        signal.signal(sig, handler)


def _run(args) -> int:
    from .parallel import threads_from_environment

    threads_from_environment()  # a bad PSK_VERIFY_THREADS is exit 2 before any work
    from .io.case import load_case
    from .report.outputs import write_outputs
    from .progress import NullProgress, Progress
    from .verify import scene_exporter, verify

    from .io.outfolder import check_out_dir, input_files, output_names, safe_name

    case = load_case(args.case)
    out = Path(args.out) if args.out else Path("out") / safe_name(case.name)
    checks = _checks(args.checks)
    formats = tuple(args.format) if args.format else ("json", "csv", "html", "stl")
    check_out_dir(out, args.force, names=output_names(formats, cut="cut" in checks), inputs=input_files(case, args.toolpath))
    for w in case.warnings:  # also under --quiet: a misspelt key must never pass unseen
        sys.stderr.write(f"psk-verify: warning: {w}\n")
    progress = NullProgress() if args.quiet else Progress()
    result = verify(case, toolpath_override=args.toolpath, progress=progress, checks=checks)
    for w in getattr(result.toolpath, "warnings", ()):  # what the toolpath reader normalised (issue 13)
        sys.stderr.write(f"psk-verify: warning: {w}\n")
    write_outputs(result, out, force=args.force, formats=formats, scene_exporter=scene_exporter(result))
    if not args.quiet:
        sys.stdout.write(console_summary(result, out))
    return EXIT_PASS if result.verdict == "pass" else EXIT_FAIL


def _scene(args) -> int:
    from .parallel import threads_from_environment

    threads_from_environment()  # a bad PSK_VERIFY_THREADS is exit 2 before any work
    from .scene.bodies import MachineArrays
    from .io.case import load_case
    from .scene.export import export_scene
    from .io.scene_files import write_scene
    from .verify import verify

    from .io.outfolder import check_out_file, input_files

    out = Path(args.out)
    if out.suffix.lower() not in (".glb", ".stl"):
        raise InputError("--out", None, f"expected a .glb or .stl file name, got {out.name!r}")
    case = load_case(args.case)
    check_out_file(out, inputs=input_files(case, args.toolpath))
    result = verify(case, toolpath_override=args.toolpath, checks=(), explain=False)  # one pose: no explanations
    if not 0 <= args.step < result.steps:
        raise InputError("--step", None, f"expected a step in 0..{result.steps - 1}, got {args.step}")
    motion = result.motion()
    scene = export_scene(case.scene_geometry, MachineArrays.coerce(case.machine, case.workpiece_origin), motion.steps, args.step)
    try:
        if not out.parent.is_dir():
            out.parent.mkdir(parents=True, exist_ok=True)
        write_scene(scene, out)
    except OSError as exc:
        from .io.outfolder import output_error

        raise output_error(out, f"writing {out.name}", exc, f"{out.name} is as it was") from None
    sys.stdout.write(f"{out}: step {args.step} of {case.name} ({'; '.join(result.reasons.step(args.step)) or 'ok'})\n")
    return EXIT_PASS


def _sweep(args) -> int:
    from .parallel import threads_from_environment

    threads_from_environment()  # a bad PSK_VERIFY_THREADS is exit 2 before any work
    from .sweep.run import run_sweep

    if args.workers is not None and args.workers < 1:
        raise InputError("--workers", None, f"expected a number of workers >= 1, got {args.workers}")
    executor = args.executor or ("dask" if args.scheduler else "serial")

    def line(text: str) -> None:
        sys.stderr.write(f"psk-verify sweep: {text}\n")
        sys.stderr.flush()

    out, rows, _ = run_sweep(args.sweep, args.out, executor=executor, scheduler=args.scheduler, workers=args.workers,
                             dashboard=args.dashboard, force=args.force, progress=None if args.quiet else line,
                             warn=lambda w: sys.stderr.write(f"psk-verify: warning: {w}\n"))
    n = {v: sum(r["verdict"] == v for r in rows) for v in ("pass", "fail", "error")}
    if not args.quiet:
        sys.stdout.write(f"sweep: {len(rows)} variants, {n['pass']} pass, {n['fail']} fail, {n['error']} refused; {out}/sweep.csv\n")
    return EXIT_PASS if all(r["exit_status"] == 0 for r in rows) else EXIT_FAIL


def _workspace(args) -> int:
    """Write workspace.csv and workspace.html for the case (kinematics only)."""
    import math  # local: main dropped the module-level import as unused (0ebff40)

    from .io.case import load_case
    from .io.outfolder import check_out_dir, input_files, safe_name, write_folder
    from .kinematics.workspace import workspace_map
    from .progress import NullProgress, Progress
    from .report.workspace import workspace_page, write_workspace_csv

    case = load_case(args.case)
    out = Path(args.out) if args.out else Path("out") / (safe_name(case.name) + "-workspace")
    names = ["workspace.csv", "workspace.html"]
    inputs = input_files(case)
    check_out_dir(out, args.force, names=names, inputs=inputs)
    for w in case.warnings:
        sys.stderr.write(f"psk-verify: warning: {w}\n")
    progress = NullProgress() if args.quiet else Progress()
    wmap = workspace_map(case.machine, case.table, case.surface, case.tool.radius, case.workpiece_origin, case.tolerances,
                         grid=args.grid, azimuths=args.azimuths, table_help=not args.no_table, progress=progress)
    notes = [
        f"{len(wmap.azimuth)} rays: {args.grid} x {args.grid} grid over the footprint ({len(wmap.azimuth) // args.azimuths} points on "
        f"the surface) x {args.azimuths} azimuths; CL = surface point + R n in P, workpiece origin {list(map(float, case.workpiece_origin))}",
        f"max_tilt_deg: table at zero offset; scan {math.degrees(wmap.alone.scan_step):g} deg, refined to "
        f"{math.degrees(wmap.alone.refine):g} deg, up to {math.degrees(wmap.alone.scan_max):g} deg; a failing window narrower "
        "than the scan step between two passing samples is not seen",
    ]
    if wmap.with_table is not None:
        wt = wmap.with_table
        notes.append(f"max_tilt_with_table_deg: any lattice offset strictly inside the travel (exact search); scan "
                     f"{math.degrees(wt.scan_step):g} deg, refined to {math.degrees(wt.refine):g} deg; {wt.searches} searches"
                     + (f", {wt.truncated} stopped at the cell limit (counted infeasible, unproven)" if wt.truncated else ""))
    writers = {
        "workspace.csv": lambda p: write_workspace_csv(wmap, p),
        "workspace.html": lambda p: p.write_text(workspace_page(wmap, case.name, notes), encoding="utf-8"),
    }
    write_folder(out, writers, force=args.force, inputs=inputs)
    if not args.quiet:
        t = wmap.alone.max_tilt
        fin = t[t == t]  # NaN: the vertical fails there
        lo = f"{math.degrees(fin.min()):.2f}" if fin.size else "none"
        sys.stdout.write(f"{case.name}: workspace map, {len(t)} rays; smallest largest-tilt {lo} deg\n"
                         + "".join(f"  {n}\n" for n in notes) + f"  outputs: {out}/ (workspace.csv, workspace.html)\n")
    return EXIT_PASS


def _checks(text: str) -> tuple[str, ...]:
    from .verify import CHECKS

    items = tuple(x.strip() for x in text.split(",") if x.strip())
    if items == ("none",):
        return ()
    bad = [x for x in items if x not in CHECKS]
    if bad:
        raise InputError("--checks", None, f"unknown check {bad[0]!r}; expected a comma list of {', '.join(CHECKS)} or 'none'")
    return items


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())


def __getattr__(name: str):
    """``psk_verify.cli.PART_LEVEL_CODES`` as before; it lives in :mod:`psk_verify.reasons`,
    imported on demand so that the CLI starts without numpy."""
    if name == "PART_LEVEL_CODES":
        from .reasons import PART_LEVEL_CODES

        return PART_LEVEL_CODES
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
