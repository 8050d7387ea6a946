"""The vectorized half-octasphere gives the arrays of the dict-and-loop construction it
replaced, vertex numbering and face order included (so the solid mesh, its cache, the stock
and machined.stl are unchanged)."""
import numpy as np
import pytest

from psk_verify.geometry.surface import half_octasphere


def _reference(n):
    """The construction as it was (vertices numbered by first use in a Python loop)."""
    keys, verts, faces = {}, [], []

    def vid(i, j, k):
        key = (i, j, k)
        got = keys.get(key)
        if got is None:
            got = keys[key] = len(verts)
            verts.append(key)
        return got

    ii, jj = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    tri_up = list(zip(ii[ii + jj <= n - 1], jj[ii + jj <= n - 1]))
    tri_dn = list(zip(ii[ii + jj <= n - 2], jj[ii + jj <= n - 2]))
    for sx in (1, -1):
        for sy in (1, -1):
            def P(i, j):
                return vid(sx * i, sy * j, n - i - j)
            for i, j in tri_up:
                faces.append((P(i, j), P(i + 1, j), P(i, j + 1)))
            for i, j in tri_dn:
                faces.append((P(i + 1, j), P(i + 1, j + 1), P(i, j + 1)))
    lattice = np.array(verts, dtype=float)
    faces = np.array(faces, dtype=np.int64)
    unit = lattice / np.linalg.norm(lattice, axis=1, keepdims=True)
    rim = np.nonzero(lattice[:, 2] == 0)[0]
    rim = rim[np.argsort(np.arctan2(lattice[rim, 1], lattice[rim, 0]))]
    centre = len(unit)
    unit = np.vstack([unit, [0.0, 0.0, 0.0]])
    faces = np.vstack([faces, np.stack([np.full(rim.size, centre), np.roll(rim, -1), rim], axis=1)])
    tri = unit[faces]
    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    flip = np.einsum("ij,ij->i", nrm, tri.mean(axis=1) - np.array([0.0, 0.0, 0.25])) < 0
    faces[flip] = faces[flip][:, ::-1]
    return unit, faces


@pytest.mark.parametrize("n", [2, 3, 4, 7, 16, 46, 61])
def test_half_octasphere_is_the_loop_construction(n):
    v, f = half_octasphere(n)
    rv, rf = _reference(n)
    assert v.shape == rv.shape and f.shape == rf.shape
    assert np.array_equal(v, rv) and np.array_equal(f, rf)
    assert f.dtype == rf.dtype
