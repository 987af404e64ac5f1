"""Lanes sampled on fixed image rows (TuSimple's ``h_samples``), for export and scoring."""

from __future__ import annotations

import numpy as np

from ..camera.profile import BirdsEyeMapper
from ..metrics.tusimple import ABSENT
from ..types import LaneFit, Lanes


def sample_rows(
    fit: LaneFit,
    mapper: BirdsEyeMapper,
    rows_px: np.ndarray,
    *,
    extend_factor: float = 3.0,
    near_factor: float = 0.25,
    image_width: int,
) -> np.ndarray:
    """x in image pixels of a bird's-eye fit at the given image rows; -2 where absent.

    The quadratic is used where the fit had marking pixels, from the view's near end up to
    the farthest supporting row (``fit.y_span_px[0]``); beyond it the line goes on along
    its tangent there, up to ``extend_factor`` view lengths past the view's far end. A
    quadratic fitted over a few near dashes bends wherever it is extrapolated (the TuSimple
    sample's 8260 hooked away near the horizon); the tangent does not. Before the view's
    near end, the same along the tangent at the near row, up to ``near_factor`` view
    lengths nearer, and never past the camera: a view that starts a little above the
    frame's bottom (``--camera auto`` keeps clear of a bonnet) would otherwise leave the
    lines' nearest image rows empty; rows on the bonnet (the profile's ``hood_row_px`` and
    below) stay empty. (The polylines drawn on frames,
    :func:`~clearlane.lanes.detectors.describe`, keep the quadratic over the view. A
    tracked line keeps the rows it was measured on; one predicted over a coasted frame,
    or carried between searches, spans the whole view, so there the tangent starts at the
    view's far end.)

    Args:
        fit: the line in bird's-eye pixels.
        rows_px: (N,) image rows.
        extend_factor, near_factor: how far past the view's far and near ends to extend,
            in view lengths.
        image_width: points outside [0, width) are absent.
    """
    h = mapper.view.size_px[1]
    a, b, _ = fit.coeffs
    y_far = float(np.clip(fit.y_span_px[0], 0, h - 1))  # the farthest supported row
    ys_in = np.linspace(h - 1, y_far, 64)
    x_in = fit.x_at(ys_in)
    slope = 2 * a * y_far + b  # dx/dy there
    ys_out = np.linspace(y_far, -extend_factor * h, 96)[1:]
    x_out = x_in[-1] + slope * (ys_out - y_far)
    near_slope = 2 * a * (h - 1) + b
    ys_near = np.linspace(h - 1 + near_factor * h, h - 1, 16)[:-1]
    x_near = x_in[0] + near_slope * (ys_near - (h - 1))
    bev = np.column_stack([np.r_[x_near, x_in, x_out], np.r_[ys_near, ys_in, ys_out]])
    img = mapper.bev_to_image(bev)
    # image rows fall monotonically as bird's-eye rows go far; interpolate x on rising
    # rows, and stop where they stop rising (points past the camera fold back)
    yi, xi = img[::-1, 1], img[::-1, 0]
    keep = np.isfinite(yi) & np.isfinite(xi) & np.r_[True, np.diff(yi) > 0]
    n_far = len(ys_out) + len(ys_in)  # the near extension comes last in this order
    bad = np.flatnonzero(~keep[n_far:])
    if bad.size:
        keep[n_far + bad[0] :] = False
    yi, xi = yi[keep], xi[keep]
    rows = np.asarray(rows_px, float)
    x = np.interp(rows, yi, xi, left=np.nan, right=np.nan)
    inside = np.isfinite(x) & (x >= 0) & (x < image_width) & (rows >= yi[0]) & (rows <= yi[-1])
    hood = mapper.profile.hood_row_px
    if hood is not None:  # the road stops at the bonnet
        inside &= rows < hood
    return np.where(inside, np.round(x), ABSENT)


def lanes_to_rows(
    lanes: Lanes,
    mapper: BirdsEyeMapper,
    rows_px: np.ndarray,
    *,
    image_width: int,
    extend_factor: float = 3.0,
) -> list[list[int]]:
    """The frame's lines, left to right (:attr:`Lanes.lines`: the ego pair and those
    beyond it), as TuSimple lane lists."""
    out = []
    for line in lanes.lines:
        xs = sample_rows(
            line.fit, mapper, rows_px, image_width=image_width, extend_factor=extend_factor
        )
        out.append([int(v) for v in xs])
    return out
