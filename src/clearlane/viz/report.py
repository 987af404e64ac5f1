"""A run's report folder: plots over time, time per stage, and an HTML page that links them."""

from __future__ import annotations

import html
import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..io.writers import write_text
from .plots import bar_plot


def timeline_plot(path: str | Path, records: Sequence[dict]) -> Path:
    """Curvature radius, offset, confidence and rain score against the frame index
    (four stacked panels sharing the x axis); frames without lanes leave gaps."""
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def series(key: str) -> np.ndarray:
        return np.array([np.nan if r.get(key) is None else r[key] for r in records], float)

    frames = np.array([r["frame"] for r in records])
    rows = [
        ("curvature_m", "curve radius (m)", True),
        ("offset_m", "offset from centre (m)", False),
        ("confidence", "confidence", False),
    ]
    if any(r.get("rain_score") is not None for r in records):
        rows.append(("rain_score", "rain score", False))
    fig, axes = plt.subplots(len(rows), 1, figsize=(9, 1.9 * len(rows) + 0.6), dpi=110, sharex=True)
    for ax, (key, label, log) in zip(axes, rows):
        y = series(key)
        style = "o" if key == "rain_score" else "-"
        ax.plot(frames, y, style, ms=3, lw=1.2, color="#3b7dd8")
        if key == "confidence":
            derained = np.array([bool(r.get("derained")) for r in records])
            if derained.any():
                ax.fill_between(
                    frames, 0, 1, where=derained, color="#d8a03b", alpha=0.2, label="derained"
                )
                ax.legend(loc="lower right", fontsize=8)
            ax.set_ylim(0, 1.05)
        if key == "rain_score":
            ax.set_ylim(-0.05, 1.05)
        if log and np.isfinite(y).any():
            ax.set_yscale("log")
            # labelled 1-2-5 ticks instead of a log axis's minor ticks, which were most
            # of the plot's cost
            ax.yaxis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
            ax.yaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}"))
            ax.yaxis.set_minor_locator(matplotlib.ticker.NullLocator())
        ax.set_ylabel(label, fontsize=8)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("frame")
    # fixed margins: tight_layout measured every tick label, half of the plot's time
    fig.subplots_adjust(
        left=0.09, right=0.985, top=0.98, bottom=0.6 / fig.get_figheight(), hspace=0.12
    )
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def _link_or_copy(src: Path, dst: Path) -> Path:
    """``dst`` as a hard link to ``src`` (no second copy on disk), or a copy across file
    systems."""
    import os
    import shutil

    dst.unlink(missing_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)
    return dst


def _thumbnails(out: Path, image_dir: Path, records: Sequence[dict]) -> list[tuple[str, dict]]:
    """Small JPEGs of an image run's pictures in ``out/images/`` (the report keeps them when
    it is moved on its own); returns (thumbnail name, record) pairs."""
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
        thumbs.append((f"images/{name}.jpg", r))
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


def write_report(folder: str | Path, summary: dict, records: Sequence[dict]) -> Path:
    """Write ``index.html`` and its assets into ``folder``: for a video (or a sequence) the
    timeline and stage plots, and the annotated video itself (a hard link, or a copy), so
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
    figures = []
    if records and not stills:
        figures.append(("Lanes over time", timeline_plot(out / "timeline.png", records)))
    stages = summary.get("stage_ms", {})
    counts = summary.get("stage_frames", {})
    if stages:
        figures.append(
            (
                "Mean time per stage",
                bar_plot(
                    out / "stages.png",
                    [
                        k
                        if counts.get(k, summary.get("frames")) == summary.get("frames")
                        else f"{k}\n({counts[k]} frames)"
                        for k in stages
                    ],
                    [float(v) for v in stages.values()],
                    ylabel="ms per frame it ran on",
                    title="Where the time goes",
                    mean_line=False,
                ),
            )
        )
    rows = [
        ("input", summary.get("input")),
        ("frames", summary.get("frames")),
        ("both lanes found", f"{100 * summary.get('found_rate', 0):.1f} %"),
        (
            "lines beyond the lane",
            ", ".join(
                f"{'left' if int(i) < 0 else 'right'} {abs(int(i)) - 1}: "
                f"{100 * n / max(summary.get('frames') or 1, 1):.0f} %"
                for i, n in (summary.get("lines_frames") or {}).items()
                if abs(int(i)) > 1
            )
            or "none",
        ),
        ("derain ran on", f"{summary.get('derain_ran_frames', 0)} frames"),
        ("derained lanes kept on", f"{summary.get('derained_frames', 0)} frames"),
        ("deraining", summary.get("derain") or "none"),
        ("camera / method", f"{summary.get('camera')} / {summary.get('method')}"),
        ("frames/s (processing)", f"{summary.get('fps_processing', 0):.1f}"),
        ("frames/s (end to end)", f"{summary.get('fps_wall', 0):.1f}"),
    ]
    if summary.get("warnings"):
        rows.append(("warnings", "; ".join(summary["warnings"])))
    links = []
    for key, value in outputs.items():
        p = Path(value)
        try:
            rel = p.resolve().relative_to(out.resolve().parent)
            href = "../" + rel.as_posix()
        except ValueError:
            href = p.resolve().as_uri()
        links.append(f'<li><a href="{html.escape(href)}">{html.escape(key)}</a></li>')
    player = ""
    video = outputs.get("video")
    if video and Path(video).is_file():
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
            f'<figure><a href="{html.escape(t)}"><img src="{html.escape(t)}" alt=""></a>'
            f"<figcaption>{html.escape(str(r.get('name')))}: "
            f"{'lanes found' if r.get('found') else 'not found'}"
            + (f", width {r['width_m']:.2f} m" if r.get("width_m") is not None else "")
            + (f", offset {r['offset_m']:.2f} m" if r.get("offset_m") is not None else "")
            + "</figcaption></figure>"
            for t, r in thumbs
        )
        gallery = f'<h2>Images</h2><div class="gallery">{cells}</div>'
    table = "\n".join(
        f"<tr><th>{html.escape(str(k))}</th><td>{html.escape(str(v))}</td></tr>" for k, v in rows
    )
    imgs = "\n".join(
        f'<h2>{html.escape(t)}</h2><img src="{html.escape(p.name)}" alt="{html.escape(t)}">'
        for t, p in figures
    )
    stage_rows = "\n".join(
        f"<tr><td>{html.escape(k)}</td><td>{v:.2f}</td></tr>" for k, v in stages.items()
    )
    raw = html.escape(json.dumps(summary, indent=2))
    page = f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>clearlane report</title>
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
</style></head><body>
<h1>clearlane run</h1>
<table>{table}</table>
{player}
{gallery}
{imgs}
<h2>Stages (ms per frame)</h2>
<table><tr><th>stage</th><th>ms</th></tr>{stage_rows}</table>
<h2>Files</h2><ul>{"".join(links)}</ul>
<details><summary>summary.json</summary><pre>{raw}</pre></details>
</body></html>
"""
    page_path = out / "index.html"
    write_text(page_path, page)
    return page_path
