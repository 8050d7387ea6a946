"""The volume a ball sweeps along a polyline, as closed tube meshes inscribed in it.

Why tubes: the capsule of every move (hull of the two end balls) overlaps ~2R /
spacing of its neighbours along the pass (10 at R = 2.5 mm, 0.5 mm spacing), and
unioning those overlaps is most of a capsule cut's cost. A tube around a run of
the path has one surface: rings of ``K`` corners on the ball at every path
point, in the plane through it normal to the path (the bisector of the two
segments at an interior point), consecutive rings joined by triangle bands,
the end closed by a polygonal hemisphere, the start too unless the previous
piece ended there (then by the flat first ring: :func:`tube_mesh`). Pieces
overlap only where passes do, so their union is several times cheaper than the
capsules' (benchmark numbers: docs/decisions.md).

Inscribed: every corner lies on a ball of radius ``r`` about a path point; a
band triangle has its corners on two consecutive balls, so it lies in their
hull (the capsule of that segment); a cap lies in its end ball. So the tube is
inside the true sweep: faceting leaves excess, never gouge.

Embedded (no self-intersection, which a boolean cannot take): a piece keeps
every later ring strictly on the front side of every earlier ring's plane and
every earlier ring behind every later ring's plane. Then band i lies between
planes i and i+1 and meets the other bands only in its two rings, and the caps
lie outside all bands (see :func:`_embedded`). Pieces split where a turn is too
sharp for the chord budget or where the ring test fails; each piece is
then a closed, embedded, inscribed surface.

Chord error (how far inside the true sweep the tube's surface can be), computed
from the built geometry, not estimated: for band i, in cylinder coordinates
about segment i's line, its triangle corners lie at radius >= rho within an
angular span alpha, so the triangle is at least ``rho cos(alpha / 2)`` from the
line (hence from the segment); the caps' facet planes are at least ``r (1 -
e_cap)`` from their centres. A point of the final surface within that
inradius of any segment would be inside the tube around it, so the surface is
within ``r - min inradius`` of the sweep of radius r.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MAX_RINGS = 1024
"""Longest piece (rings): bounds the ring test's all-pairs cost."""

_TOL = 1e-5
"""Ring clearance (mm) demanded by the ring test: above float32 rounding of coordinates near 100 mm."""


@dataclass(frozen=True)
class TubeSpec:
    """How a tube is faceted: ``sides`` ring corners, ``cap_steps`` latitude steps per cap, and the
    largest turn (rad) allowed at an interior ring."""

    radius: float
    sides: int
    cap_steps: int
    max_turn: float
    cap_error: float  # mm, exact: r minus the smallest cap facet-plane distance from its centre


