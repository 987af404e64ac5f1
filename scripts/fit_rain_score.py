"""Fit the ``--derain auto`` rain score (clearlane.rain.score) and write its coefficients.

Training data: the dry photographs of ``../shared/data/clean/`` (959 driving frames from
other cameras and cities, urban and natural scenes; never the Udacity frames, the
evaluation sets or the real-rain clips, which benchmarks/rain_score.py measures on). Every
photograph counts twice: dry (label 0), with brightness, sharpening, sensor-noise and JPEG
jitter and the mix's scene looks (wet road, motion blur, low light) so that none of them
is taken for rain; and rainy (label 1), with a random draw of the look mix
(clearlane.rain.looks.LookMix) that always holds streaks or streak texture. ``--exclude-look``
leaves one look out, so that the benchmark can score it on rain it was not fitted on.

    python scripts/fit_rain_score.py [--data DIR] [--exclude-look texture] [-o FILE]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from tqdm import tqdm

from clearlane.rain.dataset import load_clean_frames
from clearlane.rain.looks import SCENE_LOOKS, LookMix, apply_looks, camera_jitter
from clearlane.rain.score import FEATURES, fit_logistic, rain_features


def to_uint8(img: np.ndarray) -> np.ndarray:
    return np.round(np.clip(img, 0, 1) * 255).astype(np.uint8)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=Path("../shared/data/clean"))
    ap.add_argument("-o", "--output", type=Path, default=Path("src/clearlane/data/rain_score.json"))
    ap.add_argument("--exclude-look", action="append", default=[], help="a look never drawn")
    ap.add_argument("--repeats", type=int, default=2, help="rainy versions per photograph")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    frames = load_clean_frames([args.data], max_frames=5000)
    rng = np.random.default_rng(args.seed)
    mix = LookMix(exclude=tuple(args.exclude_look))
    scene_only = LookMix(
        probabilities=tuple((n, p) for n, p in mix.probabilities if n in SCENE_LOOKS)
    )
    x, y = [], []
    for img in tqdm(frames, desc="photographs", unit="img"):
        f = img.astype(np.float32) / 255
        for _ in range(args.repeats):
            looks = scene_only.draw(rng)  # no primary rain: the mix has none to add
            dry, _ = apply_looks(f, looks, rng) if looks else (f, f)
            x.append(rain_features(camera_jitter(to_uint8(dry), rng)))
            y.append(0)
            rainy, _ = apply_looks(f, mix.draw(rng), rng)
            rainy = to_uint8(rainy)
            x.append(rain_features(camera_jitter(rainy, rng) if rng.random() < 0.5 else rainy))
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
            "fitted_on": f"{args.data} (dry, jittered, scene looks) vs the same with the look mix",
            "looks": list(mix.names),
            "excluded_looks": list(args.exclude_look),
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
