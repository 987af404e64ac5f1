"""End-to-end speed of the main job on 1280x720 video (issue 5), one process, side by side.

    python benchmarks/run_speed.py [--data ../shared/data] [--models rrbc_fast ...] [--repeats 3]

On udacity/clips/project_video_short.mp4 (1280x720), the first 120 frames:
- in memory (decoded frames): detect only; auto on the clean clip (the rain score on the
  first frame and every 60th; no deraining: what auto costs when it is dry); each model
  deraining every frame's road box (full resolution and, for rrbc_fast, x0.7 (the default)
  and x0.5) and, for rrbc_fast, the full frame; then detect. Frames/s and mean ms per stage.
- end to end from the mp4 to JSON lines (decoding and encoding on their threads) for detect
  only and rrbc_fast (road, x0.7, the default) + detect.

Writes results/run_speed.json.
"""

from __future__ import annotations

import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

from clearlane.derain.infer import Derainer, bundled_models
from clearlane.io.sources import iter_frames
from clearlane.io.writers import VideoWriter
from clearlane.pipeline import LanePipeline
from clearlane.runner import run_to_outputs
from common import parse_args, short_clip

N_FRAMES = 120
DEFAULT_SCALE = LanePipeline.__dataclass_fields__["derain_scale"].default


def timed(pipe_factory, frames, repeats: int) -> dict:
    fps, stages = [], None
    for _ in range(repeats):
        pipe = pipe_factory()
        acc: dict[str, float] = {}
        t0 = time.perf_counter()
        for r in pipe.run(frames):
            for k, v in r.lanes.timings_ms.items():
                acc[k] = acc.get(k, 0.0) + v
        fps.append(len(frames) / (time.perf_counter() - t0))
        stages = {k: round(v / len(frames), 3) for k, v in acc.items()}
    return {
        "fps": statistics.median(fps),
        "fps_runs": [round(f, 1) for f in fps],
        "stage_ms": stages,
    }


def main() -> None:
    args = parse_args(__doc__, repeats=3, models=True)
    clip = short_clip(args)
    models = args.models or list(bundled_models())
    frames = [f for f in iter_frames(clip) if f.index < N_FRAMES]
    derainers = {m: Derainer(m) for m in models}
    rows: dict[str, dict] = {}

    def add(name, factory, repeats=args.repeats):
        rows[name] = timed(factory, frames, repeats)
        print(
            f"{name:<34} {rows[name]['fps']:8.1f} frames/s  {rows[name]['stage_ms']}",
            file=sys.stderr,
        )

    # auto's cost on a dry clip is a few per cent, under this machine's run-to-run noise:
    # alternate the two so both see the same conditions, and take medians of many runs
    base_runs, auto_runs = [], []
    for _ in range(4 * args.repeats):
        base_runs.append(timed(lambda: LanePipeline("udacity"), frames, 1))
        auto_runs.append(timed(lambda: LanePipeline("udacity", derain="auto"), frames, 1))
    for name, runs in (
        ("detect only", base_runs),
        ("auto, clean clip (score every 60)", auto_runs),
    ):
        rows[name] = {
            "fps": statistics.median(r["fps"] for r in runs),
            "fps_runs": [round(r["fps"], 1) for r in runs],
            "stage_ms": runs[-1]["stage_ms"],
        }
        print(f"{name:<34} {rows[name]['fps']:8.1f} frames/s", file=sys.stderr)
    for m, d in derainers.items():
        reps = args.repeats if m == "rrbc_fast" else 1
        add(
            f"{m} road + detect",
            lambda d=d: LanePipeline("udacity", derain=d, derain_scale=1.0),
            reps,
        )
        if m == "rrbc_fast":
            add(
                f"{m} road x0.7 + detect",
                lambda d=d: LanePipeline("udacity", derain=d, derain_scale=0.7),
                reps,
            )
            add(
                f"{m} road x0.5 + detect",
                lambda d=d: LanePipeline("udacity", derain=d, derain_scale=0.5),
                reps,
            )
            add(
                f"{m} full + detect",
                lambda d=d: LanePipeline(
                    "udacity", derain=d, derain_region="full", derain_scale=1.0
                ),
                1,
            )

    e2e = {}
    with tempfile.TemporaryDirectory() as tmp:
        short = Path(tmp) / "clip.mp4"
        with VideoWriter(short, fps=25) as vid:
            for f in frames:
                vid.write(f.image)
        for name, pipe in (
            ("detect only", lambda: LanePipeline("udacity")),
            (
                f"rrbc_fast road x{DEFAULT_SCALE} + detect",
                lambda: LanePipeline("udacity", derain="rrbc_fast"),
            ),
        ):
            runs = []
            for _ in range(args.repeats):
                s = run_to_outputs(short, Path(tmp) / "out", pipeline=pipe(), video=False)
                runs.append(s["fps_wall"])
            e2e[name] = {"fps": statistics.median(runs), "fps_runs": [round(r, 1) for r in runs]}
            print(f"end to end {name:<23} {e2e[name]['fps']:8.1f} frames/s", file=sys.stderr)

    base = rows["detect only"]["fps"]
    auto = rows["auto, clean clip (score every 60)"]["fps"]
    result = {
        "clip": str(clip),
        "frames": len(frames),
        "in_memory": rows,
        "end_to_end_jsonl": e2e,
        "auto_clean_speed_cost": 1 - auto / base,
        # each auto run against the detect-only run beside it: the machine's drift between
        # runs (263-434 frames/s for the same detect-only run here) cancels in the pairs
        "auto_clean_speed_cost_paired": 1
        - statistics.median(a["fps"] / b["fps"] for a, b in zip(auto_runs, base_runs, strict=True)),
        # the same from the stage timings: the rain score's share of auto's time per frame
        "auto_clean_score_share": rows["auto, clean clip (score every 60)"]["stage_ms"].get(
            "rain_score", 0.0
        )
        / sum(rows["auto, clean clip (score every 60)"]["stage_ms"].values()),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "run_speed.json").write_text(json.dumps(result, indent=2))
    print(f"\n## 1280x720, {len(frames)} frames, frames/s (median of runs) and ms per stage")
    for name, r in rows.items():
        top = sorted(r["stage_ms"].items(), key=lambda kv: -kv[1])[:3]
        where = ", ".join(f"{k} {v:.1f} ms" for k, v in top)
        print(f"{name:<34} {r['fps']:8.1f}   {where}")
    for name, r in e2e.items():
        print(f"{'mp4 -> JSON lines: ' + name:<34} {r['fps']:8.1f}")
    print(
        f"auto on a clean clip costs {100 * result['auto_clean_speed_cost']:.1f} % of the speed "
        f"(medians of {len(base_runs)} alternating runs; "
        f"{100 * result['auto_clean_speed_cost_paired']:.1f} % as the median of paired runs); "
        f"the rain score is {100 * result['auto_clean_score_share']:.1f} % of its time per frame"
    )


if __name__ == "__main__":
    main()
