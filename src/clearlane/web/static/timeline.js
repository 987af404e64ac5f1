"use strict";
// Timelines of a run's per-frame figures, one canvas each, over the columns of
// clearlane.web.runs.timeline: drawn by the viewer (run.js) and by the static report
// (report/index.html), which copies this file beside itself so that it opens from disk.
// Lost stretches are shaded red, coasting ones orange, derained frames ticked at the foot.

const SERIES = [
  { key: "offset_m", label: "offset from lane centre (m)" },
  { key: "curvature_m", label: "curve radius (m, log)", log: true },
  { key: "width_m", label: "lane width (m)" },
  { key: "confidence", label: "confidence", range: [0, 1] },
  { key: "rain_score", label: "rain score", range: [0, 1], dots: true },
];

// One canvas per series that has a value anywhere; a click calls onSeek(frame).
// Returns what drawSeries returns, per canvas (the viewer draws its cursor over them).
function drawTimelines(wrap, tl, onSeek) {
  const series = SERIES.filter((s) => tl[s.key] && tl[s.key].some((v) => v != null));
  wrap.innerHTML = series.map((s) => `<canvas data-key="${s.key}" title="${s.label}"></canvas>`).join("");
  const plots = [...wrap.querySelectorAll("canvas")].map((c, i) => drawSeries(c, series[i], tl));
  if (onSeek) {
    wrap.addEventListener("click", (ev) => {
      const c = ev.target.closest("canvas");
      if (!c) return;
      const r = c.getBoundingClientRect();
      const rel = (ev.clientX - r.left) / r.width;
      onSeek(Math.min(Math.max(0, tl.frames - 1), Math.max(0, Math.floor(rel * tl.frames))));
    });
  }
  return plots;
}

function drawSeries(canvas, spec, tl) {
  const dpr = window.devicePixelRatio || 1;
  const W = canvas.clientWidth || 900, H = canvas.clientHeight || 74;
  canvas.width = W * dpr; canvas.height = H * dpr;
  const ctx = canvas.getContext("2d");
  ctx.scale(dpr, dpr);
  // frame f owns the slot [f, f + 1) of tl.frames slots; its point sits at the middle, so
  // a stretch lost on the last frame alone is shaded inside the canvas, under its points
  const n = Math.max(1, tl.frames);
  const left = (f) => (f / n) * W;
  const x = (f) => left(f + 0.5);
  const shade = (ranges, colour) => {
    ctx.fillStyle = colour;
    for (const [a, b] of ranges) ctx.fillRect(left(a), 0, Math.max(1, left(b + 1) - left(a)), H);
  };
  shade(tl.lost, getComputedStyle(document.body).getPropertyValue("--lost"));
  shade(tl.coasting, getComputedStyle(document.body).getPropertyValue("--coast"));
  ctx.fillStyle = "rgba(47,111,208,.16)";
  tl.frame.forEach((f, i) => { if (tl.derained[i]) ctx.fillRect(x(f) - 1, H - 5, 2, 5); });
  const raw = tl[spec.key].map((v) => (v == null ? null : spec.log ? Math.log10(Math.max(1, Math.abs(v))) : v));
  const vals = raw.filter((v) => v != null);
  let [lo, hi] = spec.range || [Math.min(...vals), Math.max(...vals)];
  if (!(hi > lo)) { lo -= 0.5; hi += 0.5; }
  const y = (v) => H - 6 - ((v - lo) / (hi - lo)) * (H - 16);
  ctx.strokeStyle = "#2f6fd0"; ctx.fillStyle = "#2f6fd0"; ctx.lineWidth = 1.2;
  ctx.beginPath();
  let pen = false;
  raw.forEach((v, i) => {
    if (v == null) { pen = false; return; }
    const px = x(tl.frame[i]), py = y(v);
    if (spec.dots) { ctx.fillRect(px - 1.5, py - 1.5, 3, 3); return; }
    if (pen) ctx.lineTo(px, py); else ctx.moveTo(px, py);
    pen = true;
  });
  ctx.stroke();
  ctx.fillStyle = "#67717b"; ctx.font = "11px system-ui, sans-serif";
  const fmt = (v) => (spec.log ? Math.round(10 ** v) : +v.toFixed(2));
  ctx.fillText(`${spec.label}   ${fmt(lo)} .. ${fmt(hi)}`, 6, 12);
  const base = ctx.getImageData(0, 0, canvas.width, canvas.height);
  return { canvas, ctx, base, x, W, H, dpr };
}
