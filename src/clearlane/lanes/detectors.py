"""The two lane detectors of the chapter: basic (Sect. 3.1) and progressive (Sect. 3.2).

Both are small classes holding only per-camera state (remap maps); ``__call__`` takes an
image and returns a :class:`~clearlane.types.Lanes` with fits in bird's-eye pixels.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from ..camera.profile import BirdsEyeMapper, CameraProfile
from ..timing import StageTimer
from ..types import LANE_WIDTH_M, FitFailure, LaneFit, LaneLine, Lanes, Origin
from .binarize import ThresholdConfig, binarize, exposure_gain
from .geometry import PairCheckConfig, check_pair, even_rows, lane_metrics, pair_verdict
from .neighbours import NeighbourConfig, NeighbourSearch
from .search import (
    BAND_MARGIN_PX,
    MIN_SIDE_PIXELS,
    N_WINDOWS,
    WINDOW_MARGIN_PX,
    MarkingPixels,
    band_search,
    fit_lane,
    fit_lane_pair,
    histogram_bases,
    sliding_window_search,
    strip_span,
)


@dataclass(frozen=True)
class SearchConfig:
    """Window and band search options.

    Attributes:
        n_windows: sliding windows per line (the chapter's 9).
        margin_px: half-width of a window; wider recovers faster after a miss but admits
            neighbouring markings.
        recenter_min: pixels a window needs before it recentres.
        band_margin_px: half-width of the band around a tracked prediction; narrower is
            faster and ignores more clutter but loses a line that moves fast.
        min_pixels: fewest pixels for a fit.
        min_span: fewest rows for a fit, as a fraction of the bird's-eye height.
        joint_fit: fit both lines with a shared shape (see ``fit_lane_pair``); off, each
            line is fitted alone as in the chapter.
        own_shape_pixels, own_shape_span: with ``joint_fit``, a side with this much
            support keeps its own shape (see ``fit_lane_pair``).
        band_row_step: the band search reads every n-th bird's-eye row. Markings run
            along the rows and the prediction already fixes the shape, so half the rows
            fit as well and cost half the warp, threshold and search; pixel counts
            (support, ``min_pixels``) stay in full-resolution pixels.
    """

    n_windows: int = N_WINDOWS
    margin_px: int = WINDOW_MARGIN_PX
    recenter_min: int = 30
    band_margin_px: int = BAND_MARGIN_PX
    min_pixels: int = 150
    min_span: float = 0.35
    joint_fit: bool = True
    own_shape_pixels: int = 800
    own_shape_span: float = 0.8
    band_row_step: int = 2


def side_confidence(fit: LaneFit | None) -> float:
    """0..1 from support and residual: 800 well-fitting pixels is full confidence."""
    if fit is None:
        return 0.0
    return float(min(1.0, fit.support / 800.0) * np.exp(-fit.rmse_px / 10.0))


def _finite_run(points: np.ndarray) -> np.ndarray | None:
    """The longest run of consecutive finite rows of an (N, 2) polyline (None if under 2)."""
    ok = np.isfinite(points).all(axis=1)
    if ok.all():
        return points
    edges = np.flatnonzero(np.diff(np.r_[0, ok.astype(np.int8), 0]))
    starts, stops = edges[::2], edges[1::2]
    if starts.size == 0:
        return None
    k = int(np.argmax(stops - starts))
    return points[starts[k] : stops[k]] if stops[k] - starts[k] >= 2 else None


def describe(lanes: Lanes, mapper: BirdsEyeMapper, *, n_points: int = 24) -> Lanes:
    """Fill in metric geometry and image-space polylines from the bird's-eye fits."""
    view = mapper.view
    ys = even_rows(view.size_px[1], n_points)
    fits = [lanes.left, lanes.right, *(ln.fit for ln in lanes.neighbours)]
    known = [f for f in fits if f is not None]
    # every line in one mapping call: its per-call cost is most of a polyline's
    pts = (
        mapper.bev_to_image(np.vstack([np.column_stack([f.x_at(ys), ys]) for f in known]))
        .astype(np.float32)
        .reshape(len(known), n_points, 2)
        if known
        else ()
    )
    # points past the lens model's fold are NaN; a polyline keeps its longest finite run
    it = (_finite_run(p) for p in pts)
    polylines = [None if f is None else next(it) for f in fits]
    curv = offset = width = None
    if lanes.left is not None and lanes.right is not None:
        curv, offset, width = lane_metrics(lanes.left, lanes.right, view)
    return replace(
        lanes,
        curvature_m=curv,
        offset_m=offset,
        width_m=width,
        left_image=polylines[0],
        right_image=polylines[1],
        neighbours=tuple(replace(ln, image_px=p) for ln, p in zip(lanes.neighbours, polylines[2:])),
    )


@dataclass
class ProgressiveDetector:
    """Undistort + bird's-eye view (IPM, Eq. 20-22), colour/top-hat/cross thresholds, window or
    band search, 2nd-order fits.

    Args:
        profile: camera profile at the frame size.
        threshold, search, pair_check: stage options (pair_check: the left/right sanity test).
        lane_width_m: expected lane width; bounds the histogram's peak search.
        neighbours: the search for lines beyond the ego pair (``count=0``: ego pair only).

    Example:
        >>> det = ProgressiveDetector(CameraProfile.load("udacity"))  # doctest: +SKIP
        >>> lanes = det(frame_bgr)                                     # doctest: +SKIP
    """

    profile: CameraProfile
    threshold: ThresholdConfig = field(default_factory=ThresholdConfig)
    search: SearchConfig = field(default_factory=SearchConfig)
    pair_check: PairCheckConfig = field(default_factory=PairCheckConfig)
    lane_width_m: float = LANE_WIDTH_M
    neighbours: NeighbourConfig = field(default_factory=NeighbourConfig)

    def __post_init__(self) -> None:
        self._neighbour_search: NeighbourSearch | None = None
        self.mapper = BirdsEyeMapper(self.profile)
        self.view = self.mapper.view
        self._lane_px = self.lane_width_m / self.view.m_per_px[0]
        thr = self.threshold
        step = self.search.band_row_step
        if step < 1:
            raise ValueError(f"band_row_step {step}: use 1 (every row) or more")
        # binarize options per use, built once: the band search skips the marker search
        # and opens over the same length of road at its row step, the retry drops the
        # raised bar
        self._thr = {
            "full": thr,
            "band": replace(thr, dot_contrast=0.0).at_row_step(step),
            "sensitive": replace(thr, white_peak_fraction=0.0),
        }
        self._valid = self.mapper.valid_mask(margin_px=thr.border_px)
        self._valid_band = np.ascontiguousarray(self._valid[::step])
        self._road_box = self.mapper.source_box()
        box = self.mapper.source_box(margin_px=4)  # and the bilinear taps around it
        self._read_rows = (box[1], box[3])

    def _exposed(self, image: np.ndarray, t: StageTimer) -> tuple[np.ndarray, str]:
        """(the frame, brightened when dim (see :func:`exposure_gain`), a status note)."""
        thr = self.threshold
        gain = exposure_gain(
            image,
            self._road_box,
            reference=thr.exposure_reference,
            max_gain=thr.exposure_max_gain,
        )
        if gain <= 1.0:
            return image, ""
        with t("exposure"):
            # only the rows the view reads (a bit more than the road box): a third of a
            # dashcam frame; the rest stays black, no stage reads it
            y0, y1 = self._read_rows
            out = np.zeros_like(image)
            out[y0:y1] = cv2.convertScaleAbs(image[y0:y1], alpha=gain)
        # two decimals under x1.1: "x1.0" read as "not brightened" (a gain of 1.04)
        shown = f"{gain:.2f}" if gain < 1.1 else f"{gain:.1f}"
        return out, f"dim frame, brightened x{shown}. "

    def _binarize(self, bev: np.ndarray, valid: np.ndarray, use: str = "full") -> np.ndarray:
        return cv2.min(binarize(bev, self._thr[use]), valid)

    def warp(self, image: np.ndarray) -> np.ndarray:
        return self.mapper.warp(image)

    def binary(self, image: np.ndarray) -> np.ndarray:
        """The combined binary in bird's-eye pixels, for debugging views."""
        return self._binarize(self.warp(image), self._valid)

    def _passes(self, fits: tuple[LaneFit | FitFailure, ...]) -> bool:
        return all(fits) and check_pair(fits[0], fits[1], self.view, self.pair_check).ok

    def _fit(self, pixels: MarkingPixels, idx: np.ndarray, min_pixels: int) -> LaneFit | FitFailure:
        return fit_lane(
            pixels.xs[idx],
            pixels.ys[idx],
            image_height=pixels.shape[0],
            min_pixels=min_pixels,
            min_span=self.search.min_span,
        )

    def _fit_sides(
        self,
        sides: list[tuple[MarkingPixels, np.ndarray]],
        *,
        own_shape: bool = True,
        row_step: int = 1,
    ) -> tuple[LaneFit | FitFailure, ...]:
        """Fit both sides; with ``row_step`` > 1 the pixels sample every n-th row, and
        counts are scaled to full-resolution pixels on the way in and out."""
        s = self.search
        h = self.view.size_px[1]
        min_pixels = -(-s.min_pixels // row_step)  # ceil: counts of the sampled rows
        if s.joint_fit:
            (pl, il), (pr, ir) = sides
            fits = fit_lane_pair(
                (pl.xs[il], pl.ys[il]),
                (pr.xs[ir], pr.ys[ir]),
                image_height=h,
                min_pixels=min_pixels,
                min_span=s.min_span,
                min_side_pixels=-(-MIN_SIDE_PIXELS // row_step),
                own_shape_pixels=s.own_shape_pixels if own_shape else 0,
                own_shape_span=s.own_shape_span,
            )
        else:
            fits = tuple(self._fit(p, i, min_pixels) for p, i in sides)
        if row_step == 1:
            return fits
        return tuple(replace(f, support=f.support * row_step) for f in fits)

    def _full_search(self, pixels: MarkingPixels) -> tuple[LaneFit | FitFailure, ...]:
        s = self.search
        bases = histogram_bases(pixels, center_x=self.view.vehicle_x_px, lane_px=self._lane_px)
        empty = np.empty(0, np.int64)
        sides = [
            (
                pixels,
                empty
                if base is None
                else sliding_window_search(
                    pixels,
                    base,
                    n_windows=s.n_windows,
                    margin_px=s.margin_px,
                    recenter_min=s.recenter_min,
                ),
            )
            for base in bases
        ]
        return self._fit_sides(sides)

    def _band_fits(
        self, image: np.ndarray, prior: tuple[LaneFit, LaneFit], t: StageTimer
    ) -> tuple[LaneFit | FitFailure, ...]:
        """Warp, threshold and search only column strips around the predicted lines.

        Both strips are remapped side by side into one image, so each stage runs once.
        """
        w, h = self.view.size_px
        m = self.search.band_margin_px
        step = self.search.band_row_step
        ys = even_rows(h, 16)
        pad = m + self.threshold.strip_pad_px
        spans = [strip_span(p.x_at(ys), pad_px=pad, width_px=w) for p in prior]
        if any(x1 - x0 < 2 * pad for x0, x1 in spans):
            return (FitFailure("prediction left the view"),) * 2
        with t("warp"):
            strips = self.mapper.warp_column_spans(image, spans, row_step=step)
        with t("threshold"):
            valid = np.hstack([self._valid_band[:, a:b] for a, b in spans])
            # no marker search and no per-side shapes here: a tracked line of dots that
            # the band misses falls back to the full search, which has both; on painted
            # lines they cost 0.5 ms a frame and the shared shape jitters less
            binary = self._binarize(strips, valid, "band")
        with t("search"):
            sides, start = [], 0
            for p, (x0, x1) in zip(prior, spans):
                pixels = MarkingPixels(
                    binary[:, start : start + x1 - x0], x_offset=x0, shape=(h, w), row_step=step
                )
                sides.append((pixels, band_search(pixels, p, margin_px=m)))
                start += x1 - x0
            return self._fit_sides(sides, own_shape=False, row_step=step)

    @property
    def neighbour_search(self) -> NeighbourSearch:
        """The search beyond the ego pair, built on first use (its wide view's maps)."""
        if self._neighbour_search is None:
            self._neighbour_search = NeighbourSearch(
                self.mapper,
                threshold=replace(self._thr["full"], dot_contrast=0.0),
                lane_px=self._lane_px,
                config=self.neighbours,
            )
        return self._neighbour_search

    def _neighbour_lines(
        self, image: np.ndarray, left: LaneFit, right: LaneFit, priors, t: StageTimer
    ) -> tuple[LaneLine, ...]:
        with t("neighbours"):
            found = self.neighbour_search(image, left, right, priors=priors)
        lines = [
            LaneLine(
                i,
                f,
                Origin.PRIOR if priors and i in priors else Origin.SEARCH,
                side_confidence(f),
            )
            for i, f in found.items()
            if f
        ]
        return tuple(sorted(lines, key=lambda ln: ln.index))

    def __call__(
        self,
        image: np.ndarray,
        *,
        prior: tuple[LaneFit, LaneFit] | None = None,
        neighbour_priors: dict[int, LaneFit] | None = None,
        search_neighbours: bool = True,
        frame_index: int = 0,
    ) -> Lanes:
        """Detect lanes in one BGR frame.

        Args:
            image: (H, W, 3) uint8 BGR at the profile's size.
            prior: predicted (left, right) from a tracker: search only a band around them,
                falling back to the full window search when the band finds too little or
                the pair fails the sanity gate.
            neighbour_priors: tracked predictions of lines beyond the pair, by index
                (see :class:`~clearlane.types.LaneLine`); the others are searched one lane
                width out from the ego lines. Lines beyond are searched only when the
                pair passes the sanity gate, and not at all with ``search_neighbours``
                False (a tracker carries them on such frames).
        """
        t = StageTimer()
        origin = Origin.SEARCH
        image, status = self._exposed(image, t)
        fits: tuple[LaneFit | FitFailure, ...] = ()
        if prior is not None:
            fits = self._band_fits(image, prior, t)
            if self._passes(fits):
                origin = Origin.PRIOR
            else:
                status += "band search failed; full search. "
                fits = ()
        if not fits:
            with t("warp"):
                bev = self.mapper.warp(image)
            with t("threshold"):
                binary = self._binarize(bev, self._valid)
            with t("search"):
                fits = self._full_search(MarkingPixels(binary))
            if self.threshold.white_peak_fraction > 0 and not self._passes(fits):
                # strong paint on one side set a bar the other side's faint marking missed
                with t("threshold"):
                    binary = self._binarize(bev, self._valid, "sensitive")
                with t("search"):
                    retry = self._full_search(MarkingPixels(binary))
                if (self._passes(retry), sum(map(bool, retry))) > (False, sum(map(bool, fits))):
                    fits = retry
                    status += "sensitive threshold. "
        left, right = (f if f else None for f in fits)
        reasons = [f"{side}: {f.reason}" for side, f in zip(("left", "right"), fits) if not f]
        conf = 0.5 * (side_confidence(left) + side_confidence(right))
        neighbours: tuple[LaneLine, ...] = ()
        plausible, why = pair_verdict(left, right, self.view, self.pair_check)
        if not plausible:
            conf *= 0.5
            reasons.append(why)
        elif left is not None and right is not None and self.neighbours.count and search_neighbours:
            neighbours = self._neighbour_lines(image, left, right, neighbour_priors, t)
        if left is None and right is None:
            origin = Origin.NONE
        lanes = Lanes(
            frame_index,
            left,
            right,
            origin,
            confidence=conf,
            timings_ms=t.ms,
            status=(status + "; ".join(reasons)).strip(),
            neighbours=neighbours,
            plausible=plausible,
        )
        return lanes


@dataclass
class BasicDetector:
    """The basic detector (Sect. 3.1): gray, Gaussian, Canny, ROI, probabilistic Hough.

    The region of interest is the road patch of the camera profile's bird's-eye view within
    ``roi_lanes`` lane widths of the camera's axis, projected into the image (a trapezoid;
    for the Udacity camera its top is at about 0.63 H, the chapter's "below 0.4 H" rule).
    Edges are found at ``scale`` of the input (straight lines need no full resolution and
    it is 4x cheaper). Segments are split into left and right
    by slope sign and side of the image centre; each side's segments give one
    length-weighted line, expressed in the bird's-eye view so both detectors answer alike.

    Args:
        profile: camera profile at the frame size.
        canny: Canny's hysteresis thresholds.
        min_slope: |dy/dx| below this is not a lane line (horizon, shadows, cars).
    """

    profile: CameraProfile
    scale: float = 0.5
    blur_px: int = 5
    canny: tuple[int, int] = (50, 150)
    hough_threshold: int = 15
    min_line_px: int = 15
    max_gap_px: int = 20
    min_slope: float = 0.45
    roi_lanes: float = 1.0
    lane_width_m: float = LANE_WIDTH_M
    pair_check: PairCheckConfig = field(default_factory=PairCheckConfig)

    def __post_init__(self) -> None:
        self.mapper = BirdsEyeMapper(self.profile)
        self.view = self.mapper.view
        w, h = self.profile.image_size
        bh = self.view.size_px[1]
        # ROI: the bird's-eye patch within ``roi_lanes`` lane widths of the camera's axis
        half = self.roi_lanes * self.lane_width_m / self.view.m_per_px[0]
        x0, x1 = self.view.vehicle_x_px - half, self.view.vehicle_x_px + half
        edge = np.linspace(0, 1, 16)
        border = np.vstack(
            [
                np.column_stack([x0 + edge * (x1 - x0), np.zeros(16)]),
                np.column_stack([np.full(16, x1), edge * (bh - 1)]),
                np.column_stack([x1 - edge * (x1 - x0), np.full(16, bh - 1.0)]),
                np.column_stack([np.full(16, x0), (1 - edge) * (bh - 1)]),
            ]
        )
        poly = self.mapper.bev_to_image(border)
        poly = poly[np.isfinite(poly).all(axis=1)]
        mask = np.zeros((h, w), np.uint8)
        if len(poly) >= 3:  # none is left when the whole border is past the lens's fold
            cv2.fillPoly(mask, [np.round(poly).astype(np.int32)], 255)
        rows = np.flatnonzero(mask.any(axis=1))
        if rows.size == 0:
            raise ValueError("the camera profile's bird's-eye view is not inside the image")
        self._y0, self._y1 = int(rows[0]), int(rows[-1]) + 1
        crop = mask[self._y0 : self._y1]
        self._mask = cv2.resize(
            crop, None, fx=self.scale, fy=self.scale, interpolation=cv2.INTER_NEAREST
        )
        self.roi_top = self._y0 / h

    def segments(self, image: np.ndarray) -> np.ndarray:
        """(N, 4) Hough segments x1, y1, x2, y2 in full-resolution pixels."""
        small = cv2.resize(
            image[self._y0 : self._y1],
            (self._mask.shape[1], self._mask.shape[0]),
            interpolation=cv2.INTER_AREA,
        )
        gray = cv2.cvtColor(small, cv2.COLOR_BGR2GRAY)
        gray = cv2.GaussianBlur(gray, (self.blur_px, self.blur_px), 0)
        edges = cv2.min(cv2.Canny(gray, *self.canny), self._mask)
        lines = cv2.HoughLinesP(
            edges,
            1,
            np.pi / 180,
            self.hough_threshold,
            minLineLength=self.min_line_px,
            maxLineGap=self.max_gap_px,
        )
        if lines is None:
            return np.empty((0, 4), np.float64)
        seg = lines.reshape(-1, 4).astype(np.float64)
        seg[:, [0, 2]] *= image.shape[1] / self._mask.shape[1]
        seg[:, [1, 3]] = seg[:, [1, 3]] * (self._y1 - self._y0) / self._mask.shape[0] + self._y0
        return seg

    def _side_line(self, seg: np.ndarray) -> LaneFit | None:
        if len(seg) == 0:
            return None
        length = np.hypot(seg[:, 2] - seg[:, 0], seg[:, 3] - seg[:, 1])
        xs = np.concatenate([seg[:, 0], seg[:, 2]])
        ys = np.concatenate([seg[:, 1], seg[:, 3]])
        w = np.concatenate([length, length])
        m, q = np.polyfit(ys, xs, 1, w=np.sqrt(w))  # x = m y + q in the image
        y_img = np.linspace(self._y0 + 5, self._y1 - 1, 12)
        bev = self.mapper.image_to_bev(np.column_stack([m * y_img + q, y_img]))
        line = np.polyfit(bev[:, 1], bev[:, 0], 1)
        coeffs = np.array([0.0, line[0], line[1]])
        y_span = (float(bev[:, 1].min()), float(bev[:, 1].max()))
        resid = xs - (m * ys + q)
        return LaneFit(coeffs, y_span, int(length.sum()), float(np.sqrt(np.mean(resid**2))))

    def __call__(
        self,
        image: np.ndarray,
        *,
        prior=None,
        neighbour_priors=None,
        search_neighbours: bool = False,
        frame_index: int = 0,
    ) -> Lanes:
        """Detect one straight line per side; the priors are accepted and ignored."""
        t = StageTimer()
        with t("edges+hough"):
            seg = self.segments(image)
        with t("group"):
            dx = seg[:, 2] - seg[:, 0]
            slope = (seg[:, 3] - seg[:, 1]) / np.where(np.abs(dx) < 1e-6, 1e-6, dx)
            mid_x = 0.5 * (seg[:, 0] + seg[:, 2])
            cx = self.profile.calibration.camera_matrix[0, 2]
            left = self._side_line(seg[(slope < -self.min_slope) & (mid_x < cx)])
            right = self._side_line(seg[(slope > self.min_slope) & (mid_x > cx)])
        conf = 0.5 * (
            min(1.0, (left.support if left else 0) / 300)
            + min(1.0, (right.support if right else 0) / 300)
        )
        origin = Origin.NONE if left is None and right is None else Origin.SEARCH
        plausible, status = pair_verdict(left, right, self.view, self.pair_check)
        if not plausible:
            conf *= 0.5
        return Lanes(
            frame_index,
            left,
            right,
            origin,
            confidence=conf,
            timings_ms=t.ms,
            status=status,
            plausible=plausible,
        )
