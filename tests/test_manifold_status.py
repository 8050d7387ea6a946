"""Every Manifold the cut and the scene build is checked (issue 12, plan §6): a mesh manifold3d
refuses raises a psk_verify error naming what was being built, instead of an empty Manifold
vanishing from a union (manifold3d 3.x) or the library's own exception (4.x).

Each entry point gets a deliberately bad mesh (open, non-finite, inside out) and a good one; the
good ones are compared with an independent number (a volume computed here by the divergence
theorem, or the sum of disjoint pieces' removals)."""
from __future__ import annotations

import pickle

import manifold3d as m3d
import numpy as np
import pytest

from psk_verify.cut import sweep, unions
from psk_verify.cut.polytopes import convex_hull, manifold_from_mesh
from psk_verify.cut.stock import Stock, stock_manifold
from psk_verify.cut.unions import finish_manifold_cut, start_sweep_unions
from psk_verify.errors import InputError, ManifoldError, PskError, checked_manifold
from psk_verify.scene.convex import convex_decomposition
from psk_verify.tolerances import DEFAULT_TOLERANCES as TOL  # the default record (issue 12: no signature defaults it)


def cube(lo=0.0, hi=1.0):
    V = np.array([[x, y, z] for x in (lo, hi) for y in (lo, hi) for z in (lo, hi)], float)
    F = np.array([[0, 2, 1], [1, 2, 3], [4, 5, 6], [5, 7, 6], [0, 1, 4], [1, 5, 4],
                  [2, 6, 3], [3, 6, 7], [0, 4, 2], [2, 4, 6], [1, 3, 5], [3, 7, 5]])[:, ::-1]
    return V, F


def signed_volume(V, F):
    """Divergence theorem, independent of manifold3d."""
    a, b, c = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


BAD = {
    "open": lambda V, F: (V, F[:-1]),
    "non-finite": lambda V, F: (np.where(np.arange(V.size).reshape(V.shape) == 4, np.nan, V), F),
    "inside out": lambda V, F: (V, F[:, ::-1]),
}


def test_the_good_cube_is_built_with_its_volume():
    V, F = cube(0.0, 2.0)
    assert signed_volume(V, F) == pytest.approx(8.0)
    m = manifold_from_mesh(V, F, "a test cube")
    assert m.volume() == pytest.approx(signed_volume(V, F), rel=1e-6) and m.genus() == 0


@pytest.mark.parametrize("kind", sorted(BAD))
def test_a_bad_mesh_raises_naming_what_was_built(kind):
    V, F = BAD[kind](*cube())
    with pytest.raises(ManifoldError, match="manifold3d could not build a test cube: ") as exc:
        manifold_from_mesh(V, F, "a test cube")
    assert isinstance(exc.value, PskError) and exc.value.what == "a test cube"


def test_a_status_error_alone_raises_as_manifold3d_3_reports_it():
    """manifold3d 3.x does not raise: it returns an empty Manifold with an error status."""
    class Refused:
        class status_value:
            name = "NotManifold"

            def __str__(self):
                return "Error.NotManifold"

        def status(self):
            return self.status_value()

    with pytest.raises(ManifoldError, match="could not build the stock: Error.NotManifold"):
        checked_manifold(Refused(), "the stock")
    good = m3d.Manifold.cube([1, 2, 3])
    assert checked_manifold(good, "a box") is good


def test_the_error_survives_pickling_from_a_worker():
    e = pickle.loads(pickle.dumps(ManifoldError("a tube piece", "Not manifold")))
    assert str(e) == "manifold3d could not build a tube piece: Not manifold" and e.status == "Not manifold"


def test_convex_hull_flat_input_is_the_explicit_empty_and_a_solid_one_is_checked():
    assert convex_hull(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0.0]])).is_empty()
    V, _ = cube(-1.0, 1.0)
    assert convex_hull(V).volume() == pytest.approx(8.0, rel=1e-6)


class _DoneJob:
    """A union job whose (one) worker handed back ``out``: what finish_manifold_cut collects."""

    def __init__(self, out):
        self.outs, self.pool, self.t0, self.n_pieces, self.workers = [out], None, 0.0, 1, 1

    def result(self):
        return self.outs


def _worker_out(V, F):
    return {"v": np.ascontiguousarray(V, np.float32), "f": np.ascontiguousarray(F, np.uint32),
            "run_index": np.array([0, 3 * len(F)], np.uint32), "run_id": np.array([7], np.uint32),
            "empty": False, "skipped": 0, "pid": 0, "peak_rss_mb": 0.0}


def test_a_worker_result_that_is_no_solid_raises_in_the_parent():
    stock = m3d.Manifold.cube([4.0, 4.0, 4.0]).as_original()
    V, F = cube(1.0, 2.0)  # a unit cube inside the stock: removes exactly 1 mm^3
    mc = finish_manifold_cut(stock, _DoneJob(_worker_out(V, F)))
    assert mc.volume_before - mc.volume_after == pytest.approx(1.0, rel=1e-6)
    with pytest.raises(ManifoldError, match="a union worker's result"):
        finish_manifold_cut(stock, _DoneJob(_worker_out(V, F[:-1])))


