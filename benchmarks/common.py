"""What every benchmark script shares: its arguments."""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from pathlib import Path

HERE = Path(__file__).resolve().parent


def parse_args(
    doc: str,
    *,
    repeats: int,
    models: bool = False,
    extra: Callable[[argparse.ArgumentParser], None] | None = None,
) -> argparse.Namespace:
    """``--data`` (the shared data set), ``--repeats``, ``--out`` (results folder) and, with
    ``models``, ``--models`` (names or .onnx files); ``extra(parser)`` adds a script's own."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument(
        "--data",
        type=Path,
        default=HERE.parents[1] / "shared" / "data",
        help="the shared data folder (default ../shared/data)",
    )
    ap.add_argument("--repeats", type=int, default=repeats, help="timing repeats (median)")
    ap.add_argument("--out", type=Path, default=HERE / "results", help="results folder")
    if models:
        ap.add_argument(
            "--record",
            action="store_true",
            help="store the measured figures in each model's metadata JSON",
        )
        ap.add_argument(
            "--models",
            nargs="*",
            default=None,
            help="bundled model names or .onnx files (default: all bundled)",
        )
    if extra is not None:
        extra(ap)
    return ap.parse_args()


def median_seconds(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls, after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def short_clip(args: argparse.Namespace) -> Path:
    """udacity/clips/project_video_short.mp4 (200 frames, 1280x720) under ``--data``; exits
    with a message when the shared data is not there."""
    import sys

    clip = args.data / "udacity" / "clips" / "project_video_short.mp4"
    if not clip.is_file():
        sys.exit(f"{clip}: not found (pass --data)")
    return clip
