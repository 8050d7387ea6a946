"""The workspace map: how far the tool may tilt at a point, and which constraint stops it.

For a ball centre CL (H0) and an azimuth phi (from +x), the tool axis at tilt theta is

    t(theta, phi) = (sin theta cos phi, sin theta sin phi, cos theta),   twist 0

(SPEC sec. 4's minimal rotation from t0 = e_z; ``twist`` arguments default to 0 whatever
the machine's own twist, as the map is specified; the failure explanations pass the
machine's). The *largest feasible tilt* is the largest theta such
that every tilt from 0 to theta passes strokes (eq 22), both joint cones (eqs 23-32)
and the true leg-leg distance by the capsule model (eq 33): Sigma-lambda without the
table. Feasibility along a ray is not monotone in theta in general (a leg can leave its
cone and come back), so a bisection on "pass/fail" could land on a later boundary and
claim tilts that fail: :func:`max_tilt` *scans* theta from 0 at ``scan_step`` (default
0.25 deg), takes the first failing sample, and refines the bracket between it and the
last passing sample by bisection down to ``refine`` (default 0.001 deg). The value
returned is the passing end of that bracket.

What is checked, exactly: every scan sample from 0 up to the bracket, and the bracket's
ends. A failing window narrower than ``scan_step`` that lies wholly between two passing
samples is not seen (then the value is too large); nothing else is assumed. The tests
compare it with a dense scan (0.01 deg) of the reference constraint evaluation
(:func:`psk_verify.kinematics.constraints.evaluate_legs`).

:func:`max_tilt_with_table` asks the same with the table's help: a tilt passes when some
offset on the table's lattice strictly inside its travel (eq 35) makes the pose feasible,
decided by the planner's exact search
(:func:`psk_verify.kinematics.table.nearest_feasible_offset`, whose "none" is a proof);
each tilt may use its own offset. Scan then refine, as above.

Angles are radians here; the CLI and workspace.csv use degrees.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..reasons import BASE_CONE_CODES, LEG_LEG_CODES, PLATFORM_CONE_CODES, STROKE_CODES
from ..tolerances import Tolerances
from .constraints import leg_margins, leg_pair_distances_components
from .hexapod import Machine, platform_rotation
from .table import Table, nearest_feasible_offset

__all__ = ["SCAN_STEP", "REFINE", "SCAN_MAX", "BINDING_CODES", "TiltLimits", "tilt_axes", "pose_check",
           "max_tilt", "max_tilt_with_table", "footprint_grid", "WorkspaceMap", "workspace_map"]

SCAN_STEP = math.radians(0.25)
"""Default scan step of theta (rad): the map's stated resolution."""
REFINE = math.radians(0.001)
"""Default width of the refined bracket (rad)."""
SCAN_MAX = math.radians(90.0)
"""Default largest tilt scanned (rad): a ray feasible up to here reports it, with no binding code."""

BINDING_CODES = STROKE_CODES + BASE_CONE_CODES + PLATFORM_CONE_CODES + LEG_LEG_CODES
"""The codes :func:`pose_check` can name, in this order (reasons.py's builders)."""


@dataclass(frozen=True)
class TiltLimits:
    """Largest feasible tilt per ray (K,), rad; NaN where even theta = 0 fails.

    ``binding``: the code that fails at the bracket's failing end (at theta = 0 when the
    vertical fails), ``""`` where nothing failed up to ``scan_max``. ``searches`` and
    ``truncated``: table searches run, and how many hit their cell cap (counted as
    infeasible without proof; 0 for :func:`max_tilt`)."""

    max_tilt: np.ndarray
    binding: tuple[str, ...]
    scan_step: float
    refine: float
    scan_max: float
    searches: int = 0
    truncated: int = 0


def tilt_axes(theta, phi) -> np.ndarray:
    """``(sin theta cos phi, sin theta sin phi, cos theta)`` (..., 3), broadcasting."""
    theta, phi = np.broadcast_arrays(np.asarray(theta, float), np.asarray(phi, float))
    s = np.sin(theta)
    return np.stack([s * np.cos(phi), s * np.sin(phi), np.cos(theta)], axis=-1)


