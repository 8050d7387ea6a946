"""Rapid moves in the cut (issue 13): ``rapid_stock``, a rapid move whose ball enters the stock.

A rapid (APT ``RAPID``/``FROM``, Heidenhain ``FMAX``) positions the tool; it is not a
cutting move. The cut still sweeps it (the machine moves the tool there whatever the
program meant, and what it would remove is removed), but it does not define the part:
its path is left out of the machined region (``cc_samples``' ``keep``), so the stock
left under a rapid traverse is not excess. A rapid move whose ball goes deeper than
``Tolerances.contact_mm`` into the **initial** stock is ``rapid_stock`` at its step
(:func:`rapid_stock_steps`).

Why the initial stock: the stock a rapid meets is the initial one minus what earlier
cutting moves removed, which only the sequential cut knows. The initial stock holds at
least that material, so the test can flag a rapid that passes through a pocket cut
earlier (a false alarm, said in docs/decisions.md), never miss a rapid into material.
"""
from __future__ import annotations

import numpy as np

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


def rapid_stock_steps(path_pts: np.ndarray, owner: np.ndarray, rapid: np.ndarray, zmap: ZMap, radius: float,
                      depth_mm: float, steps: int) -> np.ndarray:
    """(steps,) bool: the rapid moves whose ball (radius R around the path's segments,
    the capsule ``seg (+) ball``) comes deeper than ``depth_mm`` below the map's
    material top at some node (``zmap``: the initial stock, frame P).

    Exact on the map's nodes (``capsule_bottom`` is the capsule's lowest point over a
    node): a ball dipping into the stock between nodes by less than the map's sampling
    error can pass unseen (the z-map's stated resolution). Each segment is split into
    pieces at most 2R long so that the nodes tested stay within a (4R + 2g)^2 box each.
    A rapid step 0 (the program's first pose, no move into it) is its ball at the pose.
    """
    out = np.zeros(steps, bool)
    rapid = np.asarray(rapid, bool)
    R = float(radius)
    g = zmap.g
    P = np.asarray(path_pts, float)
    segs = [(P[k], P[k + 1], int(owner[k])) for k in np.flatnonzero(rapid[np.asarray(owner, int)])] if len(owner) else []
    if steps and rapid[0] and (not len(owner) or owner[0] != 0):
        segs.append((P[0], P[0], 0))
    for a, b, step in segs:
        if out[step]:
            continue
        L = float(np.linalg.norm(b - a))
        m = max(1, int(np.ceil(L / (2 * R))))
        for q in range(m):
            c0 = a + (b - a) * (q / m)
            c1 = a + (b - a) * ((q + 1) / m)
            lo = np.minimum(c0, c1)[:2] - R
            hi = np.maximum(c0, c1)[:2] + R
            i0 = max(0, int(np.floor((lo[0] - zmap.x0) / g)))
            i1 = min(zmap.nx - 1, int(np.ceil((hi[0] - zmap.x0) / g)))
            j0 = max(0, int(np.floor((lo[1] - zmap.y0) / g)))
            j1 = min(zmap.ny - 1, int(np.ceil((hi[1] - zmap.y0) / g)))
            if i1 < i0 or j1 < j0:
                continue
            top = zmap.z[j0:j1 + 1, i0:i1 + 1]
            if not np.isfinite(top).any():
                continue
            X, Y = np.meshgrid(zmap.x0 + g * np.arange(i0, i1 + 1), zmap.y0 + g * np.arange(j0, j1 + 1))
            bottom = capsule_bottom(X, Y, c0, c1, R)
            if np.any(bottom < top - depth_mm):
                out[step] = True
                break
    return out