def _cap_unit(sides: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Latitudes (rad, from the base ring toward the pole, pole excluded) and the unit cap's chord error."""
    lat = np.linspace(0.0, 0.5 * math.pi, steps + 1)
    phi = np.linspace(0.0, 2 * math.pi, sides, endpoint=False)
    rings = np.stack([np.c_[np.cos(l) * np.cos(phi), np.cos(l) * np.sin(phi), np.full(sides, np.sin(l))]
                      for l in lat[:-1]])
    pole = np.array([0.0, 0.0, 1.0])
    planes = []
    for a, b in zip(rings[:-1], rings[1:]):
        n = np.cross(np.roll(a, -1, 0) - a, b - a)  # the planar trapezoid (a_k, a_k+1, b_k+1, b_k)
        planes.append(np.abs(np.einsum("ij,ij->i", n, a)) / np.linalg.norm(n, axis=1))
    top = rings[-1]
    n = np.cross(np.roll(top, -1, 0) - top, pole - top)
    planes.append(np.abs(np.einsum("ij,ij->i", n, top)) / np.linalg.norm(n, axis=1))
    return lat[:-1], float(1.0 - np.min(np.concatenate(planes)))


def tube_spec(radius: float, chord_mm: float) -> TubeSpec:
    """The coarsest faceting whose stated chord error is within ``chord_mm`` on turns up to ``max_turn``.

    A quarter of the budget goes to the turn: at a ring whose path turns by
    theta the ring sits ``r (1 - cos(theta / 2))`` inside the sweep on the
    outside and inside of the bend; the sides take the rest:
    ``r (1 - cos(pi / K) cos(theta_max / 2)) <= 0.9 chord`` (the last tenth for
    twist between rings, which :func:`tube_error` measures).
    """
    r = float(radius)
    c = max(float(chord_mm), 1e-9)
    half = math.acos(max(0.0, 1.0 - 0.25 * c / r))
    need = (1.0 - 0.9 * c / r) / math.cos(half)
    sides = max(8, int(math.ceil(math.pi / math.acos(min(1.0, need)))) if need < 1 else 8)
    steps = max(2, int(math.ceil(sides / 4)))
    while True:
        _, err = _cap_unit(sides, steps)
        if r * err <= 0.9 * c or steps > 4 * sides:
            break
        steps += 1
    return TubeSpec(r, sides, steps, 2.0 * half, r * err)


def _dirs(Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    d = np.diff(Q, axis=0)
    L = np.linalg.norm(d, axis=1)
    return d / L[:, None], L


def ring_normals(Q: np.ndarray) -> np.ndarray:
    """Ring plane normals: the segment direction at the ends, the bisector of the two segments inside
    (a single point: +z, its tube is the ball)."""
    if len(Q) == 1:
        return np.array([[0.0, 0.0, 1.0]])
    T, _ = _dirs(Q)
    N = np.empty((len(Q), 3))
    N[0], N[-1] = T[0], T[-1]
    if len(Q) > 2:
        b = T[:-1] + T[1:]
        N[1:-1] = b / np.linalg.norm(b, axis=1)[:, None]
    return N


def _embedded(Q: np.ndarray, r: float) -> tuple[int, int] | None:
    """None when the piece's rings pass the ring test; else a failing pair ``(i, j)``, i < j.

    Rings i < j must have ring j strictly in front of plane i and ring i strictly
    behind plane j: ``n_i . (p_j - p_i) > r |n_i x n_j| + tol`` and the same with
    ``n_j`` (a ring of radius r reaches ``r |n_i x n_j|`` across the other
    plane). Then band i (inside the hull of rings i and i+1) lies behind plane
    i+1, touching it only in ring i+1, while bands k > i+1 lie strictly in front
    of it: bands meet only in their shared rings; likewise the caps, behind
    plane 0 and in front of the last plane. All pairs are tested (O(m^2),
    vectorized; pieces are at most ``MAX_RINGS`` long).
    """
    m = len(Q)
    if m <= 2:
        return None
    N = ring_normals(Q)
    i, j = np.triu_indices(m, 1)
    for a in range(0, len(i), 1 << 20):
        ii, jj = i[a:a + (1 << 20)], j[a:a + (1 << 20)]
        gap = Q[jj] - Q[ii]
        reach = r * np.linalg.norm(np.cross(N[ii], N[jj]), axis=1) + _TOL
        bad = (np.einsum("ij,ij->i", N[ii], gap) <= reach) | (np.einsum("ij,ij->i", N[jj], gap) <= reach)
        if bad.any():
            k = int(np.argmax(bad))
            return int(ii[k]), int(jj[k])
    return None


def split_pieces(P: np.ndarray, spec: TubeSpec) -> list[tuple[int, int]]:
    """Pieces ``(first, last)`` (inclusive point indices, ``last > first``) covering every segment of ``P``.

    Splits at every turn sharper than ``spec.max_turn`` (the chord error at a
    ring grows with the turn), every ``MAX_RINGS`` rings, and between the rings
    of a pair failing the ring test (:func:`_embedded`) until all pass (a
    single segment always does). Consecutive points must differ (:func:`dedupe`).
    """
    M = len(P)
    if M < 2:
        return []
    T, _ = _dirs(P)
    cos_turn = np.einsum("ij,ij->i", T[:-1], T[1:])
    hard = np.flatnonzero(cos_turn < math.cos(spec.max_turn)) + 1
    bounds = [0] + hard.tolist() + [M - 1]
    out: list[tuple[int, int]] = []
    stack = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        n = max(1, math.ceil((b - a) / (MAX_RINGS - 1)))
        cuts = np.linspace(a, b, n + 1).round().astype(int)
        stack += [(int(s), int(e)) for s, e in zip(cuts[:-1], cuts[1:])]
    while stack:
        s, e = stack.pop()
        bad = _embedded(P[s:e + 1], spec.radius)
        if bad is None:
            out.append((s, e))
            continue
        i, j = bad
        cut = s + min(max((i + j) // 2, 1), e - s - 1)
        stack += [(s, cut), (cut, e)]
    out.sort()
    return out


def tube_mesh(Q: np.ndarray, spec: TubeSpec, start_cap: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) and outward triangles (f, 3) of the tube around the polyline ``Q`` (m >= 1;
    one point: the ball, the two caps on one ring).

    ``start_cap=False`` closes the start with the flat first ring instead of a
    hemisphere: for a piece that starts where the previous one ended, whose
    band and end cap already hold the ball there to within the chord error
    (the disk lies in that ball; where it shows, it is within the chord error
    of the sweep). Half the caps of a split path, ~1,000 triangles each at
    R = 2.5 mm and chord 0.015 mm.
    """
    m = len(Q)
    K = spec.sides
    r = spec.radius
    N = ring_normals(Q)
    U = np.empty_like(N)  # ring frames carried along by projection (no twist to first order)
    a = np.cross(N[0], [1.0, 0.0, 0.0] if abs(N[0, 0]) < 0.9 else [0.0, 1.0, 0.0])
    U[0] = a / np.linalg.norm(a)
    for i in range(1, m):
        v = U[i - 1] - (U[i - 1] @ N[i]) * N[i]
        U[i] = v / np.linalg.norm(v)
    W = np.cross(N, U)
    phi = np.linspace(0.0, 2 * math.pi, K, endpoint=False)
    cph, sph = np.cos(phi), np.sin(phi)
    rings = Q[:, None, :] + r * (cph[None, :, None] * U[:, None, :] + sph[None, :, None] * W[:, None, :])
    idx = np.arange(m * K).reshape(m, K)
    a0, a1 = idx[:-1], np.roll(idx[:-1], -1, axis=1)
    b0, b1 = idx[1:], np.roll(idx[1:], -1, axis=1)
    faces = [np.stack([a0, a1, b1], -1).reshape(-1, 3), np.stack([a0, b1, b0], -1).reshape(-1, 3)]
    verts = [rings.reshape(-1, 3)]
    nxt = m * K
    lat, _ = _cap_unit(K, spec.cap_steps)
    if not start_cap:  # the first ring as a flat fan facing -n_0
        k = np.arange(1, K - 1)
        faces.append(np.stack([np.zeros_like(k), k + 1, k], -1))
    for end, sign in ((0, -1.0), (m - 1, 1.0)) if start_cap else ((m - 1, 1.0),):
        prev = idx[end]
        for la in lat[1:]:
            ring = Q[end] + r * (math.cos(la) * (cph[:, None] * U[end] + sph[:, None] * W[end]) + sign * math.sin(la) * N[end])
            cur = nxt + np.arange(K)
            verts.append(ring)
            nxt += K
            p1, c1 = np.roll(prev, -1), np.roll(cur, -1)
            if sign > 0:
                faces += [np.stack([prev, p1, c1], -1), np.stack([prev, c1, cur], -1)]
            else:
                faces += [np.stack([prev, c1, p1], -1), np.stack([prev, cur, c1], -1)]
            prev = cur
        verts.append((Q[end] + sign * r * N[end])[None])
        pole = np.full(K, nxt)
        nxt += 1
        p1 = np.roll(prev, -1)
        faces.append(np.stack([prev, p1, pole], -1) if sign > 0 else np.stack([prev, pole, p1], -1))
    return np.concatenate(verts), np.concatenate(faces)


def band_inradius(Q: np.ndarray, V: np.ndarray, spec: TubeSpec) -> float:
    """Smallest distance any band triangle of the tube ``(V, Q)`` can come to its own segment's line."""
    m, K = len(Q), spec.sides
    rings = V[: m * K].reshape(m, K, 3)
    T, _ = _dirs(Q)
    best = math.inf
    for i0 in range(0, m - 1, 512):
        i1 = min(m - 1, i0 + 512)
        t = T[i0:i1]
        u = np.cross(t, [1.0, 0.0, 0.0])
        small = np.linalg.norm(u, axis=1) < 0.5
        u[small] = np.cross(t[small], [0.0, 1.0, 0.0])
        u /= np.linalg.norm(u, axis=1)[:, None]
        w = np.cross(t, u)
        out = []
        for ring in (rings[i0:i1], rings[i0 + 1:i1 + 1]):
            d = ring - Q[i0:i1, None, :]
            x = np.einsum("bkj,bj->bk", d, u)
            y = np.einsum("bkj,bj->bk", d, w)
            out.append((np.hypot(x, y), np.arctan2(y, x)))
        (ra, pa), (rb, pb) = out
        ra1, pa1 = np.roll(ra, -1, 1), np.roll(pa, -1, 1)
        rb1, pb1 = np.roll(rb, -1, 1), np.roll(pb, -1, 1)
        for rr, pp in (((ra, ra1, rb1), (pa, pa1, pb1)), ((ra, rb1, rb), (pa, pb1, pb))):
            rel = [np.angle(np.exp(1j * (q - pp[0]))) for q in pp]
            span = np.maximum.reduce(rel) - np.minimum.reduce(rel)
            rho = np.minimum.reduce(rr)
            best = min(best, float(np.min(rho * np.cos(np.minimum(0.5 * span, 0.5 * math.pi)))))
    return best


def tube_error(Q: np.ndarray, V: np.ndarray, spec: TubeSpec) -> float:
    """How far inside the sweep of radius ``spec.radius`` the tube's surface can lie (mm, one-sided)."""
    return max(spec.radius - band_inradius(Q, V, spec), spec.cap_error)


def dedupe(P: np.ndarray, eps: float) -> np.ndarray:
    """Indices of ``P`` keeping the first point and every point at least ``eps`` from the last kept one."""
    keep = [0]
    d = np.linalg.norm(np.diff(P, axis=0), axis=1)
    if np.all(d >= eps):
        return np.arange(len(P))
    last = P[0]
    for k in range(1, len(P)):
        if np.linalg.norm(P[k] - last) >= eps:
            keep.append(k)
            last = P[k]
    if keep[-1] != len(P) - 1:  # end on the path's end: the last kept point moves by < eps
        keep[-1] = len(P) - 1
        if len(keep) > 2 and np.linalg.norm(P[keep[-1]] - P[keep[-2]]) < eps:
            del keep[-2]
    return np.asarray(keep)
