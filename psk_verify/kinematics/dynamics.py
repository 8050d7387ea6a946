"""Time and dynamics of a program (issue 14): move times from the feed, leg and table
speeds and accelerations against the machine's limits, and the largest feed each move allows.

The program is discrete (one pose per step), so every quantity here is defined from
the steps alone; the definitions are the contract (README "Time, dynamics and
accuracy", docs/decisions.md):

**Move time.** The move into step k (k >= 1; step 0 has none) runs at the feed
``F_k`` (mm/min), the tool's speed *relative to the workpiece*: its length is the CL
displacement in the workpiece frame P, ``|CL_P[k] - CL_P[k-1]|``. A move whose tool
does not move relative to the part takes its length from the table instead,
``|offset[k] - offset[k-1]|`` (LinuxCNC's rule: the feed applies to X Y Z, else to
U V W). ``dt_k = 60 length / F_k`` s. A move of zero length that still moves a leg
(a pure reorientation) takes no time at a feed: its speed is infinite and it is
flagged. The table's own motion never shortens or lengthens a cutting move: a
393 mm table jump during a 0.57 mm feed move takes 0.57 mm / F and is flagged by its
speed. A *rapid* move (``Toolpath.rapid``) runs at ``Limits.rapid_mm_min`` over the
same length when set; otherwise at the speed limits, ``dt_k = max(|dd_j| / v_leg,
|doffset_i| / v_table)`` over the limits that are set (so a rapid never exceeds a
speed limit); with neither, at its feed.

**Speed.** Of leg j on move k: ``v_kj = (d_j[k] - d_j[k-1]) / dt_k`` (the leg
lengths as written), the table axis i likewise from the offsets: the time-mean of
the speed over the move at a constant feed. Under ``"legs"`` interpolation (legs and
table linear) it is the exact speed. Under ``"pose"`` interpolation (CL straight,
rotation by slerp at a constant rate) the leg length is not linear in time; its
instantaneous speed differs from the mean by at most :func:`mean_speed_deviation`'s
bound ``M / (2 dt)``, ``M = (|dCL| + theta rho_j)^2 / d_lo + theta^2 rho_j``
(``theta`` the move's rotation angle, ``rho_j = |a_j + ell e_z|``, ``d_lo =
min(d_j[k-1], d_j[k]) - (|dCL| + theta rho_j) / 2``): since ``d'' <= |A'|^2/d +
|A''|`` and ``|d'(s) - (d(1) - d(0))| <= max|d''| / 2`` on [0, 1]. The checks use
the mean; summary.json reports the largest bound, so a reader knows how far a peak
can lie above what was checked (second order in the step: 1e-4 relative at 0.5 mm).

**Acceleration.** At step k, between two consecutive timed moves a = k and b (the
next move with ``dt > 0``): ``acc = (v_b - v_a) / ((dt_a + dt_b) / 2)``, the slope of
the piecewise-linear speed through the moves' mid-times (a central difference). A
bound, derived: a continuous speed whose mean over move a is ``v_a`` takes that value
at some instant of move a (mean value theorem), likewise for b, and those instants
are at most ``dt_a + dt_b`` apart, so *every* motion with these move times reaches at
least ``|acc| / 2`` somewhere; the estimate is twice that lower bound. A reversal
(speed ``v`` to ``-v`` over two moves of length L at feed F) gives ``2 v / (L / F)``.
The start and the end of the program (from and to rest) are not judged; a move of
zero time is judged by its speed only.

**Feed limit.** ``feed_limit_k = lambda_k F_k``: the largest uniform feed override of
the move into step k that keeps it within the limits that are set -- speed scales
with lambda, acceleration with lambda^2, so ``lambda_k = min(v_max / |v_k|,
sqrt(a_max / |acc|))`` over its own speeds and the accelerations at both of its
ends. ``feed_limit >= F`` exactly when no limit is exceeded on or around that move.

Numpy only; takes numbers and the :class:`Limits` record, never a TOML section.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from ..geometry.rotations import rotation_angle
from ..reasons import leg_accel, leg_speed, table_accel, table_speed

__all__ = ["Limits", "Dynamics", "programmed_feeds", "evaluate_dynamics", "mean_speed_deviation", "pose_speed_deviation", "LIMIT_KEYS"]

LIMIT_KEYS = ("leg_speed_mm_s", "leg_accel_mm_s2", "table_speed_mm_s", "table_accel_mm_s2")
"""The ``[machine.limits]`` keys checked (each optional; absent = unchecked)."""


@dataclass(frozen=True)
class Limits:
    """The machine's speed and acceleration limits (``[machine.limits]``); ``None`` = not checked.

    One value for all six legs and one for each table axis (mm/s, mm/s^2).
    ``rapid_mm_min`` is the tool's speed relative to the part on a rapid move (mm/min);
    ``None``: rapids run at the speed limits.
    """

    leg_speed_mm_s: float | None = None
    leg_accel_mm_s2: float | None = None
    table_speed_mm_s: float | None = None
    table_accel_mm_s2: float | None = None
    rapid_mm_min: float | None = None

    @property
    def checked(self) -> tuple[str, ...]:
        return tuple(k for k in LIMIT_KEYS if getattr(self, k) is not None)

    @property
    def unchecked(self) -> tuple[str, ...]:
        return tuple(k for k in LIMIT_KEYS if getattr(self, k) is None)

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass(frozen=True)
class Dynamics:
    """The time and dynamics of one program; arrays have one row per step (the move
    into the step; row 0 has no move: zeros, NaN where undefined)."""

    feed: np.ndarray  # (N,) mm/min the move runs at (a rapid's effective feed); NaN at step 0
    dt: np.ndarray  # (N,) s, the move's time (0 at step 0)
    time: np.ndarray  # (N,) s, cumulative
    leg_speed: np.ndarray  # (N, 6) mm/s, mean over the move; NaN where a length is missing
    table_speed: np.ndarray  # (N, 3) mm/s
    leg_accel: np.ndarray  # (N, 6) mm/s^2 at the step (between the move into it and the next timed one); 0 where none
    table_accel: np.ndarray  # (N, 3) mm/s^2
    feed_limit: np.ndarray  # (N,) mm/min; NaN at step 0 or when no limit is set
    speed_deviation: np.ndarray  # (N, 6) mm/s, bound of |peak - mean| leg speed on the move (0: exact)
    limits: Limits
    flags: dict  # code -> (N,) bool, every leg_speed:<j>, leg_accel:<j>, table_speed:<a>, table_accel:<a> of a checked limit

    @property
    def cycle_time_s(self) -> float:
        return float(self.time[-1]) if len(self.time) else 0.0


def programmed_feeds(toolpath_feed: np.ndarray | None, default_mm_min: float | None, n: int) -> np.ndarray:
    """(N,) the programmed feed of the move into each step (mm/min): the toolpath's own
    (``Toolpath.feed_mm_min``), else ``default_mm_min`` (``[toolpath] feed_mm_min``);
    NaN where neither gives one (and where a feed is not positive: no time). The one
    rule the pipeline's time and the LinuxCNC export's ``F`` words share."""
    out = np.full(n, np.nan) if toolpath_feed is None else np.array(toolpath_feed, float).reshape(n)
    if default_mm_min is not None:
        out = np.where(np.isfinite(out), out, float(default_mm_min))
    return np.where(np.isfinite(out) & (out > 0), out, np.nan)


def _rate(delta: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """delta / dt, with 0/0 = 0 and x/0 = +-inf (a move that takes no time)."""
    dtb = dt.reshape(dt.shape + (1,) * (delta.ndim - dt.ndim))
    with np.errstate(divide="ignore", invalid="ignore"):
        v = delta / dtb
    return np.where((dtb == 0) & (delta == 0), 0.0, v)


def mean_speed_deviation(dcl: np.ndarray, theta: np.ndarray, rho: np.ndarray, d0: np.ndarray, d1: np.ndarray,
                         dt: np.ndarray) -> np.ndarray:
    """Bound of |instantaneous - mean| leg speed on a pose-interpolated move (mm/s), (k, 6).

    ``dcl`` (k,) |CL displacement| in H0 (mm), ``theta`` (k,) rotation angle of the move
    (rad), ``rho`` (6,) ``|a_j + ell e_z|`` (mm), ``d0``, ``d1`` (k, 6) leg lengths at
    the ends, ``dt`` (k,) s. ``inf`` where the move is too large for the bound (its
    lower leg-length bound is not positive) or takes no time while moving.
    """
    reach = dcl[:, None] + theta[:, None] * rho[None, :]
    d_lo = np.minimum(d0, d1) - reach / 2.0
    with np.errstate(divide="ignore", invalid="ignore"):
        M = reach**2 / d_lo + theta[:, None] ** 2 * rho[None, :]
        out = M / (2.0 * dt[:, None])
    out = np.where(d_lo > 0, out, np.inf)
    return np.where(M == 0, 0.0, out)


def pose_speed_deviation(machine, R: np.ndarray, cl_machine: np.ndarray, lengths: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """:func:`mean_speed_deviation` of every move of a program under ``"pose"`` interpolation, (N, 6), row 0 zeros.

    ``machine``: the :class:`~psk_verify.kinematics.hexapod.Machine` (its platform joints
    and ``ell`` give ``rho_j = |a_j + ell e_z|``); ``R`` (N, 3, 3) platform rotations,
    ``cl_machine`` (N, 3) CL in H0, ``lengths`` (N, 6), ``dt`` (N,) the move times."""
    n = len(dt)
    out = np.zeros((n, 6))
    if n < 2:
        return out
    rho = np.linalg.norm(machine.platform_joints + np.array([0.0, 0.0, machine.ell]), axis=1)
    theta = rotation_angle(np.einsum("kji,kjl->kil", R[:-1], R[1:]))  # angle of R_{k-1}^T R_k
    dcl = np.linalg.norm(cl_machine[1:] - cl_machine[:-1], axis=1)
    out[1:] = mean_speed_deviation(dcl, theta, rho, lengths[:-1], lengths[1:], dt[1:])
    return out


def _timed_pairs(dt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(a, b): consecutive moves with dt > 0, b the next timed move after a."""
    timed = np.flatnonzero(dt > 0)
    return timed[:-1], timed[1:]


