"""The first program.csv writer, a Python loop per row and field, kept as the reference.

``report/program_csv.py`` writes by column in chunks (for 10^6 steps); this is the
straightforward version it replaced, which the tests compare byte for byte.
"""
from __future__ import annotations

import math

import numpy as np

from psk_verify.kinematics.constraints import LEG_PAIRS
from psk_verify.report.program_csv import EXTRA_COLUMNS, fixed_decimals, program_header
from psk_verify.verify import LENGTH_DECIMALS


def reference_program_csv(result, stream) -> None:
    """The first writer, a Python loop per field (kept as the reference)."""
    n = result.steps
    cols = program_header(result)
    stream.write(",".join(cols) + "\n")
    lc = result.legs
    reach = result.poses.reachable
    ok = result.ok
    cap_min = lc.capsule_clearance.min(axis=1)
    # the first pair within 1e-9 mm of the smallest (ties by symmetry are not split by rounding)
    cap_arg = [next(k for k, v in enumerate(row) if v <= min(row) + 1e-9) for row in lc.capsule_clearance.tolist()]
    pair_names = [f"{j + 1}-{k + 1}" for j, k in LEG_PAIRS]
    stroke_min = lc.stroke_margin.min(axis=1)
    bmax = np.degrees(lc.base_angle.max(axis=1))
    pmax = np.degrees(lc.platform_angle.max(axis=1))
    eq = lc.eq34_signed
    eq_ok = lc.eq34_ok.all(axis=1)
    cl, t, off, L = result.cl_machine, result.axis, result.plan.offsets, result.program_lengths
    twist = math.degrees(result.case.machine.twist)
    scene = result.scene
    flags = result.reasons.flags
    codes = result.reasons.codes
    buf = []
    for i in range(n):
        r = bool(reach[i])
        row = [str(i)]
        row += [fixed_decimals(v, 9) for v in cl[i]]
        row += [fixed_decimals(v, 12) for v in t[i]]
        row += [fixed_decimals(v, 9) for v in off[i]]
        row += [fixed_decimals(v, LENGTH_DECIMALS) for v in L[i]] if r else [""] * 6
        row.append("1" if ok[i] else "0")
        row.append(";".join(codes[c] for c in np.flatnonzero(flags[i])))
        row.append(str(int(result.plan.case[i])))
        if r:
            row += [
                fixed_decimals(stroke_min[i], 6),
                fixed_decimals(bmax[i], 6),
                fixed_decimals(pmax[i], 6),
                fixed_decimals(cap_min[i], 6),
                pair_names[cap_arg[i]],
                fixed_decimals(eq[i, 0], 6),
                fixed_decimals(eq[i, 1], 6),
                fixed_decimals(eq[i, 2], 6),
                "1" if eq_ok[i] else "0",
                fixed_decimals(result.rcond[i], 9),
                fixed_decimals(result.fk_position_error[i], 12),
            ]
        else:
            row += [""] * len(EXTRA_COLUMNS[1:])
        if result.case.machine.twist != 0.0:
            row.append(fixed_decimals(twist, 6))
        if scene is not None:
            row += [fixed_decimals(float(scene.min_clearance[i]), 6), str(scene.min_pair[i])]
            row += [fixed_decimals(float(scene.leg_leg[i, LEG_PAIRS.index(p)]), 6) for p in ((0, 1), (2, 3), (4, 5))]
        if getattr(result.plan, "clear_tries", None) is not None:  # issue 15: the collision-aware planner's count
            row.append(str(int(result.plan.clear_tries[i])))
        if getattr(result.toolpath, "source_line", None) is not None:  # issue 13: the file's line
            row.append(str(int(result.toolpath.source_line[i])))
        buf.append(",".join(row))
        if len(buf) >= 4096:
            stream.write("\n".join(buf) + "\n")
            buf.clear()
    if buf:
        stream.write("\n".join(buf) + "\n")
