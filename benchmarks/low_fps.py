"""Video cues at low frame rates: scene cuts and the rain flicker on our dry clips thinned.

    python benchmarks/low_fps.py [--data ../shared/data] [--gaps 1 2 3 4 5 12]

The dry clips of ``rain_score.py`` (the Udacity project clips, the P1 clip; 25 frames/s)
read every ``gap``-th frame, as footage of 25 / gap frames/s would be:
- scene cuts: the correlation of consecutive ``SceneCuts`` thumbnails (lowest, 5th
  percentile) and the share under the cut bar, where no cut happens;
- the rain gate: on every other frame the single-frame score finds doubtful, the decision
  ``RainGate.pair_score`` takes with the frame ``gap`` on (the flicker's cue), and the
  share called rainy, where no rain falls.
Then ``clearlane run`` (library: ``run_clip``) on each clip re-encoded at 25 / gap
frames/s, as users' footage comes: frames derained, and the frames the score ran on.
Nothing here was fitted on; the bars (``SceneCuts.MIN_FPS``, ``RainFlicker.MIN_FPS``)
were set from these numbers (session 27).

Writes results/low_fps.json.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

import numpy as np

from clearlane.camera.auto import SceneCuts
from clearlane.io.sources import iter_frames
from clearlane.io.writers import VideoWriter
from clearlane.rain.score import RainFlicker, RainGate, default_scorer
from clearlane.runner import RunOptions, run_clip
from common import parse_args
from rain_score import DRY_CLIPS


def main() -> None:
    args = parse_args(
        __doc__,
        repeats=1,
        extra=lambda ap: ap.add_argument(
            "--gaps", type=int, nargs="+", default=[1, 2, 3, 4, 5, 12]
        ),
    )
    cuts, gate = SceneCuts(), RainGate(default_scorer(), flicker=RainFlicker(), every=240)
    out: dict = {"gaps": args.gaps, "clips": {}}
    for rel in DRY_CLIPS:
        path = args.data / rel
        if not path.is_file():
            sys.exit(f"{path}: not found (see ../shared/data/README)")
        frames = [f.image for f in iter_frames(path)]
        thumbs = [cuts.thumbnail(f) for f in frames]
        scores = [gate.scorer(f) for f in frames]
        doubtful = [i for i, s in enumerate(scores) if gate.doubtful(s)][::2]
        rows = {}
        for gap in args.gaps:
            corr = np.array(
                [
                    float(np.dot(a, b))
                    for a, b in zip(thumbs[:-gap:gap], thumbs[gap::gap])
                    if a is not None and b is not None
                ]
            )
            asked = [i for i in doubtful if i + gap < len(frames)]
            rainy = [
                gate.pair_score(frames[i], frames[i + gap], scores[i]) >= gate.on for i in asked
            ]
            rows[f"{25 / gap:.1f} fps"] = {
                "cut_correlation_min": round(float(corr.min()), 3),
                "cut_correlation_p5": round(float(np.percentile(corr, 5)), 3),
                "cut_share_under_bar": round(float(np.mean(corr < cuts.min_correlation)), 3),
                "doubtful_frames_asked": len(asked),
                "doubtful_called_rainy": int(sum(rainy)),
                "run": _run(frames, gap),
            }
            print(Path(rel).name, f"{25 / gap:.1f} fps", rows[f"{25 / gap:.1f} fps"], flush=True)
        out["clips"][Path(rel).name] = {
            "frames": len(frames),
            "doubtful_share": round(len([s for s in scores if gate.doubtful(s)]) / len(frames), 3),
            "by_rate": rows,
        }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "low_fps.json").write_text(json.dumps(out, indent=2) + "\n")


def _run(frames: list[np.ndarray], gap: int) -> dict:
    """``run`` with its defaults on the frames re-encoded at 25 / gap frames/s."""
    with tempfile.TemporaryDirectory() as tmp:
        clip = Path(tmp) / "thinned.mp4"
        with VideoWriter(clip, fps=25 / gap) as vw:
            for f in frames[::gap]:
                vw.write(f)
        s = run_clip(clip, Path(tmp) / "out", RunOptions(video=False, report=False))
        records = [json.loads(x) for x in (Path(tmp) / "out" / "lanes.jsonl").open()]
    return {
        "frames": s["frames"],
        "derain_ran_frames": s["derain_ran_frames"],
        "scored_frames": [r["frame"] for r in records if r["rain_score"] is not None],
        "found_rate": round(s["found_rate"], 3),
        "scene_cuts": sum(w.startswith("scene cut") for w in s.get("warnings", [])),
    }


if __name__ == "__main__":
    main()
