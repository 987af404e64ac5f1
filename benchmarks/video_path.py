"""Where the time goes when clearlane writes video, and how it grows (issue 19).

    python benchmarks/video_path.py [--data ../shared/data] [--repeats 3] [--quick]

On udacity/clips/project_video_short.mp4 (200 frames, 1280x720), in one process, median of
``--repeats``:
- stages alone, ms per frame: decode (PyAV, I420 -> BGR), tracked detection in memory,
  drawing (full size and half size), run's three panels, the conversion to the encoder's
  I420 (PyAV's swscale against OpenCV's), and x264 at crf 23 for three presets, with
  kB per frame and the Y-PSNR of the decoded video against the frames drawn (quality);
- end to end through the library (what the commands run), the rows taking turns in each
  repeat: ``detect`` with the annotated video, with ``--video-scale 0.5``, with
  ``--no-video``; ``run --derain rrbc_fast`` and ``rrbc_fast_s2`` (side by side video
  and report); ``run`` with its default ``auto`` on this dry clip; and, as the yardstick,
  the naive pipeline (below), with each row's ratio to it;
- scaling: the same clip resized to 640x360, 1920x1080 and 3840x2160 (60 frames each),
  ``detect`` with video in a fresh process each: frames/s, ms per stage and peak memory;
  and clip length: the clip looped to 720 and 2880 frames, peak memory of ``detect``.
Writes results/video_path.json. ``--quick`` skips the scaling part.

The naive pipeline is the chapter's method written frame by frame the way tutorials do:
``cv2.VideoCapture``, ``cv2.undistort`` and ``cv2.warpPerspective`` on the whole frame,
the same thresholds, a histogram and sliding windows from scratch on every frame, no
tracking and no output at all. It shares clearlane's thresholds and fits, so the ratio
measures the engineering (fused maps, bands, tracking, threads), not a different method.
"""

from __future__ import annotations

import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from fractions import Fraction
from pathlib import Path

import av
import cv2
import numpy as np

import clearlane.io.sources as sources
import clearlane.io.writers as writers
from clearlane.io.sources import VideoReader, iter_frames
from clearlane.metrics.image import psnr
from clearlane.pipeline import LanePipeline
from clearlane.runner import RunOptions, run_clip
from clearlane.viz.annotate import annotate, side_by_side
from common import parse_args, short_clip

PRESETS = ("veryfast", "superfast", "ultrafast")
#: (preset, rate control, value) rows of the encoder table beyond the presets at crf 23;
#: qp 26 is what annotated videos use (writers.ANNOTATED_QP)
RATE_ROWS = (("ultrafast", "crf", 26), ("ultrafast", "crf", 28), ("ultrafast", "qp", 26))


def per_frame_ms(fn, n: int, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return round(1000 * statistics.median(times) / n, 3)


def encode(frames, preset: str, path: Path, rate: str = "crf", value: int = 23) -> None:
    rc = {"crf": value} if rate == "crf" else {"qp": value}
    with writers.VideoWriter(path, fps=25, preset=preset, **rc) as w:
        for f in frames:
            w.write(f)


def quality_db(path: Path, drawn) -> float:
    """Mean Y-PSNR of the decoded video against the frames that were encoded."""
    got = [f.image for f in iter_frames(path)]
    return round(float(np.mean([psnr(a, b, y_channel=True) for a, b in zip(got, drawn)])), 2)


def naive_fps(clip: Path) -> float:
    """Frames/s of the naive pipeline (module docstring) over the whole clip."""
    from clearlane.lanes.binarize import binarize
    from clearlane.lanes.search import (
        MarkingPixels,
        fit_lane,
        histogram_bases,
        sliding_window_search,
    )
    from clearlane.types import LANE_WIDTH_M

    cap = cv2.VideoCapture(str(clip))
    w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH)), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT))
    prof = LanePipeline("udacity").camera.for_image_size((w, h))
    k, dist = prof.calibration.camera_matrix, prof.calibration.dist_coeffs
    view = prof.view
    lane_px = LANE_WIDTH_M / view.m_per_px[0]
    n, t0 = 0, time.perf_counter()
    while True:
        ok, image = cap.read()
        if not ok:
            break
        bev = cv2.warpPerspective(cv2.undistort(image, k, dist), view.homography, view.size_px)
        pixels = MarkingPixels(binarize(bev))
        for base in histogram_bases(pixels, center_x=view.vehicle_x_px, lane_px=lane_px):
            if base is not None:
                idx = sliding_window_search(pixels, base)
                fit_lane(pixels.xs[idx], pixels.ys[idx], image_height=view.size_px[1])
        n += 1
    cap.release()
    if n == 0:
        raise SystemExit(f"{clip}: OpenCV read no frames (its video backend?)")
    return n / (time.perf_counter() - t0)


