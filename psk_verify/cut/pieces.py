"""What the tool sweeps, as pieces for the manifold cut: the ball's centre path and the flutes'.

The ball: :func:`ball_path` samples the ball centre along the real motion (forward kinematics
of the leg lengths, so between steps too) within the chord budget, and
:func:`merge_straight_runs` merges runs that stay within ``delta`` of their chord (the radius
shrunk by ``delta`` keeps it one-sided). The flutes: per move, :func:`flute_reach` and
:func:`plane_clips` find a plane above the stock under the flutes' reach (fitted to the
initial stock's z-map), :func:`flute_lever` how far the flutes' corners move, and
:func:`flute_items` the moves whose flutes can reach material, as the hull corners the unions
(:mod:`psk_verify.cut.unions`) turn into solids. Moves whose flutes stay above the plane add
nothing and are left out: that is what keeps the cut proportional to the contact, not the path.
"""
from __future__ import annotations
import math
import numpy as np
from ..parallel import for_blocks
from .zmap import RangeMax, ZMap
from .unions import posed_corners
from .deviation import fractions_of

__all__ = ['ball_path', 'merge_straight_runs', 'flute_reach', 'plane_clips', 'flute_items']


class Moments:
    """Summed-area tables of a stock map's finite nodes (count, x, y, z and their products, in node
    units about the map's origin and mean height): least-squares planes over any node rectangle in O(1)."""

    def __init__(self, stock_map: ZMap):
        z = stock_map.z
        fin = np.isfinite(z)
        self.z0 = float(z[fin].mean()) if fin.any() else 0.0
        Y, X = np.indices(z.shape, dtype=float)
        W = fin.astype(float)
        Z = np.where(fin, z - self.z0, 0.0)
        self.t = {}
        for name, q in (("w", W), ("x", W * X), ("y", W * Y), ("xx", W * X * X), ("yy", W * Y * Y),
                        ("xy", W * X * Y), ("z", Z), ("xz", Z * X), ("yz", Z * Y)):
            t = np.zeros((z.shape[0] + 1, z.shape[1] + 1))
            t[1:, 1:] = q.cumsum(0).cumsum(1)
            self.t[name] = t

    def slopes(self, i0, i1, j0, j1) -> tuple[np.ndarray, np.ndarray]:
        """Least-squares ``dz/di, dz/dj`` (per node) over the inclusive node rectangles; 0 with < 3 nodes."""
        S = {k: t[j1 + 1, i1 + 1] - t[j0, i1 + 1] - t[j1 + 1, i0] + t[j0, i0] for k, t in self.t.items()}
        n = S["w"]
        with np.errstate(invalid="ignore", divide="ignore"):
            mx, my, mz = S["x"] / n, S["y"] / n, S["z"] / n
            sxx = S["xx"] - n * mx * mx
            syy = S["yy"] - n * my * my
            sxy = S["xy"] - n * mx * my
            sxz = S["xz"] - n * mx * mz
            syz = S["yz"] - n * my * mz
            det = sxx * syy - sxy * sxy
            good = (n >= 3) & (det > 1e-9 * np.maximum(sxx * syy, 1e-300))
            b = np.where(good, (sxz * syy - syz * sxy) / np.where(good, det, 1.0), 0.0)
            c = np.where(good, (syz * sxx - sxz * sxy) / np.where(good, det, 1.0), 0.0)
        return b, c


