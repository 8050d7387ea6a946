"""The bodies of the collision scene, their shapes and where they are attached.

Every body is one or more rigid *pieces*, each a primitive (cylinder, box,
sphere, ellipsoid) or a triangle mesh, fixed in one of four frames:

``machine`` (H0)
    ``base``: the base plate, a disc whose lower face is the base joint plane.
``leg`` (one per leg)
    ``legj`` is a telescopic strut of diameter ``leg_diameter``: a *housing*
    cylinder fixed at the base joint B_j, turning with the leg direction
    ``s_j = (A_j - B_j)/|A_j - B_j|``, covering ``[-housing_back, housing_front]``
    along ``s_j`` from B_j, and a *rod* cylinder fixed at the platform joint A_j,
    covering ``[d_j - rod_length, d_j]``. The two overlap over the whole stroke,
    so each piece keeps its shape and only its transform changes per step.
    With ``d_max > 2 d_min`` (the paper machine: 950 > 2*250) a strut that stays
    between its joints cannot overlap at full extension: the housing then
    reaches behind its base joint (a trunnion-mounted actuator, the housing
    passing through the base plate) by ``housing_back >= rod_length - d_min``.
``platform`` (HD: joint plane z = 0, tool axis +z, CL at ``(0, 0, -ell)``)
    ``platform`` disc below the joint plane; ``spindle`` housing below it, down
    to the spindle nose; then ``holder``, ``shank``, ``ball`` along the tool axis.
``table`` (frame P, moving with the table offsets)
    ``table`` slab, ``fixture`` block, ``stock``, ``part`` (the design solid).

Case keys (all optional, defaults for the paper machine in brackets; lengths mm)
------------------------------------------------------------------------------
``[machine.legs]``  housing_front [d_min - leg_diameter], rod_length
    [d_max - housing_front + leg_diameter], housing_back [max(0, rod_length - d_min)].
``[machine.base]``  plate_radius [max |B_j - S_RB|_xy + leg_diameter], plate_thickness [30],
    or ``mesh`` + ``mesh_units`` (in H0).
``[machine.platform]``  plate_radius [max |A_j|_xy + leg_diameter], plate_thickness [20].
``[machine.spindle]``  diameter [100]; it spans from the platform's lower face to
    the nose ``holder_length + stickout`` above CL; or ``mesh`` + ``mesh_units`` (in HD).
``[tool]``  radius (ball, required), shank_diameter [2 radius], stickout (CL to
    holder face) [30], holder_diameter [32], holder_length [40];
    or ``holder_mesh`` + ``holder_mesh_units`` (in HD).
``[machine.table]``  slab_size [800, 800, 50] (x, y, thickness), slab_center_xy (P)
    [part's centre], fixture_size [part footprint + 20, height 50], top of the
    fixture at the part's lowest point; or ``fixture_mesh`` + ``fixture_mesh_units``
    (in P). (``travel``, ``increment``, ``planner`` are the kinematic core's.)
``[workpiece]``  the part from the surface (an ``Ellipsoid`` is the FCL ellipsoid
    primitive: exact, no tessellation) or ``solid_mesh``; the stock as
    ``stock_box = [[x0,y0,z0],[x1,y1,z1]]`` (P), ``stock_allowance`` (the design
    solid grown by that much: distance = part distance - allowance, exact
    outside it) or ``stock_mesh``.
``[machine] clearance`` [1.0]: closer than this is ``near_miss`` (0 turns it off).

Allowed contacts (never reported)
---------------------------------
Pieces of one rigid group touch by construction (platform, spindle, holder,
shank, ball; table, fixture, stock, part; housing and rod of one leg). A leg
touches both plates at its joints (``legj``-``base``, ``legj``-``platform``). The
ball in the stock or part is the cut, and shank or holder in the in-process
stock belongs to the cut check: ``ball-stock``, ``ball-part``, ``shank-stock``,
``holder-stock``. Shank, holder and spindle touching the part are collisions.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations
from pathlib import Path

import numpy as np

from .casefile import Section
from .errors import InputError

__all__ = [
    "BODY_NAMES",
    "LEG_PAIRS",
    "Piece",
    "LegStrut",
    "MachineArrays",
    "SceneGeometry",
    "allowed_pairs",
    "pair_name",
    "scene_geometry_from_case",
    "DEFAULT_CLEARANCE_MM",
]

BODY_NAMES = (
    "leg1", "leg2", "leg3", "leg4", "leg5", "leg6",
    "base", "platform", "spindle", "holder", "shank", "ball",
    "table", "fixture", "stock", "part",
)  # SPEC 8 order: a pair names the lower-ordered body first
BODY_INDEX = {n: i for i, n in enumerate(BODY_NAMES)}
LEG_PAIRS = np.array(list(combinations(range(6), 2)))  # (15, 2), 0-based, (0,1),(0,2)...
DEFAULT_CLEARANCE_MM = 1.0
PLATFORM_GROUP = ("platform", "spindle", "holder", "shank", "ball")
TABLE_GROUP = ("table", "fixture", "stock", "part")


def pair_name(a: str, b: str) -> str:
    """``"spindle-part"``: the lower-ordered body (SPEC 8 list order) first."""
    ia, ib = BODY_INDEX[a], BODY_INDEX[b]
    return f"{a}-{b}" if ia < ib else f"{b}-{a}"


def allowed_pairs() -> frozenset[str]:
    """Body pairs whose contact is never reported (see the module docstring)."""
    out = set()
    for group in (PLATFORM_GROUP, TABLE_GROUP):
        out.update(pair_name(a, b) for a, b in combinations(group, 2))
    for j in range(1, 7):
        out.add(pair_name(f"leg{j}", "base"))
        out.add(pair_name(f"leg{j}", "platform"))
    out.update({"ball-stock", "ball-part", "shank-stock", "holder-stock"})
    return frozenset(out)


@dataclass(frozen=True)
class Piece:
    """One rigid FCL shape fixed in ``frame`` (``machine``, ``platform``, ``table``).

    ``kind``: ``cylinder`` (dims = radius, length; axis z, centred), ``box``
    (dims = full sizes), ``sphere`` (radius), ``ellipsoid`` (semi-axes),
    ``mesh`` (``mesh``: trimesh in frame coordinates, ``local`` ignored).
    ``R_local``, ``t_local``: the shape's pose in its frame.
    """

    body: str
    kind: str
    frame: str
    dims: tuple[float, ...] = ()
    R_local: np.ndarray = field(default_factory=lambda: np.eye(3))
    t_local: np.ndarray = field(default_factory=lambda: np.zeros(3))
    mesh: object | None = None

    def local_aabb(self) -> tuple[np.ndarray, np.ndarray]:
        """(centre, half extents) of the piece in its frame's coordinates."""
        if self.kind == "mesh":
            lo, hi = np.asarray(self.mesh.bounds, float)
            return 0.5 * (lo + hi), 0.5 * (hi - lo)
        if self.kind == "cylinder":
            r, L = self.dims
            h = np.array([r, r, 0.5 * L])
        elif self.kind == "box":
            h = 0.5 * np.asarray(self.dims, float)
        elif self.kind == "sphere":
            h = np.full(3, self.dims[0])
        elif self.kind == "ellipsoid":
            h = np.asarray(self.dims, float)
        else:  # pragma: no cover
            raise ValueError(self.kind)
        if self.kind == "cylinder":
            # exact AABB of a rotated cylinder: |a_i| L/2 + r sqrt(1 - a_i^2)
            a = self.R_local[:, 2]
            half = np.abs(a) * 0.5 * self.dims[1] + self.dims[0] * np.sqrt(np.clip(1.0 - a * a, 0.0, 1.0))
        else:
            half = np.abs(self.R_local) @ h
        return np.asarray(self.t_local, float).copy(), half

    def trimesh(self, sections: int = 48, own_frame: bool = False):
        """A display/export mesh of the piece in its frame's coordinates
        (``own_frame``: in the shape's own frame, before ``R_local, t_local``)."""
        import trimesh

        if self.kind == "mesh":
            return self.mesh.copy()
        T = np.eye(4)
        T[:3, :3] = self.R_local
        T[:3, 3] = self.t_local
        if self.kind == "cylinder":
            m = trimesh.creation.cylinder(radius=self.dims[0], height=self.dims[1], sections=sections)
        elif self.kind == "box":
            m = trimesh.creation.box(extents=self.dims)
        elif self.kind == "sphere":
            m = trimesh.creation.icosphere(subdivisions=3, radius=self.dims[0])
        else:
            m = trimesh.creation.icosphere(subdivisions=4, radius=1.0)
            m.apply_scale(self.dims)
        if not own_frame:
            m.apply_transform(T)
        return m


