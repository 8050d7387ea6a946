"""psk_verify: a collision-aware geometric verifier for a PSK milling machine.

A hexapod (Gough-Stewart platform, six prismatic legs between spherical joints)
carries the spindle and hangs above a 3-axis table (X, Y, Z translations) that
carries the workpiece. Source: Nguyen Hong Thai, "Kinematics of the multi-axis
CNC milling machine type PSK: hexapod - 3-axis CNC machine" (Vietnamese), as
restated in SPEC.md. Equation numbers ``(n)`` in docstrings are the paper's.

Conventions (decided once, used everywhere)
-------------------------------------------
Units
    mm and degrees at the edges (case files, CL files, program.csv, reports);
    mm and **radians** inside the code. Names of angle variables in degrees end
    in ``_deg``.
Frames (all right-handed, z up)
    ``H0`` / ``machine``: machine frame. ``HB`` / ``base``: the hexapod base frame at
    ``S_RB`` (``base_origin``), axes parallel to H0. ``HBM`` / ``table``: the table frame,
    H0 moved by the table offsets ``(dx, dy, dz)``. ``HD`` / ``platform``: the
    platform (spindle head) frame, origin at the centre of the platform joint
    plane (joint plane ``z = 0``), parallel to H0 at the zero pose. ``P`` /
    ``workpiece``: the workpiece frame, fixed on the table, parallel to H0; its
    origin in H0 at zero offset is ``workpiece_origin``.
Names
    ``X_in_F`` is a point or vector expressed in frame F; ``A2B`` maps coordinates
    in A to coordinates in B (``v_B = A2B @ v_A``); rotations are active, column
    vectors, matrices (never quaternions across module boundaries).
Tool
    ``t`` is the unit tool axis from the tool tip toward the spindle; at the zero
    pose ``t0 = +z``. CL is the ball centre of the ball-end tool.
Pose
    A platform pose is ``(R, p)``: ``R = platform2machine`` rotation and ``p`` the
    platform origin in H0. The tool's CL is at ``(0, 0, -ell)`` in HD, so
    ``p = CL + ell * t`` and the platform joints are
    ``A_j = CL + R (A_j^HD + ell e_z)``. With zero twist (the paper's choice),
    ``R = M(t)`` is the minimal rotation taking ``t0`` to ``t``.
Arrays
    Six legs are one ``(6, 3)`` array, ``N`` steps one ``(N, ...)`` array; leg and
    step numbers are 0-based inside the code and in program.csv's ``step``, legs
    1-based in reason codes (``stroke:3``) and column names (``d3``).
"""


def __getattr__(name: str):
    """``__version__`` on first use (PEP 562): importlib.metadata costs ~60 ms at import,
    paid by every ``--help`` and bad-input exit otherwise."""
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            value = version("psk-verify")
        except PackageNotFoundError:  # running from a source tree without install
            value = "0.0.0+local"
        globals()["__version__"] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
