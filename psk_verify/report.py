"""report.html (stub until the HTML report lands: it says so on the page)."""
from __future__ import annotations

import html
from pathlib import Path


def write_report(result, path: Path) -> None:
    e = html.escape
    rows = "".join(
        f"<tr><td>{i}</td><td>{e(';'.join(result.reasons.step(i)))}</td></tr>" for i in list(map(int, (~result.ok).nonzero()[0]))[:200]
    )
    Path(path).write_text(
        "<!doctype html><html><head><meta charset='utf-8'><title>psk_verify: "
        + e(result.case.name)
        + "</title></head><body><h1>"
        + e(result.case.name)
        + f": {e(result.verdict.upper())}</h1><p><strong>This is a placeholder report</strong>: the full HTML report "
        "(charts, 3D view, gouge map) is not built yet. See summary.json and program.csv.</p>"
        + f"<p>{result.steps} steps, {int((~result.ok).sum())} failed.</p><table><tr><th>step</th><th>reasons</th></tr>{rows}</table></body></html>\n"
    )
