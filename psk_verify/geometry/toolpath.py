"""Toolpaths: the ball-end raster on the design surface (eqs 2, 4-8) and CL files (SPEC 8).

A toolpath is a sequence of steps, each a ball centre CL and a unit tool axis ``t``
(tip -> spindle) in the workpiece frame P. It comes either from :func:`raster`
("parallel, equally spaced" planar passes over the design surface, the paper's
section 6) or from a CL file (:func:`psk_verify.io.cl.read_cl_file`).

Frame at a contact point (eqs 2-4, with SPEC 2's fix of eq 4)::

    tau_tt = unit feed tangent (direction of travel)         (2)
    n      = unit outward normal                             (3)
    tau_tp = n x tau_tt     (the paper prints tau_tt x n)    (4, fixed)
    P_M_CC = [tau_tt  tau_tp  n]   right-handed, det = +1

The literal eq 4 (:func:`paper_binormal`) gives ``det [tau_tt, tau_tt x n, n] = -1``,
a left-handed frame: kept only so a test can show the difference.

Ball centre (eqs 5-6): ``CL = CC + R n``. Tool axis (eqs 7-8)::

    t = P_M_CC (cos(theta) sin(beta), sin(theta) sin(beta), cos(beta))

beta (lead) tilts the axis from n toward the feed direction, theta (turn) turns that
tilt about n.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputError
from .rotations import unit_axes
from ..tolerances import DEFAULT_TOLERANCES

__all__ = [
    "Toolpath",
    "RasterSpec",
    "cc_frame",
    "paper_binormal",
    "tool_axis",
    "raster",
    "MAX_RASTER_STEPS",
    "PATTERNS",
    "FEED_AXES",
]

PATTERNS = ("zigzag", "oneway")
FEED_AXES = ("x", "y")


def _frozen_array(a, shape_tail, name, dtype=float):
    arr = np.array(a, dtype=dtype)  # a private copy
    if arr.ndim != 1 + len(shape_tail) or arr.shape[1:] != tuple(shape_tail):
        raise ValueError(f"{name} must have shape (N{''.join(', ' + str(s) for s in shape_tail)}), got {arr.shape}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Toolpath:
    """A ball-end toolpath in the workpiece frame P (mm).

    Attributes
    ----------
    cl : (N, 3) ball centres CL.
    axis : (N, 3) unit tool axes t (tip -> spindle).
    pass_index : (N,) int, the pass each step belongs to (0-based; all 0 for a CL file).
    cc : (N, 3) contact points CC, or None (CL files).
    normal : (N, 3) unit outward surface normals at CC, or None.
    feed : (N, 3) unit feed tangents tau_tt (direction of travel), or None.
    source : where it came from (a file path or a description of the raster).
    tool_radius : ball radius R used to build it, or None (CL files).
    feed_mm_min : (N,) programmed feed rate of the move into each step (mm/min), NaN
        where the program gives none; None when the source has no feeds at all.
    rapid : (N,) bool, True where the move into the step is a rapid (positioning, not
        cutting) move; None = no rapid moves.
    source_line : (N,) int, the 1-based line of the input file where the step's record
        starts; None for a generated raster.
    warnings : what reading the file changed or doubted (strings naming the file, e.g.
        axes normalised from 4 decimals), shown in summary.json ``warnings``.
    notes : what the file said that the verifier took note of without changing anything
        (e.g. Heidenhain ``M128``), shown in summary.json ``notes``.

    Arrays are read-only copies. Equality is identity (``eq=False``): compare the
    arrays explicitly. ``axis`` is normalised on construction: every row must be
    unit within ``Tolerances.unit_axis`` (1e-6, the CL file's tolerance, so a
    file printed to 6 decimals is accepted) and is divided by its length
    (:func:`psk_verify.geometry.rotations.unit_axes`); a row farther off, zero or not
    finite raises ``ValueError`` naming the 0-based step.
    """

    cl: np.ndarray
    axis: np.ndarray
    pass_index: np.ndarray
    cc: np.ndarray | None = None
    normal: np.ndarray | None = None
    feed: np.ndarray | None = None
    source: str = ""
    tool_radius: float | None = None
    feed_mm_min: np.ndarray | None = None
    rapid: np.ndarray | None = None
    source_line: np.ndarray | None = None
    warnings: tuple = ()
    notes: tuple = ()

    def __post_init__(self):
        cl = _frozen_array(self.cl, (3,), "cl")
        n = cl.shape[0]
        object.__setattr__(self, "cl", cl)
        for name in ("axis", "cc", "normal", "feed"):
            val = getattr(self, name)
            if val is None and name != "axis":
                continue
            arr = _frozen_array(val, (3,), name)
            if arr.shape[0] != n:
                raise ValueError(f"{name} has {arr.shape[0]} rows, cl has {n}")
            if name == "axis":
                arr = unit_axes(arr, DEFAULT_TOLERANCES.unit_axis)
                arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        pi = _frozen_array(self.pass_index, (), "pass_index", dtype=np.int64)
        if pi.shape[0] != n:
            raise ValueError(f"pass_index has {pi.shape[0]} entries, cl has {n}")
        object.__setattr__(self, "pass_index", pi)
        for name, dtype in (("feed_mm_min", np.float64), ("rapid", np.bool_), ("source_line", np.int64)):
            val = getattr(self, name)
            if val is None:
                continue
            arr = _frozen_array(val, (), name, dtype=dtype)
            if arr.shape[0] != n:
                raise ValueError(f"{name} has {arr.shape[0]} entries, cl has {n}")
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return int(self.cl.shape[0])

    @property
    def passes(self) -> int:
        """Number of passes (distinct pass indices)."""
        return int(np.unique(self.pass_index).size) if len(self) else 0


# --------------------------------------------------------------------------------------
# Raster specification
# --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RasterSpec:
    """How to lay out the raster (the case's ``[toolpath]`` table).

    stepover : mm > 0, plan distance between neighbouring passes.
    spacing : mm > 0, upper bound on the arc length between consecutive points of a
        pass; each pass is split into equal arcs, ``ceil(L / spacing)`` of them.
    lead_deg : beta in [0, 90), the tilt of t from n toward the feed (eq 7).
    turn_deg : theta, the turn of that tilt about n (eq 7), finite.
    max_surface_tilt_deg : region where the normal is within this angle of +z, in
        (0, 90]; None = the whole surface.
    region_box : ``[[x0, y0], [x1, y1]]`` plan box in P (x0 < x1, y0 < y1), or None.
    feed_axis : "x" (passes are sections y = const fed along x) or "y".
    pattern : "zigzag" (every other pass reversed) or "oneway" (all fed the + way).
    case_file : the case file it was read from (not compared); when set, :func:`raster`
        reports an empty region as an InputError naming that file and ``toolpath``.
    """

    stepover: float
    spacing: float
    lead_deg: float = 0.0
    turn_deg: float = 0.0
    max_surface_tilt_deg: float | None = None
    region_box: tuple | None = None
    feed_axis: str = "x"
    pattern: str = "zigzag"
    case_file: str | None = field(default=None, compare=False)

    def __post_init__(self):
        def finite(x):
            return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)

        if not (finite(self.stepover) and self.stepover > 0):
            raise ValueError(f"stepover must be > 0 mm, got {self.stepover!r}")
        if not (finite(self.spacing) and self.spacing > 0):
            raise ValueError(f"spacing must be > 0 mm, got {self.spacing!r}")
        if not (finite(self.lead_deg) and 0 <= self.lead_deg < 90):
            raise ValueError(f"lead_deg must be in [0, 90), got {self.lead_deg!r}")
        if not finite(self.turn_deg):
            raise ValueError(f"turn_deg must be finite, got {self.turn_deg!r}")
        t = self.max_surface_tilt_deg
        if t is not None and not (finite(t) and 0 < t <= 90):
            raise ValueError(f"max_surface_tilt_deg must be in (0, 90] or None, got {t!r}")
        if self.region_box is not None:
            b = np.asarray(self.region_box, float)
            if b.shape != (2, 2) or not np.all(np.isfinite(b)) or not np.all(b[1] > b[0]):
                raise ValueError(f"region_box must be [[x0, y0], [x1, y1]] with x0 < x1, y0 < y1, got {self.region_box!r}")
            object.__setattr__(self, "region_box", tuple(tuple(float(v) for v in row) for row in b))
        if self.feed_axis not in FEED_AXES:
            raise ValueError(f"feed_axis must be one of {FEED_AXES}, got {self.feed_axis!r}")
        if self.pattern not in PATTERNS:
            raise ValueError(f"pattern must be one of {PATTERNS}, got {self.pattern!r}")
        for name in ("stepover", "spacing", "lead_deg", "turn_deg"):
            object.__setattr__(self, name, float(getattr(self, name)))
        if t is not None:
            object.__setattr__(self, "max_surface_tilt_deg", float(t))


# --------------------------------------------------------------------------------------
# Frames and the tool axis (eqs 2-4, 7-8)
# --------------------------------------------------------------------------------------
def _unit(v, what):
    v = np.asarray(v, float)
    nrm = np.linalg.norm(v, axis=-1, keepdims=True)
    if np.any(nrm == 0) or not np.all(np.isfinite(nrm)):
        raise ValueError(f"{what} vanishes or is not finite")
    return v / nrm


def cc_frame(surface, u, v, feed_sign):
    """``(tau_tt, tau_tp, n)`` at ``S(u, v)``, feeding along the iso-v curve (eqs 2-4).

    ``tau_tt = feed_sign * S_u / |S_u|`` (eq 2; feed_sign = +1 travels with increasing
    u), ``n`` the outward normal (eq 3), ``tau_tp = n x tau_tt`` (eq 4 as fixed in
    SPEC 2: right-handed, ``det [tau_tt tau_tp n] = +1``). Arrays (..., 3).
    """
    _, su, _ = surface.evaluate(u, v)
    sign = np.asarray(feed_sign, float)[..., None]
    tau_tt = sign * _unit(su, "S_u (feed tangent)")
    n = surface.normal(u, v)
    tau_tp = np.cross(n, tau_tt)
    return tau_tt, tau_tp, n


def paper_binormal(tau_tt, n):
    """The literal eq 4, ``tau_tp = tau_tt x n``: with columns ``[tau_tt tau_tp n]`` this
    frame is **left-handed** (det = -1). Not used by the raster; see :func:`cc_frame`."""
    return np.cross(tau_tt, n)


def tool_axis(tau_tt, tau_tp, n, lead_rad, turn_rad):
    """Eqs 7-8: ``t = [tau_tt tau_tp n] (cos th sin b, sin th sin b, cos b)``.

    Equals ``R(n, theta) R(tau_tp, beta) n``: beta tilts t from n toward tau_tt,
    theta turns the tilt about n. Broadcasts over leading axes.
    """
    b = np.asarray(lead_rad, float)[..., None]
    th = np.asarray(turn_rad, float)[..., None]
    return (np.cos(th) * np.sin(b)) * tau_tt + (np.sin(th) * np.sin(b)) * tau_tp + np.cos(b) * n


# --------------------------------------------------------------------------------------
# Raster
# --------------------------------------------------------------------------------------
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)
_PANELS = 64


class _Arc:
    """Arc length along a section, by 8-point Gauss-Legendre on 64 panels (smooth speed)."""

    def __init__(self, surface, feed_axis, level, s0, s1):
        self.surface, self.feed_axis, self.level = surface, feed_axis, level
        self.edges = np.linspace(s0, s1, _PANELS + 1)
        panel = self.integral(self.edges[:-1], self.edges[1:])
        self.cum = np.concatenate([[0.0], np.cumsum(panel)])
        self.length = float(self.cum[-1])

    def speed(self, s):
        _, dS, _ = self.surface.section_eval(self.feed_axis, self.level, s)
        return np.linalg.norm(dS, axis=-1)

    def integral(self, a, b):
        mid, half = 0.5 * (a + b), 0.5 * (b - a)
        nodes = mid[:, None] + half[:, None] * _GL_X
        return half * (self.speed(nodes) @ _GL_W)

    def arc(self, s):
        k = np.clip(np.searchsorted(self.edges, s, side="right") - 1, 0, _PANELS - 1)
        return self.cum[k] + self.integral(self.edges[k], s)

    def invert(self, targets):
        """Parameters at the given arc lengths: Newton from linear interpolation of the
        panel table, then bisection inside the panel for any point Newton left with a
        residual above 1e-12 of the length (e.g. where the speed vanishes)."""
        targets = np.asarray(targets, float)
        s = np.interp(targets, self.cum, self.edges)
        lo, hi = self.edges[0], self.edges[-1]
        for _ in range(6):
            sp = self.speed(s)
            step = np.divide(self.arc(s) - targets, sp, out=np.zeros_like(s), where=sp > 0)
            s = np.clip(s - step, lo, hi)
        tol = 1e-12 * max(self.length, 1e-300)
        bad = ~(np.abs(self.arc(s) - targets) <= tol)
        if bad.any():
            t = targets[bad]
            k = np.clip(np.searchsorted(self.cum, t, side="right") - 1, 0, _PANELS - 1)
            a, b = self.edges[k], self.edges[k + 1]
            for _ in range(60):
                mid = 0.5 * (a + b)
                below = self.arc(mid) < t
                a = np.where(below, mid, a)
                b = np.where(below, b, mid)
            s[bad] = 0.5 * (a + b)
        return s


MAX_RASTER_STEPS = 1_000_000
"""Most points a raster may have: the scale the pipeline is tested at
(``test_million_steps``). A ``stepover`` or ``spacing`` implying more is refused
before the points are generated, naming the key."""


def raster(surface, spec: RasterSpec, tool_radius: float) -> Toolpath:
    """Parallel, equally spaced planar passes over the surface (paper section 6).

    Passes are the sections ``{cross = level}`` (cross = y for feed_axis "x"), the levels
    ``stepover`` apart and centred in the cross range of the region (so the region's
    edges in the cross direction stay within ``stepover / 2`` of the outer passes).
    Each pass keeps the part of the section inside the region (normal within
    ``max_surface_tilt_deg`` of +z and plan point in ``region_box``), both ends
    included, split into ``ceil(L / spacing)`` equal arcs. A level where the section
    is a single point with no feed direction (the ellipsoid's poles y = ±b) or misses
    the region is skipped. ``zigzag`` reverses every other (kept) pass.

    Per point: CC on the surface, n (eq 3), tau_tt the unit direction of travel (eq 2;
    the chord to the neighbour where the analytic tangent vanishes), tau_tp = n x tau_tt
    (eq 4 fixed), ``CL = CC + R n`` (eqs 5-6), t from eqs 7-8.

    Raises ValueError (InputError naming ``spec.case_file`` and ``toolpath`` when the
    spec came from a case file) if the region holds no pass or a feed direction is
    undefined.
    """
    R = float(tool_radius)
    if not (math.isfinite(R) and R > 0):
        raise ValueError(f"tool_radius must be > 0 mm, got {tool_radius!r}")
    beta = math.radians(spec.lead_deg)
    theta = math.radians(spec.turn_deg)
    tilt = None if spec.max_surface_tilt_deg is None else math.radians(spec.max_surface_tilt_deg)
    box = spec.region_box
    fa = spec.feed_axis
    def fail(msg):
        if spec.case_file is not None:
            return InputError(spec.case_file, "toolpath", msg)
        return ValueError(msg)

    cross = surface.section_cross_range(fa, tilt, box)
    if cross is None:
        raise fail("the raster region (region_box, max_surface_tilt_deg) contains no point of the surface")
    lo, hi = cross

    def too_many(key, count):
        msg = (f"the raster would have {'' if key == 'stepover' else 'over '}{count:.3g} {'passes' if key == 'stepover' else 'points'} "
               f"(stepover = {spec.stepover:g} mm, spacing = {spec.spacing:g} mm), more than the "
               f"{MAX_RASTER_STEPS:,} steps a program may have: use a larger {key}")
        if spec.case_file is not None:
            return InputError(spec.case_file, f"toolpath.{key}", msg)
        return ValueError(msg)

    # the work the spec implies is counted before anything is allocated (a stepover of
    # 1e-9 mm asked for 350 GiB, one of 5e-324 overflowed int(): issue 18)
    passes = (hi - lo) / spec.stepover
    if not passes < MAX_RASTER_STEPS:
        raise too_many("stepover", passes)
    npass = int(math.floor(passes + 1e-9)) + 1
    levels = 0.5 * (lo + hi) + (np.arange(npass) - 0.5 * (npass - 1)) * spec.stepover
    arcs = []
    total = 0.0
    for level in levels:
        iv = surface.section_interval(fa, float(level), tilt, box)
        if iv is None:
            continue
        s0, s1 = iv
        arc = _Arc(surface, fa, float(level), s0, s1) if s1 > s0 else None
        total += 1.0 + (0.0 if arc is None else math.ceil(arc.length / spec.spacing))
        if not total <= MAX_RASTER_STEPS:
            raise too_many("spacing", total)
        arcs.append((level, s0, s1, arc))

    cc_l, n_l, tt_l, pi_l = [], [], [], []
    k = 0
    for level, s0, s1, arc in arcs:
        if arc is not None:
            m = max(1, int(math.ceil(arc.length / spec.spacing)))
            s = arc.invert(np.linspace(0.0, arc.length, m + 1))
            s[0], s[-1] = s0, s1
        else:
            s = np.array([s0])
        S, dS, n = surface.section_eval(fa, float(level), s)
        try:
            tangent = _feed_tangent(S, dS, level)
        except ValueError as exc:
            raise fail(str(exc)) from None
        if spec.pattern == "zigzag" and k % 2 == 1:
            S, n, tangent = S[::-1], n[::-1], -tangent[::-1]
        cc_l.append(S)
        n_l.append(n)
        tt_l.append(tangent)
        pi_l.append(np.full(len(S), k))
        k += 1
    if k == 0:
        raise fail("the raster region (region_box, max_surface_tilt_deg) contains no pass: every level misses it")
    cc = np.concatenate(cc_l)
    n = np.concatenate(n_l)
    tau_tt = np.concatenate(tt_l)
    tau_tp = np.cross(n, tau_tt)
    t = tool_axis(tau_tt, tau_tp, n, beta, theta)
    t /= np.linalg.norm(t, axis=1, keepdims=True)  # already unit; removes rounding (Toolpath checks it)
    source = (
        f"raster({surface.kind}, feed_axis={fa}, pattern={spec.pattern}, stepover={spec.stepover:g}, "
        f"spacing={spec.spacing:g}, lead_deg={spec.lead_deg:g}, turn_deg={spec.turn_deg:g}, "
        f"max_surface_tilt_deg={spec.max_surface_tilt_deg}, region_box={spec.region_box}, R={R:g})"
    )
    return Toolpath(cl=cc + R * n, axis=t, pass_index=np.concatenate(pi_l), cc=cc, normal=n,
                    feed=tau_tt, source=source, tool_radius=R)


def _feed_tangent(S, dS, level):
    """Unit tangent in the +s direction; the chord where the analytic one vanishes."""
    nrm = np.linalg.norm(dS, axis=1)
    scale = max(1.0, float(np.max(np.abs(S))))
    bad = nrm <= 1e-12 * scale
    tangent = np.divide(dS, nrm[:, None], out=np.zeros_like(dS), where=~bad[:, None])
    if bad.any():
        if len(S) < 2:
            raise ValueError(f"pass at level {level:g}: a single point with no feed direction "
                             "(the surface tangent and the chord both vanish)")
        nxt = np.minimum(np.arange(len(S)) + 1, len(S) - 1)
        prv = np.maximum(np.arange(len(S)) - 1, 0)
        chord = S[nxt] - S[prv]
        cn = np.linalg.norm(chord, axis=1)
        if np.any(bad & (cn <= 1e-12 * scale)):
            raise ValueError(f"pass at level {level:g}: the feed direction is undefined "
                             "(the surface tangent and the chord both vanish)")
        tangent[bad] = chord[bad] / cn[bad, None]
    return tangent
