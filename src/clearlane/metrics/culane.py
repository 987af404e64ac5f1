"""The CULane lane benchmark's F-measure, written from its published definition (Pan et al.,
"Spatial As Deep: Spatial CNN for Traffic Scene Understanding", AAAI 2018).

Each lane is drawn as a line 30 px wide on CULane's 1640x590 frames. A prediction and a
label match when the IoU of their two masks exceeds 0.5, one to one: the pairing is the one
with the largest total IoU (an assignment problem), and only its pairs above the threshold
count. Precision, recall and F1 then count matches over a whole set, not per frame.

Two choices of ours, stated wherever the figures are printed:
- the width scales with the image width (30 px at 1640), so a frame of another size is
  scored as if it were resized to CULane's;
- a lane is drawn as a polyline through its points, where the official tool first draws a
  cubic spline through them. CULane's labels give a point every 10 rows, so both follow the
  points; on sparse points (a label with a few points per lane) the two can differ.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

#: CULane's frame width, at which lanes are 30 px wide
CULANE_WIDTH_PX = 1640
LINE_WIDTH_PX = 30.0
IOU_THRESHOLD = 0.5


@dataclass(frozen=True)
class LaneCounts:
    """Matched (tp), unmatched predicted (fp) and unmatched labelled (fn) lanes, summed."""

    tp: int = 0
    fp: int = 0
    fn: int = 0

    def __add__(self, other: LaneCounts) -> LaneCounts:
        return LaneCounts(self.tp + other.tp, self.fp + other.fp, self.fn + other.fn)

    @property
    def precision(self) -> float:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else 0.0

    @property
    def recall(self) -> float:
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else 0.0

    @property
    def f1(self) -> float:
        p, r = self.precision, self.recall
        return 2 * p * r / (p + r) if p + r else 0.0

    def to_dict(self) -> dict:
        return {
            "tp": self.tp,
            "fp": self.fp,
            "fn": self.fn,
            "precision": round(self.precision, 4),
            "recall": round(self.recall, 4),
            "f1": round(self.f1, 4),
        }


def line_width_px(image_width: int) -> float:
    """The lane width the masks are drawn at: 30 px at CULane's 1640, scaled."""
    return LINE_WIDTH_PX * image_width / CULANE_WIDTH_PX


def lane_mask(points: np.ndarray, shape: tuple[int, int], width_px: float) -> np.ndarray:
    """(H, W) uint8 mask, 1 on the polyline through ``points`` ((N, 2) x, y in px) drawn
    ``width_px`` wide."""
    mask = np.zeros(shape, np.uint8)
    pts = np.asarray(points, float)
    if len(pts) >= 2:
        # 4 fractional bits: sub-pixel label points stay where they are
        ints = np.round(pts * 16).astype(np.int32).reshape(-1, 1, 2)
        cv2.polylines(mask, [ints], False, 1, max(1, round(width_px)), cv2.LINE_8, shift=4)
    return mask


def iou_matrix(
    pred: Sequence[np.ndarray], gt: Sequence[np.ndarray], shape: tuple[int, int], width_px: float
) -> np.ndarray:
    """(len(pred), len(gt)) IoU of every pair's masks."""
    pm = [lane_mask(p, shape, width_px).astype(bool) for p in pred]
    gm = [lane_mask(g, shape, width_px).astype(bool) for g in gt]
    out = np.zeros((len(pm), len(gm)))
    for i, a in enumerate(pm):
        for j, b in enumerate(gm):
            union = np.count_nonzero(a | b)
            out[i, j] = np.count_nonzero(a & b) / union if union else 0.0
    return out


def best_assignment(iou: np.ndarray) -> list[tuple[int, int]]:
    """The one-to-one pairs (row, column) with the largest total IoU. Exhaustive: frames
    hold a handful of lanes (:data:`~clearlane.evaluate.MAX_LABEL_LANES` at most labelled),
    and 7 predictions against 6 labels is 5040 pairings; past 100000 pairings, greedy (the
    best pair first)."""
    rows, cols = iou.shape
    if not rows or not cols:
        return []
    if math.perm(max(rows, cols), min(rows, cols)) > 100_000:
        # more lines than any label holds (``--lines-beyond`` raised): best pairs first
        pairs, used_r, used_c = [], set(), set()
        for flat in np.argsort(-iou, axis=None):
            r, c = divmod(int(flat), cols)
            if r not in used_r and c not in used_c:
                pairs.append((r, c))
                used_r.add(r)
                used_c.add(c)
        return pairs
    if rows >= cols:
        perms = itertools.permutations(range(rows), cols)
        best = max(perms, key=lambda p: iou[list(p), range(cols)].sum())
        return [(r, c) for c, r in enumerate(best)]
    perms = itertools.permutations(range(cols), rows)
    best = max(perms, key=lambda p: iou[range(rows), list(p)].sum())
    return list(enumerate(best))


def score_frame(
    pred: Sequence[np.ndarray],
    gt: Sequence[np.ndarray],
    shape: tuple[int, int],
    *,
    iou_threshold: float = IOU_THRESHOLD,
    width_px: float | None = None,
) -> LaneCounts:
    """Counts of one frame. ``pred`` and ``gt``: lanes as (N, 2) x, y points in px;
    ``shape``: the frame's (H, W); ``width_px``: None for :func:`line_width_px`."""
    pred = [p for p in pred if len(p) >= 2]
    gt = [g for g in gt if len(g) >= 2]
    w = line_width_px(shape[1]) if width_px is None else width_px
    iou = iou_matrix(pred, gt, shape, w)
    tp = sum(iou[i, j] > iou_threshold for i, j in best_assignment(iou))
    return LaneCounts(int(tp), len(pred) - int(tp), len(gt) - int(tp))


def rows_to_points(xs: Sequence[float], ys: Sequence[float]) -> np.ndarray:
    """A TuSimple-style lane (x per row, negative absent) as (N, 2) points."""
    x, y = np.asarray(xs, float), np.asarray(ys, float)
    ok = x >= 0
    return np.column_stack([x[ok], y[ok]])
