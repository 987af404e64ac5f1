"""The rain score behind ``--derain auto``, measured on sets it was not fitted on (issue 12).

    python benchmarks/rain_score.py [--data ../shared/data] [--score FILE.json]

Balanced accuracy (the mean of the share of rainy images called rainy and the share of
clean ones called clean) on four pairs, none of them read by ``scripts/fit_rain_score.py``:

- Rain12: its rainy against its clean images;
- Rain100H: the same;
- the TuSimple sample: clean against the same frames with rain of the look the score was
  fitted without (``info.excluded_looks`` of the score file; the chapter's heavy streaks
  when none was excluded);
- NTURain's real rain from a moving car against dry road frames (the Udacity test images,
  the P1 frames and every 10th frame of the Udacity clips; the score is fitted on
  ``clean/`` only, so these are unseen).

The shipped score (the learned one) unless ``--score`` names a file. And the cost on dry
video: the share of frames of three dry clips (Udacity's project clips,
the P1 clip) with P(rain) over the threshold (every 5th frame scored), and the share that
``RainGate`` would derain, without and with the flicker cue (``RainFlicker``, on by
default in ``run``).

Video pairs (the flicker needs two consecutive frames): each pair is called rainy by the
single-frame score of its first frame, or by the gate's rule with the flicker. NTURain's 59
consecutive pairs (rainy) against pairs from the dry clips (every 5th frame and the next;
dry), the same dry pairs with fresh rain of the left-out look in each frame, every other
dry pair at night (10 % light, 8 levels of noise, fresh in each frame), and the rainy
highway clip (a wet road; whether rain falls in a frame is not labelled). The flicker's
numbers were chosen on our own synthetic pairs, never on these.

At night: every other dry road frame at 5-15 % of its light with 6-10 grey levels of
sensor noise, and the same frames in rain of the left-out look, then at night: the share
called rainy of each (a cheap camera's night, which the score once took for rain).

Writes results/rain_score.json.
"""

from __future__ import annotations

import glob
import itertools
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from clearlane.io.sources import iter_frames, read_image
from clearlane.pipeline import LanePipeline
from clearlane.rain.looks import apply_looks, look_preset, night_sensor
from clearlane.rain.score import (
    RainFlicker,
    RainGate,
    RainNetScorer,
    RainScorer,
    default_scorer,
)
from common import parse_args

DRY_CLIPS = (
    "udacity/clips/project_video_short.mp4",
    "udacity/clips/project_video_shadow.mp4",
    "udacity/p1/test_videos/solidWhiteRight.mp4",
)


def _pngs(folder: Path) -> list[np.ndarray]:
    return [read_image(p) for p in sorted(glob.glob(str(folder / "*.png")))]


def dry_road_frames(data: Path) -> list[np.ndarray]:
    u = data / "udacity"
    imgs = [read_image(p) for p in sorted((u / "test_images").glob("*.jpg"))]
    imgs += [read_image(p) for p in sorted((u / "p1" / "test_images").glob("*.jpg"))]
    for clip in sorted((u / "clips").glob("*.mp4")):
        imgs += [f.image for f in iter_frames(clip) if f.index % 10 == 0]
    return imgs


def with_look(imgs: list[np.ndarray], look: str, seed: int = 0) -> list[np.ndarray]:
    lk = look_preset(look, "heavy")
    out = []
    for i, img in enumerate(imgs):
        rainy, _ = apply_looks(img.astype(np.float32) / 255, [lk], np.random.default_rng(seed + i))
        out.append(np.round(rainy * 255).astype(np.uint8))
    return out


def at_night(imgs: list[np.ndarray], light: float, noise: float, seed: int = 0) -> list:
    """The frames as a cheap camera records them at night: ``light`` of their light and
    ``noise`` grey levels of Gaussian sensor noise (fixed seeds)."""
    rng = np.random.default_rng(seed)
    return [night_sensor(i, rng, light=light, noise=noise) for i in imgs]


#: (share of light, grey levels of noise) of the night rows
NIGHTS = ((0.15, 10.0), (0.1, 6.0), (0.1, 10.0), (0.05, 10.0))


def auto_fps(frames, repeats: int = 3) -> list[float]:
    """Frames/s of ``LanePipeline(derain="auto")`` on decoded frames (the bundled profile),
    without and with the flicker, alternating, best of ``repeats``: what the cue costs."""
    best = [0.0, 0.0]
    for _ in range(repeats):
        for k, flick in enumerate((False, True)):
            pipe = LanePipeline("udacity", derain="auto", rain_flicker=flick)
            t0 = time.perf_counter()
            n = sum(1 for _ in pipe.run(frames))
            best[k] = max(best[k], n / (time.perf_counter() - t0))
    return best


