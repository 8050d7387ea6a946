"""Exact small-geometry distances, vectorized (numpy only).

Segment-segment distance follows Ericson, *Real-Time Collision Detection* (2005),
sec. 5.1.9 (ClosestPtSegmentSegment), with the parallel case handled without a
division by zero. Everything broadcasts over leading axes.
"""
from __future__ import annotations

import numpy as np

__all__ = ["segment_distance", "point_segment_distance"]


def segment_distance(p1, q1, p2, q2, *, return_params: bool = False):
    """Distance between segments ``p1-q1`` and ``p2-q2`` (arrays (..., 3)).

    Returns ``d`` (...,) and, with ``return_params``, the parameters ``s, t`` in
    [0, 1] of the closest points ``p1 + s (q1 - p1)`` and ``p2 + t (q2 - p2)``.

    >>> import numpy as np
    >>> float(segment_distance(np.r_[0., 0, 0], np.r_[1., 0, 0], np.r_[0., 1, 1], np.r_[1., 1, 1]))  # parallel
    1.4142135623730951
    """
    p1 = np.asarray(p1, float)
    p2 = np.asarray(p2, float)
    d1 = np.asarray(q1, float) - p1
    d2 = np.asarray(q2, float) - p2
    r = p1 - p2
    a = np.einsum("...i,...i->...", d1, d1)
    e = np.einsum("...i,...i->...", d2, d2)
    f = np.einsum("...i,...i->...", d2, r)
    c = np.einsum("...i,...i->...", d1, r)
    b = np.einsum("...i,...i->...", d1, d2)
    denom = a * e - b * b
    tiny = 1e-300
    a_safe = np.where(a > tiny, a, 1.0)
    e_safe = np.where(e > tiny, e, 1.0)
    # s on the infinite lines, clamped; parallel (denom ~ 0): pick s = 0
    parallel = denom <= 1e-14 * a * e
    s = np.where(parallel, 0.0, np.clip((b * f - c * e) / np.where(parallel, 1.0, denom), 0.0, 1.0))
    t = (b * s + f) / e_safe
    # t outside [0, 1]: clamp and recompute s
    t_lo = t < 0.0
    t_hi = t > 1.0
    s = np.where(t_lo, np.clip(-c / a_safe, 0.0, 1.0), s)
    s = np.where(t_hi, np.clip((b - c) / a_safe, 0.0, 1.0), s)
    t = np.clip(t, 0.0, 1.0)
    # degenerate segments (points)
    s = np.where(a > tiny, s, 0.0)
    t = np.where(e > tiny, t, np.where(a > tiny, t, 0.0))
    c1 = p1 + s[..., None] * d1
    c2 = p2 + t[..., None] * d2
    d = np.linalg.norm(c1 - c2, axis=-1)
    if return_params:
        return d, s, t
    return d


def point_segment_distance(x, p, q):
    """Distance from points ``x`` to segments ``p-q`` (broadcasting (..., 3))."""
    x = np.asarray(x, float)
    p = np.asarray(p, float)
    d = np.asarray(q, float) - p
    dd = np.einsum("...i,...i->...", d, d)
    s = np.clip(np.einsum("...i,...i->...", x - p, d) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    return np.linalg.norm(x - (p + s[..., None] * d), axis=-1)
