"""LinuxCNC exports of a verified program: ``program.ngc`` + ``genhexkins.hal`` and ``program-joint.ngc``.

``--format ngc`` (world space, LinuxCNC's ``genhexkins``)
    ``program.ngc``: one ``G1`` (``G0`` for a rapid move) per step with ``X Y Z`` the tool
    control point CL in the machine frame H0 (mm: program.csv ``x, y, z``), ``A B C`` the
    platform's roll, pitch, yaw in degrees with ``R = Rz(C) Ry(B) Rx(A)`` -- the rotation
    genhexkins builds from A, B, C (``pmRpyMatConvert``) -- unwrapped across the steps
    (:func:`~psk_verify.kinematics.motion.unwrapped_rpy`: no 360 deg jumps), and ``U V W``
    the table offsets dx, dy, dz (mm). ``genhexkins.hal``: the ``setp`` lines that make
    genhexkins' inverse kinematics, ``joint_i = |XYZ + R(A, B, C) a_i - b_i|``
    (``genhexKinematicsInverse``), give program.csv's ``d(i+1)``: its base frame is H0, so
    ``b_i = B_(i+1)`` (summary.json ``machine.base_joints``); its platform frame has its
    origin at CL and the axes of the platform frame HD, so ``a_i = A_(i+1)^HD + ell e_z``
    (our ``A_j = CL + R (A_j^HD + ell e_z)``, SPEC 8). ``spindle-offset``, ``tool-offset``
    and ``screw-lead`` are set to 0: genhexkins adds the two offsets to the z of every base
    *and* platform point, and the tool is already in ``a_i`` through ell; a non-zero screw
    lead would add a strut-length correction our legs (centre-to-centre distances) do not
    have. So ``tool-offset`` must not be netted to ``motion.tooloffset.z`` (hexapod-sim's
    ``kinematics.hal`` does) and no G43 may be active.
``--format ngc-joint`` (joint space, ``trivkins`` / hexapod-sim's identity mode)
    ``program-joint.ngc``: the six leg lengths d1..d6 on ``X Y Z A B C`` and the table on
    ``U V W``; the controller then moves the legs linearly between steps, which is the
    ``"legs"`` interpolation.

Motion between steps. A ``G1`` line moves X Y Z, A B C and U V W each linearly in the same
progress (``tcGetPosReal`` in ``src/emc/tp/tc.c``), so program.ngc runs exactly the
``"rpy"`` model (CL and table linear, A B C linear); ``G61`` (exact path) keeps the
planner from blending corners (a blend arc holds A B C still: ``TC_SPHERICAL``).

Feed. ``F`` (mm/min, ``G94``) from the step's programmed feed (``Toolpath.feed_mm_min``),
else the case's ``[toolpath] feed_mm_min`` when the case has one; a step with neither is
written without F, after a comment: it keeps the last F written (G-code's modal feed),
and before any F LinuxCNC refuses a ``G1``, so such a program stops rather than run at a
speed psk_verify invented. LinuxCNC applies F to the X Y Z path
length (CL in H0, which moves with the table), or to U V W's when X Y Z do not move, or to
A B C's (in deg/min) when only those move (``pmLine9Target``). In joint space X Y Z are legs
1-3, so F there is not the tool's feed.

Not exported: steps without a pose (``unreachable``) are left out with a comment, so the
controller would join their neighbours by an unverified move; the move from wherever the
machine stands to step 0 is not verified either. The header says the verdict: a failing
program is written (to inspect it), but says so. genhexkins has six joints
(``required_coordinates = "xyzabc"``): it does not drive U V W, the table needs joints of
its own.
"""
from __future__ import annotations

import math
from typing import TextIO

import numpy as np

from ..kinematics.motion import unwrapped_rpy
from ..result import Result

__all__ = ["write_program_ngc", "write_genhexkins_hal", "write_joint_ngc", "step_feeds", "ngc_words"]
POSITION_DECIMALS = 6  # mm: 5e-7 mm rounding, far inside the round trip's 1e-5 mm
ANGLE_DECIMALS = 9  # deg: 1e-9 deg moves a point 250 mm from CL by 4e-9 mm
JOINT_DECIMALS = 9  # mm, program.csv's leg-length precision


