"""The rain-synthesis and image-metric benchmark (issue 3).

    python benchmarks/rain.py [--data ../shared/data] [--repeats 10]

Prints synthesis time per 1280x720 frame for each preset (median over ``--repeats`` seeds,
one process), the input PSNR each preset gives on that frame, and the metric check on
Rain100H and Rain12 (rainy against clean, no deraining: the published input figures).
"""

from __future__ import annotations

import glob
import json
import statistics
import sys
import time

import cv2
import numpy as np

from clearlane.metrics.image import psnr, ssim
from clearlane.rain.model import PRESETS, synthesize
from common import parse_args

PUBLISHED = {"rain100h": (13.55, 0.379), "rain12": (30.14, 0.855)}


def main() -> int:
    args = parse_args(__doc__, repeats=10)
    frame_path = args.data / "udacity" / "test_images" / "test1.jpg"
    if frame_path.exists():
        frame = cv2.imread(str(frame_path))
    else:  # still time the synthesis without the shared data
        frame = np.random.default_rng(0).integers(0, 256, (720, 1280, 3), dtype=np.uint8)
    synthesize(frame, "light", seed=0)  # warm-up
    result: dict = {"synthesis_ms": {}, "input_psnr_y_db": {}}
    print("| preset | ms per 1280x720 frame (median) | PSNR-Y of the rainy frame |")
    print("|---|---|---|")
    for name in PRESETS:
        times, values = [], []
        for seed in range(args.repeats):
            t = time.perf_counter()
            s = synthesize(frame, name, seed=seed)
            times.append((time.perf_counter() - t) * 1e3)
            values.append(psnr(s.rainy, s.clean, y_channel=True))
        result["synthesis_ms"][name] = statistics.median(times)
        result["input_psnr_y_db"][name] = float(np.mean(values))
        print(f"| {name} | {statistics.median(times):.1f} | {np.mean(values):.2f} dB |")
    print("\n| set | PSNR-Y | SSIM-Y | published |\n|---|---|---|---|")
    for name, (want_p, want_s) in PUBLISHED.items():
        files = sorted(glob.glob(str(args.data / "rain" / name / "rainy" / "*.png")))
        if not files:
            print(f"| {name} | (not found under {args.data}) | | |")
            continue
        p, s = [], []
        for f in files:
            a, b = cv2.imread(f), cv2.imread(f.replace("rainy", "clean"))
            p.append(psnr(a, b, y_channel=True))
            s.append(ssim(a, b, y_channel=True))
        result[name] = {
            "psnr_y": float(np.mean(p)),
            "ssim_y": float(np.mean(s)),
            "pairs": len(files),
        }
        print(
            f"| {name} ({len(files)} pairs) | {np.mean(p):.3f} dB | {np.mean(s):.4f} | "
            f"{want_p} dB / {want_s} |"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "rain.json").write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
