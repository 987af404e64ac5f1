"""`clearlane batch` on Dask against `clearlane run` one clip after another (issue 15).

    python benchmarks/batch.py [--data ../shared/data] [--clips 6] [--frames 120] [--repeats 3]

Cuts ``--clips`` clips of ``--frames`` 1280x720 frames from udacity/clips (each from a
different stretch, so the camera auto set-up and the lanes differ), then, side by side in
each repeat, each as a new process the way a user types it, with the default settings of
``run`` (derain auto, side-by-side video, report):

- ``run``: ``clearlane run CLIP -o ...`` for each clip, one after another (each library
  takes both cores as it likes);
- ``run_1thread``: the same with ``--threads 1``, the budget of one batch worker;
- ``batch_1``: ``clearlane batch CLIPS -o ... --workers 1`` (one thread: one core);
- ``batch_1_2threads``: ``--workers 1 --threads 2``, run's budget;
- ``batch_2``: ``--workers 2`` (the default on two cores);
- ``resume``: ``batch_2``'s command again, everything complete.

Goals: batch_2 >= 1.6x batch_1; resume < 10 % of batch_2; batch_1 within 15 % of
running the clips one after another with ``run`` on the same thread budget (run_1thread;
against ``run`` on both cores the comparison is also given). Writes results/batch.json.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from clearlane.io.sources import iter_frames
from clearlane.io.writers import VideoWriter
from common import parse_args


def make_clips(data: Path, folder: Path, n: int, frames: int) -> list[Path]:
    """``n`` clips of ``frames`` 1280x720 frames, cut from the Udacity clips in turn, each
    from a later start (stretches overlap where the sources are short)."""
    sources = sorted((data / "udacity" / "clips").glob("*.mp4"))
    if not sources:
        sys.exit(f"{data}/udacity/clips: no clips (pass --data)")
    decoded = [[f.image for f in iter_frames(s)] for s in sources]
    if min(len(d) for d in decoded) < frames:
        sys.exit(f"the source clips hold fewer than {frames} frames")
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for k in range(n):
        src = decoded[k % len(decoded)]
        start = (k // len(decoded)) * 20 % (len(src) - frames + 1)
        target = folder / f"clip{k}.mp4"
        with VideoWriter(target, fps=25) as w:
            for im in src[start : start + frames]:
                w.write(im)
        out.append(target)
    return out


def timed(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stderr[-2000:]}")
    return dt


def main() -> None:
    def extra(ap):
        ap.add_argument("--clips", type=int, default=6)
        ap.add_argument("--frames", type=int, default=120)

    args = parse_args(__doc__, repeats=3, extra=extra)
    exe = [sys.executable, "-m", "clearlane"]
    tmp = Path(tempfile.mkdtemp(prefix="clearlane-batch-bench-"))
    try:
        clips = make_clips(args.data, tmp / "in", args.clips, args.frames)
        names = [str(c) for c in clips]
        keys = ("run", "run_1thread", "batch_1", "batch_1_2threads", "batch_2", "resume")
        runs: dict[str, list[float]] = {k: [] for k in keys}
        b = [*exe, "batch", *names, "--no-dashboard", "-o"]
        for rep in range(args.repeats):
            for d in ("seq", "seq1", "b1", "b12", "b2"):
                shutil.rmtree(tmp / d, ignore_errors=True)
            for key, extra_args, d in (
                ("run", [], "seq"),
                ("run_1thread", ["--threads", "1"], "seq1"),
            ):
                t0 = time.perf_counter()
                for c in clips:
                    timed([*exe, "run", str(c), "-o", str(tmp / d / c.stem), *extra_args])
                runs[key].append(time.perf_counter() - t0)
            batches = [
                ("batch_1", [str(tmp / "b1"), "--workers", "1"]),
                ("batch_1_2threads", [str(tmp / "b12"), "--workers", "1", "--threads", "2"]),
                ("batch_2", [str(tmp / "b2"), "--workers", "2"]),
            ]
            # the order turns round every repeat: a slow spell of the shared machine then
            # does not always land on the same command
            for key, rest in batches if rep % 2 == 0 else batches[::-1]:
                runs[key].append(timed([*b, *rest]))
            runs["resume"].append(timed([*b, str(tmp / "b2"), "--workers", "2"]))
            print(f"repeat {rep + 1}: " + ", ".join(f"{k} {v[-1]:.1f} s" for k, v in runs.items()))
        med = {k: statistics.median(v) for k, v in runs.items()}
        fleet = json.loads((tmp / "b2" / "fleet_summary.json").read_text())
        frames = fleet["frames"]
        res = {
            "clips": len(clips),
            "frames_per_clip": args.frames,
            "frames": frames,
            "cores": os.cpu_count(),
            "seconds": {k: round(v, 2) for k, v in med.items()},
            "seconds_runs": {k: [round(x, 2) for x in v] for k, v in runs.items()},
            "fps": {k: round(frames / v, 1) for k, v in med.items() if k != "resume"},
            "speedup_2_vs_1": round(med["batch_1"] / med["batch_2"], 3),
            "speedup_2_vs_run": round(med["run"] / med["batch_2"], 3),
            "resume_share": round(med["resume"] / med["batch_2"], 4),
            "batch_1_over_run_1thread": round(med["batch_1"] / med["run_1thread"] - 1, 4),
            "batch_1_over_run": round(med["batch_1"] / med["run"] - 1, 4),
            "batch_1_2threads_over_run": round(med["batch_1_2threads"] / med["run"] - 1, 4),
            "goals": {
                "speedup_2_vs_1": ">= 1.6",
                "resume_share": "< 0.10",
                "batch_1_over_run_1thread": "<= 0.15",
            },
        }
        print(json.dumps(res, indent=2))
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "batch.json").write_text(json.dumps(res, indent=2))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