def _num(x: float, nd: int) -> str:
    s = f"{x:.{nd}f}"
    return s[1:] if s.startswith("-") and float(s) == 0.0 else s


def _comment(text: str) -> str:
    """A G-code comment: parentheses cannot nest, so they become brackets."""
    return "(" + text.replace("(", "[").replace(")", "]") + ")"


def step_feeds(result: Result) -> np.ndarray:
    """(N,) the feed (mm/min) of the move into each step: the program's, else the case's
    ``[toolpath] feed_mm_min``, else NaN (none)
    (:func:`~psk_verify.kinematics.dynamics.programmed_feeds`, as the pipeline's time)."""
    from ..kinematics.dynamics import programmed_feeds

    return programmed_feeds(getattr(result.toolpath, "feed_mm_min", None), getattr(result.case, "feed_mm_min", None),
                            result.steps)


def _rapid(result: Result) -> np.ndarray:
    r = getattr(result.toolpath, "rapid", None)
    return np.zeros(result.steps, bool) if r is None else np.asarray(r, bool).reshape(result.steps)


def _header(result: Result, what: str) -> list[str]:
    case = result.case
    return [
        "%",
        _comment(f"psk_verify {what}: case {case.name}, {result.steps} steps, verdict {result.verdict}"),
        *([_comment("VERDICT FAIL: this program did not verify, see summary.json; do not run it on a machine")]
          if result.verdict != "pass" else []),
    ]


NGC_BLOCK = 8192
"""Move lines formatted, then written, at a time: the text held is one block's, not N lines'."""


def _moves(result: Result, words: np.ndarray, letters: str, decimals: tuple[int, ...], stream: TextIO) -> None:
    """One G0/G1 line per step with a pose; F where the feed changes; comments for the rest.
    Written to ``stream`` :data:`NGC_BLOCK` steps at a time (the text does not depend on it)."""
    feeds = step_feeds(result)
    rapid = _rapid(result)
    reach = np.asarray(result.poses.reachable, bool)
    lines: list[str] = []
    if not np.isfinite(feeds[~rapid & reach]).all():
        lines.append(_comment("some feed moves have no feed rate [no program feed, no [toolpath] feed_mm_min]: "
                              "they keep the last F written [G-code's modal F]; before the first F, "
                              "LinuxCNC refuses a G1: set F to run"))
    current = math.nan
    for a in range(0, result.steps, NGC_BLOCK):
        block = words[a:a + NGC_BLOCK].tolist()
        for i in range(a, a + len(block)):
            if not reach[i]:
                lines.append(_comment(f"step {i}: unreachable, no pose: not written"))
                continue
            w = " ".join(f"{c}{_num(v, d)}" for c, v, d in zip(letters, block[i - a], decimals))
            if rapid[i]:
                lines.append(f"G0 {w}")
                continue
            f = feeds[i]
            if math.isfinite(f) and f != current:
                current = f
                lines.append(f"G1 {w} F{_num(f, 3)}")
            else:
                lines.append(f"G1 {w}")
        stream.write("".join(ln + "\n" for ln in lines))
        lines = []
    if lines:
        stream.write("".join(ln + "\n" for ln in lines))


def ngc_words(result: Result) -> np.ndarray:
    """(N, 9) X Y Z (CL in H0, mm), A B C (unwrapped RPY, deg), U V W (table offsets, mm)."""
    R = np.where(np.asarray(result.poses.reachable, bool)[:, None, None], result.poses.platform2machine, np.nan)
    abc = np.degrees(unwrapped_rpy(R))
    return np.concatenate([np.asarray(result.cl_machine, float), abc, np.asarray(result.plan.offsets, float)], axis=1)


def _angle_jumps(abc_deg: np.ndarray) -> list[int]:
    """Steps whose move into them turns A or C by more than 90 deg (steps with a pose only):
    the sign of a pass through |B| = 90 deg, where roll and yaw swap branches."""
    good = np.flatnonzero(np.isfinite(abc_deg).all(axis=1))
    if len(good) < 2:
        return []
    d = np.abs(np.diff(abc_deg[good], axis=0))
    return good[1:][(d[:, [0, 2]] > 90.0).any(axis=1)].tolist()


