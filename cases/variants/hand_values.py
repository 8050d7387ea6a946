"""Independent hand values for the variant cases (numpy only; imports nothing of psk_verify).

Run ``python cases/variants/hand_values.py`` to print them. The formulas, written
out so that each case's comments can quote them:

surface   z = c sqrt(1 - x²/a² - y²/b²),  n = g/|g|,  g = (x/a², y/b², z/c²)
region    normal within alpha of +z:  n_z >= cos(alpha)
feed      along x, sign sigma = +1 or -1 (zig-zag passes alternate):
          tau = sigma (1, 0, dz/dx)/|.|,  dz/dx = -c² x / (a² z)
axis      t = sin(beta) tau + cos(beta) n          (eqs 7-8, theta = 0)
CL        CL_H0 = S + R n + origin                 (eqs 5-6, table at zero)
rotation  M = Rodrigues(k, phi), k = e_z x t / |e_z x t|, cos(phi) = t_z (M e_z = t)
legs      A_j = CL + M (a_j + ell e_z),  q_j = A_j - B_j,  d_j = |q_j|   (eq 14, 20)
cones     base: angle(q_j, s0_j); platform: angle(q_j, M s0p_j), s0 the zero-pose
          leg directions (the default mounting axes) unless a case sets others
zero pose z_A = z_B - sqrt(d0² - h²), h = |A_j - B_j|_xy, d0 = (dmin + dmax)/2
"""
from __future__ import annotations

import math

import numpy as np


def circle(r, deg):
    a = np.radians(deg)
    return np.stack([r * np.cos(a), r * np.sin(a), np.zeros_like(a)], 1)


BASE_DEG = np.array([-15, 15, 105, 135, 225, 255.0])
PLAT_DEG = np.array([315, 45, 75, 165, 195, 285.0])


def machine(base_r=300.0, plat_r=200.0, base_deg=BASE_DEG, plat_deg=PLAT_DEG, z_base=1100.0, ell=150.0, stroke=(250.0, 950.0)):
    B = circle(base_r, base_deg) + [0, 0, z_base]
    a = circle(plat_r, plat_deg)
    h = np.linalg.norm(a[:, :2] - B[:, :2], axis=1)
    d0 = 0.5 * sum(stroke)
    zA = z_base - math.sqrt(d0 * d0 - h[0] ** 2)
    p0 = np.array([0, 0, zA])
    s0 = (p0 + a - B) / d0
    return dict(B=B, a=a, ell=ell, h=h, zA=zA, cl0=p0 - [0, 0, ell], s0=s0)


