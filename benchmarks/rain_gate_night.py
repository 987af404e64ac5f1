"""The ``auto`` gate on dark, compressed clips, dry and rainy (issue 12).

    python benchmarks/rain_gate_night.py [--data ../shared/data] [--frames 30]

The first ``--frames`` frames of the three dry clips of ``rain_score.py`` (the Udacity
project clips, the P1 clip), dry or with fresh rain in every frame (texture rain light /
moderate / heavy, the chapter's heavy streaks; seeded), then as a cheap camera records
them at night (``night_sensor``: 20 % light with 8 levels of noise, 10 % with 6, 5 % with
3; and by day), then through H.264 (crf 23) and decoded again: what an outside judge's
dark dashcam clips look like. Every 5th frame and the next make a pair; for each
condition the share of pairs called rainy by the single-frame score, by the gate's rule
(``RainGate.pair_score``) and by the flicker alone (what a veto by the flicker at night
would call), with the derainer's median dark-frame gain. Nothing here was fitted on.

Writes results/rain_gate_night.json.
"""

from __future__ import annotations

import itertools
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from clearlane.derain.infer import exposure_gain
from clearlane.io.sources import iter_frames
from clearlane.io.writers import VideoWriter
from clearlane.rain.looks import apply_looks, look_preset, night_sensor
from clearlane.rain.score import RainFlicker, default_scorer
from common import parse_args
from rain_score import DRY_CLIPS, pair_calls

RAINS = {
    "dry": None,
    "texture light": ("texture", "light"),
    "texture moderate": ("texture", "moderate"),
    "texture heavy": ("texture", "heavy"),
    "streaks heavy": ("streaks", "heavy"),
}
#: (share of light, grey levels of noise); (1, 0) is the daylight control
LIGHTS = ((1.0, 0.0), (0.2, 8.0), (0.1, 6.0), (0.05, 3.0))


def recorded(frames, look, light: float, noise: float, path: Path, seed: int) -> list:
    """``frames`` with fresh rain of ``look`` in each (None: dry), at ``light`` with
    ``noise``, through H.264 at ``path``, decoded."""
    rng = np.random.default_rng(seed)
    with VideoWriter(path, fps=25, crf=23) as w:
        for k, img in enumerate(frames):
            x = img
            if look is not None:
                r, _ = apply_looks(
                    img.astype(np.float32) / 255,
                    [look_preset(*look)],
                    np.random.default_rng(seed + 1 + k),
                )
                x = np.round(r * 255).astype(np.uint8)
            if light < 1:
                x = night_sensor(x, rng, light=light, noise=noise)
            w.write(x)
    return [f.image for f in iter_frames(path)]


def measure(data: Path, n_frames: int) -> dict:
    scorer, flicker = default_scorer(), RainFlicker()
    clips = [
        [f.image for f in itertools.islice(iter_frames(data / rel), n_frames)]
        for rel in DRY_CLIPS
        if (data / rel).exists()
    ]
    rows = {}
    with tempfile.TemporaryDirectory() as tmp:
        for (rain, look), (light, noise) in itertools.product(RAINS.items(), LIGHTS):
            pairs, gains = [], []
            for c, frames in enumerate(clips):
                seed = 1000 * c + 10 * len(rows)
                dec = recorded(frames, look, light, noise, Path(tmp) / f"{c}.mp4", seed)
                pairs += [(dec[i], dec[i + 1]) for i in range(0, len(dec) - 1, 5)]
                gains += [exposure_gain(dec[i]) for i in range(0, len(dec) - 1, 5)]
            key = f"{rain}, {100 * light:g} % light, {noise:g} levels of noise"
            rows[key] = pair_calls(scorer, flicker, pairs, alone=True)
            rows[key]["median_gain"] = float(np.median(gains))
            v = rows[key]
            print(
                f"{key:<46} gain {v['median_gain']:5.2f}  single {v['single_frame']:.2f}  "
                f"gate {v['with_flicker']:.2f}  flicker alone {v['flicker_alone']:.2f}",
                flush=True,
            )
    return {"frames_per_clip": n_frames, "clips": len(clips), "rows": rows}


def main() -> None:
    args = parse_args(
        __doc__,
        repeats=1,
        extra=lambda ap: ap.add_argument(
            "--frames", type=int, default=30, help="frames read from each clip (default 30)"
        ),
    )
    result = measure(args.data, args.frames)
    args.out.mkdir(parents=True, exist_ok=True)
    out = args.out / "rain_gate_night.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"-> {out}", file=sys.stderr)


if __name__ == "__main__":
    main()
