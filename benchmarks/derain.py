"""The deraining table (issue 4; the chapter's Table 3, measured).

    python benchmarks/derain.py [--data ../shared/data] [--models rrbc_fast rrbc_lstm_d7 ...]
        [--heavy-pass] [--flip-average]

For every model (bundled names or .onnx files): PSNR on RGB and Y, SSIM on Y, on Rain12,
Rain100H and a synthetic road split (heavy and moderate rain over frames the trainer held
out), seconds per 480x320 image on onnxruntime, and the parameter count. The input row
scores the rainy images themselves.
"""

from __future__ import annotations

import glob
import json
import statistics
import sys
import time

import cv2
import numpy as np

from clearlane.derain.infer import DERAIN_HEAVY_RAIN_LEVELS, Derainer, bundled_models
from clearlane.io.sources import VideoReader
from clearlane.metrics.image import psnr, ssim
from clearlane.rain.model import synthesize
from common import median_seconds, parse_args


def rain_set(data, name):
    files = sorted(glob.glob(str(data / "rain" / name / "rainy" / "*.png")))
    return [(cv2.imread(f), cv2.imread(f.replace("rainy", "clean"))) for f in files]


def road_split(data):
    """Held-out road frames (the trainer's validation frames: the P1 clip's end) with rain."""
    clip = data / "udacity" / "p1" / "test_videos" / "solidWhiteRight.mp4"
    frames = [f.image for f in VideoReader(clip) if f.index >= 160 and f.index % 10 == 0]
    pairs = []
    for i, img in enumerate(frames):
        small = cv2.resize(img, (480, 270), interpolation=cv2.INTER_AREA)
        for k, preset in enumerate(("moderate", "heavy")):
            pairs.append((synthesize(small, preset, seed=1000 + 10 * i + k).rainy, small))
    return pairs


def score(pairs, fn):
    p_rgb, p_y, s_y, times = [], [], [], []
    for rainy, clean in pairs:
        t = time.perf_counter()
        out = fn(rainy)
        times.append(time.perf_counter() - t)
        p_rgb.append(psnr(out, clean))
        p_y.append(psnr(out, clean, y_channel=True))
        s_y.append(ssim(out, clean, y_channel=True))
    return {
        "psnr_rgb": float(np.mean(p_rgb)),
        "psnr_y": float(np.mean(p_y)),
        "ssim_y": float(np.mean(s_y)),
        "seconds": statistics.median(times),
    }


def quality_cells(row: dict) -> list[str]:
    """'PSNR RGB / PSNR Y / SSIM Y' of a result row, per set (Rain12, Rain100H, road)."""
    return [
        f"{row[k]['psnr_rgb']:.2f} / {row[k]['psnr_y']:.2f} / {row[k]['ssim_y']:.3f}"
        for k in ("rain12", "rain100h", "road")
    ]


def main() -> int:
    def extra(ap):
        ap.add_argument(
            "--heavy-pass",
            action="store_true",
            help="also score each model with clearlane derain's heavy-rain pass",
        )
        ap.add_argument(
            "--flip-average",
            action="store_true",
            help="also score each model averaged with its mirrored pass (with --heavy-pass: "
            "both, as clearlane derain runs by default)",
        )

    args = parse_args(__doc__, repeats=5, models=True, extra=extra)
    names = args.models or list(bundled_models())
    if not (args.data / "rain").is_dir():
        print(f"shared data not found at {args.data}", file=sys.stderr)
        return 2
    sets = {
        "rain12": rain_set(args.data, "rain12"),
        "rain100h": rain_set(args.data, "rain100h"),
        "road": road_split(args.data),
    }
    probe = np.random.default_rng(0).integers(0, 256, (320, 480, 3), dtype=np.uint8)
    bev = np.random.default_rng(1).integers(0, 256, (360, 640, 3), dtype=np.uint8)
    rows = {"input": {k: score(v, lambda x: x) for k, v in sets.items()}}
    for name in names:
        net = Derainer(name, tile_px=1024)
        sec_probe = median_seconds(lambda net=net: net(probe), args.repeats)
        sec_bev = median_seconds(lambda net=net: net(bev), args.repeats)
        rows[name] = {k: score(v, net) for k, v in sets.items()}
        rows[name]["seconds_480x320"] = sec_probe
        rows[name]["seconds_640x360"] = sec_bev
        rows[name]["parameters"] = net.meta.get("parameters")
        rows[name]["trained_steps"] = net.meta.get("trained_steps")
        variants = {}
        if args.heavy_pass:  # as `clearlane derain` runs it (the lane pipeline: one pass)
            variants["heavy pass"] = {"heavy_rain_levels": DERAIN_HEAVY_RAIN_LEVELS}
        if args.flip_average:
            variants["flip average"] = {"flip_average": True}
        if args.heavy_pass and args.flip_average:  # `clearlane derain`'s defaults
            variants["heavy pass + flip average"] = {
                "heavy_rain_levels": DERAIN_HEAVY_RAIN_LEVELS,
                "flip_average": True,
            }
        for label, kw in variants.items():
            other = Derainer(name, tile_px=1024, **kw)
            rows[f"{name} + {label}"] = {k: score(v, other) for k, v in sets.items()}
            rows[f"{name} + {label}"]["seconds_480x320"] = median_seconds(
                lambda net=other: net(probe), args.repeats
            )
        if args.record:
            meta_path = net.path.with_suffix(".json")
            meta = json.loads(meta_path.read_text())
            meta["measured"] = {
                "by": "benchmarks/derain.py (PSNR/SSIM on BT.601 Y unless named rgb)",
                **{
                    k: {m: round(v, 4) for m, v in rows[name][k].items() if m != "seconds"}
                    for k in sets
                },
                "input": {k: round(rows["input"][k]["psnr_y"], 4) for k in sets},
                "seconds_480x320": round(rows[name]["seconds_480x320"], 4),
                "seconds_640x360": round(rows[name]["seconds_640x360"], 4),
            }
            meta_path.write_text(json.dumps(meta, indent=2) + "\n")
    print(
        "| model | Rain12 PSNR RGB / Y / SSIM Y | Rain100H PSNR RGB / Y / SSIM Y | "
        "road split PSNR RGB / Y / SSIM Y | s per 480x320 | s per 640x360 | params | steps |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, r in rows.items():
        cells = quality_cells(r)
        sec = " | ".join(
            f"{r[k]:.3f}" if k in r else "-" for k in ("seconds_480x320", "seconds_640x360")
        )
        print(
            f"| {name} | {' | '.join(cells)} | {sec} | {r.get('parameters', '-')} | "
            f"{r.get('trained_steps', '-')} |"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "derain.json").write_text(json.dumps(rows, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