@dataclass(frozen=True)
class LegStrut:
    """Telescopic strut dimensions, mm (see the module docstring)."""

    diameter: float
    housing_front: float
    housing_back: float
    rod_length: float

    @property
    def radius(self) -> float:
        return 0.5 * self.diameter

    def check(self, stroke: tuple[float, float], file: str = "<machine>", key: str = "machine.legs") -> None:
        """Refuse struts that come apart or poke through a joint within the stroke."""
        dmin, dmax = stroke
        if self.housing_front + self.rod_length < dmax:
            raise InputError(file, key, f"housing_front + rod_length = {self.housing_front + self.rod_length:g} < d_max = {dmax:g}: "
                             "the rod leaves its housing at full extension")
        if self.rod_length - self.housing_back > dmin + 1e-9:
            raise InputError(file, key, f"rod_length - housing_back = {self.rod_length - self.housing_back:g} > d_min = {dmin:g}: "
                             "the rod pokes out behind its housing at full retraction")
        if self.housing_front > dmin + 1e-9:
            raise InputError(file, key, f"housing_front = {self.housing_front:g} > d_min = {dmin:g}: the housing passes its platform joint")


@dataclass(frozen=True)
class MachineArrays:
    """The hexapod arrays the scene needs (the kinematic core owns their meaning).

    ``base_joints`` (6, 3) H0; ``platform_joints`` (6, 3) HD (joint plane z = 0);
    ``ell``; ``stroke`` (d_min, d_max); ``leg_diameter``; ``workpiece_origin`` (3,) H0.
    """

    base_joints: np.ndarray
    platform_joints: np.ndarray
    ell: float
    stroke: tuple[float, float]
    leg_diameter: float
    workpiece_origin: np.ndarray

    @classmethod
    def coerce(cls, m) -> "MachineArrays":
        """Accept any object (the core's machine record) carrying these attributes."""
        if isinstance(m, cls):
            return m
        return cls(
            base_joints=np.asarray(m.base_joints, float),
            platform_joints=np.asarray(m.platform_joints, float),
            ell=float(m.ell),
            stroke=(float(m.stroke[0]), float(m.stroke[1])),
            leg_diameter=float(m.leg_diameter),
            workpiece_origin=np.asarray(m.workpiece_origin, float),
        )


