"""Train the learned rain score (clearlane.rain.score_net) and write it for shipping.

Data: the dry photographs of ``../shared/data/clean/`` only (never the Udacity frames, the
evaluation sets or the real-rain clips: benchmarks/rain_score.py measures on those). A
seeded tenth is held out and scored at the end. ``--exclude-look`` leaves looks out of the
rainy side, so that the benchmark can test on a look the score never saw.

    python scripts/train_rain_net.py [--data DIR] [--exclude-look texture] [-o FILE.onnx]

Writes FILE.onnx and FILE.json (threshold, training data and licences, held-out accuracy).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from clearlane.rain.dataset import load_clean_frames, training_sources
from clearlane.rain.looks import LookMix
from clearlane.rain.score_net import (
    accuracy,
    calibrate,
    export_rain_net,
    logits,
    rain_net_from_onnx,
    render_pool,
    train_rain_net,
)


def held_out_report(
    model, val: list[np.ndarray], mix: LookMix, *, false_rainy: float, seed: int
) -> dict:
    """Calibrate on the held-out photographs (never an evaluation set) and score them.

    The offset puts ``false_rainy`` of the dry versions recorded by day over the threshold,
    whatever share of night the score was trained with. Calibrating on night renders as
    well (session 21's trial, trained with ``--night 0.2``) raised the offset 0.14 -> 0.97,
    and rain recall fell with it: Rain100H 0.940 -> 0.895. The night versions are scored
    at that offset, as a separate figure."""
    vx, vy = render_pool(val, mix, repeats=1, seed=seed)
    day = logits(model, vx)
    offset = calibrate(day[vy == 0], false_rainy=false_rainy)
    nx, ny = render_pool(val, mix, repeats=1, night=1.0, seed=seed + 1)
    night = logits(model, nx) - offset > 0
    return {
        "logit_offset": offset,
        "held_out_accuracy": round(float(((day - offset > 0) == (vy == 1)).mean()), 4),
        "held_out_accuracy_uncalibrated": round(accuracy(model, vx, vy), 4),
        "held_out_accuracy_night": round(float((night == (ny == 1)).mean()), 4),
        "held_out_night_dry_called_rainy": round(float(night[ny == 0].mean()), 4),
        "calibration": f"logit offset at {false_rainy:.0%} of held-out dry inputs by day",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, default=Path("../shared/data/clean"))
    ap.add_argument("-o", "--output", type=Path, default=Path("src/clearlane/data/rain_net.onnx"))
    ap.add_argument("--exclude-look", action="append", default=[], help="a look never drawn")
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--repeats", type=int, default=2, help="rainy and dry versions per photo")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--channels", default="12,24,32,48", help="per stride-2 layer")
    ap.add_argument("--fade", type=float, default=0.5, help="share of rain drawn fainter")
    ap.add_argument("--fade-min", type=float, default=0.15, help="faintest share of contrast kept")
    ap.add_argument(
        "--night", type=float, default=0.0, help="share of dry and rainy versions recorded at night"
    )
    ap.add_argument("--init", type=Path, help="an exported score (.onnx) to train on from")
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument(
        "--false-rainy", type=float, default=0.02, help="held-out dry share called rainy"
    )
    args = ap.parse_args()
    if not 0 < args.fade_min <= 1 or not 0 <= args.fade <= 1:
        ap.error("--fade must be in 0..1 and --fade-min in (0, 1]")
    t0 = time.perf_counter()
    frames = load_clean_frames([args.data], max_frames=5000)
    order = np.random.default_rng(args.seed).permutation(len(frames))
    n_val = max(1, len(frames) // 10)
    val = [frames[i] for i in order[:n_val]]
    train = [frames[i] for i in order[n_val:]]
    mix = LookMix(exclude=tuple(args.exclude_look))
    xs, ys = render_pool(
        train,
        mix,
        repeats=args.repeats,
        fade=args.fade,
        fade_min=args.fade_min,
        night=args.night,
        seed=args.seed,
    )
    init = rain_net_from_onnx(args.init) if args.init else None
    channels = (
        tuple(c.out_channels for c in init.convs)
        if init is not None
        else tuple(int(c) for c in args.channels.split(","))
    )
    model, curve = train_rain_net(
        xs,
        ys,
        steps=args.steps,
        channels=channels,
        seed=args.seed,
        threads=args.threads,
        lr=args.lr,
        init=init,
    )
    report = held_out_report(model, val, mix, false_rainy=args.false_rainy, seed=args.seed + 1)
    args.output.parent.mkdir(parents=True, exist_ok=True)
    export_rain_net(model, args.output)
    info = {
        "threshold": 0.5,
        "logit_offset": report.pop("logit_offset"),
        "info": {
            "model": "clearlane.rain.score_net.RainNet",
            "parameters": sum(p.numel() for p in model.parameters()),
            "channels": list(channels),
            "fitted_on": f"{args.data}: dry (scene looks, camera jitter) vs the look mix",
            "looks": list(mix.names),
            "excluded_looks": list(args.exclude_look),
            "sources": training_sources([args.data]),
            "photographs": len(train),
            "held_out_photographs": len(val),
            **report,
            "steps": args.steps,
            "init": str(args.init) if args.init else None,
            "lr": args.lr,
            "fade": args.fade,
            "fade_min": args.fade_min,
            "night": args.night,
            "final_loss": curve[-1]["loss"] if curve else None,
            "minutes": round((time.perf_counter() - t0) / 60, 1),
            "torch": torch.__version__,
            "script": "scripts/train_rain_net.py",
        },
    }
    args.output.with_suffix(".json").write_text(json.dumps(info, indent=2) + "\n")
    print(
        f"held-out accuracy {report['held_out_accuracy']:.4f} by day, "
        f"{report['held_out_accuracy_night']:.4f} at night; "
        f"{report['held_out_night_dry_called_rainy']:.0%} of dry night renders called rainy"
    )
    print(f"-> {args.output}")


if __name__ == "__main__":
    main()
