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
from .reasons import NO_CLEAR_OFFSET
from .result import ALL_CHECKS, CHECKS, LENGTH_DECIMALS, NO_CONTACT_NOTE, Result

__all__ = ["ReasonTable", "Result", "verify", "load_toolpath", "LENGTH_DECIMALS", "CHECKS", "ALL_CHECKS",
           "NO_CONTACT_NOTE"]
# ReasonTable (psk_verify.reasons) and the records (psk_verify.result) are re-exported: users import them from here


def load_toolpath(case: Case, override: str | Path | None = None):
    """The case's toolpath: a toolpath file (``--toolpath`` or ``[toolpath] file``) or a raster.

    A file is read in ``[toolpath] format`` or, absent, the format of its extension
    (``.csv``; ``.apt``/``.cls`` APT/CLDATA; ``.h`` Heidenhain; any other: CSV), with
    ``[toolpath] reference`` (required for APT and Heidenhain) and the case's ball
    radius and tolerances (:func:`psk_verify.io.toolpath_files.read_toolpath_file`)."""
    from .geometry.toolpath import raster
    from .io.toolpath_files import read_toolpath_file

    path = Path(override) if override is not None else case.toolpath_file
    if path is not None:
        return read_toolpath_file(path, fmt=getattr(case, "toolpath_format", None),
                                  reference=getattr(case, "toolpath_reference", None),
                                  tool_radius=case.tool.radius, tol=case.tolerances, case_file=str(case.path))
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
    explain: bool = True,
) -> Result:
    """Verify one case: kinematics always, then the ``checks`` asked for.

    ``"scene"``: the python-fcl collision scene at every step and between steps
    (:func:`psk_verify.scene.check.check_scene`); its real-shape leg-leg distances then
    decide ``leg_leg`` (the capsule stays in the outputs as the lower bound).
    ``"cut"``: the manifold3d material removal and the part's deviation
    (:func:`psk_verify.cut.simulate.simulate_cut`). Both judge the poses the program
    produces (forward kinematics of the written leg lengths).
    ``explain``: group the failures into ranges, explain them and search a better placement
    (``Result.explained``; issue 15); False leaves it None (summary.json then computes it).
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
    twist, twist_choice = None, None
    if getattr(case, "twist_spec", None) is not None:  # issue 15: plan, choose the twist there, plan again with it
        twist_choice = _choose_twist(case, cl_zero, axis, progress)
        twist = twist_choice.twist
        timings["twist_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
    is_clear = _clear_test(case, cl_zero, axis, twist) if _collision_aware(case, checks) else None
    plan = plan_offsets(m, case.table, cl_zero, axis, tol, progress=progress.stage("planner", n),
                        **({} if is_clear is None and twist is None else
                           {"is_clear": is_clear, "clear_tries": case.table.clear_offset_tries, "twist": twist}))
    progress.done()
    timings["planner_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    cl = cl_zero + plan.offsets
    kin = evaluate_program(m, cl, axis, tol, **({} if twist is None else {"twist": twist}))
    poses, lc, rcond = kin.poses, kin.legs, kin.rcond
    reach = poses.reachable
    trav = travel_margin(plan.offsets, case.table.travel)
    timings["kinematics_s"] = time.perf_counter() - t0

    # forward kinematics of the program as written, seeded from the commanded pose
    # (the assembly the machine is on: hexapod.commanded_assembly says why)
    t0 = time.perf_counter()
    program_lengths = np.round(np.where(reach[:, None], poses.lengths, 0.0), LENGTH_DECIMALS)
    # a step without a pose has NaN rows in poses: commanded_assembly neither solves nor flags it
    asm = commanded_assembly(m, program_lengths, poses.platform2machine, poses.platform_origin, tol)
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
    del blocks  # per-step arrays the Result does not hold: not kept alive through the scene and the cut
    assert reasons.codes == KINEMATIC_CODES
    dynamics, accuracy, extra = time_and_accuracy(case, tp, cl, axis, poses, program_lengths, plan.offsets, rcond)
    reasons = reasons.extend(extra)
    notes = []
    if plan.truncated:
        notes.append(f"table search stopped at its cell limit on {plan.truncated} step(s): reported infeasible without proof")
    if getattr(case.table, "collision_aware", False) and is_clear is None and getattr(case.table, "collision_aware_explicit", True):
        # the default (on with the nearest planner) that cannot apply is not news; a key the user set is
        notes.append("collision_aware: not applied (the collision scene did not run): the offsets are the kinematics' choice")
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
        dynamics=dynamics,
        accuracy=accuracy,
        **({} if twist is None else {"twist": twist, "twist_choice": twist_choice}),
    )
    del asm, cl_zero  # as the blocks above: the Result holds what it needs of them
    result = _with_interpolation_deviation(result)
    result = _later_checks(result, checks, progress)
    return _explained(result) if explain else result


def _explained(result: Result) -> Result:
    """The result with its failures explained (ranges, sentences, suggested placement;
    :func:`psk_verify.report.explain.explain`), computed once here so that summary.json,
    the console and the report read the same record. Costs nothing on a passing run."""
    from dataclasses import replace

    from .report.explain import explain

    return replace(result, explained=explain(result))


def _with_interpolation_deviation(result: Result) -> Result:
    """The program's rpy-against-slerp deviation (the two models of LinuxCNC and of
    ``"pose"``), over the poses the program produces: summary.json ``interpolation_deviation``."""
    from dataclasses import replace

    from .kinematics.motion import interpolation_deviation

    if result.steps == 0:
        return result
    t0 = time.perf_counter()
    m = result.case.machine
    dev = interpolation_deviation(result.motion().steps, m.platform_joints + np.array([0.0, 0.0, m.ell]))
    timings = dict(result.timings, interpolation_deviation_s=time.perf_counter() - t0)
    return replace(result, interpolation_deviation=dev, timings=timings)


def step_feeds(case: Case, tp) -> np.ndarray | None:
    """The feed of the move into each step (mm/min): the toolpath's own, else ``[toolpath]
    feed_mm_min``; None when neither gives any (the program has no time). A move (step >= 1)
    left without a feed is an InputError naming the toolpath's line, except a rapid when
    ``rapid_mm_min`` or a speed limit times it."""
    from .errors import InputError
    from .kinematics.dynamics import programmed_feeds

    n = len(tp)
    own = getattr(tp, "feed_mm_min", None)
    if case.feed_mm_min is None and (own is None or not np.isfinite(own).any()):
        return None
    feed = programmed_feeds(own, case.feed_mm_min, n)
    rapid = getattr(tp, "rapid", None)
    need = np.arange(n) >= 1
    lim = case.limits
    if rapid is not None and (lim.rapid_mm_min is not None or lim.leg_speed_mm_s is not None
                              or lim.table_speed_mm_s is not None):
        need &= ~np.asarray(rapid, bool)  # a rapid is timed by rapid_mm_min or the speed limits
    missing = np.flatnonzero(need & ~(feed > 0))
    if missing.size:
        k = int(missing[0])
        lines = getattr(tp, "source_line", None)
        where = f"line {int(lines[k])}" if lines is not None else None
        raise InputError(str(tp.source), where, f"no feed for the move into step {k}: give one in the toolpath "
                                                f"or a default [toolpath] feed_mm_min in {case.file}")
    return feed


def time_and_accuracy(case: Case, tp, cl: np.ndarray, axis: np.ndarray, poses, program_lengths: np.ndarray,
                      offsets: np.ndarray, rcond: np.ndarray | None = None):
    """The program's time and dynamics (issue 14) and its accuracy budget (issue 16):
    ``(Dynamics | None, ToolErrors | None, ReasonTable)`` -- the table holds the
    ``leg_speed``/``leg_accel``/``table_speed``/``table_accel`` and ``accuracy`` codes that
    occur (none: no columns, the outputs stay as before)."""
    from dataclasses import replace

    from .errors import InputError
    from .kinematics.accuracy import tool_error_bounds
    from .kinematics.dynamics import evaluate_dynamics, pose_speed_deviation
    from .reasons import ACCURACY, DYNAMICS_CODES

    n = len(cl)
    reach = poses.reachable
    columns: dict[str, np.ndarray] = {}
    dynamics = None
    feed = step_feeds(case, tp)
    if feed is None and case.limits.checked:
        raise InputError(case.file, "machine.limits", "speed and acceleration limits need the program's time: "
                                                     "set [toolpath] feed_mm_min (or feeds in the toolpath)")
    if feed is not None:
        L = np.where(reach[:, None], program_lengths, np.nan)
        dynamics = evaluate_dynamics(tp.cl, L, offsets, feed, getattr(tp, "rapid", None), case.limits)
        if case.interpolation not in ("pose", "legs"):  # no bound derived for another model: unbounded, said so
            dynamics = replace(dynamics, speed_deviation=np.where(np.arange(n)[:, None] >= 1, np.inf, 0.0) * np.ones((n, 6)))
        elif case.interpolation == "pose":  # the pose model's mean-to-peak bound; "legs" is exact
            R = np.where(reach[:, None, None], poses.platform2machine, np.eye(3))
            dynamics = replace(dynamics, speed_deviation=pose_speed_deviation(case.machine, R, cl, L, dynamics.dt))
        columns.update({c: dynamics.flags[c] for c in DYNAMICS_CODES if c in dynamics.flags and dynamics.flags[c].any()})
    accuracy = None
    if case.accuracy is not None:
        normals = getattr(tp, "normal", None)
        direction = "surface normal" if normals is not None else "tool axis"
        dirs = np.asarray(normals if normals is not None else axis, float)
        accuracy = tool_error_bounds(case.machine, poses.platform2machine, poses.legs_at, dirs, case.accuracy,
                                     case.tolerances, direction, rcond=rcond)
        bad = reach & ~(accuracy.n <= case.tolerances.gouge_mm)
        if bad.any():
            columns[ACCURACY] = bad
    return dynamics, accuracy, ReasonTable.from_columns(columns, steps=n)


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
        reasons, note = _no_clear_offset(result.plan, scene_res, reasons, case.table)
        if note:
            notes.append(note)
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
            rapid=getattr(result.toolpath, "rapid", None),  # issue 13: rapid moves are not cutting moves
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


# ----------------------------------------------------------------------------- issue 15: the planner sees the scene, the twist


def _collision_aware(case: Case, checks) -> bool:
    return bool(getattr(case.table, "collision_aware", False)) and "scene" in checks and case.scene_geometry is not None


def _clear_test(case: Case, cl_zero: np.ndarray, axis: np.ndarray, twist: np.ndarray | None):
    """``is_clear(steps, offsets) -> (k,) int`` for the planner: the collision scene (every
    checked pair, bodies moving with the table included) at the commanded pose of step
    ``steps[i]`` with the table at ``offsets[i]``, no collision and no near miss (what
    ``check_scene`` without the between-step sweep would report, answered by
    :func:`psk_verify.scene.check.clear_status` without building its tables): 1 clear, 0
    not, -1 not through a pair of bodies that both move with the offset
    (:func:`~psk_verify.scene.check.offset_invariant_pairs`: platform-frame and
    table-frame bodies: CL in H0 is ``CL_P + origin + offset`` and the platform sits at
    ``CL + ell t`` with a rotation set by t and the twist, so their relative pose, and
    the pair's distance, is the same at every offset: a proof that no offset clears the
    step). The scene is compiled once.
    The planner's choice is judged again afterwards, on the program's FK poses and
    with the sweep, by the scene check of the whole run: the verdict never rests on it."""
    from .kinematics.hexapod import platform_rotation
    from .kinematics.motion import PoseSamples
    from .scene.bodies import MachineArrays
    from .scene.check import clear_status, offset_invariant_pairs
    from .scene.world import Scene

    m, tol = case.machine, case.tolerances
    machine = MachineArrays.coerce(m, case.workpiece_origin)
    scene = Scene(case.scene_geometry, machine, tolerances=tol)
    invariant = offset_invariant_pairs(scene)
    R_all, _ = platform_rotation(axis, m.twist if twist is None else twist, tol=tol)
    wo = np.asarray(case.workpiece_origin, float)

    def is_clear(steps: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        steps = np.asarray(steps, int)
        off = np.array(offsets, float).reshape(-1, 3)
        R = R_all[steps]
        cl = cl_zero[steps] + off
        p = cl + m.ell * R[:, :, 2]
        poses = PoseSamples(R, p, off, cl, cl - wo - off, R[:, :, 2])
        return clear_status(scene, machine, poses, tolerances=tol, invariant=invariant).astype(np.int64)

    return is_clear


def _no_clear_offset(plan, scene_res, reasons, table):
    """The ``no_clear_offset`` column (after the scene's codes) and its note: steps the
    collision-aware planner could not clear and the scene finds colliding (or nearer than
    the clearance) at the step."""
    no_clear = getattr(plan, "no_clear", None)
    if no_clear is None or not np.any(no_clear):
        return reasons, None
    at_step = np.zeros(len(no_clear), bool)
    for k, code in enumerate(scene_res.reasons.codes):
        if code.partition(":")[0] in ("collision", "leg_leg", "near_miss"):
            at_step |= scene_res.reasons.flags[:, k]
    flag = no_clear & at_step
    if not flag.any():
        return reasons, None
    inv = int((flag & plan.clear_invariant).sum())
    every = int((flag & plan.clear_exhausted & ~plan.clear_invariant).sum())
    tried = plan.clear_tries[flag]
    note = (f"{NO_CLEAR_OFFSET}: {int(flag.sum())} step(s) collide at every feasible table offset tried "
            f"({int(tried.min())} to {int(tried.max())} per step, nearest first; program.csv clear_offsets_tried): "
            f"{inv} through bodies that all move with the table offset (platform or table borne: no offset "
            f"changes their distance, proven), {every} after trying every feasible offset inside the travel "
            f"(proven), {int(flag.sum()) - inv - every} stopped at clear_offset_tries = {table.clear_offset_tries} "
            "(the offsets not tried are unknown)")
    return reasons.extend((NO_CLEAR_OFFSET,), flag[:, None]), note


def _choose_twist(case: Case, cl_zero: np.ndarray, axis: np.ndarray, progress):
    """The twist per step (:func:`psk_verify.kinematics.twist.optimise_twist`) at the
    offsets the kinematic planner chooses with the machine's constant twist."""
    from .kinematics.twist import optimise_twist

    first = plan_offsets(case.machine, case.table, cl_zero, axis, case.tolerances)
    return optimise_twist(case.machine, cl_zero + first.offsets, axis, case.twist_spec, case.tolerances)
