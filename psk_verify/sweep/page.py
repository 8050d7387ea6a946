"""sweep.html: the sweep's metric plotted over each swept key, and the whole table; one self-contained file.

One panel per swept key: the chosen metric (``[sweep] metric``, default ``failed_steps``)
against that key's value, one point per variant, coloured by verdict (pass, fail; a
variant without a value, refused or not measured, is listed under the panel). A
numeric key is placed on a linear axis, any other value (a string, an array) on evenly
spaced categories in order of first appearance. The charts are inline SVG drawn here:
no script, no network (a Content-Security-Policy forbids every load), so the page opens
anywhere. Each point carries its variant and values as ``data-`` attributes.
"""
from __future__ import annotations

import html
import json
import math
from pathlib import Path
from typing import Any

__all__ = ["write_page", "render_page", "PANEL"]

PANEL = (520, 300, 60, 20, 20, 40)  # width, height, left, right, top, bottom margins (px)
_COLOURS = {"pass": "#1a7f37", "fail": "#cf222e"}
CSP = "default-src 'none'; style-src 'unsafe-inline'; img-src data:; base-uri 'none'; form-action 'none'"


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, (list, dict)):
        return json.dumps(v, separators=(",", ":"))
    return str(v)


def _ticks(lo: float, hi: float, n: int = 5) -> list[float]:
    if hi == lo:
        return [lo]
    return [lo + (hi - lo) * k / (n - 1) for k in range(n)]


def _panel(key: str, metric: str, rows: list[dict]) -> str:
    W, H, L, R, T, B = PANEL
    xs_raw = [r.get(key) for r in rows]
    numeric = all(_num(x) is not None for x in xs_raw)
    if numeric:
        xs = [float(x) for x in xs_raw]
        cats = None
    else:
        cats = list(dict.fromkeys(_fmt(x) for x in xs_raw))
        xs = [float(cats.index(_fmt(x))) for x in xs_raw]
    pts = [(x, _num(r.get(metric)), r) for x, r in zip(xs, rows)]
    shown = [(x, y, r) for x, y, r in pts if y is not None]
    missing = [r for x, y, r in pts if y is None]
    xlo, xhi = (min(xs), max(xs)) if xs else (0.0, 1.0)
    ys = [y for _, y, _ in shown] or [0.0]
    ylo, yhi = min(ys), max(ys)
    if yhi == ylo:
        ylo, yhi = ylo - 1.0, yhi + 1.0
    if xhi == xlo:
        xlo, xhi = xlo - 1.0, xhi + 1.0

    def px(x: float) -> float:
        return L + (x - xlo) / (xhi - xlo) * (W - L - R)

    def py(y: float) -> float:
        return H - B - (y - ylo) / (yhi - ylo) * (H - T - B)

    e = html.escape
    out = [f'<svg class="panel" width="{W}" height="{H}" viewBox="0 0 {W} {H}" role="img" '
           f'aria-label="{e(metric)} over {e(key)}" data-key="{e(key)}" data-metric="{e(metric)}">',
           f'<line x1="{L}" y1="{H - B}" x2="{W - R}" y2="{H - B}" class="axis"/>',
           f'<line x1="{L}" y1="{T}" x2="{L}" y2="{H - B}" class="axis"/>']
    for t in _ticks(ylo, yhi):
        out.append(f'<text x="{L - 6}" y="{py(t) + 4:.1f}" text-anchor="end">{e(f"{t:.4g}")}</text>')
    if cats is None:
        for t in _ticks(xlo, xhi):
            out.append(f'<text x="{px(t):.1f}" y="{H - B + 16}" text-anchor="middle">{e(f"{t:.4g}")}</text>')
    else:
        for k, c in enumerate(cats):
            out.append(f'<text x="{px(k):.1f}" y="{H - B + 16}" text-anchor="middle">{e(c[:16])}</text>')
    out.append(f'<text x="{(L + W - R) / 2}" y="{H - 4}" text-anchor="middle" class="label">{e(key)}</text>')
    for x, y, r in shown:
        colour = _COLOURS.get(str(r.get("verdict")), "#888")
        out.append(f'<circle cx="{px(x):.2f}" cy="{py(y):.2f}" r="4" fill="{colour}" data-variant="{e(str(r["variant"]))}" '
                   f'data-x="{e(_fmt(r.get(key)))}" data-y="{e(_fmt(r.get(metric)))}" data-verdict="{e(str(r.get("verdict")))}">'
                   f'<title>{e(str(r["variant"]))}: {e(key)} = {e(_fmt(r.get(key)))}, {e(metric)} = {e(_fmt(r.get(metric)))} '
                   f'({e(str(r.get("verdict")))})</title></circle>')
    out.append("</svg>")
    note = ""
    if missing:
        note = f'<p class="missing">no {e(metric)}: ' + ", ".join(e(str(r["variant"])) for r in missing) + "</p>"
    return f'<figure><figcaption>{e(metric)} over {e(key)}</figcaption>{"".join(out)}{note}</figure>'


def render_page(prep, rows: list[dict], cols: tuple[str, ...]) -> str:
    """The page's HTML for the prepared sweep (:func:`psk_verify.sweep.run.prepare`) and its complete rows."""
    e = html.escape
    spec = prep.spec
    metric = prep.metric
    counts = {v: sum(1 for r in rows if r.get("verdict") == v) for v in ("pass", "fail", "error")}
    head = "".join(f"<th>{e(c)}</th>" for c in cols)
    body = "".join("<tr>" + "".join(f"<td>{e(_fmt(r.get(c)))}</td>" for c in cols) + "</tr>" for r in rows)
    panels = "".join(_panel(k, metric, rows) for k in spec.keys)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta http-equiv="Content-Security-Policy" content="{e(CSP)}">
<title>sweep {e(Path(spec.file).name)}</title>
<style>
body {{ font-family: sans-serif; margin: 1.5em; }}
.axis {{ stroke: #444; }} svg text {{ font-size: 11px; fill: #333; }} svg .label {{ font-weight: bold; }}
figure {{ display: inline-block; margin: 0 1em 1em 0; }} table {{ border-collapse: collapse; font-size: 12px; }}
td, th {{ border: 1px solid #ccc; padding: 2px 6px; text-align: right; }}
</style></head><body>
<h1>Sweep {e(Path(spec.file).name)}</h1>
<p>base case {e(str(spec.base))}; checks {e(', '.join(prep.checks) or 'none (kinematics only)')};
{len(rows)} variants: {counts['pass']} pass, {counts['fail']} fail, {counts['error']} refused or not run.</p>
<h2>{e(metric)} over the swept keys</h2>
{panels}
<h2>Every variant</h2>
<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>
</body></html>
"""


def write_page(path: str | Path, prep, rows: list[dict], cols: tuple[str, ...]) -> None:
    Path(path).write_text(render_page(prep, rows, cols), encoding="utf-8")
