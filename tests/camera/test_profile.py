"""The fused undistortion + bird's-eye maps."""

from __future__ import annotations

import numpy as np

from clearlane.camera.profile import BirdsEyeMapper
from synthetic import synthetic_profile


def test_the_fused_maps_are_bev_to_image_over_the_grid():
    # BirdsEyeMapper builds its maps with OpenCV's rectification map; they must be the
    # numpy mapping of every bird's-eye pixel, rounded to float32
    m = BirdsEyeMapper(synthetic_profile())
    w, h = m.view.size_px
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    src = m.bev_to_image(np.column_stack([u.ravel(), v.ravel()])).reshape(h, w, 2)
    np.testing.assert_allclose(m._source, src.astype(np.float32), rtol=0, atol=1e-3)
