"""The pipeline's records: what :func:`psk_verify.verify.verify` returns and the report reads.

:class:`Result` holds one verified program (the plan, the poses, the constraint margins,
the forward kinematics of the lengths as written, the merged
:class:`~psk_verify.reasons.ReasonTable`, and the scene's and the cut's records when they
ran); :data:`CHECKS` / :data:`ALL_CHECKS` name the checks a verdict can cover;
:data:`LENGTH_DECIMALS` is program.csv's leg-length precision, which the pipeline's
forward kinematics reads back. The layer between the readers (``io``) and the report:
the report imports these from here, never from the pipeline, so it never reaches the
scene or the cut. Imports the kinematics (for :meth:`Result.motion`) and, for type
checking only, the case record.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from .kinematics.constraints import LegConstraints
from .kinematics.hexapod import ForwardSolutions, Poses, forward_kinematics
from .kinematics.motion import Motion, PoseSamples
from .kinematics.table import Plan
from .reasons import ReasonTable

if TYPE_CHECKING:
    from .io.case import Case

__all__ = ["Result", "CHECKS", "ALL_CHECKS", "LENGTH_DECIMALS", "NO_CONTACT_NOTE"]

MOTION_BLOCK = 65536  # rows of Result.motion()'s pose selection at a time (bounded temporaries)
LENGTH_DECIMALS = 9  # program.csv writes leg lengths to this many decimals; FK reads them back so

CHECKS = ("scene", "cut")
"""The checks after the kinematics that ``verify(checks=...)`` and ``--checks`` choose from."""
ALL_CHECKS = ("kinematics",) + CHECKS
"""Everything a verdict can cover: the kinematics always run (``Result.checks_run``)."""
NO_CONTACT_NOTE = ("no_contact: the cut removed no material (neither method): the program never touches the "
                   "stock, so no part of the design surface was machined or checked")
"""The note a ``no_contact`` part-level failure adds (summary.json ``notes``, console, report)."""


@dataclass(frozen=True)
class Result:
    """One verified program: the kinematic records of every step, the merged reason table
    (kinematics, then the scene's and the cut's codes), and the scene's and the cut's own
    records (``None`` when that check did not run)."""

    case: Case
    toolpath: Any  # psk_verify.geometry.toolpath.Toolpath
    plan: Plan
    cl_machine: np.ndarray  # (N, 3) CL in H0 (with the table offsets)
    axis: np.ndarray  # (N, 3) t in H0
    poses: Poses
    legs: LegConstraints  # NaN-free: unreachable rows hold zeros and are flagged
    travel: np.ndarray  # (N, 3) eq 35 margins, mm
    rcond: np.ndarray  # (N,) scaled Jacobian sigma_min / sigma_max (0 where unreachable)
    program_lengths: np.ndarray  # (N, 6) as written to program.csv
    fk: ForwardSolutions
    fk_position_error: np.ndarray  # (N,) |CL_fk - CL| mm (0 where unreachable, NaN where FK failed)
    fk_angle_error: np.ndarray  # (N,) rotation angle between R_fk and R, rad (NaN where FK failed)
    reasons: ReasonTable
    part_failures: dict[str, int] = field(default_factory=dict)  # excess, scallop, no_contact
    scene: Any | None = None
    cut: Any | None = None
    timings: dict[str, float] = field(default_factory=dict)
    notes: tuple[str, ...] = ()
    fk_pose_error: np.ndarray | None = None  # (N,) max |x_fk - x_cmd| over CL and the platform joints, mm (NaN where FK failed); > fk_branch_mm is ``fk_branch``
    interpolation_deviation: Any | None = None  # kinematics.motion.InterpolationDeviation: rpy against slerp over the program
    dynamics: Any | None = None  # psk_verify.kinematics.dynamics.Dynamics; None when no feed is known (no time)
    accuracy: Any | None = None  # psk_verify.kinematics.accuracy.ToolErrors; None without [accuracy]
    twist: np.ndarray | None = None  # (N,) rad, the twist per step when [machine.hexapod] twist = "optimize" (issue 15)
    twist_choice: Any | None = None  # psk_verify.kinematics.twist.TwistChoice: what the twist bought
    explained: dict | None = None  # failure ranges and suggestions (psk_verify.report.explain.explain), computed once by the pipeline

    @property
    def steps(self) -> int:
        return len(self.cl_machine)

    @property
    def ok(self) -> np.ndarray:
        return self.reasons.ok

    @property
    def verdict(self) -> str:
        return "pass" if self.steps > 0 and bool(self.ok.all()) and not self.part_failures else "fail"

    @property
    def checks_run(self) -> tuple[str, ...]:
        """The checks whose records this result holds, in :data:`ALL_CHECKS` order:
        ``"kinematics"`` always, ``"scene"`` and ``"cut"`` when they ran (a verdict
        covers these only)."""
        ran = {"kinematics": True, "scene": self.scene is not None, "cut": self.cut is not None}
        return tuple(c for c in ALL_CHECKS if ran[c])

    def motion(self) -> Motion:
        """The motion the program produces (FK poses), under the case's interpolation.

        Where forward kinematics failed, or found a pose off the commanded one
        (``fk_branch``: the lengths do not pin the pose), the commanded pose
        stands in; a step with no pose at all (``unreachable``) holds the
        previous step's pose (the zero pose before the first), so later checks
        always have a pose. Those steps already carry their own reason codes.
        """
        m = self.case.machine
        good = self.fk.converged & self.poses.reachable
        if self.fk_pose_error is not None:
            good &= self.fk_pose_error <= self.case.tolerances.fk_branch_mm
        n = self.steps
        R, p = np.empty((n, 3, 3)), np.empty((n, 3))
        for s in range(0, n, MOTION_BLOCK):  # row by row, in blocks: no (N, 3, 3) temporaries
            e = min(s + MOTION_BLOCK, n)
            g = good[s:e, None]
            R[s:e] = np.where(g[:, :, None], np.nan_to_num(self.fk.platform2machine[s:e]), np.nan_to_num(self.poses.platform2machine[s:e]))
            p[s:e] = np.where(g, np.nan_to_num(self.fk.platform_origin[s:e]), np.nan_to_num(self.poses.platform_origin[s:e]))
        held = ~self.poses.reachable
        if held.any():
            prev_R, prev_p = np.eye(3), m.platform_origin0
            for i in range(len(p)):
                if held[i]:
                    R[i], p[i] = prev_R, prev_p
                prev_R, prev_p = R[i], p[i]
        axis = R[:, :, 2]
        cl = p - m.ell * axis
        off = self.plan.offsets
        steps = PoseSamples(R, p, off, cl, cl - self.case.workpiece_origin - off, axis)

        def legs_to_poses(L: np.ndarray, seed: np.ndarray):
            sol = forward_kinematics(m, L, R[seed], p[seed], self.case.tolerances)
            Rr = np.where(sol.converged[:, None, None], sol.platform2machine, R[seed])
            pr = np.where(sol.converged[:, None], sol.platform_origin, p[seed])
            return Rr, pr

        lengths = self.program_lengths  # a step without a pose: the lengths of the pose it holds
        if held.any():
            lengths, k = lengths.copy(), np.flatnonzero(held)
            lengths[k] = np.linalg.norm(p[k][:, None, :] + m.platform_joints @ np.swapaxes(R[k], 1, 2) - m.base_joints, axis=-1)
        return Motion(steps, m.ell, self.case.workpiece_origin, self.case.interpolation, legs_to_poses, lengths)