def rot_from_z(t):
    t = np.asarray(t, float)
    k = np.cross([0, 0, 1.0], t)
    s = np.linalg.norm(k, axis=-1)
    c = t[..., 2]
    k = np.where(s[..., None] > 1e-15, k / np.maximum(s, 1e-300)[..., None], [1.0, 0, 0])
    K = np.zeros(t.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = k[..., 2], -k[..., 1], k[..., 0]
    I = np.eye(3)
    return I + s[..., None, None] * K + (1 - c)[..., None, None] * (K @ K)


def region(axes=(25.0, 50.0, 20.0), alpha_deg=12.0, n=301):
    a, b, c = axes
    x, y = np.meshgrid(np.linspace(-a, a, n), np.linspace(-b, b, n))
    r2 = 1 - x**2 / a**2 - y**2 / b**2
    ok = r2 > 1e-9
    x, y = x[ok], y[ok]
    z = c * np.sqrt(r2[ok])
    g = np.stack([x / a**2, y / b**2, z / c**2], 1)
    nrm = g / np.linalg.norm(g, axis=1, keepdims=True)
    keep = nrm[:, 2] >= math.cos(math.radians(alpha_deg)) - 1e-12
    S = np.stack([x, y, z], 1)[keep]
    return S, nrm[keep], (a, b, c)


def tool(S, nrm, axes, sigma, beta_deg=15.0, R=2.5, origin=(0, 0, 300.0)):
    a, b, c = axes
    dzdx = -c * c * S[:, 0] / (a * a * S[:, 2])
    tau = sigma * np.stack([np.ones_like(dzdx), np.zeros_like(dzdx), dzdx], 1)
    tau /= np.linalg.norm(tau, axis=1, keepdims=True)
    be = math.radians(beta_deg)
    t = math.sin(be) * tau + math.cos(be) * nrm
    return S + R * nrm + np.asarray(origin), t


def ik(m, cl, t, offset=(0, 0, 0.0), base_axes=None, plat_axes=None):
    M = rot_from_z(t)
    A = cl[:, None, :] + np.asarray(offset) + np.einsum("nij,kj->nki", M, m["a"] + [0, 0, m["ell"]])
    q = A - m["B"]
    d = np.linalg.norm(q, axis=2)
    s = q / d[..., None]
    ba = m["s0"] if base_axes is None else base_axes
    pa = np.einsum("nij,kj->nki", M, m["s0"] if plat_axes is None else plat_axes)
    ang_b = np.degrees(np.arccos(np.clip(np.einsum("nki,ki->nk", s, ba), -1, 1)))
    ang_p = np.degrees(np.arccos(np.clip(np.einsum("nki,nki->nk", s, pa), -1, 1)))
    return d, ang_b, ang_p, A


if __name__ == "__main__":
    m = machine()
    print("paper machine: h =", m["h"].round(3), "z_A - z_B =", round(m["zA"] - 1100, 3), "CL0 =", m["cl0"].round(3))
    S, nrm, ax = region()
    for sg in (+1, -1):
        cl, t = tool(S, nrm, ax, sg)
        d, ab, ap, _ = ik(m, cl, t)
        tilt = np.degrees(np.arccos(t[:, 2]))
        print(f"cap 12deg, feed {sg:+d}: tilt {tilt.min():.2f}..{tilt.max():.2f} deg, legs {d.min():.2f}..{d.max():.2f} mm, "
              f"base cone max {ab.max():.2f}, platform cone max {ap.max():.2f} deg")


def seg_min_distance(P0, P1, Q0, Q1, n=161):
    """Brute force: min distance over n x n points on two segments, and its error bound
    (the true minimum lies within (|P1-P0| + |Q1-Q0|) / (2 (n-1)) below the sampled one)."""
    s = np.linspace(0, 1, n)
    P = P0[..., None, :] + s[:, None] * (P1 - P0)[..., None, :]
    Q = Q0[..., None, :] + s[:, None] * (Q1 - Q0)[..., None, :]
    d = np.linalg.norm(P[..., :, None, :] - Q[..., None, :, :], axis=-1).min(axis=(-1, -2))
    err = (np.linalg.norm(P1 - P0, axis=-1) + np.linalg.norm(Q1 - Q0, axis=-1)) / (2 * (n - 1))
    return d, err


def raster_counts(axes=(25.0, 50.0, 20.0), alpha_deg=12.0, stepover=1.0, spacing=0.5):
    """Steps of the raster (feed x) by its documented rules, with an independent arc length.

    Region in plan (n_z >= cos alpha, T = tan² alpha):
        x² (1/a⁴ + T/(a²c²)) + y² (1/b⁴ + T/(b²c²)) <= T/c²
    passes: levels centred in [-Y_t, Y_t], stepover apart, floor(2 Y_t / stepover) + 1 of them;
    steps per pass: ceil(L / spacing) + 1, L the arc length of the section y = level inside
    the region (summed chords of 20001 points of z(x) = c sqrt(1 - x²/a² - y²/b²)).
    Returns (total steps, steps of each pass)."""
    a, b, c = axes
    T = math.tan(math.radians(alpha_deg)) ** 2
    kx, ky, r = 1 / a**4 + T / (a * a * c * c), 1 / b**4 + T / (b * b * c * c), T / c**2
    Yt = math.sqrt(r / ky)
    npass = int(math.floor(2 * Yt / stepover + 1e-9)) + 1
    levels = (np.arange(npass) - 0.5 * (npass - 1)) * stepover
    per = []
    for y in levels:
        xl = math.sqrt(max(0.0, (r - ky * y * y) / kx))
        x = np.linspace(-xl, xl, 20001)
        z = c * np.sqrt(np.maximum(0.0, 1 - x**2 / a**2 - y**2 / b**2))
        L = np.hypot(np.diff(x), np.diff(z)).sum()
        per.append(max(1, math.ceil(L / spacing)) + 1 if L > 0 else 1)
    return sum(per), per


def roty(deg):
    g = math.radians(deg)
    return np.array([[math.cos(g), 0, math.sin(g)], [0, 1, 0], [-math.sin(g), 0, math.cos(g)]])


def report_variants():
    m = machine()
    S, nrm, ax = region()
    n, per = raster_counts()
    print(f"cap raster (12 deg, stepover 1, spacing 0.5): {n} steps in {len(per)} passes; first pass {per[0]} steps")
    # thick legs: platform-side chords and the base-side pairs' distances over the cap
    A = m["a"]
    for j, k in ((1, 2), (3, 4), (5, 0)):
        print(f"thick legs: |A{j + 1} - A{k + 1}| = {np.linalg.norm(A[j] - A[k]):.3f} mm (any pose: the platform is rigid)")
    print(f"thick legs: |B1 - B2| = {np.linalg.norm(m['B'][0] - m['B'][1]):.3f} mm")
    worst = {}
    for sg in (+1, -1):
        cl, t = tool(S[::7], nrm[::7], ax, sg)
        _, _, _, Aw = ik(m, cl, t)
        for j, k in ((0, 1), (2, 3), (4, 5)):
            d, err = seg_min_distance(m["B"][j], Aw[:, j], m["B"][k], Aw[:, k])
            worst[(j, k)] = min(worst.get((j, k), np.inf), (d - err).min())
    for (j, k), v in worst.items():
        print(f"thick legs: pair {j + 1}-{k + 1} segment distance over the cap >= {v:.2f} mm")
    # real (flat-ended cylinder) shape: k = max |s_j - s_k| over the platform-side pairs
    kmax = 0.0
    for sg in (+1, -1):
        cl, t = tool(S, nrm, ax, sg)
        d, _, _, Aw = ik(m, cl, t)
        s = (Aw - m["B"]) / d[..., None]
        for j, k in ((1, 2), (3, 4), (5, 0)):
            kmax = max(kmax, np.linalg.norm(s[:, j] - s[:, k], axis=1).max())
    chord = np.linalg.norm(A[1] - A[2])
    print(f"thick legs: max |s_j - s_k| (platform-side pairs) = {kmax:.4f}; cylinders surely overlap if "
          f"D > 2 |A_j - A_k| / (2 - k) = {2 * chord / (2 - kmax):.2f} mm (delta = {chord / (2 - kmax):.2f} mm back from A)")
    # short stroke: lead 0, stroke [620, 686]
    lo_s, hi_s = 620.0, 686.0
    ms = machine(stroke=(lo_s, hi_s))
    cl, t = tool(S, nrm, ax, +1, beta_deg=0.0)
    d, ab, ap, _ = ik(ms, cl, t)
    tilt = np.degrees(np.arccos(t[:, 2]))
    bad = ((d < lo_s) | (d > hi_s)).any(1)
    print(f"short stroke [{lo_s:g}, {hi_s:g}], lead 0: CL0 z = {ms['cl0'][2]:.3f}; legs {d.min():.2f}..{d.max():.2f}; "
          f"failing {bad.mean():.3f} of the region area; tilt of failing >= {tilt[bad].min():.2f}, of passing <= {tilt[~bad].max():.2f} deg; "
          f"base cone max {ab.max():.2f}, platform {ap.max():.2f} deg")
    # the raster's first step: pass 0 at y = -(npass - 1)/2 * stepover, fed +x, starting at -x_lim
    a_, b_, c_ = ax
    T = math.tan(math.radians(12.0)) ** 2
    y0 = -(len(per) - 1) / 2
    xl = math.sqrt((T / c_**2 - y0 * y0 * (1 / b_**4 + T / (b_ * b_ * c_ * c_))) / (1 / a_**4 + T / (a_ * a_ * c_ * c_)))
    P = np.array([[-xl, y0, c_ * math.sqrt(1 - xl**2 / a_**2 - y0**2 / b_**2)]])
    g = P / np.array([a_**2, b_**2, c_**2])
    nP = g / np.linalg.norm(g)
    clP, tP = tool(P, nP, ax, +1, beta_deg=0.0)
    dP, _, _, _ = ik(ms, clP, tP)
    print(f"  first step at CC = {P[0].round(3)}: tilt {math.degrees(math.acos(tP[0, 2])):.2f} deg, legs {dP.round(2)}")
    # off-centre workpiece: origin (250, 0, 300), table at zero
    S0 = S[::5]
    for sg in (+1, -1):
        cl, t = tool(S0, nrm[::5], ax, sg, origin=(250.0, 0.0, 300.0))
        d, ab, ap, _ = ik(m, cl, t)
        f = (d < 250) | (d > 950) | (ab > 45) | (ap > 45)
        print(f"off-centre (250, 0, 300), table at 0, feed {sg:+d}: legs {d.min():.1f}..{d.max():.1f}, base cone max {ab.max():.2f}, "
              f"platform cone max {ap.max():.2f}; infeasible at {f.any(1).mean():.3f} of the region")
    # tilted platform mounts: s0 turned 20 deg about +y
    pa = m["s0"] @ roty(20.0).T
    for sg in (+1, -1):
        cl, t = tool(S, nrm, ax, sg)
        d, ab, ap, _ = ik(m, cl, t, plat_axes=pa)
        f = (ap > 45).any(1)
        print(f"tilted mounts 20 deg, feed {sg:+d}: platform cone max {ap.max():.2f} deg, failing {f.mean():.3f} of the region; "
              f"x of failing >= {S[f, 0].min() if f.any() else float('nan'):.2f}")
    return m


if __name__ == "__main__":
    report_variants()
