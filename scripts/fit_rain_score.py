"""Fit the ``--derain auto`` rain score (clearlane.rain.score) and write its coefficients.

Training data: clean Udacity road frames (../shared/data/udacity; clips, test images,
project-1 frames), every frame twice: as it is (label 0, with brightness, sensor-noise and
JPEG-recompression jitter so that noise is not mistaken for rain) and with synthetic rain
(label 1) from a random preset with jittered density and angle. No evaluation set (Rain12,
Rain100H, TuSimple, real-rain) is read here; benchmarks/rain_lanes.py measures the score on
those.

    python scripts/fit_rain_score.py [--data DIR] [-o src/clearlane/data/rain_score.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from clearlane.rain.dataset import load_clean_frames
from clearlane.rain.model import PRESETS, preset, synthesize
from clearlane.rain.score import FEATURES, fit_logistic, rain_features


def jitter_clean(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    out = img.astype(np.float32) * rng.uniform(0.7, 1.2) + rng.uniform(-20, 20)
    if rng.random() < 0.5:  # sharper, more textured cameras than Udacity's
        blur = cv2.GaussianBlur(out, (0, 0), 1.5)
        out = out + rng.uniform(0.5, 2.0) * (out - blur)
    if rng.random() < 0.5:
        out += rng.normal(0, rng.uniform(1, 4), out.shape)
    out = np.clip(out, 0, 255).astype(np.uint8)
    if rng.random() < 0.5:
        q = int(rng.integers(30, 90))
        out = cv2.imdecode(cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, q])[1], 1)
    return out


def thick_rain(img: np.ndarray, params, rng: np.random.Generator) -> np.ndarray:
    """Rain rendered on a smaller copy and enlarged: wider, softer streaks, as close-up or
    motion-blurred real rain looks (the presets alone draw thin ones)."""
    h, w = img.shape[:2]
    k = float(rng.uniform(0.3, 0.7))
    small = cv2.resize(img, (round(w * k), round(h * k)), interpolation=cv2.INTER_AREA)
    s = synthesize(small, params, rng=rng)
    layer = cv2.resize(s.rainy.astype(np.float32) - small, (w, h), interpolation=cv2.INTER_LINEAR)
    return np.clip(img + layer, 0, 255).astype(np.uint8)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=Path("../shared/data/udacity"))
    ap.add_argument("-o", "--output", type=Path, default=Path("src/clearlane/data/rain_score.json"))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    d = args.data
    sources = [d / "clips", d / "test_images", d / "p1" / "test_images", d / "p1" / "test_videos"]
    frames = load_clean_frames([s for s in sources if s.exists()], video_stride=3, max_frames=400)
    rng = np.random.default_rng(args.seed)
    names = list(PRESETS)
    x, y = [], []
    for img in tqdm(frames, desc="frames", unit="frame"):
        x.append(rain_features(jitter_clean(img, rng)))
        y.append(0)
        name = names[int(rng.integers(len(names)))]
        base = PRESETS[name]
        p = preset(
            name,
            density=base.density * float(rng.uniform(0.6, 1.4)),
            angle_deg=float(np.clip(base.angle_deg + rng.uniform(-25, 25), -60, 60)),
        )
        rainy = thick_rain(img, p, rng) if rng.random() < 0.5 else synthesize(img, p, rng=rng).rainy
        x.append(rain_features(jitter_clean(rainy, rng) if rng.random() < 0.5 else rainy))
        y.append(1)
    x, y = np.array(x), np.array(y)
    mean, std, w, b = fit_logistic(x, y)
    z = (x - mean) / std
    p = 1 / (1 + np.exp(-(z @ w + b)))
    acc = float(((p >= 0.5) == y).mean())
    out = {
        "features": list(FEATURES),
        "mean": mean.tolist(),
        "std": std.tolist(),
        "weights": w.tolist(),
        "bias": b,
        "threshold": 0.5,
        "info": {
            "fitted_on": "clean Udacity frames (jittered) vs the same with synthetic rain, "
            "presets " + ", ".join(names),
            "frames": len(frames),
            "train_accuracy": round(acc, 4),
            "script": "scripts/fit_rain_score.py",
        },
    }
    args.output.write_text(json.dumps(out, indent=2) + "\n")
    print(f"{len(frames)} frames, training accuracy {acc:.4f} -> {args.output}")
    for name, wi in zip(FEATURES, w):
        print(f"  {name:<20} {wi:+.3f}")


if __name__ == "__main__":
    main()
