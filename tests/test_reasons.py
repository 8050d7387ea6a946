"""The one reason-code table (psk_verify/reasons.py, issue 12 §4.3).

The merge is checked against the way the codes were merged before the table existed
(per-step lists of strings, the later stages' codes sorted, OR-ed into the kinematic
table), written out here independently of ``ReasonTable.extend``; the kinematic codes are
recomputed from the result's margins with hand-written names, and program.csv's
``reasons`` column is read back and compared with the expected joins.
"""
from __future__ import annotations

import csv
import itertools

import numpy as np
import pytest

from psk_verify import reasons as R
from psk_verify.reasons import ReasonTable


# ----------------------------------------------------------------------------- the old merge, by hand
def _old_codes_to_flags(per_step, n):
    """Before issue 12: the sorted set of codes that occur, and their flags."""
    codes = sorted({c for r in per_step for c in r})
    flags = np.zeros((n, len(codes)), bool)
    for i, r in enumerate(per_step):
        for c in r:
            flags[i, codes.index(c)] = True
    return codes, flags


def _old_merge(kin_codes, kin_flags, later: list[list[list[str]]], drop_leg_leg: bool):
    """Column list and flags as verify built them before issue 12, one column at a time."""
    codes = list(kin_codes)
    cols = [kin_flags[:, k].copy() for k in range(len(codes))]
    if drop_leg_leg:
        keep = [k for k, c in enumerate(codes) if not c.startswith("leg_leg:")]
        codes, cols = [codes[k] for k in keep], [cols[k] for k in keep]
    n = kin_flags.shape[0]
    for per_step in later:
        add, fl = _old_codes_to_flags(per_step, n)
        for c, col in zip(add, fl.T):
            if c in codes:
                cols[codes.index(c)] |= col
            else:
                codes.append(c)
                cols.append(col)
    return codes, (np.stack(cols, axis=1) if cols else np.zeros((n, 0), bool))


def _random_steps(rng, pool, n, p=0.15):
    return [[c for c in pool if rng.random() < p] for _ in range(n)]


@pytest.mark.parametrize("seed", range(6))
def test_extend_matches_the_old_merge_on_random_tables(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 40))
    kin = ["unreachable", "stroke:1", "stroke:6", "leg_leg:1-2", "leg_leg:3-5", "singular"]
    kin_flags = rng.random((n, len(kin))) < 0.2
    scene_pool = ["collision:spindle-part", "leg_leg:3-5", "leg_leg:2-4", "near_miss:holder-fixture",
                  "swept:leg1-leg2", "unproven:shank-part", "collision:shank-stock"]
    cut_pool = ["gouge", "collision:shank-stock", "collision:holder-stock"]
    scene_steps = _random_steps(rng, scene_pool, n)
    cut_steps = _random_steps(rng, cut_pool, n)

    want_codes, want_flags = _old_merge(kin, kin_flags, [scene_steps, cut_steps], drop_leg_leg=True)

    def table(steps, pool):  # what the scene / the cut build: every code's column, occurring ones kept
        return ReasonTable.occurred({c: np.array([c in s for s in steps], bool) for c in pool}, steps=n)

    got = ReasonTable(tuple(kin), kin_flags).without("leg_leg").extend(table(scene_steps, scene_pool)).extend(
        table(cut_steps, cut_pool))
    assert list(got.codes) == want_codes
    assert np.array_equal(got.flags, want_flags)
    for i in range(n):  # a step's codes come in column order: program.csv's order
        assert got.step(i) == [c for c, f in zip(want_codes, want_flags[i]) if f]
        assert got.per_step()[i] == tuple(got.step(i))
    assert got.counts() == {c: int(k) for c, k in zip(want_codes, want_flags.sum(axis=0)) if k}
    assert np.array_equal(got.ok, ~want_flags.any(axis=1))


def test_extend_keeps_the_codes_and_flags_form():
    t = ReasonTable.from_columns({"a": [True, False], "b": [False, False]})
    both = t.extend(["b", "c"], np.array([[False, True], [True, False]]))
    assert both.codes == ("a", "b", "c")
    assert both.flags.tolist() == [[True, False, True], [False, True, False]]
    assert t.extend(ReasonTable.from_columns({}, steps=2)).codes == ("a", "b")


def test_table_refuses_inconsistent_input():
    with pytest.raises(ValueError, match="repeated"):
        ReasonTable(("a", "a"), np.zeros((3, 2), bool))
    with pytest.raises(ValueError, match="shape"):
        ReasonTable(("a",), np.zeros((3, 2), bool))
    with pytest.raises(ValueError):
        ReasonTable.from_columns({"a": [True], "b": [True, False]})
    with pytest.raises(ValueError, match="number of steps"):
        ReasonTable.from_columns({})
    with pytest.raises(ValueError, match="steps"):
        ReasonTable.from_columns({"a": [True]}).extend(ReasonTable.from_columns({"b": [True, True]}))
    assert ReasonTable.from_columns({}, steps=4).flags.shape == (4, 0)


