"""Time and dynamics (issue 14): move times, leg and table speeds and accelerations, feed limits.

Every expected value is derived by hand from the machine's geometry (SPEC sec. 6) or from
the program's own columns by the stated definitions, never read from a previous run.
"""
from __future__ import annotations

import json
import math

import numpy as np
import pytest

from psk_verify.cli import main
from psk_verify.geometry.rotations import slerp
from psk_verify.kinematics.dynamics import Limits, evaluate_dynamics, mean_speed_deviation
from psk_verify.kinematics.hexapod import inverse_kinematics
from psk_verify.tolerances import DEFAULT_TOLERANCES

from .helpers.dynamics_cases import CL0, read_program, write_case
from .helpers.machines import BASE_ANGLES, PLATFORM_ANGLES, paper_machine

DRHO_DZ = 577.861 / 600.0  # SPEC sec. 6: every leg's vertical component at the zero pose


def run(args, capsys):
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def _vertical(tmp_path, feed, limits):
    z = np.array([-0.75, -0.25, 0.25, 0.75])
    case = write_case(tmp_path, CL0 + z[:, None] * [0, 0, 1], toolpath_extra=f"feed_mm_min = {feed}",
                      tables="[machine.limits]\n" + limits)
    return case


def test_vertical_move_through_the_zero_pose_feed_limit_is_the_hand_value(tmp_path, capsys):
    v_max = 20.0
    hand = 60.0 * v_max / DRHO_DZ  # mm/min: every leg moves 0.963102 mm per mm of z
    case = _vertical(tmp_path, 1000.0, f"leg_speed_mm_s = {v_max}")
    code, out, err = run(["run", case, "--out", tmp_path / "out", "--checks", "none", "--quiet"], capsys)
    assert code == 0, err
    rows = read_program(tmp_path / "out")
    # the move into step 2 (z -0.25 -> 0.25) is centred on the zero pose
    assert float(rows[2]["feed_limit_mm_min"]) == pytest.approx(hand, rel=1e-5)
    assert rows[0]["feed_limit_mm_min"] == "" and rows[0]["feed_mm_min"] == ""
    for k in (1, 2, 3):  # 0.5 mm at 1000 mm/min: 0.03 s per move
        assert float(rows[k]["time_s"]) == pytest.approx(0.03 * k, abs=1e-9)
        assert float(rows[k]["feed_mm_min"]) == pytest.approx(1000.0)
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["cycle_time_s"] == pytest.approx(0.09, abs=1e-9)
    assert s["dynamics"]["checked"] == ["leg_speed_mm_s"]
    assert s["dynamics"]["unchecked"] == ["leg_accel_mm_s2", "table_speed_mm_s", "table_accel_mm_s2"]
    assert s["dynamics"]["max_feed_override"] == pytest.approx(hand / 1000.0, rel=1e-3)
    # straight moves (theta = 0): the mean-to-peak bound is |dCL|^2 / (2 d_lo dt), d_lo the
    # shortest leg at a move's end (z = 0.75: sqrt(161.484^2 + 577.111^2)) less half the move
    d_lo = math.hypot(161.484, 577.861 - 0.75) - 0.25
    assert s["dynamics"]["leg_speed_peak_above_mean_max_mm_s"] == pytest.approx(0.25 / (2 * d_lo * 0.03), rel=1e-4)


@pytest.mark.parametrize("factor, flagged", [(0.995, False), (1.005, True)])
def test_leg_speed_code_appears_exactly_above_the_hand_feed_limit(tmp_path, capsys, factor, flagged):
    v_max = 20.0
    feed = factor * 60.0 * v_max / DRHO_DZ
    case = _vertical(tmp_path, feed, f"leg_speed_mm_s = {v_max}")
    code, out, err = run(["run", case, "--out", tmp_path / "out", "--checks", "none", "--quiet"], capsys)
    rows = read_program(tmp_path / "out")
    want = ";".join(f"leg_speed:{j}" for j in range(1, 7))
    assert code == (1 if flagged else 0), err
    assert rows[0]["reasons"] == ""
    assert rows[2]["reasons"] == (want if flagged else "")


