"""`--camera auto` against the hand-made profiles (issue 13).

    python benchmarks/camera_auto.py [--data ../shared/data] [--repeats 3]

- The TuSimple sample: ego-lane accuracy (official rules) with the view set up from the 10
  labelled frames alone (the labels are only scored), against the bundled ``tusimple``
  profile, which was derived from those labels.
- The Udacity clips (tracked) and the 8 test images: share of frames with both lanes,
  median lane width, and offset jitter (median and 95th percentile of the frame-to-frame
  change, cm), against the calibrated ``udacity`` profile.
- The real-rain highway clip and the P1 clip (other cameras), no flags: the same figures.
- How much of a TuSimple difference is noise: ``auto`` set up ten times, each without one
  of the frames (all ten scored), and the bundled profile rebuilt ten times with its road
  points moved by under a pixel at the sample's size. Mean, min and max of each.
- The set-up cost per clip, as ``--camera auto`` runs it (sampling the frames, their rain
  scores, the estimate), median of ``--repeats``.

Nothing here was fitted to these sets; the method's constants (60 degree field of view, a
30 m view, 12 sample frames) were chosen on the synthetic roads of the tests and checked
on the clips below, which makes the clips less than a clean hold-out: see docs/benchmarks.md.

Writes results/camera_auto.json.
"""

from __future__ import annotations

import json
import statistics
import sys
import time

import numpy as np

from clearlane.camera.auto import estimate_camera
from clearlane.camera.profile import CameraProfile, profile_from_road_points
from clearlane.evaluate import evaluate_lanes, label_images
from clearlane.io.sources import iter_frames
from clearlane.pipeline import LanePipeline
from clearlane.runner import RunOptions, camera_for
from common import parse_args


def clip_figures(frames, profile, *, track: bool) -> dict:
    pipe = LanePipeline(profile, track=track)
    res = [r.lanes for r in pipe.run(frames)]
    widths = [ln.width_m for ln in res if ln.found and ln.width_m is not None]
    off = np.array([ln.offset_m if ln.found else np.nan for ln in res], float)
    d = np.abs(np.diff(off))
    d = d[np.isfinite(d)] * 100
    return {
        "frames": len(res),
        "found_rate": float(np.mean([ln.found for ln in res])),
        "median_width_m": float(np.median(widths)) if widths else None,
        "jitter_cm_median": float(np.median(d)) if d.size else None,
        "jitter_cm_p95": float(np.percentile(d, 95)) if d.size else None,
    }


def setup(source, repeats: int):
    """As ``--camera auto`` sets a clip up (its rain scores included), median seconds."""
    times, est = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        est = camera_for(RunOptions(), source)[1]
        times.append(time.perf_counter() - t0)
    return est, statistics.median(times)


def main() -> None:
    args = parse_args(__doc__, repeats=3)
    data = args.data
    result: dict = {}
    tu = data / "tusimple" / "sample512"
    t0 = time.perf_counter()
    est = estimate_camera(next(iter(label_images(tu / "label_data.json", tu).values())))
    setup_s = time.perf_counter() - t0
    labels = tu / "label_data.json"

    def ego(profile) -> dict:
        return evaluate_lanes(labels, tu, LanePipeline(profile, track=False)).summary()

    def spread(profiles) -> dict:
        acc = [ego(p)["ego_lanes"]["accuracy"] for p in profiles]
        return {
            "ego_accuracy_mean": float(np.mean(acc)),
            "ego_accuracy_min": float(np.min(acc)),
            "ego_accuracy_max": float(np.max(acc)),
            "ego_accuracy_each": [round(v, 4) for v in acc],
        }

    row = {}
    for name, prof in (("auto", est.profile), ("tusimple (bundled)", "tusimple")):
        s = ego(prof)
        row[name] = {
            "ego_accuracy": s["ego_lanes"]["accuracy"],
            "all_accuracy": s["all_lanes"]["accuracy"],
            "ego_fp": s["ego_lanes"]["fp"],
        }
    # Ten frames decide 0.02-0.04 of accuracy per frame, and a view one row different
    # flips single frames: the set-up's spread shows how much of a difference is noise.
    # Each set-up here leaves one labelled frame out of the estimate (all ten are scored).
    images = next(iter(label_images(labels, tu).values()))  # one camera
    row["auto, set up without one frame"] = loo = spread(
        estimate_camera(images[:k] + images[k + 1 :]).profile for k in range(len(images))
    )
    # The same yardstick for the hand-made profile: its four road points (1280x720 px,
    # from the median labelled lines) each moved by up to 2 px near and 1 px far, 0.8 and
    # 0.4 px at the sample's 512 px: what a hand-made view could as well have been.
    bundled = CameraProfile.load("tusimple")
    pts = np.asarray(bundled.notes["road_points_px"], float)
    rng = np.random.default_rng(0)

    def moved_profile():
        d = np.zeros_like(pts)
        d[:, 0] = rng.uniform(-1, 1, 4) * np.array([2.0, 1.0, 1.0, 2.0])
        return profile_from_road_points(bundled.calibration, pts + d, name="tusimple-moved")

    row["tusimple (bundled), road points moved <= 2 px"] = moved = spread(
        moved_profile() for _ in range(10)
    )
    result["tusimple"] = {"setup_s": setup_s, "estimate": est.to_dict(), **row}
    print(
        f"tusimple: auto {row['auto']['ego_accuracy']:.4f}  bundled "
        f"{row['tusimple (bundled)']['ego_accuracy']:.4f}  auto set up without one frame "
        f"{loo['ego_accuracy_mean']:.4f} ({loo['ego_accuracy_min']:.4f}-"
        f"{loo['ego_accuracy_max']:.4f})  bundled, points moved {moved['ego_accuracy_mean']:.4f} "
        f"({moved['ego_accuracy_min']:.4f}-{moved['ego_accuracy_max']:.4f})",
        file=sys.stderr,
    )

    clips = {
        "udacity project_video_short": (data / "udacity/clips/project_video_short.mp4", "udacity"),
        "udacity project_video_shadow": (
            data / "udacity/clips/project_video_shadow.mp4",
            "udacity",
        ),
        "udacity test_images": (data / "udacity/test_images", "udacity"),
        "p1 solidWhiteRight": (data / "udacity/p1/test_videos/solidWhiteRight.mp4", None),
        "rainy_highway": (data / "real-rain/rainy_highway.mp4", None),
    }
    for name, (src, own) in clips.items():
        est, secs = setup(src, args.repeats)
        video = src.suffix == ".mp4"
        frames = [f for f in iter_frames(src)]
        entry = {"setup_s": secs, "estimate": est.to_dict()}
        entry["auto"] = clip_figures(frames, est.profile, track=video)
        if own:
            entry[own] = clip_figures(frames, own, track=video)
        result[name] = entry
        a = entry["auto"]
        line = (
            f"{name:<30} setup {secs:.2f} s  found {a['found_rate']:.3f}  width "
            f"{a['median_width_m']:.2f} m  jitter {a['jitter_cm_median'] or 0:.2f}/"
            f"{a['jitter_cm_p95'] or 0:.2f} cm"
        )
        if own:
            c = entry[own]
            line += (
                f"  | {own}: found {c['found_rate']:.3f} width {c['median_width_m']:.2f} "
                f"jitter {c['jitter_cm_median'] or 0:.2f}/{c['jitter_cm_p95'] or 0:.2f}"
            )
        print(line)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "camera_auto.json").write_text(json.dumps(result, indent=2) + "\n")
    print(f"-> {args.out / 'camera_auto.json'}", file=sys.stderr)


if __name__ == "__main__":
    main()
