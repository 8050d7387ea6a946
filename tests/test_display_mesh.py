"""The machined part's display mesh (issue 12: the cut hands the report its mesh and
deviations as data): :func:`psk_verify.geometry.decimate.display_mesh` and
:func:`~psk_verify.geometry.decimate.decimate_apart`, checked against a sphere, whose
signed distance is known in closed form (``|p| - r``), and by counting faces."""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from psk_verify.geometry.decimate import decimate_apart, decimate_mesh, display_mesh
from psk_verify.geometry.surface import Ellipsoid

R = 20.0


def _sphere(radius, subdivisions=4):
    m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    return np.asarray(m.vertices, float), np.asarray(m.faces, np.int64)


@pytest.mark.parametrize("made_share", [1.0, 0.5, 0.0])
def test_display_mesh_deviation_is_the_exact_distance_of_each_drawn_vertex(made_share):
    V, F = _sphere(R + 0.25)
    made = np.arange(len(F)) < int(made_share * len(F))
    dm = display_mesh(V, F, made, Ellipsoid((R, R, R)), max_faces=1500, decimals=3)
    assert len(dm.faces) <= 1500 < len(F) and dm.faces_in == len(F)
    assert np.array_equal(dm.vertices, np.round(dm.vertices, 3))  # drawn at 1 um
    want = np.linalg.norm(dm.vertices, axis=1) - R  # the sphere's signed distance, + outside
    assert dm.deviation.shape == (len(dm.vertices),)
    assert np.max(np.abs(dm.deviation - want)) < 1e-9
    # a drawn vertex is a mean of vertices on the sphere of radius R + 0.25: inside it (convexity),
    # up to the 0.5 um of rounding
    assert dm.deviation.max() <= 0.25 + 1e-3


def test_decimate_apart_puts_the_first_faces_first_and_keeps_the_budget():
    V, F = _sphere(R)
    first = V[F].mean(axis=1)[:, 2] > 0  # the upper half
    v, f, nf, nv = decimate_apart(V, F, first, 1000)
    assert len(f) <= 1000 and 0 < nf < len(f)
    # the first block lies on the first vertices, the rest on the others
    assert f[:nf].max() < nv <= f[nf:].min()
    assert (v[:nv, 2] > -1.0).all() and (v[nv:, 2] < 1.0).all()
    # the others get at most a quarter of the budget
    assert len(f) - nf <= 1000 // 4
    # no untouched faces: the whole budget goes to the first block
    v2, f2, nf2, nv2 = decimate_apart(V, F, np.ones(len(F), bool), 1000)
    assert nf2 == len(f2) and nv2 == len(v2)
    assert np.array_equal(f2, decimate_mesh(V, F, 1000)[1])


def test_a_small_mesh_is_kept_whole():
    V, F = _sphere(R, subdivisions=1)
    v, f, nf, nv = decimate_apart(V, F, np.ones(len(F), bool), 10_000)
    assert np.array_equal(v, V) and np.array_equal(f, F) and (nf, nv) == (len(F), len(V))
    dm = display_mesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, bool), Ellipsoid((R, R, R)), max_faces=10, decimals=3)
    assert dm.vertices.shape == (0, 3) and dm.deviation.shape == (0,) and dm.faces_in == 0
