"""The table planner: exact nearest search checked by brute force, and the paper walk."""
from __future__ import annotations

import numpy as np
import pytest

from psk_verify.kinematics.hexapod import platform_rotation
from psk_verify.kinematics.table import Table, feasible_offsets, nearest_feasible_offset, plan_offsets

from .helpers.machines import tilted
from psk_verify.tolerances import DEFAULT_TOLERANCES

TRAVEL = np.array([[-300.0, 300.0], [-300.0, 300.0], [-200.0, 200.0]])


def _lattice(off_c, inc, travel):
    axes = []
    for a in range(3):
        k = np.arange(np.ceil((travel[a, 0] - off_c[a]) / inc[a]) - 1, np.floor((travel[a, 1] - off_c[a]) / inc[a]) + 2)
        v = off_c[a] + k * inc[a]
        axes.append(v[(v > travel[a, 0]) & (v < travel[a, 1])])
    g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return g


def _brute_nearest(machine, table, R, cl, off_c):
    g = _lattice(off_c, table.increment, table.travel)
    ok = np.zeros(len(g), bool)
    for s in range(0, len(g), 20000):
        part = g[s : s + 20000]
        ok[s : s + 20000] = feasible_offsets(machine, table, np.broadcast_to(R[..., 2], (len(part), 3)), cl + part, part, tol=DEFAULT_TOLERANCES)
    if not ok.any():
        return None
    d = np.linalg.norm(g[ok] - off_c, axis=1)
    return d.min()


@pytest.mark.parametrize("deg,az", [(38, 0), (45, 200), (52, 90)])
def test_nearest_search_matches_brute_force(machine, deg, az):
    table = Table(TRAVEL, np.array([6.0, 6.0, 5.0]))
    R, _ = platform_rotation(tilted(deg, az)[None], tol=DEFAULT_TOLERANCES)
    off_c = np.array([3.0, -6.0, 5.0])
    got, cells, trunc = nearest_feasible_offset(machine, table, R[0], machine.cl0, off_c)
    want = _brute_nearest(machine, table, R[0], machine.cl0, off_c)
    assert not trunc
    assert got is not None and want is not None
    assert np.linalg.norm(got - off_c) == pytest.approx(want, abs=1e-9)
    assert feasible_offsets(machine, table, R[:, :, 2], machine.cl0 + got[None], got[None], tol=DEFAULT_TOLERANCES)[0]


@pytest.mark.parametrize("deg,az", [(38, 0), (45, 200)])
def test_nearest_search_result_does_not_depend_on_the_batching(machine, deg, az):
    """Boxes are examined in batches (small first, growing): any batching is the same
    exact search, so offset and tie-break agree; only the boxes examined differ."""
    table = Table(TRAVEL, np.array([6.0, 6.0, 5.0]))
    R, _ = platform_rotation(tilted(deg, az)[None], tol=DEFAULT_TOLERANCES)
    off_c = np.array([3.0, -6.0, 5.0])
    runs = [nearest_feasible_offset(machine, table, R[0], machine.cl0, off_c, batch=b, max_batch=m)
            for b, m in ((1, 1), (8, 512), (512, 512), (3, 40))]
    for got, cells, trunc in runs:
        assert not trunc and np.array_equal(got, runs[0][0])
    assert runs[1][1] < runs[2][1]  # the growing batch examines fewer boxes than 512 at once


def test_orientation_infeasible_everywhere(machine):
    table = Table(TRAVEL, np.array([1.0, 1.0, 1.0]))
    R, _ = platform_rotation(tilted(70, 30)[None], tol=DEFAULT_TOLERANCES)
    got, cells, trunc = nearest_feasible_offset(machine, table, R[0], machine.cl0, np.zeros(3))
    assert got is None and not trunc
    # independent evidence on a coarse lattice over the whole travel
    coarse = Table(TRAVEL, np.array([10.0, 10.0, 10.0]))
    assert _brute_nearest(machine, coarse, R[0], machine.cl0, np.array([5.0, 5.0, 5.0])) is None


def test_tilt_38_fails_at_cl0_but_table_makes_it_feasible(machine):
    table = Table(TRAVEL, np.array([1.0, 1.0, 1.0]))
    t = tilted(38, 0)
    plan = plan_offsets(machine, table, machine.cl0[None], t[None], tol=DEFAULT_TOLERANCES)
    assert plan.case[0] == 2 and not plan.orientation[0]
    off = plan.offsets[0]
    assert 30 <= np.linalg.norm(off) <= 300  # SPEC sec. 4
    R, _ = platform_rotation(t[None], tol=DEFAULT_TOLERANCES)
    assert feasible_offsets(machine, table, R[:, :, 2], machine.cl0 + off[None], off[None], tol=DEFAULT_TOLERANCES)[0]


