"""Deviation of the machined surface from the exact design surface; gouge attribution.

Signed deviation of a machined point ``m`` is the exact signed distance of ``m``
to the design surface (``Surface.surface_signed_distance``: positive above,
i.e. outside the material), which is the deviation along the surface normal.

Machined region
    The part of the design surface the tool's envelope reaches: the design
    points within ``w`` of the contact-point path (CC, the closest surface
    points of the ball-centre path). ``w`` is ``Tolerances.region_margin_mm``
    or, by default, half the typical distance between neighbouring passes'
    contact points (half the step-over measured on the surface,
    :func:`estimate_region_margin`). On flat ground this region's border lies
    exactly where the ball's flank has risen by the nominal scallop height, so
    excess there equals the scallop, never the untouched allowance. Gouge is
    judged over every machined face, region or not.
"""
from __future__ import annotations

import math

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from .geometry import clip_segments_to_box
from .parallel import for_blocks

__all__ = [
    "DeviationStats",
    "gouge_attribution",
    "cc_samples",
    "estimate_region_margin",
    "mesh_deviation",
    "zmap_deviation",
]


def _signed_distance(surface, points: np.ndarray, block: int = 50_000):
    """``surface.surface_signed_distance`` in blocks of ``block`` points (bounded temporaries), on
    both cores (each point's value is its own: the same for any blocking)."""
    P = np.asarray(points, float)
    d = np.empty(len(P))
    c = np.empty((len(P), 3))
    n = np.empty((len(P), 3))

    def rows(a: int, b: int) -> None:
        d[a:b], c[a:b], n[a:b] = surface.surface_signed_distance(P[a:b])

    for_blocks(rows, len(P), block)
    return d, c, n


# ----------------------------------------------------------------------------- gouge per move
def _piece_lower_bound(pa, pb, da, db, na, nb, convex: bool) -> np.ndarray:
    """Lower bound of the signed distance on the chords ``pa -> pb`` from its ends' values and normals.

    Always the Lipschitz bound ``(d_a + d_b - L) / 2`` (d is 1-Lipschitz). On a
    ``convex`` surface also the tangent bound: ``max(d, 0)`` is convex, with
    gradient n at a point outside, so on the chord ``max(d, 0) >= m = max(d_a +
    n_a.(x - p_a), d_b + n_b.(x - p_b))``, smallest at an end or where the two
    lines cross; where ``m > 0`` the chord is outside and ``d >= m``. For a move almost parallel to the surface (every
    finishing pass) it stays within the sagitta of the true minimum, where the
    Lipschitz bound is short by half the chord: the bisection stops after a few
    rounds instead of refining every 0.5 mm move to 0.02 mm.
    """
    L = np.linalg.norm(pb - pa, axis=1)
    lb = 0.5 * (da + db - L)
    if not convex:
        return lb
    D = pb - pa
    al = np.einsum("ij,ij->i", na, D)  # slope of the tangent line from a, per unit of the chord parameter
    be = np.einsum("ij,ij->i", nb, D)
    f1 = lambda s: da + s * al  # noqa: E731
    f2 = lambda s: db - (1.0 - s) * be  # noqa: E731
    m = np.minimum(np.maximum(f1(0.0), f2(0.0)), np.maximum(f1(1.0), f2(1.0)))
    with np.errstate(divide="ignore", invalid="ignore"):
        sx = (db - be - da) / (al - be)
    inside = np.isfinite(sx) & (sx > 0.0) & (sx < 1.0)
    m = np.where(inside, np.minimum(m, f1(np.where(inside, sx, 0.0))), m)
    # max(d, 0) >= m; so d >= m wherever m > 0 (the whole chord is then outside); m <= 0 bounds nothing
    return np.where((da > 0) & (db > 0) & (m > 0), np.maximum(lb, m), lb)


