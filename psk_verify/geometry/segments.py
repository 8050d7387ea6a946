"""Exact small-geometry distances, vectorized (numpy only).

Segment-segment distance follows Ericson, *Real-Time Collision Detection* (2005),
sec. 5.1.9 (ClosestPtSegmentSegment), with the parallel case handled without a
division by zero. Everything broadcasts over leading axes.
"""
from __future__ import annotations

import numpy as np

__all__ = ["segment_distance", "point_segment_distance", "clip_segments_to_box"]


def segment_distance(p1, q1, p2, q2, *, return_params: bool = False):
    """Distance between segments ``p1-q1`` and ``p2-q2`` (arrays (..., 3)).

    Returns ``d`` (...,) and, with ``return_params``, the parameters ``s, t`` in
    [0, 1] of the closest points ``p1 + s (q1 - p1)`` and ``p2 + t (q2 - p2)``.
    The algorithm is :func:`segment_distance_components`' (tested against a
    numerical minimisation).

    >>> import numpy as np
    >>> float(segment_distance(np.r_[0., 0, 0], np.r_[1., 0, 0], np.r_[0., 1, 1], np.r_[1., 1, 1]))  # parallel
    1.4142135623730951
    """
    p1 = np.asarray(p1, float)
    p2 = np.asarray(p2, float)
    d1 = np.asarray(q1, float) - p1
    d2 = np.asarray(q2, float) - p2
    parts = [tuple(v[..., i] for i in range(3)) for v in (p1, d1, p2, d2)]
    d, s, t = _segment_closest(*parts)
    return (d, s, t) if return_params else d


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
    segment 1 is ``p1 + s d1``, segment 2 ``p2 + t d2``, s, t in [0, 1]. Component
    arrays avoid numpy's slow reductions over a short trailing axis of 3.
    """
    return _segment_closest(p1, d1, p2, d2)[0]


def _segment_closest(p1, d1, p2, d2):
    """Ericson's closest points (Real-Time Collision Detection 5.1.9) on component
    tuples: returns (distance, s, t). Parallel segments (``a e - b^2 <= 1e-14 a e``)
    take s = 0 (then the best t, and s again if t was clamped); a segment that is a
    point has parameter 0."""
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
    # degenerate segments (Ericson's first cases): segment 2 a point -> t = 0, s = clamp(-c / a);
    # segment 1 a point -> s = 0 (t is already clamp(f / e) from the parallel branch)
    point2 = e <= tiny
    s = np.where(point2, np.clip(-c / a_safe, 0.0, 1.0), s)
    t = np.where(point2, 0.0, t)
    s = np.where(a > tiny, s, 0.0)
    dx = rx + s * d1[0] - t * d2[0]
    dy = ry + s * d1[1] - t * d2[1]
    dz = rz + s * d1[2] - t * d2[2]
    return np.sqrt(dx * dx + dy * dy + dz * dz), s, t


def clip_segments_to_box(p0, d, lo, hi) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Fractions ``[f0, f1]`` of the segments ``p0 + f d`` (f in [0, 1]; arrays (N, 3)) inside the
    box ``lo <= x <= hi`` (broadcastable to (N, 3); infinite sides allowed), by slab clipping.

    Returns ``(f0, f1, hit)``; where ``hit`` is False the segment misses the box and
    ``f0 = f1 = 1``. Used to sample moves only where they can matter (issue 18: work
    bounded by the job, not by the coordinates).
    """
    p0, d = np.asarray(p0, float), np.asarray(d, float)
    lo, hi = np.broadcast_to(np.asarray(lo, float), p0.shape), np.broadcast_to(np.asarray(hi, float), p0.shape)
    n = len(p0)
    t0, t1 = np.zeros(n), np.ones(n)
    with np.errstate(divide="ignore", invalid="ignore"):
        for k in range(p0.shape[1]):
            still = d[:, k] == 0
            inside = (p0[:, k] >= lo[:, k]) & (p0[:, k] <= hi[:, k])
            a = (lo[:, k] - p0[:, k]) / np.where(still, 1.0, d[:, k])
            b = (hi[:, k] - p0[:, k]) / np.where(still, 1.0, d[:, k])
            t0 = np.where(still, np.where(inside, t0, 2.0), np.maximum(t0, np.nan_to_num(np.minimum(a, b), nan=-np.inf)))
            t1 = np.where(still, np.where(inside, t1, -1.0), np.minimum(t1, np.nan_to_num(np.maximum(a, b), nan=np.inf)))
    hit = t0 <= t1
    return np.where(hit, np.clip(t0, 0.0, 1.0), 1.0), np.where(hit, np.clip(t1, 0.0, 1.0), 1.0), hit