def pair_calls(scorer, flicker: RainFlicker, pairs, *, alone: bool = False) -> dict:
    """Share of frame pairs called rainy by the single-frame score, and by the gate's rule
    with the flicker (``RainGate.pair_score``: the larger of the two where the single
    score is doubtful); with ``alone``, also by the flicker alone (a rule the gate does
    not use: what a veto by the flicker would call)."""
    gate = RainGate(scorer, every=240, flicker=flicker)
    single, both, by_flicker, asked = [], [], [], 0
    for a, b in pairs:
        p = scorer(a)
        asked += gate.doubtful(p)
        single.append(p >= scorer.threshold)
        both.append(gate.pair_score(a, b, p) >= scorer.threshold)
        if alone:
            by_flicker.append(flicker(a, b) >= scorer.threshold)
    n = max(1, len(pairs))
    out = {
        "pairs": len(pairs),
        "single_frame": float(np.mean(single)) if single else 0.0,
        "with_flicker": float(np.mean(both)) if both else 0.0,
        "flicker_asked": asked / n,
    }
    if alone:
        out["flicker_alone"] = float(np.mean(by_flicker)) if by_flicker else 0.0
    return out


def measure(data: Path, scorer: RainScorer) -> dict:
    def share(imgs) -> float:
        return float(np.mean([scorer(i) >= scorer.threshold for i in imgs]))

    def pair(rainy, clean) -> dict:
        r, c = share(rainy), share(clean)
        return {"rainy_called_rainy": r, "clean_called_rainy": c, "balanced": 0.5 * (r + 1 - c)}

    flicker = RainFlicker()
    info = scorer.info or {}
    excluded = info.get("excluded_looks") or []
    left_out = excluded[0] if excluded else "streaks"
    label = f"left-out look '{left_out}'" if excluded else "heavy streaks (a look it was fitted on)"
    tu = [
        read_image(data / "tusimple" / "sample512" / p)
        for p in sorted(
            json.loads(line)["raw_file"]
            for line in (data / "tusimple" / "sample512" / "label_data.json")
            .read_text()
            .split("\n")
            if line.strip()
        )
    ]
    ntu = [
        read_image(p)
        for p in sorted(
            glob.glob(str(data / "real-rain" / "nturain-moving" / "**" / "*.*"), recursive=True)
        )
        if Path(p).suffix.lower() in (".png", ".jpg", ".jpeg")
    ]
    sets = {
        "rain12": pair(_pngs(data / "rain/rain12/rainy"), _pngs(data / "rain/rain12/clean")),
        "rain100h": pair(_pngs(data / "rain/rain100h/rainy"), _pngs(data / "rain/rain100h/clean")),
        f"tusimple vs {label}": pair(with_look(tu, left_out), tu),
        "nturain vs dry road frames": pair(ntu, dry_road_frames(data)),
    }
    # dry road frames at night (never fitted on: the score sees clean/ only), and the same
    # frames in rain of the left-out look, then at night: what the dark and the noise do
    road = dry_road_frames(data)[::2]
    wet = with_look(road, left_out, seed=7)
    night = {
        f"{100 * light:g} % light, {noise:g} levels of noise": {
            "dry_called_rainy": share(at_night(road, light, noise)),
            f"{left_out}_rain_called_rainy": share(at_night(wet, light, noise, seed=1)),
        }
        for light, noise in NIGHTS
    }
    video, dry_pairs = {}, []
    for rel in DRY_CLIPS:
        path = data / rel
        if not path.exists():
            continue
        decoded = list(iter_frames(path))
        frames = [f.image for f in decoded]
        gate = RainGate(scorer, every=60)
        derained = sum(gate(f)[0] for f in frames)
        with_flicker = RainGate(scorer, every=60, flicker=flicker)
        derained_f = sum(with_flicker(f)[0] for f in frames)
        video[Path(rel).name] = {
            "frames": len(frames),
            "called_rainy": share(frames[::5]),
            "gate_derains": derained / len(frames),
            "gate_with_flicker_derains": derained_f / len(frames),
            "auto_fps_without_and_with_flicker": auto_fps(decoded),
        }
        dry_pairs += [(frames[i], frames[i + 1]) for i in range(0, len(frames) - 1, 5)]
    pairs = {
        "nturain (rainy)": pair_calls(scorer, flicker, list(itertools.pairwise(ntu))),
        "dry clips, every 5th frame (dry)": pair_calls(scorer, flicker, dry_pairs),
        f"dry clips with fresh {left_out} rain (rainy)": pair_calls(
            scorer,
            flicker,
            [tuple(with_look(list(p), left_out, 31 * i)) for i, p in enumerate(dry_pairs[::4])],
        ),
        # a night camera's noise is fresh in every frame, as rain is: the flicker's trap
        "dry clips at night, 10 % light, 8 levels of noise (dry)": pair_calls(
            scorer,
            flicker,
            [tuple(at_night(list(p), 0.1, 8.0, seed=i)) for i, p in enumerate(dry_pairs[::2])],
        ),
    }
    hw = data / "real-rain" / "rainy_highway.mp4"
    if hw.exists():
        fr = [f.image for f in iter_frames(hw)]
        pairs["rainy_highway.mp4, every 5th frame (wet road; rain unlabelled)"] = pair_calls(
            scorer, flicker, [(fr[i], fr[i + 1]) for i in range(0, len(fr) - 1, 5)]
        )
    r, c = (pairs[k] for k in ("nturain (rainy)", "dry clips, every 5th frame (dry)"))
    video_pairs = {
        "pairs": pairs,
        "nturain_vs_dry_clips_balanced": {
            m: 0.5 * (r[m] + 1 - c[m]) for m in ("single_frame", "with_flicker")
        },
    }
    # the cost of one score on a 1280x720 frame (median of 30, after a warm-up)
    frame = next(iter_frames(data / DRY_CLIPS[0])).image
    scorer(frame)
    times = []
    for _ in range(30):
        t0 = time.perf_counter()
        scorer(frame)
        times.append(time.perf_counter() - t0)
    dry = [v["called_rainy"] for v in video.values()]
    flicker.correlation(frame, frame)  # its session built
    times_f = []
    for _ in range(10):
        t0 = time.perf_counter()
        flicker(frame, frame)
        times_f.append(time.perf_counter() - t0)
    return {
        "video_pairs": video_pairs,
        "ms_per_flicker_pair_1280x720": 1000 * statistics.median(times_f),
        "scorer": type(scorer).__name__,
        "score": info.get("fitted_on", ""),
        "left_out_look": left_out,
        "sets": sets,
        "balanced_accuracy": float(np.mean([s["balanced"] for s in sets.values()])),
        "night": night,
        "dry_video": video,
        "dry_video_called_rainy": float(np.mean(dry)) if dry else None,
        "ms_per_score_1280x720": 1000 * statistics.median(times),
        "run_scores_every_frames": LanePipeline.__dataclass_fields__["rain_every"].default,
    }


