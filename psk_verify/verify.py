"""The pipeline: a case in, one :class:`Result` out.

Follow one step from the case to its row in program.csv by reading this file
top to bottom:

1. the toolpath: generated on the design surface (eqs 1-8) or read from a CL
   file, in the workpiece frame P;
2. the table planner (Tables 2-3) chooses the offsets; CL in H0 is
   ``CL_P + workpiece_origin + offset``;
3. inverse kinematics (eqs 14-20, corrected) gives the pose and six leg lengths;
4. the constraints (eqs 22-35) and the Jacobian's conditioning are checked;
5. forward kinematics recovers the pose the *program* produces from its leg
   lengths (as written, to the printed precision), seeded from the commanded
   pose so that it finds the assembly the machine is on
   (:func:`~psk_verify.kinematics.hexapod.commanded_assembly`); where the written lengths
   do not reproduce the commanded pose the step gets ``fk_branch``. The scene
   and the cut judge the recovered poses, not the intended ones;
6. every failed check becomes a reason code on its step.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .io.case import Case
from .kinematics.constraints import EQ34_PAIRS, LEG_PAIRS, LegConstraints, travel_margin
from .kinematics.hexapod import ForwardSolutions, Poses, commanded_assembly, forward_kinematics
from .kinematics.program import evaluate_program
from .kinematics.motion import Motion, PoseSamples
from .progress import NullProgress
from .geometry.rotations import unit_axes
from .kinematics.table import Plan, plan_offsets

__all__ = ["ReasonTable", "Result", "verify", "load_toolpath", "LENGTH_DECIMALS", "CHECKS", "ALL_CHECKS"]

LENGTH_DECIMALS = 9  # program.csv writes leg lengths to this many decimals; FK reads them back so


@dataclass(frozen=True)
class ReasonTable:
    """Reason codes as a boolean table: ``flags[i, c]`` is code ``codes[c]`` at step i."""

    codes: tuple[str, ...]
    flags: np.ndarray  # (N, C) bool

    def step(self, i: int) -> list[str]:
        return [self.codes[c] for c in np.nonzero(self.flags[i])[0]]

    @property
    def ok(self) -> np.ndarray:
        return ~self.flags.any(axis=1)

    def counts(self) -> dict[str, int]:
        n = self.flags.sum(axis=0)
        return {c: int(k) for c, k in zip(self.codes, n) if k}

    def extend(self, codes: list[str], flags: np.ndarray) -> "ReasonTable":
        """A new table with more codes; a code already present is OR-ed."""
        all_codes = list(self.codes)
        cols = [self.flags[:, i] for i in range(len(all_codes))]
        for c, col in zip(codes, np.asarray(flags, bool).T):
            if c in all_codes:
                k = all_codes.index(c)
                cols[k] = cols[k] | col
            else:
                all_codes.append(c)
                cols.append(col)
        return ReasonTable(tuple(all_codes), np.stack(cols, axis=1) if cols else self.flags)


@dataclass(frozen=True)
class Result:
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
        R = np.where(good[:, None, None], np.nan_to_num(self.fk.platform2machine), np.nan_to_num(self.poses.platform2machine))
        p = np.where(good[:, None], np.nan_to_num(self.fk.platform_origin), np.nan_to_num(self.poses.platform_origin))
        held = ~self.poses.reachable
        if held.any():
            R, p = R.copy(), p.copy()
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

        lengths = np.where(self.poses.reachable[:, None], self.program_lengths, np.linalg.norm(p[:, None, :] + m.platform_joints @ np.swapaxes(R, 1, 2) - m.base_joints, axis=-1))
        return Motion(steps, m.ell, self.case.workpiece_origin, self.case.interpolation, legs_to_poses, lengths)


def load_toolpath(case: Case, override: str | Path | None = None):
    """The case's toolpath: a CL file (``--toolpath`` or ``[toolpath] file``) or a raster."""
    from .geometry.toolpath import raster, read_cl_file

    if override is not None:
        return read_cl_file(Path(override))
    if case.toolpath_file is not None:
        return read_cl_file(case.toolpath_file)
    return raster(case.surface, case.raster, case.tool.radius)


