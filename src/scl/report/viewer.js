// scl report: a small 3-D viewer for point clouds and wireframes on a 2-D canvas.
// Written for this project; no dependencies, nothing fetched. Data: {points: [[x,y,z] mm],
// colors: [[r,g,b]], blocks: [{label, colour: [r,g,b], segments: [[x1,y1,z1,x2,y2,z2] mm]}]}.
// Drag to turn, wheel to zoom, double-click to reset. World frame: z up.
"use strict";

function sclViewer(canvas, data) {
  const ctx = canvas.getContext("2d");
  const pts = data.points;
  const centre = [0, 0, 0];
  for (const p of pts) { centre[0] += p[0]; centre[1] += p[1]; centre[2] += p[2]; }
  if (pts.length) { for (let i = 0; i < 3; i++) centre[i] /= pts.length; }
  let radius = 1;
  for (const p of pts) {
    radius = Math.max(radius, Math.hypot(p[0] - centre[0], p[1] - centre[1], p[2] - centre[2]));
  }
  const initial = { yaw: -0.6, pitch: 0.55, zoom: 1.0 };
  const view = Object.assign({}, initial);

  function project(x, y, z) {
    // turn about z (yaw), then tilt (pitch); camera looks along +y of the turned frame
    const cx = x - centre[0], cy = y - centre[1], cz = z - centre[2];
    const cyw = Math.cos(view.yaw), syw = Math.sin(view.yaw);
    const x1 = cyw * cx - syw * cy, y1 = syw * cx + cyw * cy;
    const cp = Math.cos(view.pitch), sp = Math.sin(view.pitch);
    const depth = cp * y1 + sp * cz, up = -sp * y1 + cp * cz;
    const d = 3 * radius;
    const f = view.zoom * Math.min(canvas.width, canvas.height) * 1.2 / (d + depth) * (d / radius) / 2;
    return [canvas.width / 2 + f * x1, canvas.height / 2 - f * up, depth];
  }

  function draw() {
    ctx.fillStyle = "#fafafa";
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    const projected = pts.map((p, i) => [project(p[0], p[1], p[2]), i]);
    projected.sort((a, b) => b[0][2] - a[0][2]); // far first
    for (const [q, i] of projected) {
      const c = data.colors[i];
      ctx.fillStyle = `rgb(${c[0]},${c[1]},${c[2]})`;
      ctx.fillRect(q[0] - 1, q[1] - 1, 2.2, 2.2);
    }
    ctx.lineWidth = 1.3;
    for (const block of data.blocks) {
      const c = block.colour;
      ctx.strokeStyle = `rgb(${Math.round(c[0] * 0.6)},${Math.round(c[1] * 0.6)},${Math.round(c[2] * 0.6)})`;
      ctx.beginPath();
      let labelAt = null;
      for (const s of block.segments) {
        const a = project(s[0], s[1], s[2]), b = project(s[3], s[4], s[5]);
        ctx.moveTo(a[0], a[1]);
        ctx.lineTo(b[0], b[1]);
        if (labelAt === null || a[1] < labelAt[1]) labelAt = a;
      }
      ctx.stroke();
      if (labelAt !== null) {
        ctx.fillStyle = "#111";
        ctx.font = "11px sans-serif";
        ctx.fillText(block.label, labelAt[0] + 3, labelAt[1] - 3);
      }
    }
    canvas.dataset.drawn = String(projected.length + data.blocks.length);
  }

  let dragging = null;
  canvas.addEventListener("mousedown", (e) => { dragging = [e.clientX, e.clientY]; });
  window.addEventListener("mouseup", () => { dragging = null; });
  window.addEventListener("mousemove", (e) => {
    if (dragging === null) return;
    view.yaw += (e.clientX - dragging[0]) * 0.01;
    view.pitch = Math.max(-1.5, Math.min(1.5, view.pitch + (e.clientY - dragging[1]) * 0.01));
    dragging = [e.clientX, e.clientY];
    draw();
  });
  canvas.addEventListener("wheel", (e) => {
    e.preventDefault();
    view.zoom = Math.max(0.2, Math.min(8, view.zoom * Math.exp(-e.deltaY * 0.001)));
    draw();
  }, { passive: false });
  canvas.addEventListener("dblclick", () => { Object.assign(view, initial); draw(); });
  draw();
}

// The page checks itself once everything has loaded: images decoded, every 3-D view drawn,
// no script error. The result is written into #selfcheck (read by the browser test).
const sclErrors = [];
window.addEventListener("error", (e) => { sclErrors.push(String(e.message)); });
const sclConsoleError = console.error;
console.error = function (...args) { sclErrors.push(args.join(" ")); sclConsoleError.apply(console, args); };

function sclSelfCheck() {
  const images = Array.from(document.images);
  const broken = images.filter((im) => !(im.complete && im.naturalWidth > 0)).map((im) => im.getAttribute("src"));
  const canvases = Array.from(document.querySelectorAll("canvas.scl-view"));
  const undrawn = canvases.filter((c) => !(Number(c.dataset.drawn) > 0)).map((c) => c.id);
  const result = { images: images.length, broken, views: canvases.length, undrawn, errors: sclErrors };
  document.getElementById("selfcheck").textContent = JSON.stringify(result);
}
