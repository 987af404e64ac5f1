from __future__ import annotations

import numpy as np

from clearlane.camera.profile import BirdsEyeMapper
from clearlane.lanes.export import sample_rows
from clearlane.metrics.tusimple import ABSENT
from clearlane.types import LaneFit
from synthetic import synthetic_profile


def _setup():
    mapper = BirdsEyeMapper(synthetic_profile())
    w, h = mapper.view.size_px
    iw, ih = mapper.profile.image_size
    near_row = float(mapper.bev_to_image(np.array([[w / 2, h - 1.0]]))[0, 1])
    return mapper, w, h, iw, ih, near_row


def test_a_straight_line_goes_on_exactly_below_the_view():
    mapper, w, h, iw, ih, near_row = _setup()
    fit = LaneFit(np.array([0.0, 0.05, 0.42 * w]), (0.0, h - 1.0), 800, 1.0)
    rows = np.arange(int(near_row) + 1, ih, 2, dtype=float)
    assert rows.size > 3, "the synthetic view should start above the frame's bottom"
    got = sample_rows(fit, mapper, rows, image_width=iw)
    # the same ground line, mapped point by point through the camera (up to where its
    # rows stop rising: the camera)
    ys = np.linspace(h - 1, h - 1 + 0.25 * h, 400)
    img = mapper.bev_to_image(np.column_stack([fit.x_at(ys), ys]))
    rising = np.r_[True, np.diff(img[:, 1]) > 0]
    img = img[: np.argmin(rising) if not rising.all() else len(img)]
    want = np.interp(rows, img[:, 1], img[:, 0], left=np.nan, right=np.nan)
    seen = got != ABSENT
    assert seen.sum() > 10  # most rows below the view's near end have the line now
    assert np.all(np.isfinite(want[seen]))
    np.testing.assert_allclose(got[seen], want[seen], atol=1.0)


def test_the_near_extension_never_folds_back_past_the_camera():
    mapper, w, h, iw, _, _ = _setup()
    fit = LaneFit(np.array([1e-4, -0.02, 0.6 * w]), (0.0, h - 1.0), 800, 1.0)
    rows = np.arange(0, mapper.profile.image_size[1], 1, dtype=float)
    got = sample_rows(fit, mapper, rows, image_width=iw, near_factor=100.0)
    seen = np.flatnonzero(got != ABSENT)
    # one unbroken run of rows, and x moves smoothly along it (no jump from a point
    # behind the camera projected back into the frame)
    assert np.all(np.diff(seen) == 1)
    assert np.abs(np.diff(got[seen])).max() < 25


def test_beyond_its_farthest_pixels_a_curved_fit_goes_on_along_its_tangent():
    """Rows the fit had pixels on follow the quadratic; farther rows follow the tangent at
    the farthest supported row, a straight line on the road (so straight in the bird's-eye
    view), not the quadratic bending away."""
    mapper, w, h, iw, ih, _ = _setup()
    a, b, c = 4e-4, -0.3, 0.5 * w
    y_far = 0.5 * h  # pixels only on the near half of the view
    fit = LaneFit(np.array([a, b, c]), (y_far, h - 1.0), 400, 1.0)
    rows = np.arange(0, ih, 1, dtype=float)
    got = sample_rows(fit, mapper, rows, image_width=iw)
    seen = got != ABSENT
    # each sampled point back in the bird's-eye view (x from the image, at its row)
    pts = np.column_stack([got[seen], rows[seen]])
    bev = mapper.image_to_bev(pts)
    near = bev[:, 1] >= y_far + 2
    far = bev[:, 1] <= y_far - 2
    assert near.sum() > 10 and far.sum() > 10
    np.testing.assert_allclose(bev[near, 0], fit.x_at(bev[near, 1]), atol=1.5)
    tangent = fit.x_at(y_far) + (2 * a * y_far + b) * (bev[far, 1] - y_far)
    # x is rounded to whole image pixels, which span more of the road the farther they are
    np.testing.assert_allclose(bev[far, 0], tangent, atol=3.0)
    # and the quadratic itself would have been far off there
    assert np.abs(fit.x_at(bev[far, 1]) - tangent).max() > 20


def test_no_line_is_exported_onto_the_bonnet():
    from dataclasses import replace

    mapper, w, h, iw, ih, near_row = _setup()
    fit = LaneFit(np.array([0.0, 0.05, 0.42 * w]), (0.0, h - 1.0), 800, 1.0)
    rows = np.arange(0, ih, 2, dtype=float)
    free = sample_rows(fit, mapper, rows, image_width=iw)
    hood = int(near_row) + 6  # the bonnet starts just below the view's near end
    bonnet = BirdsEyeMapper(replace(mapper.profile, hood_row_px=hood))
    got = sample_rows(fit, bonnet, rows, image_width=iw)
    assert (free[rows >= hood] != ABSENT).any()  # without it the line goes on down there
    assert np.all(got[rows >= hood] == ABSENT)
    np.testing.assert_array_equal(got[rows < hood], free[rows < hood])
