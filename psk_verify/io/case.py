"""Case files (TOML) -> one frozen :class:`Case` record, fully validated.

Every key is documented in README.md ("Case file"). Every read goes through
:mod:`psk_verify.io.casefile`, so a bad value is an :class:`InputError` naming the
file and the dotted key, and keys nobody reads are reported as warnings.
Paths named in a case (CL files, meshes) are resolved relative to the case file.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .casefile import CaseDocument, Section
from .scene_keys import scene_geometry_for
from .tables import read_raster, read_stock, read_surface, read_tolerances, read_tool, read_toolpath_file_keys
from .tables import read_accuracy, read_feed, read_limits
from .tables import read_table_planning, read_twist
from ..cut.stock import Stock
from ..errors import InputError
from ..geometry.surface import Surface
from ..geometry.meshsurface import MESH_KIND
from ..geometry.tool import Tool
from ..geometry.toolpath import RasterSpec
from ..kinematics.hexapod import Machine, MachineError, build_machine, joints_on_circle
from ..kinematics.accuracy import AccuracySpec
from ..kinematics.dynamics import Limits
from ..kinematics.table import MAX_LATTICE_STEPS, Table
from ..kinematics.twist import TwistSpec
from ..scene.bodies import SceneGeometry
from ..tolerances import MAX_ZMAP_NODES, Tolerances

__all__ = ["Case", "load_case", "INTERPOLATIONS", "PLANNERS", "toolpath_required"]

INTERPOLATIONS = ("pose", "legs", "rpy")
PLANNERS = ("nearest", "paper")


@dataclass(frozen=True)
class Case:
    name: str
    path: Path
    description: str
    machine: Machine
    table: Table
    tool: Tool
    surface: Surface
    workpiece_origin: np.ndarray  # (3,) frame P in H0 at zero offset
    stock: Stock  # the in-process stock before cutting (allowance or box), as the cut takes it
    raster: RasterSpec | None  # None when a CL file is given
    toolpath_file: Path | None
    interpolation: str
    clearance: float
    tolerances: Tolerances
    expect: dict = field(default_factory=dict)
    warnings: tuple[str, ...] = ()
    unknown_keys: tuple[str, ...] = ()  # dotted keys nobody reads (each also in ``warnings``)
    document: CaseDocument | None = None
    scene_geometry: SceneGeometry | None = None  # bodies, meshes, clearance
    feed_mm_min: float | None = None  # [toolpath] feed_mm_min: the feed of moves the toolpath gives none for
    limits: Limits = field(default_factory=Limits)  # [machine.limits]: speed/acceleration limits (None = unchecked)
    accuracy: AccuracySpec | None = None  # [accuracy]: leg and table errors, None = no accuracy budget
    twist_spec: TwistSpec | None = None  # [machine.hexapod] twist = "optimize" (issue 15); None: the constant twist
    toolpath_format: str | None = None  # [toolpath] format (None: the file's extension decides)
    toolpath_reference: str | None = None  # [toolpath] reference: "centre" | "tip" (None: not given)

    @property
    def file(self) -> str:
        return str(self.path)


def _joints(sec: Section, which: str, radius_key: str, angles_key: str, joints_key: str) -> np.ndarray:
    if sec.has(joints_key):
        if sec.has(radius_key) or sec.has(angles_key):
            raise sec.error(joints_key, f"give either {joints_key} or {radius_key} + {angles_key}, not both")
        return sec.array(joints_key, (6, 3), unit="mm")
    r = sec.number(radius_key, positive=True, unit="mm")
    ang = sec.array(angles_key, (6,), unit="deg")
    return joints_on_circle(r, ang)


def _written_key(hs: Section, key: str) -> str:
    """The key the case wrote for a machine error ``build_machine`` names by the joint
    arrays (``machine.hexapod.base_joints``): a case that gave the joints on a circle
    (``base_radius`` + ``base_angles_deg``) has no ``base_joints`` key, and two of its
    joints coincide only through their angles (the radius is positive), so the error
    names ``base_angles_deg``. Every other key is already the case's."""
    for which in ("base", "platform"):
        if key == hs.key(f"{which}_joints") and not hs.has(f"{which}_joints"):
            return hs.key(f"{which}_angles_deg")
    return key


