"""Choose the heavy-rain pass's gate on a training run's own validation (never an
evaluation set).

The held-out frames and look mix are those ``clearlane train`` validates on (the run's
``config.json``), drawn as ``--items`` crops of ``--patch`` px. For each crop the model runs
once as it is and once with the half-size pass always taken out first; each gate then
keeps the second result where the half-size rain layer averages over the gate's grey
levels. Prints the mean RGB PSNR per gate and the share of crops it opens on, and writes
them as JSON with ``-o``.

    python scripts/heavy_gate_validation.py --run runs/s2_more --model rrbc_fast_s2 \\
        --patch 304 --items 150 [--flip-average] [-o FILE.json]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from clearlane.derain.config import TrainConfig
from clearlane.derain.infer import Derainer
from clearlane.derain.train import split_frames, validation_pairs
from clearlane.rain.dataset import load_clean_frames
from compare_derainers import psnr_db

GATES = (5, 10, 15, 20, 25, 30, 40, 60)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run", type=Path, required=True, help="a training run folder")
    ap.add_argument("--model", default="rrbc_fast_s2", help="bundled name or .onnx file")
    ap.add_argument("--patch", type=int, default=304, help="crop side, px")
    ap.add_argument("--items", type=int, default=150, help="validation crops")
    ap.add_argument("--flip-average", action="store_true", help="as clearlane derain runs")
    ap.add_argument("-o", "--output", type=Path)
    args = ap.parse_args()
    config = TrainConfig(**json.loads((args.run / "config.json").read_text()))
    config = dataclasses.replace(config, val_items=args.items)
    frames = load_clean_frames(
        config.data, video_stride=config.video_stride, max_frames=config.max_frames
    )
    _, held_out = split_frames(config, frames)
    pairs = validation_pairs(config, held_out, patch_px=args.patch)
    kw = {"threads": 1, "device": "cpu", "flip_average": args.flip_average}
    one = Derainer(args.model, **kw)
    always = Derainer(args.model, heavy_rain_levels=0.0, **kw)
    rows = []
    for i in range(len(pairs)):
        item = pairs[i]
        # the trainer's crops are BGR; derain_float takes the model's colour order
        order = (..., slice(None, None, -1)) if one.rgb else (...,)
        x, clean = (np.ascontiguousarray(item[k][order]) for k in ("rainy", "clean"))
        coarse = always._heavy_layer(x)
        level = float(np.abs(coarse).mean() * 255) if coarse is not None else 0.0
        heavy = always._derain_after(x, coarse)
        rows.append((psnr_db(one.derain_float(x), clean), psnr_db(heavy, clean), level))
    r = np.array(rows)
    out = {
        "run": str(args.run),
        "model": args.model,
        "patch_px": args.patch,
        "items": len(r),
        "flip_average": args.flip_average,
        "one_pass_db": float(r[:, 0].mean()),
        "always_heavy_db": float(r[:, 1].mean()),
        "gates": {
            str(g): {
                "psnr_db": float(np.where(r[:, 2] > g, r[:, 1], r[:, 0]).mean()),
                "opened": float((r[:, 2] > g).mean()),
            }
            for g in GATES
        },
    }
    print(f"one pass {out['one_pass_db']:.3f} dB, always heavy {out['always_heavy_db']:.3f}")
    for g, v in out["gates"].items():
        print(f"gate {g:>3}: {v['psnr_db']:.3f} dB, opened on {v['opened']:.2f}")
    if args.output:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        args.output.write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