def main() -> None:
    args = parse_args(
        __doc__,
        repeats=1,
        extra=lambda ap: ap.add_argument(
            "--score", type=Path, help="a rain_net .onnx or logistic .json (default: shipped)"
        ),
    )
    if args.score is None:
        scorer = default_scorer()
    elif args.score.suffix == ".onnx":
        scorer = RainNetScorer.load(args.score)
    else:
        scorer = RainScorer.load(args.score)
    result = measure(args.data, scorer)
    for name, s in result["sets"].items():
        print(
            f"{name:<40} rainy->rainy {s['rainy_called_rainy']:.3f}  "
            f"clean->rainy {s['clean_called_rainy']:.3f}  balanced {s['balanced']:.3f}"
        )
    print(f"balanced accuracy (mean of the four) {result['balanced_accuracy']:.3f}")
    print(f"one score: {result['ms_per_score_1280x720']:.1f} ms per 1280x720 frame")
    for name, v in result["night"].items():
        print(f"night, {name:<32} " + "  ".join(f"{k} {x:.3f}" for k, x in v.items()))
    for name, v in result["dry_video"].items():
        print(
            f"dry {name:<28} called rainy {v['called_rainy']:.3f}  gate {v['gate_derains']:.3f}"
            f"  with flicker {v['gate_with_flicker_derains']:.3f};  auto frames/s without / with "
            "flicker {:.0f} / {:.0f}".format(*v["auto_fps_without_and_with_flicker"])
        )
    vp = result["video_pairs"]
    for name, v in vp["pairs"].items():
        print(
            f"pairs {name:<56} single {v['single_frame']:.3f}  with flicker "
            f"{v['with_flicker']:.3f}  (asked {v['flicker_asked']:.2f})"
        )
    b = vp["nturain_vs_dry_clips_balanced"]
    print(
        f"nturain pairs vs dry clip pairs, balanced: single {b['single_frame']:.3f}, "
        f"with flicker {b['with_flicker']:.3f}"
    )
    print(f"one flicker pair: {result['ms_per_flicker_pair_1280x720']:.1f} ms at 1280x720")
    args.out.mkdir(parents=True, exist_ok=True)
    name = "rain_score.json" if args.score is None else f"rain_score_{args.score.stem}.json"
    (args.out / name).write_text(json.dumps(result, indent=2) + "\n")
    print(f"-> {args.out / name}", file=sys.stderr)


if __name__ == "__main__":
    main()
