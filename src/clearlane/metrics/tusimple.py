"""The TuSimple lane benchmark's rules, written from its published definition.

A lane is a list of x per row of ``h_samples`` (negative = absent). A ground-truth lane is
matched by the prediction with the highest point accuracy, a point being correct when
``|x_pred - x_gt| < thresh / cos(angle)`` with ``angle`` the gt lane's inclination and both
absent points counting as equal; the lane counts as found at ``pt_thresh`` = 85 % of points.
The threshold is 20 px at 1280 width, scaled here with the image width. With more than four
gt lanes the worst one is dropped from accuracy and one false negative forgiven. Every
labelled lane counts as the official ``lane.py`` counts it, one with no point at all too
(it is missed unless a prediction is absent on 85 % of the rows), and a frame with no
labelled lane scores accuracy 0; the first version left such lanes out and gave such a
frame 1.0 without predictions, which a researcher's check against ``lane.py`` caught
(session 31: 0.889 against its 0.869 on the sample's ten frames, two of which have an
empty fourth lane). The scorer's 200 ms run-time rule is for submitted run times and is
not applied here (:data:`PROTOCOL`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

ABSENT = -2

#: how :func:`score_frame` scores, as an output states it
PROTOCOL = (
    "TuSimple lane.py rules: a point is right within 20 px at 1280 px wide (scaled with the "
    "width) / cos(the labelled lane's angle), a lane found at 85 % of its points; every "
    "labelled lane counts, an all -2 one too; accuracy and FN over min(4, labelled lanes), "
    "the worst dropped past 4; the 200 ms run-time rule not applied"
)


@dataclass(frozen=True)
class LaneScore:
    """Scores of one frame (or a mean over frames): accuracy, FP rate, FN rate, all 0..1."""

    accuracy: float
    fp: float
    fn: float


def lane_angle(xs: np.ndarray, ys: np.ndarray) -> float:
    """Inclination of a lane from vertical (rad): slope of the least-squares x(y)."""
    ok = xs >= 0
    if ok.sum() < 2:
        return 0.0
    k = np.polyfit(ys[ok], xs[ok], 1)[0]
    return float(np.arctan(k))


def point_accuracy(pred: np.ndarray, gt: np.ndarray, thresh: float) -> float:
    """Fraction of rows where pred and gt agree within ``thresh`` (absent == absent)."""
    p = np.where(pred >= 0, pred, -100.0)
    g = np.where(gt >= 0, gt, -100.0)
    return float(np.mean(np.abs(p - g) < thresh))


def score_frame(
    pred: Sequence[Sequence[float]],
    gt: Sequence[Sequence[float]],
    h_samples: Sequence[float],
    *,
    image_width: int = 1280,
    pixel_thresh: float = 20.0,
    pt_thresh: float = 0.85,
) -> LaneScore:
    """One frame by the TuSimple rules (see the module docstring)."""
    ys = np.asarray(h_samples, float)
    gts = [np.asarray(g, float) for g in gt]
    preds = [np.asarray(p, float) for p in pred]
    if any(len(p) != len(ys) for p in preds) or any(len(g) != len(ys) for g in gts):
        raise ValueError("every lane needs one x per h_sample")
    if len(preds) > len(gts) + 2:
        return LaneScore(0.0, 0.0, 1.0)
    scale = image_width / 1280.0
    accs, matched, fn = [], 0, 0
    for g in gts:
        thresh = pixel_thresh * scale / np.cos(lane_angle(g, ys))
        best = max((point_accuracy(p, g, thresh) for p in preds), default=0.0)
        if best < pt_thresh:
            fn += 1
        else:
            matched += 1
        accs.append(best)
    fp = len(preds) - matched
    if len(gts) > 4 and fn > 0:
        fn -= 1
    total = sum(accs) - (min(accs) if len(gts) > 4 else 0.0)
    n = max(min(4.0, len(gts)), 1.0)
    return LaneScore(total / n, fp / len(preds) if preds else 0.0, fn / n)


def x_at_bottom(xs: np.ndarray, ys: np.ndarray, bottom_y: float) -> float:
    """A lane's x extrapolated to the image's bottom row from its lowest points."""
    ok = np.flatnonzero(xs >= 0)
    if ok.size == 0:
        return float("nan")
    low = ok[np.argsort(ys[ok])[-6:]]
    if low.size < 2:
        return float(xs[low[0]])
    m, q = np.polyfit(ys[low], xs[low], 1)
    return float(m * bottom_y + q)


def ego_lane_indices(
    lanes: Sequence[Sequence[float]],
    h_samples: Sequence[float],
    *,
    image_width: int,
    image_height: int | None = None,
) -> tuple[int | None, int | None]:
    """Indices of the ego lanes: nearest the image centre on each side at the bottom row."""
    ys = np.asarray(h_samples, float)
    bottom = float(image_height - 1) if image_height else float(ys.max())
    cx = image_width / 2
    best_l = best_r = None
    dl = dr = np.inf
    for i, lane in enumerate(lanes):
        x = x_at_bottom(np.asarray(lane, float), ys, bottom)
        if not np.isfinite(x):
            continue
        if x < cx and cx - x < dl:
            best_l, dl = i, cx - x
        elif x >= cx and x - cx < dr:
            best_r, dr = i, x - cx
    return best_l, best_r


def mean_score(scores: Sequence[LaneScore]) -> LaneScore:
    if not scores:
        return LaneScore(float("nan"), float("nan"), float("nan"))
    return LaneScore(
        *(float(np.mean([getattr(s, k) for s in scores])) for k in ("accuracy", "fp", "fn"))
    )
