"""The ball-end tool, as CAM users define it, and its axial layout.

All lengths are measured along the tool axis ``t`` (tip -> spindle, SPEC 1) from
the ball centre CL (``z = 0``), positive toward the spindle::

    z = -R                      tool tip (lowest point of the ball)
    z = 0                       CL, the ball centre
    z = flute_length            end of the cutting part (ball + fluted flank, radius R)
    z = neck_end                end of the optional neck (diameter neck_diameter)
    z = gauge_length            holder face: end of the visible shank (stick-out from CL)
    z = length_to_spindle_mm    holder end = spindle nose

``flute_length`` is the cutting length **above the ball centre**: the fluted
cylinder of radius R reaches from CL up to ``z = flute_length``; the cutting
length measured from the tip is ``flute_length + R``. It must be at least R so
that the whole ball lies in the cutting part (the cut simulation models the
cutter as that ball, ``cut.py``).

Body names (SPEC 8 body list): the cutting part (ball and flutes) is ``ball``;
the neck and the shank are both ``shank`` (neither may touch material; a neck is
a thinner first piece of the shank); the holder is ``holder``. The spindle
housing from the spindle nose up to the platform is the scene's ``spindle``, so
``length_to_spindle_mm`` must not exceed the machine's ``ell`` (the distance
from the platform joint plane to CL); the pipeline checks that.

Defaults suit R = 2.5 (a 5 mm ball-end mill): flutes 3R above CL (cutting
length 4R = 10 mm from the tip), no neck, shank diameter 2R, 15 mm visible
shank (stick-out 25 mm from the tip), holder 30 mm diameter x 40 mm
(a collet chuck with its nut).
"""
from __future__ import annotations

from dataclasses import dataclass

__all__ = ["Tool", "ToolSegment", "TOOL_KEYS"]

TOOL_KEYS = (
    "radius",
    "flute_length",
    "neck_diameter",
    "neck_length",
    "shank_diameter",
    "shank_length",
    "holder_diameter",
    "holder_length",
)


@dataclass(frozen=True)
class ToolSegment:
    """One coaxial solid of the tool: a cylinder ``z_from..z_to`` of ``radius``.

    ``body`` is the SPEC 8 body name (``ball``, ``shank``, ``holder``); ``part``
    the CAM name (``ball``, ``flutes``, ``neck``, ``shank``, ``holder``);
    ``cutting`` says whether it removes material. The ``ball`` part is a sphere of
    ``radius`` centred at CL (its ``z_from..z_to`` is ``-R..0``, the lower
    hemisphere; its upper half lies inside ``flutes``).
    """

    body: str
    part: str
    z_from: float
    z_to: float
    radius: float
    cutting: bool

    def __iter__(self):  # unpacks as (name, z_from, z_to, radius)
        return iter((self.body, self.z_from, self.z_to, self.radius))


