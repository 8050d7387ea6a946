"""The between-step guarantee: conservative advancement over every move (:func:`sweep_between_steps`).

For each move and pair, the distances at the move's ends minus how far the bodies can move
inside it (:meth:`~psk_verify.scene.world.Scene.interval_bounds`) bound the distance
everywhere in between; where the bound is not positive the move is halved and measured at the
midpoint, until proven, a midpoint collides (``swept:``), or a work cap of the tolerance record
stops it (``unproven:``, never clear). The method and the guarantee are stated in
:mod:`psk_verify.scene.check`. :func:`slice_poses` takes a step range of pose arrays.

Memory (issue 13): the proof never holds a (steps, pairs) table. :class:`SweepProof` takes the
end-pose distances chunk by chunk as :func:`~psk_verify.scene.check.check_scene` measures them
(the move into step n needs rows n-1 and n: the previous chunk's last row is kept), settles
every move it can at once (level 0: the whole move) and keeps only the open items, the rates
of the moves that have some and the distances at their end steps; the halving levels then run
over those items, and the moves found swept or left unproven come back as sparse keys
``step * P + pair``. :func:`sweep_between_steps` is the same proof over a whole (N, P) table.
"""
from __future__ import annotations
import numpy as np
from ..kinematics.motion import Motion, PoseSamples
from ..tolerances import Tolerances
from .results import SWEEP_CHUNK, SweepWork
from .world import Scene


def slice_poses(st: PoseSamples, a: int, b: int) -> PoseSamples:
    return PoseSamples(st.platform2machine[a:b], st.platform_origin[a:b], st.table_offset[a:b],
                       st.cl_machine[a:b], st.cl_workpiece[a:b], st.axis[a:b])


