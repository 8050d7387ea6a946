"""The scene's slim record (issue 13, memory): what ``check_scene`` keeps per step and per
flagged (step, pair) gives the same values as the full (N, P) tables, for any chunk of steps.

Independent references: the full tables of ``check_scene(..., keep_tables=True)`` read back
here with numpy (codes from the distances, minima, argmins), and the between-step proof as it
was before it took the program chunk by chunk (``tests/helpers/dense_sweep.py``: one pass over
the whole table).
"""
from __future__ import annotations

import io
from dataclasses import replace

import numpy as np
import pytest

from psk_verify.io.case import load_case
from psk_verify.reasons import CUT_STEP_CODES, PAIR_FAMILIES, family, pair_codes
from psk_verify.scene.bodies import MachineArrays, allowed_pairs
from psk_verify.scene.check import check_scene
from psk_verify.scene.results import PairNames, TableNotKept
from psk_verify.scene.sweep_proof import sweep_between_steps
from psk_verify.scene.world import Scene
from psk_verify.kinematics.motion import Motion
from psk_verify.tolerances import DEFAULT_TOLERANCES
from psk_verify.vocabulary import LEG_PAIR_NAMES

from .helpers.dense_sweep import dense_sweep_between_steps
from .helpers.fuzzing import CASES
from .helpers.scene_setup import ELL, FLUTE, WO, geometry, motion, paper_machine, poses

ROWS = [  # CL_P and t on the paper cap: on and below the surface, a dive, a far row, a tilt, t = -t0
    "-4,0,22.2,0,0,1", "-2,0,22.4,0,0,1", "0,0,22.5,0,0,1", "0,0,15,0,0,1", "0,0,10,0,0,1",
    "2,0,22.4,0,0,1", "400,0,22.4,0,0,1", "4,0,22.1,0,0,1", "10,0,40,0.8660254037844386,0,0.5",
    "0,0,60,0,0,-1", "0,0,30,0,0,1",
]
POSELESS = 9  # t = -t0: no pose (the kinematics flag it unreachable)


def _program(tmp_path_factory, rows):
    from psk_verify.verify import verify

    path = tmp_path_factory.mktemp("record") / "mixed.csv"
    path.write_text("x,y,z,i,j,k\n" + "\n".join(rows) + "\n")
    case = load_case(CASES / "paper-ellipsoid-cap.toml")
    return case, verify(case, toolpath_override=path, checks=())


@pytest.fixture(scope="module")
def mixed(tmp_path_factory):
    """Collisions, near misses and swept moves on the cap case, one step without a pose."""
    return _program(tmp_path_factory, ROWS)


def _motion(res, interpolation):
    mo = res.motion()
    return Motion(mo.steps, mo.ell, mo.workpiece_origin, interpolation, mo.legs_to_poses, mo.leg_lengths)


def _code_table(result, kind):
    """(N, P) bool: where the reason table carries ``kind:<pair>`` (leg_leg for two legs)."""
    names = pair_codes(kind, result.pairs)
    out = np.zeros((result.reasons.steps, len(result.pairs)), bool)
    for k, code in enumerate(result.reasons.codes):
        if code in names:
            out[:, names.index(code)] = result.reasons.flags[:, k]
    return out


