"""The fused undistortion + bird's-eye maps."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from clearlane.camera.profile import BirdsEyeMapper, CameraProfile
from synthetic import synthetic_profile


def _barrel(k1: float) -> CameraProfile:
    """The Udacity camera with a stronger radial term only: its fold falls in the view."""
    prof = CameraProfile.load("udacity")
    cal = replace(prof.calibration, dist_coeffs=np.array([k1, 0.0, 0.0, 0.0, 0.0]))
    return replace(prof, calibration=cal)


@pytest.mark.parametrize(
    ("profile", "folds_in_view"),
    [(synthetic_profile(), False), (CameraProfile.load("udacity"), True), (_barrel(-0.6), True)],
    ids=["ideal", "udacity", "strong barrel"],
)
def test_the_fused_maps_are_bev_to_image_over_the_grid(profile, folds_in_view):
    # BirdsEyeMapper builds its maps with OpenCV's rectification map; they must be the
    # numpy mapping of every bird's-eye pixel, rounded to float32, and read nothing (and
    # count as outside the frame) where that mapping is past the lens model's fold
    m = BirdsEyeMapper(profile)
    w, h = m.view.size_px
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    src = m.bev_to_image(np.column_stack([u.ravel(), v.ravel()])).reshape(h, w, 2)
    past = np.isnan(src).any(axis=2)
    np.testing.assert_allclose(m._source[~past], src[~past].astype(np.float32), rtol=0, atol=1e-3)
    assert (m._source[past] == -1).all() and not m.valid[past].any()
    # the strong barrel's 5700 folded pixels read inside the frame before they were cut
    assert past.any() == folds_in_view