def pose_check(machine: Machine, cl: np.ndarray, axis: np.ndarray, tol: Tolerances, twist: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Sigma-lambda at M poses (CL in H0 (M, 3), unit axes (M, 3)): ``(ok (M,), binding (M,))``.

    ``binding`` indexes :data:`BINDING_CODES`: the failing constraint with the largest
    violation in mm (stroke overrun; cone excess times the leg length, the sideways move
    that closes it, as :meth:`LegConstraints.min_margin_mm`; capsule overlap), -1 where
    the pose passes. Unreachable axes (t = -t0) fail with binding -1. Same kernel as the
    pipeline (:func:`~psk_verify.kinematics.constraints.leg_margins` and the segment
    distances); leg-leg is strict (clearance 0 fails).
    """
    cl = np.asarray(cl, float).reshape(-1, 3)
    R, reach = platform_rotation(np.asarray(axis, float).reshape(-1, 3), twist, tol=tol)
    R = np.where(reach[:, None, None], R, np.eye(3))
    p = cl + machine.ell * R[:, :, 2]
    q = p[:, None, :] + machine.platform_joints @ np.swapaxes(R, 1, 2) - machine.base_joints  # (M, 6, 3)
    pm = machine.platform_mount_axes @ np.swapaxes(R, 1, 2)
    qx, qy, qz = q[..., 0], q[..., 1], q[..., 2]
    k = leg_margins(machine, (qx, qy, qz), (pm[..., 0], pm[..., 1], pm[..., 2]))
    seg = leg_pair_distances_components(machine.base_joints, qx, qy, qz) - machine.leg_diameter
    viol = np.concatenate([-k.stroke, -k.base_margin * k.d, -k.platform_margin * k.d, -seg], axis=1)  # (M, 33)
    fails = np.concatenate([~(k.stroke >= 0), ~(k.base_margin >= 0), ~(k.platform_margin >= 0), ~(seg > 0)], axis=1)
    ok = ~fails.any(axis=1) & reach
    score = np.where(fails, np.nan_to_num(viol, nan=np.inf), -np.inf)
    binding = np.where(ok | ~reach, -1, np.argmax(score, axis=1))
    return ok, binding


def _thetas(scan_step: float, scan_max: float) -> np.ndarray:
    if not (scan_step > 0 and scan_max > 0):
        raise ValueError("scan_step and scan_max must be positive")
    n = int(math.floor(scan_max / scan_step + 1e-9))
    th = np.arange(n + 1) * scan_step
    return th if th[-1] >= scan_max - 1e-12 else np.append(th, scan_max)


def max_tilt(
    machine: Machine,
    cl: np.ndarray,
    azimuth: np.ndarray,
    tol: Tolerances,
    *,
    scan_step: float = SCAN_STEP,
    refine: float = REFINE,
    scan_max: float = SCAN_MAX,
    progress: Callable[[int], None] | None = None,
    chunk_poses: int = 200_000,
    twist: float = 0.0,
) -> TiltLimits:
    """Largest feasible tilt (rad) on K rays: CL in H0 (K, 3), azimuths (K,) rad. Scan, then
    refine (module docstring). Vectorised over rays and scan samples, in chunks of
    about ``chunk_poses`` poses; ``progress(rays_done)``."""
    cl = np.asarray(cl, float).reshape(-1, 3)
    az = np.broadcast_to(np.asarray(azimuth, float), cl.shape[:1])
    K = len(cl)
    th = _thetas(scan_step, scan_max)
    T = len(th)
    first = np.full(K, T, dtype=np.int64)  # first failing sample (T: none)
    bind0 = np.full(K, -1, dtype=np.int64)
    rays = max(1, chunk_poses // T)
    for a in range(0, K, rays):
        b = min(K, a + rays)
        n = b - a
        ax = tilt_axes(th[None, :], az[a:b, None]).reshape(-1, 3)
        ok, bind = pose_check(machine, np.repeat(cl[a:b], T, axis=0), ax, tol, twist)
        ok, bind = ok.reshape(n, T), bind.reshape(n, T)
        bad = ~ok
        anyb = bad.any(axis=1)
        f = np.where(anyb, np.argmax(bad, axis=1), T)
        first[a:b] = f
        bind0[a:b] = np.where(anyb, bind[np.arange(n), np.minimum(f, T - 1)], -1)
        if progress:
            progress(b)
    out = np.full(K, np.nan)
    binding = np.full(K, -1, dtype=np.int64)
    never = first == T
    out[never] = th[-1]
    vert = first == 0
    binding[vert] = bind0[vert]
    mid = ~never & ~vert
    if mid.any():
        idx = np.flatnonzero(mid)
        lo = th[first[idx] - 1].copy()
        hi = th[first[idx]].copy()
        hb = bind0[idx].copy()
        while np.any(hi - lo > refine):
            m = 0.5 * (lo + hi)
            ok, bind = pose_check(machine, cl[idx], tilt_axes(m, az[idx]), tol, twist)
            lo = np.where(ok, m, lo)
            hi = np.where(ok, hi, m)
            hb = np.where(ok, hb, bind)
        out[idx] = lo
        binding[idx] = hb
    codes = tuple(BINDING_CODES[i] if i >= 0 else "" for i in binding)
    return TiltLimits(out, codes, float(scan_step), float(refine), float(scan_max))


def _look_ahead(machine, table, c, th, k, phi, prev, found, tol, twist, steps: int = 8):
    """After a search moved the table from ``prev`` to ``found`` (feasible at sample k), try
    ``found + j (found - prev)``, j = 0..steps, on the lattice strictly inside the travel: the
    candidate that passes the most consecutive samples from k on is kept. Returns
    (offset, first sample not yet shown feasible). Only a shortcut: every sample it skips
    is shown feasible at the offset returned, so the scan's claim is unchanged."""
    d = found - prev
    cands = found[None, :] + np.arange(steps + 1)[:, None] * d[None, :]
    inside = np.all((cands > table.travel[:, 0]) & (cands < table.travel[:, 1]), axis=1)
    cands = cands[inside]
    rest = th[k:]
    n, T = len(cands), len(rest)
    ax = np.tile(tilt_axes(rest, phi), (n, 1))
    ok, _ = pose_check(machine, np.repeat(c[None, :] + cands, T, axis=0), ax, tol, twist)
    ok = ok.reshape(n, T)
    run = np.where(ok.all(axis=1), T, np.argmin(ok, axis=1))  # consecutive passes from sample k
    best = int(np.argmax(run))
    if run[best] == 0:
        return found, k + 1
    return cands[best], k + int(run[best])


def max_tilt_with_table(
    machine: Machine,
    table: Table,
    cl_at_zero: np.ndarray,
    azimuth: np.ndarray,
    tol: Tolerances,
    *,
    scan_step: float = SCAN_STEP,
    refine: float = REFINE,
    scan_max: float = SCAN_MAX,
    start: TiltLimits | None = None,
    progress: Callable[[int], None] | None = None,
    twist: float = 0.0,
) -> TiltLimits:
    """Largest tilt (rad) such that every tilt from 0 up to it is feasible at *some* table
    offset (the lattice strictly inside the travel, exact search). ``cl_at_zero``: CL in H0
    at zero offset (K, 3).

    Per ray, the scan keeps the offset last found and asks the exact search only when it
    fails there (nearest to it), so a sweep of tilts costs one search per table move and one
    infeasibility proof. ``start``: the same rays' :func:`max_tilt` at zero offset (same
    ``scan_step`` and ``scan_max``); where zero offset lies strictly inside the travel, the
    samples below its first failure pass with offset 0 and are not searched again.
    """
    cl_at_zero = np.asarray(cl_at_zero, float).reshape(-1, 3)
    az = np.broadcast_to(np.asarray(azimuth, float), cl_at_zero.shape[:1])
    K = len(cl_at_zero)
    th = _thetas(scan_step, scan_max)
    zero_inside = bool(np.all((table.travel[:, 0] < 0) & (table.travel[:, 1] > 0)))
    out = np.full(K, np.nan)
    binding = [""] * K
    searches = truncated = 0

    def feasible(c, theta, phi, off):
        """(offset or None, searches, truncated) for one tilt, trying ``off`` first."""
        t = tilt_axes(theta, phi)[None, :]
        if off is not None and np.all((off > table.travel[:, 0]) & (off < table.travel[:, 1])):
            ok, _ = pose_check(machine, (c + off)[None, :], t, tol, twist)
            if ok[0]:
                return off, 0, 0
        R, reach = platform_rotation(t, twist, tol=tol)
        if not reach[0]:
            return None, 0, 0
        found, _, trunc = nearest_feasible_offset(machine, table, R[0], c, np.zeros(3) if off is None else off)
        return found, 1, int(trunc)

    for r in range(K):
        c, phi = cl_at_zero[r], float(az[r])
        k0 = 0
        off = np.zeros(3)
        if start is not None and zero_inside and len(start.max_tilt) == K and np.isfinite(start.max_tilt[r]):
            k0 = int(np.searchsorted(th, start.max_tilt[r], side="right"))  # samples <= start's value passed at 0
        fail = None
        last_ok = th[k0 - 1] if k0 > 0 else None
        k = k0
        while k < len(th):
            found, s, tr = feasible(c, th[k], phi, off)
            searches += s
            truncated += tr
            if found is None:
                fail = k
                break
            k_next = k + 1
            if s:  # the search moved the table: look ahead along the move (a speed-up, never a proof)
                found, k_next = _look_ahead(machine, table, c, th, k, phi, off, found, tol, twist)
            off, last_ok = found, th[k_next - 1]
            k = k_next
        if fail is None:
            out[r] = th[-1]
        elif last_ok is None:
            out[r] = np.nan
            binding[r] = "orientation"
        else:
            lo, hi = last_ok, th[fail]
            while hi - lo > refine:
                m = 0.5 * (lo + hi)
                found, s, tr = feasible(c, m, phi, off)
                searches += s
                truncated += tr
                if found is None:
                    hi = m
                else:
                    lo, off = m, found
            out[r] = lo
            binding[r] = "orientation"
        if progress:
            progress(r + 1)
    return TiltLimits(out, tuple(binding), float(scan_step), float(refine), float(scan_max), searches, truncated)


def footprint_grid(surface, radius: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Ball centres on the design surface over its plan footprint: ``(cl_P (K, 3), cc_P (K, 3))``.

    ``n x n`` cell centres over the surface's plan bounds (``surface.bounds()``), kept where
    the top surface exists (``surface.height``); CC = (x, y, height), CL = CC + R n with n
    the outward normal there (``surface.surface_signed_distance`` at a surface point gives
    the point itself and its normal). Row-major in y, then x."""
    if int(n) < 1:
        raise ValueError("grid size must be at least 1")
    lo, hi = surface.bounds()
    fx = (np.arange(n) + 0.5) / n
    xs = lo[0] + fx * (hi[0] - lo[0])
    ys = lo[1] + fx * (hi[1] - lo[1])
    X, Y = np.meshgrid(xs, ys)
    z, valid = surface.height(X, Y)
    cc = np.stack([X[valid], Y[valid], np.asarray(z)[valid]], axis=-1)
    if not len(cc):
        return np.zeros((0, 3)), np.zeros((0, 3))
    _, closest, normal = surface.surface_signed_distance(cc)
    return cc + float(radius) * np.asarray(normal, float), cc


@dataclass(frozen=True)
class WorkspaceMap:
    """The map over a footprint grid: one row per (point, azimuth), point-major.

    ``cl_p`` (K, 3) ball centres in P; ``azimuth`` (K,) rad; ``alone``: :func:`max_tilt` at
    the table's offset ``offset``; ``with_table``: :func:`max_tilt_with_table` (None when
    not asked)."""

    cl_p: np.ndarray
    azimuth: np.ndarray
    offset: np.ndarray
    alone: TiltLimits
    with_table: TiltLimits | None


def workspace_map(machine: Machine, table: Table, surface, radius: float, workpiece_origin, tol: Tolerances, *,
                  grid: int = 5, azimuths: int = 8, offset=(0.0, 0.0, 0.0), table_help: bool = True,
                  scan_step: float = SCAN_STEP, refine: float = REFINE, table_step: float = 2 * SCAN_STEP,
                  table_refine: float = 10 * REFINE, scan_max: float = SCAN_MAX, progress=None) -> WorkspaceMap:
    """:func:`footprint_grid` x ``azimuths`` equally spaced azimuths from 0; the largest tilt at
    the table offset ``offset`` and, with ``table_help``, at any offset inside the travel.
    ``progress``: an object with ``stage(name, total)`` (psk_verify.progress)."""
    if int(azimuths) < 1:
        raise ValueError("azimuth count must be at least 1")
    cl_pts, _ = footprint_grid(surface, radius, grid)
    phis = np.arange(int(azimuths)) * (2 * math.pi / int(azimuths))
    cl_p = np.repeat(cl_pts, len(phis), axis=0)
    az = np.tile(phis, len(cl_pts))
    off = np.asarray(offset, float)
    at_zero = cl_p + np.asarray(workpiece_origin, float)
    st = progress.stage("workspace", len(az)) if progress else None
    alone = max_tilt(machine, at_zero + off, az, tol, scan_step=scan_step, refine=refine, scan_max=scan_max, progress=st)
    if progress:
        progress.done()
    with_table = None
    if table_help:
        st = progress.stage("with table", len(az)) if progress else None
        start = alone if (table_step == scan_step and not np.any(off)) else None
        with_table = max_tilt_with_table(machine, table, at_zero, az, tol, scan_step=table_step, refine=table_refine,
                                         scan_max=scan_max, start=start, progress=st)
        if progress:
            progress.done()
    return WorkspaceMap(cl_p, az, off, alone, with_table)
