"""The chapter's Table 3 at one training budget: every variant trained the same way, then scored.

    python benchmarks/derain_budget.py [--steps 800] [--runs runs/budget] [--threads 1]

Each paper variant (GRU d7, LSTM d5, LSTM d7, no recurrence d7) is built at the same width and
stage count as the shipped paper model (16 channels, 3 stages, so the rows compare recurrence
and depth, not size) and ``rrbc_fast`` at its own size. All get the same data (the Udacity
frames, never an evaluation set), crops, batch, steps, learning-rate schedule and seed.
A finished run is reused; an unfinished one resumes. Each best checkpoint (by validation
PSNR) is exported to ONNX and scored by ``benchmarks/derain.py``'s own sets and scorer.

Needs the ``train`` extra. Writes results/derain_budget.json.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from clearlane.derain.export import export_onnx, load_checkpoint
from clearlane.derain.infer import Derainer
from clearlane.derain.train import TrainConfig, train
from common import median_seconds, parse_args
from derain import quality_cells, rain_set, road_split, score

VARIANTS = {
    "rrbc_gru_d7": {"channels": 16, "stages": 3},
    "rrbc_lstm_d5": {"channels": 16, "stages": 3},
    "rrbc_lstm_d7": {"channels": 16, "stages": 3},
    "rrbc_none_d7": {"channels": 16, "stages": 3},
    "rrbc_fast": {},
}


def main() -> int:
    def extra(ap: argparse.ArgumentParser) -> None:
        ap.add_argument("--runs", type=Path, default=Path("runs/budget"), help="run folders")
        ap.add_argument("--steps", type=int, default=800, help="training steps, every variant")
        ap.add_argument("--threads", type=int, default=1, help="torch threads")
        ap.add_argument("--variants", nargs="*", default=list(VARIANTS))

    args = parse_args(__doc__, repeats=3, extra=extra)
    udacity = args.data / "udacity"
    if not udacity.is_dir() or not (args.data / "rain").is_dir():
        print(f"shared data not found at {args.data}", file=sys.stderr)
        return 2
    train_data = tuple(
        str(udacity / p) for p in ("clips", "test_images", "p1/test_images", "p1/test_videos")
    )
    sets = {
        "rain12": rain_set(args.data, "rain12"),
        "rain100h": rain_set(args.data, "rain100h"),
        "road": road_split(args.data),
    }
    probe = np.random.default_rng(0).integers(0, 256, (320, 480, 3), dtype=np.uint8)
    rows = {"input": {k: score(v, lambda x: x) for k, v in sets.items()}}
    for name in args.variants:
        run = args.runs / name
        cfg = TrainConfig(
            variant=name,
            model_args=VARIANTS[name],
            data=train_data,
            out=str(run),
            steps=args.steps,
            lr=5e-4,
            val_every=max(1, args.steps // 4),
            seed=0,
            threads=args.threads,
        )
        done = run / "last.pt"
        minutes = None
        if not done.exists() or load_checkpoint(done)[1]["step"] < args.steps:
            t0 = time.perf_counter()
            train(cfg, resume=True, progress=False)
            minutes = (time.perf_counter() - t0) / 60
            (run / "minutes.txt").write_text(f"{minutes:.2f}\n")
        elif (run / "minutes.txt").exists():
            minutes = float((run / "minutes.txt").read_text())
        model, ckpt = load_checkpoint(run / "best.pt")
        onnx = run / f"{name}.onnx"
        meta = {k: v for k, v in ckpt["meta"].items() if k != "history"}
        export_onnx(model, onnx, variant=name, meta={**meta, "trained_steps": ckpt["step"]})
        net = Derainer(onnx, tile_px=1024)
        rows[name] = {k: score(v, net) for k, v in sets.items()}
        rows[name].update(
            config=model.config,
            parameters=net.meta.get("parameters"),
            best_step=ckpt["step"],
            best_val_psnr=ckpt["meta"]["best_val_psnr"],
            train_minutes=minutes,
            seconds_480x320=median_seconds(lambda net=net: net(probe), args.repeats),
        )
        print(name, json.dumps({k: rows[name][k]["psnr_y"] for k in sets}), flush=True)
    print(
        f"\nSame budget: {args.steps} steps, batch 8, 96 px crops, Adam 5e-4 cosine, seed 0.\n"
        "| variant | ch / stages | Rain12 PSNR RGB / Y / SSIM Y | Rain100H PSNR RGB / Y / SSIM Y "
        "| road split PSNR RGB / Y / SSIM Y | s per 480x320 | params | train min |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, r in rows.items():
        cells = quality_cells(r)
        c = r.get("config")
        size = f"{c['channels']} / {c['stages']}" if c else "-"
        sec = f"{r['seconds_480x320']:.3f}" if "seconds_480x320" in r else "-"
        mins = f"{r['train_minutes']:.0f}" if r.get("train_minutes") else "-"
        print(
            f"| {name} | {size} | {' | '.join(cells)} | {sec} | {r.get('parameters', '-')} "
            f"| {mins} |"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "derain_budget.json").write_text(json.dumps(rows, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
