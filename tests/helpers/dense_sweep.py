"""The between-step proof as it was before it was fed chunk by chunk (commit d0c1a1e,
``psk_verify/scene/sweep_proof.py``): one pass over the whole (N, P) table of end distances,
(N, P) bool tables out. Kept here only as the reference the chunked
:class:`psk_verify.scene.sweep_proof.SweepProof` must reproduce exactly (``tests/test_scene_record.py``).
"""
from __future__ import annotations
import numpy as np
from psk_verify.geometry.rotations import rotation_angle
from psk_verify.scene.results import LEGS_MODEL_PIECES, SWEEP_CHUNK, SweepWork


def speeds_as_before(scene, motion):
    """``Scene.speeds`` as it was (all moves at once, from np.diff of the whole program)."""
    st = motion.steps
    N = len(st)
    nb = len(scene.body_names)
    vb = np.zeros((N, nb))
    va = np.zeros((N, 6))
    if N < 2:
        return vb, va
    if motion.interpolation == "pose":
        dcl = np.linalg.norm(np.diff(st.cl_machine, axis=0), axis=1)
        theta = rotation_angle(np.swapaxes(st.platform2machine[:-1], -1, -2) @ st.platform2machine[1:])
        doff = np.linalg.norm(np.diff(st.table_offset, axis=0), axis=1)
    elif motion.interpolation == "rpy":  # CL and offsets linear; |omega| bounded (Motion.rotation_rate_bound)
        dcl = np.linalg.norm(np.diff(st.cl_machine, axis=0), axis=1)
        theta = motion.rotation_rate_bound()[1:]
        doff = np.linalg.norm(np.diff(st.table_offset, axis=0), axis=1)
    else:
        M = LEGS_MODEL_PIECES
        fr = np.linspace(0.0, 1.0, M + 1)
        smp = motion.between(np.repeat(np.arange(1, N), M + 1), np.tile(fr, N - 1))
        cl = smp.cl_machine.reshape(N - 1, M + 1, 3)
        Rs = smp.platform2machine.reshape(N - 1, M + 1, 3, 3)
        dcl = M * np.linalg.norm(np.diff(cl, axis=1), axis=2).max(1)
        theta = M * rotation_angle(np.swapaxes(Rs[:, :-1], -1, -2) @ Rs[:, 1:]).max(1)
        doff = M * np.linalg.norm(np.diff(smp.table_offset.reshape(N - 1, M + 1, 3), axis=1), axis=2).max(1)
    va[1:] = dcl[:, None] + theta[:, None] * scene.rho_aj
    names = scene.body_names
    for b, name in enumerate(names):
        if name.startswith("leg"):
            continue
        pieces = scene.body_pieces[b] - scene.nL
        if len(pieces) == 0:  # virtual stock moves with the part
            pieces = scene.body_pieces[names.index("part")] - scene.nL
        fr = scene.frames[pieces[0]]
        if fr == "platform":
            vb[1:, b] = dcl + theta * scene.rho_cl[pieces].max()
        elif fr == "table":
            vb[1:, b] = doff
    return vb, va


