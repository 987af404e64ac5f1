"""Rebuild the bundled camera profiles from ../shared/data (run from the repo root).

    python scripts/make_profiles.py [--data ../shared/data]

udacity: calibrated from udacity/camera_cal (9x6 boards); the view from four points on the
lane lines of test_images/straight_lines1.jpg (found with the basic detector's Hough step on
that frame, then rounded), lane width 3.66 m (12 ft, US interstate).

tusimple: no chessboards exist for that camera, so it is an ideal pinhole at 1280x720 with an
*assumed* focal length (1000 px, about 65 deg horizontal field of view; only the along-road
metric scale, hence curvature, depends on it). The view comes from the labelled lane
geometry of tusimple/sample512: the two ego lines of each frame (scaled back from 0.4) are
fitted as straight lines; their median gives four road points. This uses labels of the
evaluation frames for the camera's geometry only, never for any detector parameter.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from clearlane.camera.calibration import Calibration, calibrate_camera, list_images
from clearlane.camera.profile import profile_from_road_points
from clearlane.metrics.tusimple import ego_lane_indices

OUT = Path(__file__).resolve().parents[1] / "src" / "clearlane" / "data" / "profiles"


def udacity(data: Path) -> None:
    report = calibrate_camera(list_images(data / "udacity" / "camera_cal"), pattern=(9, 6))
    cal = report.calibration
    points = [[204, 719], [583, 460], [700, 460], [1120, 719]]
    prof = profile_from_road_points(
        cal,
        np.array(points, float),
        name="udacity",
        notes={
            "source": "udacity/camera_cal (9x6), road points on straight_lines1.jpg",
            "skipped_boards": [Path(s).name for s in report.skipped],
        },
    )
    prof.save(OUT / "udacity.json")
    print(
        f"udacity: rms {cal.rms_px:.3f} px from {cal.boards_used} boards, "
        f"view {prof.notes['view_width_m']} x {prof.notes['view_length_m']} m"
    )


def tusimple(data: Path) -> None:
    root = data / "tusimple" / "sample512"
    scale = 1 / 0.4
    near_y, far_y = 710.0, 295.0
    lines = {"left": [], "right": []}
    for line in (root / "label_data.json").read_text().splitlines():
        rec = json.loads(line)
        ys = np.asarray(rec["h_samples"], float) * scale
        lanes = [np.asarray(x, float) * scale for x in rec["lanes"]]
        li, ri = ego_lane_indices(lanes, ys, image_width=1280)
        for side, i in (("left", li), ("right", ri)):
            if i is None:
                continue
            ok = lanes[i] >= 0
            m, q = np.polyfit(ys[ok], lanes[i][ok], 1)
            lines[side].append((m * near_y + q, m * far_y + q))
    left, right = np.median(lines["left"], axis=0), np.median(lines["right"], axis=0)
    points = [[left[0], near_y], [left[1], far_y], [right[1], far_y], [right[0], near_y]]
    cal = Calibration.ideal((1280, 720), focal_px=1000.0)
    prof = profile_from_road_points(
        cal,
        np.array(points),
        name="tusimple",
        notes={
            "source": "ideal pinhole, focal 1000 px ASSUMED; view from median ego-lane "
            "lines of tusimple/sample512 labels (x2.5)",
            "frames": len(lines["left"]),
        },
    )
    prof.save(OUT / "tusimple.json")
    print(
        f"tusimple: road points {np.round(points, 1).tolist()}, "
        f"view {prof.notes['view_width_m']} x {prof.notes['view_length_m']} m"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--data", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "data"
    )
    args = ap.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    udacity(args.data)
    tusimple(args.data)


if __name__ == "__main__":
    main()
