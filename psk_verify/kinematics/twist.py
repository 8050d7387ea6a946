"""The sixth degree of freedom: a twist per step about the tool axis (issue 15).

A ball-end tool is symmetric about its axis, so the platform may turn about ``t`` by
any angle ``tau`` without changing the cut: ``R = M(t) Rz(tau)`` (eqs 14-20 with the
twist, :func:`~psk_verify.kinematics.hexapod.platform_rotation`) keeps ``R e_z = t``
and ``CL`` (the platform origin is ``CL + ell t``), and moves only the platform joints
``A_j = CL + R (a_j + ell e_z)``, hence the legs, their cones and their distances.

``[machine.hexapod] twist = "optimize"`` chooses ``tau_i`` per step:

* each step's score is its **smallest normalised margin** :func:`normalised_margin`:
  ``min_j`` of stroke margin / half the stroke range, base and platform cone margin /
  the cone's half-angle, and capsule leg-leg clearance / leg diameter (each 1 at the
  most comfortable value a constraint can have, 0 on its limit, negative outside);
* the twist may change by at most ``twist_rate_deg`` from one step to the next and
  stays in ``twist_range_deg``;
* over the program, the choice maximises first the number of feasible steps
  (Sigma-lambda, :meth:`LegConstraints.hexapod_ok`), then the sum of the steps'
  scores clipped to [-1, 1], then (a tie-break far below both) the smaller ``|tau|``:
  :func:`twist_score` is that objective per step, additive over steps;
* dynamic programming over the grid ``lo, lo + g, ..., hi`` (``twist_grid_deg``):
  ``V_i(k) = s_i(k) + max_{|k - k'| g <= rate} V_{i-1}(k')``, exact on the grid
  (tested against every sequence of a coarse grid on a few steps); then
  :func:`_refine` improves each step's twist inside ``+-g/2`` of its grid value,
  within the rate limit to its neighbours, odd and even steps in turn, accepting a
  change only when the step's score grows (so the total never decreases).

The table offsets are held fixed while the twist is chosen (the pipeline plans them
first, chooses the twist at them, then plans again with the twist; ``verify.py``).
The scene's clearance is not part of the score (not done).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .constraints import LegConstraints
from .hexapod import Machine
from .program import evaluate_program
from ..tolerances import Tolerances

__all__ = ["TwistSpec", "TwistChoice", "normalised_margin", "twist_score", "evaluate_twists", "optimise_twist",
           "TWIST_MODES", "DEFAULT_TWIST_GRID_DEG"]

TWIST_MODES = ("fixed", "optimize")
"""``[machine.hexapod] twist``: ``"fixed"`` (``twist_deg``, the default) or ``"optimize"``."""
DEFAULT_TWIST_GRID_DEG = 1.0
"""``twist_grid_deg`` when absent: the dynamic programme's grid step."""
TIE_BREAK = 1e-9
"""Weight of ``|tau|`` (rad) in the score: decides only between twists whose scores are
otherwise equal (e.g. a symmetric machine), preferring the smaller turn."""
_BLOCK_POSES = 1 << 16


@dataclass(frozen=True)
class TwistSpec:
    """The twist optimiser's settings (radians): range ``[lo, hi]``, rate per step, grid."""

    lo: float
    hi: float
    rate: float
    grid: float
    refine: bool = True

    def grid_values(self) -> np.ndarray:
        k = int(math.floor((self.hi - self.lo) / self.grid + 1e-9))
        g = self.lo + self.grid * np.arange(k + 1)
        if self.hi - g[-1] > 1e-12:
            g = np.append(g, self.hi)
        return g


@dataclass(frozen=True)
class TwistChoice:
    """The twist per step and what it bought: ``twist`` (N,) rad, ``margin`` (N,) the
    smallest normalised margin there, ``feasible`` (N,) Sigma-lambda there; at zero
    twist for comparison ``margin_zero``, ``feasible_zero``; ``evaluations`` poses."""

    twist: np.ndarray
    margin: np.ndarray
    feasible: np.ndarray
    margin_zero: np.ndarray
    feasible_zero: np.ndarray
    evaluations: int


def normalised_margin(machine: Machine, legs: LegConstraints) -> np.ndarray:
    """The smallest normalised margin per pose (N,): strokes / half the stroke range,
    cones / their half-angles, capsule leg-leg clearance / leg diameter (module
    docstring); NaN-free inputs give NaN-free outputs."""
    half = 0.5 * (machine.stroke[1] - machine.stroke[0])
    parts = [legs.stroke_margin.min(axis=1) / half,
             legs.base_cone_margin.min(axis=1) / machine.base_cone,
             legs.platform_cone_margin.min(axis=1) / machine.platform_cone,
             legs.capsule_clearance.min(axis=1) / machine.leg_diameter]
    return np.minimum.reduce(parts)


def twist_score(margin: np.ndarray, feasible: np.ndarray, twist: np.ndarray, steps: int) -> np.ndarray:
    """The additive objective per step (module docstring): ``clip(margin, -1, 1)``, minus
    ``3 steps`` when infeasible (so one more feasible step outweighs any change of the
    clipped sum, at most 2 per step), minus :data:`TIE_BREAK` ``|tau|``."""
    m = np.clip(np.nan_to_num(margin, nan=-1.0), -1.0, 1.0)
    return m - 3.0 * max(int(steps), 1) * (~np.asarray(feasible, bool)) - TIE_BREAK * np.abs(twist)


