"use strict";
// One run: the video with a panel choice, timelines synced to it (click seeks), the lost
// and coasting stretches, and the current frame's record. A gallery for image folders,
// the clip table for a batch, live progress for an upload still running.

const $ = (id) => document.getElementById(id);
const esc = (s) => String(s ?? "").replace(/[&<>"']/g, (c) =>
  ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
const pct = (v) => (v == null ? "-" : (100 * v).toFixed(1) + " %");
const runId = location.pathname.replace(/^\/runs\//, "");
const api = (p = "") => `/api/runs/${runId}${p}`;

const state = { fps: 25, frames: 0, frame: -1, tl: null, plots: [], fetchTimer: null };

function figure(label, value) {
  return `<div><span class="muted">${esc(label)}</span><b>${esc(value)}</b></div>`;
}

async function main() {
  const d = await (await fetch(api())).json();
  if (d.detail) { $("title").textContent = d.detail; return; }
  $("crumb").textContent = decodeURIComponent(runId).replaceAll("~", "/");
  if (d.status !== "done") { pending(d); return; }
  show(d);
}

function pending(d) {
  $("title").textContent = d.upload ? `${d.upload}` : runId;
  $("pending").hidden = false;
  const update = (m) => {
    $("status").textContent = m.status;
    $("status").className = "badge " + m.status;
    const p = m.progress || {};
    $("progress-text").textContent = p.total ? `${p.frames} of ${p.total} frames`
      : `${p.frames || 0} frames`;
    $("bar").style.width = p.total ? `${(100 * p.frames) / p.total}%` : "0";
    if (m.error) $("error").textContent = m.error;
  };
  update(d);
  if (d.status === "failed") return;
  const es = new EventSource(api("/events"));
  es.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    update(m);
    if (m.status === "done" || m.status === "failed") {
      es.close();
      if (m.status === "done") location.reload();
    }
  };
}

function show(d) {
  const s = d.summary;
  $("content").hidden = false;
  if (d.kind === "batch") return showBatch(d);
  $("title").textContent = d.upload || (s.input || runId).split("/").pop();
  document.title = `clearlane: ${$("title").textContent}`;
  $("figures").innerHTML = [
    figure("frames", s.frames),
    figure("both lanes found", pct(s.found_rate)),
    figure("frames/s end to end", (s.fps_wall || 0).toFixed(1)),
    figure("deraining", s.derain || "none"),
    figure("derain ran on", `${s.derain_ran_frames || 0} frames`),
    figure("derained lanes kept on", `${s.derained_frames || 0} frames`),  // as the report
    figure("camera", s.camera),
    figure("median lane width", s.median_width_m ? s.median_width_m.toFixed(2) + " m" : "-"),
  ].join("") + (s.warnings || []).map((w) => `<div class="error">warning: ${esc(w)}</div>`).join("");
  if (d.report) { $("report-link").href = d.report; $("report-link").hidden = false; }
  state.fps = d.fps || 25;
  if (d.kind === "images") return showGallery();
  if (d.kind === "video") setupVideo(d);
  loadTimelines(d.kind === "video");
}

function showBatch(d) {
  const s = d.summary;
  $("title").textContent = `batch: ${s.clips} clips`;
  $("figures").innerHTML = [figure("clips", s.clips), figure("failed", s.failed),
    figure("frames", s.frames), figure("both lanes found", pct(s.found_rate))].join("");
  $("batch-block").hidden = false;
  if (d.fleet_report) $("fleet-link").href = d.fleet_report;
  $("clips").innerHTML = "<tr><th>clip</th><th>status</th><th>frames</th><th>lanes</th>" +
    "<th>frames/s</th><th>error</th></tr>" + d.clips.map((c) =>
      `<tr><td>${c.status === "failed" ? esc(c.clip) : `<a href="/runs/${esc(c.id)}">${esc(c.clip)}</a>`}</td>
       <td>${esc(c.status)}</td><td>${c.frames ?? ""}</td><td>${pct(c.found_rate)}</td>
       <td>${c.fps ? c.fps.toFixed(1) : ""}</td><td class="error">${esc(c.error || "")}</td></tr>`).join("");
  document.body.dataset.ready = "1";
}

async function showGallery() {
  $("gallery-block").hidden = false;
  const d = await (await fetch(api("/images"))).json();
  $("gallery").innerHTML = d.images.map((im) => {
    const r = im.record;
    const cap = `${esc(im.name)}: ${r.found ? "lanes found" : "not found"}` +
      (r.width_m != null ? `, width ${r.width_m.toFixed(2)} m` : "") +
      (r.offset_m != null ? `, offset ${r.offset_m.toFixed(2)} m` : "");
    return `<figure data-index="${im.index}"><img src="${esc(im.url)}" alt="${esc(im.name)}"
      loading="lazy"><figcaption>${cap}</figcaption></figure>`;
  }).join("");
  $("gallery").addEventListener("click", (ev) => {
    const fig = ev.target.closest("figure");
    if (!fig) return;
    document.querySelectorAll(".gallery figure.sel").forEach((f) => f.classList.remove("sel"));
    fig.classList.add("sel");
    const im = d.images[+fig.dataset.index];
    $("frame-title").textContent = `Image ${im.name}`;
    $("frame").textContent = JSON.stringify(im.record, null, 1);
  });
  document.body.dataset.ready = "1";
}

function setupVideo(d) {
  $("video-block").hidden = false;
  const video = $("video");
  const viewer = $("viewer");
  video.src = d.video;
  const panels = d.panels || ["lanes"];
  const choices = panels.length > 1 ? [...panels, "side by side"] : [];
  let current = panels.length > 1 ? panels.indexOf("lanes") : -1;
  const apply = () => {
    const crop = current >= 0 && panels.length > 1;
    viewer.classList.toggle("crop", crop);
    if (crop && video.videoWidth) {
      viewer.style.aspectRatio = `${video.videoWidth / panels.length} / ${video.videoHeight}`;
    } else {
      viewer.style.aspectRatio = "";
    }
    video.style.transform = crop ? `translateX(-${(100 * current) / panels.length}%)` : "";
    document.querySelectorAll("#panels button").forEach((b, i) =>
      b.classList.toggle("on", i === current || (current < 0 && i === choices.length - 1)));
  };
  $("panels").innerHTML = choices.map((c) => `<button type="button">${esc(c)}</button>`).join("");
  document.querySelectorAll("#panels button").forEach((b, i) => b.addEventListener("click", () => {
    current = i === choices.length - 1 ? -1 : i;
    apply();
  }));
  video.addEventListener("loadedmetadata", apply);
  apply();
  const tick = () => setFrame(Math.min(state.frames - 1, Math.floor(video.currentTime * state.fps)));
  video.addEventListener("timeupdate", tick);
  video.addEventListener("seeked", tick);
  const loop = () => { if (!video.paused) { tick(); requestAnimationFrame(loop); } };
  video.addEventListener("play", () => requestAnimationFrame(loop));
}

async function loadTimelines(hasVideo) {
  const width = Math.max(400, Math.min(3000, $("timelines").clientWidth || 900));
  const tl = await (await fetch(api(`/timeline?points=${width}`))).json();
  state.tl = tl;
  state.frames = tl.frames;
  const wrap = $("timelines");
  if (!hasVideo) $("video-block").hidden = false, $("viewer").hidden = true;
  state.plots = drawTimelines(wrap, tl, seek);
  const stretches = [...tl.lost.map((s) => [...s, "lost"]), ...tl.coasting.map((s) => [...s, "coasting"])]
    .sort((a, b) => a[0] - b[0]);
  $("lost-block").hidden = false;
  $("lost-count").textContent = stretches.length;
  $("lost").innerHTML = stretches.length ? stretches.slice(0, 500).map(([a, b, k]) =>
    `<li><a data-frame="${a}">frames ${a}${b > a ? "-" + b : ""}</a> ${k}
     <span class="muted">(${((b - a + 1) / state.fps).toFixed(1)} s)</span></li>`).join("")
    : `<li class="muted">none: lanes held in every frame</li>`;
  $("lost").addEventListener("click", (ev) => {
    const a = ev.target.closest("a[data-frame]");
    if (a) seek(+a.dataset.frame);
  });
  setFrame(0);
  document.body.dataset.ready = "1";
}

function seek(frame) {
  const video = $("video");
  if (!$("video-block").hidden && !$("viewer").hidden && video.src) {
    video.currentTime = (frame + 0.5) / state.fps;
  }
  setFrame(frame);
}

function setFrame(frame) {
  if (!(frame >= 0) || frame === state.frame) return;
  state.frame = frame;
  window.clearlaneFrame = frame;
  for (const p of state.plots) {
    p.ctx.putImageData(p.base, 0, 0);
    p.ctx.fillStyle = "#d64541";
    p.ctx.fillRect(p.x(frame) - 0.75, 0, 1.5, p.H);
  }
  $("clock").textContent = `frame ${frame} of ${state.frames}  ·  ${(frame / state.fps).toFixed(2)} s`;
  // at most a few record fetches a second while the video plays, and the last one always
  if (state.fetchTimer) { state.fetchPending = true; return; }
  fetchRecord(frame);
}

function fetchRecord(frame) {
  state.fetchTimer = setTimeout(() => {
    state.fetchTimer = null;
    if (state.fetchPending) { state.fetchPending = false; fetchRecord(state.frame); }
  }, 200);
  fetch(api(`/frames/${frame}`)).then((r) => (r.ok ? r.json() : null)).then((rec) => {
    if (!rec || state.frame !== frame) return;
    $("frame-title").textContent = `Frame ${frame}`;
    $("frame").textContent = compact(rec);
  });
}

// one line per field; arrays and objects kept on their line (polylines run long)
function compact(rec) {
  const lines = Object.entries(rec).map(([k, v]) => {
    let text = JSON.stringify(v);
    if (text.length > 160) text = text.slice(0, 157) + "...";
    return `  "${k}": ${text}`;
  });
  return "{\n" + lines.join(",\n") + "\n}";
}

main();
