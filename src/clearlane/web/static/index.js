"use strict";
// The index: every run under the served folder, and the upload form.

const pct = (v) => (v == null ? "-" : (100 * v).toFixed(1) + " %");
const esc = (s) => String(s ?? "").replace(/[&<>"']/g, (c) =>
  ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);

function card(run) {
  const h = run.headline || {};
  const img = run.thumbnail
    ? `<img src="${esc(run.thumbnail)}" alt="" loading="lazy">`
    : `<div class="noimg"></div>`;
  const figures = run.kind === "batch"
    ? `${h.clips} clips, ${h.failed} failed, ${h.frames} frames, lanes ${pct(h.found_rate)}`
    : `${h.frames ?? "-"} frames, lanes ${pct(h.found_rate)}` +
      (h.fps ? `, ${h.fps.toFixed(0)} frames/s` : "") +
      (h.derain_ran_frames ? `, derained ${h.derain_ran_frames}` : "") +
      (h.warnings ? `, ${h.warnings} warning${h.warnings > 1 ? "s" : ""}` : "");
  return `<a class="card" href="/runs/${esc(run.id)}" data-id="${esc(run.id)}">${img}
    <div class="body"><div class="title">${esc(run.id === "~" ? "(served folder)" : run.id.replaceAll("~", "/"))}</div>
    <div><span class="badge ${esc(run.status)}">${esc(run.status)}</span>
    <span class="badge">${esc(run.kind)}</span> ${esc(h.input || "")}</div>
    <div class="muted">${esc(figures)}</div></div></a>`;
}

async function load() {
  const r = await fetch("/api/runs");
  const d = await r.json();
  document.getElementById("root").textContent = d.root;
  const el = document.getElementById("runs");
  el.innerHTML = d.runs.length ? d.runs.map(card).join("")
    : `<p class="muted">No runs here yet: run <code>clearlane run VIDEO -o ${esc(d.root)}/NAME</code>
       or upload a clip above.</p>`;
}

document.getElementById("upload").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const status = document.getElementById("upload-status");
  status.textContent = "uploading...";
  const r = await fetch("/api/runs", { method: "POST", body: new FormData(ev.target) });
  const d = await r.json();
  if (!r.ok) {
    status.innerHTML = `<span class="error">${esc(d.detail)}</span>`;
    return;
  }
  location.href = d.url;
});

load();