def load_case(path: str | Path, data: dict | None = None) -> Case:
    """Read and validate a case file. Raises :class:`InputError` (exit 2) on bad input.

    ``data``: the case's TOML already parsed (a sweep's variant: the base case with its
    swept keys set, :mod:`psk_verify.io.sweepfile`), validated exactly as the file would
    be; ``path`` then names the file its errors cite and its relative paths start from.

    ``[tolerance]`` is read first: the machine is built with the case's record (its
    ``coincident_mm`` and ``horizontal_offset_mm``), the same one :attr:`Case.tolerances`
    carries to every later check. Each table has one reader
    (:mod:`psk_verify.io.tables`, :mod:`psk_verify.io.scene_keys`)."""
    doc = CaseDocument(path, data)
    root = doc.root()
    path = Path(path)
    cs = root.table("case")
    name = cs.string("name", path.stem)
    if not name.strip():
        raise cs.error("name", "expected a non-empty name")
    description = cs.string("description", "")
    tol = read_tolerances(root.table("tolerance"))

    ms = root.table("machine", required=True)
    hs = ms.table("hexapod", required=True)
    base = _joints(hs, "base", "base_radius", "base_angles_deg", "base_joints")
    plat = _joints(hs, "platform", "platform_radius", "platform_angles_deg", "platform_joints")
    origin = hs.array("base_origin", (3,), unit="mm")
    ell = hs.number("ell", positive=True, unit="mm")
    stroke = hs.array("stroke", (2,), unit="mm", positive=True)
    if not stroke[0] < stroke[1]:
        raise hs.error("stroke", f"expected [min, max] with min < max, got [{stroke[0]:g}, {stroke[1]:g}]")
    leg_d = hs.number("leg_diameter", positive=True, unit="mm")
    bc = hs.number("base_cone_deg", positive=True, maximum=90.0, unit="deg")
    pc = hs.number("platform_cone_deg", positive=True, maximum=90.0, unit="deg")
    bm = hs.array("base_mount_axes", (6, 3), None)
    pm = hs.array("platform_mount_axes", (6, 3), None)
    twist_spec = read_twist(hs)
    twist = hs.number("twist_deg", 0.0, minimum=-180.0, maximum=180.0, unit="deg")
    try:
        machine = build_machine(base, plat, origin, ell, (stroke[0], stroke[1]), leg_d, math.radians(bc), math.radians(pc), bm, pm, math.radians(twist),
                                tol=tol)
    except MachineError as exc:
        raise InputError(doc.file, _written_key(hs, exc.key), exc.message) from None
    interpolation = ms.string("interpolation", "pose", choices=INTERPOLATIONS)
    clearance = ms.number("clearance", 1.0, nonnegative=True, unit="mm")

    ts = ms.table("table", required=True)
    travel = ts.array("travel", (3, 2), unit="mm")
    for ax, (lo, hi) in zip("xyz", travel):
        if not lo < hi:
            raise ts.error("travel", f"expected [min, max] with min < max for axis {ax}, got [{lo:g}, {hi:g}]")
    inc = ts.array("increment", (3,), np.array([1.0, 1.0, 1.0]), unit="mm", positive=True)
    for ax, (lo, hi), dd in zip("xyz", travel, inc):
        if not (hi - lo) / dd <= MAX_LATTICE_STEPS:  # the planner's work grows with it
            raise ts.error("increment", f"axis {ax}: the travel [{lo:g}, {hi:g}] holds {(hi - lo) / dd:.3g} increments of {dd:g} mm, "
                                        f"more than the {MAX_LATTICE_STEPS:,} the table planner searches: use a larger increment")
    planner = ts.string("planner", "nearest", choices=PLANNERS)
    table = Table(travel, inc, planner, **read_table_planning(ts, planner))

    tool = read_tool(root.table("tool", required=True))
    if tool.length_to_spindle_mm > machine.ell:
        raise InputError(doc.file, "tool", f"the tool and holder reach {tool.length_to_spindle_mm:g} mm from CL, more than ell = {machine.ell:g} mm (the spindle nose would be above the platform joint plane)")

    ws = root.table("workpiece", required=True)
    surface = read_surface(ws)
    wp_origin = ws.array("origin", (3,), unit="mm")
    stock = read_stock(ws)

    ps = root.table("toolpath", required=True)
    cl_file = None
    raster = None
    if ps.has("file"):
        rel = ps.string("file")
        if not rel.strip() or "\x00" in rel:
            raise ps.error("file", f"expected a CL file name (relative to the case file), got {rel[:60]!r}")
        cl_file = (path.parent / rel).resolve()
    elif surface.kind == MESH_KIND:
        raise toolpath_required(doc.file)  # a mesh has no parametric raster
    else:
        raster = read_raster(ps)
    feed = read_feed(ps)
    limits = read_limits(ms.table("limits"))
    accuracy = read_accuracy(root.table("accuracy"))
    tp_format, tp_reference = read_toolpath_file_keys(ps)

    _check_cut_resolution(root.table("tolerance"), tol, tool, surface, stock)
    expect = _expect(root)
    case = Case(
        name=name,
        path=path,
        description=description,
        machine=machine,
        table=table,
        tool=tool,
        surface=surface,
        workpiece_origin=wp_origin,
        stock=stock,
        raster=raster,
        toolpath_file=cl_file,
        interpolation=interpolation,
        clearance=clearance,
        tolerances=tol,
        expect=expect,
        document=doc,
        twist_spec=twist_spec,
        toolpath_format=tp_format,
        toolpath_reference=tp_reference,
    )
    case = replace(case, scene_geometry=scene_geometry_for(case))
    case = replace(case, feed_mm_min=feed, limits=limits, accuracy=accuracy)
    unknown = tuple(doc.unused_keys())
    warnings = tuple(f"{doc.file}: unknown key {k} (ignored)" for k in unknown)
    return replace(case, warnings=warnings, unknown_keys=unknown)


