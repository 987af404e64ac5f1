"""Scoring the pipeline on labelled frames (TuSimple format)."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import ClearlaneError
from .io.sources import read_image
from .lanes.export import lanes_to_rows
from .metrics.tusimple import LaneScore, ego_lane_indices, mean_score, score_frame
from .pipeline import LanePipeline


@dataclass(frozen=True)
class LaneEvalResult:
    """Scores over a label file: all lanes and the two ego lanes, plus per-frame rows."""

    all_lanes: LaneScore
    ego_lanes: LaneScore
    frames: int
    found_rate: float
    per_frame: list[dict] = field(default_factory=list)
    predictions: list[dict] = field(default_factory=list)

    def summary(self) -> dict:
        return {
            "frames": self.frames,
            "found_rate": round(self.found_rate, 4),
            "all_lanes": {
                k: round(getattr(self.all_lanes, k), 4) for k in ("accuracy", "fp", "fn")
            },
            "ego_lanes": {
                k: round(getattr(self.ego_lanes, k), 4) for k in ("accuracy", "fp", "fn")
            },
        }


def read_labels(path: str | Path) -> list[dict]:
    """TuSimple label lines (one JSON object per line, or one JSON list)."""
    p = Path(path)
    if not p.is_file():
        raise ClearlaneError(f"{p}: no such label file")
    text = p.read_text()
    try:
        if text.lstrip().startswith("["):
            records = json.loads(text)
        else:
            records = [json.loads(line) for line in text.splitlines() if line.strip()]
    except json.JSONDecodeError as e:
        raise ClearlaneError(f"{p}: not TuSimple JSON lines ({e.msg}, line {e.lineno})") from None
    for i, r in enumerate(records):
        if not all(k in r for k in ("lanes", "h_samples", "raw_file")):
            raise ClearlaneError(f"{p}: record {i + 1} lacks lanes/h_samples/raw_file")
    if not records:
        raise ClearlaneError(f"{p}: holds no labelled frames")
    return records


def evaluate_lanes(
    labels: str | Path,
    root: str | Path,
    pipeline: LanePipeline,
    *,
    transform: Callable[[np.ndarray, int], np.ndarray] | None = None,
    progress: Callable | None = None,
) -> LaneEvalResult:
    """Run ``pipeline`` on every labelled frame (untracked: frames are unrelated) and score.

    Args:
        labels: TuSimple label file; ``raw_file`` paths are relative to ``root``.
        pipeline: the lane pipeline (its tracker is reset per frame).
        transform: optional ``f(image, index) -> image`` applied before detection (for
            example synthetic rain), so one scorer measures the whole pipeline.
        progress: optional wrapper around the record iterator (e.g. tqdm).
    """
    records = read_labels(labels)
    root = Path(root)
    all_s, ego_s, per_frame, preds = [], [], [], []
    found = 0
    it = progress(records) if progress else records
    for i, rec in enumerate(it):
        img = read_image(root / rec["raw_file"])
        if transform is not None:
            img = transform(img, i)
        h, w = img.shape[:2]
        pipeline.reset()
        t0 = time.perf_counter()
        lanes = pipeline.process(img, i, source=str(rec["raw_file"]))
        det = pipeline.detector_for((w, h))
        rows = np.asarray(rec["h_samples"], float)
        pred = lanes_to_rows(lanes, det.mapper, rows, image_width=w)
        run_ms = (time.perf_counter() - t0) * 1e3
        found += lanes.found
        gt = rec["lanes"]
        s_all = score_frame(pred, gt, rows, image_width=w)
        li, ri = ego_lane_indices(gt, rows, image_width=w, image_height=h)
        gt_ego = [gt[k] for k in (li, ri) if k is not None]
        s_ego = score_frame(pred, gt_ego, rows, image_width=w)
        all_s.append(s_all)
        ego_s.append(s_ego)
        per_frame.append(
            {
                "raw_file": rec["raw_file"],
                "found": lanes.found,
                "accuracy": round(s_all.accuracy, 4),
                "ego_accuracy": round(s_ego.accuracy, 4),
                "status": lanes.status,
            }
        )
        preds.append(
            {
                "raw_file": rec["raw_file"],
                "lanes": pred,
                "h_samples": list(rec["h_samples"]),
                "run_time": round(run_ms, 3),
            }
        )
    return LaneEvalResult(
        mean_score(all_s), mean_score(ego_s), len(records), found / len(records), per_frame, preds
    )
