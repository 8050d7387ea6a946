"""The kinematic records keep only what no other field gives (issue 13, memory; docs/decisions.md kinmem).

What a record derives must equal what it used to store: the derived joints, legs, cone
margins, eq 34 test and segment distances against independent computations; every
blocked computation (the records' derivations, the assembly check, the motion, the
roll-pitch-yaw unwrapping, the interpolation deviation, the accuracy bound) bit for bit
equal for blocks of 1, 7 and all rows; and the Result's retained bytes per step bounded.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from psk_verify import verify as verify_module
from psk_verify import result as result_module
from psk_verify.io.case import load_case
from psk_verify.kinematics import hexapod, motion
from psk_verify.kinematics.accuracy import AccuracySpec, tool_error_bounds
from psk_verify.kinematics.constraints import evaluate_legs, leg_pair_distances
from psk_verify.kinematics.hexapod import FK_REASONS, commanded_assembly, forward_kinematics, inverse_kinematics
from psk_verify.kinematics.program import evaluate_program
from psk_verify.tolerances import DEFAULT_TOLERANCES as TOL

from .helpers.fuzzing import cl_case_data, small_cl_rows, write_case
from .helpers.machines import paper_machine, random_axes

BLOCKS = (1, 7, None)  # None: one block of every row


def _program(machine, rng, n=600):
    t = random_axes(rng, n, 45.0)
    cl = machine.cl0 + rng.uniform(-100.0, 100.0, (n, 3))
    t[5] = [0.0, 0.0, -1.0]  # unreachable: NaN rows
    return cl, t


@pytest.fixture(params=[{}, {"twist": math.radians(11.0)}], ids=["paper", "twisted"])
def machine(request):
    return paper_machine(**request.param)


def test_derived_joints_and_legs_equal_the_plain_products(machine, rng):
    """Poses' platform_joints / legs against ``p + a R^T`` (an independent product) and
    their lengths; NaN exactly on the rows without a pose."""
    cl, t = _program(machine, rng)
    poses = evaluate_program(machine, cl, t, TOL).poses
    R, p = poses.platform2machine, poses.platform_origin
    A = p[:, None, :] + machine.platform_joints @ np.swapaxes(R, 1, 2)
    reach = poses.reachable
    assert not reach[5] and reach.sum() == len(reach) - 1
    for got, want in ((poses.platform_joints, A), (poses.legs, A - machine.base_joints)):
        assert got.shape == (len(cl), 6, 3)
        assert np.isnan(got[~reach]).all() and np.isfinite(got[reach]).all()
        assert np.abs(got[reach] - want[reach]).max() < 1e-9
    assert np.abs(np.linalg.norm(poses.legs[reach], axis=-1) - poses.lengths[reach]).max() < 1e-9


def test_derived_joints_do_not_depend_on_the_blocking_or_the_rows_asked(machine, rng, monkeypatch):
    cl, t = _program(machine, rng)
    poses = evaluate_program(machine, cl, t, TOL).poses
    whole = poses.platform_joints, poses.legs
    for block in (1, 7):
        monkeypatch.setattr(hexapod, "POSE_BLOCK", block)
        assert np.array_equal(poses.platform_joints, whole[0], equal_nan=True)
        assert np.array_equal(poses.legs, whole[1], equal_nan=True)
    rows = [slice(3, 40), slice(590, 700), np.array([5, 0, 599, 17, 17])]
    for r in rows:
        assert np.array_equal(poses.platform_joints_at(r), whole[0][r], equal_nan=True)
        assert np.array_equal(poses.legs_at(r), whole[1][r], equal_nan=True)


def test_reference_ik_derives_the_same_joints(rng):
    """inverse_kinematics (the plain chain) returns the same record: its joints are
    derived by the same formula, its lengths are its own (independent) product."""
    m = paper_machine()
    cl, t = _program(m, rng, 200)
    ref = inverse_kinematics(m, cl, t, TOL)
    fused = evaluate_program(m, cl, t, TOL).poses
    assert np.abs(ref.legs[ref.reachable] - fused.legs[fused.reachable]).max() < 1e-9
    assert np.abs(ref.lengths[ref.reachable] - fused.lengths[fused.reachable]).max() < 1e-9


def test_derived_constraint_values(machine, rng):
    """Cone margins = cone - angle exactly (the kernel's subtraction), eq34_ok = h > D_c
    exactly, segment_distance within one rounding of an independent segment distance."""
    cl, t = _program(machine, rng)
    k = evaluate_program(machine, cl, t, TOL)
    lc, reach = k.legs, k.poses.reachable
    assert np.array_equal(lc.base_cone_margin, machine.base_cone - lc.base_angle)
    assert np.array_equal(lc.platform_cone_margin, machine.platform_cone - lc.platform_angle)
    assert np.array_equal(lc.eq34_ok, lc.eq34_signed > machine.leg_diameter)
    seg = leg_pair_distances(machine.base_joints, k.poses.legs[reach])
    err = np.abs(lc.segment_distance[reach] - seg)
    assert err.max() <= 4 * np.spacing(seg).max(), err.max()
    assert np.array_equal(lc.capsule_clearance + machine.leg_diameter, lc.segment_distance)
    # the plain reference (evaluate_legs) builds the same record
    ref = evaluate_legs(machine, k.poses.platform2machine[reach], k.poses.legs[reach], TOL)
    for f in ("base_cone_margin", "platform_cone_margin", "segment_distance", "capsule_clearance"):
        assert np.abs(getattr(ref, f) - getattr(lc, f)[reach]).max() < 1e-9, f
    assert np.array_equal(ref.eq34_ok, lc.eq34_ok[reach])


def test_fk_reasons_are_codes_spelt_out_on_access(rng, monkeypatch):
    """reason_code (int8) names the same ending as the strings did; blocked solves agree."""
    m = paper_machine()
    cl, t = _program(m, rng, 300)
    poses = inverse_kinematics(m, cl, t, TOL)
    L = np.where(poses.reachable[:, None], poses.lengths, np.nan)
    L[7] = 5000.0  # far beyond the stroke: diverges
    seed_R = np.where(poses.reachable[:, None, None], poses.platform2machine, np.eye(3))
    seed_p = np.where(poses.reachable[:, None], poses.platform_origin, m.platform_origin0)
    whole = forward_kinematics(m, L, seed_R, seed_p, TOL)
    assert whole.reason_code.dtype == np.int8 and whole.iterations.dtype == np.int32
    assert whole.reason[5] == "diverged" and whole.reason[7] == "diverged"  # no lengths / unreachable lengths
    ok = whole.converged
    assert ok.sum() >= len(L) - 2 and all(whole.reason[ok] == "")
    assert set(whole.reason.tolist()) <= set(FK_REASONS)
    assert [FK_REASONS[c] for c in whole.reason_code] == whole.reason.tolist()
    monkeypatch.setattr(hexapod, "FK_BLOCK", 7)
    blocked = forward_kinematics(m, L, seed_R, seed_p, TOL)
    for f in [f.name for f in dataclasses.fields(whole)] + ["reason"]:
        a, b = getattr(whole, f), getattr(blocked, f)
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), f


def test_commanded_assembly_blocks_change_no_bit(rng, monkeypatch):
    m = paper_machine()
    cl, t = _program(m, rng, 300)
    poses = evaluate_program(m, cl, t, TOL).poses
    L = np.round(np.where(poses.reachable[:, None], poses.lengths, 0.0), 9)
    L[11] += 0.5  # lengths that are not the commanded pose's: a branch
    runs = []
    for block in BLOCKS:
        monkeypatch.setattr(hexapod, "ASSEMBLY_BLOCK", block or len(L))
        runs.append(commanded_assembly(m, L, poses.platform2machine, poses.platform_origin, TOL))
    assert runs[0].branch[11] and not runs[0].branch[5]
    for other in runs[1:]:
        for f in ("position_error_mm", "angle_error", "pose_error_mm", "branch"):
            assert np.array_equal(getattr(runs[0], f), getattr(other, f), equal_nan=True), f


@pytest.fixture(scope="module")
def small_result(tmp_path_factory):
    """A kinematics-only Result over a CL file with two steps that have no pose."""
    rows = np.tile(small_cl_rows(40), (3, 1))
    rows[10, 3:] = [0.0, 0.0, -1.0]
    rows[11, 3:] = [0.0, 0.0, -1.0]
    case = load_case(write_case(tmp_path_factory.mktemp("kinrec"), cl_case_data(), rows=rows))
    return verify_module.verify(case, checks=(), explain=False)


def test_motion_blocks_change_no_bit(small_result, monkeypatch):
    r = small_result
    assert not r.poses.reachable[10] and not r.poses.reachable[11]
    runs = []
    for block in BLOCKS:
        monkeypatch.setattr(result_module, "MOTION_BLOCK", block or r.steps)
        runs.append(r.motion())
    for other in runs[1:]:
        for f in ("platform2machine", "platform_origin", "table_offset", "cl_machine", "cl_workpiece", "axis"):
            assert np.array_equal(getattr(runs[0].steps, f), getattr(other.steps, f)), f
        assert np.array_equal(runs[0].leg_lengths, other.leg_lengths)
    mo = runs[0]
    # a step without a pose holds the previous one, and its lengths are that pose's
    assert np.array_equal(mo.steps.platform2machine[10], mo.steps.platform2machine[9])
    assert np.array_equal(mo.steps.platform2machine[11], mo.steps.platform2machine[9])
    assert np.abs(mo.leg_lengths[11] - r.program_lengths[9]).max() < 1e-8
    ok = r.poses.reachable
    assert np.array_equal(mo.leg_lengths[ok], r.program_lengths[ok])


def test_unwrapped_rpy_in_blocks_is_numpys_unwrap(rng, monkeypatch):
    """The blocked unwrapping against numpy.unwrap of the whole sequence, with yaw
    crossing +-180 deg many times and differences of exactly +-pi."""
    n = 500
    yaw = np.cumsum(rng.normal(0.0, 1.5, n))
    abc = np.stack([rng.normal(0.0, 0.3, n), rng.uniform(-1.2, 1.2, n), yaw], axis=1)
    R = motion.matrix_from_rpy(abc)
    want = np.unwrap(motion.rpy_from_matrix(R), axis=0)
    for block in BLOCKS:
        monkeypatch.setattr(motion, "_RPY_BLOCK", block or n)
        assert np.array_equal(motion.unwrapped_rpy(R), want)
    x = np.mod(abc + np.pi, 2 * np.pi) - np.pi
    x[50, 2] = x[49, 2] + np.pi  # exactly +pi: numpy keeps it
    x[51, 2] = x[50, 2] - np.pi
    want = np.unwrap(x, axis=0)
    for block in (1, 2, 7, n):
        y = x.copy()
        motion._unwrap_in_place(y, block)
        assert np.array_equal(y, want), block
    # rows without a pose are skipped (the other path)
    R2 = R.copy()
    R2[3] = np.nan
    got = motion.unwrapped_rpy(R2)
    assert np.isnan(got[3]).all() and np.isfinite(np.delete(got, 3, axis=0)).all()


def test_interpolation_deviation_chunks_change_nothing(small_result):
    st = small_result.motion().steps
    m = small_result.case.machine
    pts = m.platform_joints + np.array([0.0, 0.0, m.ell])
    runs = [motion.interpolation_deviation(st, pts, chunk=c or len(st)) for c in BLOCKS]
    assert runs[0].max_angle_rad > 0
    assert all(r == runs[0] for r in runs[1:])


def test_accuracy_from_blocks_of_legs_equals_the_array(small_result):
    r = small_result
    spec = AccuracySpec(leg_error_mm=1e-3, table_error_mm=2e-3)
    R = r.poses.platform2machine
    a = tool_error_bounds(r.case.machine, R, r.poses.legs, r.axis, spec, TOL, "tool axis", rcond=r.rcond)
    b = tool_error_bounds(r.case.machine, R, r.poses.legs_at, r.axis, spec, TOL, "tool axis", rcond=r.rcond)
    assert np.isfinite(a.n[r.poses.reachable]).all()
    assert np.array_equal(a.xyz, b.xyz, equal_nan=True) and np.array_equal(a.n, b.n, equal_nan=True)


def _retained_bytes(obj, seen=None) -> int:
    """Bytes of the distinct array buffers reachable from a record (dataclasses, dicts,
    sequences, plain objects of psk_verify), each buffer counted once."""
    seen = set() if seen is None else seen
    if id(obj) in seen:
        return 0
    seen.add(id(obj))
    if isinstance(obj, np.ndarray):
        base = obj
        while isinstance(base.base, np.ndarray):
            base = base.base
        if base is not obj and id(base) in seen:
            return 0
        seen.add(id(base))
        return base.nbytes
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return sum(_retained_bytes(getattr(obj, f.name), seen) for f in dataclasses.fields(obj))
    if isinstance(obj, dict):
        return sum(_retained_bytes(v, seen) for v in obj.values())
    if isinstance(obj, (list, tuple)):
        return sum(_retained_bytes(v, seen) for v in obj)
    if hasattr(obj, "__dict__") and type(obj).__module__.startswith("psk_verify"):
        return sum(_retained_bytes(v, seen) for v in vars(obj).values())
    return 0


def test_kinematic_result_keeps_under_900_bytes_a_step(tmp_path):
    """The Result of a raster without the scene and the cut, bytes per added step
    (two rasters: what does not grow with the steps cancels): issue 13's memory target,
    ~900 B/step of kinematic records (1,439 before the records derived what they could)."""
    from .helpers.fuzzing import cap_data

    sizes = []
    for k, f in enumerate((1.0, 0.5)):
        d = cap_data()
        d["toolpath"].update(stepover=1.0 * f, spacing=0.5 * f)
        r = verify_module.verify(load_case(write_case(tmp_path / str(k), d)), checks=())
        sizes.append((r.steps, _retained_bytes(r)))
    (n0, b0), (n1, b1) = sizes
    assert n1 > 3 * n0
    per_step = (b1 - b0) / (n1 - n0)
    print(f"kinematic Result: {per_step:.1f} B/step")
    assert 600 < per_step <= 900, per_step
