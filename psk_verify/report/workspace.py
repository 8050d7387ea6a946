"""The workspace map's outputs: ``workspace.csv`` and ``workspace.html`` (``psk-verify workspace``).

workspace.csv, one row per grid point and azimuth (point-major), columns exactly
:data:`COLUMNS`: the ball centre in P (mm, 6 decimals), the azimuth (deg from +x), the
largest feasible tilt at the table's offset (deg, 4 decimals; empty where even the
vertical axis fails), the code that binds there (empty when nothing failed up to the
scanned maximum), and the largest tilt with the table's help (empty when not computed or
when no offset makes the vertical feasible). What "largest feasible tilt" means and its
resolution: :mod:`psk_verify.kinematics.workspace`.

workspace.html: one self-contained page (inline SVG, no script, the report's
Content-Security-Policy): a heat map of the smallest largest-tilt over the azimuths at
each grid point, with and without the table, and a polar plot of the largest tilt against
the azimuth at the point where it is smallest.
"""
from __future__ import annotations

import html
import math
from pathlib import Path

import numpy as np

from .html import CSP

__all__ = ["COLUMNS", "write_workspace_csv", "workspace_csv_text", "workspace_page"]

COLUMNS = ("x", "y", "z", "azimuth_deg", "max_tilt_deg", "binding", "max_tilt_with_table_deg")


def _deg(v: float) -> str:
    return "" if not math.isfinite(v) else f"{math.degrees(v):.4f}"


def workspace_csv_text(wmap) -> str:
    """workspace.csv's text (header :data:`COLUMNS`)."""
    lines = [",".join(COLUMNS)]
    wt = wmap.with_table
    for i in range(len(wmap.azimuth)):
        x, y, z = wmap.cl_p[i]
        lines.append(",".join([f"{x:.6f}", f"{y:.6f}", f"{z:.6f}", f"{math.degrees(wmap.azimuth[i]):.6f}",
                               _deg(float(wmap.alone.max_tilt[i])), wmap.alone.binding[i],
                               "" if wt is None else _deg(float(wt.max_tilt[i]))]))
    return "\n".join(lines) + "\n"


def write_workspace_csv(wmap, path: Path) -> None:
    Path(path).write_text(workspace_csv_text(wmap), newline="\n")


def _color(v: float, lo: float, hi: float) -> str:
    """Red (small tilt) to green (large), grey for NaN."""
    if not math.isfinite(v):
        return "#999999"
    f = 0.0 if hi <= lo else min(1.0, max(0.0, (v - lo) / (hi - lo)))
    r, g = int(215 * (1 - f) + 30 * f), int(50 * (1 - f) + 160 * f)
    return f"#{r:02x}{g:02x}50"


def _heat(points: np.ndarray, vals: np.ndarray, title: str, lo: float, hi: float) -> str:
    """An SVG heat map: one square per grid point, coloured by ``vals`` (deg)."""
    W = 360
    if not len(points):
        return f"<p>{html.escape(title)}: no grid point on the surface</p>"
    x0, y0 = points[:, 0].min(), points[:, 1].min()
    p2 = points[:, :2]
    if len(p2) > 1:  # the ball centres are off the plan grid by R n: size the squares by the nearest neighbours
        d = np.sqrt(((p2[:, None, :] - p2[None, :, :]) ** 2).sum(-1))
        np.fill_diagonal(d, np.inf)
        cx = cy = 0.9 * float(np.median(d.min(axis=1)))
    else:
        cx = cy = 1.0
    sc = (W - 60) / max(points[:, 0].max() - x0 + cx, points[:, 1].max() - y0 + cy)
    out = [f'<figure><figcaption>{html.escape(title)}</figcaption><svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{W}" viewBox="0 0 {W} {W}">']
    for (x, y), v in zip(points[:, :2], vals):
        px = 30 + (x - x0) * sc
        py = W - 30 - (y - y0 + cy) * sc
        label = "vertical fails" if not math.isfinite(v) else f"{v:.2f} deg"
        out.append(f'<rect x="{px:.1f}" y="{py:.1f}" width="{cx * sc:.1f}" height="{cy * sc:.1f}" fill="{_color(v, lo, hi)}" stroke="#fff">'
                   f'<title>x {x:.2f}, y {y:.2f} mm: {label}</title></rect>')
        out.append(f'<text x="{px + cx * sc / 2:.1f}" y="{py + cy * sc / 2 + 4:.1f}" font-size="10" text-anchor="middle">'
                   f'{"-" if not math.isfinite(v) else f"{v:.1f}"}</text>')
    out.append(f'<text x="{W / 2}" y="{W - 8}" font-size="11" text-anchor="middle">x (mm, P) {x0:.1f} .. {points[:, 0].max():.1f}</text>')
    out.append(f'<text x="12" y="{W / 2}" font-size="11" transform="rotate(-90 12 {W / 2})" text-anchor="middle">y (mm, P) {y0:.1f} .. {points[:, 1].max():.1f}</text>')
    out.append("</svg></figure>")
    return "".join(out)


