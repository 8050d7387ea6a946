"""ellipsoid: split from surface.py (issue 12). TODO: say what this module is and why."""
from __future__ import annotations
import numpy as np

__all__ = ['ellipsoid_closest_point']
_EPS = np.finfo(float).eps


# --------------------------------------------------------------------------------------
# Exact distance to an N-dimensional ellipsoid (Eberly), vectorized
# --------------------------------------------------------------------------------------
def ellipsoid_closest_point(points, semi_axes, *, max_iterations: int = 200):
    """Exact signed distance, closest point and outward normal for an axis-aligned ellipsoid.

    Parameters
    ----------
    points : array (..., N)
        Query points, ellipsoid centred at the origin with axes along the coordinates.
    semi_axes : array (N,)
        Positive semi-axes (any order, equal values allowed).

    Returns
    -------
    dist : (...,) signed distance, positive outside.
    closest : (..., N) closest point on the ellipsoid surface.
    normal : (..., N) unit outward normal of the surface at ``closest``.

    Method (Eberly 2013, sec. 2-3): reflect into the first orthant, sort the axes
    ``e_0 >= ... >= e_{N-1}``, and write the closest point as
    ``x_i = r_i y_i / (sigma + d_i)`` with ``r_i = (e_i/e_min)²`` and
    ``d_i = r_i - 1 >= 0`` (Eberly's ``s`` is ``sigma - 1``). ``sigma > 0`` is the root of
    ``F(sigma) = sum (r_i z_i / (sigma + d_i))² - 1``, ``z_i = y_i / e_i``, strictly
    decreasing and convex, so Newton's method started on the left of the root
    (``F >= 0``) increases monotonically to it; a bracket ``[lo, hi]`` (Eberly's bounds)
    with a bisection fallback makes every step safe. Working in ``sigma`` (not ``s``)
    keeps full relative precision near the pole, i.e. for points near the planes of
    the smallest axes. When every coordinate along the smallest axis is 0 and
    ``F(0) <= 0`` (inside, near the centre) the closest point leaves that plane:
    ``x_i = r_i y_i / d_i`` and the smallest-axis coordinate fills the rest (Eberly's
    special case ``y_{N-1} = 0``); it is put on the + side of the last such axis.
    The signed distance is ``(sigma - 1) |q|``, ``q_i = y_i / (sigma + d_i)``, since
    ``x - y = (1 - sigma) q`` and the outward normal is ``q / |q|``.
    """
    p = np.asarray(points, dtype=float)
    e = np.asarray(semi_axes, dtype=float).reshape(-1)
    n_dim = e.size
    if p.shape[-1] != n_dim:
        raise ValueError(f"points must have last dimension {n_dim}, got shape {p.shape}")
    if not np.all(np.isfinite(e)) or np.any(e <= 0):
        raise ValueError(f"semi-axes must be positive and finite, got {e}")
    lead_shape = p.shape[:-1]
    y_all = p.reshape(-1, n_dim)
    order = [int(i) for i in np.argsort(-e, kind="stable")]
    es = [float(e[i]) for i in order]
    emin = es[-1]
    r = [(ei / emin) ** 2 for ei in es]
    d = [(ei - emin) * (ei + emin) / emin**2 for ei in es]  # r - 1, exactly 0 for equal axes
    mingroup = [di == 0 for di in d]
    ysig = [y_all[:, i] + 0.0 for i in order]  # + 0.0 turns -0.0 into +0.0
    # coordinates below 1e-150 e_min are zero (keeps q² / sigma from overflowing for
    # subnormal inputs; moves the answer by < 1e-150 mm); their signs are kept
    flush = 1e-150 * emin
    ys = [np.abs(c) for c in ysig]
    ys = [np.where(c < flush, 0.0, c) for c in ys]
    nn = [ri * yi / ei for ri, yi, ei in zip(r, ys, es)]  # r_i z_i
    g = sum((yi / ei) ** 2 for yi, ei in zip(ys, es)) - 1.0
    m = y_all.shape[0]

    pole = np.zeros(m, bool)
    for yi, mg in zip(ys, mingroup):
        if mg:
            pole |= yi > 0
    # F at sigma = 0 without the (zero) smallest-axis terms: decides the special case
    f0 = sum((ni / di) ** 2 for ni, di, mg in zip(nn, d, mingroup) if not mg) - 1.0
    degenerate = ~pole & (f0 <= 0)
    on_surface = (g == 0) & ~degenerate
    solve = ~degenerate & ~on_surface

    sigma = np.ones(m)
    if solve.all():
        sigma = _solve_sigma([ni.copy() for ni in nn], d, g, max_iterations)
    else:
        idx = np.nonzero(solve)[0]
        if idx.size:
            sigma[idx] = _solve_sigma([ni[idx] for ni in nn], d, g[idx], max_iterations)

    # q_i = y_i / (sigma + d_i); sigma > 0 wherever a smallest-axis y_i is nonzero
    with np.errstate(divide="ignore", invalid="ignore"):
        qv = [yi / (sigma + di) if not mg else np.where(yi == 0, 0.0, yi / sigma)
              for yi, di, mg in zip(ys, d, mingroup)]
    qn = np.sqrt(sum(q * q for q in qv))
    dist = (sigma - 1.0) * qn
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(qn > 0, 1.0 / qn, 0.0)
    closest = [ri * q for ri, q in zip(r, qv)]
    normal = [q * inv for q in qv]
    special = on_surface | degenerate
    if special.any():
        C = np.stack(closest, axis=1)
        Nm = np.stack(normal, axis=1)
        Y = np.stack(ys, axis=1)
        E = np.array(es)
        if on_surface.any():
            grad = Y[on_surface] / E**2
            C[on_surface] = Y[on_surface]
            Nm[on_surface] = grad / np.linalg.norm(grad, axis=1, keepdims=True)
            dist[on_surface] = 0.0
        if degenerate.any():
            yd = Y[degenerate]
            mg = np.array(mingroup)
            dd = np.where(mg, 1.0, np.array(d))
            xd = np.where(mg, 0.0, np.array(r) * yd / dd)
            last = int(np.nonzero(mg)[0][-1])
            rest = 1.0 - np.sum(np.where(mg, 0.0, (xd / E) ** 2), axis=1)
            xd[:, last] = emin * np.sqrt(np.maximum(rest, 0.0))
            grad = xd / E**2
            C[degenerate] = xd
            Nm[degenerate] = grad / np.linalg.norm(grad, axis=1, keepdims=True)
            dist[degenerate] = -np.linalg.norm(xd - yd, axis=1)
        closest = [C[:, k] for k in range(n_dim)]
        normal = [Nm[:, k] for k in range(n_dim)]

    out_c = np.empty((m, n_dim))
    out_n = np.empty((m, n_dim))
    for k, i in enumerate(order):
        out_c[:, i] = np.copysign(closest[k], ysig[k])
        out_n[:, i] = np.copysign(normal[k], ysig[k])
    return (
        dist.reshape(lead_shape),
        out_c.reshape(lead_shape + (n_dim,)),
        out_n.reshape(lead_shape + (n_dim,)),
    )


