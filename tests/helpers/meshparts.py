"""Test helpers for mesh design surfaces (issue 13): our own mesher of the half-ellipsoid,
brute-force references (distance over every triangle, winding number) and the mesh's exact
faceting bound against the analytic solid. Independent of psk_verify.geometry.meshsurface.
"""
from __future__ import annotations

import numpy as np


def half_ellipsoid_latlong(axes, n_phi: int, n_theta: int):
    """A closed mesh of the half-ellipsoid ``x²/a² + y²/b² + z²/c² <= 1, z >= 0``: rings at polar
    angles ``phi_i = i (pi/2) / n_phi`` (pole to rim) with ``n_theta`` points, every vertex on the
    true surface (inscribed: the solid is convex), the base a fan at z = 0, outward winding.
    Returns ``(vertices (n, 3), faces (m, 3))``."""
    a, b, c = (float(x) for x in axes)
    V = [[0.0, 0.0, c]]
    th = np.arange(n_theta) * 2 * np.pi / n_theta
    for i in range(1, n_phi + 1):
        ph = i * 0.5 * np.pi / n_phi
        z = 0.0 if i == n_phi else c * np.cos(ph)
        V.extend(np.c_[a * np.sin(ph) * np.cos(th), b * np.sin(ph) * np.sin(th), np.full(n_theta, z)].tolist())
    centre = len(V)
    V.append([0.0, 0.0, 0.0])
    V = np.array(V)
    ring = lambda i, j: 1 + (i - 1) * n_theta + (j % n_theta)  # noqa: E731
    F = []
    for j in range(n_theta):
        F.append([0, ring(1, j), ring(1, j + 1)])
    for i in range(1, n_phi):
        for j in range(n_theta):
            p, q, r, s = ring(i, j), ring(i, j + 1), ring(i + 1, j), ring(i + 1, j + 1)
            F.append([p, r, s])
            F.append([p, s, q])
    for j in range(n_theta):
        F.append([centre, ring(n_phi, j + 1), ring(n_phi, j)])
    F = np.array(F, np.int64)
    # orient outward (the centroid of the solid is inside)
    T = V[F]
    nrm = np.cross(T[:, 1] - T[:, 0], T[:, 2] - T[:, 0])
    inner = np.array([0.0, 0.0, 0.3 * c])
    flip = np.einsum("ij,ij->i", nrm, T.mean(axis=1) - inner) < 0
    F[flip] = F[flip][:, ::-1]
    return V, F


def brute_force_distance(P, V, F, closest_fn):
    """Unsigned distance of each point to the nearest of *all* triangles (``closest_fn`` is the
    pairwise point-triangle routine, checked separately against a dense sampling)."""
    T = V[F]
    best = np.full(len(P), np.inf)
    for k in range(len(T)):
        a, b, c = (np.broadcast_to(T[k, i], P.shape) for i in range(3))
        cp, _ = closest_fn(P, a, b, c)
        best = np.minimum(best, np.linalg.norm(P - cp, axis=1))
    return best


def winding_number(P, V, F):
    """Generalized winding number (solid angles, Van Oosterom & Strackee 1983): 1 inside a
    closed outward mesh, 0 outside."""
    T = V[F]
    w = np.zeros(len(P))
    for k in range(len(T)):
        a, b, c = T[k, 0] - P, T[k, 1] - P, T[k, 2] - P
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        num = np.einsum("ij,ij->i", a, np.cross(b, c))
        den = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", b, c) * la
               + np.einsum("ij,ij->i", c, a) * lb)
        w += 2 * np.arctan2(num, den)
    return w / (4 * np.pi)


def inscribed_faceting_bound(V, F, axes, samples: int = 4):
    """An upper bound of how far the mesh lies inside the analytic half-ellipsoid solid E.

    The mesh is inscribed (vertices on the surface of E, E convex, so the mesh solid M lies
    inside E). For x in E, ``g(x) = -sd_E(x)`` (depth below E's boundary) is concave, with
    supergradient ``-n`` (n the outward normal of E's boundary at the foot). So on a triangle,
    ``g(x) <= g(s) - n(s).(x - s)`` for any sample s, and the right side is linear: its maximum
    over the triangle is at a vertex. The bound is the largest over triangles of the smallest
    over ``samples`` interior samples of that vertex maximum. It bounds the one-sided Hausdorff
    distance from M's boundary to E's and, for this convex pair, ``|sd_E - sd_M|`` everywhere:
    sd_M >= sd_E (M inside E) and sd_M - sd_E <= the same depth (below)."""
    from psk_verify.geometry.surface import Ellipsoid

    E = Ellipsoid(tuple(axes))
    T = V[F]
    bary = np.array([[1 / 3, 1 / 3, 1 / 3], [0.6, 0.2, 0.2], [0.2, 0.6, 0.2], [0.2, 0.2, 0.6]])[:samples]
    best = np.full(len(T), np.inf)
    for w in bary:
        s = np.einsum("k,mkd->md", w, T)
        dE, _, nE = E.surface_signed_distance(s)
        gE = -dE  # depth below the curved boundary
        gz = s[:, 2]  # depth above the base z = 0
        use_base = gz < gE
        g = np.where(use_base, gz, gE)
        n = np.where(use_base[:, None], np.array([0.0, 0.0, -1.0]), nE)
        lin = g[:, None] - np.einsum("md,mkd->mk", n, T - s[:, None, :])
        best = np.minimum(best, lin.max(axis=1))
    return float(max(best.max(), 0.0))