class _OpenSolid:
    def __init__(self, V, F):
        self.vertices, self.faces, self.metadata = V, F, {}


class _Surface:
    def __init__(self, V, F):
        self.mesh = _OpenSolid(V, F)

    def solid_mesh(self, chord_mm):
        return self.mesh


def test_a_design_solid_manifold3d_refuses_is_bad_input():
    V, F = cube(0.0, 10.0)
    assert stock_manifold(Stock(allowance=0.0), _Surface(V, F), 0.5).volume() == pytest.approx(1000.0, rel=1e-6)
    with pytest.raises(InputError, match="design surface: solid mesh is not a valid manifold"):
        stock_manifold(Stock(allowance=0.0), _Surface(V, F[:-1]), 0.5)


def _two_tubes():
    """Two straight ball paths far apart (disjoint removals), along x, inside a 100 x 40 x 20 box."""
    R = 2.0
    P = np.r_[np.c_[np.linspace(10, 40, 7), np.full(7, 10.0), np.full(7, 15.0)],
              np.c_[np.linspace(10, 40, 7), np.full(7, 30.0), np.full(7, 15.0)]]
    spec = sweep.tube_spec(R, 0.05)
    return P, spec, [(0, 6), (7, 13)]


def _removed(P, spec, pieces, workers):
    stock = m3d.Manifold.cube([100.0, 40.0, 20.0]).as_original()
    job = start_sweep_unions(P, pieces, spec, np.arange(len(P)), workers=workers, min_parallel=0,
                             jobs_per_worker=1)
    mc = finish_manifold_cut(stock, job)
    return mc.volume_before - mc.volume_after


_UNION_SWEEP = unions._union_sweep  # the real one (the tests below replace it)


def _union_sweep_broken(args, broken) -> dict:
    """``unions._union_sweep`` with ``sweep.tube_mesh`` replaced by ``broken(V, F, Q)``.

    Patched where it runs: the workers are started from the fork server
    (psk_verify.parallel.worker_pool), so a patch made in the test process would not reach
    them; the module-level functions below travel by name and patch in the worker itself."""
    real = sweep.tube_mesh
    sweep.tube_mesh = lambda Q, spec, start_cap=True: broken(*real(Q, spec, start_cap), Q)
    try:
        return _UNION_SWEEP(args)
    finally:
        sweep.tube_mesh = real


def _union_sweep_open_second(args) -> dict:
    """The second tube (y > 20) three triangles short."""
    return _union_sweep_broken(args, lambda V, F, Q: (V, F[:-3]) if Q[0, 1] > 20 else (V, F))


def _union_sweep_all_open(args) -> dict:
    """Every tube one triangle short."""
    return _union_sweep_broken(args, lambda V, F, Q: (V, F[:-1]))


@pytest.mark.parametrize("workers", [1, 2])
def test_a_bad_tube_raises_instead_of_vanishing_from_the_union(workers, monkeypatch):
    P, spec, pieces = _two_tubes()
    one = [_removed(P, spec, [p], workers=1) for p in pieces]
    both = _removed(P, spec, pieces, workers)
    # each valid tube removes something, and the union of disjoint tubes removes the sum
    assert min(one) > 0.9 * np.pi * 4.0 * 30.0 and both == pytest.approx(sum(one), rel=1e-6)
    monkeypatch.setattr(unions, "_union_sweep", _union_sweep_open_second)
    with pytest.raises(ManifoldError, match=r"could not build a tube piece of 7 ball centres starting at \(10, 30, 15\)"):
        _removed(P, spec, pieces, workers)


def test_the_scene_degrades_a_refused_body_to_its_hull_and_says_why():
    """A user's body mesh manifold3d refuses is not an error of psk_verify: its depth is then
    bounded by the hull only (exact = False, with the reason)."""
    V, F = cube(0.0, 10.0)
    # an L-shaped (non-convex) solid made of two cubes, one face left out: manifold3d refuses it
    V2, F2 = cube(10.0, 20.0)
    V2 = V2 * [1, 1, 0.5] + [0, 0, 0]
    VV = np.r_[V, V2]
    FF = np.r_[F, F2 + len(V)][:-1]
    dec = convex_decomposition(_OpenSolid(VV, FF), reflex_angle=TOL.reflex_angle)
    assert not dec.exact and "manifold3d refuses the mesh" in dec.note and "hull only" in dec.note
    assert len(dec.hull) >= 8


def test_the_cli_says_it_in_one_line_and_writes_nothing(tmp_path, monkeypatch, capsys):
    """A refused solid is a bug of psk_verify, not bad input: one line, exit 1, no traceback
    (docs/guarantees.md: never a traceback), and no output folder half-written."""
    from pathlib import Path

    from psk_verify.cli import main

    case = Path(__file__).resolve().parent.parent / "cases" / "paper-ellipsoid-cap.toml"
    monkeypatch.setattr(unions, "_union_sweep", _union_sweep_all_open)
    out = tmp_path / "out"
    assert main(["run", str(case), "--checks", "cut", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("psk-verify: internal error: manifold3d could not build a tube piece"), err
    assert not out.exists() or not any(out.iterdir())