def dense_sweep_between_steps(scene, motion, dist: np.ndarray, tol):
    """Conservative advancement over every move, within the work caps of ``tol``.

    Returns ``(swept, unproven, work)``: (N, P) bool each and a :class:`SweepWork`.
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
    """
    N, P = dist.shape
    empty = np.zeros((N, P), bool)
    cap_move, cap_total = int(tol.sweep_items_per_move), int(tol.sweep_items_total)
    if N < 2 or P == 0:
        return empty, empty.copy(), SweepWork(0, 0, 0, cap_move, cap_total)
    st = motion.steps
    vb, va = speeds_as_before(scene, motion)
    dlen = np.linalg.norm(st.platform_joints(scene.a_hd) - scene.B, axis=-1)  # (N, 6)
    pa, pb = scene.pair_a, scene.pair_b
    ja, jb = np.maximum(scene.body_leg[pa], 0), np.maximum(scene.body_leg[pb], 0)  # leg index (0 for rigid: unused)
    tol_mm = float(tol.sweep_mm)

    def bound(n, c, w, la_e, la_o, lb_e, lb_o):
        return (scene.interval_bounds(pa[c], w, vb[n, pa[c]], va[n, ja[c]], la_e, la_o)
                + scene.interval_bounds(pb[c], w, vb[n, pb[c]], va[n, jb[c]], lb_e, lb_o))

    def settled(da, db, b0, b1):
        return (da - b0 > 0) | (db - b1 > 0) | (np.minimum(b0, b1) <= tol_mm)

    # level 0: the whole move, in blocks of moves (bounded temporaries)
    parts = []
    block = max(1, 65536 // P)
    for n0 in range(1, N, block):
        n1 = min(N, n0 + block)
        n = np.repeat(np.arange(n0, n1), P)
        c = np.tile(np.arange(P), n1 - n0)
        da, db = dist[n - 1, c], dist[n, c]
        ok = (da >= 0) & (db >= 0)  # an end below 0 is already reported at that step
        n, c, da, db = n[ok], c[ok], da[ok], db[ok]
        la0, la1, lb0, lb1 = dlen[n - 1, ja[c]], dlen[n, ja[c]], dlen[n - 1, jb[c]], dlen[n, jb[c]]
        w = np.ones(len(n))
        open_ = ~settled(da, db, bound(n, c, w, la0, la1, lb0, lb1), bound(n, c, w, la1, la0, lb1, lb0))
        parts.append((n[open_], c[open_], np.zeros(int(open_.sum())), np.ones(int(open_.sum())),
                      da[open_], db[open_], la0[open_], la1[open_], lb0[open_], lb1[open_]))
    items = [np.concatenate(x) for x in zip(*parts)]
    swept = empty
    unproven = empty.copy()
    used = np.zeros(N, np.int64)
    total = calls = samples = 0
    total_hit = False
    tag = object()
    level = 0
    while len(items[0]):
        n = items[0]
        order = np.lexsort((items[2], items[1], n))
        items = [x[order] for x in items]
        n, c = items[0], items[1]
        # work caps, decided per move before the level (deterministic)
        cnt = np.bincount(n, minlength=N)
        stop = used + cnt > cap_move
        moves = np.nonzero((cnt > 0) & ~stop)[0]
        over = moves[total + np.cumsum(cnt[moves]) > cap_total]
        if len(over):
            total_hit = True
            stop[over] = True
        if level >= 64:  # cannot happen with finite bounds (each level halves them); a last guard
            stop[:] = True
        drop = stop[n]
        if np.any(drop):
            unproven[n[drop], c[drop]] = True
            items = [x[~drop] for x in items]
        n = items[0]
        if not len(n):
            break
        level += 1
        used += np.bincount(n, minlength=N)
        total += len(n)
        nxt = []
        for k0 in range(0, len(n), SWEEP_CHUNK):
            n, c, s0, s1, da, db, la0, la1, lb0, lb1 = (x[k0:k0 + SWEEP_CHUNK] for x in items)
            mid = 0.5 * (s0 + s1)
            wh = 0.5 * (s1 - s0)
            uniq, inv = np.unique(np.stack([n, mid], 1), axis=0, return_inverse=True)
            inv = inv.reshape(-1)
            X = scene.transforms(motion.between(uniq[:, 0].astype(int), uniq[:, 1]))
            samples += len(uniq)
            lam, lbm = X.leg_len[inv, ja[c]], X.leg_len[inv, jb[c]]
            bl0 = bound(n, c, wh, la0, lam, lb0, lbm)  # left piece [s0, mid], from s0
            bl1 = bound(n, c, wh, lam, la0, lbm, lb0)  # ... from mid
            br0 = bound(n, c, wh, lam, la1, lbm, lb1)  # right piece [mid, s1], from mid
            br1 = bound(n, c, wh, la1, lam, lb1, lbm)  # ... from s1
            # the midpoint value must be exact below the bounds that use it
            need = np.maximum(np.nan_to_num(np.maximum(bl1, br0), nan=np.inf), 0.0) + 1e-12
            dm, nc = scene.pair_values(X, inv, c, need, (tag, level, k0))
            calls += nc
            hit = dm < 0
            swept[n[hit], c[hit]] = True
            left = ~hit & ~settled(da, dm, bl0, bl1)
            right = ~hit & ~settled(dm, db, br0, br1)
            nxt.append((n[left], c[left], s0[left], mid[left], da[left], dm[left], la0[left], lam[left], lb0[left], lbm[left]))
            nxt.append((n[right], c[right], mid[right], s1[right], dm[right], db[right], lam[right], la1[right], lbm[right], lb1[right]))
        items = [np.concatenate(x) for x in zip(*nxt)]
        if len(items[0]):  # a pair found swept needs no more work on its move
            keep = ~swept[items[0], items[1]]
            items = [x[keep] for x in items]
    unproven &= ~swept
    moves = tuple(int(i) for i in np.nonzero(unproven.any(axis=1))[0])
    return swept, unproven, SweepWork(total, samples, calls, cap_move, cap_total, moves, total_hit)
