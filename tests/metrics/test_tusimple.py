from __future__ import annotations

import numpy as np
import pytest

from clearlane.metrics.tusimple import LaneScore, ego_lane_indices, lane_angle, score_frame

ROWS = list(range(160, 720, 10))


def lane(x0, slope, start=0):
    return [int(x0 + slope * (y - 720)) if i >= start else -2 for i, y in enumerate(ROWS)]


GT = [lane(300, -0.8), lane(700, 0.1), lane(1100, 0.9), lane(60, -1.6, start=20)]


def test_perfect_prediction_scores_one():
    s = score_frame(GT, GT, ROWS)
    assert (s.accuracy, s.fp, s.fn) == (1.0, 0.0, 0.0)


def test_shift_beyond_threshold_is_a_miss_and_inside_is_a_hit():
    inside = [[x + 15 if x >= 0 else x for x in g] for g in GT]
    assert score_frame(inside, GT, ROWS).accuracy == 1.0
    s = score_frame([[x + 40 for x in GT[1]]], [GT[1]], ROWS)
    assert (s.accuracy, s.fp, s.fn) == (0.0, 1.0, 1.0)


def test_rows_absent_in_both_count_as_agreeing():
    shifted = [[x + 60 if x >= 0 else x for x in GT[3]]]
    assert score_frame(shifted, [GT[3]], ROWS).accuracy == pytest.approx(20 / len(ROWS))


def test_threshold_widens_with_the_lane_angle():
    steep = [lane(300, -2.0)]
    shifted = [[x + 35 if x >= 0 else x for x in steep[0]]]  # 35 px < 20 / cos(atan(2)) = 44.7
    assert score_frame(shifted, steep, ROWS).accuracy == 1.0
    assert lane_angle(np.array(steep[0], float), np.array(ROWS, float)) == pytest.approx(
        np.arctan(-2.0), abs=0.01
    )


def test_threshold_scales_with_image_width():
    shifted = [[x + 12 if x >= 0 else x for x in GT[1]]]
    assert score_frame(shifted, [GT[1]], ROWS, image_width=1280).accuracy == 1.0
    assert score_frame(shifted, [GT[1]], ROWS, image_width=512).accuracy < 0.1


def test_missing_lane_and_extra_lane():
    s = score_frame(GT[:2], GT[:3], ROWS)
    assert s.fn == pytest.approx(1 / 3) and s.fp == 0.0
    s = score_frame(GT[:3] + [lane(900, 0.3)], GT[:3], ROWS)
    assert s.fp == pytest.approx(1 / 4) and s.accuracy == 1.0


def test_a_labelled_lane_without_points_counts_as_lane_py_counts_it():
    """Worked by hand from the official ``LaneEval.bench``: the empty lane's best match is
    the prediction absent on the most rows; it is missed, and counts in the means."""
    empty = [-2] * len(ROWS)
    s = score_frame(GT[:2], GT[:2] + [empty], ROWS)
    assert s.accuracy == pytest.approx(2 / 3) and s.fn == pytest.approx(1 / 3) and s.fp == 0.0
    # a prediction absent on every row matches it
    s = score_frame(GT[:2] + [empty], GT[:2] + [empty], ROWS)
    assert s.accuracy == 1.0 and s.fn == 0.0
    # no labelled lane: accuracy 0, with or without predictions (lane.py divides by 1)
    assert score_frame([], [], ROWS) == LaneScore(0.0, 0.0, 0.0)
    assert score_frame(GT[:2], [], ROWS) == LaneScore(0.0, 1.0, 0.0)
    assert score_frame(GT[:3], [], ROWS) == LaneScore(0.0, 0.0, 1.0)  # more than 2 extra


def test_wrong_length_lanes_are_an_error():
    with pytest.raises(ValueError, match="h_sample"):
        score_frame([[1, 2, 3]], GT, ROWS)


def test_ego_lanes_are_nearest_the_centre_at_the_bottom():
    assert ego_lane_indices(GT, ROWS, image_width=1280, image_height=720) == (0, 1)