def _slot_lengths_by_hand(x):
    """Leg lengths for CL at CL0 + (x, 0, 0), tool vertical: the zero-pose legs translated (SPEC sec. 6)."""
    a = np.radians(PLATFORM_ANGLES)
    b = np.radians(BASE_ANGLES)
    dx = 200.0 * np.cos(a) - 300.0 * np.cos(b)
    dy = 200.0 * np.sin(a) - 300.0 * np.sin(b)
    return np.sqrt((dx + x) ** 2 + dy**2 + 577.861**2)


def test_slot_reversal_acceleration_is_the_hand_bound(tmp_path, capsys):
    """A straight slot along x, 0.5 mm steps at 6000 mm/min, reversing at x = 2: each leg's
    speed flips from v to -v, so the acceleration at the reversal step is 2 |v| / dt with
    dt = 0.5 mm / 100 mm/s; the limit is put between legs 4, 5 (|dx| 18.9 mm) and legs
    1, 2, 3, 6 (129-148 mm), so exactly those four are flagged, there and nowhere else."""
    xs = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 1.5, 1.0, 0.5, 0.0])
    dt = 0.5 / 100.0
    d = _slot_lengths_by_hand(xs[:, None])
    v_in = (d[4] - d[3]) / dt  # the move into the reversal step 4
    acc = 2.0 * np.abs(v_in) / dt
    assert acc[0] > acc[2] > acc[3] and acc[2] > 4 * acc[3]  # legs 1, 2 > legs 3, 6 >> legs 4, 5
    a_max = math.sqrt(acc[2] * acc[3])
    case = write_case(tmp_path, CL0 + xs[:, None] * [1, 0, 0], toolpath_extra="feed_mm_min = 6000",
                      tables=f"[machine.limits]\nleg_accel_mm_s2 = {a_max}\n")
    code, out, err = run(["run", case, "--out", tmp_path / "out", "--checks", "none", "--quiet"], capsys)
    assert code == 1, err
    rows = read_program(tmp_path / "out")
    reasons = [r["reasons"] for r in rows]
    assert reasons[4] == "leg_accel:1;leg_accel:2;leg_accel:3;leg_accel:6"
    assert all(r == "" for k, r in enumerate(reasons) if k != 4), reasons
    # the feed limit on the two moves around the reversal: lambda = sqrt(a_max / acc_worst)
    hand = 6000.0 * math.sqrt(a_max / acc.max())
    assert float(rows[4]["feed_limit_mm_min"]) == pytest.approx(hand, rel=1e-6)
    assert float(rows[5]["feed_limit_mm_min"]) == pytest.approx(hand, rel=1e-6)
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["dynamics"]["worst"]["leg_accel_mm_s2"]["step"] == 4
    assert s["dynamics"]["worst"]["leg_accel_mm_s2"]["value"] == pytest.approx(acc.max(), rel=1e-6)


def test_table_jump_during_a_short_feed_move_is_flagged_by_hand_speed():
    """The issue's example: the table jumps 393 mm in x between two steps 0.57 mm apart on
    the part; at 1000 mm/min the move takes 0.0342 s, so the table moves at 11,491 mm/s."""
    cl = np.array([[0.0, 0.0, 0.0], [0.57, 0.0, 0.0]])
    off = np.array([[0.0, 0.0, 0.0], [393.0, 0.0, 0.0]])
    L = np.full((2, 6), 600.0)
    dyn = evaluate_dynamics(cl, L, off, np.array([np.nan, 1000.0]), None, Limits(table_speed_mm_s=100.0))
    dt = 0.57 / (1000.0 / 60.0)
    assert dyn.dt[1] == pytest.approx(dt)
    assert dyn.table_speed[1, 0] == pytest.approx(393.0 / dt)
    assert dyn.flags["table_speed:x"].tolist() == [False, True]
    assert not dyn.flags["table_speed:y"].any() and not dyn.flags["table_speed:z"].any()
    assert dyn.feed_limit[1] == pytest.approx(1000.0 * 100.0 / (393.0 / dt))


