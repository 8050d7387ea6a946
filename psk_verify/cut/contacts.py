"""The non-cutting bodies against the material: the shank, the holder and the spindle.

The ball removes material; anything else of the tool that touches material is a collision
(``collision:shank-stock``, ``collision:holder-stock``). :func:`body_contacts` tests each body's surface points
(:func:`~psk_verify.cut.zmap.body_surface_points`) at the path's poses against the z-map's
heights, culled first by :func:`stock_reach_box` (where CL must be for a body to reach any
material) and sampled by :func:`contact_sample_plan` within ``CONTACT_POINT_BUDGET`` tests at
once; within a chunk of moves the exact state is the map before it with the chunk's earlier
ball capsules applied point-wise (:func:`capsule_bottom_cross`). A z-map answer, so it holds to the map's spacing (stated with the result).
"""
from __future__ import annotations
import numpy as np
from ..geometry.segments import clip_segments_to_box
from ..geometry.tool import Tool
from .zmap import RangeMax, ZMap, body_surface_points, capsule_bottom, dilated_max
from .unions import axis_rotations


# ----------------------------------------------------------------------------- non-cutting bodies
CONTACT_POINT_BUDGET = 1_000_000
"""Body-contact check: (pose, body point) tests held at once (about 100 MB of temporaries)."""


def stock_reach_box(zmap: ZMap, outer: ZMap | None, r_body: float) -> tuple[np.ndarray, np.ndarray]:
    """The box (lo (3,), hi (3,)) in P that CL must enter for a body within ``r_body`` of CL to
    reach any material of the maps: their plan extents plus one node spacing (``lookup_max``
    reads the nodes around a point), up to the highest initial top; empty (lo > hi) when
    there is no material."""
    los, his, tops = [], [], []
    for m in (zmap, outer):
        if m is None or not m.z.size or not np.isfinite(m.z).any():
            continue
        los.append([m.x0 - m.g, m.y0 - m.g])
        his.append([m.x0 + m.nx * m.g, m.y0 + m.ny * m.g])
        tops.append(float(np.max(m.z[np.isfinite(m.z)])))
    if not los:
        return np.full(3, np.inf), np.full(3, -np.inf)
    lo = np.r_[np.min(los, axis=0) - r_body, -np.inf]
    hi = np.r_[np.max(his, axis=0) + r_body, max(tops) + r_body]
    return lo, hi


