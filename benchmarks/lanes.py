"""The lane-detection benchmark table (issue 2): accuracy on real data and speed.

    python benchmarks/lanes.py [--data ../shared/data] [--repeats 3] [--out benchmarks/results]

Prints a markdown table and writes ``lanes.json`` beside it. Needs the shared data set
(``../shared/data``, see its README); exits with a message when it is absent.

Speed is measured on this machine in one process, side by side in the same run, median of
``--repeats``: detection alone on decoded 1280x720 frames held in memory, and end to end from
the mp4 (threaded decode) to JSON lines. Ratios between rows are meaningful; absolute
frames/s on a shared machine move by +-15 % between runs.
"""

from __future__ import annotations

import json
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from clearlane.camera.calibration import calibrate_camera, list_images
from clearlane.evaluate import evaluate_lanes
from clearlane.io.sources import iter_frames
from clearlane.lanes.neighbours import NeighbourConfig
from clearlane.pipeline import LanePipeline
from clearlane.runner import run_to_outputs
from common import parse_args

CLIPS = ("project_video_short.mp4", "project_video_shadow.mp4")


def lane_ok(lanes) -> bool:
    return bool(lanes.found and lanes.width_m is not None and 3.0 <= lanes.width_m <= 4.5)


def udacity_accuracy(data: Path) -> dict:
    out = {}
    imgs = list(iter_frames(data / "udacity" / "test_images"))
    pipe = LanePipeline("udacity", track=False)
    res = [pipe.process(f.image, f.index) for f in imgs]
    out["test_images"] = {"frames": len(res), "pass": sum(map(lane_ok, res))}
    for clip in CLIPS:
        for track in (True, False):
            pipe = LanePipeline("udacity", track=track)
            res = [r.lanes for r in pipe.run(iter_frames(data / "udacity" / "clips" / clip))]
            off = np.array([r.offset_m if r.offset_m is not None else np.nan for r in res])
            d = np.abs(np.diff(off))
            out[f"{clip}{'' if track else ' (no track)'}"] = {
                "frames": len(res),
                "pass": sum(map(lane_ok, res)),
                "jitter_cm_median": float(np.nanmedian(d) * 100),
                "jitter_cm_p95": float(np.nanpercentile(d, 95) * 100),
            }
    return out


def fps_in_memory(frames, configs: dict[str, dict], *, repeats: int) -> dict[str, float]:
    """Frames/s of each named ``LanePipeline`` configuration, the configurations taking
    turns within each repeat (so drift on a shared machine hits them alike)."""
    runs: dict[str, list[float]] = {k: [] for k in configs}
    for _ in range(repeats):
        for name, kw in configs.items():
            pipe = LanePipeline("udacity", **kw)
            t = time.perf_counter()
            for f in frames:
                pipe.process(f.image, f.index)
            runs[name].append(len(frames) / (time.perf_counter() - t))
    return {k: statistics.median(v) for k, v in runs.items()}


def fps_end_to_end(clip: Path, *, repeats: int) -> float:
    runs = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            s = run_to_outputs(clip, Path(tmp), video=False)
        runs.append(s["fps_wall"])
    return statistics.median(runs)


