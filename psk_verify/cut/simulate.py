"""Material removal with manifold3d, checked by a z-map; the entry point :func:`simulate_cut`.

Method (manifold, the primary one)
    The ball's sweep along the ball-centre path is a set of closed **tube**
    meshes (:mod:`psk_verify.cut.sweep`): rings of corners on the ball at every path
    sample, joined by triangle bands, capped by polygonal hemispheres; pieces
    split where a turn is too sharp for the chord budget or where a ring test
    cannot prove the piece free of self-intersection. Every corner lies on the
    true ball, so the tube is inside the true sweep: faceting leaves excess,
    never gouge; its **chord error** (how far inside the sweep the surface can
    lie) is measured from the built geometry. Straight runs of the path are
    merged where every merged sample lies within ``delta`` of the chord, with
    the radius shrunk by ``delta`` (one-sided again). The flutes' sweep over a
    move is the hull of the fluted cylinder at the two poses, cut by a plane
    above the stock under the flutes' reach; moves whose flutes stay above it
    add nothing. Tubes and flute hulls are unioned in path order in worker
    processes (both cores) and the stock minus those unions is one
    subtraction. Union and difference are order-independent set operations,
    so order and batching change the result only by floating-point rounding.
    The capsule form (hull of the two posed cutter polytopes per move,
    :func:`manifold_cut`) is kept as the reference the tubes are tested
    against; it costs ~5x more (neighbouring capsules overlap ~10-fold).

Method (z-map, the second one): :mod:`psk_verify.cut.zmap`.

Deviation and gouge attribution: :mod:`psk_verify.cut.deviation`.
"""
from __future__ import annotations
import time
from typing import Callable
import numpy as np
from .deviation import cc_samples, estimate_region_margin, gouge_bounds, mesh_deviation, zmap_deviation
from ..tolerances import Tolerances
from ..geometry.tool import Tool
from . import sweep
from .zmap import RangeMax, zmap_sampling_error
from .bounds import FLUTE_GOUGE_MARGIN_MM, excess_bounds, refine_zmap_excess
from .contacts import body_contacts
from .pieces import ball_path, flute_items, flute_lever, merge_straight_runs, plane_clips
from .polytopes import flute_polytope
from .rapid import rapid_segments, rapid_stock_steps
from .results import CutResult, MethodNumbers, SweepPlan
from .stock import CLIP_GRID_MM, Stock, initial_zmap, stock_manifold
from .unions import UnionJob, finish_manifold_cut, start_sweep_unions, submit_flute_hulls

__all__ = ['cut_region', 'start_sweep', 'simulate_cut']


def cut_region(path_pts: np.ndarray, tool: Tool, surface, stock: Stock, margin: float = 1.0):
    """A box ``(lo, hi)`` in P holding everything the cut can remove: the ball path's plan
    extent widened by the flutes' reach ``R + flute_length`` (the fluted cylinder about an
    axis at any tilt) plus ``margin``, over the whole height of the stock. The tubes (the
    ball, ``R`` around the path) and the flute hulls (hulls of the fluted cylinder at two
    poses) lie inside it, so the stock outside it is never touched."""
    reach = float(tool.radius) + float(tool.flute_length) + float(margin)
    lo = np.r_[path_pts[:, :2].min(axis=0) - reach, -np.inf]
    hi = np.r_[path_pts[:, :2].max(axis=0) + reach, np.inf]
    if stock.box is not None:
        zb = np.asarray(stock.box, float)[:, 2]
    else:
        sb = np.asarray(surface.bounds(), float).reshape(2, 3)[:, 2]
        a = float(stock.allowance or 0.0)
        zb = np.array([sb[0] - a, sb[1] + a])
    lo[2], hi[2] = zb[0] - 1.0 - margin, zb[1] + 1.0 + margin
    return lo, hi