def _check_against_tables(full):
    """Every slim field of ``full`` recomputed here from its full tables."""
    T = full.tables
    d, ex = T.distance, T.exact
    with np.errstate(invalid="ignore"):
        coll = ex & (d < 0)
        near = ex & (d >= 0) & (d < full.clearance)
    assert np.array_equal(_code_table(full, "collision"), coll)
    assert np.array_equal(_code_table(full, "near_miss"), near)
    sw, un = _code_table(full, "swept"), _code_table(full, "unproven")
    assert not np.any(sw & coll) and not np.any(un & (coll | sw))
    assert np.array_equal(un, T.unproven & ~coll)
    flagged = coll | near | sw | un
    n, c = np.nonzero(flagged)  # row-major: sorted by step, then pair
    f = full.flagged
    assert np.array_equal(f.step, n) and np.array_equal(f.pair, c)
    assert np.array_equal(f.value, d[n, c]) and np.array_equal(f.exact, ex[n, c])
    # per step
    dd = np.where(np.isnan(d), np.inf, d)
    i = np.argmin(dd, axis=1)
    assert np.array_equal(full.min_pair_index, i)
    assert np.array_equal(full.min_clearance, d[np.arange(len(d)), i], equal_nan=True)
    assert tuple(full.min_pair) == tuple(full.pairs[k] for k in i)
    legs = [full.pairs.index(f"leg{p.split('-')[0]}-leg{p.split('-')[1]}") for p in LEG_PAIR_NAMES]
    assert np.array_equal(full.leg_leg, d[:, legs], equal_nan=True)
    # per pair and the capsule minima
    j = np.argmin(dd, axis=0)
    assert np.array_equal(full.pair_min_step, j) and np.array_equal(full.pair_min, dd[j, np.arange(d.shape[1])])
    cap = T.leg_leg_capsule
    nc, cc = np.unravel_index(int(np.nanargmin(cap)), cap.shape)
    assert full.leg_leg_capsule_min == (cap[nc, cc], nc, cc)
    nl, cl = np.unravel_index(int(np.nanargmin(full.leg_leg)), full.leg_leg.shape)
    assert full.leg_leg_min == (full.leg_leg[nl, cl], nl, cl, cap[nl, cl])
    # distances_at: the table's rows, any order, repeated rows
    rows = np.array([len(d) - 1, 0, len(d) - 1, 1])
    assert np.array_equal(full.distances_at(rows), d[rows], equal_nan=True)


def _same(slim, full):
    """The slim record equals the full one's in every field it keeps."""
    assert slim.tables is None and full.tables is not None
    for f in ("min_clearance", "min_pair_index", "leg_leg", "pair_min", "pair_min_step"):
        assert np.array_equal(getattr(slim, f), getattr(full, f), equal_nan=True), f
    assert slim.min_pair == full.min_pair
    for f in ("step", "pair", "value", "exact"):
        assert np.array_equal(getattr(slim.flagged, f), getattr(full.flagged, f)), f
    assert slim.reasons.codes == full.reasons.codes and np.array_equal(slim.reasons.flags, full.reasons.flags)
    assert (slim.leg_leg_capsule_min, slim.leg_leg_min) == (full.leg_leg_capsule_min, full.leg_leg_min)
    assert (slim.sweep, slim.notes, slim.eq34) == (full.sweep, full.notes, full.eq34)
    a, b = slim.summary(), full.summary()
    a.pop("timing"), b.pop("timing")
    assert a == b
    # the flagged entries are the full table's values there, NaN elsewhere
    got = slim.distances_at(np.arange(slim.reasons.steps))
    want = np.full_like(full.distance, np.nan)
    want[full.flagged.step, full.flagged.pair] = full.distance[full.flagged.step, full.flagged.pair]
    assert np.array_equal(got, want, equal_nan=True)
    some = ("shank-part", full.pairs[0])
    rows = [len(want) - 1, 1]
    assert np.array_equal(slim.distances_at(rows, some), want[rows][:, [full.pairs.index(p) for p in some]], equal_nan=True)


@pytest.mark.parametrize("interpolation", ["pose", "rpy", "legs"])
def test_the_slim_record_is_the_full_tables_in_any_chunk(mixed, interpolation):
    """The cap case's mixed program: chunks of 1, 3 and all 11 steps, each interpolation model
    (the proof's rates are taken per chunk of moves), the proof's per-move cap low enough to
    leave moves unproven (its t = -t0 step holds the previous pose: Result.motion)."""
    case, res = mixed
    mo = _motion(res, interpolation)
    machine = MachineArrays.coerce(case.machine, case.workpiece_origin)
    tol = replace(case.tolerances, sweep_items_per_move=40)
    kw = dict(eq34_signed=res.legs.eq34_signed, tolerances=tol)
    full = check_scene(case.scene_geometry, machine, mo, keep_tables=True, **kw)
    assert {"collision", "unproven"} <= {family(c) for c in full.reasons.codes}
    _check_against_tables(full)
    for chunk in (1, 3, 1 << 20):
        _same(check_scene(case.scene_geometry, machine, mo, chunk=chunk, **kw), full)


