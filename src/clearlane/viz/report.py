"""A run's report folder: an HTML page with the timelines, the time per stage and the video."""

from __future__ import annotations

import html
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path, PureWindowsPath

from ..io.writers import write_text


def _link_or_copy(src: Path, dst: Path) -> Path:
    """``dst`` as a hard link to ``src`` (no second copy on disk), or a copy across file
    systems."""
    import os
    import shutil

    if dst.exists() and os.path.samefile(src, dst):
        return dst  # a report written into the video's own folder: it is there already
    dst.unlink(missing_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)
    return dst


def _thumbnails(out: Path, image_dir: Path, records: Sequence[dict]) -> list[tuple[str, str, dict]]:
    """Small JPEGs of an image run's pictures in ``out/images/`` (the report keeps them when
    it is moved on its own); returns (thumbnail, the full-size picture, record), both
    relative to ``out``."""
    import cv2

    thumbs = []
    (out / "images").mkdir(exist_ok=True)
    for r in records:
        name = str(r.get("name", r.get("frame")))
        src = image_dir / f"{name}_lanes.jpg"
        img = cv2.imread(str(src)) if src.is_file() else None
        if img is None:
            continue
        h, w = img.shape[:2]
        small = cv2.resize(img, (480, max(1, round(h * 480 / w))), interpolation=cv2.INTER_AREA)
        cv2.imwrite(str(out / "images" / f"{name}.jpg"), small, [cv2.IMWRITE_JPEG_QUALITY, 82])
        full = Path(os.path.relpath(src.resolve(), out.resolve())).as_posix()
        thumbs.append((f"images/{name}.jpg", full, r))
    return thumbs


_PANEL_SCRIPT = """<script>
// show one panel of the side-by-side video, or all of them (works offline: no assets)
function panel(k, n) {
  const v = document.getElementById("video"), box = document.getElementById("viewer");
  box.style.aspectRatio = k < 0 ? "" : (v.videoWidth / n) + " / " + v.videoHeight;
  v.style.width = k < 0 ? "100%" : (100 * n) + "%";
  v.style.maxWidth = k < 0 ? "100%" : "none";
  v.style.transform = k < 0 ? "" : "translateX(-" + (100 * k / n) + "%)";
}
</script>"""


def _timelines(out: Path, records: Sequence[dict], *, fps: float | None) -> str:
    """The timelines' HTML: the columns of :func:`clearlane.web.runs.timeline` inline, drawn
    in the browser by the viewer's own script, copied beside the page; with ``fps`` (a
    video in the report) a click seeks the video."""
    import shutil
    from importlib import resources

    from ..web.runs import timeline

    shutil.copyfile(
        str(resources.files("clearlane") / "web" / "static" / "timeline.js"), out / "timeline.js"
    )
    # inside <script>, "</script>" ends the element and "<!--" changes how the parser
    # looks for the end: JSON's \u escapes keep the same values without either
    data = json.dumps(timeline(list(records)), allow_nan=False)
    for ch, esc in (("<", "\\u003c"), (">", "\\u003e"), ("&", "\\u0026")):
        data = data.replace(ch, esc)
    seek = legend = ""
    if fps and math.isfinite(fps):
        seek = (
            'const v = document.getElementById("video");'
            f" if (v) v.currentTime = (f + 0.5) / {float(fps)!r};"
        )
        legend = "click to seek the video"
    return f"""<h2>Lanes over time</h2>
<div class="legend">{legend}
<span style="background: var(--lost)"></span>lanes lost
<span style="background: var(--coast)"></span>coasting (predicted)
<span style="background: rgba(47,111,208,.16)"></span>derained
<span style="background: var(--cut)" class="cut"></span>scene cut</div>
<div class="timelines" id="timelines"></div>
<script src="timeline.js"></script>
<script>
drawTimelines(document.getElementById("timelines"), {data}, (f) => {{ {seek} }});
document.body.dataset.ready = "1";
</script>"""


