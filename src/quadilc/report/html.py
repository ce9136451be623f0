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
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from quadilc.report.palette import DESIRED_COLOR, FIRST_TRIAL_COLOR, controller_colors
from quadilc.report.tables import PAPER_TABLE, peaks_table, setting

if TYPE_CHECKING:
    from quadilc.report.plots import Result
    from quadilc.sim.result import TrialResult

    class ReportResult(Result, Protocol):
        """An experiment's trials per controller, and its name."""

        @property
        def name(self) -> str: ...

        @property
        def raw_config(self) -> dict[str, Any]: ...

_SCRIPT = (Path(__file__).with_name("report.js")).read_text()


def _downsample(a: np.ndarray, n: int = 600) -> list[list[float]]:
    step = max(1, len(a) // n)
    return np.round(a[::step], 4).tolist()


def _status(trial: TrialResult) -> str:
    """'completed', or e.g. 'stopped at 0.67 s' (the reason goes in the cell's tooltip)."""
    st = trial.status
    return st.kind.value if st.ok or st.time is None else f"{st.kind.value} at {st.time:.2f} s"


def report_html(result: ReportResult) -> str:
    """The page for ``result`` as a string.

    Each controller is drawn in its :func:`~quadilc.report.palette.controller_colors` colour,
    the same as in the PNG figures; the desired path is black dashed and trial 1 grey.
    """
    colors = controller_colors(result.runs)
    controllers = []
    rows = []
    n = max((len(run.trials) for run in result.runs.values()), default=0)
    for name, run in result.runs.items():
        first, last = run.trials[0], run.trials[-1]
        controllers.append({
            "name": name, "color": colors[name], "trials": len(run.trials),
            "reference": _downsample(first.reference), "first": _downsample(first.states[:, :3]),
            "last": _downsample(last.states[:, :3]),
            "rmse3d": [round(t.rmse_3d(), 6) for t in run.trials],
            "early": [not t.status.ok for t in run.trials]})
        x, y, z = last.rmse()
        paper = PAPER_TABLE.get(name)
        cells = "".join(f"<td>{v:.4f}</td>" for v in (x, y, z))
        pcells = "".join(f"<td>{v:.2f}</td>" for v in paper) if paper else "<td>-</td>" * 3
        swatch = f'<span class="sw" style="background:{colors[name]}"></span>'
        rows.append(f"<tr><td>{swatch}{html.escape(name)}</td>{cells}"
                    f'<td title="{html.escape(str(last.status))}">{html.escape(_status(last))}'
                    f"</td>{pcells}</tr>")
    name = result.name
    data = json.dumps({"name": name, "desired": DESIRED_COLOR, "first": FIRST_TRIAL_COLOR,
                       "controllers": controllers})
    safe_data = data.replace("</", "<\\/")  # JSON inside <script> must not close it
    title = html.escape(f"quadilc: {name}")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<style>body{{font-family:sans-serif;margin:24px;max-width:980px}}
table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:4px 8px;text-align:right}}
td:first-child{{text-align:left}}canvas{{border:1px solid #ddd;cursor:grab}}
.sw{{display:inline-block;width:12px;height:12px;margin-right:6px;vertical-align:middle}}
.key span{{margin-right:18px}}</style></head>
<body data-rendered="no"><h1>{title}</h1>
<h2>RMSE at trial {n} (m)</h2>
<table><tr><th>controller</th><th>x</th><th>y</th><th>z</th><th>status</th>
<th>paper x</th><th>paper y</th><th>paper z</th></tr>{"".join(rows)}</table>
<p id="setting">{html.escape(setting(result.raw_config))}</p>
<h2>Peaks over all trials</h2>
<pre id="peaks">{html.escape(peaks_table(result.runs))}</pre>
<h2>Paths (drag to rotate, wheel to zoom)</h2>
<select id="controller"></select><div class="key" id="path-key"></div>
<canvas id="path3d" width="720" height="520"></canvas>
<h2>3-D RMSE per trial</h2>
<svg id="convergence" width="760" height="360" role="img"
 aria-label="3-D RMSE in metres per trial, log scale"></svg>
<script id="data" type="application/json">{safe_data}</script>
<script>{_SCRIPT}</script>
</body></html>
"""


def write_report(result: ReportResult, directory: str | Path) -> Path:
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