def contact_sample_plan(motion, reach: float, sample_mm: float, box) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Where to sample each move for the body check: ``(f_lo, f_hi, counts, with_lo)`` per step.

    Samples are needed only while CL is inside ``box`` (:func:`stock_reach_box`: elsewhere
    no body point can reach material), so each move is clipped to the fractions
    ``[f_lo, f_hi]`` where its CL is in the box and sampled there so that no body
    point moves more than ``sample_mm`` between samples (CL displacement plus
    ``reach`` times the tilt change, pro rata). The count is thus bounded by the
    stock's size over the resolution, not by the move's length: two CL rows 2e7 mm
    apart cost a few hundred samples, not 7e7 (issue 18). Pose model: CL moves on
    the chord, so the clip is exact. RPY model: the same clip; the axis may turn
    farther than the angle between its ends, so the tilt term uses the move's bound
    on the angular speed (``Motion.rotation_rate_bound``). Legs model: the box is widened by twice the
    move's midpoint deviation from its chord (first order, like ``ball_path``).
    Sample i of move n (``counts[n]`` of them) is at ``f_lo + (f_hi - f_lo) (i + 1 -
    with_lo) / (counts - with_lo)``: the clipped range's end always, its start when
    it is interior (fraction 0 is the previous step, sampled by its own move).
    A move entirely outside has no sample (its bodies are clear).
    """
    cl = np.asarray(motion.steps.cl_workpiece, float)
    ax = np.asarray(motion.steps.axis, float)
    N = len(cl)
    lo, hi = (np.asarray(v, float) for v in box)
    if N == 0:
        return np.zeros(0), np.ones(0), np.zeros(0, int), np.zeros(0, int)
    p0 = np.concatenate([cl[:1], cl[:-1]])  # step 0: a move of length zero at its pose
    d = cl - p0
    widen = np.zeros(N)
    if N > 1 and getattr(motion, "interpolation", "pose") != "pose":
        mid = motion.between(np.arange(1, N), np.full(N - 1, 0.5)).cl_workpiece
        widen[1:] = 2.0 * np.linalg.norm(mid - 0.5 * (cl[:-1] + cl[1:]), axis=1)
    f_lo, f_hi, hit = clip_segments_to_box(p0, d, lo[None, :] - widen[:, None], hi[None, :] + widen[:, None])
    tilt = np.r_[0.0, np.arccos(np.clip(np.einsum("ij,ij->i", ax[1:], ax[:-1]), -1, 1))]
    if N > 1 and getattr(motion, "interpolation", "pose") == "rpy":  # the axis turns at most |omega|, not the chord angle
        tilt = np.maximum(tilt, motion.rotation_rate_bound())
    disp = (np.linalg.norm(d, axis=1) + reach * tilt) * (f_hi - f_lo)
    with_lo = (hit & (f_lo > 0)).astype(int)
    counts = np.where(hit, np.maximum(1, np.ceil(disp / sample_mm)).astype(np.int64) + with_lo, 0)
    counts[0] = 1 if hit[0] else 0
    return f_lo, f_hi, counts, with_lo


def body_contacts(motion, tool: Tool, zmap: ZMap, path_pts: np.ndarray, owner: np.ndarray, *,
                  contact_mm: float, sample_mm: float, chunk: int = 16, outer: ZMap | None = None,
                  outer_max: RangeMax | None = None, patch_mm: float = 4.0) -> tuple[dict[str, np.ndarray], ZMap]:
    """Cut the z-map along the path and find neck/shank/holder contact with the stock.

    For every step n, the body's surface points at the step pose and at
    samples of the move into n (spaced so no body point moves more than
    ``sample_mm`` between samples, from the CL displacement and the tilt
    change) are tested against the stock **as it was before that move**
    (material below ``Z``, taking the largest of the four surrounding nodes).
    The depth of the deepest point below the stock top is the penetration;
    above ``contact_mm`` it is a collision. Moves are processed in chunks of
    ``chunk``: points are first tested against the field before the chunk
    (more material, so a point that clears it clears the exact state), and
    only the points that do not are re-tested against the exact state (the
    chunk's earlier capsules applied point-wise).

    Bounding before testing points: a pose is dropped when the body's lowest
    possible point clears the highest initial stock under the body's plan box
    (``outer_max``, plus one coarse cell for peaks between its nodes); the
    body's surface points are grouped into cubes of ``patch_mm`` (a centre
    and a radius each), and a patch is dropped when its lowest possible point
    clears the same bound taken over the patch's own plan box
    (:func:`~psk_verify.cut.zmap.dilated_max`); only the points of the remaining
    patches that lie below their patch's bound are looked up. Each bound is
    the body-level one restricted to a smaller box, so it drops only points
    the body-level test would have kept with a depth at most ``contact_mm``
    under the same assumption: the verdicts are those of testing every point.

    ``zmap`` covers the ball's reach (the only place the stock changes);
    ``outer``, a coarser map of the **initial** stock over the bodies' reach,
    answers for points outside it.

    Returns ``({"shank": (N,), "holder": (N,)} penetration mm (<= 0: clear;
    ``-inf`` where a bounding test already proved the body clear), the cut z-map)``.
    """
    N = motion.n_steps
    R = tool.radius
    bodies = {"shank": [p for p in tool.non_cutting() if p.body == "shank"],
              "holder": [p for p in tool.non_cutting() if p.body == "holder"]}
    pts_tool = {b: (np.concatenate([body_surface_points(p.z_from, p.z_to, p.radius, sample_mm) for p in ps])
                    if ps else np.zeros((0, 3))) for b, ps in bodies.items()}
    reach = tool.length_to_spindle_mm + 0.5 * tool.holder_diameter
    # pose samples per move, only where the bodies can reach the stock (the job's needs, not the coordinates)
    r_body = max((float(np.linalg.norm(P, axis=1).max()) for P in pts_tool.values() if len(P)), default=0.0)
    f_lo, f_hi, nf, with_lo = contact_sample_plan(motion, reach, sample_mm, stock_reach_box(zmap, outer, r_body))
    step_of = np.repeat(np.arange(N), nf)
    pen = {b: np.full(N, -np.inf) for b in bodies}
    # segments of the cut, by owner step (segment k: path_pts[k] -> path_pts[k+1])
    seg_owner = owner
    seg_start = np.searchsorted(seg_owner, np.arange(N + 1), side="left")  # segments of move n: [seg_start[n], seg_start[n+1])
    pose_start = np.searchsorted(step_of, np.arange(N + 1), side="left")
    patches = {b: _patches(P, patch_mm) for b, P in pts_tool.items()}
    rad_max = max((float(v[3].max(initial=0.0)) for v in patches.values()), default=0.0)
    dil = None if outer_max is None or outer is None else dilated_max(outer_max, outer, rad_max, outer.g)
    outer_top = np.max(outer.z) if outer is not None and outer.z.size else -np.inf
    zmax_global = max(np.max(zmap.z) if zmap.z.size else -np.inf, outer_top)

    def top_at(x, y):
        t = zmap.lookup_max(x, y)
        if outer is not None:
            fx = (x - zmap.x0) / zmap.g
            fy = (y - zmap.y0) / zmap.g
            out = (fx < 0) | (fy < 0) | (fx > zmap.nx - 1) | (fy > zmap.ny - 1)
            if np.any(out):
                t = np.where(out, outer.lookup_max(x, y), t)
        return t

    for a in range(0, N, chunk):
        b = min(N, a + chunk)
        ps, pe = pose_start[a], pose_start[b]
        if pe > ps:  # this chunk's poses only: memory bounded by the chunk, not the program
            k_of = step_of[ps:pe]
            i_in = np.arange(pe - ps) - (pose_start[k_of] - ps)  # sample index within its move
            span = (f_hi - f_lo)[k_of]
            frac = f_lo[k_of] + span * (i_in + 1 - with_lo[k_of]) / np.maximum(nf[k_of] - with_lo[k_of], 1)
            poses = motion.between(k_of, frac)
            pcl, pax = poses.cl_workpiece, poses.axis  # indexed from ps
        for body, P in pts_tool.items():
            if not len(P) or pe <= ps:
                continue
            # quick reject: the body's lowest possible point above every node
            low = pcl[:, 2] + np.minimum(P[:, 2].min() * pax[:, 2], P[:, 2].max() * pax[:, 2]) \
                - np.abs(P[:, :2]).max() * np.sqrt(np.maximum(0.0, 1 - pax[:, 2] ** 2)) - 1e-9
            if outer_max is not None:  # the initial stock bounds the current one: local maximum under the body
                rad = np.abs(P[:, :2]).max() + np.abs(P[:, 2]).max() * np.sqrt(np.maximum(0.0, 1 - pax[:, 2] ** 2))
                loc = outer_max.query(pcl[:, :2] - rad[:, None], pcl[:, :2] + rad[:, None])
                loc = loc + (0.0 if outer is None else outer.g)  # peaks between the coarse nodes
            else:
                loc = np.full(pe - ps, zmax_global)
            ci = np.nonzero(low - loc < contact_mm)[0]
            if not len(ci):
                continue
            # poses in slices of at most CONTACT_POINT_BUDGET point tests: memory bounded for a buried body
            for cand in np.array_split(ci, -(-len(ci) * len(P) // CONTACT_POINT_BUDGET)):  # local sample indices
                M = axis_rotations(pax[cand])
                # patches first: a patch whose lowest possible point clears the stock bound around it is dropped
                Ps, pstart, pcen, prad = patches[body]
                cw = pcl[cand][:, None, :] + np.matmul(M, pcen.T).transpose(0, 2, 1)  # (k, patches, 3)
                bnd = loc[cand][:, None] if dil is None else np.minimum(loc[cand][:, None], dil.lookup_max(cw[..., 0], cw[..., 1]))
                kp, pp = np.nonzero(cw[..., 2] - prad[None, :] < bnd + contact_mm)
                if not len(kp):
                    continue
                # then the points of the kept patches below their patch's bound: z first, then x, y for those
                cnt = pstart[pp + 1] - pstart[pp]
                rep = np.repeat(np.arange(len(kp)), cnt)
                pi = np.arange(int(cnt.sum())) - np.repeat(np.cumsum(cnt) - cnt - pstart[pp], cnt)
                ki = kp[rep]
                zp = pcl[cand[ki], 2] + np.einsum("nj,nj->n", M[ki, 2, :], Ps[pi])
                low_pt = np.nonzero(zp < bnd[kp, pp][rep] + contact_mm)[0] if dil is not None else \
                    np.nonzero(zp < loc[cand][ki] + contact_mm)[0]
                if not len(low_pt):
                    continue
                ki, pi, qz = ki[low_pt], pi[low_pt], zp[low_pt]
                xy = pcl[cand[ki], :2] + np.einsum("nij,nj->ni", M[ki, :2, :], Ps[pi])
                top = top_at(xy[:, 0], xy[:, 1])
                depth = top - qz
                hot = np.nonzero(depth > contact_mm)[0]
                if len(hot):
                    # exact state before each move: apply the chunk's earlier segments point-wise
                    n_of = k_of[cand[ki[hot]]]
                    s0 = seg_start[a]
                    for n in np.unique(n_of):
                        h = hot[n_of == n]
                        if seg_start[n] > s0:
                            c0 = path_pts[s0:seg_start[n]]
                            c1 = path_pts[s0 + 1:seg_start[n] + 1]
                            zb = np.min(_bottom_max4(zmap, xy[h, 0], xy[h, 1], c0, c1, R), axis=1)
                            depth[h] = np.minimum(top[h], zb) - qz[h]
                np.maximum.at(pen[body], k_of[cand[ki]], depth)
        s, e = seg_start[a], seg_start[b]
        if e > s:
            zmap.cut_segments(path_pts[s:e], path_pts[s + 1:e + 1], R, continues=s > 0)
            if outer_max is None:
                zmax_global = max(np.max(zmap.z), outer_top)
    return pen, zmap


def _patches(P: np.ndarray, size: float):
    """Group tool-frame points (K, 3) into cubes of edge ``size``.

    Returns ``(points sorted by patch (K, 3), starts (n + 1,), centres (n, 3), radii (n,))``:
    patch j holds ``points[starts[j]:starts[j + 1]]``, all within ``radii[j]`` of ``centres[j]``.
    """
    if not len(P):
        return P, np.zeros(1, int), np.zeros((0, 3)), np.zeros(0)
    key = np.floor(P / size).astype(np.int64)
    _, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.ravel()
    order = np.argsort(inv, kind="stable")
    counts = np.bincount(inv)
    starts = np.r_[0, np.cumsum(counts)]
    Ps = P[order]
    lo = np.minimum.reduceat(Ps, starts[:-1], axis=0)
    hi = np.maximum.reduceat(Ps, starts[:-1], axis=0)
    cen = 0.5 * (lo + hi)
    d2 = np.sum((Ps - np.repeat(cen, counts, axis=0)) ** 2, axis=1)
    rad = np.sqrt(np.maximum.reduceat(d2, starts[:-1])) * (1 + 1e-12) + 1e-12
    return Ps, starts, cen, rad


def _bottom_max4(zmap: ZMap, x, y, c0, c1, R):
    """Capsule bottoms at the (up to) four nodes around (x, y), max over the nodes: (k, S)."""
    fx = np.floor((x - zmap.x0) / zmap.g)
    fy = np.floor((y - zmap.y0) / zmap.g)
    out = None
    for di in (0, 1):
        for dj in (0, 1):
            nx = zmap.x0 + zmap.g * (fx + di)
            ny = zmap.y0 + zmap.g * (fy + dj)
            zb = capsule_bottom_cross(nx, ny, c0, c1, R)
            out = zb if out is None else np.maximum(out, zb)
    return out


def capsule_bottom_cross(x, y, c0, c1, R):
    return capsule_bottom(x[:, None], y[:, None], c0[None, :, :], c1[None, :, :], R)