def main() -> int:
    args = parse_args(__doc__, repeats=3)
    if not (args.data / "udacity").is_dir():
        print(f"shared data not found at {args.data}; pass --data", file=sys.stderr)
        return 2
    rows: list[tuple[str, str, str]] = []
    result: dict = {
        "machine": f"{platform.processor() or platform.machine()}, "
        f"{cv2.getNumberOfCPUs()} cores, opencv {cv2.__version__}"
    }

    rep = calibrate_camera(list_images(args.data / "udacity" / "camera_cal"), pattern=(9, 6))
    result["calibration_rms_px"] = rep.calibration.rms_px
    rows.append(
        (
            "Calibration RMS reprojection (udacity/camera_cal)",
            f"{rep.calibration.rms_px:.3f} px ({len(rep.used)} boards, {len(rep.skipped)} skipped)",
            "< 1.5 px",
        )
    )

    acc = udacity_accuracy(args.data)
    result["udacity"] = acc
    total = sum(v["frames"] for k, v in acc.items() if "no track" not in k)
    passed = sum(v["pass"] for k, v in acc.items() if "no track" not in k)
    rows.append(
        (
            "Udacity: both lanes, width 3.0-4.5 m (8 images + 360 clip frames)",
            f"{passed}/{total} = {100 * passed / total:.1f} %",
            "all",
        )
    )
    for k, v in acc.items():
        if k == "test_images":
            continue
        rows.append(
            (
                f"  {k}: pass, offset jitter median / p95",
                f"{v['pass']}/{v['frames']}, {v['jitter_cm_median']:.2f} / "
                f"{v['jitter_cm_p95']:.2f} cm",
                "report",
            )
        )

    root = args.data / "tusimple" / "sample512"
    for name, kw, target in (
        ("progressive", {}, ">= 94.3 % ego; all >= 85 %, FP <= 0.10"),
        ("progressive, ego pair only", {"neighbours": NeighbourConfig(count=0)}, "report"),
        ("progressive, 2 lines beyond", {"neighbours": NeighbourConfig(count=2)}, "report"),
        ("basic", None, "report"),
    ):
        pipe = (
            LanePipeline("tusimple", method="basic", track=False)
            if kw is None
            else LanePipeline("tusimple", track=False, detector_options=kw)
        )
        s = evaluate_lanes(root / "label_data.json", root, pipe).summary()
        result[f"tusimple_{name}"] = s
        e, a = s["ego_lanes"], s["all_lanes"]
        rows.append(
            (
                f"TuSimple sample (10 frames), {name}: ego / all lanes (accuracy, FP, FN)",
                f"{100 * e['accuracy']:.2f} % ({e['fp']:.3f}, {e['fn']:.3f}) / "
                f"{100 * a['accuracy']:.2f} % ({a['fp']:.3f}, {a['fn']:.3f})",
                target,
            )
        )

    clip = args.data / "udacity" / "clips" / CLIPS[0]
    frames = list(iter_frames(clip))
    speed = fps_in_memory(
        frames,
        {
            "progressive_track": {"track": True},
            "progressive_track_ego_only": {
                "track": True,
                "detector_options": {"neighbours": NeighbourConfig(count=0)},
            },
            "progressive_no_track": {"track": False},
            "basic": {"method": "basic", "track": False},
        },
        repeats=args.repeats,
    )
    speed["end_to_end_mp4_to_jsonl"] = fps_end_to_end(clip, repeats=args.repeats)
    speed["tracking_speedup"] = speed["progressive_track"] / speed["progressive_no_track"]
    result["speed_fps"] = speed
    rows += [
        (
            "Progressive + tracking, detection on decoded 1280x720 frames",
            f"{speed['progressive_track']:.0f} frames/s",
            ">= 300",
        ),
        (
            "  the same, ego pair only (no lines beyond)",
            f"{speed['progressive_track_ego_only']:.0f} frames/s",
            "report",
        ),
        (
            "Progressive, every frame searched from scratch",
            f"{speed['progressive_no_track']:.0f} frames/s",
            "report",
        ),
        (
            "Tracking speed-up (chapter: 1.67 -> 2.72 frames/s, 1.63x)",
            f"{speed['tracking_speedup']:.2f}x",
            "report",
        ),
        (
            "Progressive + tracking, end to end mp4 -> JSON lines",
            f"{speed['end_to_end_mp4_to_jsonl']:.0f} frames/s",
            ">= 150",
        ),
        ("Basic (Canny + Hough), detection", f"{speed['basic']:.0f} frames/s", ">= 300"),
    ]

    print(f"\nclearlane lane benchmark ({result['machine']}, median of {args.repeats})\n")
    print("| measure | result | target |\n|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]} | {r[2]} |")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "lanes.json").write_text(json.dumps(result, indent=2))
    print(f"\nwrote {args.out / 'lanes.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