class SweepProof:
    """Conservative advancement over every move, within the work caps of ``tol``, fed chunk by chunk.

    An item is a piece ``[s0, s1]`` of the move into step n and a body pair c, with
    lower bounds ``da, db`` of the pair's distance at its ends. It is settled when
    ``da - bound_0 > 0`` or ``db - bound_1 > 0`` (``bound_e``: both bodies'
    :meth:`Scene.interval_bounds` from that end: proven clear), when ``min(bound_0,
    bound_1) <= sweep_mm`` (no penetration deeper than that), or when the midpoint
    distance is negative (``swept``); otherwise it is halved. Each piece is bounded
    from its own end poses (leg lengths there), so the bounds are finite for every
    piece and shrink with it: the halving ends for any move. Items are evaluated
    level by level in move order; before a level, a move whose items would pass
    ``sweep_items_per_move``, and every move beyond ``sweep_items_total``, stop: their
    open pairs are ``unproven`` (reported, never clear).

    Use: :meth:`add` the end-pose distances of consecutive step ranges (from step 0, in
    order), then :meth:`finish`. Level 0 (the whole move) is evaluated as the rows come;
    the levels after it over the open items only, so the result does not depend on the
    chunking (``tests/test_stream.py``).
    """

    def __init__(self, scene: Scene, motion: Motion, tol: Tolerances):
        self.scene, self.motion = scene, motion
        self.N, self.P = motion.n_steps, len(scene.pairs)
        self.cap_move, self.cap_total = int(tol.sweep_items_per_move), int(tol.sweep_items_total)
        self.tol_mm = float(tol.sweep_mm)
        pa, pb = scene.pair_a, scene.pair_b
        self.pa, self.pb = pa, pb
        self.ja, self.jb = np.maximum(scene.body_leg[pa], 0), np.maximum(scene.body_leg[pb], 0)  # leg index (0 for rigid: unused)
        self._next = 0  # the first step the next add() must start at
        self._prev: np.ndarray | None = None  # the distances of the step before it
        self._parts: list = []  # open level-0 items
        self._moves: list = []  # moves with open items, and their rates
        self._vb: list = []
        self._va: list = []
        self._ends: list = []  # (key, distance, exact) at the end step of every open level-0 item

    def _bound(self, vb, va, c, w, la_e, la_o, lb_e, lb_o):
        sc, pa, pb = self.scene, self.pa, self.pb
        return (sc.interval_bounds(pa[c], w, vb[:, 0], va[:, 0], la_e, la_o)
                + sc.interval_bounds(pb[c], w, vb[:, 1], va[:, 1], lb_e, lb_o))

    def _settled(self, da, db, b0, b1):
        return (da - b0 > 0) | (db - b1 > 0) | (np.minimum(b0, b1) <= self.tol_mm)

    def add(self, start: int, dist: np.ndarray, exact: np.ndarray | None = None) -> None:
        """Steps ``start .. start + k - 1`` measured: ``dist`` (k, P) their distances (lower
        bounds, as measured: also at steps the caller will blank), ``exact`` (k, P) where they
        are exact (kept for the entries the proof flags). Level 0 of the moves into them."""
        if start != self._next:
            raise ValueError(f"SweepProof.add: steps must come in order (expected {self._next}, got {start})")
        dist = np.asarray(dist, float)
        k, P = dist.shape
        self._next = stop = start + k
        prev, self._prev = self._prev, dist[-1].copy() if k else self._prev
        first = max(start, 1)
        if stop <= first or P == 0:
            return
        a = first - 1  # rows of D: steps a .. stop - 1
        D = dist if a == start else np.vstack([prev[None, :], dist])
        sc = self.scene
        dlen = np.linalg.norm(slice_poses(self.motion.steps, a, stop).platform_joints(sc.a_hd) - sc.B, axis=-1)
        vb, va = sc.move_speeds(self.motion, np.arange(first, stop))  # rows: moves first .. stop - 1
        pa, pb, ja, jb = self.pa, self.pb, self.ja, self.jb
        block = max(1, 65536 // P)
        for n0 in range(first, stop, block):  # blocks of moves (bounded temporaries)
            n1 = min(stop, n0 + block)
            n = np.repeat(np.arange(n0, n1), P)
            c = np.tile(np.arange(P), n1 - n0)
            da, db = D[n - 1 - a, c], D[n - a, c]
            ok = (da >= 0) & (db >= 0)  # an end below 0 is already reported at that step
            n, c, da, db = n[ok], c[ok], da[ok], db[ok]
            la0, la1, lb0, lb1 = dlen[n - 1 - a, ja[c]], dlen[n - a, ja[c]], dlen[n - 1 - a, jb[c]], dlen[n - a, jb[c]]
            r = n - first
            v2 = np.stack([vb[r, pa[c]], vb[r, pb[c]]], 1)
            a2 = np.stack([va[r, ja[c]], va[r, jb[c]]], 1)
            w = np.ones(len(n))
            open_ = ~self._settled(da, db, self._bound(v2, a2, c, w, la0, la1, lb0, lb1),
                                   self._bound(v2, a2, c, w, la1, la0, lb1, lb0))
            if not open_.any():
                continue
            m = int(open_.sum())
            n, c = n[open_], c[open_]
            self._parts.append((n, c, np.zeros(m), np.ones(m), da[open_], db[open_], la0[open_], la1[open_],
                                lb0[open_], lb1[open_]))
            self._ends.append((n * P + c, db[open_], np.ones(m, bool) if exact is None else exact[n - start, c]))
            um = np.unique(n)
            self._moves.append(um)
            self._vb.append(vb[um - first])
            self._va.append(va[um - first])

    def ends(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(key, distance, exact)`` at the end step of every move's open pair (sorted keys
        ``step * P + pair``): the values of the entries the proof may flag."""
        if not self._ends:
            return np.zeros(0, np.int64), np.zeros(0), np.zeros(0, bool)
        return tuple(np.concatenate(x) for x in zip(*self._ends))

    def finish(self) -> tuple[np.ndarray, np.ndarray, SweepWork]:
        """The halving levels over the open items. Returns ``(swept, unproven, work)``: sorted
        keys ``step * P + pair`` of the (move, pair) entries found penetrating between the
        steps and of those left open at a work cap (never both), and a :class:`SweepWork`."""
        if self._next != self.N:
            raise ValueError(f"SweepProof.finish: steps {self._next}..{self.N - 1} were not added")
        P, N = self.P, self.N
        cap_move, cap_total = self.cap_move, self.cap_total
        none = np.zeros(0, np.int64)
        if N < 2 or P == 0 or not self._parts:
            return none, none.copy(), SweepWork(0, 0, 0, cap_move, cap_total)
        items = [np.concatenate(x) for x in zip(*self._parts)]
        self._parts = []
        U = np.concatenate(self._moves)  # sorted: the moves with open items
        VB, VA = np.concatenate(self._vb), np.concatenate(self._va)
        scene, motion = self.scene, self.motion
        pa, pb, ja, jb = self.pa, self.pb, self.ja, self.jb
        M = len(U)
        swept = none
        unproven: list = []
        used = np.zeros(M, np.int64)
        total = calls = samples = 0
        total_hit = False
        tag = object()
        level = 0
        while len(items[0]):
            n = items[0]
            order = np.lexsort((items[2], items[1], n))
            items = [x[order] for x in items]
            n, c = items[0], items[1]
            r = np.searchsorted(U, n)
            # work caps, decided per move before the level (deterministic)
            cnt = np.bincount(r, minlength=M)
            stop = used + cnt > cap_move
            moves = np.nonzero((cnt > 0) & ~stop)[0]
            over = moves[total + np.cumsum(cnt[moves]) > cap_total]
            if len(over):
                total_hit = True
                stop[over] = True
            if level >= 64:  # cannot happen with finite bounds (each level halves them); a last guard
                stop[:] = True
            drop = stop[r]
            if np.any(drop):
                unproven.append(n[drop] * P + c[drop])
                items = [x[~drop] for x in items]
                r = r[~drop]
            n = items[0]
            if not len(n):
                break
            level += 1
            used += np.bincount(r, minlength=M)
            total += len(n)
            nxt = []
            hits = []
            for k0 in range(0, len(n), SWEEP_CHUNK):
                n, c, s0, s1, da, db, la0, la1, lb0, lb1 = (x[k0:k0 + SWEEP_CHUNK] for x in items)
                rr = r[k0:k0 + SWEEP_CHUNK]
                v2 = np.stack([VB[rr, pa[c]], VB[rr, pb[c]]], 1)
                a2 = np.stack([VA[rr, ja[c]], VA[rr, jb[c]]], 1)
                mid = 0.5 * (s0 + s1)
                wh = 0.5 * (s1 - s0)
                uniq, inv = np.unique(np.stack([n, mid], 1), axis=0, return_inverse=True)
                inv = inv.reshape(-1)
                X = scene.transforms(motion.between(uniq[:, 0].astype(int), uniq[:, 1]))
                samples += len(uniq)
                lam, lbm = X.leg_len[inv, ja[c]], X.leg_len[inv, jb[c]]
                bl0 = self._bound(v2, a2, c, wh, la0, lam, lb0, lbm)  # left piece [s0, mid], from s0
                bl1 = self._bound(v2, a2, c, wh, lam, la0, lbm, lb0)  # ... from mid
                br0 = self._bound(v2, a2, c, wh, lam, la1, lbm, lb1)  # right piece [mid, s1], from mid
                br1 = self._bound(v2, a2, c, wh, la1, lam, lb1, lbm)  # ... from s1
                # the midpoint value must be exact below the bounds that use it
                need = np.maximum(np.nan_to_num(np.maximum(bl1, br0), nan=np.inf), 0.0) + 1e-12
                dm, nc = scene.pair_values(X, inv, c, need, (tag, level, k0))
                calls += nc
                hit = dm < 0
                hits.append(n[hit] * P + c[hit])
                left = ~hit & ~self._settled(da, dm, bl0, bl1)
                right = ~hit & ~self._settled(dm, db, br0, br1)
                nxt.append((n[left], c[left], s0[left], mid[left], da[left], dm[left], la0[left], lam[left], lb0[left], lbm[left]))
                nxt.append((n[right], c[right], mid[right], s1[right], dm[right], db[right], lam[right], la1[right], lbm[right], lb1[right]))
            swept = np.union1d(swept, np.concatenate(hits))
            items = [np.concatenate(x) for x in zip(*nxt)]
            if len(items[0]):  # a pair found swept needs no more work on its move
                keep = ~np.isin(items[0] * P + items[1], swept)
                items = [x[keep] for x in items]
        unproven = np.setdiff1d(np.unique(np.concatenate(unproven)) if unproven else none, swept)
        moves = tuple(int(i) for i in np.unique(unproven // P))
        return swept.astype(np.int64), unproven.astype(np.int64), SweepWork(total, samples, calls, cap_move, cap_total, moves, total_hit)


def keys_to_table(keys: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """(N, P) bool table of sparse keys ``step * P + pair``."""
    out = np.zeros(shape[0] * shape[1], bool)
    out[np.asarray(keys, np.int64)] = True
    return out.reshape(shape)


def sweep_between_steps(scene: Scene, motion: Motion, dist: np.ndarray, tol: Tolerances, *, chunk: int = 1024):
    """:class:`SweepProof` over a whole (N, P) table of end-pose distances, fed ``chunk``
    steps at a time. Returns ``(swept, unproven, work)``: (N, P) bool each and a
    :class:`SweepWork` (``check_scene`` runs the proof chunk by chunk without these tables)."""
    dist = np.asarray(dist, float)
    N, P = dist.shape
    proof = SweepProof(scene, motion, tol)
    for s0 in range(0, N, max(1, int(chunk))):
        proof.add(s0, dist[s0:s0 + max(1, int(chunk))])
    swept, unproven, work = proof.finish()
    return keys_to_table(swept, (N, P)), keys_to_table(unproven, (N, P)), work
