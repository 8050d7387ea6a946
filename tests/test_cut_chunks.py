"""The cut's per-step stages taken in chunks (issue 13, 10^6 steps): the same values as the
whole path at once. The reference is the former whole-path code, written out here; the
motion is the cap case's, with ``pose`` interpolation (one sample a move) and ``legs``
(bent moves, interior samples asked of the motion)."""
from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from psk_verify import verify as V
from psk_verify.cut import simulate
from psk_verify.cut.deviation import cc_samples, fractions_of
from psk_verify.cut.pieces import ball_path
from psk_verify.geometry.segments import clip_segments_to_box
from psk_verify.io.case import load_case

from .helpers.fuzzing import CAP_CASE


class _Got(Exception):
    pass


@pytest.fixture(scope="module", params=["pose", "legs"])
def motion_surface(request):
    """The motion and design surface the cap case hands to the cut."""
    case = dataclasses.replace(load_case(CAP_CASE), interpolation=request.param)
    got = {}

    def grab(motion, surface, *a, **k):
        got.update(motion=motion, surface=surface)
        raise _Got

    real = simulate.simulate_cut
    simulate.simulate_cut = grab
    try:
        with pytest.raises(_Got):
            V.verify(case, checks=("cut",))
    finally:
        simulate.simulate_cut = real
    return got["motion"], got["surface"]


def _ball_path_whole(motion, chord_mm, max_sub=64):
    cl = np.asarray(motion.steps.cl_workpiece, float)
    ax = np.asarray(motion.steps.axis, float)
    N = len(cl)
    steps = np.arange(1, N)
    mid = motion.between(steps, np.full(N - 1, 0.5)).cl_workpiece
    e = np.linalg.norm(mid - 0.5 * (cl[:-1] + cl[1:]), axis=1)
    nsub = np.clip(np.ceil(np.sqrt(4 * e / max(chord_mm, 1e-12))), 1, max_sub).astype(int)
    if np.all(nsub == 1):
        return cl.copy(), ax.copy(), steps.copy()
    own = np.repeat(steps, nsub - 1)
    frac = np.concatenate([np.arange(1, n) / n for n in nsub])
    inner = motion.between(own, frac)
    pts = np.empty((1 + nsub.sum(), 3))
    axes = np.empty_like(pts)
    pos = np.cumsum(nsub)
    is_step = np.zeros(len(pts), bool)
    is_step[0] = True
    is_step[pos] = True
    pts[0], axes[0] = cl[0], ax[0]
    pts[pos], axes[pos] = cl[1:], ax[1:]
    pts[~is_step], axes[~is_step] = inner.cl_workpiece, inner.axis
    return pts, axes, np.repeat(steps, nsub)


def _cc_samples_whole(P, surface, spacing=0.1, keep=None):
    seg = np.diff(P, axis=0)
    L = np.linalg.norm(seg, axis=1)
    u = seg / np.where(L > 0, L, 1.0)[:, None]
    turn = np.r_[False, np.einsum("ij,ij->i", u[1:], u[:-1]) < 0.5]
    med = np.median(L[L > 0]) if np.any(L > 0) else 1.0
    jump = L > 3 * med
    brk = turn | jump | np.r_[False, jump[:-1]]
    label = np.cumsum(brk)
    size = np.bincount(label)
    label = np.where(size[label] < 3, -1, label)
    blo, bhi = (np.asarray(v, float) for v in surface.bounds())
    diag = float(np.linalg.norm(bhi - blo))
    f0, f1, hit = clip_segments_to_box(P[:-1], seg, blo - diag, bhi + diag)
    f0 = np.where(hit, f0, 0.0)
    f1 = np.where(hit, f1, 0.0)
    n = np.maximum(1, np.ceil(L * (f1 - f0) / spacing)).astype(int)
    segi = np.repeat(np.arange(len(L)), n)
    t = np.repeat(f0, n) + np.repeat(f1 - f0, n) * np.concatenate([np.arange(m) / m for m in n])
    Q = np.r_[P[segi] + t[:, None] * seg[segi], P[-1:]]
    lab = np.r_[label[segi], label[-1:]]
    if keep is not None:
        sel = np.r_[np.asarray(keep, bool)[segi], bool(keep[-1]) if len(keep) else True]
        if sel.any():
            Q, lab = Q[sel], lab[sel]
    _, c, _ = surface.surface_signed_distance(Q)  # all at once: the design's own query
    return np.asarray(c, float), lab


