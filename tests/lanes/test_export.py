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
