"""``clearlane derain`` on frames larger than the models trained on: full size or shrunk.

    python benchmarks/derain_large.py [--data ../shared/data] [--widths 1920 3840] [--frames 8]

Held-out frames of the quality model's own training split (its model card's
``train_config``: ``clean/`` and the Udacity frames; no evaluation set), enlarged to each
width, with our rain drawn to the enlarged frame's scale (texture moderate and heavy, the
chapter's heavy streaks; seeded) and dry. Each is derained with ``derain``'s model and
heavy pass (no flip average, to halve the time) at scale 1, at ``auto_scale`` (long side
1280 px, the widest training frame) and at half of that. RGB PSNR against the enlarged
clean frame, and seconds per image on one thread.

Writes results/derain_large.json.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import cv2
import numpy as np

from clearlane.derain.config import TrainConfig
from clearlane.derain.infer import (
    DERAIN_HEAVY_RAIN_LEVELS,
    QUALITY_MODEL,
    Derainer,
    auto_scale,
    resolve_model,
)
from clearlane.derain.train import held_out_indices
from clearlane.rain.dataset import load_clean_frames
from clearlane.rain.looks import apply_looks, look_preset
from common import parse_args

RAINS = (None, ("texture", "moderate"), ("texture", "heavy"), ("streaks", "heavy"))


def psnr_db(a: np.ndarray, b: np.ndarray) -> float:
    mse = float(np.mean((a.astype(np.float64) - b) ** 2))
    return 10 * np.log10(255**2 / max(mse, 1e-10))


def main() -> None:
    def extra(ap):
        ap.add_argument("--widths", type=int, nargs="+", default=[1920, 3840])
        ap.add_argument("--frames", type=int, default=8)

    args = parse_args(__doc__, repeats=1, extra=extra)
    card = json.loads(resolve_model(QUALITY_MODEL).with_suffix(".json").read_text())
    known = TrainConfig.__dataclass_fields__
    cfg = TrainConfig(**{k: v for k, v in card["train_config"].items() if k in known})
    # the card names its data as the run saw it (../shared/data/...): here, under --data
    data = [args.data / Path(d).relative_to("../shared/data") for d in cfg.data]
    frames = load_clean_frames(data, video_stride=cfg.video_stride, max_frames=cfg.max_frames)
    idx = held_out_indices(cfg, len(frames))[: args.frames]
    net = Derainer(QUALITY_MODEL, threads=1, heavy_rain_levels=DERAIN_HEAVY_RAIN_LEVELS)
    out: dict = {"model": QUALITY_MODEL, "frames": len(idx), "rows": []}
    for width in args.widths:
        cells: dict = {}
        for j, i in enumerate(idx):
            f = frames[i]
            size = (width, round(f.shape[0] * width / f.shape[1] / 2) * 2)
            big = cv2.resize(f, size, interpolation=cv2.INTER_CUBIC)
            auto = auto_scale(big.shape)
            for rain in RAINS:
                if rain is None:
                    rainy = clean = big
                else:
                    r, t = apply_looks(
                        big.astype(np.float32) / 255,
                        [look_preset(*rain)],
                        np.random.default_rng(j),
                    )
                    rainy, clean = (
                        np.clip(np.round(x * 255), 0, 255).astype(np.uint8) for x in (r, t)
                    )
                for name, s in (("1", 1.0), ("auto", auto), ("auto/2", auto / 2)):
                    t0 = time.perf_counter()
                    got = net(rainy, scale=s)
                    dt = time.perf_counter() - t0
                    key = ("dry" if rain is None else " ".join(rain), name)
                    cells.setdefault(key, []).append(
                        (psnr_db(rainy, clean), psnr_db(got, clean), dt)
                    )
        for (rain, name), v in cells.items():
            a = np.array(v)
            row = {
                "width_px": width,
                "rain": rain,
                "scale": name,
                "input_psnr": None if rain == "dry" else round(float(a[:, 0].mean()), 2),
                "psnr": round(float(a[:, 1].mean()), 2),
                "s_per_image": round(float(a[:, 2].mean()), 2),
            }
            out["rows"].append(row)
            print(row, flush=True)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "derain_large.json").write_text(json.dumps(out, indent=2) + "\n")


if __name__ == "__main__":
    main()
