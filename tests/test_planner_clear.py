"""Collision-aware table offsets (issue 15): the ordered feasible offsets against brute
force, and the planner's choice against a scene stand-in whose answer is known."""
from __future__ import annotations

import numpy as np
import pytest

from psk_verify.kinematics.hexapod import platform_rotation
from psk_verify.kinematics.program import evaluate_program
from psk_verify.kinematics.table import FeasibleOffsets, Table, feasible_offsets, nearest_feasible_offset, plan_offsets
from psk_verify.tolerances import DEFAULT_TOLERANCES

from .helpers.machines import tilted

TOL = DEFAULT_TOLERANCES


def _brute(machine, table, R, cl, off_c):
    """Every lattice offset strictly inside the travel, feasible ones, sorted by distance."""
    axes = []
    for a in range(3):
        k = np.arange(np.floor((table.travel[a, 0] - off_c[a]) / table.increment[a]) - 1,
                      np.ceil((table.travel[a, 1] - off_c[a]) / table.increment[a]) + 2)
        v = off_c[a] + k * table.increment[a]
        axes.append(v[(v > table.travel[a, 0]) & (v < table.travel[a, 1])])
    g = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    ok = feasible_offsets(machine, table, np.broadcast_to(R[:, 2], (len(g), 3)), cl + g, g, TOL)
    g = g[ok]
    return g, np.linalg.norm(g - off_c, axis=1)


@pytest.mark.parametrize("deg,az", [(38, 0), (20, 200), (30, 90)])
def test_feasible_offsets_in_order_are_all_of_them_nearest_first(machine, deg, az):
    """Small travel (a few thousand lattice points): the iterator yields exactly the
    brute-force feasible set, each once, with non-decreasing distance, and its first
    offset is the exact nearest search's answer."""
    table = Table(np.array([[-60.0, 60.0], [-60.0, 60.0], [-40.0, 40.0]]), np.array([6.0, 6.0, 5.0]))
    R, _ = platform_rotation(tilted(deg, az)[None], tol=TOL)
    off_c = np.array([3.0, -6.0, 5.0])
    it = FeasibleOffsets(machine, table, R[0], machine.cl0, off_c)
    got = np.array(list(it))
    want, wd = _brute(machine, table, R[0], machine.cl0, off_c)
    assert it.exhausted and not it.truncated
    assert len(want) > 10
    assert len(got) == len(want)
    assert {tuple(np.round(o, 6)) for o in got} == {tuple(np.round(o, 6)) for o in want}
    d = np.linalg.norm(got - off_c, axis=1)
    assert np.all(np.diff(d) >= -1e-9)
    assert np.allclose(np.sort(d), np.sort(wd))
    first, _, _ = nearest_feasible_offset(machine, table, R[0], machine.cl0, off_c)
    assert np.array_equal(got[0], first)


def test_feasible_offsets_none_feasible_is_exhausted_with_nothing(machine):
    table = Table(np.array([[-300.0, 300.0], [-300.0, 300.0], [-200.0, 200.0]]), np.array([10.0, 10.0, 10.0]))
    R, _ = platform_rotation(tilted(70, 30)[None], tol=TOL)
    it = FeasibleOffsets(machine, table, R[0], machine.cl0, np.zeros(3))
    assert list(it) == [] and it.exhausted


def _ball_scene(centre, radius):
    """A stand-in scene: an offset collides when it lies within ``radius`` of ``centre``
    (a body moving with the table meets a fixed one): clear iff |offset - centre| > radius."""
    calls = []

    def is_clear(steps, offsets):
        calls.append(len(steps))
        return np.linalg.norm(np.asarray(offsets) - centre, axis=1) > radius

    return is_clear, calls


def test_planner_takes_the_nearest_feasible_clear_offset(machine):
    """Step 0 is feasible at zero offset but the stand-in scene forbids |offset| <= 7 mm:
    the planner's choice is the nearest lattice offset that is feasible and outside the
    ball, by brute force over the lattice."""
    table = Table(np.array([[-60.0, 60.0], [-60.0, 60.0], [-40.0, 40.0]]), np.array([5.0, 5.0, 5.0]))
    t = tilted(10, 0)
    is_clear, _ = _ball_scene(np.zeros(3), 7.0)
    plan = plan_offsets(machine, table, machine.cl0[None], t[None], TOL, is_clear=is_clear, clear_tries=500)
    R, _ = platform_rotation(t[None], tol=TOL)
    g, d = _brute(machine, table, R[0], machine.cl0, np.zeros(3))
    clear = np.linalg.norm(g, axis=1) > 7.0
    want = d[clear].min()
    assert np.linalg.norm(plan.offsets[0]) == pytest.approx(want)
    assert plan.case[0] == 2 and not plan.no_clear[0] and plan.clear_moves == 1
    # tries: the feasible offsets up to and including the chosen one, in order
    assert plan.clear_tries[0] == int((d <= want + 1e-9).sum()) - int(((d > want - 1e-9) & (d <= want + 1e-9) & clear).sum()) + 1


