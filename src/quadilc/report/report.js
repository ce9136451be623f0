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
