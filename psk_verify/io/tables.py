"""One reader per case-file table: ``[tool]``, ``[workpiece]``, ``[toolpath]``, ``[tolerance]``.

Each reader takes a :class:`psk_verify.io.casefile.Section` and returns the domain's
record (:class:`~psk_verify.geometry.tool.Tool`, a
:class:`~psk_verify.geometry.surface.Surface`, :class:`~psk_verify.cut.stock.Stock`,
:class:`~psk_verify.geometry.toolpath.RasterSpec`,
:class:`~psk_verify.tolerances.Tolerances`). The TOML stays here, at the edge: the
domain modules take records and numbers, never a section (issue 12, plan section 5).
Every bad value is an :class:`~psk_verify.errors.InputError` naming the file and the
dotted key; the messages are the ones users and tests already know.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .casefile import Section
from ..cut.stock import Stock
from ..geometry.surface import SURFACE_KINDS, Ellipsoid, Plane, Surface
from ..geometry.meshsurface import MESH_KIND, MeshSurface
from ..geometry.tool import Tool
from ..geometry.toolpath import FEED_AXES, PATTERNS, RasterSpec
from ..kinematics.table import DEFAULT_CLEAR_OFFSET_TRIES
from ..kinematics.twist import DEFAULT_TWIST_GRID_DEG, TWIST_MODES, TwistSpec
from ..tolerances import CASE_KEYS, DEFAULT_TOLERANCES, MIN_CHORD_MM, Tolerances
from ..kinematics.accuracy import AccuracySpec
from ..kinematics.dynamics import LIMIT_KEYS, Limits

__all__ = ["read_tool", "read_surface", "read_stock", "read_raster", "read_tolerances", "DEFAULT_STOCK_ALLOWANCE_MM",
           "read_feed", "read_limits", "read_accuracy",
           "read_twist", "read_table_planning", "read_toolpath_file_keys"]

__all__ += ["read_mesh_surface"]  # issue 13

DEFAULT_STOCK_ALLOWANCE_MM = Stock().allowance
"""``[workpiece] stock_allowance`` when the case gives neither it nor ``stock_box``: the
stock record's own default (0.3 mm)."""


def read_tool(sec: Section) -> Tool:
    """Read ``[tool]`` into a :class:`Tool`.

    ``radius`` is required; every other key has the default documented on
    :class:`Tool`. Raises :class:`~psk_verify.errors.InputError` naming
    ``tool.<key>`` for a missing, non-numeric, non-positive or inconsistent value
    (the consistency rules are :meth:`Tool.problems`, checked on the values as
    given plus the defaults, so the key at fault is named rather than a
    ``ValueError`` raised by the record).
    """
    R = sec.number("radius", positive=True, unit="mm")
    kw = {"radius": R}
    for k in ("flute_length", "neck_diameter", "shank_diameter", "holder_diameter", "holder_length"):
        v = sec.number(k, None, positive=True, unit="mm")
        if v is not None:
            kw[k] = v
    for k in ("neck_length", "shank_length"):
        v = sec.number(k, None, nonnegative=True, unit="mm")
        if v is not None:
            kw[k] = v
    probe = Tool.__new__(Tool)
    defaults = {"flute_length": 3.0 * R, "neck_diameter": 2.0 * R, "shank_diameter": 2.0 * R,
                "neck_length": 0.0, "shank_length": 15.0, "holder_diameter": 30.0, "holder_length": 40.0}
    for k, v in {**defaults, **kw}.items():
        object.__setattr__(probe, k, v)
    problems = probe.problems()
    if problems:
        key, msg = problems[0]
        raise sec.error(key, msg)
    return Tool(**kw)


def read_surface(sec: Section) -> Surface:
    """Build the design surface from the case's ``[workpiece]`` section.

    Keys: ``surface`` ("ellipsoid" | "plane", required); for the ellipsoid
    ``semi_axes = [a, b, c]`` (mm, positive, required); for the plane
    ``extent = [[x0, y0], [x1, y1]]`` (mm, x0 < x1, y0 < y1) and ``depth`` (mm,
    positive); for a mesh (``"mesh"``) ``design_mesh`` and ``design_mesh_units``
    (:func:`read_mesh_surface`). ``origin`` belongs to the case reader and ``stock_*`` to
    :func:`read_stock`, not here.
    """
    kind = sec.string("surface", choices=SURFACE_KINDS + (MESH_KIND,))
    if kind == MESH_KIND:
        return read_mesh_surface(sec)
    if kind == "ellipsoid":
        axes = sec.array("semi_axes", (3,), unit="mm", positive=True)
        return Ellipsoid(tuple(axes))
    ext = sec.array("extent", (2, 2), unit="mm")
    if not (ext[1, 0] > ext[0, 0] and ext[1, 1] > ext[0, 1]):
        raise sec.error("extent", f"expected [[x0, y0], [x1, y1]] with x0 < x1 and y0 < y1, got {ext.tolist()}")
    depth = sec.number("depth", unit="mm", positive=True)
    return Plane(tuple(map(tuple, ext)), depth)