def _fit_planes(c0: np.ndarray, c1: np.ndarray, rho: np.ndarray, stock_map: ZMap, moments: Moments,
                chunk: int = 64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares planes ``z = a + b x + c y`` over the stock map's nodes in each move's box widened
    by ``rho``, lifted to the highest node plus one cell times ``1 + |b| + |c|``: ``(b, c, a)``."""
    g = stock_map.g
    ny, nx = stock_map.z.shape
    lo = np.minimum(c0, c1)[:, :2] - rho[:, None]
    hi = np.maximum(c0, c1)[:, :2] + rho[:, None]
    i0 = np.clip(np.floor((lo[:, 0] - stock_map.x0) / g), 0, nx - 1).astype(int)
    i1 = np.clip(np.ceil((hi[:, 0] - stock_map.x0) / g), 0, nx - 1).astype(int)
    j0 = np.clip(np.floor((lo[:, 1] - stock_map.y0) / g), 0, ny - 1).astype(int)
    j1 = np.clip(np.ceil((hi[:, 1] - stock_map.y0) / g), 0, ny - 1).astype(int)
    outside = (hi[:, 0] < stock_map.x0) | (hi[:, 1] < stock_map.y0) | \
        (lo[:, 0] > stock_map.x0 + (nx - 1) * g) | (lo[:, 1] > stock_map.y0 + (ny - 1) * g)
    b, c = moments.slopes(i0, i1, j0, j1)
    b, c = b / g, c / g
    Zf = np.where(np.isfinite(stock_map.z), stock_map.z, -np.inf)
    n = len(c0)
    a = np.full(n, -np.inf)
    order = np.argsort((i1 - i0 + 1) * (j1 - j0 + 1), kind="stable")  # chunks of like windows: little padding
    starts = list(range(0, n, chunk))

    def chunks(k0: int, k1: int) -> None:  # each chunk writes its own moves: both cores
        for s0 in starts[k0:k1]:
            sl = order[s0:s0 + chunk]
            wx = int(np.max(i1[sl] - i0[sl])) + 1
            wy = int(np.max(j1[sl] - j0[sl])) + 1
            I = i0[sl, None] + np.arange(wx)
            J = j0[sl, None] + np.arange(wy)
            ok = (I[:, None, :] <= i1[sl, None, None]) & (J[:, :, None] <= j1[sl, None, None])
            z = Zf[np.minimum(J, ny - 1)[:, :, None], np.minimum(I, nx - 1)[:, None, :]]
            res = z - b[sl, None, None] * (stock_map.x0 + g * I[:, None, :]) \
                - c[sl, None, None] * (stock_map.y0 + g * J[:, :, None])
            a[sl] = np.max(np.where(ok, res, -np.inf), axis=(1, 2))

    for_blocks(chunks, len(starts), 4)
    a = np.where(outside, -np.inf, a + g * (1.0 + np.abs(b) + np.abs(c)))
    return b, c, a


def flute_reach(b, c, a, c0, c1, a0, a1, R: float, flute: float) -> np.ndarray:
    """Plan radius about each move's box (of its two CLs) that holds the part of its flute hull
    under the plane ``z - b x - c y <= a`` (per move; ``a = -inf``: none, radius ``R + E``).

    A hull point is ``X = Y + (1 - l)(d + e)``: Y in the pose-0 cylinder, d the
    move, ``|e| <= E = turn * hypot(flute, R)`` the axis turn's displacement, l in
    [0, 1] (likewise from pose 1 with ``-l (d + e)``). So X lies within
    ``R + |t_xy| h + E`` of the box, h the axial height of Y, and ``r(Y) <= r(X) +
    max(0, -m.d) + E |m|`` (residual r = m.x, m = (-b, -c, 1)); cylinder points at
    height h have ``r >= r(CL) + h m.t - R |m x t|``, which bounds h. Either
    pose's bound holds, so the smaller is taken.
    """
    turn = np.arccos(np.clip(np.einsum("ij,ij->i", a0, a1), -1, 1))
    E = turn * math.hypot(flute, R)
    m = np.c_[-b, -c, np.ones_like(b)]
    md = np.einsum("ij,ij->i", m, c1 - c0)
    em = E * np.linalg.norm(m, axis=1)
    out = np.full(len(b), np.inf)
    for cl, t, lift in ((c0, a0, np.maximum(0.0, -md)), (c1, a1, np.maximum(0.0, md))):
        mt = np.einsum("ij,ij->i", m, t)
        lat = np.linalg.norm(np.cross(m, t), axis=1)
        with np.errstate(divide="ignore", invalid="ignore"):
            hk = np.where(mt > 1e-9, (a + lift + em - np.einsum("ij,ij->i", m, cl) + R * lat) / mt, flute)
        hk = np.clip(np.nan_to_num(hk, nan=flute, posinf=flute, neginf=0.0), 0.0, flute)
        out = np.minimum(out, R + np.hypot(t[:, 0], t[:, 1]) * hk)
    return out + E


def plane_clips(c0: np.ndarray, c1: np.ndarray, a0: np.ndarray, a1: np.ndarray, stock_map: ZMap,
                R: float, flute: float, rounds: int = 3,
                stock_max: RangeMax | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per move a plane ``z = a + b x + c y`` above the stock under the flutes' reach: ``(b, c, a)``.

    A plane fitted over a plan rectangle (the move's box widened by ``rho``;
    :func:`_fit_planes`: least-squares slope of the stock map's nodes, lifted
    to the highest node plus one cell times ``1 + |b| + |c|`` for what lies
    between nodes, ``-inf`` where no stock is under it) bounds the stock in
    that rectangle; it is valid for the move when the rectangle holds every
    point of the move's flute hull that can be in the stock. The whole reach
    (``R + |t_xy| flute + turn * lever``) does; so does the reach
    (:func:`flute_reach`) of the hull's part under the highest stock in a valid
    rectangle (three range-maximum rounds), and the reach of its part under a
    plane fitted over a valid rectangle (up to ``rounds`` refits, for the moves
    whose flutes still reach under their plane). The stock map (initial stock)
    bounds the in-process stock from above. The rectangle must hold the whole
    part of the hull under the plane, not only the flutes' ball-level footprint:
    a pillar of stock just outside that footprint can rise into the flutes (test).
    Fitted planes drop far more flute corners than a level clip or one plane
    over the whole reach (the counts: docs/decisions.md). ``stock_max``: the map's :class:`RangeMax`, if the
    caller has one.
    """
    s = np.maximum(np.hypot(a0[:, 0], a0[:, 1]), np.hypot(a1[:, 0], a1[:, 1]))
    turn = np.arccos(np.clip(np.einsum("ij,ij->i", a0, a1), -1, 1))
    E = turn * math.hypot(flute, R)  # the turn moves a cylinder point by at most this

    m_of = lambda b, c: np.c_[-b, -c, np.ones_like(b)]  # noqa: E731

    def lowest(b, c, sel):
        """Lowest residual ``z - b x - c y`` of the true fluted cylinder over both poses of the moves ``sel``."""
        m = m_of(b, c)
        low = np.full(len(b), np.inf)
        for cl, t in ((c0[sel], a0[sel]), (c1[sel], a1[sel])):
            mt = np.einsum("ij,ij->i", m, t)
            low = np.minimum(low, np.einsum("ij,ij->i", m, cl) + np.minimum(0.0, flute * mt)
                             - R * np.linalg.norm(np.cross(m, t), axis=1))
        return low

    def reach(b, c, a, sel):
        return flute_reach(b, c, a, c0[sel], c1[sel], a0[sel], a1[sel], R, flute)

    # a window is valid when it holds every hull point that can be in the stock. The whole reach
    # is; so is the reach under the highest stock in a valid window (the level rounds, O(1) each
    # with the range maximum), and the reach under a plane fitted over a valid window (the rounds)
    n = len(c0)
    idx = np.arange(n)
    zero = np.zeros(n)
    rho = R + s * flute + E
    top = RangeMax(stock_map) if stock_max is None else stock_max
    lo = np.minimum(c0, c1)[:, :2]
    hi = np.maximum(c0, c1)[:, :2]
    for _ in range(3):
        level = top.query(lo - rho[:, None], hi + rho[:, None]) + stock_map.g
        rho = np.minimum(rho, np.where(np.isfinite(level), reach(zero, zero, level, idx), rho))
    mom = Moments(stock_map)
    b, c, a = _fit_planes(c0, c1, rho, stock_map, mom)
    for _ in range(rounds):
        # only moves whose flutes reach under their plane are worth a tighter one
        sel = np.flatnonzero(np.isfinite(a))
        sel = sel[lowest(b[sel], c[sel], sel) <= a[sel]]
        if not len(sel):
            break
        rho_k = np.minimum(reach(b[sel], c[sel], a[sel], sel), rho[sel])
        b[sel], c[sel], a[sel] = _fit_planes(c0[sel], c1[sel], rho_k, stock_map, mom)
        rho[sel] = rho_k
    return b, c, a


# ----------------------------------------------------------------------------- path
BALL_PATH_CHUNK_STEPS = 32_768
"""Moves whose interpolated poses :func:`ball_path` asks the motion for at once: a
``Motion.between`` record is ~0.6 KB per move (rotations, origins, offsets, CL, axes),
60 MB at 94,108 steps when taken for all moves at once (issue 13: 10^6 steps). Each
move's samples depend on that move alone, so the chunk changes no value (tested)."""


def ball_path(motion, chord_mm: float, max_sub: int = 64,
              chunk: int = BALL_PATH_CHUNK_STEPS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Samples of the ball-centre path in P, their tool axes, and the step owning each segment.

    Step poses, plus interior samples of every move whose path bends (``"legs"``
    interpolation): a move whose midpoint lies ``e`` off its chord gets
    ``ceil(sqrt(4 e / chord_mm))`` pieces (a sagitta shrinks as 1/n^2), so the
    polyline is within about ``chord_mm / 4`` of the path. Linear moves (``"pose"``)
    are exact with one piece. The interpolated poses are asked for ``chunk`` moves
    (or samples) at a time (:data:`BALL_PATH_CHUNK_STEPS`).

    Returns ``points (M, 3)``, ``axes (M, 3)`` and ``owner (M - 1,)``: segment k
    (points k..k+1) is part of the move into step ``owner[k]``. A single pose is
    returned twice, a move of length zero owned by step 0 (so both methods cut
    the tool there).
    """
    cl = np.asarray(motion.steps.cl_workpiece, float)
    ax = np.asarray(motion.steps.axis, float)
    N = len(cl)
    if N == 1:  # one pose: a move of length zero into step 0, so that it cuts like any other
        return np.repeat(cl, 2, axis=0), np.repeat(ax, 2, axis=0), np.zeros(1, int)
    if N < 1:
        return cl.copy(), ax.copy(), np.zeros(0, int)
    chunk = max(1, int(chunk))
    steps = np.arange(1, N)
    e = np.empty(N - 1)
    for a in range(0, N - 1, chunk):
        b = min(a + chunk, N - 1)
        mid = motion.between(steps[a:b], np.full(b - a, 0.5)).cl_workpiece
        e[a:b] = np.linalg.norm(mid - 0.5 * (cl[a:b] + cl[a + 1:b + 1]), axis=1)
    nsub = np.clip(np.ceil(np.sqrt(4 * e / max(chord_mm, 1e-12))), 1, max_sub).astype(int)
    if np.all(nsub == 1):
        return cl.copy(), ax.copy(), steps.copy()
    own = np.repeat(steps, nsub - 1)
    frac = fractions_of(nsub, 1)
    pts = np.empty((1 + nsub.sum(), 3))
    axes = np.empty_like(pts)
    pos = np.cumsum(nsub)  # where each step lands (step n at pos[n-1])
    is_step = np.zeros(len(pts), bool)
    is_step[0] = True
    is_step[pos] = True
    pts[0], axes[0] = cl[0], ax[0]
    pts[pos], axes[pos] = cl[1:], ax[1:]
    where = np.flatnonzero(~is_step)
    for a in range(0, len(own), chunk):
        b = min(a + chunk, len(own))
        inner = motion.between(own[a:b], frac[a:b])
        pts[where[a:b]], axes[where[a:b]] = inner.cl_workpiece, inner.axis
    return pts, axes, np.repeat(steps, nsub)


def merge_straight_runs(points: np.ndarray, delta: float, axes: np.ndarray | None = None,
                        lever: float | np.ndarray = 0.0, max_run: int = 64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge consecutive path segments into chords where every sample lies within ``delta``.

    Returns ``(i0 (K,), i1 (K,), shrink (K,))``: capsule k is the chord from
    sample ``i0[k]`` to ``i1[k]`` with the cutter shrunk by ``shrink[k]``, the
    largest distance of a merged sample from its chord plus ``lever`` times the
    largest angle (rad) between the run's tool axes and its end axes (so that
    a cutter point ``lever`` mm from the ball centre moves by at most that much; the
    ball itself does not change under a turn about its centre, so ``lever`` is
    the distance from the centre of the farthest flute point that can reach the
    stock, ``hypot(axial height, R)``, a scalar or one value per sample, the run
    using its largest): each
    merged capsule lies inside the union of the capsules it replaces, to first
    order in the axis change. ``delta = 0`` merges exactly straight, constant-axis runs.
    """
    P = np.asarray(points, float)
    A = None if axes is None else np.asarray(axes, float)
    M = len(P)
    if M < 2:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0)

    lev = np.broadcast_to(np.asarray(lever, float), (M,))

    def dev(i, j):
        d = max_chord_dev(P, i, j)
        lv = float(lev[i:j + 1].max())
        if A is not None and lv > 0:
            ca = np.clip(A[i:j + 1] @ A[i], -1, 1).min()
            cb = np.clip(A[i:j + 1] @ A[j], -1, 1).min()
            d += lv * float(np.arccos(min(ca, cb)))
        return d

    # span 2 for every start at once: where even that fails, the run is the single segment
    no2 = np.ones(M, bool)
    if M >= 3:
        a, q, b = P[:-2], P[1:-1], P[2:]
        d = b - a
        dd = np.einsum("ij,ij->i", d, d)
        with np.errstate(invalid="ignore", divide="ignore"):
            t = np.clip(np.einsum("ij,ij->i", q - a, d) / dd, 0, 1)
        d2 = np.where(dd > 0, np.linalg.norm(q - (a + t[:, None] * d), axis=1), np.linalg.norm(q - a, axis=1))
        if A is not None:
            lv = np.maximum.reduce([lev[:-2], lev[1:-1], lev[2:]])
            ca = np.minimum(np.einsum("ij,ij->i", A[1:-1], A[:-2]), np.einsum("ij,ij->i", A[2:], A[:-2]))
            cb = np.minimum(np.einsum("ij,ij->i", A[:-2], A[2:]), np.einsum("ij,ij->i", A[1:-1], A[2:]))
            d2 = d2 + np.where(lv > 0, lv * np.arccos(np.clip(np.minimum(ca, cb), -1, 1)), 0.0)
        no2[:-2] = d2 > delta * (1 + 1e-9) + 1e-15
    starts, ends, shr = [], [], []
    i = 0
    while i < M - 1:
        if no2[i]:
            starts.append(i)
            ends.append(i + 1)
            shr.append(0.0)
            i += 1
            continue
        best, best_dev = i + 1, 0.0
        span = 2
        lo_ok = i + 1
        while span <= max_run and i + span < M:
            j = i + span
            dj = dev(i, j)
            if dj <= delta:
                best, best_dev, lo_ok = j, dj, j
                span *= 2
            else:
                hi = j
                while hi - lo_ok > 1:
                    mid = (lo_ok + hi) // 2
                    dm = dev(i, mid)
                    if dm <= delta:
                        lo_ok, best, best_dev = mid, mid, dm
                    else:
                        hi = mid
                break
        starts.append(i)
        ends.append(best)
        shr.append(best_dev)
        i = best
    return np.asarray(starts), np.asarray(ends), np.asarray(shr)


def flute_lever(centres: np.ndarray, axes: np.ndarray, top: np.ndarray, R: float, flute_length: float) -> np.ndarray:
    """Distance from the ball centre of the farthest flute point that can reach below ``top`` (M,).

    A flute point at axial height h (0..flute_length) lies up to R off the axis,
    so its lowest is at ``z + h t_z - R sin(tilt)``: it can reach height ``top``
    only if ``h <= (top - z + R sin(tilt)) / t_z``; it is ``hypot(h, R)`` from the
    centre, which bounds how far a turn of the axis by phi moves it (phi times
    that). 0 where no flute point reaches (the ball does not change under a turn
    about its centre). The tilt term, the 1/t_z and the radius are all needed: the
    vertical gap ``top - z`` alone is too short a lever (test).
    """
    A = np.asarray(axes, float)
    sin_tilt = np.hypot(A[:, 0], A[:, 1])
    t_z = np.maximum(A[:, 2], 1e-6)
    h = np.clip((np.asarray(top, float) - np.asarray(centres, float)[:, 2] + R * sin_tilt) / t_z, 0.0, flute_length)
    reach = np.asarray(top, float) - np.asarray(centres, float)[:, 2] + R * sin_tilt > 0.0
    return np.where(reach, np.hypot(h, R), 0.0)


def max_chord_dev(P: np.ndarray, i: int, j: int) -> float:
    """Largest distance of the points ``P[i+1 : j]`` from the segment ``P[i] -> P[j]``: how far a
    merged straight run strays from its chord (:func:`merge_straight_runs`; public: tested)."""
    a, b = P[i], P[j]
    q = P[i + 1 : j]
    d = b - a
    dd = float(d @ d)
    if dd == 0:
        return float(np.max(np.linalg.norm(q - a, axis=1), initial=0.0))
    t = np.clip((q - a) @ d / dd, 0, 1)
    # distance of each sample to the chord, and (for a monotone chord) the chord to the path:
    dev = float(np.max(np.linalg.norm(q - (a + t[:, None] * d), axis=1), initial=0.0))
    if np.any(np.diff(np.r_[0.0, t, 1.0]) < 0):  # the path turns back along the chord: do not merge
        return math.inf
    return dev


def flute_items(c0, c1, a0, a1, scale, planes, corners: np.ndarray,
                chunk: int = 256) -> tuple[list[int], list[tuple[np.ndarray, np.ndarray, float]]]:
    """The flutes' swept hulls that reach under their clip planes: ``(move indices, items)``.

    An item ``(corners, normal, offset)``: the hull of both poses' corners
    (scaled about CL by ``scale``), cut to the half-space ``normal . x <=
    offset``, the move's plane ``z - b x - c y <= a`` (:func:`plane_clips`) that
    holds all the stock under the flutes' reach: the cut keeps exactly the part
    of the hull that can meet stock. A move whose corners all lie above its
    plane has a hull above it (convex) and is left out. (Dropping corners
    before the hull instead, as a level clip does, is not exact: the hull of
    two turned poses has long diagonal edges without corners along them, and a
    test found such hulls short of the stock by up to 5 um.)
    """
    b, c, a = planes
    moves, items = [], []
    s = np.sqrt(1.0 + b * b + c * c)
    for s0 in range(0, len(c0), chunk):
        sl = slice(s0, min(s0 + chunk, len(c0)))
        live = np.flatnonzero(np.isfinite(a[sl])) + s0
        if not len(live):
            continue
        Q = np.concatenate([posed_corners(c0[live], a0[live], scale[live], corners),
                            posed_corners(c1[live], a1[live], scale[live], corners)], axis=1)
        h = Q[:, :, 2] - b[live, None] * Q[:, :, 0] - c[live, None] * Q[:, :, 1]
        for k in np.flatnonzero(h.min(axis=1) <= a[live]):
            m = int(live[k])
            moves.append(m)
            # a copy: a view would keep the whole chunk's corners alive for as long as the item
            items.append((Q[k].copy(), np.array([-b[m], -c[m], 1.0]) / s[m], float(a[m] / s[m])))
    return moves, items