def test_rapid_moves_run_at_the_limits_or_at_the_rapid_feed():
    cl = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    off = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 30.0, 0.0]])  # the last move: the table alone
    L = np.array([[600.0] * 6, [600.0, 601.0, 602.0, 603.0, 604.0, 605.0], [605.0] * 6])
    rapid = np.array([False, True, True])
    lim = Limits(leg_speed_mm_s=10.0, table_speed_mm_s=5.0)
    dyn = evaluate_dynamics(cl, L, off, np.full(3, np.nan), rapid, lim)
    assert dyn.dt[1] == pytest.approx(5.0 / 10.0)  # leg 6 moves 5 mm at 10 mm/s
    assert dyn.dt[2] == pytest.approx(max(5.0 / 10.0, 30.0 / 5.0))  # legs 0..5 mm, table 30 mm at 5 mm/s
    assert not any(f.any() for k, f in dyn.flags.items() if "speed" in k)
    dyn = evaluate_dynamics(cl, L, off, np.full(3, np.nan), rapid, Limits(rapid_mm_min=600.0))
    assert dyn.dt[1] == pytest.approx(10.0 / 10.0)  # 10 mm at 10 mm/s
    assert dyn.dt[2] == pytest.approx(30.0 / 10.0)  # no tool motion on the part: the table's 30 mm at the feed


def test_a_reorientation_without_tool_motion_takes_no_time_and_is_flagged():
    cl = np.zeros((2, 3))
    L = np.array([[600.0] * 6, [600.0, 600.0, 601.0, 600.0, 600.0, 600.0]])
    dyn = evaluate_dynamics(cl, L, np.zeros((2, 3)), np.array([np.nan, 1000.0]), None, Limits(leg_speed_mm_s=10.0))
    assert dyn.dt[1] == 0.0 and dyn.feed_limit[1] == 0.0
    assert [k for k, f in dyn.flags.items() if f.any()] == ["leg_speed:3"]


def test_mean_to_peak_bound_holds_on_densely_sampled_pose_moves():
    """Brute force: the instantaneous leg speed along a pose-interpolated move (CL linear,
    rotation by slerp), differentiated on 4,001 samples, never leaves the stated bound
    around the move's mean speed (the bound is in mm per unit of the move parameter here: dt = 1)."""
    m = paper_machine()
    rng = np.random.default_rng(14)
    rho = np.linalg.norm(m.platform_joints + [0.0, 0.0, m.ell], axis=1)
    s = np.linspace(0.0, 1.0, 4001)
    worst = 0.0
    for _ in range(20):
        c0 = m.cl0 + rng.uniform(-40, 40, 3)
        c1 = c0 + rng.normal(size=3) * rng.uniform(0.1, 20.0)
        t0 = np.array([*rng.uniform(-0.3, 0.3, 2), 1.0])
        t1 = t0 + np.array([*rng.uniform(-0.2, 0.2, 2), 0.0])
        t0, t1 = t0 / np.linalg.norm(t0), t1 / np.linalg.norm(t1)
        P = inverse_kinematics(m, np.stack([c0, c1]), np.stack([t0, t1]), DEFAULT_TOLERANCES)
        R = slerp(np.repeat(P.platform2machine[:1], len(s), 0), np.repeat(P.platform2machine[1:], len(s), 0), s)
        cl = (1 - s)[:, None] * c0 + s[:, None] * c1
        A = cl[:, None, :] + (m.platform_joints + [0.0, 0.0, m.ell]) @ np.swapaxes(R, 1, 2)
        d = np.linalg.norm(A - m.base_joints, axis=-1)
        ds = np.gradient(d, s, axis=0)
        mean = d[-1] - d[0]
        R01 = P.platform2machine[0].T @ P.platform2machine[1]
        theta = np.arccos(np.clip((np.trace(R01) - 1) / 2, -1, 1))
        bound = mean_speed_deviation(np.array([np.linalg.norm(c1 - c0)]), np.array([theta]), rho, d[:1], d[-1:], np.array([1.0]))[0]
        dev = np.abs(ds - mean).max(axis=0)
        assert np.all(dev <= bound * (1 + 1e-6) + 1e-6), (dev, bound)
        worst = max(worst, float((dev / bound).max()))
    assert worst > 0.05  # the bound is not vacuous