def toolpath_required(file: str) -> InputError:
    """The error for a case with no toolpath to run: a mesh design surface
    (``[workpiece] surface = "mesh"``) has no parametric raster, so the case needs
    ``[toolpath] file`` (``--toolpath`` may then replace it). Exit 2, naming ``toolpath.file``."""
    return InputError(file, "toolpath.file",
                      'a mesh design surface (workpiece.surface = "mesh") has no parametric raster: '
                      "give [toolpath] file = a CL file")


def _check_cut_resolution(sec: Section, tol: Tolerances, tool: Tool, surface: Surface, stock: Stock) -> None:
    """The cut's resolutions against the numbers they imply: ``chord_mm`` and
    ``zmap_grid_mm`` at most the ball radius, and the z-map over the stock's plan
    footprint (the maps are clipped to it) at most ``MAX_ZMAP_NODES`` nodes."""
    R = float(tool.radius)
    for key in ("chord_mm", "zmap_grid_mm"):
        v = getattr(tol, key)
        if not v <= R:
            raise sec.error(key, f"expected at most the ball radius {R:g} mm, got {v:g}")
    if stock.box is not None:
        lo, hi = np.asarray(stock.box, float)[:, :2]
    else:
        b = np.asarray(surface.bounds(), float).reshape(2, 3)
        a = float(stock.allowance or 0.0)
        lo, hi = b[0, :2] - a, b[1, :2] + a
    g = tol.zmap_grid_mm
    nodes = float(np.prod(np.floor((hi - lo) / g) + 2.0))
    if not nodes <= MAX_ZMAP_NODES:
        raise sec.error("zmap_grid_mm", f"a {g:g} mm z-map over the stock's {hi[0] - lo[0]:g} x {hi[1] - lo[1]:g} mm footprint has "
                                        f"{nodes:.3g} nodes, more than {MAX_ZMAP_NODES:,} (memory): use a coarser grid")


def _expect(root: Section) -> dict:
    """``[expect]`` is read by the pytest plugin; here it is kept raw (and marked read)."""
    if not root.has("expect"):
        return {}
    sec = root.table("expect")

    def mark(s: Section, d: dict) -> dict:
        out = {}
        for k, v in d.items():
            s.mark_used(k)
            out[k] = mark(Section(s.doc, v, s.key(k)), v) if isinstance(v, dict) else v
        return out

    return mark(sec, sec.data)
