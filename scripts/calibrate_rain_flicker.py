"""Choose the rain flicker's numbers (clearlane.rain.score.RainFlicker) on our own pairs.

Pairs of frames are rendered from the dry photographs of ``../shared/data/clean/`` (never
an evaluation set or a real-rain clip: benchmarks/rain_score.py measures on those). The
second frame of a pair is the first moved on as a driving camera moves it (a zoom of
0.3-2 % about a point near the middle, a shift of up to 3 px), both carry the same scene
looks (wet road, motion blur, low light) and each its own camera jitter (exposure,
sharpening, noise, JPEG). A rainy pair adds one draw of the look mix to both frames, the
same looks rendered with a fresh seed in each (a streak lives for one exposure), at
5-100 % of its contrast (log-uniform). With ``--clips DIR``, pairs of consecutive frames
of the dry clips there (every 5th frame and the next; our own footage, e.g. the Udacity
clips) are dry pairs too, by day and at night (10 % light, 8 levels of fresh noise).
Prints and writes the percentiles of the rain layers' correlation, of the structure of
their change and of the single-frame score's logit on dry pairs, and the share of pairs
each rule calls rainy by how many grey levels the rain adds.

    python scripts/calibrate_rain_flicker.py [--data DIR] [--clips DIR] [--pairs 160]
        [--clip-gaps 1 2 3] [--flow fast|medium] [-o FILE.json]

The shipped numbers: ``max_correlation`` 0.6 (about the 2nd percentile of dry pairs when
it was the only cue), ``min_structure`` 0.22 and ``min_logit`` -4 (about their median).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from clearlane.io.sources import iter_frames
from clearlane.rain.dataset import load_clean_frames
from clearlane.rain.looks import SCENE_LOOKS, LookMix, apply_looks, camera_jitter, night_sensor
from clearlane.rain.score import RainFlicker, default_scorer

LEVEL_BINS = ((0, 2), (2, 5), (5, 10), (10, 300))


def moved_on(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    h, w = img.shape[:2]
    s = 1 + rng.uniform(0.003, 0.02)
    cx, cy = rng.uniform(0.3, 0.7) * w, rng.uniform(0.3, 0.6) * h
    m = np.float32(
        [[s, 0, (1 - s) * cx + rng.uniform(-3, 3)], [0, s, (1 - s) * cy + rng.uniform(-2, 2)]]
    )
    return cv2.warpAffine(img, m, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)


def u8(f: np.ndarray) -> np.ndarray:
    return np.round(np.clip(f, 0, 1) * 255).astype(np.uint8)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=Path("../shared/data/clean"))
    ap.add_argument(
        "--pairs", type=int, default=160, help="photographs drawn (one dry, one rainy pair each)"
    )
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--clips", type=Path, help="a folder of dry .mp4 clips of our own")
    ap.add_argument(
        "--clip-gaps",
        type=int,
        nargs="+",
        default=[1],
        help="frames between a clip pair's two frames (2: as the clip thinned to half its "
        "rate; a 25 frames/s clip at gap 2 is 12.5 frames/s footage)",
    )
    ap.add_argument("--flow", default="fast", choices=sorted(RainFlicker.FLOW_PRESETS))
    ap.add_argument("-o", "--output", type=Path, help="write the figures as JSON here")
    args = ap.parse_args()
    frames = load_clean_frames([args.data], max_frames=5000)
    rng = np.random.default_rng(args.seed)
    pick = rng.choice(len(frames), min(args.pairs, len(frames)), replace=False)
    mix = LookMix()
    scene = LookMix(probabilities=tuple((n, p) for n, p in mix.probabilities if n in SCENE_LOOKS))
    flicker, scorer = RainFlicker(flow=args.flow), default_scorer()
    dry, rainy = [], []
    for k, i in enumerate(tqdm(pick, desc="pairs", unit="pair")):
        img = frames[i]
        if img.shape[1] != flicker.width_px:  # as the flicker sees it: rain drawn at that size
            h = round(img.shape[0] * flicker.width_px / img.shape[1])
            img = cv2.resize(img, (flicker.width_px, h), interpolation=cv2.INTER_AREA)
        f0 = img.astype(np.float32) / 255
        f1 = moved_on(img, rng).astype(np.float32) / 255
        looks = scene.draw(rng)
        d0 = apply_looks(f0, looks, np.random.default_rng(k))[0] if looks else f0
        d1 = apply_looks(f1, looks, np.random.default_rng(k))[0] if looks else f1
        a, b = camera_jitter(u8(d0), rng), camera_jitter(u8(d1), rng)
        dry.append(cued(flicker, scorer, a, b))
        rain = mix.draw(rng)
        fade = float(np.exp(rng.uniform(np.log(0.05), 0)))
        w0, b0 = apply_looks(f0, rain, np.random.default_rng(1000 + k))
        w1, b1 = apply_looks(f1, rain, np.random.default_rng(5000 + k))
        r0, r1 = u8(b0 + fade * (w0 - b0)), u8(b1 + fade * (w1 - b1))
        levels = float(np.abs(r0.astype(np.float32) - u8(b0)).mean())
        a, b = camera_jitter(r0, rng), camera_jitter(r1, rng)
        rainy.append({**cued(flicker, scorer, a, b), "levels": levels})
    # gap 1 keeps the names (and pairs) of earlier runs' figures
    names = {g: ("", "") if g == 1 else (f"gap{g}_", f", gap {g}") for g in args.clip_gaps}
    clip_dry = {f"{names[g][0]}{k}": [] for g in args.clip_gaps for k in ("day", "night")}
    for clip in sorted(args.clips.rglob("*.mp4")) if args.clips else ():
        frames_c = [f.image for f in iter_frames(clip)]
        for gap in args.clip_gaps:
            key = names[gap][0]
            steps = range(0, len(frames_c) - gap, 5)
            for i in tqdm(steps, desc=f"{clip.name}{names[gap][1]}", unit="pair"):
                a, b = frames_c[i], frames_c[i + gap]
                clip_dry[f"{key}day"].append(cued(flicker, scorer, a, b))
                if i % 10 == 0:
                    a, b = (night_sensor(x, rng, light=0.1, noise=8.0) for x in (a, b))
                    clip_dry[f"{key}night"].append(cued(flicker, scorer, a, b))
    out = {"pairs": len(dry), "clip_pairs": {k: len(v) for k, v in clip_dry.items()}, "rules": {}}
    for cue, qs in (("corr", (1, 2, 5, 10, 25, 50)), ("structure", (50, 90, 98, 99, 100))):
        out[f"dry_{cue}_percentiles"] = {
            str(q): float(np.percentile([d[cue] for d in dry], q)) for q in qs
        }
    out["dry_logit_percentiles"] = {
        str(q): float(np.percentile([d["logit"] for d in dry], q)) for q in (50, 90, 99)
    }

    def rule(d: dict, max_corr: float | None, min_logit: float, min_structure: float) -> bool:
        if d["logit"] > 0:
            return True
        if max_corr is None or d["logit"] < min_logit:
            return False
        return d["corr"] < max_corr and d["structure"] >= min_structure

    rules = [(None, 0.0, 0.0)] + [
        (c, -4.0, m) for c in (0.6, 0.65, 0.7, 0.75) for m in (0.0, 0.22, 0.25)
    ]
    for max_corr, min_logit, min_structure in rules:
        name = (
            "single frame"
            if max_corr is None
            else f"flicker < {max_corr}, structure >= {min_structure}, logit >= {min_logit}"
        )
        by_level = {}
        for lo, hi in LEVEL_BINS:
            s = [
                rule(d, max_corr, min_logit, min_structure) for d in rainy if lo <= d["levels"] < hi
            ]
            by_level[f"{lo}-{hi} levels"] = {
                "pairs": len(s),
                "called_rainy": float(np.mean(s)) if s else None,
            }
        calls = {
            "dry_called_rainy": dry,
            **{f"dry_clips_{k}_called_rainy": v for k, v in clip_dry.items()},
        }
        out["rules"][name] = {
            **{
                k: float(np.mean([rule(d, max_corr, min_logit, min_structure) for d in v]))
                for k, v in calls.items()
                if v
            },
            "rainy_by_added_levels": by_level,
        }
    print(json.dumps(out, indent=2))
    if args.output:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(out, indent=2) + "\n")


def cued(flicker: RainFlicker, scorer, a: np.ndarray, b: np.ndarray) -> dict:
    corr, structure = flicker.cues(a, b)
    return {"corr": corr, "structure": structure, "logit": scorer.logit(a)}


if __name__ == "__main__":
    main()