@pytest.mark.parametrize("tables, extra, key", [
    ("", "feed_mm_min = -5", "toolpath.feed_mm_min"),
    ("", 'feed_mm_min = "fast"', "toolpath.feed_mm_min"),
    ("", "feed_mm_min = 1e-300", "toolpath.feed_mm_min"),
    ("[machine.limits]\nrapid_mm_min = 1e300", "feed_mm_min = 100", "machine.limits.rapid_mm_min"),
    ("[machine.limits]\nleg_speed_mm_s = 0", "feed_mm_min = 100", "machine.limits.leg_speed_mm_s"),
    ("[machine.limits]\ntable_accel_mm_s2 = [1]", "feed_mm_min = 100", "machine.limits.table_accel_mm_s2"),
    ("[machine.limits]\nleg_speed_mm_s = 10", "", "machine.limits"),
    ("[accuracy]\nleg_error_mm = -0.001", "", "accuracy.leg_error_mm"),
])
def test_bad_dynamics_input_is_exit_2_naming_file_and_key(tmp_path, capsys, tables, extra, key):
    case = _vertical_raw(tmp_path, extra, tables)
    out = tmp_path / "out"
    code, _, err = run(["run", case, "--out", out, "--checks", "none", "--quiet"], capsys)
    lines = [l for l in err.strip().splitlines() if l]
    assert code == 2 and len(lines) == 1, err
    assert str(case) in lines[0] and key in lines[0], lines[0]
    assert not out.exists()


def _vertical_raw(tmp_path, extra, tables):
    z = np.array([-0.25, 0.25])
    return write_case(tmp_path, CL0 + z[:, None] * [0, 0, 1], toolpath_extra=extra, tables=tables)


def test_a_table_move_is_part_of_the_motion_its_speed_counts(tmp_path, capsys):
    """A 40 deg tilt 0.57 mm after a vertical step: the planner moves the table (Table 2,
    case 2). The move still takes 0.57 mm / feed, and the table's and the legs' speeds over
    it, recomputed from program.csv's own offsets and lengths, decide the codes and the feed limit."""
    a = math.radians(40.0)
    case = write_case(tmp_path, [CL0, CL0 + [0.57, 0.0, 0.0]], [[0, 0, 1], [math.sin(a), 0, math.cos(a)]],
                      toolpath_extra="feed_mm_min = 1000",
                      tables="[machine.limits]\ntable_speed_mm_s = 100\nleg_speed_mm_s = 50\n")
    code, out, err = run(["run", case, "--out", tmp_path / "out", "--checks", "none", "--quiet"], capsys)
    assert code == 1, err
    r0, r1 = read_program(tmp_path / "out")
    dt = 0.57 / (1000.0 / 60.0)
    assert float(r1["time_s"]) == pytest.approx(dt, abs=1e-9)
    v_table = np.array([float(r1[c]) - float(r0[c]) for c in ("dx", "dy", "dz")]) / dt
    v_legs = np.array([float(r1[f"d{j}"]) - float(r0[f"d{j}"]) for j in range(1, 7)]) / dt
    assert np.abs(v_table).max() > 100.0  # the table did move, and fast
    want = [f"leg_speed:{j}" for j in range(1, 7) if abs(v_legs[j - 1]) > 50.0]
    want += [f"table_speed:{ax}" for ax, v in zip("xyz", v_table) if abs(v) > 100.0]
    assert r1["reasons"].split(";") == want
    lam = min(100.0 / np.abs(v_table).max(), 50.0 / np.abs(v_legs).max())
    assert float(r1["feed_limit_mm_min"]) == pytest.approx(1000.0 * lam, rel=1e-6)
    worst = json.loads((tmp_path / "out" / "summary.json").read_text())["dynamics"]["worst"]
    assert worst["table_speed_mm_s"] == {"value": pytest.approx(np.abs(v_table).max(), rel=1e-6), "step": 1,
                                         "axis": "xyz"[int(np.argmax(np.abs(v_table)))]}
    assert worst["leg_speed_mm_s"]["step"] == 1
    assert worst["leg_speed_mm_s"]["value"] == pytest.approx(np.abs(v_legs).max(), rel=1e-6)


