(function () {
  // Colours come from the page's data (quadilc.report.palette), the same as in the PNGs.
  const data = JSON.parse(document.getElementById("data").textContent);
  const esc = s => String(s).replace(/[&<>"]/g, c => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;"})[c]);
  const fmt = v => Math.abs(v) >= 100 || v === 0 ? v.toFixed(0) : v.toPrecision(2);
  // ---- 3-D paths on a canvas: orthographic projection, drag to rotate, wheel to zoom
  const canvas = document.getElementById("path3d");
  const ctx = canvas.getContext("2d");
  const select = document.getElementById("controller");
  const key = document.getElementById("path-key");
  let yaw = -0.6, pitch = 0.5, zoom = 1.0, drag = null;
  data.controllers.forEach((c, i) => {
    const o = document.createElement("option");
    o.value = i; o.textContent = c.name; select.appendChild(o);
  });
  function project(p, mid, span) {
    const q = [p[0] - mid[0], p[1] - mid[1], p[2] - mid[2]];
    const cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
    const x = cy * q[0] - sy * q[1], y = sy * q[0] + cy * q[1];
    const z = cp * q[2] - sp * y;
    const s = zoom * 0.42 * Math.min(canvas.width, canvas.height) / span;
    return [canvas.width / 2 + s * x, canvas.height / 2 - s * z];
  }
  function line(a, b, mid, span) {
    const p = project(a, mid, span), q = project(b, mid, span);
    ctx.beginPath(); ctx.moveTo(p[0], p[1]); ctx.lineTo(q[0], q[1]); ctx.stroke();
  }
  function drawPaths() {
    const c = data.controllers[select.value];
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    const all = c.reference.concat(c.first, c.last);
    const lo = [0, 1, 2].map(k => Math.min(...all.map(p => p[k])));
    const hi = [0, 1, 2].map(k => Math.max(...all.map(p => p[k])));
    const mid = [0, 1, 2].map(k => (lo[k] + hi[k]) / 2);
    const span = Math.max(1e-6, ...all.map(p => Math.hypot(p[0] - mid[0], p[1] - mid[1], p[2] - mid[2])));
    // axes along three edges of the bounding box, labelled with their ranges in metres
    ctx.strokeStyle = "#888"; ctx.setLineDash([]); ctx.lineWidth = 1;
    ctx.fillStyle = "#444"; ctx.font = "12px sans-serif";
    "xyz".split("").forEach((name, k) => {
      const end = lo.slice(); end[k] = hi[k];
      line(lo, end, mid, span);
      const q = project(end, mid, span);
      ctx.fillText(`${name} (m): ${fmt(lo[k])} to ${fmt(hi[k])}`, q[0] + 4, q[1] - 4);
    });
    const lines = [[c.reference, data.desired, [5, 4], 1.2]];
    if (c.trials > 1) lines.push([c.first, data.first, [], 1.2]);
    lines.push([c.last, c.color, [], 2.0]);
    for (const [pts, color, dash, width] of lines) {
      ctx.beginPath(); ctx.strokeStyle = color; ctx.setLineDash(dash); ctx.lineWidth = width;
      pts.forEach((p, i) => {
        const q = project(p, mid, span);
        if (i === 0) ctx.moveTo(q[0], q[1]); else ctx.lineTo(q[0], q[1]);
      });
      ctx.stroke();
    }
    ctx.setLineDash([]);
    const sw = (color, dashed) => `<span><svg width="28" height="10"><line x1="0" y1="5" x2="28" y2="5" ` +
      `stroke="${color}" stroke-width="2"${dashed ? ' stroke-dasharray="5,4"' : ""}/></svg> `;
    key.innerHTML = sw(data.desired, true) + "desired</span>" +
      (c.trials > 1 ? sw(data.first, false) + "trial 1</span>" : "") +
      sw(c.color, false) + `trial ${c.trials} (${esc(c.name)})</span>`;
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
  if (data.controllers.length) drawPaths();
  // ---- convergence chart: 3-D RMSE (m) per trial on a log scale, as SVG
  const svg = document.getElementById("convergence");
  const W = +svg.getAttribute("width"), H = +svg.getAttribute("height");
  const L = 78, R = 190, T = 14, B = 48;  // plot margins; the legend sits in the right one
  const vals = data.controllers.flatMap(c => c.rmse3d).filter(v => v > 0);
  const lo = Math.floor(Math.log10(Math.min(...vals)));
  const hi = Math.max(Math.ceil(Math.log10(Math.max(...vals))), lo + 1);
  const n = Math.max(...data.controllers.map(c => c.rmse3d.length));
  const X = i => L + (W - L - R) * (n > 1 ? i / (n - 1) : 0.5);
  const Y = v => (H - B) - (H - B - T) * (Math.log10(v) - lo) / (hi - lo);
  let out = `<line x1="${L}" y1="${H - B}" x2="${W - R}" y2="${H - B}" stroke="#444"/>` +
            `<line x1="${L}" y1="${T}" x2="${L}" y2="${H - B}" stroke="#444"/>`;
  // gridlines at 1, 2, 5 x 10^e; labels at the decades, and at 2 and 5 when few decades show
  const tick = (v, e) => e >= -3 ? v.toFixed(Math.max(0, -e)) : v.toExponential(0);
  for (let e = lo; e <= hi; e++) {
    for (const m of [1, 2, 5]) {
      const v = m * Math.pow(10, e);
      if (Math.log10(v) > hi + 1e-9) continue;
      out += `<line x1="${L}" y1="${Y(v)}" x2="${W - R}" y2="${Y(v)}" stroke="${m === 1 ? "#ccc" : "#eee"}"/>`;
      if (m === 1 || hi - lo <= 2) {
        out += `<text x="${L - 6}" y="${Y(v) + 4}" font-size="12" text-anchor="end">${tick(v, e)}</text>`;
      }
    }
  }
  for (let i = 0; i < n; i++) {
    out += `<text x="${X(i)}" y="${H - B + 18}" font-size="12" text-anchor="middle">${i + 1}</text>`;
  }
  out += `<text x="${(L + W - R) / 2}" y="${H - 10}" font-size="13" text-anchor="middle">trial</text>`;
  out += `<text transform="translate(18 ${(T + H - B) / 2}) rotate(-90)" font-size="13" ` +
         `text-anchor="middle">3-D RMSE (m)</text>`;
  let early = false;
  data.controllers.forEach((c, k) => {
    const pts = c.rmse3d.map((v, i) => `${X(i)},${Y(Math.max(v, 1e-12))}`).join(" ");
    out += `<polyline fill="none" stroke="${c.color}" stroke-width="2" points="${pts}"/>`;
    c.rmse3d.forEach((v, i) => {
      const x = X(i), y = Y(Math.max(v, 1e-12));
      if (c.early[i]) {
        early = true;
        out += `<path d="M${x - 5},${y - 5}L${x + 5},${y + 5}M${x - 5},${y + 5}L${x + 5},${y - 5}" stroke="${c.color}" stroke-width="2"/>`;
      } else {
        out += `<circle cx="${x}" cy="${y}" r="3" fill="${c.color}"/>`;
      }
    });
    const ly = T + 8 + 18 * k;
    out += `<line x1="${W - R + 14}" y1="${ly - 4}" x2="${W - R + 36}" y2="${ly - 4}" stroke="${c.color}" stroke-width="3"/>`;
    out += `<text x="${W - R + 42}" y="${ly}" font-size="12">${esc(c.name)}</text>`;
  });
  if (early) {
    const ly = T + 8 + 18 * data.controllers.length;
    out += `<text x="${W - R + 14}" y="${ly}" font-size="12">× trial ended early</text>`;
  }
  svg.innerHTML = out;
  document.body.dataset.rendered = "yes";
})();