def write_program_ngc(result: Result, stream: TextIO) -> None:
    """``program.ngc`` for genhexkins (the module docstring says what each word is)."""
    lines = _header(result, "program.ngc for LinuxCNC genhexkins with genhexkins.hal")
    lines += [
        _comment("X Y Z: tool control point CL [ball centre] in the machine frame H0, mm = program.csv x y z"),
        _comment("A B C: platform roll pitch yaw, deg, R = Rz[C] Ry[B] Rx[A] as genhexkins reads them, unwrapped"),
        _comment("U V W: table offsets dx dy dz, mm [genhexkins does not drive them: the table needs its own joints]"),
        _comment("between steps LinuxCNC moves XYZ ABC UVW linearly: psk_verify's interpolation = rpy"),
        "G21 G90 G94 G17 G40 G49 G61",
    ]
    words = ngc_words(result)
    jump = _angle_jumps(words[:, 3:6])
    if len(jump):
        lines.append(_comment(f"WARNING: A or C turns by more than 90 deg between steps on {len(jump)} move[s], "
                              f"first into step {jump[0]}: a path through B = +-90 deg has no continuous roll pitch yaw"))
    stream.write("".join(ln + "\n" for ln in lines))
    _moves(result, words, "XYZABCUVW", (POSITION_DECIMALS,) * 3 + (ANGLE_DECIMALS,) * 3 + (POSITION_DECIMALS,) * 3,
           stream)
    stream.write("M2\n%\n")


def write_joint_ngc(result: Result, stream: TextIO) -> None:
    """``program-joint.ngc``: legs on X Y Z A B C, table on U V W (trivkins, identity mode)."""
    lines = _header(result, "program-joint.ngc for LinuxCNC trivkins [joint space, hexapod-sim's identity mode]")
    lines += [
        _comment("X Y Z A B C: leg lengths d1 d2 d3 d4 d5 d6, mm = program.csv; U V W: table offsets dx dy dz, mm"),
        _comment("[KINS] KINEMATICS = trivkins coordinates=XYZABCUVW, JOINTS = 9; A B C carry lengths, not angles"),
        _comment("between steps the legs move linearly: psk_verify's interpolation = legs; F applies to legs 1-3"),
        "G21 G90 G94 G17 G40 G49 G61",
    ]
    words = np.concatenate([np.asarray(result.program_lengths, float), np.asarray(result.plan.offsets, float)], axis=1)
    stream.write("".join(ln + "\n" for ln in lines))
    _moves(result, words, "XYZABCUVW", (JOINT_DECIMALS,) * 6 + (POSITION_DECIMALS,) * 3, stream)
    stream.write("M2\n%\n")


def write_genhexkins_hal(result: Result, stream: TextIO) -> None:
    """``genhexkins.hal``: base and platform points so genhexkins' joints are d1..d6."""
    m = result.case.machine
    b = np.asarray(m.base_joints, float)
    a = np.asarray(m.platform_joints, float) + np.array([0.0, 0.0, float(m.ell)])
    lines = [
        f"# psk_verify genhexkins.hal: case {result.case.name}; load with program.ngc (mm, degrees)",
        "# genhexkins joint N = leg N+1 (program.csv dN+1): joint = |XYZ + Rz(C)Ry(B)Rx(A) platform.N - base.N|",
        "# base frame = the machine frame H0 (summary.json machine.base_joints)",
        "# platform frame: origin at the tool control point CL, axes of the platform frame HD;",
        f"# platform.N = platform joint N+1 in HD + ell e_z (ell = {_num(float(m.ell), 9)} mm), so XYZ is CL",
    ]
    for i in range(6):
        lines += [f"setp genhexkins.base.{i}.{c} {_num(v, 9)}" for c, v in zip("xyz", b[i].tolist())]
    for i in range(6):
        lines += [f"setp genhexkins.platform.{i}.{c} {_num(v, 9)}" for c, v in zip("xyz", a[i].tolist())]
    lines += [
        "# both offsets are added to the z of every base and platform point: keep them 0",
        "# (do not net genhexkins.tool-offset to motion.tooloffset.z; no G43: the tool is in ell)",
        "setp genhexkins.spindle-offset 0",
        "setp genhexkins.tool-offset 0",
        "# our leg lengths are joint-centre distances: no screw-lead strut correction",
        "setp genhexkins.screw-lead 0",
    ]
    stream.write("\n".join(lines) + "\n")