def test_feeds_come_from_the_toolpath_then_the_default_and_a_missing_one_names_its_line(tmp_path):
    from psk_verify.errors import InputError
    from psk_verify.geometry.toolpath import Toolpath
    from psk_verify.io.case import load_case
    from psk_verify.verify import step_feeds

    case = load_case(_vertical_raw(tmp_path, "", ""))
    cl = np.zeros((4, 3)) + np.arange(4)[:, None] * [1.0, 0, 0]
    axis = np.tile([0.0, 0, 1], (4, 1))
    feeds = np.array([np.nan, 500.0, np.nan, 700.0])
    tp = Toolpath(cl, axis, np.zeros(4), source="prog.apt", feed_mm_min=feeds, source_line=np.array([3, 5, 8, 9]))
    with pytest.raises(InputError, match=r"prog\.apt: line 8: no feed for the move into step 2"):
        step_feeds(case, tp)
    from dataclasses import replace

    got = step_feeds(replace(case, feed_mm_min=100.0), tp)
    assert got[1:].tolist() == [500.0, 100.0, 700.0]
    rapid = np.array([False, False, True, False])
    tpr = Toolpath(cl, axis, np.zeros(4), source="prog.apt", feed_mm_min=feeds, rapid=rapid, source_line=np.array([3, 5, 8, 9]))
    with pytest.raises(InputError, match="line 8"):  # a rapid nothing times
        step_feeds(case, tpr)
    assert np.isnan(step_feeds(replace(case, limits=Limits(rapid_mm_min=5000.0)), tpr)[2])
    assert step_feeds(case, Toolpath(cl, axis, np.zeros(4))) is None  # no feed anywhere: no time


def test_legs_interpolation_speeds_are_exact(tmp_path, capsys):
    """Under ``interpolation = "legs"`` the legs move linearly between steps: the mean speed
    is the speed, so the reported mean-to-peak bound is 0."""
    case = _vertical(tmp_path, 1000.0, "leg_speed_mm_s = 20")
    case.write_text(case.read_text().replace('interpolation = "pose"', 'interpolation = "legs"', 1))
    code, out, err = run(["run", case, "--out", tmp_path / "out", "--checks", "none", "--quiet"], capsys)
    assert code == 0, err
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["interpolation"] == "legs" and s["dynamics"]["leg_speed_peak_above_mean_max_mm_s"] == 0.0


