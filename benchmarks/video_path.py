"""Where the time goes when `detect` writes its annotated video (issue 19, first step).

    python benchmarks/video_path.py [--data ../shared/data] [--repeats 3]

On udacity/clips/project_video_short.mp4 (200 frames, 1280x720), each stage alone, in one
process, median of ``--repeats``, in ms per frame:
- decode: PyAV with its frame threads, I420 -> BGR in OpenCV (VideoReader);
- detect: the tracked progressive pipeline on decoded frames in memory;
- annotate: drawing the lanes on a frame (viz.annotate);
- compose: run's input | derained | lanes panels at 360 px high (viz.side_by_side);
- to_yuv: PyAV's bgr24 -> yuv420p conversion of an annotated frame;
- encode: libx264 on annotated 1280x720 frames at crf 23, presets veryfast (today's),
  superfast and ultrafast, with file size;
- end to end: `detect CLIP` (annotated video) and `detect CLIP --no-video`, as the
  library runs them (run_to_outputs).
Writes results/video_path.json.
"""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from clearlane.io.sources import VideoReader, iter_frames
from clearlane.pipeline import LanePipeline
from clearlane.runner import run_to_outputs
from clearlane.viz.annotate import annotate, side_by_side
from common import parse_args, short_clip


def per_frame_ms(fn, n: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return round(1000 * statistics.median(times) / n, 3)


def encode(frames, preset: str, path: Path) -> None:
    with av.open(str(path), mode="w", format="mp4") as c:
        s = c.add_stream("libx264", rate=Fraction(25))
        s.width, s.height, s.pix_fmt = frames[0].shape[1], frames[0].shape[0], "yuv420p"
        s.options = {"crf": "23", "preset": preset}
        for f in frames:
            for p in s.encode(av.VideoFrame.from_ndarray(f, format="bgr24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)


def main() -> None:
    args = parse_args(__doc__, repeats=3)
    clip = short_clip(args)
    frames = [f.image for f in iter_frames(clip)]
    n = len(frames)
    pipe = LanePipeline("udacity")
    lanes = [pipe.process(im, i) for i, im in enumerate(frames)]
    drawn = [annotate(im, ln) for im, ln in zip(frames, lanes)]
    res: dict = {"frames": n, "size": "1280x720", "ms_per_frame": {}}
    ms = res["ms_per_frame"]
    ms["decode"] = per_frame_ms(lambda: sum(1 for _ in VideoReader(clip)), n, args.repeats)

    def detect():
        p = LanePipeline("udacity")
        for i, im in enumerate(frames):
            p.process(im, i)

    ms["detect"] = per_frame_ms(detect, n, args.repeats)
    ms["annotate"] = per_frame_ms(
        lambda: [annotate(im, ln) for im, ln in zip(frames, lanes)], n, args.repeats
    )
    ms["compose"] = per_frame_ms(
        lambda: [
            side_by_side([im, im, d], ["input", "derained", "lanes"], height_px=360)
            for im, d in zip(frames, drawn)
        ],
        n,
        args.repeats,
    )
    ms["to_yuv"] = per_frame_ms(
        lambda: [
            av.VideoFrame.from_ndarray(d, format="bgr24").reformat(format="yuv420p") for d in drawn
        ],
        n,
        args.repeats,
    )
    sizes = {}
    with tempfile.TemporaryDirectory() as tmp:
        for preset in ("veryfast", "superfast", "ultrafast"):
            path = Path(tmp) / f"{preset}.mp4"
            ms[f"encode_{preset}"] = per_frame_ms(
                lambda preset=preset, path=path: encode(drawn, preset, path), n, args.repeats
            )
            sizes[preset] = round(path.stat().st_size / n / 1000, 1)
        res["kb_per_frame"] = sizes
        e2e = {}
        for label, video in (("detect_video", True), ("detect_no_video", False)):
            runs = []
            for k in range(args.repeats):
                t0 = time.perf_counter()
                run_to_outputs(
                    clip, Path(tmp) / f"{label}{k}", camera="udacity", track=True, video=video
                )
                runs.append(time.perf_counter() - t0)
            e2e[label] = round(n / statistics.median(runs), 1)
        res["end_to_end_fps"] = e2e
    res["ms_sum_detect_video"] = round(
        ms["decode"] + ms["detect"] + ms["annotate"] + ms["encode_veryfast"], 2
    )
    print(json.dumps(res, indent=2))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "video_path.json").write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
