"""Page load of `clearlane serve` for a 10-minute run (issue 16), in Debian's chromium.

    python benchmarks/serve.py [--minutes 10] [--repeats 5]

Makes a run folder of ``--minutes`` at 25 frames/s: the per-frame records of the bundled
clip's real run, repeated (frame numbers continued, a lost stretch every 40 s, coasting
frames before it), a summary, and an H.264 video of that length (320x180, so it is quick
to make; the page loads a video lazily either way). Then serves it and times, with
Playwright, from navigation to the timelines drawn (``body[data-ready]``), in a browser
already started: the first load from a server that has not read the run yet (cold: its
lanes.jsonl read on that request), the first from a server that read it at start-up (the
default), and ``--repeats`` loads after. Also the size of the timeline answer.
Goal: under 1 s.
Writes results/serve.json.
"""

from __future__ import annotations

import json
import shutil
import socket
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import cv2

import clearlane as cl
from clearlane.io.writers import VideoWriter
from clearlane.runner import RunOptions, run_clip
from common import parse_args


def make_run(folder: Path, minutes: float) -> int:
    seed = folder / "seed"
    s = run_clip(cl.sample("udacity_clip.mp4"), seed, RunOptions(derain="none", camera="udacity"))
    base = [json.loads(line) for line in open(s["outputs"]["jsonl"])]
    n = int(minutes * 60 * 25)
    run = folder / "long"
    run.mkdir()
    with open(run / "lanes.jsonl", "w") as fh:
        for i in range(n):
            r = dict(base[i % len(base)])
            r["frame"], r["name"] = i, f"long_{i:06d}"
            k = i % 1000  # every 40 s: 10 coasting frames, then 15 lost
            if 960 <= k < 970:
                r["origin"] = "predicted"
            elif 970 <= k < 985:
                r.update(found=False, origin="none", offset_m=None, width_m=None)
            fh.write(json.dumps(r, separators=(",", ":")) + "\n")  # as JsonlWriter writes
    small = cv2.resize(next(cl.iter_frames(cl.sample("udacity_clip.mp4"))).image, (320, 180))
    with VideoWriter(run / "annotated.mp4", fps=25) as w:
        for _ in range(n):
            w.write(small)
    summary = {
        **s,
        "input": "long.mp4",
        "frames": n,
        "panels": ["lanes"],
        "outputs": {
            "jsonl": str(run / "lanes.jsonl"),
            "video": str(run / "annotated.mp4"),
            "summary": str(run / "summary.json"),
        },
    }
    (run / "summary.json").write_text(json.dumps(summary))
    shutil.rmtree(seed)
    return n


def main() -> None:
    def extra(ap):
        ap.add_argument("--minutes", type=float, default=10.0)

    args = parse_args(__doc__, repeats=5, extra=extra)
    try:
        import uvicorn
        from playwright.sync_api import sync_playwright
    except ImportError as e:
        sys.exit(f"needs the serve and test extras ({e.name})")
    chromium = shutil.which("chromium") or "/usr/bin/chromium"
    from clearlane.web.app import create_app

    tmp = Path(tempfile.mkdtemp(prefix="clearlane-serve-bench-"))
    try:
        t0 = time.perf_counter()
        n = make_run(tmp, args.minutes)
        print(f"made a {n}-frame run in {time.perf_counter() - t0:.1f} s")

        def start(warm: bool):
            with socket.socket() as sock:
                sock.bind(("127.0.0.1", 0))
                port = sock.getsockname()[1]
            app = create_app(tmp, warm=warm)
            srv = uvicorn.Server(
                uvicorn.Config(app, host="127.0.0.1", port=port, log_level="error")
            )
            threading.Thread(target=srv.run, daemon=True).start()
            while not srv.started:
                time.sleep(0.05)
            return srv, f"http://127.0.0.1:{port}"

        def load(b, url) -> float:
            page = b.new_page(viewport={"width": 1400, "height": 1000})
            t0 = time.perf_counter()
            page.goto(url + "/runs/long")
            page.wait_for_selector("body[data-ready='1']", timeout=60_000)
            dt = time.perf_counter() - t0
            page.close()
            return dt

        with sync_playwright() as p:
            b = p.chromium.launch(executable_path=chromium, args=["--no-sandbox"])
            blank = b.new_page()  # the browser's own start-up is not the page's load
            blank.goto("about:blank")
            blank.close()
            cold_srv, cold_url = start(warm=False)
            cold = load(b, cold_url)
            cold_srv.should_exit = True
            srv, url = start(warm=True)
            time.sleep(1.0)  # what a user takes to click a run
            loads = [load(b, url) for _ in range(1 + args.repeats)]
            b.close()
        import urllib.request

        body = urllib.request.urlopen(f"{url}/api/runs/long/timeline").read()
        srv.should_exit = True
        res = {
            "frames": n,
            "minutes": args.minutes,
            "jsonl_mb": round((tmp / "long" / "lanes.jsonl").stat().st_size / 1e6, 1),
            "cold_first_load_s": round(cold, 3),
            "first_load_s": round(loads[0], 3),
            "load_s_median": round(statistics.median(loads[1:]), 3),
            "load_s_runs": [round(x, 3) for x in loads],
            "timeline_kb": round(len(body) / 1e3, 1),
            "goal_s": 1.0,
        }
        print(json.dumps(res, indent=2))
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "serve.json").write_text(json.dumps(res, indent=2))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
