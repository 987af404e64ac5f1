"""`--camera auto` on cameras nobody calibrated: random cameras, exact ground truth (issue 13).

    python benchmarks/camera_sweep.py [--cameras 24] [--frames 10] [--seed 0]

Each camera is drawn at random (seeded): image size (16:9 and 4:3, 640 to 1920 px wide),
horizontal field of view 45-95 degrees, pitch 0.5-7 degrees down, yaw -4..4 degrees,
height 1.1-3.3 m (a car to a bus cab), a bonnet in the bottom 0-12 % of the frame for half
of them, lane width 3.0-3.9 m, the lines one lane further out or not, and night (the
low-light look's gain and tone curve, moderate or heavy, without its sensor noise) for a
quarter of them. A straight road is rendered through it (``clearlane.camera.synthetic``:
the car moves 1.5 m a frame), the view is set up from those frames alone with nothing
given (the focal length assumed, as for a user's footage), and each frame's ego lanes are
scored against the exact lines with the TuSimple rules (``clearlane eval lanes --camera
auto``) on 56 rows from 50 m ahead to the frame's bottom (the bonnet's rows hold no line).
Also: the estimate's pitch, yaw and height against the truth (with the focal length
unknown, pitch and height absorb its error).

``--curves`` bends half the roads (radius 250-2000 m, either way). ``--lens`` also rolls
each camera up to 3 degrees and gives half of them a wide lens's barrel distortion (k1
-0.05..-0.3, no stronger than the model allows over the frame), as dashcams and phones
have; the view set up assumes an ideal pinhole, so this measures what that assumption
costs. ``--clutter`` adds what real roads have (worn paint, shadow bands, dark sealed
cracks, lighter concrete, a car ahead), drawn per camera.

``--night`` films every road at night by headlights instead: low beams that light the
road to 15-35 m and fade beyond, a faint ambient light, street lamps and oncoming
headlights as glows, the sensor's noise, and JPEG compression (a dashcam's frames); the
camera's other draws stay those of a plain run.

``--oracle`` also scores each camera through its true pinhole view (the focal length,
pitch, yaw, height and bonnet it was rendered with, the view laid out as the set-up lays
its own): what the detector does with a perfect set-up, so that a camera's loss splits
into the set-up's share and the detector's.

Seed 0 was looked at while fixing what it showed (session 15: lines drawn onto the
bonnet, high cameras over narrow lanes read at half height); seed 1 was measured only,
before and after.

Writes results/camera_sweep_seedN[_lens][_curves][_clutter].json.
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
import time
from dataclasses import fields
from pathlib import Path

import cv2
import numpy as np

from clearlane.camera.auto import estimate_camera
from clearlane.camera.synthetic import SyntheticRoad, max_barrel_k1
from clearlane.errors import ClearlaneError
from clearlane.evaluate import evaluate_lanes
from clearlane.io.writers import write_image
from clearlane.pipeline import LanePipeline
from clearlane.rain.looks import look_preset
from common import parse_args

MAX_AHEAD_M = 50.0
SIZES = [(640, 360), (960, 540), (1280, 720), (1920, 1080), (640, 480), (1024, 768)]


def draw_camera(rng: np.random.Generator) -> dict:
    w, h = SIZES[int(rng.integers(len(SIZES)))]
    hfov = float(rng.uniform(45, 95))
    return {
        "size": [w, h],
        "hfov_deg": round(hfov, 1),
        "focal_px": round(w / 2 / math.tan(math.radians(hfov) / 2), 1),
        "pitch_deg": round(float(rng.uniform(0.5, 7.0)), 2),
        "yaw_deg": round(float(rng.uniform(-4.0, 4.0)), 2),
        "height_m": round(float(math.exp(rng.uniform(math.log(1.1), math.log(3.3)))), 2),
        "hood_px": int(rng.uniform(0.03, 0.12) * h) if rng.random() < 0.5 else 0,
        "lane_width_m": round(float(rng.uniform(3.0, 3.9)), 2),
        "outer_lines": bool(rng.random() < 0.5),
        "night": (["moderate", "heavy"][int(rng.integers(2))] if rng.random() < 0.25 else None),
        "roll_deg": 0.0,
        "k1": 0.0,
        "curvature_per_m": 0.0,
    }


def draw_lens(rng: np.random.Generator, cam: dict) -> dict:
    """``--lens``: a camera mounted a little askew, and for half of them a wide lens's
    barrel distortion (dashcams and phones; OpenCV's k1), no stronger than the model
    allows over the frame (``max_barrel_k1``: about -0.1 at 85 degrees)."""
    limit = max_barrel_k1(tuple(cam["size"]), cam["focal_px"])
    k1 = max(float(rng.uniform(-0.3, -0.05)), 0.95 * limit)
    return {
        "roll_deg": round(float(rng.uniform(-3.0, 3.0)), 2),
        "k1": round(k1, 3) if rng.random() < 0.5 else 0.0,
    }


def draw_curve(rng: np.random.Generator) -> dict:
    """``--curves``: half the roads bend, radius 250-2000 m either way (highway curves)."""
    if rng.random() < 0.5:
        return {"curvature_per_m": 0.0}
    radius = float(math.exp(rng.uniform(math.log(250), math.log(2000))))
    return {"curvature_per_m": round(float(rng.choice([-1, 1])) / radius, 6)}


def scene(cam: dict) -> SyntheticRoad:
    keys = {f.name for f in fields(SyntheticRoad)}
    return SyntheticRoad(**{k: tuple(v) if k == "size" else v for k, v in cam.items() if k in keys})


def render(cam: dict, n: int, seed: int) -> list[np.ndarray]:
    road = scene(cam)
    frames = [road.render(frame=i, seed=seed) for i in range(n)]
    if cam["night"]:
        night = look_preset("low_light", cam["night"])
        rng = np.random.default_rng(seed)
        frames = [
            np.round(night.apply(f.astype(np.float32) / 255, rng)[0] * 255)
            .clip(0, 255)
            .astype(np.uint8)
            for f in frames
        ]
    return frames


def headlit(frames: list[np.ndarray], cam: dict, rng: np.random.Generator) -> list[np.ndarray]:
    """``--night``: the frames as a dashcam films that road by its own low beams.

    Light on the road falls off as 1 / (1 + (Y / reach)^2) ahead and as a Gaussian sideways
    that widens with distance (the beam's cone, aimed a little right, as right-hand traffic
    dips); everything else gets a faint ambient light. Lamps and oncoming headlights are
    added as glows, then shot-like sensor noise (our low-light look's) and JPEG at 60-90.
    The lens's distortion is ignored in the light's layout (the frames keep it)."""
    w, h = cam["size"]
    inv = np.linalg.inv(scene(cam).road_to_image())
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    q = np.tensordot(inv, np.stack([u, v, np.ones_like(u)]), axes=1)
    ahead = q[2] > 1e-9
    y_m = np.where(ahead, q[1] / np.where(ahead, q[2], 1), np.inf)
    x_m = np.where(ahead, q[0] / np.where(ahead, q[2], 1), 0)
    reach = float(rng.uniform(15, 35))
    spread = 1.5 + 0.35 * np.minimum(y_m, 200)
    beam = np.where(
        ahead, np.exp(-0.5 * ((x_m - 0.8) / spread) ** 2) / (1 + (y_m / reach) ** 2), 0.0
    )
    ambient = float(rng.uniform(0.03, 0.12))
    light = (ambient + float(rng.uniform(0.9, 1.4)) * beam).astype(np.float32)[..., None]
    horizon = float(np.clip(road_row(cam, 1e4), 0, h - 1))
    glow = np.zeros((h, w), np.float32)
    for _ in range(int(rng.integers(2, 7))):  # lamps above the road, headlights on it
        cx, cy = float(rng.uniform(0, w)), horizon + float(rng.uniform(-0.25, 0.04)) * h
        r = float(rng.uniform(0.005, 0.02)) * w
        glow += float(rng.uniform(0.5, 1.0)) * np.exp(
            -((u - cx) ** 2 + (v - cy) ** 2) / (2 * r * r)
        )
    noise = look_preset("low_light", "moderate", noise=float(rng.uniform(0.01, 0.03)))
    out = []
    for f in frames:
        img = f.astype(np.float32) / 255 * light + glow[..., None]
        img = noise.sensor_noise(np.clip(img, 0, 1), rng)
        img = np.round(np.clip(img, 0, 1) * 255).astype(np.uint8)
        _, jpg = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(rng.integers(60, 91))])
        out.append(cv2.imdecode(jpg, cv2.IMREAD_COLOR))
    return out


def road_row(cam: dict, ahead_m: float) -> float:
    """The image row where the road straight ahead is ``ahead_m`` away."""
    p = scene(cam).road_to_image() @ np.array([0.0, ahead_m, 1.0])
    return float(p[1] / p[2])


def labels_for(cam: dict, frames: list[np.ndarray], root: Path) -> Path:
    """Frames as PNGs and their exact ego lines as a TuSimple label file under ``root``."""
    h = cam["size"][1]
    # 56 rows as TuSimple's (every 10 px of 720), from where the road is MAX_AHEAD_M ahead
    # to the frame's bottom: how far a labeller follows a line is a convention, not a fact
    top = road_row(cam, MAX_AHEAD_M)
    rows = np.unique(np.round(np.linspace(top, h - 1, 56)).astype(int))
    lanes = scene(cam).ego_lines_at_rows(rows, max_ahead_m=MAX_AHEAD_M)
    lines = []
    for i, f in enumerate(frames):
        write_image(root / f"{i:03d}.png", f)
        lines.append(
            json.dumps(
                {
                    "raw_file": f"{i:03d}.png",
                    "lanes": [[round(c, 1) for c in lane] for lane in lanes],
                    "h_samples": rows.tolist(),
                }
            )
        )
    path = root / "labels.json"
    path.write_text("\n".join(lines) + "\n")
    return path


def score(cam: dict, frames: list[np.ndarray], *profiles) -> list[dict]:
    """``eval lanes`` summaries of the frames against their exact lines, one per profile
    (the labels written once)."""
    with tempfile.TemporaryDirectory() as tmp:
        labels = labels_for(cam, frames, Path(tmp))
        return [
            evaluate_lanes(labels, tmp, LanePipeline(p, track=False)).summary() for p in profiles
        ]


def main() -> None:
    def extra(ap):
        ap.add_argument("--cameras", type=int, default=24, help="random cameras")
        ap.add_argument("--frames", type=int, default=10, help="frames per camera")
        ap.add_argument("--seed", type=int, default=0)
        ap.add_argument(
            "--curves", action="store_true", help="half the roads bend (radius 250-2000 m)"
        )
        ap.add_argument(
            "--clutter",
            action="store_true",
            help="worn paint, shadows, cracks, concrete and a car ahead (SyntheticRoad.clutter)",
        )
        ap.add_argument(
            "--night",
            action="store_true",
            help="every road at night by headlights, with lamps, sensor noise and JPEG",
        )
        ap.add_argument(
            "--oracle",
            action="store_true",
            help="also score through each camera's true pinhole view (set-up vs detector)",
        )
        ap.add_argument(
            "--lens",
            action="store_true",
            help="cameras rolled up to 3 degrees, half with barrel distortion (k1 -0.05..-0.3)",
        )

    args = parse_args(__doc__, repeats=1, extra=extra)
    rng = np.random.default_rng(args.seed)
    rows = []
    for k in range(args.cameras):
        cam = draw_camera(rng)
        if args.lens:  # its own stream: the cameras' other draws stay those of a plain run
            cam.update(draw_lens(np.random.default_rng([args.seed, k, 1]), cam))
        if args.curves:
            cam.update(draw_curve(np.random.default_rng([args.seed, k, 2])))
        cam["clutter"] = args.clutter
        if args.night:  # headlights replace the plain run's dimmed quarter
            cam["night"] = None
        frames = render(cam, args.frames, seed=args.seed * 1000 + k)
        if args.night:
            frames = headlit(frames, cam, np.random.default_rng([args.seed, k, 3]))
            cam["night"] = "headlights"
        t0 = time.perf_counter()
        try:
            est = estimate_camera(frames)
        except ClearlaneError as e:
            row = {"camera": cam, "error": str(e), "ego_accuracy": 0.0, "found_rate": 0.0}
            if args.oracle:
                (true,) = score(cam, frames, scene(cam).true_profile())
                row["true_view_ego_accuracy"] = true["ego_lanes"]["accuracy"]
            rows.append(row)
            print(f"{k:>2} {cam}: set-up failed: {e}", flush=True)
            continue
        setup_s = time.perf_counter() - t0
        views = [est.profile] + ([scene(cam).true_profile()] if args.oracle else [])
        s, *true = score(cam, frames, *views)
        row = {
            "camera": cam,
            "ego_accuracy": s["ego_lanes"]["accuracy"],
            "found_rate": s["found_rate"],
            "estimate": {
                "pitch_deg": round(est.pitch_deg, 2),
                "yaw_deg": round(est.yaw_deg, 2),
                "height_m": round(est.height_m, 2),
                "focal_px": round(est.focal_px, 1),
                "confidence": round(est.confidence, 2),
            },
            "setup_s": round(setup_s, 2),
        }
        if args.oracle:
            row["true_view_ego_accuracy"] = true[0]["ego_lanes"]["accuracy"]
        rows.append(row)
        print(
            f"{k:>2} {cam['size'][0]}x{cam['size'][1]} hfov {cam['hfov_deg']:5.1f} "
            f"pitch {cam['pitch_deg']:4.1f}->{est.pitch_deg:4.1f} "
            f"yaw {cam['yaw_deg']:5.1f}->{est.yaw_deg:5.1f} "
            f"height {cam['height_m']:4.2f}->{est.height_m:4.2f} hood {cam['hood_px']:>3} "
            f"lane {cam['lane_width_m']:.2f} outer {cam['outer_lines']!s:<5} "
            f"night {cam['night'] or '-':<8} roll {cam['roll_deg']:5.1f} k1 {cam['k1']:6.3f} "
            f"| ego {row['ego_accuracy']:.3f} "
            f"found {row['found_rate']:.2f} conf {est.confidence:.2f}"
            + (f" | true view {row['true_view_ego_accuracy']:.3f}" if args.oracle else ""),
            flush=True,
        )
    acc = [r["ego_accuracy"] for r in rows]
    summary = {
        "cameras": len(rows),
        "frames_per_camera": args.frames,
        "seed": args.seed,
        "ego_accuracy_mean": float(np.mean(acc)),
        "ego_accuracy_median": float(np.median(acc)),
        "cameras_under_0.9": int(sum(a < 0.9 for a in acc)),
        "setup_failed": int(sum("error" in r for r in rows)),
        "lens": args.lens,
        "curves": args.curves,
        "clutter": args.clutter,
        "night": args.night,
    }
    if args.oracle:
        true_acc = [r["true_view_ego_accuracy"] for r in rows]
        summary["true_view_ego_accuracy_mean"] = float(np.mean(true_acc))
        summary["true_view_cameras_under_0.9"] = int(sum(a < 0.9 for a in true_acc))
    print(json.dumps(summary, indent=2))
    args.out.mkdir(parents=True, exist_ok=True)
    tags = "".join(
        f"_{t}" for t in ("lens", "curves", "clutter", "night", "oracle") if getattr(args, t)
    )
    path = args.out / f"camera_sweep_seed{args.seed}{tags}.json"
    path.write_text(json.dumps({"summary": summary, "rows": rows}, indent=2) + "\n")
    print(f"-> {path}", file=sys.stderr)


if __name__ == "__main__":
    main()
