from __future__ import annotations

import numpy as np
import pytest

from clearlane.lanes.search import (
    MarkingPixels,
    fit_lane,
    fit_lane_pair,
    histogram_bases,
    sliding_window_search,
)
from clearlane.types import FitFailure


def quadratic_points(coeffs, n=400, noise=0.0, seed=0, y0=20, y1=470):
    rng = np.random.default_rng(seed)
    ys = rng.uniform(y0, y1, n)
    xs = np.polyval(coeffs, ys) + rng.normal(0, noise, n) if noise else np.polyval(coeffs, ys)
    return xs, ys


def test_fit_is_exact_on_a_noiseless_quadratic():
    truth = np.array([2e-4, -0.1, 160.0])
    xs, ys = quadratic_points(truth)
    fit = fit_lane(xs, ys, image_height=480)
    np.testing.assert_allclose(fit.coeffs, truth, rtol=1e-6, atol=1e-6)
    assert fit.rmse_px < 1e-6


def test_fit_is_invariant_to_point_order():
    xs, ys = quadratic_points(np.array([1e-4, 0.05, 200.0]), noise=1.5)
    perm = np.random.default_rng(1).permutation(xs.size)
    a = fit_lane(xs, ys, image_height=480)
    b = fit_lane(xs[perm], ys[perm], image_height=480)
    np.testing.assert_allclose(a.coeffs, b.coeffs, rtol=1e-9)


@pytest.mark.parametrize(("n", "y1", "why"), [(50, 470, "pixels"), (400, 80, "span")])
def test_fit_failure_is_falsy_and_says_why(n, y1, why):
    xs, ys = quadratic_points(np.array([0, 0, 100.0]), n=n, y1=y1)
    fit = fit_lane(xs, ys, image_height=480, min_pixels=150)
    assert isinstance(fit, FitFailure) and not fit
    assert why in fit.reason


def test_pair_fit_shares_shape_and_lets_a_sparse_side_borrow_it():
    shape = np.array([1.5e-4, -0.08, 0.0])
    xl, yl = quadratic_points(shape + [0, 0, 160], n=600, noise=1.0, seed=2)
    xr, yr = quadratic_points(shape + [0, 0, 320], n=40, noise=1.0, seed=3, y0=400, y1=470)
    left, right = fit_lane_pair((xl, yl), (xr, yr), image_height=480)
    assert left and right
    rows = np.linspace(0, 479, 20)
    assert np.abs(np.polyval(right.coeffs, rows) - np.polyval(shape + [0, 0, 320], rows)).max() < 2
    # alone, 40 pixels over 70 rows cannot be fitted
    assert not fit_lane(xr, yr, image_height=480)


def test_pair_fit_lets_two_well_supported_sides_keep_their_own_shapes():
    # lines that converge in the view (its pitch is off for this frame): a shared shape
    # would put one of them up to 20 px off at the far end
    left_true = np.array([0.0, 0.02, 150.0])
    right_true = np.array([0.0, -0.02, 330.0])
    xl, yl = quadratic_points(left_true, n=1200, noise=1.0, seed=7, y0=10)
    xr, yr = quadratic_points(right_true, n=1000, noise=1.0, seed=8, y0=10)
    xs, ys = quadratic_points(right_true, n=300, noise=1.0, seed=9, y0=10)  # sparse
    rows = np.linspace(0, 479, 20)
    left, right = fit_lane_pair((xl, yl), (xr, yr), image_height=480)
    for fit, true in ((left, left_true), (right, right_true)):
        assert np.abs(fit.x_at(rows) - np.polyval(true, rows)).max() < 1.5
    _, shared = fit_lane_pair((xl, yl), (xr, yr), image_height=480, own_shape_pixels=0)
    assert np.abs(shared.x_at(rows) - np.polyval(right_true, rows)).max() > 5
    # a sparse side still takes the shared shape
    _, sparse = fit_lane_pair((xl, yl), (xs, ys), image_height=480)
    _, joint = fit_lane_pair((xl, yl), (xs, ys), image_height=480, own_shape_pixels=0)
    assert np.allclose(sparse.coeffs, joint.coeffs)


def test_pair_fit_resists_outliers():
    shape = np.array([0.0, 0.0, 0.0])
    xl, yl = quadratic_points(shape + [0, 0, 160], n=500, seed=4)
    xr, yr = quadratic_points(shape + [0, 0, 320], n=500, seed=5)
    rng = np.random.default_rng(6)
    blob_x, blob_y = rng.uniform(175, 200, 120), rng.uniform(430, 479, 120)  # texture blob
    left, _ = fit_lane_pair((np.r_[xl, blob_x], np.r_[yl, blob_y]), (xr, yr), image_height=480)
    assert abs(left.x_at(479.0) - 160) < 3


def binary_with_lines(xs=(160, 320), width=5, h=480, w=480):
    img = np.zeros((h, w), np.uint8)
    for x in xs:
        img[:, x - width // 2 : x + width // 2 + 1] = 255
    return img


def test_histogram_picks_the_pair_spaced_like_a_lane():
    img = binary_with_lines((60, 160, 320))  # a strong neighbour line at 60
    img[:, 55:66] = 255
    left, right = histogram_bases(MarkingPixels(img), center_x=240, lane_px=160)
    assert abs(left - 160) <= 3 and abs(right - 320) <= 3


def test_windows_follow_a_line_through_gaps():
    img = binary_with_lines((200,))
    img[100:300] = 0  # a long gap, as between dashes
    px = MarkingPixels(img)
    idx = sliding_window_search(px, 200, n_windows=9, margin_px=30, recenter_min=20)
    assert idx.size > 0
    assert np.all(np.abs(px.xs[idx] - 200) <= 3)


def test_marking_pixels_strip_offset_maps_back():
    img = binary_with_lines((200,))
    strip = np.ascontiguousarray(img[:, 150:260])
    px = MarkingPixels(strip, x_offset=150, shape=img.shape)
    assert px.shape == img.shape
    assert set(np.unique(px.xs)) == set(range(198, 203))


def test_marking_pixels_of_a_row_subsampled_strip_are_in_full_rows():
    img = binary_with_lines((200,))
    px = MarkingPixels(np.ascontiguousarray(img[::2]), shape=img.shape, row_step=2)
    full = MarkingPixels(img)
    assert px.shape == img.shape
    assert set(np.unique(px.ys)) == set(np.unique(full.ys[full.ys % 2 == 0]))
    assert np.all(np.diff(px.ys) >= 0)  # still sorted by row: windows stay slices


def test_strip_span_pads_and_clamps_to_the_view():
    from clearlane.lanes.search import strip_span

    assert strip_span(np.array([100.2, 140.7]), pad_px=10, width_px=400) == (90, 151)
    assert strip_span(np.array([-30.0, 20.0]), pad_px=10, width_px=400) == (0, 30)
    assert strip_span(np.array([390.0, 420.0]), pad_px=10, width_px=400) == (380, 400)
    assert strip_span(np.array([500.0, 600.0]), pad_px=10, width_px=400) == (400, 400)
    assert strip_span(np.array([np.nan, 50.0, np.inf]), pad_px=5, width_px=400) == (45, 55)
    assert strip_span(np.array([np.nan]), pad_px=5, width_px=400) == (0, 0)