def write_report(folder: str | Path, summary: dict, records: Sequence[dict]) -> Path:
    """Write ``index.html`` and its assets into ``folder``: for a video (or a sequence) the
    timelines (drawn in the browser, as the viewer draws them: no plotting at run time) and
    where the time went, and the annotated video itself (a hard link, or a copy), so
    the folder can be moved or mailed on its own; for a folder of unrelated images a
    gallery and a table per image, not a time series.

    Args:
        summary: the run summary (frames, found rate, frames/s, stage_ms, outputs, panels).
        records: per-frame records (``frame``, ``name``, ``found``, the lane figures).

    Returns:
        The HTML page's path.
    """
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    outputs = summary.get("outputs", {})
    stills = "images" in outputs and not summary.get("tracking", True)
    for old in ("timeline.png", "stages.png"):  # an earlier version's plots
        (out / old).unlink(missing_ok=True)
    video = outputs.get("video")
    has_video = bool(video) and Path(video).is_file()
    timelines = ""
    if records and not stills:
        timelines = _timelines(out, records, fps=summary.get("fps_video") if has_video else None)
    else:
        (out / "timeline.js").unlink(missing_ok=True)  # an earlier report's
    if not has_video and (out / "annotated.mp4").is_file():
        # an earlier report's link to its video: it would hold that video's data on disk
        (out / "annotated.mp4").unlink()
    stages = summary.get("stage_ms", {})
    counts = summary.get("stage_frames", {})
    # a share of the found frames; an earlier run's summary has no count to show
    predicted = (
        summary["predicted_frames"] / max(summary.get("found") or 1, 1)
        if "predicted_frames" in summary
        else None
    )
    n_frames = max(summary.get("frames") or 1, 1)
    seen = summary.get("lines_seen_frames") or {}  # not in an earlier run's summary
    rows = [
        ("input", summary.get("input")),
        ("frames", summary.get("frames")),
        ("both lanes found", f"{100 * summary.get('found_rate', 0):.1f} %"),
        *(
            [("of them predicted (no paint seen)", f"{100 * predicted:.1f} %")]
            if predicted is not None
            else []
        ),
        *(
            [
                (
                    "of them with one line predicted",
                    f"{100 * summary['one_line_predicted_frames'] / summary['found']:.1f} %",
                )
            ]
            if summary.get("one_line_predicted_frames") and summary.get("found")
            else []
        ),
        (
            "lines beyond the lane (listed, measured)",
            ", ".join(
                f"{'left' if int(i) < 0 else 'right'} {abs(int(i)) - 1}: "
                f"{100 * n / n_frames:.0f} %"
                + (f" ({100 * seen.get(i, 0) / n_frames:.0f} %)" if seen else "")
                for i, n in (summary.get("lines_frames") or {}).items()
                if abs(int(i)) > 1
            )
            or "none",
        ),
        ("derain ran on", f"{summary.get('derain_ran_frames', 0)} frames"),
        ("derained lanes kept on", f"{summary.get('derained_frames', 0)} frames"),
        ("deraining", summary.get("derain") or "none"),
        ("camera / method", f"{summary.get('camera')} / {summary.get('method')}"),
        ("frames/s (end to end)", f"{summary.get('fps_wall', 0):.1f}"),
        (
            "detection and deraining (ms a frame, summed over threads)",
            f"{summary.get('work_ms_per_frame', 0):.1f}",
        ),
    ]
    if summary.get("warnings"):
        rows.append(("warnings", "; ".join(summary["warnings"])))
    links = []
    for key, value in outputs.items():
        p = Path(value)
        try:
            rel = p.resolve().relative_to(out.resolve().parent)
            href = "../" + ("" if rel == Path(".") else rel.as_posix())
        except ValueError:
            href = p.resolve().as_uri()
        links.append(f'<li><a href="{html.escape(href)}">{html.escape(key)}</a></li>')
    player = ""
    if has_video:
        local = _link_or_copy(Path(video), out / Path(video).name)
        panels = summary.get("panels") or ["lanes"]
        n = len(panels)
        buttons = ""
        if n > 1:
            buttons = (
                "".join(
                    f'<button onclick="panel({k}, {n})">{html.escape(p)}</button>'
                    for k, p in enumerate(panels)
                )
                + f'<button onclick="panel(-1, {n})">side by side</button>'
            )
            buttons = f'<p class="panels">{buttons}</p>'
        player = (
            f'{buttons}<div id="viewer" style="overflow:hidden;max-width:1280px">'
            f'<video id="video" src="{html.escape(local.name)}" controls preload="metadata" '
            f'style="width:100%;display:block"'
            + (f' onloadedmetadata="panel({panels.index("lanes")}, {n})"' if n > 1 else "")
            + "></video></div>"
            + (_PANEL_SCRIPT if n > 1 else "")
        )
    gallery = ""
    if stills:
        thumbs = _thumbnails(out, Path(outputs["images"]), records)
        cells = "".join(
            f'<figure><a href="{html.escape(full)}"><img src="{html.escape(t)}" alt=""></a>'
            f"<figcaption>{html.escape(str(r.get('name')))}: "
            f"{'lanes found' if r.get('found') else 'not found'}"
            + (
                f" ({'implausible: ' if r.get('found') else ''}{html.escape(r['status'])})"
                if r.get("status") and (not r.get("found") or r.get("plausible") is False)
                else ""
            )
            + (f", width {r['width_m']:.2f} m" if r.get("width_m") is not None else "")
            + (f", offset {r['offset_m']:.2f} m" if r.get("offset_m") is not None else "")
            + "</figcaption></figure>"
            for t, full, r in thumbs
        )
        gallery = f'<h2>Images</h2><div class="gallery">{cells}</div>'
    table = "\n".join(
        f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(str(v))}</td></tr>" for k, v in rows
    )
    # the bars are each stage's share of all stage time: ms per frame it ran on times those
    # frames (the rain score's 30 ms on one frame in 240 is a sliver, not the longest bar)
    n_frames = summary.get("frames") or 1
    ran = {k: counts.get(k, n_frames) for k in stages}
    total = {k: float(v) * ran[k] for k, v in stages.items()}
    whole = sum(total.values()) or 1.0
    stage_rows = "\n".join(
        f"<tr><td>{html.escape(k)}</td><td>{float(v):.2f}</td>"
        f"<td>{'' if ran[k] == n_frames else ran[k]}</td>"
        f"<td>{100 * total[k] / whole:.0f} %</td>"
        f'<td class="bar"><span style="width:{100 * total[k] / whole:.1f}%"></span></td></tr>'
        for k, v in stages.items()
    )
    raw = html.escape(json.dumps(summary, indent=2))
    # the clip's name, as the viewer's title shows it (the heading said "clearlane run")
    name = html.escape(PureWindowsPath(str(summary.get("input") or "")).name)  # / or \ apart
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{name or "clearlane"}: clearlane report</title>
<style>
body {{ font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1400px; padding: 0 1em;
  color: #222 }}
table {{ border-collapse: collapse; margin: 1em 0 }}
th, td {{ border-bottom: 1px solid #ddd; padding: 4px 12px; text-align: left }}
img, video {{ max-width: 100% }}
.gallery {{ display: grid; gap: 10px;
  grid-template-columns: repeat(auto-fill, minmax(240px, 1fr)) }}
.gallery figure {{ margin: 0; border: 1px solid #ddd }}
.gallery figcaption {{ padding: 4px 8px; font-size: 0.85em }}
:root {{ --lost: rgba(214, 69, 65, 0.28); --coast: rgba(232, 160, 40, 0.30);
  --cut: rgba(30, 34, 38, 0.75) }}
.timelines canvas {{ width: 100%; height: 74px; display: block; border: 1px solid #ddd;
  border-top: none }}
.timelines canvas:first-child {{ border-top: 1px solid #ddd }}
.legend {{ color: #67717b; font-size: 0.85em }}
.legend span {{ display: inline-block; width: 12px; height: 10px; margin: 0 4px 0 12px }}
.legend span.cut {{ width: 3px }}
.stages td.bar {{ width: 40%; min-width: 120px }}
.stages td.bar span {{ display: block; height: 10px; background: #3b7dd8 }}
</style></head><body>
<h1>{name or "clearlane run"}</h1>
<table>{table}</table>
{player}
{gallery}
{timelines}
<h2>Where the time goes</h2>
<table class="stages"><tr><th>stage</th><th>ms per frame it ran on</th><th>frames it ran on
(if not all)</th><th colspan="2">share of the stages' time</th></tr>{stage_rows}</table>
<h2>Files</h2><ul>{"".join(links)}</ul>
<details><summary>summary.json</summary><pre>{raw}</pre></details>
</body></html>
"""
    page_path = out / "index.html"
    write_text(page_path, page)
    return page_path