def test_planner_without_a_clear_offset_says_so_and_keeps_the_kinematic_choice(machine):
    table = Table(np.array([[-60.0, 60.0], [-60.0, 60.0], [-40.0, 40.0]]), np.array([5.0, 5.0, 5.0]))
    t = tilted(10, 0)
    # everything collides: every feasible offset is tried (all of them, a proof)
    is_clear, _ = _ball_scene(np.zeros(3), 1e6)
    plan = plan_offsets(machine, table, machine.cl0[None], t[None], TOL, is_clear=is_clear, clear_tries=10**6)
    R, _ = platform_rotation(t[None], tol=TOL)
    g, _ = _brute(machine, table, R[0], machine.cl0, np.zeros(3))
    assert plan.no_clear[0] and plan.clear_exhausted[0] and plan.clear_tries[0] == len(g)
    assert np.array_equal(plan.offsets[0], np.zeros(3)) and plan.case[0] == 1 and not plan.orientation[0]
    # with a cap: the tries stop there and nothing is claimed about the rest
    plan = plan_offsets(machine, table, machine.cl0[None], t[None], TOL, is_clear=is_clear, clear_tries=20)
    assert plan.no_clear[0] and not plan.clear_exhausted[0] and plan.clear_tries[0] == 20


def test_planner_with_an_always_clear_scene_is_the_kinematic_planner(machine):
    table = Table(np.array([[-300.0, 300.0], [-300.0, 300.0], [-200.0, 200.0]]), np.array([1.0, 1.0, 1.0]))
    tilts = [0, 10, 20, 38, 39, 30, 10, 70, 5]
    axes = np.array([tilted(d, 0) for d in tilts])
    cl = np.repeat(machine.cl0[None], len(tilts), axis=0)
    a = plan_offsets(machine, table, cl, axes, TOL)
    b = plan_offsets(machine, table, cl, axes, TOL, is_clear=lambda s, o: np.ones(len(s), bool))
    assert np.array_equal(a.offsets, b.offsets) and np.array_equal(a.case, b.case)
    assert np.array_equal(a.orientation, b.orientation) and not b.no_clear.any()


def test_per_step_twist_in_the_program_equals_the_rotation_form(machine, rng):
    """evaluate_program's per-step twist against platform_rotation's Rodrigues form."""
    n = 50
    axes = np.array([tilted(d, a) for d, a in zip(rng.uniform(0, 40, n), rng.uniform(0, 360, n))])
    tw = rng.uniform(-1.0, 1.0, n)
    cl = machine.cl0 + rng.uniform(-20, 20, (n, 3))
    k = evaluate_program(machine, cl, axes, TOL, twist=tw)
    R, _ = platform_rotation(axes, tw, tol=TOL)
    assert np.allclose(k.poses.platform2machine, R, atol=1e-12)
    A = cl[:, None, :] + machine.ell * R[:, None, :, 2] + machine.platform_joints @ np.swapaxes(R, 1, 2)
    assert np.allclose(k.poses.lengths, np.linalg.norm(A - machine.base_joints, axis=-1), atol=1e-9)


