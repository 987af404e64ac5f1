from __future__ import annotations

import numpy as np
import pytest

from clearlane.lanes.binarize import binarize, cross_threshold, lab_b, percentile_u8, top_hat


def road(h=200, w=300, level=90):
    return np.full((h, w), level, np.uint8)


def test_top_hat_keeps_narrow_and_drops_wide_bright_areas():
    img = road()
    img[:, 50:56] = 200  # marking, 6 px
    img[:, 150:260] = 200  # sunlit concrete, 110 px
    th = top_hat(img, kernel_px=31)
    assert th[:, 52].min() >= 100
    assert th[:, 200].max() == 0


def test_cross_threshold_rejects_the_edge_of_a_plateau_but_keeps_a_line():
    img = road()
    img[:, 50:56] = 200
    img[:, 150:] = 200  # a bright area: its edge is brighter than the left arm only
    mask = cross_threshold(img, arm_px=9, gap_px=4, margin=10, vertical=False)
    assert mask[:, 52].all()
    assert not mask[:, 145:160].any()


def test_cross_threshold_vertical_arms_add_horizontal_structures():
    img = road()
    img[100:104, :] = 200  # a bumper edge across the view
    assert not cross_threshold(img, arm_px=9, gap_px=4, margin=10, vertical=False)[101].any()
    assert cross_threshold(img, arm_px=9, gap_px=4, margin=10, vertical=True)[101, 50:250].all()


def test_lab_b_is_high_for_yellow_and_neutral_for_grey():
    img = np.zeros((4, 4, 3), np.uint8)
    img[:2] = (0, 200, 230)  # BGR yellow
    img[2:] = (128, 128, 128)
    b = lab_b(img)
    assert b[0, 0] > 170 and abs(int(b[3, 3]) - 128) <= 2


@pytest.mark.parametrize("q", [50, 90, 99])
def test_percentile_u8_matches_numpy(q):
    img = np.random.default_rng(0).integers(0, 256, (100, 100), dtype=np.uint8)
    assert abs(percentile_u8(img, q) - np.percentile(img, q)) <= 1


def test_binarize_finds_white_and_yellow_lines_and_nothing_else():
    img = np.full((200, 300, 3), 90, np.uint8)
    img[:, 60:66] = (40, 200, 230)  # yellow
    img[:, 230:236] = (225, 225, 225)  # white
    out = binarize(img)
    assert out.dtype == np.uint8 and set(np.unique(out)) <= {0, 255}
    assert out[:, 62].all() and out[:, 232].all()
    assert not out[:, 100:200].any()


def test_binarize_is_deterministic_and_does_not_touch_its_input():
    img = np.random.default_rng(3).integers(0, 256, (120, 160, 3), dtype=np.uint8)
    copy = img.copy()
    assert np.array_equal(binarize(img), binarize(img))
    assert np.array_equal(img, copy)
