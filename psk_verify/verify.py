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
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .io.case import Case
from .kinematics.constraints import travel_margin
from .kinematics.hexapod import commanded_assembly
from .kinematics.program import evaluate_program
from .progress import NullProgress
from .geometry.rotations import unit_axes
from .kinematics.table import plan_offsets
from .reasons import (BASE_CONE_CODES, KINEMATIC_CODES, LEG_LEG_CODES, PLATFORM_CONE_CODES, STROKE_CODES,
                      TABLE_TRAVEL_CODES, ReasonTable)
from .result import ALL_CHECKS, CHECKS, LENGTH_DECIMALS, MAX_CUT_STEPS, NO_CONTACT_NOTE, Result

__all__ = ["ReasonTable", "Result", "verify", "load_toolpath", "LENGTH_DECIMALS", "CHECKS", "ALL_CHECKS",
           "MAX_CUT_STEPS", "NO_CONTACT_NOTE"]
# ReasonTable (psk_verify.reasons) and the records (psk_verify.result) are re-exported: users import them from here


def load_toolpath(case: Case, override: str | Path | None = None):
    """The case's toolpath: a CL file (``--toolpath`` or ``[toolpath] file``) or a raster."""
    from .geometry.toolpath import raster
    from .io.cl import read_cl_file

    if override is not None:
        return read_cl_file(Path(override))
    if case.toolpath_file is not None:
        return read_cl_file(case.toolpath_file)
    if case.raster is None:  # a mesh design surface has no raster (issue 13)
        from .io.case import toolpath_required

        raise toolpath_required(case.file)
    return raster(case.surface, case.raster, case.tool.radius)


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
    r = reach[:, None]
    blocks = (
        (("unreachable",), ~r),
        (STROKE_CODES, r & ~(lc.stroke_margin >= 0)),
        (BASE_CONE_CODES, r & ~(lc.base_cone_margin >= 0)),
        (PLATFORM_CONE_CODES, r & ~(lc.platform_cone_margin >= 0)),
        (TABLE_TRAVEL_CODES, ~(trav > 0)),
        (("orientation",), plan.orientation[:, None]),
        (LEG_LEG_CODES, r & ~(lc.capsule_clearance > 0)),  # LEG_PAIRS order, as the codes
        (("singular",), r & ~(rcond >= 1.0 / tol.max_condition)[:, None]),
        (("fk_branch",), r & asm.branch[:, None]),
    )
    reasons = ReasonTable.from_columns({c: col for codes, block in blocks for c, col in zip(codes, block.T, strict=True)},
                                       steps=n)
    assert reasons.codes == KINEMATIC_CODES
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
        # the real leg shape decides leg_leg from now on: the capsule's columns give way to the scene's
        reasons = reasons.without("leg_leg").extend(scene_res.reasons)
        timings["scene_s"] = time.perf_counter() - t0
    if "cut" in checks:
        from .cut.simulate import simulate_cut

        t0 = time.perf_counter()
        stage = progress.stage("cut", 100) if progress else None
        cut_res = simulate_cut(
            motion,
            case.surface,
            case.tool,
            case.stock,
            case.tolerances,
            progress=(lambda name, f: stage(int(100 * f))) if stage else None,
        )
        if progress:
            progress.done()
        reasons = reasons.extend(cut_res.reasons)
        for code in cut_res.part_failures:
            part_failures[code] = part_failures.get(code, 0) + 1
        if "no_contact" in cut_res.part_failures:
            notes.append(NO_CONTACT_NOTE)
        if getattr(case.surface, "kind", None) == "mesh":  # issue 13: what the part's numbers are about
            notes.append(f"design surface: a mesh of {len(case.surface.faces)} triangles; gouge, excess and scallop are "
                         "judged against the mesh solid (exact signed distances); against the part it approximates "
                         "within e, each depth is within e of these")
        timings["cut_s"] = time.perf_counter() - t0
    return replace(result, reasons=reasons, scene=scene_res, cut=cut_res, part_failures=part_failures, timings=timings,
                   notes=tuple(notes) + tuple(getattr(scene_res, "notes", ()) or ()))


def scene_exporter(result: Result) -> Callable[[int], Any] | None:
    """``step -> trimesh.Scene`` of every body at that step (the program's FK pose, the
    bodies of the case's scene geometry), for report.html's 3D view; None when the
    collision scene did not run. The scene is compiled on the first call. Here, at the top, so that the report never imports the
    scene: the CLI and the pytest plugin pass it to ``write_outputs(..., scene_exporter=...)``."""
    geometry = getattr(result.case, "scene_geometry", None)
    if result.scene is None or geometry is None:
        return None
    from .scene.bodies import MachineArrays
    from .scene.export import export_scene
    from .scene.world import Scene

    machine = MachineArrays.coerce(result.case.machine, result.case.workpiece_origin)
    built: list = []  # the scene is compiled on the first call: a run writing no report.html pays nothing

    def export(step: int):
        if not built:
            built.extend((Scene(geometry, machine, tolerances=result.case.tolerances), result.motion().steps))
        return export_scene(built[0], machine, built[1], int(step))

    return export