@dataclass(frozen=True)
class SceneGeometry:
    """Everything the scene needs besides the machine arrays and the poses."""

    legs: LegStrut
    pieces: tuple[Piece, ...]  # non-leg pieces, one per body (stock may be absent)
    clearance: float = DEFAULT_CLEARANCE_MM
    stock_allowance: float | None = None  # stock = part grown by this (no own piece)
    part_surface: object | None = None  # the surface object, for exact distances / export
    ball_radius: float = 0.0

    def piece(self, body: str) -> Piece | None:
        for p in self.pieces:
            if p.body == body:
                return p
        return None

    @property
    def body_names(self) -> tuple[str, ...]:
        have = {p.body for p in self.pieces}
        if self.stock_allowance is not None:
            have.add("stock")
        return tuple(n for n in BODY_NAMES if n.startswith("leg") or n in have)


def _z_cylinder(body: str, frame: str, radius: float, z0: float, z1: float, xy=(0.0, 0.0)) -> Piece:
    return Piece(body, "cylinder", frame, (float(radius), float(z1 - z0)), np.eye(3),
                 np.array([xy[0], xy[1], 0.5 * (z0 + z1)], float))


def default_struts(stroke: tuple[float, float], diameter: float) -> LegStrut:
    """The documented default strut for a stroke (see the module docstring)."""
    dmin, dmax = stroke
    front = dmin - diameter
    if front <= 0:
        front = 0.5 * dmin
    rod = dmax - front + diameter
    back = max(0.0, rod - dmin)
    return LegStrut(diameter, front, back, rod)


