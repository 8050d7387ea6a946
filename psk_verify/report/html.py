"""report.html: the verification report, one self-contained file.

The page is rendered from :func:`psk_verify.report.model.report_model` through the
Jinja2 template ``templates/report.html.j2`` with autoescape on, so case names and
any user text appear as text. The charts and 3D views are drawn in the browser by
plotly (its offline bundle from the installed ``plotly`` package, inlined
gzip-compressed and base64-encoded, decompressed by the page: :func:`plotly_gz_base64`) and
``assets/report.js`` from the model's data, passed as JSON in a
``<script type="application/json">`` block in which every ``<``, ``>`` and ``&`` is
written as a ``\\u00XX`` escape (so neither ``</script>`` nor ``<!--`` can occur).

Nothing is loaded from anywhere: every script and style is inline, the meshes are
in the data block, and a Content-Security-Policy (``default-src 'none'``) makes the
browser refuse any network or file load the page might still attempt.
"""
from __future__ import annotations

import base64
import gzip
import json
import math
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any, Callable

from ..io.atomic import write_atomic

__all__ = ["write_report", "render_report", "CSP", "json_for_script", "plotly_gz_base64"]

# No network, no other files: inline scripts/styles, data: and blob: images (plotly's
# downloads), workers from blob: (plotly's WebGL code does not need them, but allows it).
# 'unsafe-eval': the plotly bundle compiles shader code with new Function(), and the page
# evaluates the bundle itself once it has decompressed it.
CSP = (
    "default-src 'none'; script-src 'unsafe-inline' 'unsafe-eval'; style-src 'unsafe-inline'; "
    "img-src data: blob:; font-src data:; connect-src 'none'; worker-src blob:; "
    "base-uri 'none'; form-action 'none'"
)


def json_for_script(data: Any) -> str:
    """JSON safe inside ``<script type="application/json">``: NaN refused, ``< > &``
    and the JS line separators escaped (still valid JSON with the same value)."""
    text = json.dumps(data, allow_nan=False, separators=(",", ":"), sort_keys=True)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026").replace("\u2028", "\\u2028").replace("\u2029", "\\u2029")


@lru_cache(maxsize=1)
def _plotly_js() -> str:
    from plotly.offline import get_plotlyjs

    return get_plotlyjs()


@lru_cache(maxsize=1)
def plotly_gz_base64() -> str:
    """plotly's offline bundle, gzip-compressed (level 9, no timestamp: deterministic)
    and base64-encoded, for the page's ``#plotly-gz`` block (the page decompresses it).

    Compressed because the bundle was nearly half of a report's size (issue 17; the
    sizes are in docs/decisions.md). Base64 holds no ``<``, so nothing in it can close the block."""
    return base64.b64encode(gzip.compress(_plotly_js().encode("utf-8"), 9, mtime=0)).decode("ascii")


def _asset(name: str) -> str:
    return resources.files("psk_verify").joinpath("assets", name).read_text(encoding="utf-8")


@lru_cache(maxsize=1)
def _environment():
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.PackageLoader("psk_verify", "templates"),
        autoescape=True,  # every {{ }} is escaped unless marked |safe (only our own JS/CSS/JSON)
        undefined=jinja2.StrictUndefined,
        keep_trailing_newline=True,
    )
    return env


def _fmt(x: Any, nd: int = 4) -> str:
    if x is None:
        return "—"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int, float)) and math.isfinite(float(x)):
        return f"{float(x):.{nd}f}"
    return str(x)


def _details(details: list[dict]) -> str:
    """A failure row's numbers, grouped by kind: ``platform_cone 1: -3.2, 4: -1.0 deg margin``."""
    groups: dict[str, list[dict]] = {}
    for d in details:
        groups.setdefault(d["code"].partition(":")[0], []).append(d)
    parts = []
    for kind, ds in groups.items():
        vals = []
        for d in ds:
            arg = d["code"].partition(":")[2]
            v = d["value"]
            num = "" if v is None else (f"{v:.3g}" if d["unit"] == "rcond" else f"{v:.3f}")
            vals.append(" ".join(x for x in (arg + (":" if arg and num else ""), num) if x))
        unit = next((d["unit"] for d in ds if d["value"] is not None), "")
        body = ", ".join(v for v in vals if v)
        parts.append(" ".join(x for x in (kind, body, unit) if x))
    return "; ".join(parts)


def _page_data(model: dict) -> dict:
    """What the page's script needs: the model without the failure rows and the summary
    (both are rendered as HTML tables, not duplicated in the data block)."""
    data = {k: v for k, v in model.items() if k not in ("summary",)}
    data["failures"] = {k: v for k, v in model["failures"].items() if k != "rows"}
    return data


def render_report(model: dict) -> str:
    """The report page (a str) for a report model."""
    env = _environment()
    tpl = env.get_template("report.html.j2")
    return tpl.render(
        m=model,
        csp=CSP,
        css=_asset("report.css"),
        app_js=_asset("report.js").replace("</script", "<\\/script"),
        plotly_gz=plotly_gz_base64(),
        data_json=json_for_script(_page_data(model)),
        fmt=_fmt,
        details=_details,
    )


def write_report(result, path: str | Path, *, scene_exporter: Callable[[int], Any] | None = None) -> Path:
    """Write ``report.html`` for a verification result, atomically (:func:`psk_verify.io.atomic.write_atomic`).

    ``scene_exporter(step) -> trimesh.Scene`` gives the 3D view its meshes (the pipeline's
    :func:`psk_verify.verify.scene_exporter`; without one the view draws the kinematic
    skeleton): the report never builds the scene itself. See
    :func:`psk_verify.report.model.report_model`.
    """
    from .model import report_model

    path = Path(path)
    html = render_report(report_model(result, scene_exporter=scene_exporter))
    return write_atomic(path, lambda fh: fh.write(html))
