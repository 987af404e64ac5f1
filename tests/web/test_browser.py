"""The viewer in a real browser: Debian's chromium driven by Playwright. The pages load
without console errors, the video plays and seeks, a timeline click seeks, the panel
choice crops, and an upload from the page ends in a finished run.

With CLEARLANE_SCREENSHOTS=1 the screenshots go to docs/images/ (the ones the docs show).
"""

from __future__ import annotations

import os
import shutil
import socket
import threading
import time
from pathlib import Path

import pytest

pytest.importorskip("fastapi")
sync_api = pytest.importorskip("playwright.sync_api")

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
if not Path(CHROMIUM).exists():
    pytest.skip(
        "Debian's chromium is not installed (apt-get install chromium)", allow_module_level=True
    )

from conftest import REPO  # noqa: E402

SHOTS = REPO / "docs" / "images" if os.environ.get("CLEARLANE_SCREENSHOTS") else None


@pytest.fixture(scope="module")
def server(runs_root):
    import uvicorn

    from clearlane.web.app import create_app

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    config = uvicorn.Config(create_app(runs_root), host="127.0.0.1", port=port, log_level="error")
    srv = uvicorn.Server(config)
    thread = threading.Thread(target=srv.run, daemon=True)
    thread.start()
    deadline = time.time() + 30
    while not srv.started and time.time() < deadline:
        time.sleep(0.05)
    yield f"http://127.0.0.1:{port}"
    srv.should_exit = True
    thread.join(timeout=10)


@pytest.fixture(scope="module")
def browser():
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(
            executable_path=CHROMIUM,
            args=["--no-sandbox", "--autoplay-policy=no-user-gesture-required"],
        )
        yield b
        b.close()


@pytest.fixture
def page(browser):
    page = browser.new_page(viewport={"width": 1400, "height": 1000})
    page.errors = []
    page.on("console", lambda m: page.errors.append(m.text) if m.type == "error" else None)
    page.on("pageerror", lambda e: page.errors.append(str(e)))
    yield page
    page.close()


def shot(page, name: str, tmp_path: Path) -> None:
    page.screenshot(path=str((SHOTS or tmp_path) / name))


def test_index_lists_the_runs(server, page, tmp_path):
    page.goto(server + "/")
    page.wait_for_selector(".card")
    titles = page.locator(".card .title").all_inner_texts()
    assert "drive" in titles and "photos" in titles
    page.wait_for_load_state("networkidle")  # thumbnails
    shot(page, "serve_index.png", tmp_path)
    assert page.errors == []


def test_run_page_plays_seeks_and_syncs_the_timelines(server, page, tmp_path):
    page.goto(server + "/runs/drive")
    page.wait_for_selector("body[data-ready='1']")
    page.wait_for_function("document.getElementById('video').readyState >= 2")
    duration = page.evaluate("document.getElementById('video').duration")
    assert 2.3 < duration < 2.5  # 60 frames at 25 frames/s
    page.evaluate("document.getElementById('video').play()")
    page.wait_for_function("document.getElementById('video').currentTime > 0.1")
    page.evaluate("document.getElementById('video').pause()")
    # seek from script: the frame shown and the record follow
    page.evaluate("document.getElementById('video').currentTime = 0.3")
    page.wait_for_function("window.clearlaneFrame === 7")
    page.wait_for_function("document.getElementById('frame-title').textContent === 'Frame 7'")
    assert '"frame": 7' in page.inner_text("#frame")
    # a click at three quarters of a timeline seeks the video there
    box = page.locator("#timelines canvas").first.bounding_box()
    page.mouse.click(box["x"] + 0.75 * box["width"], box["y"] + box["height"] / 2)
    target = round(0.75 * 59)  # the frame under the click
    page.wait_for_function(
        f"Math.abs(document.getElementById('video').currentTime - {(target + 0.5) / 25}) < 0.03"
    )
    page.wait_for_function(f"window.clearlaneFrame === {target}")
    # one panel at a time: the video is cropped to the lanes panel by default
    assert "translateX(-66" in page.evaluate("document.getElementById('video').style.transform")
    page.get_by_role("button", name="input").click()
    assert "-66" not in page.evaluate("document.getElementById('video').style.transform")
    page.get_by_role("button", name="lanes").click()
    shot(page, "serve_run.png", tmp_path)
    assert page.errors == []