def start_sweep(path_pts: np.ndarray, path_axes: np.ndarray, surface, tool: Tool, stock: Stock, tol: Tolerances, *,
                grid: float = CLIP_GRID_MM, workers: int | None = None) -> tuple[UnionJob, SweepPlan]:
    """Start the unions of the swept volume of ``tool`` along the ball path (``ball_path``).

    The ball's as tubes around the path (:mod:`psk_verify.cut.sweep`; straight runs
    merged within a quarter of the chord budget; the ball turns into itself,
    so the axes play no part), the flutes' as hulls of the two posed flute
    polytopes of each move (runs merged with the axis turn times the flute
    lever), cut by a plane above the initial stock (``grid``: its map's node
    spacing), for the moves whose flutes reach under it. Collect with
    :func:`finish_manifold_cut`.
    """
    R = float(tool.radius)
    fl = float(tool.flute_length)
    j0, j1, shrink_b = merge_straight_runs(path_pts, 0.25 * tol.chord_mm)
    used_b = float(np.max(shrink_b, initial=0.0))
    ball_pos = np.r_[j0, j1[-1:]] if len(j0) else np.zeros(1, int)
    ball_pos = ball_pos[sweep.dedupe(path_pts[ball_pos], 1e-6)]
    spec = sweep.tube_spec(R - used_b, tol.chord_mm - used_b)
    pieces = sweep.split_pieces(path_pts[ball_pos], spec)
    if not pieces and len(ball_pos):  # the whole path is one point: its tube is the ball there
        pieces = [(0, 0)]
    # the tubes' unions start now; the flutes are planned meanwhile
    job = start_sweep_unions(path_pts[ball_pos], pieces, spec, ball_pos, workers=workers)
    try:
        near = initial_zmap(stock, surface, path_pts, R + fl, grid)
        reach_pt = R + fl * np.hypot(path_axes[:, 0], path_axes[:, 1])
        near_max = RangeMax(near)
        top_pt = near_max.query(path_pts[:, :2] - reach_pt[:, None], path_pts[:, :2] + reach_pt[:, None])
        lever = flute_lever(path_pts, path_axes, top_pt + near.g, R, fl)
        i0, i1, shrink = merge_straight_runs(path_pts, 0.25 * tol.chord_mm, path_axes, lever=lever)
        used_f = float(np.max(shrink, initial=0.0))
        corners, flute_err = flute_polytope(tool, tol.chord_mm - used_f)
        c0, c1, a0, a1 = path_pts[i0], path_pts[i1], path_axes[i0], path_axes[i1]
        planes = plane_clips(c0, c1, a0, a1, near, R, fl, stock_max=near_max)
        f_moves, f_items = flute_items(c0, c1, a0, a1, (R - shrink) / R, planes, corners)
        del near, near_max
        submit_flute_hulls(job, [int(i0[k]) for k in f_moves], f_items)
    except BaseException:
        job.abort()
        raise
    return job, SweepPlan(spec, used_b, used_f, flute_err, len(f_moves), len(pieces))


