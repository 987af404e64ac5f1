"""The report folder and the side-by-side panel."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from clearlane.viz.annotate import side_by_side
from clearlane.viz.report import write_report

STATIC = Path(str(resources.files("clearlane") / "web" / "static"))


def records(n: int) -> list[dict]:
    out = []
    for i in range(n):
        found = i % 7 != 3  # some frames without lanes leave gaps
        out.append(
            {
                "frame": i,
                "curvature_m": 800.0 + 10 * i if found else None,
                "offset_m": 0.1 * np.sin(i / 5) if found else None,
                "confidence": 0.8 if found else 0.0,
                "rain_score": 0.9 if i % 10 == 0 else None,
                "derained": i > 5,
            }
        )
    return out


def test_report_writes_timelines_and_a_page_that_links_them(tmp_path):
    out = tmp_path / "run"
    (out / "annotated.mp4").parent.mkdir(parents=True)
    summary = {
        "input": "<road>.mp4",
        "frames": 30,
        "found_rate": 0.86,
        "derain": "auto: rrbc_fast (road, scale 1)",
        "stage_ms": {"derain": 80.0, "warp": 0.9, "threshold": 1.2},
        "outputs": {"video": str(out / "annotated.mp4"), "jsonl": str(out / "lanes.jsonl")},
        "warnings": ["resolution changed at frame 12"],
    }
    page = write_report(out / "report", summary, records(30))
    html = page.read_text()
    # the timelines are drawn in the browser by the viewer's script, copied beside the page
    assert (out / "report" / "timeline.js").read_text() == (STATIC / "timeline.js").read_text()
    assert '<script src="timeline.js"></script>' in html and "drawTimelines(" in html
    data = json.loads(
        html.split('drawTimelines(document.getElementById("timelines"), ')[1].split(", (f) =>")[0]
    )
    assert data["frames"] == 30 and len(data["offset_m"]) == 30
    # each stage's bar is its share of all stage time
    assert html.count('class="bar"') == 3 and ">97 %<" in html  # derain: 80 of 82.1 ms
    assert "&lt;road&gt;.mp4" in html and "<road>" not in html  # escaped
    assert "<h1>&lt;road&gt;.mp4</h1>" in html  # the clip's name, not "clearlane run"
    assert 'href="../annotated.mp4"' in html and 'href="../lanes.jsonl"' in html
    assert "resolution changed at frame 12" in html and "86.0 %" in html


def test_report_without_frames_still_writes_a_page(tmp_path):
    page = write_report(tmp_path / "r", {"frames": 0, "outputs": {}}, [])
    assert page.exists() and not (tmp_path / "r" / "timeline.js").exists()
    assert "drawTimelines" not in page.read_text()


def test_side_by_side_scales_each_panel_to_one_height():
    a = np.zeros((720, 1280, 3), np.uint8)
    b = np.zeros((360, 640, 3), np.uint8)
    out = side_by_side([a, b, a], ["input", "derained", "lanes"], height_px=180)
    assert out.shape == (180, 3 * 320, 3)
    assert out[150:, :100].any()  # the label is drawn


def test_report_in_the_videos_own_folder_keeps_the_video(tmp_path):
    video = tmp_path / "annotated.mp4"
    video.write_bytes(b"not really a video, but bytes to keep")
    summary = {"frames": 2, "outputs": {"video": str(video)}}
    write_report(tmp_path, summary, records(2))
    assert video.read_bytes() == b"not really a video, but bytes to keep"


def test_timelines_offer_seeking_only_with_a_video(tmp_path):
    summary = {"frames": 5, "fps_video": 25.0, "outputs": {}}  # --no-video on a clip
    html = write_report(tmp_path / "r", summary, records(5)).read_text()
    assert "drawTimelines(" in html and "click to seek" not in html and "currentTime" not in html


def test_a_later_report_without_video_or_timelines_drops_the_earlier_ones(tmp_path):
    video = tmp_path / "annotated.mp4"
    video.write_bytes(b"the first run's video")
    out = tmp_path / "report"
    write_report(out, {"frames": 3, "outputs": {"video": str(video)}}, records(3))
    assert (out / "annotated.mp4").is_file() and (out / "timeline.js").is_file()
    write_report(out, {"frames": 3, "outputs": {}}, records(3))  # --no-video
    assert not (out / "annotated.mp4").exists() and (out / "timeline.js").is_file()
    stills = {"frames": 3, "tracking": False, "outputs": {"images": str(tmp_path)}}
    write_report(out, stills, records(3))
    assert not (out / "timeline.js").exists()


def test_inlined_data_cannot_end_the_script_element(tmp_path, monkeypatch):
    import clearlane.web.runs as runs

    monkeypatch.setattr(runs, "timeline", lambda recs: {"frames": 1, "note": "</script><!--&"})
    html = write_report(tmp_path / "r", {"frames": 1, "outputs": {}}, records(1)).read_text()
    script = html.split("drawTimelines(document", 1)[1]
    assert "</script><!--" not in script.split("</script>", 1)[0]
    assert "\\u003c/script\\u003e\\u003c!--\\u0026" in script
    assert json.loads('"\\u003c/script\\u003e"') == "</script>"  # the same value in JS


def test_gallery_captions_say_why_a_pair_is_implausible_or_missing(tmp_path):
    import cv2

    shots = tmp_path / "shots"
    shots.mkdir()
    recs = [
        {"name": "a", "found": True, "plausible": True, "width_m": 3.6, "status": ""},
        {"name": "b", "found": True, "plausible": False, "width_m": 6.6, "status": "width 6.6 m"},
        {"name": "c", "found": False, "plausible": True, "status": "no view for 800x600"},
    ]
    for r in recs:
        cv2.imwrite(str(shots / f"{r['name']}_lanes.jpg"), np.zeros((20, 40, 3), np.uint8))
    summary = {"input": "shots", "tracking": False, "outputs": {"images": str(shots)}}
    html = write_report(tmp_path / "report", summary, recs).read_text()
    caps = [c.split("</figcaption>")[0] for c in html.split("<figcaption>")[1:]]
    assert caps[0] == "a: lanes found, width 3.60 m"
    assert caps[1].startswith("b: lanes found (implausible: width 6.6 m)")
    assert caps[2] == "c: not found (no view for 800x600)"
    # a thumbnail opens the full-size picture, and the pictures' folder link is the folder
    assert '<a href="../shots/a_lanes.jpg"><img src="images/a.jpg"' in html
    assert 'href="../shots"' in html


def test_side_by_side_refuses_panels_it_would_leave_blank():
    # written into one canvas, a grey or float panel (resized into a fresh array by
    # OpenCV) left its place uninitialised, and a missing label a blank panel
    from clearlane.errors import ClearlaneError

    a = np.full((90, 160, 3), 200, np.uint8)
    with pytest.raises(ClearlaneError, match=r"panel 1: a frame must be \(H, W, 3\) uint8"):
        side_by_side([a, np.zeros((45, 80), np.uint8)], ["a", "b"], height_px=90)
    with pytest.raises(ClearlaneError, match="2 panels, 1 labels"):
        side_by_side([a, a], ["a"], height_px=90)
    assert side_by_side([a, a[:45, :80]], ["a", "b"], height_px=90).min() > 0