# ----------------------------------------------------------------------------- the vocabulary
def test_code_builders_spell_spec_8():
    assert R.stroke(3) == "stroke:3" and R.base_cone(1) == "base_cone:1" and R.platform_cone(6) == "platform_cone:6"
    assert R.table_travel("z") == "table_travel:z" and R.leg_leg(2, 5) == "leg_leg:2-5"
    assert R.collision("spindle-part") == "collision:spindle-part" and R.collision("leg2-leg4") == "leg_leg:2-4"
    assert R.pair_codes("swept", ["leg1-leg2", "holder-fixture"]) == ("swept:leg1-leg2", "swept:holder-fixture")
    assert R.pair_codes("collision", ["leg1-leg2", "ball-part"]) == ("leg_leg:1-2", "collision:ball-part")
    for bad in (lambda: R.stroke(0), lambda: R.stroke(7), lambda: R.leg_leg(3, 3), lambda: R.leg_leg(4, 2),
                lambda: R.table_travel("w"), lambda: R.pair_codes("gouge", ["a-b"])):
        with pytest.raises(ValueError):
            bad()


def test_kinematic_codes_are_the_core_order():
    from psk_verify.kinematics.constraints import LEG_PAIRS

    want = ["unreachable"]
    for fam in ("stroke", "base_cone", "platform_cone"):
        want += [f"{fam}:{j}" for j in range(1, 7)]
    want += ["table_travel:x", "table_travel:y", "table_travel:z", "orientation"]
    want += [f"leg_leg:{j + 1}-{k + 1}" for j, k in LEG_PAIRS]
    want += ["singular", "fk_branch"]
    assert list(R.KINEMATIC_CODES) == want
    assert list(R.LEG_LEG_CODES) == [f"leg_leg:{j}-{k}" for j, k in itertools.combinations(range(1, 7), 2)]


def test_the_plugin_stages_are_the_reason_table_stages():
    """The plugin keeps its own copy (it loads the standard library only): they must agree."""
    from psk_verify.pytest_plugin import STAGE_OF_FAMILY

    assert STAGE_OF_FAMILY == R.FAMILY_STAGE
    assert set(R.PART_LEVEL_CODES) <= set(R.FAMILY_STAGE)
    assert all(R.FAMILY_STAGE[R.family(c)] == "cut" for c in R.CUT_STEP_CODES if R.family(c) != "collision")


def test_the_cli_still_names_the_part_level_codes():
    import psk_verify.cli as cli

    assert cli.PART_LEVEL_CODES == R.PART_LEVEL_CODES == ("excess", "scallop", "no_contact")


def test_bodies_of_each_family():
    assert R.bodies_of("stroke:4") == ["leg4"] and R.bodies_of("leg_leg:1-3") == ["leg1", "leg3"]
    assert R.bodies_of("near_miss:holder-fixture") == ["holder", "fixture"]
    assert R.bodies_of("table_travel:y") == ["table"] and R.bodies_of("gouge") == ["ball", "part"]
    assert R.bodies_of("fk_branch") == ["platform"] and R.bodies_of("orientation") == [] == R.bodies_of("excess")


def test_verify_and_the_report_read_the_same_names():
    import psk_verify.result as result
    import psk_verify.verify as verify

    for name in ("Result", "CHECKS", "ALL_CHECKS", "LENGTH_DECIMALS", "NO_CONTACT_NOTE"):
        assert getattr(verify, name) is getattr(result, name)
    assert verify.ReasonTable is ReasonTable


# ----------------------------------------------------------------------------- a whole run
ROWS = [  # CL_P and t on the paper cap: on and below the surface, a dive, a far row, a tilt, t = -t0
    "-4,0,22.2,0,0,1", "-2,0,22.4,0,0,1", "0,0,22.5,0,0,1", "0,0,15,0,0,1", "0,0,10,0,0,1",
    "2,0,22.4,0,0,1", "400,0,22.4,0,0,1", "4,0,22.1,0,0,1", "10,0,40,0.8660254037844386,0,0.5",
    "0,0,60,0,0,-1", "0,0,30,0,0,1",
]


@pytest.fixture(scope="module")
def mixed_run(tmp_path_factory):
    """About 5 s: eleven steps of the paper cap case with all checks."""
    from psk_verify.io.case import load_case
    from psk_verify.verify import verify

    path = tmp_path_factory.mktemp("reasons") / "mixed.csv"
    path.write_text("x,y,z,i,j,k\n" + "\n".join(ROWS) + "\n")
    case = load_case("cases/paper-ellipsoid-cap.toml")
    return case, verify(case, toolpath_override=path)