def test_offsets_persist_and_move_only_when_needed(machine):
    table = Table(TRAVEL, np.array([1.0, 1.0, 1.0]))
    tilts = [0, 10, 20, 38, 39, 30, 10, 70, 5]
    axes = np.array([tilted(d, 0) for d in tilts])
    cl = np.repeat(machine.cl0[None], len(tilts), axis=0)
    plan = plan_offsets(machine, table, cl, axes, tol=DEFAULT_TOLERANCES)
    assert list(plan.case[:3]) == [1, 1, 1] and np.all(plan.offsets[:3] == 0)
    assert plan.case[3] == 2  # 38 deg: the table moves
    moved = plan.offsets[3]
    assert np.all(plan.offsets[4:7] == moved) or plan.case[4] == 2  # kept while feasible
    assert plan.orientation[7] and plan.case[7] == 0  # 70 deg: nothing works
    assert np.all(plan.offsets[7] == plan.offsets[6])  # offset kept on failure


def test_paper_walk_moves_toward_cl0(machine):
    table = Table(TRAVEL, np.array([1.0, 1.0, 1.0]), planner="paper")
    # CL 450 mm above CL0: the legs would be shorter than sqrt(161.484^2 + 127.861^2)
    # = 206 mm < 250 (stroke); the walk lowers the table until the legs reach 250 mm:
    # 577.861 - 450 - dz >= sqrt(250^2 - 161.484^2) = 190.84  ->  dz <= -63.0 (hand)
    cl = machine.cl0 + np.array([[0.0, 0.0, 450.0]])
    plan = plan_offsets(machine, table, cl, np.array([[0.0, 0.0, 1.0]]), tol=DEFAULT_TOLERANCES)
    assert plan.case[0] == 2
    assert plan.offsets[0] == pytest.approx([0.0, 0.0, -63.0])
    R = np.eye(3)[None]
    assert feasible_offsets(machine, table, R[:, :, 2], cl + plan.offsets, plan.offsets, tol=DEFAULT_TOLERANCES)[0]
    # the walk stops at the first feasible offset: one step less is infeasible
    prev = plan.offsets + [0.0, 0, 1.0]
    assert not feasible_offsets(machine, table, R[:, :, 2], cl + prev, prev, tol=DEFAULT_TOLERANCES)[0]


def test_the_case_tolerance_record_reaches_the_paper_walk(machine, monkeypatch):
    """The paper planner's feasibility tests use the record passed to plan_offsets, not the
    default one (Table 3's walk dropped it before issue 12): every feasible_offsets call,
    from plan_offsets itself and from inside _paper_walk, receives that very record."""
    import sys
    from dataclasses import replace

    import psk_verify.kinematics.table as table_mod

    tol = replace(DEFAULT_TOLERANCES, antipodal=2e-6, parallel=3e-12, unit_axis=4e-6)
    assert tol != DEFAULT_TOLERANCES
    seen = []
    real = table_mod.feasible_offsets

    def spy(*args, **kw):
        got = kw["tol"] if "tol" in kw else args[5]
        seen.append((sys._getframe(1).f_code.co_name, got))
        return real(*args, **kw)

    monkeypatch.setattr(table_mod, "feasible_offsets", spy)
    table = Table(TRAVEL, np.array([1.0, 1.0, 1.0]), planner="paper")
    cl = machine.cl0 + np.array([[0.0, 0.0, 450.0]])  # as in test_paper_walk_moves_toward_cl0
    plan = plan_offsets(machine, table, cl, np.array([[0.0, 0.0, 1.0]]), tol=tol)
    assert plan.case[0] == 2 and plan.offsets[0] == pytest.approx([0.0, 0.0, -63.0])
    callers = {name for name, _ in seen}
    assert {"plan_offsets", "_paper_walk"} <= callers
    assert all(got is tol for _, got in seen)


def test_feasible_offsets_equals_the_plain_constraints(machine, rng):
    """The planner's feasibility test (fused evaluation) against evaluate_legs + eq 35."""
    from psk_verify.kinematics.constraints import evaluate_legs, travel_margin
    from psk_verify.kinematics.hexapod import inverse_kinematics

    from .helpers.machines import random_axes

    table = Table(TRAVEL, np.full(3, 10.0))
    n = 4000
    t = random_axes(rng, n, 60.0)
    off = rng.uniform(-320.0, 320.0, (n, 3))
    cl = machine.cl0 + rng.uniform(-200.0, 200.0, (n, 3)) + off
    ik = inverse_kinematics(machine, cl, t, tol=DEFAULT_TOLERANCES)
    plain = evaluate_legs(machine, ik.platform2machine, ik.legs, tol=DEFAULT_TOLERANCES).hexapod_ok() & (travel_margin(off, table.travel) > 0).all(axis=1)
    got = feasible_offsets(machine, table, t, cl, off, tol=DEFAULT_TOLERANCES)
    assert 0.05 < plain.mean() < 0.95  # both outcomes occur
    assert np.array_equal(got, plain)
