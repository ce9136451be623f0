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

_SCRIPT = r"""
(function () {
  const data = JSON.parse(document.getElementById("data").textContent);
  const colors = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b",
                  "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"];
  // ---- 3-D paths on a canvas: orthographic projection, drag to rotate
  const canvas = document.getElementById("path3d");
  const ctx = canvas.getContext("2d");
  const select = document.getElementById("controller");
  let yaw = -0.6, pitch = 0.5, zoom = 1.0, drag = null;
  data.controllers.forEach((c, i) => {
    const o = document.createElement("option");
    o.value = i; o.textContent = c.name; select.appendChild(o);
  });
  function project(p, span) {
    const cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
    const x = cy * p[0] - sy * p[1], y = sy * p[0] + cy * p[1];
    const z = cp * p[2] - sp * y;
    const s = zoom * 0.42 * Math.min(canvas.width, canvas.height) / span;
    return [canvas.width / 2 + s * x, canvas.height / 2 - s * z];
  }
  function drawPaths() {
    const c = data.controllers[select.value];
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    const all = c.reference.concat(c.first, c.last);
    const mid = [0, 1, 2].map(k => all.reduce((a, p) => a + p[k], 0) / all.length);
    const span = Math.max(...all.map(p => Math.hypot(p[0] - mid[0], p[1] - mid[1], p[2] - mid[2])));
    const lines = [[c.reference, "#000", [5, 4]], [c.first, colors[1], []], [c.last, colors[0], []]];
    for (const [pts, color, dash] of lines) {
      ctx.beginPath(); ctx.strokeStyle = color; ctx.setLineDash(dash); ctx.lineWidth = 1.2;
      pts.forEach((p, i) => {
        const q = project([p[0] - mid[0], p[1] - mid[1], p[2] - mid[2]], span);
        if (i === 0) ctx.moveTo(q[0], q[1]); else ctx.lineTo(q[0], q[1]);
      });
      ctx.stroke();
    }
    ctx.setLineDash([]);
    ctx.fillStyle = "#000"; ctx.font = "12px sans-serif";
    ctx.fillText(c.name + ": desired (dashed), trial 1 (red), trial " + c.trials + " (blue)", 10, 16);
  }
  canvas.addEventListener("mousedown", e => { drag = [e.clientX, e.clientY]; });
  window.addEventListener("mouseup", () => { drag = null; });
  window.addEventListener("mousemove", e => {
    if (!drag) return;
    yaw += (e.clientX - drag[0]) * 0.01; pitch += (e.clientY - drag[1]) * 0.01;
    drag = [e.clientX, e.clientY]; drawPaths();
  });
  canvas.addEventListener("wheel", e => {
    e.preventDefault(); zoom *= e.deltaY < 0 ? 1.1 : 1 / 1.1; drawPaths();
  }, {passive: false});
  select.addEventListener("change", drawPaths);
  drawPaths();
  // ---- convergence chart (log scale) as SVG
  const svg = document.getElementById("convergence");
  const W = 640, H = 320, L = 60, B = 40;
  const vals = data.controllers.flatMap(c => c.rmse3d).filter(v => v > 0);
  const lo = Math.log10(Math.min(...vals)), hi = Math.log10(Math.max(...vals));
  const n = Math.max(...data.controllers.map(c => c.rmse3d.length));
  const X = i => L + (W - L - 20) * (n > 1 ? i / (n - 1) : 0.5);
  const Y = v => (H - B) - (H - B - 20) * (Math.log10(v) - lo) / Math.max(hi - lo, 1e-9);
  let out = `<line x1="${L}" y1="${H - B}" x2="${W - 10}" y2="${H - B}" stroke="#444"/>` +
            `<line x1="${L}" y1="10" x2="${L}" y2="${H - B}" stroke="#444"/>`;
  for (let e = Math.floor(lo); e <= Math.ceil(hi); e++) {
    const v = Math.pow(10, e);
    if (Math.log10(v) < lo - 1e-9 || Math.log10(v) > hi + 1e-9) continue;
    out += `<text x="${L - 6}" y="${Y(v) + 4}" font-size="11" text-anchor="end">1e${e}</text>`;
  }
  for (let i = 0; i < n; i++) {
    out += `<text x="${X(i)}" y="${H - B + 16}" font-size="11" text-anchor="middle">${i + 1}</text>`;
  }
  out += `<text x="${W / 2}" y="${H - 6}" font-size="12" text-anchor="middle">iteration</text>`;
  data.controllers.forEach((c, k) => {
    const pts = c.rmse3d.map((v, i) => `${X(i)},${Y(Math.max(v, 1e-12))}`).join(" ");
    out += `<polyline fill="none" stroke="${colors[k % 10]}" stroke-width="2" points="${pts}"/>`;
    out += `<text x="${W - 130}" y="${20 + 14 * k}" font-size="11" fill="${colors[k % 10]}">${c.name}</text>`;
  });
  svg.innerHTML = out;
  document.body.dataset.rendered = "yes";
})();
"""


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
