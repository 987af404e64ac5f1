from __future__ import annotations

import numpy as np
import pytest

from clearlane.lanes.binarize import (
    binarize,
    cross_threshold,
    lab_b,
    percentile_u8,
    raised_dots,
    top_hat,
)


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


def test_raised_dots_keeps_rows_of_small_blobs_and_drops_the_rest():
    mask = np.zeros((200, 120), np.uint8)
    for y in range(20, 200, 30):  # a row of 3x3 dots 30 rows apart
        mask[y : y + 3, 40:43] = 255
    mask[100:103, 90:93] = 255  # a lone speck
    mask[50:53, 70:82] = 255  # a blob too wide for a dot (and another 30 rows below)
    mask[80:83, 70:82] = 255
    mask[150, 10] = mask[180, 10] = 255  # aligned, but single pixels
    out = raised_dots(mask, max_px=5, stretch_px=13, align_px=3, spacing_px=(8, 80))
    assert out.dtype == np.uint8 and set(np.unique(out)) <= {0, 255}
    # every dot is drawn, stretched to 13 rows around it
    for y in range(20, 200, 30):
        assert out[max(0, y - 6) : y + 9, 40:43].all()
    assert not out[:, 60:].any()  # the speck and the wide blobs
    assert not out[:, :20].any()  # the single pixels
    assert not raised_dots(np.zeros_like(mask)).any()


def test_binarize_puts_back_the_dots_the_vertical_opening_drops():
    img = np.full((240, 160, 3), 90, np.uint8)
    img[:, 30:36] = 225  # a painted line survives the opening
    for y in range(10, 240, 24):
        img[y : y + 3, 110:113] = 235  # dots 3 rows tall: shorter than the opening
    kw = {"vertical_open_px": 7}
    with_dots, without = binarize(img, **kw), binarize(img, dot_contrast=0, **kw)
    assert with_dots[:, 32].all() and without[:, 32].all()
    assert not without[:, 100:].any()
    assert with_dots[10:13, 111].all() and with_dots[:, 100:].sum() > 10 * 9 * 255


def test_strong_paint_raises_the_white_threshold_over_faint_ridges():
    img = np.full((200, 300, 3), 100, np.uint8)
    img[:, 60:66] = 230  # fresh paint, +130
    img[:, 200:204] = 112  # a faint ridge, +12: a concrete joint's bright shoulder
    raised = binarize(img, white_tophat_floor=10, white_tophat_min=60)
    sensitive = binarize(img, white_tophat_floor=10, white_tophat_min=60, white_peak_fraction=0)
    assert raised[:, 62].all() and sensitive[:, 62].all()
    assert not raised[:, 195:210].any()
    assert sensitive[:, 201].all()


def test_exposure_gain_lifts_a_dim_road_to_the_reference_and_leaves_a_lit_one():
    from clearlane.lanes.binarize import exposure_gain

    rng = np.random.default_rng(1)
    lit = rng.integers(0, 200, (120, 160, 3), dtype=np.uint8)
    lit[60:, 70:75] = 250  # bright paint in the road box
    box = (0, 60, 160, 120)
    assert exposure_gain(lit, box) == 1.0
    for k in (0.5, 0.3):
        dim = (lit * k).astype(np.uint8)
        g = exposure_gain(dim, box)
        assert 1.0 < g <= 4.0 and abs(g * np.percentile(dim[60::8, ::8, 2], 99) - 128) < 4
    assert exposure_gain((lit * 0.05).astype(np.uint8), box) == 4.0  # capped: noise stays
    assert exposure_gain(lit[:0], None) == 1.0 and exposure_gain(lit, box, max_gain=1) == 1.0


@pytest.mark.parametrize("shape", [(1, 1, 3), (2, 2, 3), (1, 4, 3), (3, 3), (5, 1)])
def test_exposure_gain_reads_a_frame_of_a_few_pixels(shape):
    """A plane of 4 values or fewer is no scalar to OpenCV's compare (it raised there, so
    ``clearlane derain`` on a 4x4 image stopped with a traceback)."""
    from clearlane.lanes.binarize import exposure_gain

    for level, expected in ((200, 1.0), (32, 4.0)):
        img = np.full(shape, level, np.uint8)
        assert exposure_gain(img, stride=1, channel=None) == pytest.approx(expected)
        if len(shape) == 3:
            assert exposure_gain(img, stride=1) == pytest.approx(expected)