def _kinematic_by_hand(case, r):
    """The kinematic codes of each step, from the result's margins (names spelled here)."""
    lc, tol, out = r.legs, case.tolerances, []
    names = (["unreachable"] + [f"stroke:{j}" for j in range(1, 7)] + [f"base_cone:{j}" for j in range(1, 7)]
             + [f"platform_cone:{j}" for j in range(1, 7)] + ["table_travel:x", "table_travel:y", "table_travel:z",
                                                                 "orientation", "singular", "fk_branch"])
    for i in range(r.steps):
        reach = bool(r.poses.reachable[i])
        hit = {"unreachable": not reach, "orientation": bool(r.plan.orientation[i]),
               "singular": reach and not r.rcond[i] >= 1.0 / tol.max_condition,
               "fk_branch": reach and not r.fk_pose_error[i] <= tol.fk_branch_mm}
        for j in range(6):
            hit[f"stroke:{j + 1}"] = reach and not lc.stroke_margin[i, j] >= 0
            hit[f"base_cone:{j + 1}"] = reach and not lc.base_cone_margin[i, j] >= 0
            hit[f"platform_cone:{j + 1}"] = reach and not lc.platform_cone_margin[i, j] >= 0
        for a, ax in enumerate("xyz"):
            hit[f"table_travel:{ax}"] = not r.travel[i, a] > 0
        out.append([c for c in names if hit[c]])
    return names, out


def test_merged_table_matches_an_independent_construction(mixed_run, tmp_path):
    from psk_verify.report.program_csv import write_program_csv

    case, r = mixed_run
    n = r.steps
    names, kin_steps = _kinematic_by_hand(case, r)
    cut = r.cut
    # the scene's full tables (the run keeps only the flagged entries): the same check, keep_tables
    from psk_verify.scene.bodies import MachineArrays
    from psk_verify.scene.check import check_scene

    sc = check_scene(case.scene_geometry, MachineArrays.coerce(case.machine, case.workpiece_origin), r.motion(),
                     eq34_signed=r.legs.eq34_signed, tolerances=case.tolerances, keep_tables=True)
    assert sc.reasons.codes == r.scene.reasons.codes and np.array_equal(sc.reasons.flags, r.scene.reasons.flags)
    # the scene's at-step codes from its distances; its between-step codes (swept, unproven) as it says
    scene_steps = []
    for i in range(n):
        codes = []
        for c, pair in enumerate(sc.pairs):
            d, exact = sc.distance[i, c], sc.exact[i, c]
            a, b = pair.split("-")
            legs = a.startswith("leg") and b.startswith("leg")
            if exact and d < 0:
                codes.append(f"leg_leg:{a[3:]}-{b[3:]}" if legs else f"collision:{pair}")
            elif exact and 0 <= d < sc.clearance:
                codes.append(f"near_miss:{pair}")
        later = [c for c in sc.reasons.step(i) if c.split(":")[0] in ("swept", "unproven")]
        assert sorted(set(sc.reasons.step(i)) - set(later)) == sorted(codes), i
        scene_steps.append(codes + later)
    cut_steps = [[c for c, f in (("gouge", cut.gouge[i]), ("collision:shank-stock", cut.shank_stock[i]),
                                 ("collision:holder-stock", cut.holder_stock[i])) if f] for i in range(n)]
    # the case has codes of all three stages, or the test would not test the merge
    assert any(kin_steps) and any(scene_steps) and any(cut_steps)
    assert {c for s in cut_steps for c in s} >= {"gouge", "collision:shank-stock"}

    # the collision-aware planner's code (on by default with the nearest planner), after the scene's:
    # where it found no clear offset and the scene finds the step colliding or too near
    at_step = [[c for c in codes if c.split(":")[0] in ("collision", "near_miss", "leg_leg")] for codes in scene_steps]
    planner_steps = [["no_clear_offset"] if r.plan.no_clear[i] and at_step[i] else [] for i in range(n)]
    assert any(planner_steps)

    kin_flags = np.array([[c in s for c in names] for s in kin_steps], bool).reshape(n, len(names))
    want_codes, want_flags = _old_merge(names, kin_flags, [scene_steps, planner_steps, cut_steps], drop_leg_leg=False)
    assert list(r.reasons.codes) == want_codes
    assert np.array_equal(r.reasons.flags, want_flags)
    # program.csv's reasons column: each step's codes in that order, ';'-joined
    buf = tmp_path / "program.csv"
    with buf.open("w", newline="") as f:
        write_program_csv(r, f)
    with buf.open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert [row["reasons"] for row in rows] == [";".join(c for c, x in zip(want_codes, want_flags[i]) if x)
                                                for i in range(n)]
    assert [row["ok"] for row in rows] == ["0" if want_flags[i].any() else "1" for i in range(n)]


def test_the_kinematic_table_alone_has_every_kinematic_column(mixed_run):
    from psk_verify.verify import verify

    case, r = mixed_run
    k = verify(case, toolpath=r.toolpath, checks=())
    assert k.reasons.codes == R.KINEMATIC_CODES
    keep = [c for c in R.KINEMATIC_CODES if not c.startswith("leg_leg:")]
    assert np.array_equal(k.reasons.flags[:, [R.KINEMATIC_CODES.index(c) for c in keep]], r.reasons.flags[:, :len(keep)])
