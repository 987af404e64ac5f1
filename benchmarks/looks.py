"""Deraining per rain look, for leave-one-look-out validation (issue 12).

    python benchmarks/looks.py [--data ../shared/data] [--models rrbc_fast runs/x/model.onnx ...]

Our own proxy for "rain we did not make": a model trained without a look is scored on that
look alone, beside models that saw it. Backgrounds no model trains on: the 10 TuSimple
sample frames (512x288) and the 12 clean Rain12 images (480x320); each look's ``heavy``
and ``moderate`` presets (the chapter's ``heavy`` streaks for ``streaks``), two seeds.
Scene looks (wet road, motion blur, low light) are left out: they change the clean target
too, so there is no rain to remove. PSNR on the BT.601 Y channel against the clean frame
(with the scene as drawn), outputs rounded to uint8 first.

Writes results/looks.json.
"""

from __future__ import annotations

import glob
import json
import sys
from pathlib import Path

import numpy as np

from clearlane.derain.infer import Derainer, bundled_models
from clearlane.io.sources import read_image
from clearlane.metrics.image import psnr
from clearlane.rain.looks import apply_looks, look_preset
from common import parse_args

LOOK_NAMES = ("streaks", "texture", "veil", "drops", "spray")


def backgrounds(data: Path) -> list[np.ndarray]:
    tu = data / "tusimple" / "sample512"
    files = sorted(
        json.loads(line)["raw_file"]
        for line in (tu / "label_data.json").read_text().splitlines()
        if line.strip()
    )
    imgs = [read_image(tu / f) for f in files]
    imgs += [read_image(p) for p in sorted(glob.glob(str(data / "rain/rain12/clean/*.png")))]
    return imgs


def pairs(imgs, look: str, seeds=(0, 1)):
    presets = ("heavy",) if look == "streaks" else ("moderate", "heavy")
    out = []
    for preset in presets:
        lk = look_preset(look, preset)
        for seed in seeds:
            for i, img in enumerate(imgs):
                f = img.astype(np.float32) / 255
                rainy, clean = apply_looks(f, [lk], np.random.default_rng([seed, i]))
                out.append(
                    (np.round(rainy * 255).astype(np.uint8), np.round(clean * 255).astype(np.uint8))
                )
    return out


def main() -> None:
    args = parse_args(__doc__, repeats=1, models=True)
    models = args.models or list(bundled_models())
    imgs = backgrounds(args.data)
    table: dict = {}
    for look in LOOK_NAMES:
        ps = pairs(imgs, look)
        row = {"input": float(np.mean([psnr(r, c, y_channel=True) for r, c in ps]))}
        for m in models:
            net = Derainer(m)
            row[Path(m).stem if m.endswith(".onnx") else m] = float(
                np.mean([psnr(net(r), c, y_channel=True) for r, c in ps])
            )
        table[look] = row
        print(f"{look:<8} " + "  ".join(f"{k} {v:.2f}" for k, v in row.items()), file=sys.stderr)
    names = list(next(iter(table.values())))
    print(f"\n| look | {' | '.join(names)} |")
    print("|---|" + "---|" * len(names))
    for look, row in table.items():
        print(f"| {look} | " + " | ".join(f"{row[n]:.2f}" for n in names) + " |")
    args.out.mkdir(parents=True, exist_ok=True)
    result = {"models": models, "backgrounds": len(imgs), "psnr_y_db": table}
    (args.out / "looks.json").write_text(json.dumps(result, indent=2) + "\n")
    print(f"-> {args.out / 'looks.json'}", file=sys.stderr)


if __name__ == "__main__":
    main()