ZC = 20.05 - FLUTE  # the shank's face 0.05 mm over the part's top: a grazing move
CL = np.array([[-40, 0, 10], [40, 0, 10], [0, 0, 14.05], [0, 0, 11.05], [0, 0, 30], [0, 0, 30], [20, 0, 30],
               [-40, 0, ZC], [40, 0, ZC], [0, 0, 40]], float)
"""swept at 1 (the shank through the top), near_miss at 2 (1.55 mm, clearance 2), collision at
3, no pose at 5, a grazing move into 8 (unproven under a low cap)."""


@pytest.mark.parametrize("leg_diameter, cap, interpolation", [(30.0, 20000, "pose"), (30.0, 50, "pose"),
                                                              (30.0, 50, "rpy"), (120.0, 20000, "pose")])
def test_every_code_family_keeps_its_values_in_any_chunk(leg_diameter, cap, interpolation):
    """swept, near_miss, collision, unproven and (thick legs) leg_leg entries, a pose-less
    step: the slim record in chunks of 1, 4 and all equals the full tables."""
    m = paper_machine(leg_diameter=leg_diameter)
    g = geometry(m, extra={"machine": {"clearance": 2.0}})
    st = poses(CL)
    st.platform2machine[5] = np.nan
    mo = Motion(st, ELL, WO, interpolation)
    tol = replace(DEFAULT_TOLERANCES, sweep_items_per_move=cap)
    full = check_scene(g, m, mo, tolerances=tol, keep_tables=True)
    fam = {family(c) for c in full.reasons.codes}
    want = {"collision", "near_miss"} | ({"leg_leg"} if leg_diameter > 100 else set()) | (
        {"unproven"} if cap < 100 else {"swept"})
    assert want <= fam, fam
    assert np.all(np.isnan(full.distance[5])) and full.reasons.step(5) == []
    assert not [c for c in full.reasons.step(6) if family(c) in ("swept", "unproven")]  # the move out of it is not judged
    _check_against_tables(full)
    for chunk in (1, 4, 1 << 20):
        _same(check_scene(g, m, mo, tolerances=tol, chunk=chunk), full)


def test_the_chunked_proof_is_the_whole_table_proof(mixed):
    """The proof fed chunk by chunk gives the swept and unproven tables and the work record of
    the one-pass proof over the whole table, with and without its caps reached: the synthetic
    program (every step posed) and the cap case's mixed one."""
    m = paper_machine()
    case, res = mixed
    programs = [(geometry(m, extra={"machine": {"clearance": 2.0}}), m, motion(poses(CL)), DEFAULT_TOLERANCES),
                (case.scene_geometry, MachineArrays.coerce(case.machine, case.workpiece_origin), res.motion(),
                 case.tolerances)]
    seen = set()
    for g, machine, mo, base in programs:
        for tol in (base, replace(base, sweep_items_per_move=50), replace(base, sweep_items_total=30)):
            scene = Scene(g, machine, tolerances=tol)
            ends = check_scene(scene, machine, mo, keep_tables=True, tolerances=tol, sweep=False)
            want = dense_sweep_between_steps(scene, mo, ends.distance, tol)
            for chunk in (1, 4, 1 << 20):
                got = sweep_between_steps(scene, mo, ends.distance, tol, chunk=chunk)
                assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1]) and got[2] == want[2], (tol, chunk)
            r = check_scene(scene, machine, mo, keep_tables=True, tolerances=tol, chunk=3)
            assert r.sweep == want[2] and np.array_equal(r.unproven, want[1])
            coll = ends.exact & (ends.distance < 0)
            assert np.array_equal(_code_table(r, "swept"), want[0] & ~coll)
            seen |= {"swept"} if want[0].any() else set()
            seen |= {"unproven"} if want[1].any() else set()
            seen |= {"total cap"} if want[2].total_cap_reached else set()
    assert seen == {"swept", "unproven", "total cap"}