def write_clip(frames, size: tuple[int, int], path: Path) -> Path:
    with av.open(str(path), mode="w") as c:
        s = c.add_stream("libx264", rate=Fraction(25))
        s.width, s.height, s.pix_fmt = size[0], size[1], "yuv420p"
        s.options = {"crf": "18", "preset": "veryfast"}
        for f in frames:
            img = cv2.resize(f, size, interpolation=cv2.INTER_AREA)
            for p in s.encode(av.VideoFrame.from_ndarray(img, format="bgr24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return path


_CHILD = """
import json, sys, time
from pathlib import Path
from clearlane.runner import RunOptions, run_clip
t0 = time.perf_counter()
s = run_clip(sys.argv[1], Path(sys.argv[2]), RunOptions(camera="udacity", derain="none",
             compare=False, report=False))
# VmHWM, not ru_maxrss: Linux keeps the parent's high-water mark across exec in the latter
hwm = [ln for ln in open("/proc/self/status") if ln.startswith("VmHWM")][0].split()[1]
print(json.dumps({"fps": s["frames"] / (time.perf_counter() - t0), "frames": s["frames"],
                  "stage_ms": s["stage_ms"], "peak_mb": int(hwm) / 1024}))
"""


def detect_in_child(clip: Path, out: Path) -> dict:
    """``detect`` with video in a fresh process: its frames/s, stages and peak memory."""
    res = subprocess.run(
        [sys.executable, "-c", _CHILD, str(clip), str(out)],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    return json.loads(res.stdout.strip().splitlines()[-1])


def main() -> None:
    args = parse_args(
        __doc__,
        repeats=3,
        extra=lambda p: p.add_argument("--quick", action="store_true", help="no scaling part"),
    )
    clip = short_clip(args)
    frames = [f.image for f in iter_frames(clip)]
    n = len(frames)
    pipe = LanePipeline("udacity")
    lanes = [pipe.process(im, i) for i, im in enumerate(frames)]
    drawn = [annotate(im, ln) for im, ln in zip(frames, lanes)]
    res: dict = {"frames": n, "size": "1280x720", "ms_per_frame": {}, "x264": {}}
    ms = res["ms_per_frame"]
    ms["decode"] = per_frame_ms(lambda: sum(1 for _ in VideoReader(clip)), n, args.repeats)

    def detect():
        p = LanePipeline("udacity")
        for i, im in enumerate(frames):
            p.process(im, i)

    ms["detect"] = per_frame_ms(detect, n, args.repeats)

    def each(fn, items) -> None:
        # results dropped as they come, as a run drops them: a list of 200 would land each
        # in fresh memory, and page faults took 2 of annotate's 3 ms
        for item in items:
            fn(*item)

    pairs = list(zip(frames, lanes))
    ms["annotate"] = per_frame_ms(lambda: each(annotate, pairs), n, args.repeats)
    ms["annotate_half"] = per_frame_ms(
        lambda: each(
            lambda im, ln: annotate(
                cv2.resize(im, (640, 360), interpolation=cv2.INTER_AREA), ln, px_scale=0.5
            ),
            pairs,
        ),
        n,
        args.repeats,
    )

    def panels():
        for im, ln in pairs:
            small = cv2.resize(im, (640, 360), interpolation=cv2.INTER_AREA)
            side_by_side(
                [small, small, annotate(small, ln, px_scale=0.5)],
                ["input", "derained", "lanes"],
                height_px=360,
            )

    ms["compose_panels"] = per_frame_ms(panels, n, args.repeats)
    one = [(d,) for d in drawn]
    ms["to_yuv_swscale"] = per_frame_ms(
        lambda: each(
            lambda d: av.VideoFrame.from_ndarray(d, format="bgr24").reformat(format="yuv420p"),
            one,
        ),
        n,
        args.repeats,
    )
    ms["to_yuv_opencv"] = per_frame_ms(
        lambda: each(lambda d: cv2.cvtColor(d, cv2.COLOR_BGR2YUV_I420), one), n, args.repeats
    )
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for preset, rate, value in [(p, "crf", 23) for p in PRESETS] + list(RATE_ROWS):
            name = preset if (rate, value) == ("crf", 23) else f"{preset} {rate} {value}"
            path = tmp / f"{preset}{rate}{value}.mp4"
            t = per_frame_ms(
                lambda p=preset, r=rate, v=value, f=path: encode(drawn, p, f, r, v), n, 1
            )
            res["x264"][name] = {
                "ms_per_frame": t,  # the I420 conversion included
                "kb_per_frame": round(path.stat().st_size / n / 1000, 1),
                "psnr_y_db": quality_db(path, drawn),
            }
        print(json.dumps(res, indent=2), file=sys.stderr)

        rows = {
            "detect, annotated video": RunOptions(
                camera="udacity", derain="none", compare=False, report=False
            ),
            "detect, --video-scale 0.5": RunOptions(
                camera="udacity", derain="none", compare=False, report=False, video_scale=0.5
            ),
            "detect --no-video": RunOptions(
                camera="udacity", derain="none", compare=False, report=False, video=False
            ),
            "run --derain rrbc_fast (panels + report)": RunOptions(
                camera="udacity", derain="rrbc_fast"
            ),
            "run --derain rrbc_fast_s2 (the default model; panels + report)": RunOptions(
                camera="udacity", derain="rrbc_fast_s2"
            ),
            "run (auto, dry clip; panels + report)": RunOptions(camera="udacity"),
        }
        e2e: dict[str, list[float]] = {k: [] for k in rows}
        e2e["naive pipeline, no output"] = []
        for rep in range(args.repeats):
            for k, opts in rows.items():
                # as a fresh `clearlane` process reads it: the clip's header once per run
                sources._video_header_of.cache_clear()
                t0 = time.perf_counter()
                run_clip(clip, tmp / f"e{rep}{len(e2e[k])}{hash(k) % 1000}", opts)
                e2e[k].append(n / (time.perf_counter() - t0))
            e2e["naive pipeline, no output"].append(naive_fps(clip))
        res["end_to_end_fps"] = {k: round(statistics.median(v), 1) for k, v in e2e.items()}
        res["end_to_end_runs"] = {k: [round(x, 1) for x in v] for k, v in e2e.items()}
        # each repeat's ratio to the naive run beside it, then the median
        naive = e2e["naive pipeline, no output"]
        res["end_to_end_x_naive"] = {
            k: round(statistics.median(a / b for a, b in zip(v, naive)), 2)
            for k, v in e2e.items()
            if k != "naive pipeline, no output"
        }
        print(json.dumps(res["end_to_end_fps"], indent=2), file=sys.stderr)

        if not args.quick:
            scaling = {}
            for size in ((640, 360), (1280, 720), (1920, 1080), (3840, 2160)):
                path = write_clip(frames[:60], size, tmp / f"{size[0]}.mp4")
                scaling[f"{size[0]}x{size[1]}"] = detect_in_child(path, tmp / f"s{size[0]}")
                print(size, scaling[f"{size[0]}x{size[1]}"], file=sys.stderr)
            res["scaling_60_frames"] = scaling
            lengths = {}
            for loops in (4, 16):  # 720 and 2880 frames of 1280x720
                path = tmp / f"long{loops}.mp4"
                write_clip([f for _ in range(loops) for f in frames[:180]], (1280, 720), path)
                lengths[str(180 * loops)] = detect_in_child(path, tmp / f"l{loops}")
                print(loops, lengths[str(180 * loops)], file=sys.stderr)
            res["clip_length"] = lengths
    res["peak_mb_this_process"] = round(
        resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 1
    )
    print(json.dumps(res, indent=2))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "video_path.json").write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
