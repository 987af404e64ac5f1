"""Lane lines beyond the ego pair: the neighbouring lanes' lines, found from the ego lane.

The ego lane's two lines give the road's shape and the lane width in the bird's-eye view;
the next line out on each side is where the ego line would be shifted by one lane width,
and the one after by two. Each is searched in a band around that prediction (or around
its own tracked prediction) in a wider bird's-eye view, fitted with the ego lane's
curvature, and kept only when it is supported, straight along its band and about one
lane width from the line inside it.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace

import cv2
import numpy as np

from ..camera.profile import BirdsEyeMapper
from ..types import FitFailure, LaneFit, quadratic
from .binarize import ThresholdConfig, binarize
from .geometry import even_rows
from .search import (
    BAND_MARGIN_PX,
    MarkingPixels,
    _raw_coeffs,
    _robust_lstsq,
    strip_span,
    too_little,
)


@dataclass(frozen=True)
class NeighbourConfig:
    """Options of the search for lines beyond the ego pair.

    Attributes:
        count: lines searched beyond each ego line: 1 (the default) finds the
            neighbouring lanes' outer lines, 2 also the lines two lanes over (on the
            TuSimple sample those were mostly kerbs and shoulder lines its labels leave
            out), 0 turns the search off.
        reach_lanes: half-width of the wide bird's-eye view the search reads, in lane
            widths from the camera's axis (3: two lanes over on each side and a margin).
        search_margin: half-width of the band around a line predicted from the ego lane,
            as a fraction of the lane width (the lane widths of a road differ by ~10 %).
        band_margin_px: half-width of the band around a line's own tracked prediction.
        min_pixels: fewest marking pixels (full-resolution count) for a line.
        min_span: the pixels must cover this fraction of the view's rows.
        max_rmse_px: largest residual of the fit; a band across texture or a car fails it.
        gap_lanes: allowed distance to the line inside, in ego lane widths, at the near
            and far ends of the line's support.
        max_gap_change: how much that distance may change between those ends, in lane
            widths: lines of a road are parallel, a car's or a barrier's edge is not.
        row_step: read every n-th bird's-eye row (as the ego band search does).
        tracked_row_step: the same around the lines' own tracked predictions, which
            already fix their place and shape.
        white_tophat: the white top-hat level a marking pixel needs, fixed (the ego
            search adapts its level to the paint in view; a strip one lane out often holds
            one faint far line and nothing else, and a fixed level keeps each line's
            verdict independent of what the other strips hold).
        tracked_every: in tracked video, measure the lines beyond every n-th frame and
            carry them on their filters in between (they cost about as much as the ego
            pair's band search). The filters hold each line's offset from the ego line,
            which is measured every frame, so a carried line moves with the car's drift
            (docs/benchmarks.md compares the carried lines with each frame's own search).
    """

    count: int = 1
    reach_lanes: float = 3.0
    search_margin: float = 0.22
    band_margin_px: int = BAND_MARGIN_PX
    min_pixels: int = 50
    min_span: float = 0.15
    max_rmse_px: float = 6.0
    gap_lanes: tuple[float, float] = (0.7, 1.35)
    max_gap_change: float = 0.15
    row_step: int = 2
    tracked_row_step: int = 4
    tracked_every: int = 4
    white_tophat: int = 15

    def __post_init__(self) -> None:
        if not 0 <= self.count <= 2:
            raise ValueError(f"count {self.count}: 0, 1 or 2 lines beyond each ego line")
        if min(self.tracked_every, self.row_step, self.tracked_row_step) < 1:
            raise ValueError("tracked_every, row_step and tracked_row_step are 1 or more")


def _lane_width(left: LaneFit, right: LaneFit) -> np.ndarray:
    """The ego lane's width along the view, as a polynomial in bird's-eye rows."""
    return right.coeffs - left.coeffs


def neighbour_indices(count: int) -> tuple[int, ...]:
    """Indices searched, inner before outer on each side: (-2, 2, -3, 3) for count 2."""
    return tuple(i for k in range(2, 2 + count) for i in (-k, k))


def fit_with_shape(
    xs: np.ndarray,
    ys: np.ndarray,
    curvature: float,
    *,
    image_height: int,
    min_pixels: int,
    min_span: float,
    row_step: int = 1,
    robust_px: float = 4.0,
) -> LaneFit | FitFailure:
    """``x = a y^2 + b y + c`` with ``a`` given (the ego lane's curvature term), robustly.

    A neighbouring line is seen shorter and sparser than the ego lines, so it borrows the
    curvature of the lane it runs beside and fits its own heading and offset, with the
    Cauchy reweighting of :func:`~clearlane.lanes.search.fit_lane_pair`.

    Args:
        xs, ys: (N,) marking pixels in bird's-eye px.
        curvature: ``a`` in bird's-eye px (``LaneFit.coeffs[0]``).
        row_step: the pixels sample every n-th row; counts are scaled to full rows.
    """
    y = ys.astype(np.float64)
    checks = {"min_pixels": min_pixels, "min_span": min_span, "height": image_height}
    failure = too_little(int(xs.size) * row_step, y, **checks)
    if failure is not None:
        return failure
    y_mid = 0.5 * image_height
    t = (y - y_mid) / y_mid
    at = curvature * y_mid**2
    x = xs.astype(np.float64) - at * t * t
    design = np.column_stack([t, np.ones_like(t)])
    try:
        (bt, ct), _ = _robust_lstsq(design, x, iterations=3, scale_px=robust_px)
    except np.linalg.LinAlgError:
        return FitFailure("degenerate rows", int(xs.size) * row_step)
    resid = np.abs(x - (bt * t + ct))
    # support and residual over the pixels on the line: a band one lane out also crosses
    # cars and kerbs, which the reweighting set aside
    on = resid < 3 * robust_px
    n = int(on.sum()) * row_step
    failure = too_little(n, y[on], **checks)
    if failure is not None:
        return failure
    y_lo, y_hi = float(y[on].min()), float(y[on].max())
    resid = resid[on]
    return LaneFit(
        _raw_coeffs(at, bt, ct, y_mid), (y_lo, y_hi), n, float(np.sqrt(np.mean(resid**2)))
    )


class NeighbourSearch:
    """Finds the lines beyond an ego pair in one frame (state: the wide view's maps).

    Args:
        mapper: the ego bird's-eye mapper; fits in and out are in its pixels.
        threshold: the binarisation at full row resolution, without marker search; its
            white level is fixed (``config.white_tophat``) and its vertical opening scaled
            to the rows read, as in the ego band search.
        lane_px: the expected lane width in bird's-eye px (used before a pair is measured).
        config: the search's options.
    """

    def __init__(
        self,
        mapper: BirdsEyeMapper,
        *,
        threshold: ThresholdConfig,
        lane_px: float,
        config: NeighbourConfig = NeighbourConfig(),
    ) -> None:
        view = mapper.view
        self.config = config
        self.height = h = view.size_px[1]
        self.lane_px = lane_px
        half = config.reach_lanes * lane_px
        # The wide view is the ego view with columns added on both sides, at the same
        # scale and rows: its pixel (x, y) is the ego pixel (x - dx, y).
        self.dx = int(np.ceil(max(0.0, half - view.vehicle_x_px)))
        width = int(np.ceil(view.vehicle_x_px + self.dx + half))
        shift = np.array([[1.0, 0.0, self.dx], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
        wide = replace(
            view,
            homography=shift @ view.homography,
            size_px=(width, h),
            vehicle_x_px=view.vehicle_x_px + self.dx,
        )
        self.mapper = BirdsEyeMapper(replace(mapper.profile, view=wide))
        self.width = width
        valid = self.mapper.valid_mask(margin_px=threshold.border_px)
        level = config.white_tophat
        threshold = replace(
            threshold, white_tophat_floor=level, white_tophat_min=level, white_peak_fraction=0.0
        )
        # per row step: the rows' valid mask, the opening over the same length of road, and
        # each column's first and last valid row (n rows and -1 where none)
        self._per_step = {}
        for step in {config.row_step, config.tracked_row_step}:
            rows = np.ascontiguousarray(valid[::step])
            seen = rows.any(axis=0)
            first = np.where(seen, rows.argmax(axis=0), len(rows))
            last = np.where(seen, len(rows) - 1 - rows[::-1].argmax(axis=0), -1)
            self._per_step[step] = (rows, threshold.at_row_step(step), first, last)
        self._pad = threshold.strip_pad_px

    def predictions(
        self, left: LaneFit, right: LaneFit, priors: Mapping[int, LaneFit] | None = None
    ) -> dict[int, tuple[np.ndarray, float]]:
        """Per index, the predicted coefficients and the band's half-width in px: a line's
        own tracked prior where given, else the ego line shifted by whole lane widths."""
        return self._predictions(_lane_width(left, right), left, right, priors)

    def _predictions(self, width, left, right, priors) -> dict[int, tuple[np.ndarray, float]]:
        m = self.config.search_margin * float(quadratic(width, np.array([0.0, self.height])).mean())
        out = {}
        for index in neighbour_indices(self.config.count):
            if priors and index in priors:
                out[index] = (priors[index].coeffs, float(self.config.band_margin_px))
                continue
            k = abs(index) - 1
            base = left.coeffs - k * width if index < 0 else right.coeffs + k * width
            out[index] = (base, m)
        return out

    def __call__(
        self,
        image: np.ndarray,
        left: LaneFit,
        right: LaneFit,
        *,
        priors: Mapping[int, LaneFit] | None = None,
    ) -> dict[int, LaneFit | FitFailure]:
        """Lines beyond the pair ``left``, ``right`` (ego bird's-eye fits) in one BGR frame.

        Returns:
            index -> the fit, or a falsy FitFailure saying why that line was not kept.
        """
        cfg, h = self.config, self.height
        # around their own tracks the lines are placed already: half the rows do
        step = cfg.tracked_row_step if priors else cfg.row_step
        valid_rows, threshold, first, last = self._per_step[step]
        width = _lane_width(left, right)
        preds = self._predictions(width, left, right, priors)
        spans, order = [], []
        out: dict[int, LaneFit | FitFailure] = {}
        for index, (coeffs, margin) in preds.items():
            xs = quadratic(coeffs, even_rows(h, 16)) + self.dx
            pad = margin + self._pad
            x0, x1 = strip_span(xs, pad_px=pad, width_px=self.width)
            if x1 - x0 < 2 * pad or last[x0:x1].max() < 0:
                out[index] = FitFailure("outside the camera's view")
                continue
            spans.append((x0, x1))
            order.append(index)
        if not spans:
            return out
        # only the rows where the camera sees any of the strips (far rows, often: the
        # near end of a line two lanes over is outside the frame)
        r0 = min(int(first[a:b].min()) for a, b in spans)
        r1 = max(int(last[a:b].max()) for a, b in spans) + 1
        # The frame's edge runs through these strips. Outside it, the edge pixels go on
        # (not black), or a sliver of verge between the road and the frame's edge would
        # pass the top-hat as a thin bright line.
        strips = self.mapper.warp_column_spans(
            image, spans, row_step=step, rows=(r0, r1), border=cv2.BORDER_REPLICATE
        )
        valid = np.hstack([valid_rows[r0:r1, a:b] for a, b in spans])
        binary = cv2.min(binarize(strips, threshold), valid)
        start = 0
        for index, (x0, x1) in zip(order, spans):
            coeffs, margin = preds[index]
            pixels = MarkingPixels(
                binary[:, start : start + x1 - x0],
                x_offset=x0 - self.dx,
                shape=(h, self.width),
                row_step=step,
            )
            pixels.ys += np.int32(r0 * step)  # the strips start at sampled row r0
            start += x1 - x0
            near = np.flatnonzero(np.abs(pixels.xs - quadratic(coeffs, pixels.ys)) < margin)
            fit = fit_with_shape(
                pixels.xs[near],
                pixels.ys[near],
                float(coeffs[0]),
                image_height=h,
                min_pixels=cfg.min_pixels,
                min_span=cfg.min_span,
                row_step=step,
            )
            if fit:  # inner lines come first in the order, so the one inside is known
                inner = out.get(index - 1 if index > 0 else index + 1)
                ego = right if index > 0 else left
                fit = self._check(fit, index, inner, ego, width)
            out[index] = fit
        return out

    def _check(
        self,
        fit: LaneFit,
        index: int,
        inner: LaneFit | FitFailure | None,
        ego: LaneFit,
        width: np.ndarray,
    ) -> LaneFit | FitFailure:
        """Residual, then distance to the line inside in lane widths over its support."""
        cfg = self.config
        if fit.rmse_px > cfg.max_rmse_px:
            return FitFailure(f"residual {fit.rmse_px:.1f} px > {cfg.max_rmse_px}", fit.support)
        if abs(index) > 2 and not isinstance(inner, LaneFit):
            # a line two lanes over with nothing kept between is more often a kerb, a
            # barrier or a car's edge than a lane line
            return FitFailure("no line kept inside it", fit.support)
        ref = inner.coeffs if isinstance(inner, LaneFit) else ego.coeffs
        y = np.array(fit.y_span_px)
        gap = np.abs(quadratic(fit.coeffs, y) - quadratic(ref, y))
        lane = np.abs(quadratic(width, y))
        lo, hi = cfg.gap_lanes
        ratio = gap / np.maximum(lane, 1e-6)
        if ratio.min() < lo or ratio.max() > hi:
            return FitFailure(
                f"{ratio.min():.2f}-{ratio.max():.2f} lane widths from the line inside",
                fit.support,
            )
        if ratio.max() - ratio.min() > cfg.max_gap_change:
            return FitFailure(
                f"not parallel: {ratio.min():.2f}-{ratio.max():.2f} lane widths from the "
                "line inside",
                fit.support,
            )
        return fit