def gouge_attribution(motion, surface, radius: float, gouge_tol: float, *, resolution: float = 1e-4,
                      initial_samples: int = 8, max_rounds: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """Which moves bring the ball centre closer to the design surface than ``R - gouge_tol``.

    The move into step n (step 0: its pose) is sampled with ``motion.between``
    and the exact signed distance ``d`` of the ball centre to the design
    surface is evaluated at the samples. ``d`` is 1-Lipschitz, so on a piece
    of path of length ``L`` between samples with distances ``d_a, d_b`` the
    minimum is at least ``(d_a + d_b - L) / 2`` (L taken as the chord of the two
    samples: exact for the linear ``"pose"`` model, to second order for the bent
    ``"legs"`` path). Pieces whose bound falls below the threshold are bisected
    until the bound clears it or a sample falls below it; a flagged move's
    depth is refined until the bound is within ``resolution`` of its witness.

    Guarantee: every move whose ball centre comes closer than
    ``R - gouge_tol - resolution`` at any instant is flagged, and every
    flagged move has a sampled instant closer than ``R - gouge_tol`` (no false
    alarm). A dip shorter than the sample spacing is not missed.

    Returns ``gouge (N,) bool`` and ``depth (N,)``: ``R - min d`` over the move
    (> 0: the ball went below the design surface by that much).
    """
    R = float(radius)
    thr = R - float(gouge_tol)
    N = motion.n_steps
    # initial samples: step 0 pose, then k+1 fractions per move
    k = int(initial_samples)
    fr = np.linspace(0.0, 1.0, k + 1)
    steps = np.repeat(np.arange(1, N), k + 1)
    fracs = np.tile(fr, max(N - 1, 0))
    d0, _, _ = surface.surface_signed_distance(motion.steps.cl_workpiece[:1])
    best = np.full(N, np.inf)
    best[0] = float(np.asarray(d0)[0])
    convex = bool(getattr(surface, "convex", False))
    if N > 1:
        P = motion.between(steps, fracs).cl_workpiece
        d, _, n = _signed_distance(surface, P)
        d = d.reshape(N - 1, k + 1)
        n = n.reshape(N - 1, k + 1, 3)
        P = P.reshape(N - 1, k + 1, 3)
        np.minimum.at(best, np.arange(1, N), d.min(axis=1))
        # intervals (move, fa, fb, da, db, pa, pb, na, nb)
        mv = np.repeat(np.arange(1, N), k)
        fa = np.tile(fr[:-1], N - 1)
        fb = np.tile(fr[1:], N - 1)
        da = d[:, :-1].ravel()
        db = d[:, 1:].ravel()
        pa = P[:, :-1].reshape(-1, 3)
        pb = P[:, 1:].reshape(-1, 3)
        na = n[:, :-1].reshape(-1, 3)
        nb = n[:, 1:].reshape(-1, 3)
        for _ in range(max_rounds):
            lb = _piece_lower_bound(pa, pb, da, db, na, nb, convex)
            wit = best[mv]
            need = np.where(wit < thr, lb < wit - resolution, lb < thr) & (fb - fa > 1e-12)
            if not np.any(need):
                break
            mv, fa, fb, da, db, pa, pb, na, nb = (x[need] for x in (mv, fa, fb, da, db, pa, pb, na, nb))
            fm = 0.5 * (fa + fb)
            pm = motion.between(mv, fm).cl_workpiece
            dm, _, nm = _signed_distance(surface, pm)
            np.minimum.at(best, mv, dm)
            mv = np.r_[mv, mv]
            fa, fb = np.r_[fa, fm], np.r_[fm, fb]
            da, db = np.r_[da, dm], np.r_[dm, db]
            pa, pb = np.r_[pa, pm], np.r_[pm, pb]
            na, nb = np.r_[na, nm], np.r_[nm, nb]
    depth = R - best
    return best < thr, depth


# ----------------------------------------------------------------------------- region
def cc_samples(path_pts: np.ndarray, owner: np.ndarray, surface, spacing: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Contact points (closest design points) of the ball-centre polyline, resampled.

    Returns ``cc (S, 3)`` and a pass label per sample. Passes break where the
    path turns by more than 60 degrees or a segment is over 3x the median
    length; a "pass" of fewer than 3 segments is a link move and labelled -1.

    Each segment is resampled only where it lies within the design's bounding box
    widened by the box's diagonal (a ball centre farther away touches nothing): the
    count is bounded by the design's size over ``spacing``, not by the segment's
    length (two CL rows 2e7 mm apart gave 2e8 samples, issue 18); programs near the
    part are unaffected.
    """
    P = np.asarray(path_pts, float)
    if len(P) < 2:
        _, c, _ = surface.surface_signed_distance(P)
        return np.asarray(c), np.zeros(len(P), int)
    seg = np.diff(P, axis=0)
    L = np.linalg.norm(seg, axis=1)
    u = seg / np.where(L > 0, L, 1.0)[:, None]
    turn = np.r_[False, np.einsum("ij,ij->i", u[1:], u[:-1]) < 0.5]
    med = np.median(L[L > 0]) if np.any(L > 0) else 1.0
    jump = L > 3 * med
    brk = turn | jump | np.r_[False, jump[:-1]]
    label = np.cumsum(brk)
    size = np.bincount(label)
    label = np.where(size[label] < 3, -1, label)
    blo, bhi = (np.asarray(v, float) for v in surface.bounds())
    diag = float(np.linalg.norm(bhi - blo))
    f0, f1, hit = clip_segments_to_box(P[:-1], seg, blo - diag, bhi + diag)
    f0 = np.where(hit, f0, 0.0)
    f1 = np.where(hit, f1, 0.0)
    n = np.maximum(1, np.ceil(L * (f1 - f0) / spacing)).astype(int)
    segi = np.repeat(np.arange(len(L)), n)
    t = np.repeat(f0, n) + np.repeat(f1 - f0, n) * np.concatenate([np.arange(m) / m for m in n])
    Q = np.r_[P[segi] + t[:, None] * seg[segi], P[-1:]]
    lab = np.r_[label[segi], label[-1:]]
    _, c, _ = _signed_distance(surface, Q)
    return np.asarray(c, float), lab


def estimate_region_margin(cc: np.ndarray, label: np.ndarray, k: int = 48) -> float:
    """Half the median distance from a contact sample to the nearest one of another pass.

    Link moves (label -1) take no part. With a single pass (no neighbour),
    returns 0: only the contact line itself.
    """
    keep = label >= 0
    cc, label = cc[keep], label[keep]
    if len(cc) < 2 or len(np.unique(label)) < 2:
        return 0.0
    tree = cKDTree(cc)
    kk = min(k, len(cc))
    dist, idx = tree.query(cc, k=kk)
    other = label[idx] != label[:, None]
    has = other.any(axis=1)
    if not np.any(has):
        return 0.0
    first = np.argmax(other, axis=1)
    dd = dist[np.arange(len(cc)), first][has]
    return 0.5 * float(np.median(dd))


# ----------------------------------------------------------------------------- deviation
ZMAP_MAX_SLOPE_DEG = 60.0
"""Steepest design surface the height field judges. A z-map holds one height per
node: on steep walls its node error ``g tan(slope)`` grows without bound (0.087 mm
at 60 deg for g = 0.05 mm) and on vertical or undercut flanks a height field cannot
represent the part at all (a ball passing beside a wall lowers the whole column). So
the z-map's numbers, and the two methods' agreement, cover the machined region where
the design normal is within this angle of +z; steeper parts are judged by the
manifold cut alone (its samples there are still in the manifold's own numbers)."""


@dataclass(frozen=True)
class DeviationStats:
    """Deviation of one method's machined surface (mm)."""

    max_gouge: float  # deepest machined point below design (>= 0), any machined face
    max_excess: float  # highest machined point above design inside the region (>= 0)
    mean_excess: float  # area-weighted mean of max(dev, 0) inside the region
    samples: int  # region samples
    points: np.ndarray  # (S, 3) machined points sampled (all machined, region or not)
    deviation: np.ndarray  # (S,) signed deviation
    in_region: np.ndarray  # (S,) bool
    max_slope_tan: float = 0.0
    max_gouge_gentle: float = 0.0  # the maxima over samples whose design normal is within
    max_excess_gentle: float = 0.0  # ZMAP_MAX_SLOPE_DEG of +z: what the two methods compare
    gentle_fraction: float = 1.0  # share of the region samples there


def _in_region(closest: np.ndarray, cc: np.ndarray, w: float, tree: cKDTree | None = None) -> np.ndarray:
    if len(cc) == 0:
        return np.zeros(len(closest), bool)
    d, _ = (cKDTree(cc) if tree is None else tree).query(closest, k=1, distance_upper_bound=w + 1e-9)
    return d <= w + 1e-9


def _gentle(normals: np.ndarray) -> np.ndarray:
    """Samples whose design normal is within ZMAP_MAX_SLOPE_DEG of +z."""
    return np.asarray(normals, float)[:, 2] >= math.cos(math.radians(ZMAP_MAX_SLOPE_DEG))


def _maxima(d: np.ndarray, reg: np.ndarray, keep: np.ndarray) -> tuple[float, float, float]:
    """(max gouge, max excess in the region, share of region samples kept) over ``keep``."""
    g = float(max(0.0, -d[keep].min())) if np.any(keep) else 0.0
    rk = reg & keep
    e = float(max(0.0, d[rk].max())) if np.any(rk) else 0.0
    return g, e, (float(rk.sum() / reg.sum()) if np.any(reg) else 1.0)


def mesh_deviation(vertices, faces, cut_face, surface, cc, w) -> DeviationStats:
    """Deviation over the tool-made faces of a machined mesh.

    Samples every vertex of a tool-made face (the excess maximum of a planar
    facet over a convex or flat design surface is at a corner, since the
    signed distance of a convex solid is convex) and every such face's
    centroid (the gouge minimum can lie inside a facet, by at most the
    facet's sagitta over the design curvature).
    """
    V = np.asarray(vertices, float)
    F = np.asarray(faces)[np.asarray(cut_face, bool)]
    if len(F) == 0:
        return DeviationStats(0.0, 0.0, 0.0, 0, np.zeros((0, 3)), np.zeros(0), np.zeros(0, bool))
    vid = np.unique(F)
    cen = V[F].mean(axis=1)
    pts = np.r_[V[vid], cen]
    d, c, nrm = _signed_distance(surface, pts)
    d = np.asarray(d, float)
    reg = _in_region(np.asarray(c, float), cc, w)
    gg, ge, gf = _maxima(d, reg, _gentle(nrm))
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    dv = np.full(len(V), np.nan)
    dv[vid] = d[: len(vid)]
    rv = np.zeros(len(V), bool)
    rv[vid] = reg[: len(vid)]
    face_reg = rv[F].all(axis=1)
    face_dev = np.maximum(dv[F], 0).mean(axis=1)
    mean = float(np.sum(face_dev[face_reg] * area[face_reg]) / np.sum(area[face_reg])) if np.any(face_reg) else 0.0
    return DeviationStats(
        max_gouge=float(max(0.0, -d.min())),
        max_excess=float(max(0.0, d[reg].max())) if np.any(reg) else 0.0,
        mean_excess=mean,
        samples=int(reg.sum()),
        points=pts, deviation=d, in_region=reg,
        max_gouge_gentle=gg, max_excess_gentle=ge, gentle_fraction=gf,
    )


def zmap_deviation(zmap, z_initial, surface, cc, w) -> DeviationStats:
    """Deviation at the z-map nodes the tool lowered (exact heights at the nodes).

    Gouge, excess, mean and the slope statistic cover only the nodes whose design
    normal is within :data:`ZMAP_MAX_SLOPE_DEG` of +z (the height field's domain);
    ``gentle_fraction`` says what share of the region that is."""
    cut = np.isfinite(z_initial) & (zmap.z < z_initial - 1e-9)
    iy, ix = np.nonzero(cut)
    if len(ix) == 0:
        return DeviationStats(0.0, 0.0, 0.0, 0, np.zeros((0, 3)), np.zeros(0), np.zeros(0, bool))
    pts = np.c_[zmap.xs[ix], zmap.ys[iy], zmap.z[iy, ix]]
    # in blocks: the closest points and normals are needed only for the region test and the area weights
    d = np.empty(len(pts))
    reg = np.empty(len(pts), bool)
    wts = np.empty(len(pts))
    ok = np.empty(len(pts), bool)
    tree = cKDTree(cc) if len(cc) else None

    def block(a: int, b: int) -> None:  # disjoint rows: both cores, the same values for any blocking
        db, cb, nb = surface.surface_signed_distance(pts[a:b])
        d[a:b] = db
        reg[a:b] = _in_region(np.asarray(cb, float), cc, w, tree)
        wts[a:b] = 1.0 / np.maximum(np.abs(np.asarray(nb, float)[:, 2]), 0.05)  # node area -> surface area
        ok[a:b] = _gentle(nb)

    for_blocks(block, len(pts), 50_000)
    gy, gx = np.gradient(np.where(np.isfinite(zmap.z), zmap.z, np.nan), zmap.g)
    slope = np.hypot(gx[iy, ix], gy[iy, ix])
    rk = reg & ok
    gouge, excess, gf = _maxima(d, reg, ok)
    slope = slope[rk & np.isfinite(slope)]
    mean = float(np.sum(np.maximum(d[rk], 0) * wts[rk]) / np.sum(wts[rk])) if np.any(rk) else 0.0
    return DeviationStats(
        max_gouge=gouge,
        max_excess=excess,
        mean_excess=mean,
        samples=int(rk.sum()),
        points=pts, deviation=d, in_region=rk,
        max_slope_tan=float(np.percentile(slope, 99.5)) if len(slope) else 0.0,
        max_gouge_gentle=gouge, max_excess_gentle=excess, gentle_fraction=gf,
    )
