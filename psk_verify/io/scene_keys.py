"""The collision scene's case keys -> a :class:`~psk_verify.scene.bodies.SceneGeometry`.

The scene's bodies (plates, struts, spindle, tool, fixture, table slab, stock, part)
are sized by the keys listed in :mod:`psk_verify.scene.bodies` (``[machine.legs]``,
``[machine.base]``, ``[machine.platform]``, ``[machine.spindle]``, ``[machine.table]``,
``[tool] holder_mesh``, ``[workpiece] solid_mesh / stock_*``, ``[machine] clearance``).
They are read here, at the edge, so that the scene takes only numbers, meshes and
records; every bad value is an :class:`~psk_verify.errors.InputError` naming the file
and the key.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .casefile import Section
from .meshes import load_mesh
from .tables import read_stock, read_tool
from ..errors import InputError
from ..scene.bodies import (
    DEFAULT_CLEARANCE_MM,
    MAX_STAGES,
    LegStrut,
    MachineArrays,
    Piece,
    SceneGeometry,
    check_body_sizes,
    part_piece,
    piece_bounds,
    strut_stages,
    tool_pieces_from,
    z_cylinder,
)

__all__ = ["scene_geometry_from_case", "scene_geometry_for"]


def _mesh_piece(sec: Section, key: str, body: str, frame: str, case_dir, watertight: bool = True) -> Piece | None:
    """``[<table>] <key>`` (+ ``<key>_units``) as a mesh piece of ``body`` in ``frame``, or None when absent."""
    if not sec.has(key):
        return None
    name = sec.string(key)
    units = sec.string(key + "_units", None)
    mesh = load_mesh(name, units=units, file=sec.doc.file, key=sec.key(key), case_dir=case_dir, watertight=watertight)
    return Piece(body, "mesh", frame, (), mesh=mesh)


def scene_geometry_from_case(
    root: Section,
    machine,
    *,
    surface=None,
    tool=None,
    case_dir: str | Path | None = None,
    stock=None,
    clearance: float | None = None,
) -> SceneGeometry:
    """Read the scene's keys (:mod:`psk_verify.scene.bodies` docstring) from the case's root section.

    ``machine``: a :class:`MachineArrays` or the core's machine record with the
    same attributes; ``surface``: the design surface (``psk_verify.geometry.surface``
    object, e.g. ``Ellipsoid``) or None when ``[workpiece] solid_mesh`` is given;
    ``tool``: a ``psk_verify.geometry.tool.Tool`` or None (then ``[tool]`` is read here by
    :func:`psk_verify.io.tables.read_tool`);
    ``case_dir``: where relative mesh paths start (default: the case's directory);
    ``stock``: a :class:`psk_verify.cut.stock.Stock` (allowance or box) or None (then
    ``[workpiece] stock_box / stock_allowance`` are read here by
    :func:`psk_verify.io.tables.read_stock`, no stock if absent);
    ``clearance``: the core's value or None (then ``[machine] clearance``).
    """
    m = MachineArrays.coerce(machine)
    if case_dir is None:
        case_dir = root.doc.path.parent
    D = m.leg_diameter
    mach = root.table("machine")
    if clearance is None:
        clearance = mach.number("clearance", DEFAULT_CLEARANCE_MM, nonnegative=True, unit="mm")

    # legs
    legs_sec = mach.table("legs")
    ls = legs_sec.number("stage_length", float(m.stroke[0]), positive=True, unit="mm")
    n_default = strut_stages(m.stroke[1], ls)
    if n_default is None and not legs_sec.has("stages"):
        where = legs_sec.key("stage_length") if legs_sec.has("stage_length") else "machine.hexapod.stroke"
        raise InputError(root.doc.file, where, f"d_max / stage_length = {m.stroke[1] / ls:g}: a leg strut of more than "
                         f"{MAX_STAGES} telescoping stages is not modelled (stage_length defaults to d_min)")
    n = legs_sec.integer("stages", n_default if n_default is not None else 2, minimum=2)
    legs = LegStrut(D, n, ls)
    legs.check(m.stroke, root.doc.file, legs_sec.prefix)

    pieces: list[Piece] = []
    z_base = float(np.mean(m.base_joints[:, 2]))
    base_xy = np.mean(m.base_joints[:, :2], axis=0)

    # base plate (H0)
    base = mach.table("base")
    bp = _mesh_piece(base, "mesh", "base", "machine", case_dir)
    if bp is None:
        r = base.number("plate_radius", float(np.max(np.linalg.norm(m.base_joints[:, :2] - base_xy, axis=1))) + D, positive=True, unit="mm")
        th = base.number("plate_thickness", 30.0, positive=True, unit="mm")
        bp = z_cylinder("base", "machine", r, z_base, z_base + th, xy=base_xy)
    pieces.append(bp)

    # platform disc (HD), below the joint plane
    plat = mach.table("platform")
    pr = plat.number("plate_radius", float(np.max(np.linalg.norm(m.platform_joints[:, :2], axis=1))) + D, positive=True, unit="mm")
    pt = plat.number("plate_thickness", 20.0, positive=True, unit="mm")
    pieces.append(z_cylinder("platform", "platform", pr, -pt, 0.0))

    # tool (HD): ball (and flutes), shank (and neck), holder, from psk_verify.geometry.tool
    if tool is None:
        tool = read_tool(root.table("tool"))
    R = float(tool.radius)
    tool_pieces = tool_pieces_from(tool, m.ell)
    hmesh = _mesh_piece(root.table("tool"), "holder_mesh", "holder", "platform", case_dir)
    if hmesh is not None:
        tool_pieces = [p for p in tool_pieces if p.body != "holder"] + [hmesh]
    pieces.extend(tool_pieces)
    nose = float(tool.length_to_spindle_mm)

    # spindle housing (HD): platform lower face down to the nose
    sp = mach.table("spindle")
    smesh = _mesh_piece(sp, "mesh", "spindle", "platform", case_dir)
    if smesh is None:
        sd = sp.number("diameter", 100.0, positive=True, unit="mm")
        z_nose = -m.ell + nose
        if z_nose >= -pt:
            raise sp.error(None, f"no room for the spindle: the tool and holder reach {nose:g} mm above CL, z = {z_nose:g} in HD, "
                                 f"at or above the platform's lower face z = {-pt:g} (ell = {m.ell:g})")
        smesh = z_cylinder("spindle", "platform", 0.5 * sd, z_nose, -pt)
    pieces.append(smesh)

    # workpiece (P): part, stock
    wp = root.table("workpiece")
    part = _mesh_piece(wp, "solid_mesh", "part", "table", case_dir)
    if part is None:
        if surface is None:
            raise wp.error(None, "the scene needs the design surface or [workpiece] solid_mesh")
        part = part_piece(surface)
    pieces.append(part)
    part_lo, part_hi = piece_bounds(part)
    if part.kind != "mesh" and callable(getattr(surface, "bounds", None)):
        part_lo, part_hi = (np.asarray(b, float) for b in surface.bounds())  # the solid, e.g. a half-ellipsoid

    allowance = None
    spec, stock = stock, _mesh_piece(wp, "stock_mesh", "stock", "table", case_dir)
    if stock is None and spec is None:
        spec = read_stock(wp, default_allowance=None)  # the case reader's keys and messages; absent: no stock
    if stock is None and spec is not None:
        if getattr(spec, "box", None) is not None:
            box = np.asarray(spec.box, float)
            stock = Piece("stock", "box", "table", tuple(box[1] - box[0]), np.eye(3), 0.5 * (box[0] + box[1]))
        elif getattr(spec, "allowance", None) is not None:
            allowance = float(spec.allowance)
    if stock is not None:
        pieces.append(stock)
        s_lo, s_hi = piece_bounds(stock)
        part_lo, part_hi = np.minimum(part_lo, s_lo), np.maximum(part_hi, s_hi)
    elif allowance is not None:
        part_lo, part_hi = np.r_[part_lo[:2] - allowance, part_lo[2]], part_hi + allowance  # sits on the fixture

    # fixture and table slab (P)
    tab = mach.table("table")
    fix = _mesh_piece(tab, "fixture_mesh", "fixture", "table", case_dir)
    centre_xy = 0.5 * (part_lo[:2] + part_hi[:2])
    if fix is None:
        fsize = tab.array("fixture_size", (3,), None, unit="mm", positive=True)
        if fsize is None:  # inside the part's footprint (an ellipse's inscribed box is 0.707)
            fsize = np.r_[0.6 * (part_hi[:2] - part_lo[:2]), 50.0]
        top = part_lo[2]
        fix = Piece("fixture", "box", "table", tuple(fsize), np.eye(3), np.r_[centre_xy, top - 0.5 * fsize[2]])
    pieces.append(fix)
    f_lo, _ = piece_bounds(fix)
    ssize = tab.array("slab_size", (3,), np.array([800.0, 800.0, 50.0]), unit="mm", positive=True)
    sxy = tab.array("slab_center_xy", (2,), centre_xy, unit="mm")
    pieces.append(Piece("table", "box", "table", tuple(ssize), np.eye(3), np.r_[sxy, f_lo[2] - 0.5 * ssize[2]]))

    check_body_sizes(pieces, legs, root.doc.file, set(root.doc.used))
    return SceneGeometry(legs=legs, pieces=tuple(pieces), clearance=float(clearance), stock_allowance=allowance,
                         part_surface=surface, ball_radius=R)


def scene_geometry_for(case) -> SceneGeometry:
    """The scene of a loaded case (``psk_verify.io.case.Case``): reads the scene keys
    from its document, with its machine, surface, tool, stock and clearance."""
    return scene_geometry_from_case(case.document.root(), MachineArrays.coerce(case.machine, case.workpiece_origin),
                                    surface=case.surface, tool=case.tool, stock=case.stock,
                                    clearance=case.clearance, case_dir=Path(case.path).parent)