def evaluate_dynamics(cl_workpiece: np.ndarray, lengths: np.ndarray, offsets: np.ndarray, feed: np.ndarray,
                      rapid: np.ndarray | None, limits: Limits, *, speed_deviation: np.ndarray | None = None) -> Dynamics:
    """Times, speeds, accelerations, feed limits and the reason flags of a program (see the module docstring).

    ``cl_workpiece`` (N, 3) CL in P, ``lengths`` (N, 6) leg lengths (NaN for a step
    without pose), ``offsets`` (N, 3) table offsets, ``feed`` (N,) mm/min (entry 0 and
    rapid entries may be NaN; every other must be finite and positive), ``rapid``
    (N,) bool or None. ``speed_deviation`` (N, 6): :func:`mean_speed_deviation` per move
    (None: 0, the ``"legs"`` interpolation's exact speeds).
    """
    cl = np.asarray(cl_workpiece, float)
    L = np.asarray(lengths, float)
    off = np.asarray(offsets, float)
    n = len(cl)
    F = np.asarray(feed, float).copy()
    rp = np.zeros(n, bool) if rapid is None else np.asarray(rapid, bool)
    dd = np.zeros((n, 6))
    doff = np.zeros((n, 3))
    length = np.zeros(n)
    if n > 1:
        dd[1:] = L[1:] - L[:-1]
        doff[1:] = off[1:] - off[:-1]
        dP = np.linalg.norm(cl[1:] - cl[:-1], axis=1)
        dO = np.linalg.norm(doff[1:], axis=1)
        length[1:] = np.where(dP > 0, dP, dO)
    moves = np.arange(n) >= 1
    cut = moves & ~rp
    if np.any(cut & ~(F > 0)):
        raise ValueError(f"no positive feed for the move into step {int(np.flatnonzero(cut & ~(F > 0))[0])}")
    dt = np.zeros(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        dt[cut] = 60.0 * length[cut] / F[cut]
    rmoves = moves & rp
    if rmoves.any():
        if limits.rapid_mm_min is not None:
            dt[rmoves] = 60.0 * length[rmoves] / limits.rapid_mm_min
        elif limits.leg_speed_mm_s is not None or limits.table_speed_mm_s is not None:
            t_need = np.zeros(n)
            if limits.leg_speed_mm_s is not None:
                t_need = np.maximum(t_need, np.nanmax(np.abs(dd), axis=1, initial=0.0) / limits.leg_speed_mm_s)
            if limits.table_speed_mm_s is not None:
                t_need = np.maximum(t_need, np.abs(doff).max(axis=1) / limits.table_speed_mm_s)
            dt[rmoves] = t_need[rmoves]
        else:
            if np.any(rmoves & ~(F > 0)):
                raise ValueError(f"no feed and no rapid speed for the rapid move into step {int(np.flatnonzero(rmoves & ~(F > 0))[0])}")
            dt[rmoves] = 60.0 * length[rmoves] / F[rmoves]
    with np.errstate(divide="ignore", invalid="ignore"):
        eff = np.where(dt > 0, 60.0 * length / dt, F)
    eff[0] = np.nan
    time = np.cumsum(dt)

    vl = _rate(dd, dt)
    vt = _rate(doff, dt)
    vl[0] = vt[0] = 0.0
    al = np.zeros((n, 6))
    at = np.zeros((n, 3))
    a, b = _timed_pairs(dt)
    if a.size:
        h = ((dt[a] + dt[b]) / 2.0)[:, None]
        al[a] = (vl[b] - vl[a]) / h
        at[a] = (vt[b] - vt[a]) / h
    dev = np.zeros((n, 6)) if speed_deviation is None else np.asarray(speed_deviation, float)

    # feed override each move allows: speed scales with lambda, acceleration with lambda^2
    lam = np.full(n, np.inf)
    any_limit = False
    flags: dict[str, np.ndarray] = {}
    checks = (("speed", limits.leg_speed_mm_s, vl, leg_speed), ("speed", limits.table_speed_mm_s, vt, table_speed),
              ("accel", limits.leg_accel_mm_s2, al, leg_accel), ("accel", limits.table_accel_mm_s2, at, table_accel))
    for kind, lim, values, code in checks:
        if lim is None:
            continue
        any_limit = True
        mag = np.abs(values)
        finite_or_inf = ~np.isnan(mag)  # a missing length (no pose) is not judged: the step is unreachable already
        over = finite_or_inf & (mag > lim)
        names = list(range(1, 7)) if values.shape[1] == 6 else list("xyz")
        for c, name in enumerate(names):
            flags[code(name)] = over[:, c]
        worst = np.nanmax(np.where(finite_or_inf, mag, 0.0), axis=1, initial=0.0)
        with np.errstate(divide="ignore"):
            if kind == "speed":
                lam = np.minimum(lam, np.where(worst > 0, lim / worst, np.inf))
            else:
                # the acceleration at step k involves move k (and the next timed move b)
                ratio = np.where(worst > 0, np.sqrt(lim / worst), np.inf)
                lam = np.minimum(lam, ratio)
                if a.size:
                    lam[b] = np.minimum(lam[b], ratio[a])
    feed_limit = np.where(np.isfinite(lam), lam * eff, np.nan) if any_limit else np.full(n, np.nan)
    feed_limit = np.where(moves & (dt == 0) & (lam == 0), 0.0, feed_limit)
    feed_limit[0] = np.nan
    return Dynamics(feed=eff, dt=dt, time=time, leg_speed=vl, table_speed=vt, leg_accel=al, table_accel=at,
                    feed_limit=feed_limit, speed_deviation=dev, limits=limits, flags=flags)