@dataclass(frozen=True)
class Tool:
    """A ball-end mill and its holder (mm), coaxial on the tool axis.

    Parameters
    ----------
    radius : float
        Ball radius R.
    flute_length : float
        Cutting length above the ball centre (>= R); default 3R.
    neck_diameter, neck_length : float
        Optional neck right above the flutes (``neck_length = 0``: none);
        ``neck_diameter <= 2R`` (a relieved neck), default 2R.
    shank_diameter : float
        Default 2R; must be >= 2R (the brief's rule: no shank thinner than the
        cutter) and >= the neck.
    shank_length : float
        Visible shank between the neck (or flutes) and the holder face.
    holder_diameter, holder_length : float
        The holder (collet chuck), a cylinder from the holder face to the
        spindle nose; ``holder_diameter >= shank_diameter``.
    """

    radius: float = 2.5
    flute_length: float | None = None
    neck_diameter: float | None = None
    neck_length: float = 0.0
    shank_diameter: float | None = None
    shank_length: float = 15.0
    holder_diameter: float = 30.0
    holder_length: float = 40.0

    def __post_init__(self):
        R = float(self.radius)
        if self.flute_length is None:
            object.__setattr__(self, "flute_length", 3.0 * R)
        if self.neck_diameter is None:
            object.__setattr__(self, "neck_diameter", 2.0 * R)
        if self.shank_diameter is None:
            object.__setattr__(self, "shank_diameter", 2.0 * R)
        problems = _problems(self)
        if problems:
            key, msg = problems[0]
            raise ValueError(f"tool.{key}: {msg}")

    # -- derived lengths (mm, along t from CL) ----------------------------
    @property
    def neck_end(self) -> float:
        return self.flute_length + self.neck_length

    @property
    def gauge_length(self) -> float:
        """CL to the holder face: the stick-out measured from the ball centre."""
        return self.neck_end + self.shank_length

    @property
    def stick_out_mm(self) -> float:
        """Tool tip to the holder face (the usual CAM stick-out)."""
        return self.gauge_length + self.radius

    @property
    def length_to_spindle_mm(self) -> float:
        """CL to the spindle nose (the holder's far end); must be <= the machine's ``ell``."""
        return self.gauge_length + self.holder_length

    # -- layout -------------------------------------------------------------
    def parts(self) -> list[ToolSegment]:
        """Every coaxial piece, tip first (zero-length pieces left out)."""
        R = float(self.radius)
        out = [
            ToolSegment("ball", "ball", -R, 0.0, R, True),
            ToolSegment("ball", "flutes", 0.0, self.flute_length, R, True),
        ]
        if self.neck_length > 0:
            out.append(ToolSegment("shank", "neck", self.flute_length, self.neck_end, 0.5 * self.neck_diameter, False))
        if self.shank_length > 0:
            out.append(ToolSegment("shank", "shank", self.neck_end, self.gauge_length, 0.5 * self.shank_diameter, False))
        out.append(ToolSegment("holder", "holder", self.gauge_length, self.length_to_spindle_mm, 0.5 * self.holder_diameter, False))
        return out

    def segments(self) -> list[tuple[str, float, float, float]]:
        """Axial segments ``[(body, z_from, z_to, radius)]`` with SPEC 8 body names.

        ``ball`` spans ``-R .. flute_length`` (ball and flutes, radius R);
        ``shank`` may appear twice (neck, then shank); ``holder`` last.
        """
        R = float(self.radius)
        out = [("ball", -R, float(self.flute_length), R)]
        for p in self.parts()[2:]:
            out.append((p.body, p.z_from, p.z_to, p.radius))
        return out

    def non_cutting(self) -> list[ToolSegment]:
        """The pieces that must never touch material (neck, shank, holder)."""
        return [p for p in self.parts() if not p.cutting]

    def problems(self) -> list[tuple[str, str]]:
        """``[(key, message)]``: every rule of the class docstring this tool breaks, the
        most basic first (non-numbers, then signs, then the relations). Empty for a valid
        tool. The case reader (:func:`psk_verify.io.tables.read_tool`) names the first
        one's key; the constructor raises it as ``ValueError``."""
        return _problems(self)


def _problems(t: Tool) -> list[tuple[str, str]]:
    R = t.radius
    out: list[tuple[str, str]] = []
    vals = {k: getattr(t, k) for k in TOOL_KEYS}
    for k, v in vals.items():
        if not isinstance(v, (int, float)) or isinstance(v, bool) or v != v or v in (float("inf"), float("-inf")):
            out.append((k, f"expected a finite number (mm), got {v!r}"))
    if out:
        return out
    for k in ("radius", "neck_diameter", "shank_diameter", "holder_diameter", "holder_length"):
        if not vals[k] > 0:
            out.append((k, f"expected a positive length (mm), got {vals[k]}"))
    for k in ("neck_length", "shank_length"):
        if vals[k] < 0:
            out.append((k, f"expected a length >= 0 (mm), got {vals[k]}"))
    if out:
        return out
    if t.flute_length < R:
        out.append(("flute_length", f"expected >= radius {R} (the cutting length above the ball centre must hold the whole ball), got {t.flute_length}"))
    if t.neck_length > 0 and t.neck_diameter > 2 * R:
        out.append(("neck_diameter", f"expected <= 2 * radius = {2 * R} (a neck wider than the ball would rub the cut), got {t.neck_diameter}"))
    if t.shank_diameter < 2 * R:
        out.append(("shank_diameter", f"expected >= 2 * radius = {2 * R}, got {t.shank_diameter}"))
    if t.neck_length > 0 and t.shank_diameter < t.neck_diameter:
        out.append(("shank_diameter", f"expected >= neck_diameter {t.neck_diameter}, got {t.shank_diameter}"))
    if t.holder_diameter < t.shank_diameter:
        out.append(("holder_diameter", f"expected >= shank_diameter {t.shank_diameter}, got {t.holder_diameter}"))
    return out