def _polar(az: np.ndarray, series: list[tuple[str, np.ndarray, str]], title: str) -> str:
    """An SVG polar plot: radius = largest tilt (deg, 0..90), angle = azimuth."""
    W, c, rmax = 360, 180, 150
    out = [f'<figure><figcaption>{html.escape(title)}</figcaption><svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{W}" viewBox="0 0 {W} {W}">']
    for ring in (30, 60, 90):
        out.append(f'<circle cx="{c}" cy="{c}" r="{rmax * ring / 90:.1f}" fill="none" stroke="#bbb"/>'
                   f'<text x="{c + 2}" y="{c - rmax * ring / 90 - 2:.1f}" font-size="9">{ring} deg</text>')
    out.append(f'<text x="{c + rmax + 4}" y="{c + 4}" font-size="10">+x</text>')
    for name, vals, colour in series:
        pts = []
        for a, v in zip(az, vals):
            r = rmax * (0.0 if not math.isfinite(v) else min(v, 90.0)) / 90.0
            pts.append(f"{c + r * math.cos(a):.1f},{c - r * math.sin(a):.1f}")
        if pts:
            pts.append(pts[0])
        out.append(f'<polyline points="{" ".join(pts)}" fill="none" stroke="{colour}" stroke-width="2"><title>{html.escape(name)}</title></polyline>')
    out.append("</svg>" + "".join(f'<div style="color:{col}">&#9644; {html.escape(n)}</div>' for n, _, col in series) + "</figure>")
    return "".join(out)


def workspace_page(wmap, case_name: str, notes: list[str]) -> str:
    """workspace.html's text."""
    az = wmap.azimuth
    cl = wmap.cl_p
    keys, inv = np.unique(np.round(cl, 9), axis=0, return_inverse=True)
    inv = np.asarray(inv).reshape(-1)
    alone = np.degrees(wmap.alone.max_tilt)
    wt = None if wmap.with_table is None else np.degrees(wmap.with_table.max_tilt)

    def per_point(vals):
        out = np.full(len(keys), np.nan)
        for k in range(len(keys)):
            v = vals[inv == k]
            out[k] = np.nan if np.isnan(v).any() else v.min()
        return out

    a_pt = per_point(alone)
    fin = [v for v in np.concatenate([alone, wt if wt is not None else []]) if math.isfinite(v)]
    lo, hi = (min(fin), max(fin)) if fin else (0.0, 90.0)
    parts = [_heat(keys, a_pt, "smallest largest-tilt over the azimuths, table at its offset (deg)", lo, hi)]
    if wt is not None:
        parts.append(_heat(keys, per_point(wt), "the same with the table's help (deg)", lo, hi))
    if len(keys):
        fin_pt = np.where(np.isfinite(a_pt), a_pt, -np.inf)
        k = int(np.argmin(np.where(np.isfinite(a_pt), a_pt, np.inf))) if np.isfinite(a_pt).any() else int(np.argmax(fin_pt))
        sel = inv == k
        series = [("table at its offset", alone[sel], "#c03030")]
        if wt is not None:
            series.append(("with the table's help", wt[sel], "#2060c0"))
        x, y, z = keys[k]
        parts.append(_polar(az[sel], series, f"largest tilt against azimuth at x {x:.2f}, y {y:.2f}, z {z:.2f} mm (P)"))
    codes: dict[str, int] = {}
    for b in wmap.alone.binding:
        codes[b or "none up to the scanned maximum"] = codes.get(b or "none up to the scanned maximum", 0) + 1
    rows = "".join(f"<tr><td>{html.escape(c)}</td><td>{n}</td></tr>" for c, n in sorted(codes.items()))
    note_html = "".join(f"<li>{html.escape(n)}</li>" for n in notes)
    return (
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
        f'<meta http-equiv="Content-Security-Policy" content="{html.escape(CSP)}">'
        f"<title>workspace map: {html.escape(case_name)}</title>"
        "<style>body{font-family:sans-serif;margin:1.5em}figure{display:inline-block;margin:0 1.5em 1em 0;vertical-align:top}"
        "figcaption{font-size:0.9em;max-width:360px}table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 8px}</style>"
        f"</head><body><h1>Workspace map: {html.escape(case_name)}</h1><ul>{note_html}</ul>"
        + "".join(parts)
        + f"<h2>What binds (table at its offset)</h2><table><tr><th>code</th><th>rays</th></tr>{rows}</table>"
        "<p>Every number is in workspace.csv.</p></body></html>\n"
    )
