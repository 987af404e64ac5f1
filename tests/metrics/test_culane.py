"""The CULane F-measure: IoU of 30 px wide lanes, one-to-one matches at IoU > 0.5."""

import itertools

import numpy as np
import pytest

from clearlane.metrics.culane import (
    LaneCounts,
    best_assignment,
    iou_matrix,
    line_width_px,
    rows_to_points,
    score_frame,
)

SHAPE = (590, 1640)


def lane(x_bottom: float, slope: float = -0.8, top: float = 300.0) -> np.ndarray:
    ys = np.arange(589.0, top, -10.0)
    return np.column_stack([x_bottom + slope * (589.0 - ys), ys])


def test_a_lane_matches_itself_and_not_one_a_lane_away():
    a = lane(500.0)
    assert iou_matrix([a], [a], SHAPE, 30.0)[0, 0] == pytest.approx(1.0)
    assert iou_matrix([lane(500.0 + 400)], [a], SHAPE, 30.0)[0, 0] == 0.0
    assert score_frame([a], [a], SHAPE) == LaneCounts(1, 0, 0)
    assert score_frame([lane(900.0)], [a], SHAPE) == LaneCounts(0, 1, 1)


def test_iou_falls_with_the_shift_and_crosses_half_at_a_third_of_the_width():
    # two parallel strips w wide, shifted by d: IoU (w - d) / (w + d), 0.5 at d = w / 3
    a = lane(500.0, slope=0.0)
    ious = [iou_matrix([lane(500.0 + d, slope=0.0)], [a], SHAPE, 30.0)[0, 0] for d in range(31)]
    assert all(p >= q for p, q in itertools.pairwise(ious))
    assert ious[8] > 0.5 > ious[12]
    assert ious[10] == pytest.approx(0.5, abs=0.04)


def test_matching_is_one_to_one_and_ignores_order():
    gt = [lane(300.0), lane(800.0, 0.0), lane(1300.0, 0.8)]
    pred = [gt[2], gt[0], gt[0], lane(1600.0, 0.0)]  # a duplicate and a stray
    counts = score_frame(pred, gt, SHAPE)
    assert counts == LaneCounts(tp=2, fp=2, fn=1)
    assert counts.precision == 0.5 and counts.recall == pytest.approx(2 / 3)
    assert counts.f1 == pytest.approx(2 * 0.5 * (2 / 3) / (0.5 + 2 / 3))


def test_best_assignment_maximises_the_total_not_greedily():
    # greedy takes (0, 0) = 0.9 and leaves 0.1; the best total pairs 0-1 and 1-0
    iou = np.array([[0.9, 0.8], [0.7, 0.1]])
    assert sorted(best_assignment(iou)) == [(0, 1), (1, 0)]
    assert best_assignment(np.zeros((0, 3))) == []
    assert sorted(best_assignment(np.eye(3)[:, :2])) == [(0, 0), (1, 1)]


def test_counts_add_over_a_set_and_empty_frames_count_nothing_wrongly():
    total = LaneCounts(1, 0, 1) + LaneCounts(2, 1, 0)
    assert total == LaneCounts(3, 1, 1) and total.f1 == pytest.approx(0.75)
    assert score_frame([], [], SHAPE) == LaneCounts()
    assert LaneCounts().f1 == 0.0
    assert line_width_px(1640) == 30.0 and line_width_px(820) == 15.0


def test_rows_to_points_drops_absent_rows():
    pts = rows_to_points([10, -2, 30], [100, 110, 120])
    assert pts.tolist() == [[10.0, 100.0], [30.0, 120.0]]