def _reference_dynamics(cl, L, off, F, rapid, lim):
    """The README's definitions, one move at a time in plain Python (a second implementation)."""
    n = len(cl)
    dt = [0.0] * n
    for k in range(1, n):
        dP = math.dist(cl[k], cl[k - 1])
        length = dP if dP > 0 else math.dist(off[k], off[k - 1])
        if rapid[k]:
            if lim.rapid_mm_min is not None:
                dt[k] = 60 * length / lim.rapid_mm_min
            else:
                need = [abs(L[k][j] - L[k - 1][j]) / lim.leg_speed_mm_s for j in range(6)]
                need += [abs(off[k][i] - off[k - 1][i]) / lim.table_speed_mm_s for i in range(3)]
                dt[k] = max(need)
        else:
            dt[k] = 60 * length / F[k]
    v = [[0.0] * 9 for _ in range(n)]
    for k in range(1, n):
        for c in range(9):
            delta = (L[k][c] - L[k - 1][c]) if c < 6 else (off[k][c - 6] - off[k - 1][c - 6])
            v[k][c] = 0.0 if delta == 0 else (delta / dt[k] if dt[k] > 0 else math.copysign(math.inf, delta))
    acc = [[0.0] * 9 for _ in range(n)]
    timed = [k for k in range(1, n) if dt[k] > 0]
    for a, b in zip(timed, timed[1:]):
        for c in range(9):
            acc[a][c] = (v[b][c] - v[a][c]) / ((dt[a] + dt[b]) / 2)
    lam = [math.inf] * n
    for k in range(1, n):
        lam[k] = min(lam[k], lim.leg_speed_mm_s / max(abs(x) for x in v[k][:6]) if any(v[k][:6]) else math.inf,
                     lim.table_speed_mm_s / max(abs(x) for x in v[k][6:]) if any(v[k][6:]) else math.inf)
    for a, b in zip(timed, timed[1:]):
        for lo, hi, amax in ((0, 6, lim.leg_accel_mm_s2), (6, 9, lim.table_accel_mm_s2)):
            w = max(abs(x) for x in acc[a][lo:hi])
            if w > 0:
                lam[a] = min(lam[a], math.sqrt(amax / w))
                lam[b] = min(lam[b], math.sqrt(amax / w))
    return np.array(dt), np.array(v), np.array(acc), np.array(lam)


def test_vectorized_dynamics_equals_a_move_by_move_reference():
    rng = np.random.default_rng(1414)
    n = 300
    cl = np.cumsum(rng.normal(size=(n, 3)) * 0.4, axis=0)
    cl[rng.random(n) < 0.05] = 0.0  # some far jumps
    dup = np.flatnonzero(rng.random(n) < 0.05)
    cl[dup[dup > 0]] = cl[dup[dup > 0] - 1]  # repeated points: moves that take no time (or only the table's)
    off = np.cumsum(np.where(rng.random((n, 3)) < 0.05, rng.integers(-30, 30, (n, 3)), 0), axis=0).astype(float)
    L = 600.0 + np.cumsum(rng.normal(size=(n, 6)) * 0.3, axis=0)
    L[dup[dup > 0]] = L[dup[dup > 0] - 1]
    F = rng.uniform(200.0, 3000.0, n)
    rapid = rng.random(n) < 0.1
    for lim in (Limits(20.0, 400.0, 15.0, 300.0), Limits(20.0, 400.0, 15.0, 300.0, rapid_mm_min=8000.0)):
        dyn = evaluate_dynamics(cl, L, off, F, rapid, lim)
        dt, v, acc, lam = _reference_dynamics(cl.tolist(), L.tolist(), off.tolist(), F.tolist(), rapid.tolist(), lim)
        np.testing.assert_allclose(dyn.dt, dt, rtol=1e-12, atol=0)
        np.testing.assert_allclose(np.concatenate([dyn.leg_speed, dyn.table_speed], axis=1), v, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(np.concatenate([dyn.leg_accel, dyn.table_accel], axis=1), acc, rtol=1e-9, atol=1e-9)
        eff = np.where(dt > 0, dyn.feed, np.nan)
        want = np.where(np.isfinite(lam), lam, np.nan) * eff
        got = np.where(dt > 0, dyn.feed_limit, np.nan)
        np.testing.assert_allclose(got[1:], want[1:], rtol=1e-9)
        for c, code in enumerate([f"leg_speed:{j}" for j in range(1, 7)] + [f"table_speed:{a}" for a in "xyz"]):
            lim_c = lim.leg_speed_mm_s if c < 6 else lim.table_speed_mm_s
            assert dyn.flags[code].tolist() == (np.abs(v[:, c]) > lim_c).tolist(), code
        for c, code in enumerate([f"leg_accel:{j}" for j in range(1, 7)] + [f"table_accel:{a}" for a in "xyz"]):
            lim_c = lim.leg_accel_mm_s2 if c < 6 else lim.table_accel_mm_s2
            assert dyn.flags[code].tolist() == (np.abs(acc[:, c]) > lim_c).tolist(), code
        assert dyn.flags["leg_speed:1"].any() and dyn.flags["table_accel:x"].any()  # the limits bind somewhere