def tool_stack(radius: float, shank_diameter: float, stickout: float, holder_diameter: float, holder_length: float,
               ell: float) -> list[Piece]:
    """Ball, shank and holder along the tool axis, in HD (CL at z = -ell)."""
    zc = -ell
    return [
        Piece("ball", "sphere", "platform", (float(radius),), np.eye(3), np.array([0.0, 0.0, zc])),
        _z_cylinder("shank", "platform", 0.5 * shank_diameter, zc, zc + stickout),
        _z_cylinder("holder", "platform", 0.5 * holder_diameter, zc + stickout, zc + stickout + holder_length),
    ]


def _mesh_piece(sec: Section, key: str, body: str, frame: str, case_dir, watertight: bool = True) -> Piece | None:
    if not sec.has(key):
        return None
    from .meshes import load_mesh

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
) -> SceneGeometry:
    """Read the scene's keys (module docstring) from the case's root section.

    ``machine``: a :class:`MachineArrays` or the core's machine record with the
    same attributes; ``surface``: the design surface (``psk_verify.surface``
    object, e.g. ``Ellipsoid``) or None when ``[workpiece] solid_mesh`` is given;
    ``tool``: a ``psk_verify.tool.Tool`` or None (then ``[tool]`` is read here);
    ``case_dir``: where relative mesh paths start (default: the case's directory).
    """
    m = MachineArrays.coerce(machine)
    if case_dir is None:
        case_dir = root.doc.path.parent
    D = m.leg_diameter
    mach = root.table("machine")
    clearance = mach.number("clearance", DEFAULT_CLEARANCE_MM, nonnegative=True, unit="mm")

    # legs
    legs_sec = mach.table("legs")
    dflt = default_struts(m.stroke, D)
    front = legs_sec.number("housing_front", dflt.housing_front, positive=True, unit="mm")
    rod = legs_sec.number("rod_length", m.stroke[1] - front + D if legs_sec.has("housing_front") else dflt.rod_length,
                          positive=True, unit="mm")
    back = legs_sec.number("housing_back", max(0.0, rod - m.stroke[0]), nonnegative=True, unit="mm")
    legs = LegStrut(D, front, back, rod)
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
        bp = _z_cylinder("base", "machine", r, z_base, z_base + th, xy=base_xy)
    pieces.append(bp)

    # platform disc (HD), below the joint plane
    plat = mach.table("platform")
    pr = plat.number("plate_radius", float(np.max(np.linalg.norm(m.platform_joints[:, :2], axis=1))) + D, positive=True, unit="mm")
    pt = plat.number("plate_thickness", 20.0, positive=True, unit="mm")
    pieces.append(_z_cylinder("platform", "platform", pr, -pt, 0.0))

    # tool (HD): ball, shank, holder
    tsec = root.table("tool")
    if tool is not None and hasattr(tool, "radius"):
        R = float(tool.radius)
    else:
        R = tsec.number("radius", positive=True, unit="mm")
    stack = _tool_dimensions(tsec, tool, R)
    shank_d, stickout, holder_d, holder_len = stack
    tool_pieces = tool_stack(R, shank_d, stickout, holder_d, holder_len, m.ell)
    hmesh = _mesh_piece(tsec, "holder_mesh", "holder", "platform", case_dir)
    if hmesh is not None:
        tool_pieces = [p for p in tool_pieces if p.body != "holder"] + [hmesh]
    pieces.extend(tool_pieces)

    # spindle housing (HD): platform lower face down to the nose
    sp = mach.table("spindle")
    smesh = _mesh_piece(sp, "mesh", "spindle", "platform", case_dir)
    if smesh is None:
        sd = sp.number("diameter", 100.0, positive=True, unit="mm")
        z_nose = -m.ell + stickout + holder_len
        if z_nose >= -pt:
            raise sp.error(None, f"no room for the spindle: CL + stickout + holder_length reaches z = {z_nose:g} in HD, "
                                 f"at or above the platform's lower face z = {-pt:g} (ell = {m.ell:g})")
        smesh = _z_cylinder("spindle", "platform", 0.5 * sd, z_nose, -pt)
    pieces.append(smesh)

    # workpiece (P): part, stock
    wp = root.table("workpiece")
    part = _mesh_piece(wp, "solid_mesh", "part", "table", case_dir)
    if part is None:
        if surface is None:
            raise wp.error(None, "the scene needs the design surface or [workpiece] solid_mesh")
        part = part_piece(surface)
    pieces.append(part)
    part_lo, part_hi = _piece_bounds(part)
    if part.kind != "mesh" and callable(getattr(surface, "bounds", None)):
        part_lo, part_hi = (np.asarray(b, float) for b in surface.bounds())  # the solid, e.g. a half-ellipsoid

    allowance = None
    stock = _mesh_piece(wp, "stock_mesh", "stock", "table", case_dir)
    if stock is None and wp.has("stock_box"):
        box = wp.array("stock_box", (2, 3), unit="mm")
        if not np.all(box[1] > box[0]):
            raise wp.error("stock_box", "expected [[x0,y0,z0],[x1,y1,z1]] with x0 < x1, y0 < y1, z0 < z1")
        stock = Piece("stock", "box", "table", tuple(box[1] - box[0]), np.eye(3), 0.5 * (box[0] + box[1]))
    if stock is None and wp.has("stock_allowance"):
        allowance = wp.number("stock_allowance", nonnegative=True, unit="mm")
    if stock is not None:
        pieces.append(stock)
        s_lo, s_hi = _piece_bounds(stock)
        part_lo, part_hi = np.minimum(part_lo, s_lo), np.maximum(part_hi, s_hi)
    elif allowance is not None:
        part_lo, part_hi = part_lo - allowance, part_hi + allowance

    # fixture and table slab (P)
    tab = mach.table("table")
    fix = _mesh_piece(tab, "fixture_mesh", "fixture", "table", case_dir)
    centre_xy = 0.5 * (part_lo[:2] + part_hi[:2])
    if fix is None:
        fsize = tab.array("fixture_size", (3,), None, unit="mm", positive=True)
        if fsize is None:
            fsize = np.r_[part_hi[:2] - part_lo[:2] + 20.0, 50.0]
        top = part_lo[2]
        fix = Piece("fixture", "box", "table", tuple(fsize), np.eye(3), np.r_[centre_xy, top - 0.5 * fsize[2]])
    pieces.append(fix)
    f_lo, _ = _piece_bounds(fix)
    ssize = tab.array("slab_size", (3,), np.array([800.0, 800.0, 50.0]), unit="mm", positive=True)
    sxy = tab.array("slab_center_xy", (2,), centre_xy, unit="mm")
    pieces.append(Piece("table", "box", "table", tuple(ssize), np.eye(3), np.r_[sxy, f_lo[2] - 0.5 * ssize[2]]))

    return SceneGeometry(legs=legs, pieces=tuple(pieces), clearance=float(clearance), stock_allowance=allowance,
                         part_surface=surface, ball_radius=R)