def read_mesh_surface(sec: Section) -> MeshSurface:
    """``[workpiece] surface = "mesh"``: the design solid from ``design_mesh`` (STL, OBJ, PLY
    through trimesh; a path relative to the case file, as the other mesh keys) in
    ``design_mesh_units`` (``"mm"``, ``"cm"``, ``"m"``, ``"in"``; required, as every
    ``*_units`` key). The mesh must be a closed solid: watertight, consistently wound, of
    positive volume (:func:`psk_verify.io.meshes.load_mesh`), else an ``InputError`` naming
    the file and ``workpiece.design_mesh``.
    """
    from .meshes import load_mesh

    name = sec.string("design_mesh")
    units = sec.string("design_mesh_units", None)
    key = sec.key("design_mesh")
    mesh = load_mesh(name, units=units, file=sec.doc.file, key=key, case_dir=sec.doc.path.parent, watertight=True)
    try:
        return MeshSurface(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int64))
    except ValueError as exc:
        raise sec.error("design_mesh", f"mesh {name[:60]!r}: {exc}") from None


def read_stock(sec: Section, default_allowance: float | None = DEFAULT_STOCK_ALLOWANCE_MM) -> Stock | None:
    """Read the in-process stock from ``[workpiece]``: ``stock_box`` or ``stock_allowance``.

    The one reader of these keys (the case and the scene both read them through it).
    ``stock_box = [[x0, y0, z0], [x1, y1, z1]]`` (mm, frame P, x0 < x1, y0 < y1,
    z0 < z1) gives a box stock; ``stock_allowance`` (mm, >= 0) the design solid grown
    by that much; both at once is refused. Neither: an allowance stock of
    ``default_allowance`` (:data:`DEFAULT_STOCK_ALLOWANCE_MM` for a case), or
    ``None`` (no stock) when ``default_allowance`` is None. ``stock_mesh`` is a mesh
    and belongs to the scene's reader.
    """
    if sec.has("stock_box"):
        if sec.has("stock_allowance"):
            raise sec.error("stock_box", "give either stock_box or stock_allowance, not both")
        box = sec.array("stock_box", (2, 3), unit="mm")
        if not np.all(box[0] < box[1]):
            raise sec.error("stock_box", "expected [[x0, y0, z0], [x1, y1, z1]] with x0 < x1, y0 < y1, z0 < z1")
        return Stock(allowance=None, box=box)
    if default_allowance is None and not sec.has("stock_allowance"):
        return None
    return Stock(allowance=sec.number("stock_allowance", default_allowance, nonnegative=True, unit="mm"))


def read_raster(sec: Section) -> RasterSpec:
    """Read the case's ``[toolpath]`` table (a raster; ``file`` is the case reader's).

    Keys and defaults: ``stepover`` (mm > 0, required), ``spacing`` (mm > 0, required),
    ``lead_deg`` (0, in [0, 90)), ``turn_deg`` (0), ``max_surface_tilt_deg`` (absent:
    the whole surface; in (0, 90]), ``region_box`` (absent: no box;
    ``[[x0, y0], [x1, y1]]``, x0 < x1, y0 < y1), ``feed_axis`` ("x" | "y", "x"),
    ``pattern`` ("zigzag" | "oneway", "zigzag"). Errors name the file and key.
    """
    stepover = sec.number("stepover", unit="mm", positive=True)
    spacing = sec.number("spacing", unit="mm", positive=True)
    lead = sec.number("lead_deg", 0.0, minimum=0.0, unit="deg")
    if not lead < 90:
        raise sec.error("lead_deg", f"expected a lead angle in [0, 90) deg, got {lead}")
    turn = sec.number("turn_deg", 0.0, unit="deg")
    tilt = sec.number("max_surface_tilt_deg", None, positive=True, maximum=90.0, unit="deg")
    box = sec.array("region_box", (2, 2), None, unit="mm")
    if box is not None and not (box[1, 0] > box[0, 0] and box[1, 1] > box[0, 1]):
        raise sec.error("region_box", f"expected [[x0, y0], [x1, y1]] with x0 < x1 and y0 < y1, got {box.tolist()}")
    feed_axis = sec.string("feed_axis", "x", choices=FEED_AXES)
    pattern = sec.string("pattern", "zigzag", choices=PATTERNS)
    return RasterSpec(
        stepover=stepover, spacing=spacing, lead_deg=lead, turn_deg=turn,
        max_surface_tilt_deg=tilt, region_box=None if box is None else box.tolist(),
        feed_axis=feed_axis, pattern=pattern, case_file=sec.doc.file,
    )