def _reason_codes() -> list[str]:
    codes = ["unreachable"]
    codes += [f"stroke:{j + 1}" for j in range(6)]
    codes += [f"base_cone:{j + 1}" for j in range(6)]
    codes += [f"platform_cone:{j + 1}" for j in range(6)]
    codes += [f"table_travel:{a}" for a in "xyz"]
    codes += ["orientation"]
    codes += [f"leg_leg:{j + 1}-{k + 1}" for j, k in LEG_PAIRS]
    codes += ["singular"]
    codes += ["fk_branch"]
    return codes


CHECKS = ("scene", "cut")
"""The checks after the kinematics that ``verify(checks=...)`` and ``--checks`` choose from."""
ALL_CHECKS = ("kinematics",) + CHECKS
"""Everything a verdict can cover: the kinematics always run (``Result.checks_run``)."""
MAX_CUT_STEPS = 50_000
"""The cut keeps the swept volumes and the z-map of a whole program in memory,
about linear in the steps (docs/decisions.md): longer programs are refused with a
clear message rather than running out of memory. The kinematics and the scene have
no such limit (``--checks scene`` or ``--checks none``)."""


def verify(
    case: Case,
    *,
    toolpath: Any = None,
    toolpath_override: str | Path | None = None,
    progress=None,
    checks: tuple[str, ...] = CHECKS,
) -> Result:
    """Verify one case: kinematics always, then the ``checks`` asked for.

    ``"scene"``: the python-fcl collision scene at every step and between steps
    (:func:`psk_verify.scene.check.check_scene`); its real-shape leg-leg distances then
    decide ``leg_leg`` (the capsule stays in the outputs as the lower bound).
    ``"cut"``: the manifold3d material removal and the part's deviation
    (:func:`psk_verify.cut.simulate.simulate_cut`). Both judge the poses the program
    produces (forward kinematics of the written leg lengths).
    """
    progress = progress or NullProgress()
    tol = case.tolerances
    m = case.machine
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    tp = toolpath if toolpath is not None else load_toolpath(case, toolpath_override)
    timings["toolpath_s"] = time.perf_counter() - t0
    n = len(tp)
    axis = unit_axes(tp.axis, tol.unit_axis, finite_only=True)  # a Toolpath's already are; any other object's too
    cl_zero = np.asarray(tp.cl, float) + case.workpiece_origin

    t0 = time.perf_counter()
    plan = plan_offsets(m, case.table, cl_zero, axis, tol, progress=progress.stage("planner", n))
    progress.done()
    timings["planner_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    cl = cl_zero + plan.offsets
    kin = evaluate_program(m, cl, axis, tol)
    poses, lc, rcond = kin.poses, kin.legs, kin.rcond
    reach = poses.reachable
    R_safe = np.where(reach[:, None, None], poses.platform2machine, np.eye(3))
    trav = travel_margin(plan.offsets, case.table.travel)
    timings["kinematics_s"] = time.perf_counter() - t0

    # forward kinematics of the program as written, seeded from the commanded pose
    # (the assembly the machine is on: hexapod.commanded_assembly says why)
    t0 = time.perf_counter()
    program_lengths = np.round(np.where(reach[:, None], poses.lengths, 0.0), LENGTH_DECIMALS)
    p_cmd = np.where(reach[:, None], poses.platform_origin, np.nan)
    asm = commanded_assembly(m, np.where(reach[:, None], program_lengths, np.nan), R_safe, p_cmd, tol)
    fk = asm.fk
    fk_pos = np.where(reach, asm.position_error_mm, 0.0)
    fk_ang = np.where(reach, asm.angle_error, 0.0)
    timings["forward_kinematics_s"] = time.perf_counter() - t0

    # every test is written so that a NaN fails it (``~(margin >= 0)``, not
    # ``margin < 0``): a quantity that could not be computed never reads as a pass
    flags = np.zeros((n, len(_reason_codes())), bool)
    col = 0
    flags[:, col] = ~reach
    col += 1
    r = reach[:, None]
    flags[:, col : col + 6] = r & ~(lc.stroke_margin >= 0)
    col += 6
    flags[:, col : col + 6] = r & ~(lc.base_cone_margin >= 0)
    col += 6
    flags[:, col : col + 6] = r & ~(lc.platform_cone_margin >= 0)
    col += 6
    flags[:, col : col + 3] = ~(trav > 0)
    col += 3
    flags[:, col] = plan.orientation
    col += 1
    flags[:, col : col + 15] = r & ~(lc.capsule_clearance > 0)
    col += 15
    flags[:, col] = reach & ~(rcond >= 1.0 / tol.max_condition)
    col += 1
    flags[:, col] = reach & asm.branch
    reasons = ReasonTable(tuple(_reason_codes()), flags)
    notes = []
    if plan.truncated:
        notes.append(f"table search stopped at its cell limit on {plan.truncated} step(s): reported infeasible without proof")
    result = Result(
        case=case,
        toolpath=tp,
        plan=plan,
        cl_machine=cl,
        axis=axis,
        poses=poses,
        legs=lc,
        travel=trav,
        rcond=rcond,
        program_lengths=program_lengths,
        fk=fk,
        fk_position_error=fk_pos,
        fk_angle_error=fk_ang,
        reasons=reasons,
        timings=timings,
        notes=tuple(notes),
        fk_pose_error=np.where(reach, asm.pose_error_mm, 0.0),
    )
    return _later_checks(result, checks, progress)


def _codes_to_flags(per_step: list | tuple, n: int) -> tuple[list[str], np.ndarray]:
    codes = sorted({c for r in per_step for c in r})
    index = {c: k for k, c in enumerate(codes)}
    flags = np.zeros((n, len(codes)), bool)
    for i, r in enumerate(per_step):
        for c in r:
            flags[i, index[c]] = True
    return codes, flags


def _later_checks(result: Result, checks: tuple[str, ...], progress) -> Result:
    """Run the scene and the cut on the program's motion; merge their codes into the result."""
    from dataclasses import replace

    unknown = set(checks) - set(CHECKS)
    if unknown:
        raise ValueError(f"unknown checks {sorted(unknown)}")
    if result.steps == 0 or not checks:
        return result
    case = result.case
    n = result.steps
    if "cut" in checks and n > MAX_CUT_STEPS:
        from .errors import InputError

        raise InputError(
            str(result.toolpath.source),
            None,
            f"{n} steps: the cut simulation is limited to {MAX_CUT_STEPS} steps (memory); "
            "verify longer programs with --checks scene or --checks none",
        )
    motion = result.motion()
    reasons = result.reasons
    timings = dict(result.timings)
    scene_res = cut_res = None
    part_failures = dict(result.part_failures)
    notes = list(result.notes)
    if "scene" in checks:
        from .scene.bodies import MachineArrays
        from .scene.check import check_scene

        t0 = time.perf_counter()
        stage = progress.stage("scene", n) if progress else None
        scene_res = check_scene(
            case.scene_geometry,
            MachineArrays.coerce(case.machine, case.workpiece_origin),
            motion,
            progress=(lambda done, total: stage(done)) if stage else None,
            eq34_signed=result.legs.eq34_signed,
            tolerances=case.tolerances,
        )
        if progress:
            progress.done()
        # the real leg shape decides leg_leg from now on: drop the capsule's columns
        keep = [k for k, c in enumerate(reasons.codes) if not c.startswith("leg_leg:")]
        reasons = ReasonTable(tuple(reasons.codes[k] for k in keep), reasons.flags[:, keep])
        codes, flags = _codes_to_flags(scene_res.reasons, n)
        reasons = reasons.extend(codes, flags)
        timings["scene_s"] = time.perf_counter() - t0
    if "cut" in checks:
        from .cut.stock import Stock
        from .cut.simulate import simulate_cut

        t0 = time.perf_counter()
        stage = progress.stage("cut", 100) if progress else None
        stock = Stock(allowance=case.stock.allowance, box=case.stock.box)
        cut_res = simulate_cut(
            motion,
            case.surface,
            case.tool,
            stock,
            case.tolerances,
            progress=(lambda name, f: stage(int(100 * f))) if stage else None,
        )
        if progress:
            progress.done()
        codes, flags = _codes_to_flags(cut_res.step_reasons(), n)
        reasons = reasons.extend(codes, flags)
        for code in cut_res.part_failures:
            part_failures[code] = part_failures.get(code, 0) + 1
        if "no_contact" in cut_res.part_failures:
            notes.append(NO_CONTACT_NOTE)
        timings["cut_s"] = time.perf_counter() - t0
    return replace(result, reasons=reasons, scene=scene_res, cut=cut_res, part_failures=part_failures, timings=timings,
                   notes=tuple(notes) + tuple(getattr(scene_res, "notes", ()) or ()))


NO_CONTACT_NOTE = ("no_contact: the cut removed no material (neither method): the program never touches the "
                   "stock, so no part of the design surface was machined or checked")
"""The note a ``no_contact`` part-level failure adds (summary.json ``notes``, console, report)."""