def test_static_report_draws_its_timelines_from_disk(runs_root, page, tmp_path):
    # opened as a file, with no server: the timelines are drawn from the page's own data
    page.goto((runs_root / "drive" / "report" / "index.html").as_uri())
    page.wait_for_selector("body[data-ready='1']")
    sizes = page.eval_on_selector_all("#timelines canvas", "cs => cs.map(c => c.width)")
    assert len(sizes) >= 4 and min(sizes) > 300  # offset, radius, width, confidence, score
    # the offset line is drawn: some pixels of the line colour in the first canvas
    inked = page.evaluate(
        """() => { const c = document.querySelector('#timelines canvas');
        const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        let n = 0; for (let i = 0; i < d.length; i += 4) if (d[i + 2] > 150 && d[i] < 120) n++;
        return n; }"""
    )
    assert inked > 100
    # a click seeks the video to the frame under it
    page.wait_for_function("document.getElementById('video').readyState >= 1")
    canvas = page.locator("#timelines canvas").first
    box = canvas.bounding_box()  # below the video: clicked where it is scrolled to
    canvas.click(position={"x": 0.5 * box["width"], "y": box["height"] / 2})
    page.wait_for_function(
        f"Math.abs(document.getElementById('video').currentTime - {(round(0.5 * 59) + 0.5) / 25})"
        " < 0.03"
    )
    shot(page, "report.png", tmp_path)
    assert page.errors == []


def test_a_stretch_lost_on_the_last_frame_is_shaded_inside_the_timeline(page, tmp_path):
    from clearlane.viz.report import write_report

    recs = [{"frame": i, "found": i < 9, "offset_m": 0.1 * i} for i in range(10)]
    write_report(tmp_path / "r", {"frames": 10, "outputs": {}}, recs)
    page.goto((tmp_path / "r" / "index.html").as_uri())
    page.wait_for_selector("body[data-ready='1']")
    # the red share of each tenth of the canvas, at mid-height (under the label)
    red = page.evaluate(
        """() => { const c = document.querySelector('#timelines canvas');
        const y = Math.floor(c.height / 2), d = c.getContext('2d')
          .getImageData(0, y, c.width, 1).data;
        const out = Array(10).fill(0);
        for (let x = 0; x < c.width; x++) {
          const i = 4 * x, lost = d[i] > 150 && d[i + 1] < 120 && d[i + 3] > 0;
          if (lost) out[Math.floor((10 * x) / c.width)]++;
        }
        return out.map((n) => n / (c.width / 10)); }"""
    )
    assert red[9] > 0.9 and max(red[:9]) < 0.1
    assert page.errors == []


def test_image_folder_is_a_gallery(server, page):
    page.goto(server + "/runs/photos")
    page.wait_for_selector("body[data-ready='1']")
    assert page.locator(".gallery figure").count() == 3
    page.locator(".gallery figure").nth(1).click()
    assert '"found"' in page.inner_text("#frame")
    assert page.errors == []


def test_an_upload_from_the_page_ends_in_a_finished_run(server, page, upload_clip):
    page.goto(server + "/")
    page.set_input_files("#file", str(upload_clip))
    page.select_option("select[name=derain]", "none")
    page.select_option("select[name=camera]", "udacity")
    page.click("form.upload button[type=submit]")
    page.wait_for_url("**/runs/uploads~*")
    page.wait_for_selector("body[data-ready='1']", timeout=120_000)
    assert page.locator("#timelines canvas").count() >= 3
    assert page.errors == []
