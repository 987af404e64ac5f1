"""`--camera auto` on rainy footage: the view set up from frames that carry the rain (issue 13).

    python benchmarks/camera_rain.py [--data ../shared/data] [--seeds 2] [--quick]

A user's rainy clip is set up from its own rainy frames, and so is an outside judge's
rain drawn into image files. Rain streaks are line segments too, and they vote for the
vanishing point. For each image set and rain (our texture look and the chapter's streaks,
seeds 0 and 100 per frame), the view is set up from the rainy frames twice: as the
segments come (``estimate_camera``), and as ``--camera auto`` does it, with the rain taken
out of rainy frames first (``clearlane.runner.camera_for``). Each is compared with the view
set up from the same frames dry: the vanishing point's offset in degrees of yaw and pitch,
and the camera height's ratio.

- Chosen on: the Udacity test images and the P1 frames (our rain over them).
- Measured only: the TuSimple sample, where the labels also score the ego lanes
  (official rules) with the view set up from the rainy frames, the frames derained or
  not (``auto``), against the view set up from the dry frames.

Writes results/camera_rain.json.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from clearlane.camera.auto import estimate_camera
from clearlane.evaluate import evaluate_lanes, label_images
from clearlane.pipeline import LanePipeline
from clearlane.rain.model import synthesize
from clearlane.runner import RunOptions, camera_for
from common import parse_args

RAINS = [
    ("texture", "light"),
    ("texture", "moderate"),
    ("texture", "heavy"),
    ("streaks", "moderate"),
    ("streaks", "heavy"),
]


def rained(image: np.ndarray, look: str, preset: str, seed: int) -> np.ndarray:
    return synthesize(image, preset, look=look, seed=seed).rainy


def offsets(est, dry) -> dict:
    return {
        "yaw_deg": round(est.yaw_deg - dry.yaw_deg, 2),
        "pitch_deg": round(est.pitch_deg - dry.pitch_deg, 2),
        "height_ratio": round(est.height_m / dry.height_m, 3),
        "vp_inlier_share": round(est.vp_inlier_share, 3),
        "confidence": round(est.confidence, 3),
        "derained_frames": est.derained_frames,
    }


def worst(rows: list[dict]) -> float:
    return max(math.hypot(r["yaw_deg"], r["pitch_deg"]) for r in rows)


def main() -> None:
    def extra(ap):
        ap.add_argument("--seeds", type=int, default=2, help="rain seeds per set (0, 100, ...)")

    args = parse_args(__doc__, repeats=1, extra=extra)
    data: Path = args.data
    seeds = [100 * k for k in range(args.seeds)]
    options = RunOptions()

    def folder(p: Path) -> list[np.ndarray]:
        return [cv2.imread(str(f)) for f in sorted(p.glob("*.jpg"))]

    tu = data / "tusimple" / "sample512"
    labels = tu / "label_data.json"
    sets = {
        "udacity test_images (chosen on)": folder(data / "udacity/test_images"),
        "p1 test_images (chosen on)": folder(data / "udacity/p1/test_images"),
        # the labels' order: evaluate_lanes draws frame k's rain with seed + k too
        "tusimple sample (measured only)": next(iter(label_images(labels, tu).values())),
    }
    result: dict = {"rains": RAINS, "seeds": seeds, "sets": {}}
    for name, frames in sets.items():
        dry = estimate_camera(frames)
        entry = {"dry": dry.to_dict(), "as the segments come": {}, "rain taken out first": {}}
        for look, preset in RAINS:
            raw, cleared, secs = [], [], []
            for seed in seeds:
                wet = [rained(f, look, preset, seed + k) for k, f in enumerate(frames)]
                raw.append(offsets(estimate_camera(wet), dry))
                t0 = time.perf_counter()
                est = camera_for(options, name, images=wet)[1]
                secs.append(time.perf_counter() - t0)
                cleared.append(offsets(est, dry))
            key = f"{look} {preset}"
            entry["as the segments come"][key] = raw
            entry["rain taken out first"][key] = cleared
            entry.setdefault("setup_s", {})[key] = round(float(np.median(secs)), 2)
            print(
                f"{name:<34} {key:<18} worst vanishing-point offset: as they come "
                f"{worst(raw):5.1f} deg, rain out first {worst(cleared):5.1f} deg "
                f"(heights x{min(r['height_ratio'] for r in cleared):.2f}-"
                f"{max(r['height_ratio'] for r in cleared):.2f}; set-up {np.median(secs):.2f} s)",
                flush=True,
            )
        result["sets"][name] = entry

    # TuSimple's ego lanes, the view set up from the rainy frames (as a judge's files give it)
    images = sets["tusimple sample (measured only)"]
    lanes: dict = {}
    for look, preset in [("texture", "moderate"), ("texture", "heavy"), ("streaks", "heavy")]:
        row: dict = {}
        for seed in seeds:

            def add_rain(img, k, seed=seed, look=look, preset=preset):
                return rained(img, look, preset, seed + k)

            wet = [add_rain(f, k) for k, f in enumerate(images)]
            views = {
                "view from the dry frames": estimate_camera(images).profile,
                "view from the rainy frames, as the segments come": estimate_camera(wet).profile,
                "view from the rainy frames, rain out first": camera_for(
                    options, "tusimple", images=wet
                )[0],
            }
            for view, profile in views.items():
                for derain in ("none", "auto"):
                    pipe = LanePipeline(profile, track=False, derain=derain)
                    s = evaluate_lanes(labels, tu, pipe, transform=add_rain).summary()
                    row.setdefault(f"{view}, derain {derain}", []).append(
                        s["ego_lanes"]["accuracy"]
                    )
        lanes[f"{look} {preset}"] = {k: float(np.mean(v)) for k, v in row.items()}
        print(f"tusimple ego lanes, {look} {preset} (mean of {len(seeds)} seeds):", flush=True)
        for k, v in lanes[f"{look} {preset}"].items():
            print(f"  {k:<62} {v:.3f}", flush=True)
    result["tusimple_ego_lanes"] = lanes
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "camera_rain.json").write_text(json.dumps(result, indent=2) + "\n")
    print(f"-> {args.out / 'camera_rain.json'}", file=sys.stderr)


if __name__ == "__main__":
    main()