def read_toolpath_file_keys(sec: Section) -> tuple[str | None, str | None]:
    """``[toolpath] format`` and ``reference`` (issue 13), each None when absent.

    ``format``: ``"csv"`` | ``"apt"`` | ``"heidenhain"`` (absent: the file's extension
    decides, :func:`psk_verify.io.toolpath_files.format_of`). ``reference``: ``"centre"`` (the file
    gives ball centres) | ``"tip"`` (tool tips, CL = tip + R t); required for APT and
    Heidenhain files (the reader names the key when it is missing), default
    ``"centre"`` for CSV. Both apply to ``--toolpath`` files too, so they are read
    (and checked) whether or not the case names a file."""
    from .steps import REFERENCES
    from .toolpath_files import FORMATS

    fmt = sec.string("format", None, choices=FORMATS)
    ref = sec.string("reference", None, choices=REFERENCES)
    return fmt, ref


def read_tolerances(sec: Section) -> Tolerances:
    """Read ``[tolerance]`` (possibly empty) over :data:`~psk_verify.tolerances.DEFAULT_TOLERANCES`.

    Every key of :data:`~psk_verify.tolerances.CASE_KEYS` is optional and must be a
    positive number (mm; ``chord_mm`` at least :data:`~psk_verify.tolerances.MIN_CHORD_MM`);
    ``max_condition`` must be >= 1. A bad value raises ``InputError`` naming
    ``tolerance.<key>``.
    """
    kw = {}
    for key in CASE_KEYS:
        v = sec.number(key, None, positive=True, unit="mm")
        if v is not None:
            if key == "chord_mm" and v < MIN_CHORD_MM:
                raise sec.error(key, f"expected a chord error budget of at least {MIN_CHORD_MM:g} mm, got {v:g} "
                                     "(the cut's facets grow as 1/sqrt(chord_mm): 1e-9 ran for minutes)")
            kw[key] = v
    mc = sec.number("max_condition", None, minimum=1.0)
    if mc is not None:
        kw["max_condition"] = mc
    return replace(DEFAULT_TOLERANCES, **kw)


MIN_RATE, MAX_RATE = 1.0e-6, 1.0e9
"""Every feed, speed and acceleration a case gives lies in [1e-6, 1e9] (per minute or
second): far beyond any machine either way, and times, speeds and their squares stay
finite (a 1e-300 feed would make a program last 1e301 s)."""


def read_feed(sec: Section) -> float | None:
    """``[toolpath] feed_mm_min``: the feed (mm/min, > 0) of every move the toolpath gives
    none for (``Toolpath.feed_mm_min`` NaN or absent); ``None`` when not set. Read for a
    raster and for a CL file alike."""
    return sec.number("feed_mm_min", None, positive=True, minimum=MIN_RATE, maximum=MAX_RATE, unit="mm/min")


def read_limits(sec: Section) -> Limits:
    """``[machine.limits]`` (possibly empty): ``leg_speed_mm_s``, ``leg_accel_mm_s2``,
    ``table_speed_mm_s``, ``table_accel_mm_s2`` and ``rapid_mm_min``, each optional and
    positive; absent = not checked (:class:`~psk_verify.kinematics.dynamics.Limits`)."""
    units = {"leg_speed_mm_s": "mm/s", "leg_accel_mm_s2": "mm/s^2", "table_speed_mm_s": "mm/s",
             "table_accel_mm_s2": "mm/s^2", "rapid_mm_min": "mm/min"}
    kw = {k: sec.number(k, None, positive=True, minimum=MIN_RATE, maximum=MAX_RATE, unit=units[k])
          for k in LIMIT_KEYS + ("rapid_mm_min",)}
    return Limits(**kw)


