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


def segment_distance_components(p1, d1, p2, d2):
    """:func:`segment_distance` on component tuples, for speed on large batches.

    ``p1, d1, p2, d2`` are each a tuple ``(x, y, z)`` of broadcastable arrays:
    segment 1 is ``p1 + s d1``, segment 2 ``p2 + t d2``, s, t in [0, 1]. Same
    algorithm (Ericson 5.1.9) and parallel handling; about 3x faster than the
    (..., 3) form because no small trailing axis is reduced.
    """
    rx, ry, rz = p1[0] - p2[0], p1[1] - p2[1], p1[2] - p2[2]
    a = d1[0] * d1[0] + d1[1] * d1[1] + d1[2] * d1[2]
    e = d2[0] * d2[0] + d2[1] * d2[1] + d2[2] * d2[2]
    b = d1[0] * d2[0] + d1[1] * d2[1] + d1[2] * d2[2]
    c = d1[0] * rx + d1[1] * ry + d1[2] * rz
    f = d2[0] * rx + d2[1] * ry + d2[2] * rz
    denom = a * e - b * b
    tiny = 1e-300
    a_safe = np.where(a > tiny, a, 1.0)
    e_safe = np.where(e > tiny, e, 1.0)
    parallel = denom <= 1e-14 * a * e
    s = np.where(parallel, 0.0, np.clip((b * f - c * e) / np.where(parallel, 1.0, denom), 0.0, 1.0))
    t = (b * s + f) / e_safe
    s = np.where(t < 0.0, np.clip(-c / a_safe, 0.0, 1.0), np.where(t > 1.0, np.clip((b - c) / a_safe, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    s = np.where(a > tiny, s, 0.0)
    t = np.where(e > tiny, t, 0.0)
    dx = rx + s * d1[0] - t * d2[0]
    dy = ry + s * d1[1] - t * d2[1]
    dz = rz + s * d1[2] - t * d2[2]
    return np.sqrt(dx * dx + dy * dy + dz * dz)
