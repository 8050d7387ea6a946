"""Rapid moves in the cut (issue 13): ``rapid_stock``, a rapid move whose ball enters the stock.

A rapid (APT ``RAPID``/``FROM``, Heidenhain ``FMAX``) positions the tool; it is not a
cutting move. The cut still sweeps it (the machine moves the tool there whatever the
program meant, and what it would remove is removed), but it does not define the part:
its path is left out of the machined region (``cc_samples``' ``keep``), so the stock
left under a rapid traverse is not excess. A rapid move whose ball goes deeper than
``Tolerances.contact_mm`` into the **in-process** stock (the initial stock minus every
move before it, on the z-map) is ``rapid_stock`` at its step (:func:`rapid_stock_steps`):
a retract from a cutting position leaves through material already cut and is not
flagged; a rapid plunge onto uncut stock is.
"""
from __future__ import annotations

import numpy as np

from ..geometry.segments import clip_segments_to_box
from .zmap import ZMap, capsule_bottom

__all__ = ["rapid_stock_steps", "rapid_segments"]


def rapid_segments(owner: np.ndarray, rapid: np.ndarray | None) -> np.ndarray | None:
    """Per segment of the ball path (``owner[k]`` = the step whose move it is part of):
    True where that move is a rapid; None when the program has no rapid."""
    if rapid is None:
        return None
    rapid = np.asarray(rapid, bool)
    if not rapid.any():
        return None
    return rapid[np.asarray(owner, int)] if len(owner) else np.zeros(0, bool)


def _reach_box(zmap: ZMap, R: float) -> tuple[np.ndarray, np.ndarray]:
    """Where a ball centre must be for the ball to reach a node of the map with material."""
    fin = np.isfinite(zmap.z)
    top = float(zmap.z[fin].max()) if fin.any() else -np.inf
    lo = np.array([zmap.x0 - R, zmap.y0 - R, -np.inf])
    hi = np.array([zmap.x0 + (zmap.nx - 1) * zmap.g + R, zmap.y0 + (zmap.ny - 1) * zmap.g + R, top + R])
    return lo, hi


def _pieces(c0: np.ndarray, c1: np.ndarray, max_len: float, box=None) -> tuple[np.ndarray, np.ndarray]:
    """Segments clipped to ``box`` (lo, hi; a segment missing it is dropped: it touches
    nothing of the map) and split into equal pieces at most ``max_len`` long (in order).
    The clip bounds the work by the map, not by the move: a rapid between rows 2e7 mm
    apart is a few pieces, not 4e6."""
    c0 = np.atleast_2d(np.asarray(c0, float))
    c1 = np.atleast_2d(np.asarray(c1, float))
    if box is not None and len(c0):
        f0, f1, hit = clip_segments_to_box(c0, c1 - c0, box[0], box[1])
        d = c1 - c0
        c0, c1 = (c0 + f0[:, None] * d)[hit], np.where(f1[:, None] == 1.0, c1, c0 + f1[:, None] * d)[hit]
    L = np.linalg.norm(c1 - c0, axis=1)
    m = np.maximum(1, np.ceil(L / max_len)).astype(int)
    k = np.repeat(np.arange(len(c0)), m)
    q = np.concatenate([np.arange(n) for n in m]) if len(m) else np.zeros(0, int)
    f0 = (q / m[k])[:, None]
    f1 = ((q + 1) / m[k])[:, None]
    d = c1[k] - c0[k]
    return c0[k] + f0 * d, np.where(f1 == 1.0, c1[k], c0[k] + f1 * d)


def _enters(zmap: ZMap, c0: np.ndarray, c1: np.ndarray, R: float, depth_mm: float) -> bool:
    """Whether the capsule ``seg(c0, c1) (+) ball(R)`` (a piece at most 2R long) comes
    more than ``depth_mm`` below the map's top at one of its nodes."""
    g = zmap.g
    lo = np.minimum(c0, c1)[:2] - R
    hi = np.maximum(c0, c1)[:2] + R
    i0 = max(0, int(np.floor((lo[0] - zmap.x0) / g)))
    i1 = min(zmap.nx - 1, int(np.ceil((hi[0] - zmap.x0) / g)))
    j0 = max(0, int(np.floor((lo[1] - zmap.y0) / g)))
    j1 = min(zmap.ny - 1, int(np.ceil((hi[1] - zmap.y0) / g)))
    if i1 < i0 or j1 < j0:
        return False
    top = zmap.z[j0:j1 + 1, i0:i1 + 1]
    if not np.isfinite(top).any():
        return False
    X, Y = np.meshgrid(zmap.x0 + g * np.arange(i0, i1 + 1), zmap.y0 + g * np.arange(j0, j1 + 1))
    return bool(np.any(capsule_bottom(X, Y, c0, c1, R) < top - depth_mm))


def rapid_stock_steps(path_pts: np.ndarray, owner: np.ndarray, rapid: np.ndarray, zmap: ZMap, radius: float,
                      depth_mm: float, steps: int) -> np.ndarray:
    """(steps,) bool: the rapid moves whose ball comes deeper than ``depth_mm`` into the
    in-process stock.

    ``zmap`` is the initial stock (frame P; not changed: a copy is cut). The path's
    segments are cut into the copy in order (``ZMap.cut_segments``, the ball's capsule
    per segment); before each rapid segment is cut, its capsule is tested against the
    copy: the material the moves before it left (rapid moves sweep too). Exact on the
    map's nodes (``capsule_bottom`` is the capsule's lowest point over a node): a dip
    between nodes smaller than the map's sampling error can pass unseen, the z-map's
    stated resolution. Segments are clipped to where the ball can reach the map and cut
    and tested in pieces at most 2R long, so every window is within (4R + 2g)^2 and the
    work follows the map, whatever the move's length. A rapid step 0 (the
    program's first pose, with no move into it) is its ball at the pose against the
    initial stock.
    """
    out = np.zeros(steps, bool)
    rapid = np.asarray(rapid, bool)
    owner = np.asarray(owner, int)
    R = float(radius)
    P = np.asarray(path_pts, float)
    work = zmap.copy()
    box = _reach_box(zmap, R)
    if steps and rapid[0] and (not len(owner) or owner[0] != 0):
        out[0] = _enters(work, P[0], P[0], R, depth_mm)
    done = 0
    for k in np.flatnonzero(rapid[owner]) if len(owner) else ():
        if k > done:  # the moves before it
            a, b = _pieces(P[done:k], P[done + 1:k + 1], 2 * R, box)
            work.cut_segments(a, b, R)
        a, b = _pieces(P[k], P[k + 1], 2 * R, box)
        if not out[owner[k]]:
            out[owner[k]] = any(_enters(work, a[q], b[q], R, depth_mm) for q in range(len(a)))
        work.cut_segments(a, b, R)
        done = k + 1
    return out