def _tool_dimensions(tsec: Section, tool, R: float) -> tuple[float, float, float, float]:
    """(shank_diameter, stickout, holder_diameter, holder_length) from the Tool or ``[tool]``."""
    if tool is not None and hasattr(tool, "scene_dimensions"):
        return tuple(float(x) for x in tool.scene_dimensions())
    shank_d = tsec.number("shank_diameter", 2.0 * R, positive=True, unit="mm")
    stickout = tsec.number("stickout", 30.0, positive=True, unit="mm")
    holder_d = tsec.number("holder_diameter", 32.0, positive=True, unit="mm")
    holder_len = tsec.number("holder_length", 40.0, positive=True, unit="mm")
    return shank_d, stickout, holder_d, holder_len


def part_piece(surface) -> Piece:
    """The design solid as a piece: an ellipsoid primitive when the surface is one
    (exact distances, no tessellation), else its ``solid_mesh``."""
    axes = getattr(surface, "semi_axes", None)
    if axes is not None and type(surface).__name__ == "Ellipsoid":
        return Piece("part", "ellipsoid", "table", tuple(float(a) for a in axes))
    mesh = surface.solid_mesh(0.05)
    return Piece("part", "mesh", "table", (), mesh=mesh)


def _piece_bounds(p: Piece) -> tuple[np.ndarray, np.ndarray]:
    c, h = p.local_aabb()
    return c - h, c + h
