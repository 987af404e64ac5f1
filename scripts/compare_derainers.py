"""Score exported derainers on a training run's own validation (never an evaluation set).

The held-out frames and crops are those ``clearlane train`` validates on (the run's
``config.json``: its data, seed and looks); ``--patch`` sets the crop size, so that models
trained on crops of different sizes meet on one set (a model that sees further needs
larger crops to show it). Prints RGB PSNR per model and patch size, as the trainer's
``val_psnr`` (the mean of per-crop PSNR), then the same with the crops' clean frames as
input (a network that leaves a dry frame alone scores high there), and writes them as
JSON with ``-o``. ``--night`` records every crop at night first and lifts it as the
derainer lifts a dark frame (``RainPairs(night=1)``; scored in the lifted frame's units).

    python scripts/compare_derainers.py --run runs/s2_more --patch 96 128 \\
        --models rrbc_fast rrbc_fast_s2 runs/s4/s4.onnx [--flip-average] [-o FILE.json]
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

from clearlane.derain.config import TrainConfig
from clearlane.derain.infer import Derainer
from clearlane.derain.train import held_out_indices, validation_pairs
from clearlane.rain.dataset import load_clean_frames


def psnr_db(out: np.ndarray, clean: np.ndarray) -> float:
    mse = float(np.mean((np.clip(out, 0, 1) - clean) ** 2))
    return 10 * np.log10(1.0 / max(mse, 1e-10))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run", type=Path, required=True, help="a training run folder")
    ap.add_argument("--models", nargs="+", required=True, help="bundled names or .onnx files")
    ap.add_argument("--patch", type=int, nargs="+", default=[96])
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument(
        "--flip-average",
        action="store_true",
        help="also score each model averaged with its mirrored pass (as clearlane derain)",
    )
    ap.add_argument(
        "--held-out-by",
        type=Path,
        nargs="+",
        default=[],
        help="other runs (same data): keep only the frames each of them held out too, so "
        "that no model compared trained on them (runs of other seeds hold out others)",
    )
    ap.add_argument("--items", type=int, help="crops to draw (default: the run's val_items)")
    ap.add_argument(
        "--night", action="store_true", help="the same crops at night, lifted for the network"
    )
    ap.add_argument("-o", "--output", type=Path)
    args = ap.parse_args()
    config = TrainConfig(**{**json.loads((args.run / "config.json").read_text())})
    if args.items:
        config = replace(config, val_items=args.items)
    frames = load_clean_frames(
        config.data, video_stride=config.video_stride, max_frames=config.max_frames
    )
    order = held_out_indices(config, len(frames))  # split_frames' held-out frames
    keep = set(order.tolist())
    for other in args.held_out_by:
        cfg = TrainConfig(**json.loads((other / "config.json").read_text()))
        if cfg.data != config.data or cfg.max_frames != config.max_frames:
            raise SystemExit(f"{other}: trained on other data than {args.run}")
        keep &= set(held_out_indices(cfg, len(frames)).tolist())
    if not keep:
        raise SystemExit("no frame is held out by every run given")
    held_out = [frames[i] for i in order if i in keep]
    nets = {m: Derainer(m, threads=args.threads, device="cpu") for m in args.models}
    if args.flip_average:
        nets.update(
            {
                f"{m} + flip": Derainer(m, threads=args.threads, device="cpu", flip_average=True)
                for m in args.models
            }
        )
    out: dict = {
        "run": str(args.run),
        "held_out_frames": len(held_out),
        "night": args.night,
        "psnr_db": {},
    }
    for patch in args.patch:
        pairs = validation_pairs(config, held_out, patch_px=patch)
        pairs.night = 1.0 if args.night else 0.0  # drawn after the rest: the same crops
        # BGR crops as the trainer draws them; the networks take RGB
        items = [
            {k: pairs[i][k][..., ::-1].copy() for k in ("rainy", "clean")}
            for i in range(len(pairs))
        ]
        row = {"input": float(np.mean([psnr_db(it["rainy"], it["clean"]) for it in items]))}
        for name, net in nets.items():
            row[name] = float(
                np.mean([psnr_db(net.derain_float(it["rainy"]), it["clean"]) for it in items])
            )
        out["psnr_db"][str(patch)] = row
        # the same crops with no rain: what a network takes from a dry frame (100 dB: nothing)
        dry = {
            name: float(
                np.mean([psnr_db(net.derain_float(it["clean"]), it["clean"]) for it in items])
            )
            for name, net in nets.items()
        }
        out.setdefault("dry_psnr_db", {})[str(patch)] = dry
        print(
            f"{patch} px crops ({len(items)}): " + "  ".join(f"{k} {v:.2f}" for k, v in row.items())
        )
        print(f"{patch} px, no rain: " + "  ".join(f"{k} {v:.2f}" for k, v in dry.items()))
    if args.output:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
