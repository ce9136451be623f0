"""``quadilc report DIR``: one self-contained HTML page of a results directory.

The page embeds its data and its (small, dependency-free) script, so it opens offline: a 3-D
path viewer (drag to rotate, wheel to zoom) of desired vs flown paths, the RMSE-per-iteration
chart, and the RMSE table with the paper's figures. The script marks
``<body data-rendered="yes">`` once everything is drawn, which the tests check in a
headless browser.
"""

from __future__ import annotations

import html
import json
from pathlib import Path

import numpy as np

from quadilc.experiments.runner import ExperimentResult
from quadilc.report.tables import PAPER_TABLE

_SCRIPT = (Path(__file__).with_name("report.js")).read_text()


def _downsample(a: np.ndarray, n: int = 600) -> list[list[float]]:
    step = max(1, len(a) // n)
    return np.round(a[::step], 4).tolist()


def report_html(result: ExperimentResult) -> str:
    """The page for ``result`` as a string."""
    controllers = []
    rows = []
    for name, run in result.runs.items():
        first, last = run.trials[0], run.trials[-1]
        controllers.append({
            "name": name, "trials": len(run.trials),
            "reference": _downsample(first.reference), "first": _downsample(first.states[:, :3]),
            "last": _downsample(last.states[:, :3]),
            "rmse3d": [round(t.rmse_3d(), 6) for t in run.trials]})
        x, y, z = last.rmse()
        paper = PAPER_TABLE.get(name)
        cells = "".join(f"<td>{v:.4f}</td>" for v in (x, y, z))
        pcells = "".join(f"<td>{v:.2f}</td>" for v in paper) if paper else "<td>-</td>" * 3
        rows.append(f"<tr><td>{html.escape(name)}</td>{cells}"
                    f"<td>{html.escape(last.status.kind.value)}</td>{pcells}</tr>")
    data = json.dumps({"name": result.config.name, "controllers": controllers})
    safe_data = data.replace("</", "<\\/")  # JSON inside <script> must not close it
    title = html.escape(f"quadilc: {result.config.name}")
    n = result.config.trials
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>body{{font-family:sans-serif;margin:24px;max-width:980px}}
table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:4px 8px;text-align:right}}
td:first-child{{text-align:left}}canvas{{border:1px solid #ddd;cursor:grab}}</style></head>
<body data-rendered="no"><h1>{title}</h1>
<h2>RMSE at trial {n} (m)</h2>
<table><tr><th>controller</th><th>x</th><th>y</th><th>z</th><th>status</th>
<th>paper x</th><th>paper y</th><th>paper z</th></tr>{"".join(rows)}</table>
<h2>Paths (drag to rotate, wheel to zoom)</h2>
<select id="controller"></select><br><canvas id="path3d" width="640" height="480"></canvas>
<h2>3-D RMSE per iteration</h2>
<svg id="convergence" width="640" height="320"></svg>
<script id="data" type="application/json">{safe_data}</script>
<script>{_SCRIPT}</script>
</body></html>
"""


def write_report(result: ExperimentResult, directory: str | Path) -> Path:
    """Write ``report.html`` into ``directory`` atomically; returns its path."""
    import os
    import tempfile

    d = Path(directory)
    fd, tmp = tempfile.mkstemp(prefix=".report.", suffix=".html", dir=d)
    with os.fdopen(fd, "w") as fh:
        fh.write(report_html(result))
    path = d / "report.html"
    os.replace(tmp, path)
    return path