def test_fractions_of_is_the_list_form():
    n = np.array([1, 3, 1, 7, 2, 64])
    for start in (0, 1):
        want = np.concatenate([np.arange(start, m) / m for m in n])
        assert np.array_equal(fractions_of(n, start), want)
    assert fractions_of(np.array([1, 1]), 1).shape == (0,)


@pytest.mark.parametrize("chunk", [1, 7, 10**9])
def test_ball_path_in_chunks_is_the_whole_path(motion_surface, chunk):
    """Chunks of 1 (3 with ``legs``: an FK solve per chunk, 23 s at 1), 7 and the whole path."""
    motion, _ = motion_surface
    if motion.interpolation == "legs" and chunk == 1:
        chunk = 3
    want = _ball_path_whole(motion, 0.005)
    got = ball_path(motion, 0.005, chunk=chunk)
    assert all(np.array_equal(w, g) for w, g in zip(want, got))
    if motion.interpolation == "legs":  # the bent moves have interior samples: the chunked fill is tested
        assert len(got[0]) > len(motion.steps.cl_workpiece)


@pytest.mark.parametrize("chunk,points", [(1, 400), (7, 1500), (5000, None)])
def test_cc_samples_in_chunks_is_the_whole_path(motion_surface, chunk, points):
    """Chunks of 1 and 7 segments on the path's start (a surface query per chunk), 5,000 on all of it."""
    motion, surface = motion_surface
    P, _, owner = ball_path(motion, 0.005)
    P, owner = P[:points], owner[: None if points is None else points - 1]
    rng = np.random.default_rng(3)
    some = rng.random(len(P) - 1) < 0.6
    last_out = some.copy()
    last_out[-1] = False
    for keep in (None, some, last_out, np.zeros(len(P) - 1, bool)):
        want = _cc_samples_whole(P, surface, keep=keep)
        got = cc_samples(P, owner, surface, keep=keep, chunk=chunk)
        assert np.array_equal(want[0], got[0]) and np.array_equal(want[1], got[1])
        assert len(got[0]) > len(P) // 2


@pytest.mark.parametrize("chunk", [1, 5, 64, 1 << 20])
def test_region_margin_is_the_same_in_any_chunk(monkeypatch, chunk):
    """The region margin queried a chunk of contact samples at a time is the whole-table one:
    half the median distance to the nearest sample of another pass, recomputed here by brute
    force (every pair's distance), on three labelled passes and a link move."""
    import psk_verify.cut.deviation as dev

    rng = np.random.default_rng(3)
    x = np.linspace(0.0, 10.0, 120)
    cc = np.concatenate([np.c_[x, np.full_like(x, y) + rng.normal(0, 0.01, len(x)), np.zeros_like(x)]
                         for y in (0.0, 0.8, 1.7)] + [np.array([[5.0, 0.4, 0.0]])])
    label = np.r_[np.zeros(120), np.ones(120), np.full(120, 2), [-1]].astype(int)
    keep = label >= 0
    d = np.linalg.norm(cc[keep][:, None] - cc[keep][None], axis=2)
    d[label[keep][:, None] == label[keep][None]] = np.inf
    want = 0.5 * float(np.median(d.min(axis=1)))
    monkeypatch.setattr(dev, "REGION_MARGIN_CHUNK", chunk)
    assert dev.estimate_region_margin(cc, label) == pytest.approx(want, rel=0, abs=1e-12)