def read_accuracy(sec: Section) -> AccuracySpec | None:
    """``[accuracy]``: ``leg_error_mm`` and ``table_error_mm`` (mm, >= 0, each 0 when
    absent); ``None`` (no budget computed) when the table sets neither."""
    if not (sec.has("leg_error_mm") or sec.has("table_error_mm")):
        return None
    return AccuracySpec(leg_error_mm=sec.number("leg_error_mm", 0.0, nonnegative=True, unit="mm"),
                        table_error_mm=sec.number("table_error_mm", 0.0, nonnegative=True, unit="mm"))


def read_twist(hs: Section) -> TwistSpec | None:
    """Read the twist optimiser's keys of ``[machine.hexapod]`` (issue 15); ``None`` unless
    ``twist = "optimize"``.

    ``twist`` ("fixed" | "optimize", "fixed": the constant ``twist_deg``);
    ``twist_range_deg`` (a half-width r > 0 meaning [-r, r], or [min, max] with
    min < max, inside [-180, 180]; 30); ``twist_rate_deg`` (largest change from one
    step to the next, > 0; 1); ``twist_grid_deg`` (the dynamic programme's grid step,
    > 0, at most 720 grid intervals over the range; 1). ``twist_deg`` with
    ``"optimize"``, or a ``twist_*_deg`` key without it, is refused naming the key.
    """
    mode = hs.string("twist", "fixed", choices=TWIST_MODES)
    keys = ("twist_range_deg", "twist_rate_deg", "twist_grid_deg")
    if mode != "optimize":
        for k in keys:
            if hs.has(k):
                raise hs.error(k, 'only with twist = "optimize"')
        return None
    if hs.has("twist_deg"):
        raise hs.error("twist_deg", 'give either twist_deg (a constant twist) or twist = "optimize", not both')
    if isinstance(hs.data.get("twist_range_deg"), list):
        rng = hs.array("twist_range_deg", (2,), unit="deg")
    else:
        r = hs.number("twist_range_deg", 30.0, positive=True, maximum=180.0, unit="deg")
        rng = (-r, r)
    lo, hi = float(rng[0]), float(rng[1])
    if not (-180.0 <= lo < hi <= 180.0):
        raise hs.error("twist_range_deg", f"expected [min, max] with -180 <= min < max <= 180 deg, got [{lo:g}, {hi:g}]")
    rate = hs.number("twist_rate_deg", 1.0, positive=True, unit="deg")
    grid = hs.number("twist_grid_deg", DEFAULT_TWIST_GRID_DEG, positive=True, unit="deg")
    if (hi - lo) / grid > 720:
        raise hs.error("twist_grid_deg", f"{(hi - lo) / grid:.0f} grid intervals over the range [{lo:g}, {hi:g}] deg: "
                                         "at most 720 (the dynamic programme's work grows with their square)")
    return TwistSpec(math.radians(lo), math.radians(hi), math.radians(rate), math.radians(grid))


def read_table_planning(ts: Section, planner: str) -> dict:
    """The collision-aware planner's keys of ``[machine.table]`` (issue 15), as keyword
    arguments of :class:`~psk_verify.kinematics.table.Table`: ``collision_aware`` (bool;
    default true with the ``nearest`` planner -- applied where the collision scene runs --
    and false with ``paper``, where true is an error: Table 3's walk has no ordered
    candidates to judge), ``collision_aware_explicit`` (the case file set it: only then is
    "not applied" worth a note when the scene does not run) and ``clear_offset_tries``
    (integer >= 1, :data:`~psk_verify.kinematics.table.DEFAULT_CLEAR_OFFSET_TRIES`: the
    feasible offsets a step tests against the scene before it gives up). A
    ``clear_offset_tries`` where collision_aware is off (set false, or the paper
    planner) could never act and is an error, as the twist keys without ``twist =
    "optimize"`` are."""
    explicit = ts.has("collision_aware")
    aware = ts.boolean("collision_aware", planner == "nearest")
    tries = ts.integer("clear_offset_tries", DEFAULT_CLEAR_OFFSET_TRIES, minimum=1)
    if aware and planner != "nearest":
        raise ts.error("collision_aware", f'needs planner = "nearest" (the exact search), not "{planner}"')
    if not aware and ts.has("clear_offset_tries"):
        why = "collision_aware = false" if explicit else f'planner = "{planner}" (collision_aware is off with it)'
        raise ts.error("clear_offset_tries", f"only with collision_aware, which is off here ({why})")
    return {"collision_aware": aware, "collision_aware_explicit": explicit, "clear_offset_tries": tries}