# ----------------------------------------------------------------------------- entry point
def simulate_cut(motion, surface, tool: Tool, stock: Stock, tolerances: Tolerances, *,
                 progress: Callable[[str, float], None] | None = None, workers: int | None = None,
                 max_deviation_samples: int = 20000, rapid: np.ndarray | None = None) -> CutResult:
    """Cut ``stock`` along ``motion`` with the ball of ``tool`` and judge the part against ``surface``.

    Parameters
    ----------
    motion : psk_verify.kinematics.motion.Motion
        The poses the program really produces (FK of its leg lengths plus the
        table offsets); ``motion.steps.cl_workpiece`` are ball centres in P and
        ``motion.between`` the interpolated moves.
    surface : psk_verify.geometry.surface.Surface
        The design surface: ``surface_signed_distance`` (exact), ``solid_mesh``,
        ``height``.
    tool, stock, tolerances
        See :class:`~psk_verify.geometry.tool.Tool`, :class:`Stock`, :class:`~psk_verify.tolerances.Tolerances`
        (``gouge_mm``, ``excess_mm``, ``scallop_mm``, ``chord_mm``, ``zmap_grid_mm``,
        ``contact_mm``, ``region_margin_mm``, ``body_sample_mm``, ``gouge_resolution_mm``).
    progress : callable, optional
        ``progress(stage, fraction)`` between stages.
    rapid : (N,) bool, optional
        The steps whose move in is a rapid (``Toolpath.rapid``): swept like any move,
        left out of the machined region, and ``rapid_stock`` where the ball enters the
        initial stock (:mod:`psk_verify.cut.rapid`).

    Returns
    -------
    CutResult
    """
    tol = tolerances
    R = float(tool.radius)
    timings = {}

    def report(stage, f):
        if progress is not None:
            progress(stage, f)

    # 1. the path; the initial stock over the bodies' reach (coarse: cheap)
    t = time.perf_counter()
    path_pts, path_axes, owner = ball_path(motion, 0.25 * tol.chord_mm)
    outer = initial_zmap(stock, surface, path_pts, tool.length_to_spindle_mm + 0.5 * tool.holder_diameter,
                          max(tol.body_sample_mm, tol.zmap_grid_mm))
    outer_max = RangeMax(outer)
    timings["setup"] = time.perf_counter() - t

    # 2. the sweep's unions start in worker processes; this process runs the z-map meanwhile
    report("manifold", 0.1)
    t = time.perf_counter()
    job, sw = start_sweep(path_pts, path_axes, surface, tool, stock, tol, grid=min(CLIP_GRID_MM, outer.g),
                          workers=workers)
    nu = sw.spec.sides
    timings["manifold_start"] = time.perf_counter() - t
    try:
        # 3. gouge attribution (analytic, per move)
        report("gouge", 0.2)
        t = time.perf_counter()
        gb = gouge_bounds(motion, surface, R, tol.gouge_mm, resolution=tol.gouge_resolution_mm)
        gouge, depth = gb.gouge, gb.depth
        timings["gouge"] = time.perf_counter() - t

        # 4. z-map cut with the in-process body check, on the fine map over the ball's reach
        report("zmap", 0.3)
        t = time.perf_counter()
        zm = initial_zmap(stock, surface, path_pts, R + 4 * tol.zmap_grid_mm, tol.zmap_grid_mm, fill=outer)
        z0 = zm.z.copy()
        timings["zmap_setup"] = time.perf_counter() - t
        rapid_seg = rapid_segments(owner, rapid)
        rapid_stock = None
        if rapid_seg is not None:  # issue 13: a rapid move into the initial stock
            rapid_stock = rapid_stock_steps(path_pts, owner, rapid, zm, R, tol.contact_mm, len(motion.steps.cl_workpiece))
        t = time.perf_counter()
        pen, zm = body_contacts(motion, tool, zm, path_pts, owner, contact_mm=tol.contact_mm,
                                sample_mm=tol.body_sample_mm, outer=outer, outer_max=outer_max)
        timings["zmap"] = time.perf_counter() - t

        # 5. region: contact points of the path; the z-map's deviation
        t = time.perf_counter()
        cc, cc_label = cc_samples(path_pts, owner, surface, keep=None if rapid_seg is None else ~rapid_seg)
        w = tol.region_margin_mm if tol.region_margin_mm is not None else estimate_region_margin(cc, cc_label)
        dev_z = zmap_deviation(zm, z0, surface, cc, w)
        timings["deviation_zmap"] = time.perf_counter() - t

        # 6. the manifold: collect the unions, one subtraction, deviation of the tool-made faces
        report("manifold", 0.7)
        t = time.perf_counter()
        stock_m = stock_manifold(stock, surface, tol.chord_mm, region=cut_region(path_pts, tool, surface, stock))
        mc = finish_manifold_cut(stock_m, job)
        timings["manifold_finish"] = time.perf_counter() - t
    except BaseException:
        job.abort()
        raise
    timings["manifold"] = mc.seconds
    faceting = sw.faceting(mc)
    t = time.perf_counter()
    dev_m = mesh_deviation(mc.vertices, mc.faces, mc.cut_face, surface, cc, w)
    timings["deviation_manifold"] = time.perf_counter() - t

    fin = np.isfinite(z0)
    removed_z = float(np.sum(z0[fin] - zm.z[fin]) * zm.g**2)
    z_err = zmap_sampling_error(tol.zmap_grid_mm, dev_z.max_slope_tan)
    mn = MethodNumbers("manifold", dev_m.max_gouge, dev_m.max_excess, dev_m.max_excess, dev_m.mean_excess,
                       mc.volume_before - mc.volume_after, dev_m.samples, faceting)
    zn = MethodNumbers("zmap", dev_z.max_gouge, dev_z.max_excess, dev_z.max_excess, dev_z.mean_excess,
                       removed_z, dev_z.samples, z_err)
    # compared where both judge: design slopes within ZMAP_MAX_SLOPE_DEG (deviation module)
    agreement = max(abs(dev_m.max_gouge_gentle - dev_z.max_gouge_gentle), abs(dev_m.max_excess_gentle - dev_z.max_excess_gentle))
    bound = faceting + z_err + 1e-6
    # headline gouge: an upper bound. The ball's analytic bound, and each method's reading (a real
    # machined point, so a lower bound of the truth; the manifold's may show the flutes' own gouge)
    seen = max(gb.max_depth, mn.max_gouge_mm, zn.max_gouge_mm)
    max_gouge = max(gb.max_depth_bound, seen)
    if mn.max_gouge_mm > gb.max_depth_bound + FLUTE_GOUGE_MARGIN_MM:
        # deeper than the ball can go: the flutes cut it; the manifold reads low by up to its chord error
        max_gouge = max(max_gouge, mn.max_gouge_mm + faceting)
    # headline excess/scallop: the upper end of a two-sided bracket, refined where a limit falls inside it
    limits = [x for x in (tol.excess_mm, tol.scallop_mm) if x is not None]
    zl, zu = dev_z.max_excess, dev_z.max_excess + z_err
    lo, hi = excess_bounds(dev_m, zl, zu, faceting)
    refinement: dict = {}
    if any(lo < x < hi for x in limits) and dev_z.samples:
        t = time.perf_counter()
        zl, zu, refinement = refine_zmap_excess(zm, dev_z, z_err, lo, surface, stock, path_pts, R, cc, w)
        lo, hi = excess_bounds(dev_m, zl, zu, faceting)
        timings["scallop_refinement"] = time.perf_counter() - t  # wall clock: not in the summary
    excess_est = hi  # never a wrong pass; a false alarm only within hi - lo below the limit
    failures = []
    if excess_est > tol.excess_mm:
        failures.append("excess")
    if tol.scallop_mm is not None and excess_est > tol.scallop_mm:
        failures.append("scallop")
    if not mc.cut_face.any() and removed_z <= 0.0:
        failures.append("no_contact")
    # decimated deviation samples for the report
    P, D, G = dev_m.points, dev_m.deviation, dev_m.in_region
    if len(P) > max_deviation_samples:
        keep = np.random.default_rng(0).choice(len(P), max_deviation_samples, replace=False)
        extremes = [int(np.argmax(D)), int(np.argmin(D))]
        if np.any(G):  # the region's own maximum too: the report's colour scale ends there
            extremes.append(int(np.flatnonzero(G)[np.argmax(D[G])]))
        keep = np.union1d(keep, extremes)
        P, D, G = P[keep], D[keep], G[keep]
    report("done", 1.0)
    return CutResult(
        gouge=gouge, gouge_depth_mm=depth,
        shank_stock=pen["shank"] > tol.contact_mm, holder_stock=pen["holder"] > tol.contact_mm,
        shank_penetration_mm=pen["shank"], holder_penetration_mm=pen["holder"],
        max_gouge_mm=float(max_gouge), max_excess_mm=float(excess_est),
        scallop_max_mm=float(excess_est), scallop_mean_mm=mn.scallop_mean_mm,
        removed_volume_mm3=mn.removed_volume_mm3, chord_error_mm=faceting, tube_sides=nu,
        region_margin_mm=float(w), manifold=mn, zmap=zn, agreement_mm=float(agreement),
        agreement_bound_mm=float(bound), methods_agree=bool(agreement <= bound), tolerances=tol,
        part_failures=tuple(failures), machined=mc.manifold, deviation_points=P, deviation_mm=D,
        timings_s=timings, compared_fraction=float(dev_z.gentle_fraction), worker_peak_rss_mb=mc.worker_peak_rss_mb,
        max_gouge_error_mm=float(max_gouge - seen), scallop_error_mm=float(hi - lo),
        scallop_bounds_mm=(float(lo), float(hi)), scallop_refinement=refinement,
        machined_cut_face=np.asarray(mc.cut_face, bool), deviation_in_region=np.asarray(G, bool),
        rapid_stock=rapid_stock,
    )
