"""The bodies of the collision scene, their shapes and where they are attached.

Every body is one or more rigid *pieces*, each a primitive (cylinder, box,
sphere, ellipsoid) or a triangle mesh, fixed in one of four frames:

``machine`` (H0)
    ``base``: the base plate, a disc whose lower face is the base joint plane.
``leg`` (one per leg)
    ``legj`` is a telescopic strut of diameter ``leg_diameter`` along
    ``s_j = (A_j - B_j)/|A_j - B_j|``: a *housing* cylinder fixed at the base joint
    B_j and a *rod* cylinder fixed at the platform joint A_j, each of length
    ``stage_length <= d_min`` so neither passes the other joint. They overlap
    over the whole stroke only if ``d_max <= 2 d_min``; the paper machine has
    950 > 2 * 250, so a two-piece strut between its joints would come apart.
    The strut then has ``stages = ceil(d_max / stage_length)`` stages (4 on the
    paper machine), the middle ones spaced evenly (:class:`LegStrut`): their
    union is exactly the flat-ended cylinder from B_j to A_j at every length,
    each FCL object keeps its shape and only its transform changes. The
    capsule of ``[B_j, A_j]`` (the kinematic core's) is its lower bound.
``platform`` (HD: joint plane z = 0, tool axis +z, CL at ``(0, 0, -ell)``)
    ``platform`` disc below the joint plane; ``spindle`` housing below it, down
    to the spindle nose; then ``holder``, ``shank``, ``ball`` along the tool axis.
``table`` (frame P, moving with the table offsets)
    ``table`` slab, ``fixture`` block, ``stock``, ``part`` (the design solid).

Case keys (all optional, defaults for the paper machine in brackets; lengths mm)
------------------------------------------------------------------------------
Read by :func:`psk_verify.io.scene_keys.scene_geometry_from_case`; this module takes
only numbers, meshes and records.

``[machine.legs]``  stage_length [d_min], stages [max(2, ceil(d_max / stage_length))].
``[machine.base]``  plate_radius [max |B_j - S_RB|_xy + leg_diameter], plate_thickness [30],
    or ``mesh`` + ``mesh_units`` (in H0).
``[machine.platform]``  plate_radius [max |A_j|_xy + leg_diameter], plate_thickness [20].
``[machine.spindle]``  diameter [100]; it spans from the platform's lower face to
    the nose ``Tool.length_to_spindle_mm`` above CL; or ``mesh`` + ``mesh_units`` (in HD).
``[tool]``  read by :func:`psk_verify.io.tables.read_tool` (ball and flutes are
    ``ball``, neck and shank ``shank``, then ``holder``); ``holder_mesh`` +
    ``holder_mesh_units`` (in HD) replace the holder cylinder.
``[machine.table]``  slab_size [800, 800, 50] (x, y, thickness), slab_center_xy (P)
    [part's centre], fixture_size [0.6 x the part's (or stock's) footprint, height
    50: it stays under the part, so a path down to the part's base meets no fixture
    edge], top of the fixture at the part's lowest point; or ``fixture_mesh`` + ``fixture_mesh_units``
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
shank, ball; table, fixture, stock, part; the stages of one leg). A leg
touches both plates at its joints (``legj``-``base``, ``legj``-``platform``). The
ball in the stock or part is the cut, and shank or holder in the in-process
stock belongs to the cut check: ``ball-stock``, ``ball-part``, ``shank-stock``,
``holder-stock``. Shank, holder and spindle touching the part are collisions.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from itertools import combinations

import numpy as np

from ..errors import InputError
from ..vocabulary import BODY_INDEX, BODY_NAMES, LEG_PAIRS, PLATFORM_GROUP, TABLE_GROUP, pair_name  # noqa: F401 (re-exported)

__all__ = [
    "BODY_NAMES",
    "LEG_PAIRS",
    "Piece",
    "LegStrut",
    "MachineArrays",
    "SceneGeometry",
    "allowed_pairs",
    "pair_name",
    "tool_pieces_from",
    "DEFAULT_CLEARANCE_MM",
]

# BODY_NAMES, BODY_INDEX, LEG_PAIRS, PLATFORM_GROUP, TABLE_GROUP, pair_name: re-exported
# from psk_verify.vocabulary (their one definition)
DEFAULT_CLEARANCE_MM = 1.0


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
    """Telescopic strut: ``stages`` coaxial cylinders of ``stage_length`` and ``diameter`` (mm).

    Stage i starts ``i (d - stage_length) / (stages - 1)`` from the base joint along
    the leg: stage 0 (the housing) is fixed at B_j, the last (the rod) ends at A_j,
    the middle ones are spaced evenly. Consecutive stages overlap while
    ``d <= stages * stage_length``, and no stage leaves ``[B_j, A_j]`` while
    ``d >= stage_length``: over the stroke their union is exactly the flat-ended
    cylinder from B_j to A_j, each piece keeping its shape.
    """

    diameter: float
    stages: int
    stage_length: float

    @property
    def radius(self) -> float:
        return 0.5 * self.diameter

    def starts(self, d: np.ndarray) -> np.ndarray:
        """Axial start of every stage from B for leg lengths d (...,) -> (..., stages)."""
        f = np.arange(self.stages) / (self.stages - 1)
        return (np.asarray(d, float)[..., None] - self.stage_length) * f

    def check(self, stroke: tuple[float, float], file: str = "<machine>", key: str = "machine.legs") -> None:
        """Refuse struts that come apart or poke through a joint within the stroke."""
        dmin, dmax = stroke
        if self.stages < 2:
            raise InputError(file, key + ".stages", f"expected at least 2 stages, got {self.stages}")
        if self.stages > MAX_STAGES:
            raise InputError(file, key + ".stages", f"expected at most {MAX_STAGES} stages, got {self.stages}")
        if self.stages * self.stage_length < dmax:
            raise InputError(file, key, f"stages * stage_length = {self.stages * self.stage_length:g} < d_max = {dmax:g}: "
                             "the strut comes apart at full extension")
        if self.stage_length > dmin + 1e-9:
            raise InputError(file, key + ".stage_length", f"{self.stage_length:g} > d_min = {dmin:g}: "
                             "a stage passes the far joint at full retraction")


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
    def coerce(cls, m, workpiece_origin=None) -> "MachineArrays":
        """Accept any object (the core's ``Machine``) carrying these attributes;
        ``workpiece_origin`` where the record has none (the core keeps it on the Case)."""
        if isinstance(m, cls) and workpiece_origin is None:
            return m
        return cls(
            base_joints=np.asarray(m.base_joints, float),
            platform_joints=np.asarray(m.platform_joints, float),
            ell=float(m.ell),
            stroke=(float(m.stroke[0]), float(m.stroke[1])),
            leg_diameter=float(m.leg_diameter),
            workpiece_origin=np.asarray(m.workpiece_origin if workpiece_origin is None else workpiece_origin, float),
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


def z_cylinder(body: str, frame: str, radius: float, z0: float, z1: float, xy=(0.0, 0.0)) -> Piece:
    """A cylinder piece on the frame's z axis (shifted to ``xy``) from ``z0`` to ``z1``."""
    return Piece(body, "cylinder", frame, (float(radius), float(z1 - z0)), np.eye(3),
                 np.array([xy[0], xy[1], 0.5 * (z0 + z1)], float))


MAX_BODY_RADIUS_MM = 1000.0
MAX_BODY_MM = 5000.0
"""Largest primitive scene bodies: cylinders of radius up to ``MAX_BODY_RADIUS_MM``,
every other dimension (cylinder length, box side, ellipsoid semi-axis) up to
``MAX_BODY_MM``. FCL's signed distance (GJK/EPA) segfaults near contact on larger
cylinders: a spindle of diameter 1e6 mm killed the process (exit 139, issue 18); in
near-contact poses against the 800 mm table slab, radius 5,000 and 10,000 crashed in
some runs of 5,000 poses, radius 2,000 x 1 mm once, radius 1,000 never in 20,000
(docs/decisions.md). A body beyond them is refused naming the key that sizes it."""

_BODY_KEYS = {
    "leg": ("machine.hexapod.leg_diameter", "machine.legs.stage_length"),
    "base": ("machine.base.plate_radius", "machine.base.plate_thickness"),
    "platform": ("machine.platform.plate_radius", "machine.platform.plate_thickness"),
    "spindle": ("machine.spindle.diameter", "machine.spindle.diameter"),
    "part": ("workpiece.semi_axes", "workpiece.semi_axes"),
    "stock": ("workpiece.stock_box", "workpiece.stock_box"),
    "fixture": ("machine.table.fixture_size", "machine.table.fixture_size"),
    "table": ("machine.table.slab_size", "machine.table.slab_size"),
}


def check_body_sizes(pieces, legs, file: str, given: set[str] | frozenset = frozenset()) -> None:
    """Refuse primitive bodies beyond :data:`MAX_BODY_RADIUS_MM` / :data:`MAX_BODY_MM`,
    naming the key that sizes the body (``tool`` for the tool's pieces); ``given``: the
    keys the case set, so that a size that came from a default says so."""
    items = [("leg", "cylinder", (legs.radius, legs.stage_length))]
    items += [(p.body, p.kind, tuple(float(d) for d in p.dims)) for p in pieces if p.kind != "mesh"]

    def note(key):
        return "" if key in given or key == "tool" else " (its default, derived from other keys)"

    for body, kind, dims in items:
        radius_key, size_key = _BODY_KEYS.get(body, ("tool", "tool"))
        if kind == "cylinder" and not dims[0] <= MAX_BODY_RADIUS_MM:
            raise InputError(file, radius_key, f"the {body} body is a cylinder of radius {dims[0]:.6g} mm{note(radius_key)}, over the "
                             f"{MAX_BODY_RADIUS_MM:g} mm the collision library handles reliably")
        size = max(dims[1:] if kind == "cylinder" else dims)
        if not size <= MAX_BODY_MM:
            raise InputError(file, size_key,
                             f"the {body} body ({kind}) has a dimension of {size:.6g} mm{note(size_key)}, over the {MAX_BODY_MM:g} mm "
                             "the collision library handles reliably")


MAX_STAGES = 100
"""Most telescoping stages a leg strut may have (real struts have 2-5): a stroke whose default
(``d_max / d_min``) or given ``stage_length`` needs more is refused rather than built."""


def strut_stages(dmax: float, stage_length: float) -> int | None:
    """``max(2, ceil(d_max / stage_length))``, or None when that exceeds :data:`MAX_STAGES`."""
    ratio = float(dmax) / float(stage_length)
    if not ratio <= MAX_STAGES:  # also inf / nan
        return None
    return max(2, int(np.ceil(ratio - 1e-12)))


def tool_pieces_from(tool, ell: float) -> list[Piece]:
    """Ball, flutes, neck, shank, holder (``Tool.segments()``) as HD pieces (CL at z = -ell).

    The ``ball`` body is the sphere of radius R at CL plus the fluted cylinder
    ``0 .. flute_length`` (both cut: contact with stock or part is the cut's).
    """
    zc = -float(ell)
    R = float(tool.radius)
    out = [Piece("ball", "sphere", "platform", (R,), np.eye(3), np.array([0.0, 0.0, zc]))]
    for body, z0, z1, r in tool.segments():
        z0 = max(float(z0), 0.0) if body == "ball" else float(z0)
        if z1 - z0 > 0:
            out.append(z_cylinder(body, "platform", r, zc + z0, zc + float(z1)))
    return out


def part_piece(surface) -> Piece:
    """The design solid as a piece: an ellipsoid primitive when the surface is one
    (exact distances, no tessellation), else its ``solid_mesh``."""
    axes = getattr(surface, "semi_axes", None)
    kind = getattr(surface, "kind", None)
    if axes is not None and kind == "ellipsoid":
        # FCL's ellipsoid is the whole ellipsoid: its distance never exceeds the
        # half-ellipsoid's, and equals it where the nearest point has z >= 0 (the
        # lower half sits inside the fixture)
        return Piece("part", "ellipsoid", "table", tuple(float(a) for a in axes))
    if kind == "plane":
        lo, hi = (np.asarray(b, float) for b in surface.bounds())
        return Piece("part", "box", "table", tuple(hi - lo), np.eye(3), 0.5 * (lo + hi))
    import trimesh

    solid = surface.solid_mesh(0.05)  # plain arrays (geometry imports no trimesh)
    mesh = trimesh.Trimesh(vertices=np.array(solid.vertices, np.float64), faces=np.array(solid.faces, np.int64),
                           process=False)
    mesh.metadata.update(solid.metadata)
    return Piece("part", "mesh", "table", (), mesh=mesh)


def piece_bounds(p: Piece) -> tuple[np.ndarray, np.ndarray]:
    """``(lo, hi)``: the piece's axis-aligned bounds in its frame."""
    c, h = p.local_aabb()
    return c - h, c + h
