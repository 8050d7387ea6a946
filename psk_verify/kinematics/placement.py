"""Suggested placement: where to put the workpiece so that the program can be reached.

When steps fail for reach (``stroke``, ``orientation``), moving frame P on the machine
(``[workpiece] origin``, the H0 position of P at zero table offset) is often the fix: the
program's tool axes stay, every CL moves by the same vector. :func:`suggest_origin`
searches that vector on a lattice of whole millimetres relative to the current origin:

1. coarse: ``coarse_mm`` (25 mm) over a box holding the current origin and the origin that
   puts the middle of the program's bounding box at CL0, widened by ``reach_mm`` (200 mm)
   (when that box would hold more than :data:`MAX_COARSE` origins, the two boxes of
   +-``reach_mm`` around those two origins only);
2. refine: ``5 mm`` within +-20 mm of the best coarse candidates, then ``1 mm`` within
   +-4 mm of the best of those;
3. the best few candidates are evaluated on every step by the pipeline's own kernel
   (:func:`~psk_verify.kinematics.program.evaluate_program`), and the best of them is
   returned with the exact count.

Candidates are ranked by the number of steps feasible with the table at zero offset
(Sigma-lambda: strokes, cones, leg-leg capsule; and zero offset strictly inside the
travel, Sigma-chi), then by the smallest constraint margin over the steps in mm
(:meth:`~psk_verify.kinematics.constraints.LegConstraints.min_margin_mm`: a placement
with room to spare beats one on the edge), then by the size of the move. Stages 1-2 judge
a sample of the steps (all of them up to ``sample`` steps; else evenly spaced ones plus the
steps at the extremes of x, y, z and tilt); stage 3 judges all.

What it may miss: a feasible placement between the coarse lattice's points whose
neighbourhood looks worse on the sample; it never claims more than stage 3 counted. Zero
table offset is what the planner starts from, so a placement feasible there needs no table
move; the table can only help further. Kinematics only: the collision scene and the cut
have not judged the suggested placement. Twist is not searched (the machine's twist is
kept).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..tolerances import Tolerances
from .constraints import leg_margins, leg_pair_distances_components
from .hexapod import Machine, platform_rotation
from .program import evaluate_program
from .table import Table

__all__ = ["Placement", "suggest_origin", "placement_scores", "sample_steps", "MAX_COARSE"]

MAX_COARSE = 40_000
"""Most origins of the coarse stage's box; beyond (the current origin far from the centred
one), only the two boxes of +-``reach_mm`` around them are searched."""


@dataclass(frozen=True)
class Placement:
    """The best origin found: ``origin`` (3,) H0 mm, ``shift`` = origin - current;
    ``feasible`` (N,) bool per step at zero table offset there (all steps, pipeline kernel);
    ``min_margin_mm`` the smallest margin over the steps there; ``current_feasible`` the
    same count at the current origin; ``candidates`` origins judged."""

    origin: np.ndarray
    shift: np.ndarray
    feasible: np.ndarray
    min_margin_mm: float
    current_feasible: int
    candidates: int

    @property
    def feasible_steps(self) -> int:
        return int(self.feasible.sum())


PLACEMENT_BLOCK = 16384
"""Steps evaluated at a time by :func:`suggest_origin` (a multiple of the kernel's block): its
memory is one block's records (~1.5 KB/step), not the whole program's: 45 MB instead of 188 MB
at 94,108 steps (docs/decisions.md, outmem)."""


def sample_steps(cl_p: np.ndarray, axis: np.ndarray, sample: int = 64) -> np.ndarray:
    """Step indices judged in the coarse stages: all up to ``sample``, else ``sample`` evenly
    spaced ones plus the extremes of x, y, z and of the tilt (sorted, unique)."""
    n = len(cl_p)
    if n <= sample:
        return np.arange(n)
    idx = list(np.linspace(0, n - 1, sample).round().astype(int))
    for a in range(3):
        idx += [int(np.argmin(cl_p[:, a])), int(np.argmax(cl_p[:, a]))]
    idx.append(int(np.argmin(axis[:, 2])))
    return np.unique(np.array(idx))


def placement_scores(machine: Machine, R: np.ndarray, cl_p: np.ndarray, origins: np.ndarray, zero_inside: bool):
    """For C origins and S steps (rotations R (S, 3, 3), CL in P (S, 3)): ``(count (C,),
    min_margin_mm (C,))`` with the table at zero offset. Loops over the steps, vectorised
    over the origins (one orientation per step, as the table search)."""
    C = len(origins)
    count = np.zeros(C, dtype=np.int64)
    worst = np.full(C, np.inf)
    for s in range(len(cl_p)):
        off = machine.platform_joints @ R[s].T + machine.ell * R[s][:, 2] - machine.base_joints  # (6, 3)
        c = cl_p[s] + origins  # (C, 3) CL in H0
        qx = c[:, 0:1] + off[:, 0]
        qy = c[:, 1:2] + off[:, 1]
        qz = c[:, 2:3] + off[:, 2]
        pm = machine.platform_mount_axes @ R[s].T
        k = leg_margins(machine, (qx, qy, qz), (pm[:, 0], pm[:, 1], pm[:, 2]))
        ok = (k.stroke >= 0).all(1) & (k.base_margin >= 0).all(1) & (k.platform_margin >= 0).all(1)
        m = np.minimum.reduce([k.stroke.min(1), (k.base_margin * k.d).min(1), (k.platform_margin * k.d).min(1)])
        live = np.flatnonzero(ok)  # the 15 pair distances cost more than the rest: only where the rest pass
        if live.size:
            seg = (leg_pair_distances_components(machine.base_joints, qx[live], qy[live], qz[live]) - machine.leg_diameter).min(1)
            ok[live] = seg > 0
            m[live] = np.minimum(m[live], seg)
        count += ok & zero_inside
        worst = np.minimum(worst, m)
    return count, worst


def _rank(count, worst, shift) -> np.ndarray:
    """Indices best first: more steps, then larger smallest margin, then smaller move."""
    return np.lexsort((np.linalg.norm(shift, axis=1), -np.round(worst, 6), -count))


def _box(center: np.ndarray, half: float, step: float) -> np.ndarray:
    g = np.arange(-half, half + 0.5 * step, step)
    return center + np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)


def suggest_origin(machine: Machine, table: Table, cl_p: np.ndarray, axis: np.ndarray, origin: np.ndarray,
                   tol: Tolerances, *, coarse_mm: float = 25.0, reach_mm: float = 200.0, sample: int = 40,
                   keep: int = 2) -> Placement | None:
    """The best workpiece origin for the steps ``cl_p`` (N, 3, in P) with axes ``axis`` (see the
    module docstring), or None when no step has a pose (every axis t = -t0)."""
    cl_p = np.asarray(cl_p, float).reshape(-1, 3)
    origin = np.asarray(origin, float)
    axis = np.asarray(axis, float).reshape(-1, 3)
    n = len(axis)
    blocks = [(a, min(a + PLACEMENT_BLOCK, n)) for a in range(0, n, PLACEMENT_BLOCK)]
    # the rotations a block at a time: only the sampled steps' are kept (not (N, 3, 3))
    reach = np.concatenate([platform_rotation(axis[a:b], machine.twist, tol=tol)[1] for a, b in blocks] or [np.zeros(0, bool)])
    if not reach.any() or not len(cl_p):
        return None
    zero_inside = bool(np.all((table.travel[:, 0] < 0) & (table.travel[:, 1] > 0)))
    ridx = np.flatnonzero(reach)
    sidx = ridx[sample_steps(cl_p[ridx], axis[ridx], sample)]
    R = np.concatenate([platform_rotation(axis[a:b], machine.twist, tol=tol)[0][sidx[(sidx >= a) & (sidx < b)] - a]
                        for a, b in blocks if np.any((sidx >= a) & (sidx < b))])
    cs = cl_p[sidx]
    mid = 0.5 * (cl_p[ridx].min(0) + cl_p[ridx].max(0))
    centred = origin + np.round((machine.cl0 - mid - origin) / coarse_mm) * coarse_mm
    n_hull = np.prod(np.floor((np.abs(centred - origin) + 2 * reach_mm) / coarse_mm) + 1)
    if np.all(np.isfinite(centred)) and n_hull <= MAX_COARSE:
        lo = np.minimum(origin, centred) - reach_mm
        hi = np.maximum(origin, centred) + reach_mm
        axes = [origin[a] + np.arange(np.floor((lo[a] - origin[a]) / coarse_mm), np.ceil((hi[a] - origin[a]) / coarse_mm) + 1) * coarse_mm
                for a in range(3)]
        cands = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    else:  # far apart: the two boxes only, never the space between (bounded work)
        cands = np.concatenate([_box(c, reach_mm, coarse_mm) for c in (origin, centred) if np.all(np.isfinite(c))])
    judged = len(cands)
    count, worst = placement_scores(machine, R, cs, cands, zero_inside)
    best = cands[_rank(count, worst, cands - origin)[:keep]]
    for half, step in ((20.0, 5.0), (4.0, 1.0)):
        cands = np.unique(np.concatenate([_box(b, half, step) for b in best]), axis=0)
        judged += len(cands)
        count, worst = placement_scores(machine, R, cs, cands, zero_inside)
        best = cands[_rank(count, worst, cands - origin)[:keep]]
    best = np.unique(np.concatenate([best, origin[None]]), axis=0)
    full = []
    for o in best:  # every step, a block at a time: the kernel's records are one block's, not N steps'
        ok = np.zeros(n, bool)
        mins = []
        for a, b in blocks:
            k = evaluate_program(machine, cl_p[a:b] + o, axis[a:b], tol, conditioning=False)
            ok[a:b] = k.poses.reachable & k.legs.hexapod_ok() & zero_inside
            mins.append(np.where(k.poses.reachable, k.legs.min_margin_mm(), np.inf).min())
        full.append((ok, float(np.min(mins))))  # NaN propagates as one min over all steps would
    count = np.array([f[0].sum() for f in full])
    worst = np.array([f[1] for f in full])
    i = int(_rank(count, worst, best - origin)[0])
    cur = int([f[0].sum() for o, f in zip(best, full) if np.array_equal(o, origin)][0])
    return Placement(best[i], best[i] - origin, full[i][0], worst[i], cur, judged + len(best))