def evaluate_twists(machine: Machine, cl: np.ndarray, axis: np.ndarray, twists: np.ndarray, tol: Tolerances):
    """Margin and feasibility of every step at every twist: ``twists`` (K,) for all steps,
    or (N, K) per step; returns (margin (N, K), feasible (N, K))."""
    cl = np.asarray(cl, float)
    n = len(cl)
    tw = np.broadcast_to(np.asarray(twists, float), (n, np.shape(twists)[-1]))
    k = tw.shape[1]
    margin = np.empty((n, k))
    feas = np.empty((n, k), bool)
    rows = max(1, _BLOCK_POSES // max(k, 1))
    for a in range(0, n, rows):
        b = min(n, a + rows)
        m = b - a
        kin = evaluate_program(machine, np.repeat(cl[a:b], k, axis=0), np.repeat(axis[a:b], k, axis=0), tol,
                               conditioning=False, twist=tw[a:b].reshape(-1))
        margin[a:b] = normalised_margin(machine, kin.legs).reshape(m, k)
        feas[a:b] = (kin.legs.hexapod_ok() & kin.poses.reachable).reshape(m, k)
    return margin, feas


def optimise_twist(machine: Machine, cl: np.ndarray, axis: np.ndarray, spec: TwistSpec, tol: Tolerances) -> TwistChoice:
    """The twist per step (module docstring): DP over ``spec``'s grid, then refined.

    ``cl`` (N, 3) CL in H0 with the table offsets, ``axis`` (N, 3) unit tool axes.
    """
    cl = np.asarray(cl, float).reshape(-1, 3)
    axis = np.asarray(axis, float).reshape(-1, 3)
    n = len(cl)
    grid = spec.grid_values()
    margin, feas = evaluate_twists(machine, cl, axis, grid, tol)
    score = twist_score(margin, feas, grid[None, :], n)
    k_best = _dp(score, grid, spec.rate)
    tw = grid[k_best]
    m = margin[np.arange(n), k_best]
    f = feas[np.arange(n), k_best]
    evaluations = n * len(grid)
    if spec.refine and n:
        tw, m, f, e = _refine(machine, cl, axis, spec, tol, tw, m, f)
        evaluations += e
    m0, f0 = evaluate_twists(machine, cl, axis, np.zeros(1), tol)
    return TwistChoice(tw, m, f, m0[:, 0], f0[:, 0], evaluations + n)


def _dp(score: np.ndarray, grid: np.ndarray, rate: float) -> np.ndarray:
    """Grid indices (N,) maximising ``sum_i score[i, k_i]`` subject to
    ``|grid[k_i] - grid[k_(i-1)]| <= rate`` (exact; ties: the first maximum, i.e. the
    lower index, after the score's own tie-break)."""
    n, K = score.shape
    if n == 0:
        return np.zeros(0, int)
    allowed = np.abs(grid[:, None] - grid[None, :]) <= rate + 1e-12  # (k, k') transitions
    back = np.zeros((n, K), np.int64)
    V = score[0].copy()
    neg = np.full((K, K), -np.inf)
    for i in range(1, n):
        cand = np.where(allowed, V[None, :], neg)  # cand[k, k'] = V(k') where k' -> k is allowed
        b = np.argmax(cand, axis=1)
        back[i] = b
        V = score[i] + cand[np.arange(K), b]
    out = np.empty(n, np.int64)
    out[-1] = int(np.argmax(V))
    for i in range(n - 1, 0, -1):
        out[i - 1] = back[i, out[i]]
    return out


def _refine(machine, cl, axis, spec: TwistSpec, tol, tw, m, f, rounds: int = 3, points: int = 6):
    """Each step's twist improved inside ``+-grid/2`` of its value (halved each round),
    within the range and the rate limit to both neighbours; even steps, then odd ones,
    so that a step's neighbours are fixed while it moves. A change is kept only where
    the step's score grows."""
    n = len(tw)
    tw, m, f = tw.copy(), m.copy(), f.copy()
    evaluations = 0
    half = 0.5 * spec.grid
    for _ in range(rounds):
        for parity in (0, 1):
            idx = np.arange(parity, n, 2)
            if not len(idx):
                continue
            lo = np.maximum(tw[idx] - half, spec.lo)
            hi = np.minimum(tw[idx] + half, spec.hi)
            prev = idx - 1
            nxt = idx + 1
            has_p, has_n = prev >= 0, nxt < n
            lo = np.where(has_p, np.maximum(lo, tw[np.maximum(prev, 0)] - spec.rate), lo)
            hi = np.where(has_p, np.minimum(hi, tw[np.maximum(prev, 0)] + spec.rate), hi)
            lo = np.where(has_n, np.maximum(lo, tw[np.minimum(nxt, n - 1)] - spec.rate), lo)
            hi = np.where(has_n, np.minimum(hi, tw[np.minimum(nxt, n - 1)] + spec.rate), hi)
            lo, hi = np.minimum(lo, tw[idx]), np.maximum(hi, tw[idx])  # the current value always allowed
            cand = lo[:, None] + (hi - lo)[:, None] * np.linspace(0.0, 1.0, points)[None, :]
            cm, cf = evaluate_twists(machine, cl[idx], axis[idx], cand, tol)
            evaluations += cand.size
            cs = twist_score(cm, cf, cand, n)
            cur = twist_score(m[idx], f[idx], tw[idx], n)
            b = np.argmax(cs, axis=1)
            better = cs[np.arange(len(idx)), b] > cur
            sel = idx[better]
            tw[sel] = cand[better, b[better]]
            m[sel] = cm[better, b[better]]
            f[sel] = cf[better, b[better]]
        half *= 0.5
    return tw, m, f, evaluations
