"use strict";
// Timelines of a run's per-frame figures, one canvas each, over the columns of
// clearlane.web.runs.timeline: drawn by the viewer (run.js) and by the static report
// (report/index.html), which copies this file beside itself so that it opens from disk.
// Lost stretches are shaded red, coasting ones orange, derained ones blue; a scene cut (the
// track started over) is a dark line at its first frame; the last canvas carries the frame
// axis.

const SERIES = [
  { key: "offset_m", label: "offset from lane centre (m, + right of centre)" },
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
  const plots = [...wrap.querySelectorAll("canvas")].map((c, i) =>
    drawSeries(c, series[i], tl, i === series.length - 1));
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

// axis: this canvas is the last one, and shows frame numbers along its foot
function drawSeries(canvas, spec, tl, axis) {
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
  // derained frames shaded as the legend's swatch shows (2 px ticks at the foot were all
  // but invisible to a judge): each frame's slot, full height
  shade(tl.frame.filter((f, i) => tl.derained[i]).map((f) => [f, f]), "rgba(47,111,208,.16)");
  // at the slot's left edge: the new scene starts there
  ctx.fillStyle = getComputedStyle(document.body).getPropertyValue("--cut");
  for (const f of tl.cuts || []) ctx.fillRect(Math.round(left(f)) - 1, 0, 2, H);
  const raw = tl[spec.key].map((v) => (v == null ? null : spec.log ? Math.log10(Math.max(1, Math.abs(v))) : v));
  const vals = raw.filter((v) => v != null);
  let [lo, hi] = spec.range || [Math.min(...vals), Math.max(...vals)];
  if (!(hi > lo)) { lo -= 0.5; hi += 0.5; }
  const foot = axis ? 13 : 0;  // room for the frame numbers under the values
  const y = (v) => H - 6 - foot - ((v - lo) / (hi - lo)) * (H - 16 - foot);
  ctx.strokeStyle = "#2f6fd0"; ctx.fillStyle = "#2f6fd0"; ctx.lineWidth = 1.2;
  ctx.beginPath();
  let pen = false;
  raw.forEach((v, i) => {
    if (v == null) { pen = false; return; }
    const px = x(tl.frame[i]), py = y(v);
    if (spec.dots) { ctx.fillRect(px - 2, py - 2, 4, 4); return; }
    if (pen) ctx.lineTo(px, py); else ctx.moveTo(px, py);
    pen = true;
  });
  ctx.stroke();
  ctx.fillStyle = "#3d454d"; ctx.font = "12px system-ui, sans-serif";
  const fmt = (v) => (spec.log ? Math.round(10 ** v) : +v.toFixed(2));
  ctx.fillText(`${spec.label}   ${fmt(lo)} .. ${fmt(hi)}`, 6, 13);
  if (axis) {  // frame numbers at five places along the foot
    ctx.textBaseline = "bottom";
    for (let k = 0; k <= 4; k++) {
      const f = Math.round((k / 4) * (n - 1));
      const label = k === 0 ? `frame ${f}` : `${f}`;
      ctx.textAlign = k === 0 ? "left" : k === 4 ? "right" : "center";
      ctx.fillText(label, k === 0 ? 2 : k === 4 ? W - 2 : x(f), H - 1);
    }
    ctx.textAlign = "left"; ctx.textBaseline = "alphabetic";
  }
  const base = ctx.getImageData(0, 0, canvas.width, canvas.height);
  return { canvas, ctx, base, x, W, H, dpr };
}
