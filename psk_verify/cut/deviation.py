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

from ..geometry.segments import clip_segments_to_box
from ..parallel import for_blocks

__all__ = [
    "DeviationStats",
    "GougeBounds",
    "gouge_attribution",
    "gouge_bounds",
    "cc_samples",
    "estimate_region_margin",
    "gentle_region_deviation",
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
def piece_lower_bound(pa, pb, da, db, na, nb, convex: bool) -> np.ndarray:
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


@dataclass(frozen=True)
class GougeBounds:
    """What :func:`gouge_bounds` found, per move and for the whole path (mm).

    ``gouge`` (N,) bool and ``depth`` (N,): as :func:`gouge_attribution`
    (``depth = R - `` the smallest *sampled* distance of the ball centre, a
    lower bound of the move's true depth). ``depth_bound`` (N,): an upper
    bound of each move's true depth (``R -`` the smallest lower bound of the
    distance over the move's pieces; tight only where it was refined).
    ``max_depth``, ``max_depth_bound``: the path's deepest sampled depth and
    an upper bound of its true deepest depth (both ``>= 0``: 0 means the ball
    never went below the design surface); refined until they are within
    ``resolution`` of each other unless ``complete`` is False (the work cap
    was reached: the bound still holds, it is only looser).
    """

    gouge: np.ndarray
    depth: np.ndarray
    depth_bound: np.ndarray
    max_depth: float
    max_depth_bound: float
    resolution: float
    complete: bool


def gouge_attribution(motion, surface, radius: float, gouge_tol: float, *, resolution: float = 1e-4,
                      initial_samples: int = 8, max_rounds: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """Which moves bring the ball centre closer to the design surface than ``R - gouge_tol``.

    ``(gouge (N,) bool, depth (N,))`` of :func:`gouge_bounds` (see there for the
    method and the guarantee).
    """
    b = gouge_bounds(motion, surface, radius, gouge_tol, resolution=resolution, initial_samples=initial_samples,
                     max_rounds=max_rounds)
    return b.gouge, b.depth


GOUGE_CHUNK_MOVES = 16_384
"""Moves :func:`gouge_bounds` samples and bisects at once: its pieces (9 samples per move, each
with a point, a normal and a distance) cost ~3 KB per move (a 32,199-step program: 0.11 GB at once), so a chunk holds ~50 MB however long
the program. A program of at most this many moves is one chunk (as before chunking)."""


def gouge_bounds(motion, surface, radius: float, gouge_tol: float, *, resolution: float = 1e-4,
                 initial_samples: int = 8, max_rounds: int = 40, max_extra_samples: int | None = None,
                 chunk_moves: int = GOUGE_CHUNK_MOVES) -> GougeBounds:
    """Gouge per move, and the deepest the ball goes below the design surface, bounded from both sides.

    The move into step n (step 0: its pose) is sampled with ``motion.between``
    and the exact signed distance ``d`` of the ball centre to the design
    surface is evaluated at the samples. ``d`` is 1-Lipschitz, so on a piece
    of path of length ``L`` between samples with distances ``d_a, d_b`` the
    minimum is at least ``(d_a + d_b - L) / 2`` (L taken as the chord of the two
    samples: exact for the linear ``"pose"`` model, to second order for the bent
    ``"legs"`` path; on a convex surface also the tangent bound,
    :func:`piece_lower_bound`). Pieces whose bound falls below the threshold are bisected
    until the bound clears it or a sample falls below it; a flagged move's
    depth is refined until the bound is within ``resolution`` of its witness.

    Guarantee (per move): every move whose ball centre comes closer than
    ``R - gouge_tol - resolution`` at any instant is flagged, and every
    flagged move has a sampled instant closer than ``R - gouge_tol`` (no false
    alarm). A dip shorter than the sample spacing is not missed.

    Guarantee (the path): pieces that could hold a point deeper than the
    deepest sample so far (bound below ``min(R, witness) - resolution``) are
    bisected too, so ``max_depth <= true deepest depth <= max_depth_bound <=
    max_depth + resolution`` (``complete``). The true deepest depth is the
    ball's true gouge: a point of the ball lies at most ``R - d(centre)``
    inside the surface (d is 1-Lipschitz), attained where the inward normal
    line through the nearest point is straight that deep (depths below the
    surface's smallest inner curvature radius). That refinement stops when it
    has cost ``max_extra_samples`` distance evaluations (default 64 per
    initial sample): the bound then still holds, looser (``complete`` False).
    On a convex surface the tangent bound makes it cheap (a finishing move's
    bound is within its pieces' sagitta, ~1e-5 mm at 0.5 mm steps).

    Streaming: the moves are taken ``chunk_moves`` at a time (memory bounded by the
    chunk, not the program). A move's flag and depth use only its own samples; the
    path's refinement of a chunk bisects the pieces that could go deeper than the
    deepest sample of the chunks so far, so ``max_depth_bound <= max_depth +
    resolution`` still holds over the whole path (a later, deeper chunk only raises
    ``max_depth``); the extra-sample budget is shared out per chunk (64 per initial
    sample, as for one chunk). One chunk (``N - 1 <= chunk_moves``) is the unchunked method.
    """
    R = float(radius)
    thr = R - float(gouge_tol)
    N = motion.n_steps
    # initial samples: step 0 pose, then k+1 fractions per move (per chunk of moves)
    k = int(initial_samples)
    fr = np.linspace(0.0, 1.0, k + 1)
    d0, _, _ = surface.surface_signed_distance(motion.steps.cl_workpiece[:1])
    best = np.full(N, np.inf)
    best[0] = float(np.asarray(d0)[0])
    lower = np.full(N, np.inf)  # smallest lower bound of d over each move's retired pieces
    lower[0] = best[0]  # step 0 is one pose: exact
    complete = True
    convex = bool(getattr(surface, "convex", False))
    chunk = max(1, int(chunk_moves))
    for m0 in range(1, N, chunk):  # moves m0 .. m1 - 1
        m1 = min(N, m0 + chunk)
        c_steps = np.repeat(np.arange(m0, m1), k + 1)
        c_fracs = np.tile(fr, m1 - m0)
        budget = 64 * len(c_steps) if max_extra_samples is None else int(max_extra_samples)
        complete = _gouge_chunk(motion, surface, c_steps, c_fracs, fr, k, m0, m1, best, lower, R, thr, resolution,
                                convex, max_rounds, budget, float(best[:m0].min())) and complete
    depth = R - best
    depth_bound = np.maximum(R - lower, depth)
    return GougeBounds(gouge=best < thr, depth=depth, depth_bound=depth_bound,
                       max_depth=float(max(0.0, depth.max(initial=0.0))),
                       max_depth_bound=float(max(0.0, depth_bound.max(initial=0.0))),
                       resolution=float(resolution), complete=bool(complete))


def _gouge_chunk(motion, surface, steps, fracs, fr, k, m0, m1, best, lower, R, thr, resolution, convex, max_rounds,
                 budget, before) -> bool:
    """:func:`gouge_bounds` on the moves ``m0 .. m1 - 1`` (their initial samples ``steps``,
    ``fracs``), writing ``best`` and ``lower`` there; ``before``: the smallest sampled distance of
    the earlier moves (the path's deepest so far). Returns ``complete``."""
    complete = True
    moves = m1 - m0
    P = motion.between(steps, fracs).cl_workpiece
    d, _, n = _signed_distance(surface, P)
    d = d.reshape(moves, k + 1)
    n = n.reshape(moves, k + 1, 3)
    P = P.reshape(moves, k + 1, 3)
    np.minimum.at(best, np.arange(m0, m1), d.min(axis=1))
    # intervals (move, fa, fb, da, db, pa, pb, na, nb)
    mv = np.repeat(np.arange(m0, m1), k)
    fa = np.tile(fr[:-1], moves)
    fb = np.tile(fr[1:], moves)
    da = d[:, :-1].ravel()
    db = d[:, 1:].ravel()
    pa = P[:, :-1].reshape(-1, 3)
    pb = P[:, 1:].reshape(-1, 3)
    na = n[:, :-1].reshape(-1, 3)
    nb = n[:, 1:].reshape(-1, 3)
    spent = 0  # midpoints spent on the path bound alone
    lb = piece_lower_bound(pa, pb, da, db, na, nb, convex)
    for _ in range(max_rounds):
        wit = best[mv]
        splittable = fb - fa > 1e-12
        need = np.where(wit < thr, lb < wit - resolution, lb < thr) & splittable
        # the path's deepest point: a piece that could go deeper than every sample so far
        deeper = (lb < min(R, min(before, float(best[m0:m1].min()))) - resolution) & splittable
        extra = np.count_nonzero(deeper & ~need)  # one midpoint each, for the bound alone
        if extra and spent + extra > budget:
            complete = False
            deeper[:] = False
            extra = 0
        spent += extra
        need |= deeper
        if not np.any(need):
            break
        np.minimum.at(lower, mv[~need], lb[~need])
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
        lb = piece_lower_bound(pa, pb, da, db, na, nb, convex)
    else:
        complete = complete and not np.any(lb < min(R, min(before, float(best[m0:m1].min()))) - resolution)
    np.minimum.at(lower, mv, lb)
    return complete


# ----------------------------------------------------------------------------- region
def fractions_of(n: np.ndarray, start: int = 0) -> np.ndarray:
    """``concatenate([arange(start, m) / m for m in n])`` without a Python list of ``len(n)``
    arrays: the same integer over the same integer, so the same float64 values."""
    n = np.asarray(n, np.int64)
    k = np.maximum(n - start, 0)
    if not k.sum():
        return np.zeros(0)
    first = np.cumsum(k) - k
    idx = np.arange(int(k.sum()), dtype=np.int64) - np.repeat(first, k) + start
    return idx / np.repeat(n, k)


CC_CHUNK_SEGMENTS = 32_768
"""Path segments :func:`cc_samples` resamples and projects at once: its samples, their
interpolation terms and the design's distance, closest point and normal (~10 floats a
sample, ~5 samples a segment on the 94,108-step cap raster) were 44 MB at once there.
A sample depends on its own segment only, so the chunk changes no value (tested)."""


def cc_samples(path_pts: np.ndarray, owner: np.ndarray, surface, spacing: float = 0.1,
               keep: np.ndarray | None = None, chunk: int = CC_CHUNK_SEGMENTS) -> tuple[np.ndarray, np.ndarray]:
    """Contact points (closest design points) of the ball-centre polyline, resampled.

    Returns ``cc (S, 3)`` and a pass label per sample. Passes break where the
    path turns by more than 60 degrees or a segment is over 3x the median
    length; a "pass" of fewer than 3 segments is a link move and labelled -1.

    Each segment is resampled only where it lies within the design's bounding box
    widened by the box's diagonal (a ball centre farther away touches nothing): the
    count is bounded by the design's size over ``spacing``, not by the segment's
    length (two CL rows 2e7 mm apart gave 2e8 samples, issue 18); programs near the
    part are unaffected.

    ``keep`` (per segment, bool; None = all): segments left out (rapid moves, issue 13)
    give no sample, so they do not widen the machined region. When no segment is
    kept, every sample is (the region is then the whole path's).

    The samples are made and projected ``chunk`` segments at a time (:data:`CC_CHUNK_SEGMENTS`).
    """
    P = np.asarray(path_pts, float)
    if len(P) < 2:
        _, c, _ = surface.surface_signed_distance(P)
        return np.asarray(c), np.zeros(len(P), int)
    seg = np.diff(P, axis=0)
    L = np.linalg.norm(seg, axis=1)
    u = seg / np.where(L > 0, L, 1.0)[:, None]
    turn = np.r_[False, np.einsum("ij,ij->i", u[1:], u[:-1]) < 0.5]
    del u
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
    if keep is None:
        select, last = False, True
    else:
        keep = np.asarray(keep, bool)
        last_kept = bool(keep[-1]) if len(keep) else True
        # every segment gives at least one sample: some sample is kept iff some segment (or the end) is
        select = bool(keep.any()) or last_kept
        last = last_kept if select else True
    chunk = max(1, int(chunk))
    cs, labs = [], []
    for a in range(0, len(L), chunk):
        b = min(a + chunk, len(L))
        na = n[a:b]
        segi = np.repeat(np.arange(a, b), na)
        t = np.repeat(f0[a:b], na) + np.repeat(f1[a:b] - f0[a:b], na) * fractions_of(na)
        Q = P[segi] + t[:, None] * seg[segi]
        lab = label[segi]
        if select:
            sel = keep[segi]
            Q, lab = Q[sel], lab[sel]
        _, c, _ = _signed_distance(surface, Q)
        cs.append(np.asarray(c, float))
        labs.append(lab)
    if last:
        _, c, _ = _signed_distance(surface, P[-1:])
        cs.append(np.asarray(c, float))
        labs.append(label[-1:])
    return np.concatenate(cs), np.concatenate(labs)


REGION_MARGIN_CHUNK = 16_384
"""Contact samples :func:`estimate_region_margin` queries at once: its k-nearest tables are
~0.8 KB a sample (48 neighbours' distances, indices, labels), 1.1 GB for the whole of a 10^6-step
program's samples at once (measured: the run's peak), 13 MB a chunk."""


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
    parts = []
    for r0 in range(0, len(cc), REGION_MARGIN_CHUNK):  # each sample on its own: chunks change no value
        q = slice(r0, r0 + REGION_MARGIN_CHUNK)
        dist, idx = tree.query(cc[q], k=kk)
        other = label[idx] != label[q, None]
        has = other.any(axis=1)
        first = np.argmax(other, axis=1)
        parts.append(dist[np.arange(len(first)), first][has])
    dd = np.concatenate(parts)
    if not len(dd):
        return 0.0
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
    max_excess_steep: float = 0.0  # the region's highest excess over the other (steeper) samples
    excess_normal_cos: float = 1.0
    """Mesh only: the smallest cosine between the design normal and the normals of the faces at the
    highest excess sample. A face lying ``e`` inside the true sweep along its own normal puts the
    true surface up to ``e / cos`` below that sample along the design normal (a scallop ridge is
    where two tilted faces meet: ``1 / cos`` = 1.09 on a 2 mm flat raster, R = 2.5)."""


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


def mesh_deviation(vertices, faces, cut_face, surface, cc, w, *, sample_mm: float = 0.25,
                   max_points: int = 2_000_000) -> DeviationStats:
    """Deviation over the tool-made faces of a machined mesh.

    Samples every vertex of a tool-made face (the excess maximum of a planar
    facet over a convex or flat design surface is at a corner, since the
    signed distance of a convex solid is convex) and every such face's
    centroid; the gouge minimum can lie inside a facet, by at most the
    facet's sagitta over the design curvature, so faces longer than
    ``sample_mm`` are also sampled on a barycentric grid of that spacing (a
    straight 6 mm tube facet over the ellipsoid crown hid a 0.02 mm gouge
    under its corners, 0.144 mm of sagitta). ``max_points`` bounds those
    extra samples (longest faces first).
    """
    V = np.asarray(vertices, float)
    F = np.asarray(faces)[np.asarray(cut_face, bool)]
    if len(F) == 0:
        return DeviationStats(0.0, 0.0, 0.0, 0, np.zeros((0, 3)), np.zeros(0), np.zeros(0, bool))
    vid = np.unique(F)
    cen = V[F].mean(axis=1)
    extra, extra_face = _face_grid(V, F, sample_mm, max_points)
    pts = np.r_[V[vid], cen, extra]
    owner_face = np.r_[np.arange(len(F)), extra_face]  # the face of each non-vertex sample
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
    ncos = 1.0
    if np.any(reg):
        k = int(np.flatnonzero(reg)[np.argmax(d[reg])])
        at = np.any(F == vid[k], axis=1) if k < len(vid) else (np.arange(len(F)) == owner_face[k - len(vid)])
        fn = np.cross(V[F[at, 1]] - V[F[at, 0]], V[F[at, 2]] - V[F[at, 0]])
        fn /= np.maximum(np.linalg.norm(fn, axis=1), 1e-300)[:, None]
        ncos = float(np.min(fn @ np.asarray(nrm, float)[k], initial=1.0))
    face_dev = np.maximum(dv[F], 0).mean(axis=1)
    mean = float(np.sum(face_dev[face_reg] * area[face_reg]) / np.sum(area[face_reg])) if np.any(face_reg) else 0.0
    return DeviationStats(
        max_gouge=float(max(0.0, -d.min())),
        max_excess=float(max(0.0, d[reg].max())) if np.any(reg) else 0.0,
        mean_excess=mean,
        samples=int(reg.sum()),
        points=pts, deviation=d, in_region=reg,
        max_gouge_gentle=gg, max_excess_gentle=ge, gentle_fraction=gf,
        max_excess_steep=_maxima(d, reg, ~_gentle(nrm))[1], excess_normal_cos=ncos,
    )


def gentle_region_deviation(surface, points: np.ndarray, cc: np.ndarray, w: float) -> tuple[np.ndarray, np.ndarray]:
    """Signed deviation of machined ``points`` (P, 3), and whether each is judged as the z-map's
    nodes are (:func:`zmap_deviation`: in the machined region, design slope within
    :data:`ZMAP_MAX_SLOPE_DEG`): ``(d (P,), judged (P,) bool)``."""
    d, c, nrm = _signed_distance(surface, np.asarray(points, float))
    return np.asarray(d, float), _in_region(np.asarray(c, float), cc, w) & _gentle(nrm)


def _face_grid(V: np.ndarray, F: np.ndarray, spacing: float, max_points: int) -> tuple[np.ndarray, np.ndarray]:
    """Interior barycentric grid points of the faces whose longest edge exceeds ``spacing``:
    ``(points (P, 3), face index (P,))``, ``ceil(edge / spacing)`` divisions a side, at most
    ``max_points`` (longest faces first)."""
    T = V[F]
    edge = np.max(np.linalg.norm(T - np.roll(T, 1, axis=1), axis=2), axis=1)
    div = np.ceil(edge / spacing).astype(np.int64)
    long = np.flatnonzero(div >= 3)  # below 3 divisions the grid has no interior point but the centroid
    long = long[np.argsort(-edge[long], kind="stable")]
    cost = np.cumsum((div[long] - 1) * (div[long] - 2) // 2)
    long = long[cost <= max_points]
    pts, owner = [np.zeros((0, 3))], [np.zeros(0, np.int64)]
    for k in np.unique(div[long]):
        fk = long[div[long] == k]
        i, j = np.meshgrid(np.arange(1, k), np.arange(1, k), indexing="ij")
        keep = i + j < k
        b = np.c_[i[keep], j[keep], k - i[keep] - j[keep]] / k  # (m, 3) barycentric
        pts.append(np.einsum("mb,fbd->fmd", b, T[fk]).reshape(-1, 3))
        owner.append(np.repeat(fk, len(b)))
    return np.concatenate(pts), np.concatenate(owner)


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