# ----------------------------------------------------------------------------- runs of offset-invariant collisions
def _reference_plan(machine, table, cl, axes, is_clear, cap):
    """The collision-aware rule one step at a time, each candidate judged on its own: the
    current offset kept where it is feasible and clear, or feasible with an offset-invariant
    collision (-1: kept, tried once, proven); else the feasible offsets in the search's
    order (:class:`FeasibleOffsets`, the current one counted but not judged again), the
    first clear one taken, a -1 a proof, at most ``cap`` tried; none clear: the nearest
    feasible one, ``no_clear``."""
    from psk_verify.kinematics.table import cones_disjoint

    n = len(cl)
    R_all, reach = platform_rotation(axes, machine.twist, tol=TOL)
    out = {k: np.zeros(n, bool) for k in ("orientation", "no_clear", "exhausted", "invariant")}
    offsets, case, tries = np.zeros((n, 3)), np.ones(n, int), np.zeros(n, int)
    off, moves, clear_moves = np.zeros(3), 0, 0
    for j in range(n):
        if reach[j]:
            kin = bool(feasible_offsets(machine, table, R_all[j:j + 1, :, 2], cl[j:j + 1] + off, off[None], TOL)[0])
            s = int(is_clear(np.array([j]), off[None])[0]) if kin else None
            if s is not None and s < 0:
                tries[j] = 1
                out["no_clear"][j] = out["exhausted"][j] = out["invariant"][j] = True
            elif not kin and cones_disjoint(machine, R_all[j:j + 1])[0]:
                case[j], out["orientation"][j] = 0, True
            elif s != 1:
                cand = FeasibleOffsets(machine, table, R_all[j], cl[j], off)
                it = iter(cand)
                first = chosen = None
                proof, tried = False, 0
                while chosen is None and not proof and tried < cap:
                    o = next(it, None)
                    if o is None:
                        break
                    first = o if first is None else first
                    tried += 1
                    if kin and np.array_equal(o, off):
                        continue
                    st = int(is_clear(np.array([j]), o[None])[0])
                    chosen, proof = (o if st > 0 else None), st < 0
                tries[j] = tried
                new = chosen
                if chosen is None:
                    out["no_clear"][j] = first is not None
                    out["exhausted"][j] = first is not None and (proof or (cand.exhausted and tried >= 1))
                    out["invariant"][j] = proof
                    new = first
                if new is None:
                    case[j], out["orientation"][j] = 0, not cand.truncated
                else:
                    if not np.array_equal(new, off):
                        moves += 1
                        clear_moves += int(chosen is not None and kin)
                        case[j] = 2
                    off = new
        offsets[j] = off
    return offsets, case, tries, out, moves, clear_moves


def test_runs_of_offset_invariant_collisions_keep_the_chunk_and_the_answer(machine):
    """A 400-step program whose tilt swings past what the zero offset allows (the table
    moves), with a stand-in scene: long runs of offset-invariant collisions (-1 at every
    offset), steps where half the offsets collide (a checkerboard in dx, dy: 0, the table
    moves for the scene), steps where everything collides (capped), one step with no
    feasible offset. The planner's plan equals the one-step-at-a-time reference in every
    field, and the runs of -1 cost one scene call per chunk, not one per step."""
    table = Table(np.array([[-60.0, 60.0], [-60.0, 60.0], [-40.0, 40.0]]), np.array([5.0, 5.0, 5.0]))
    n = 400
    s = np.arange(n)
    deg = 44.0 * np.sin(np.pi * s / 130.0) ** 2
    deg[330] = 80.0  # no offset inside the travel: orientation
    axes = np.array([tilted(d, a) for d, a in zip(deg, 2.0 * s)])
    cl = machine.cl0 + np.c_[10 * np.sin(s / 40.0), 10 * np.cos(s / 50.0), np.zeros(n)]
    invariant_steps = np.zeros(n, bool)
    for a, b in ((5, 60), (90, 200), (260, 262), (300, 329), (331, 380)):
        invariant_steps[a:b] = True
    ball = np.zeros(n, bool)
    ball[60:90] = ball[200:240] = ball[380:] = True
    walled = np.zeros(n, bool)
    walled[240:246] = True
    calls = []

    def is_clear(steps, offsets):
        steps = np.asarray(steps)
        calls.append(steps.copy())
        st = np.ones(len(steps), int)
        even = np.round(np.asarray(offsets)[:, :2] / 5.0).sum(axis=1) % 2 == 0  # a checkerboard of colliding offsets
        st[ball[steps] & even] = 0
        st[walled[steps]] = 0
        st[invariant_steps[steps]] = -1
        return st

    plan = plan_offsets(machine, table, cl, axes, TOL, is_clear=is_clear, clear_tries=30)
    planner_calls = len(calls)
    offsets, case, tries, flags, moves, clear_moves = _reference_plan(machine, table, cl, axes, is_clear, 30)
    assert np.array_equal(plan.offsets, offsets)
    assert np.array_equal(plan.case, case)
    assert np.array_equal(plan.clear_tries, tries)
    for name, got in (("orientation", plan.orientation), ("no_clear", plan.no_clear),
                      ("exhausted", plan.clear_exhausted), ("invariant", plan.clear_invariant)):
        assert np.array_equal(got, flags[name]), name
    assert plan.moves == moves and plan.clear_moves == clear_moves
    # the case exercises every branch
    assert plan.orientation[330] and plan.clear_moves >= 1 and moves > plan.clear_moves
    assert (plan.no_clear & ~plan.clear_exhausted).any()  # capped at 30
    kin_move = (plan.case == 2) & plan.clear_invariant  # -1 at the first candidate after a kinematic move
    assert kin_move.any()
    kept = plan.clear_invariant & (plan.case == 1)
    assert kept.sum() > 100
    # one call per step (the rule before: the chunk broke at each of them) would be 161 calls
    with_kept = sum(bool(kept[c].any()) for c in calls[:planner_calls])
    assert with_kept < kept.sum() / 4, (with_kept, int(kept.sum()))