def test_a_grazing_move_left_open_keeps_its_value_and_exactness():
    """An unproven move's entry holds the pair's distance at the move's end step, as the full
    table has it (the entries come from the proof's record of its open items)."""
    zc = 20.05 - FLUTE
    cl = np.array([[-40.0, 0.0, zc], [40.0, 0.0, zc], [0.0, 0.0, zc - 10.0]])
    m = paper_machine()
    g = geometry(m, extra={"machine": {"clearance": 0.0}})
    tol = replace(DEFAULT_TOLERANCES, sweep_items_per_move=50)
    full = check_scene(g, m, motion(poses(cl)), tolerances=tol, keep_tables=True)
    slim = check_scene(g, m, motion(poses(cl)), tolerances=tol, chunk=1)
    assert "unproven:shank-part" in slim.reasons.step(1)
    _check_against_tables(full)
    _same(slim, full)
    c = slim.pairs.index("shank-part")
    k = np.nonzero((slim.flagged.step == 1) & (slim.flagged.pair == c))[0]
    assert len(k) == 1 and slim.flagged.value[k[0]] == full.distance[1, c] > 0


def test_full_tables_only_on_request_and_min_pair_reads_as_names(mixed):
    case, res = mixed
    machine = MachineArrays.coerce(case.machine, case.workpiece_origin)
    r = check_scene(case.scene_geometry, machine, res.motion(), tolerances=case.tolerances, sweep=False)
    for name in ("distance", "exact", "unproven", "leg_leg_capsule"):
        with pytest.raises(TableNotKept, match="keep_tables=True"):
            getattr(r, name)
    with pytest.raises(TableNotKept):
        r.column("shank-part")
    names = r.min_pair
    assert isinstance(names, PairNames) and len(names) == res.steps
    as_tuple = tuple(r.pairs[i] for i in r.min_pair_index)
    assert names == as_tuple and as_tuple == tuple(names) and list(names) == list(as_tuple)
    assert names[np.int64(4)] == as_tuple[4] and names[2:7] == as_tuple[2:7] and names[-1] == as_tuple[-1]
    assert names != as_tuple[:-1] and names != ("x",) * len(as_tuple)
    assert r.min_pair_index.itemsize <= 2  # 88 pairs: a small index, not a Python reference per step


def test_no_other_stage_writes_a_code_of_a_scene_pair():
    """The slim record holds a pair's distance where the scene flags it; the cut's
    ``collision:shank-stock`` / ``holder-stock`` name allowed contacts, never scene pairs,
    so no printed value needs a scene distance the scene did not flag."""
    allowed = allowed_pairs()
    for code in CUT_STEP_CODES:
        if family(code) in PAIR_FAMILIES:
            assert code.partition(":")[2] in allowed


def test_every_consumer_reads_the_same_from_the_slim_record(tmp_path_factory):
    """program.csv, the report's failure table and the explanations of a whole run are the
    same with the slim record as with the full tables, and every scene code in the failure
    table has its value."""
    from psk_verify.report.explain import explain
    from psk_verify.report.model import _failures
    from psk_verify.report.program_csv import write_program_csv
    from psk_verify.verify import verify

    path = tmp_path_factory.mktemp("consumers") / "mixed.csv"
    path.write_text("x,y,z,i,j,k\n" + "\n".join(ROWS) + "\n")
    case = load_case(CASES / "paper-ellipsoid-cap.toml")
    res = verify(case, toolpath_override=path, checks=("scene",), explain=False)
    machine = MachineArrays.coerce(case.machine, case.workpiece_origin)
    full = check_scene(case.scene_geometry, machine, res.motion(), eq34_signed=res.legs.eq34_signed,
                       tolerances=case.tolerances, keep_tables=True)
    assert res.scene.tables is None
    other = replace(res, scene=full)
    a, b = io.StringIO(), io.StringIO()
    write_program_csv(res, a)
    write_program_csv(other, b)
    assert a.getvalue() == b.getvalue()
    fa, fb = _failures(res), _failures(other)
    assert fa == fb
    scene_codes = [d for row in fa["rows"] for d in row["details"] if family(d["code"]) in PAIR_FAMILIES]
    assert scene_codes and all(d["value"] is not None for d in scene_codes)
    assert explain(res) == explain(other)