def _solve_sigma(nn, d, g, max_iterations):
    """Root ``sigma > 0`` of ``F = sum (nn_i/(sigma + d_i))² - 1`` (see ellipsoid_closest_point).

    Newton from the left (``F(lo) >= 0``) on ``Phi = 1 - (F + 1)^(-1/2)``, convex and
    decreasing like F, so every Newton iterate stays left of the root; bisection when a
    step leaves the bracket. A
    Newton iterate with ``F < 0`` can only come from rounding: it is accepted as the
    root. Works column by column on a shrinking active set (speed: ~1e6 points/s).
    """
    cols = list(nn)
    dl = [float(x) for x in d]
    tiny = 1e-300  # sigma > 0 keeps 0/(sigma + 0) = 0 for the zero smallest-axis terms
    lo = np.maximum.reduce([c - di for c, di in zip(cols, dl)])
    lo = np.where(lo > 0, lo, tiny)  # only the special case y_min = 0 can give lo <= 0
    nrm = np.sqrt(sum(c * c for c in cols))
    hi = np.where(g > 0, nrm, 1.0)
    # outside, a tighter left bound: F(|n| - d_max) >= sum n_i² / |n|² - 1 = 0
    lo = np.where(g > 0, np.maximum(lo, nrm - max(dl)), lo)
    lo = np.minimum(lo, hi)
    # x: the current iterate, starts at lo (F(lo) >= 0)
    active = np.arange(lo.size)
    ca = cols
    x, la, ha = lo.copy(), lo.copy(), hi.copy()
    newton = np.ones(lo.size, bool)
    for _ in range(max_iterations):
        f = -1.0
        fp = 0.0
        for c, di in zip(ca, dl):
            q = c / (x + di)
            q2 = q * q
            f = f + q2
            fp = fp + q2 / (x + di)
        pos = f >= 0
        # a Newton iterate from the left with F < 0 is rounding: accept it as the root
        root = (newton & ~pos) | (f == 0)
        la = np.where(pos, x, la)
        ha = np.where(pos, ha, x)
        # Newton on Phi = 1 - H^(-1/2), H = F + 1 = sum q²: Phi is convex decreasing like F
        # (1/sqrt(H) is concave) and exactly linear for a single term, so steps from the
        # left stay left of the root and take 3-5 iterations instead of 8-10.
        # step = -Phi/Phi' = H (sqrt(H) - 1) / S1, S1 = sum q²/(x + d) (= -F'/2)
        H = f + 1.0
        step = H * f / ((np.sqrt(H) + 1.0) * fp)
        nxt = x + step
        newton = pos & (nxt < ha)  # NaN-safe
        nxt = np.where(newton, nxt, 0.5 * (la + ha))
        done = root | (newton & (step <= 2 * _EPS * x)) | (ha - la <= 2 * _EPS * ha)
        lo[active] = np.where(root, x, np.where(newton & done, nxt, la))
        hi[active] = ha
        keep = ~done
        if not keep.any():
            break
        active = active[keep]
        ca = [c[keep] for c in ca]
        x, la, ha, newton = nxt[keep], la[keep], ha[keep], newton[keep]
    return lo
