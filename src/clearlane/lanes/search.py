"""Finding a lane line's pixels and fitting it (chapter Sect. 3.2.5, Eq. 29-32)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from ..types import FitFailure, LaneFit

#: fewest pixels a side needs of its own in a joint fit (see :func:`fit_lane_pair`)
MIN_SIDE_PIXELS = 25

#: The chapter's 9 sliding windows per line; defaults of the search live here and
#: :class:`~clearlane.lanes.detectors.SearchConfig` reads them.
N_WINDOWS = 9
#: Half-width of a sliding window, bird's-eye px.
WINDOW_MARGIN_PX = 40
#: Half-width of the band around a tracked prediction, bird's-eye px.
BAND_MARGIN_PX = 28


class MarkingPixels:
    """The (x, y) of a binary image's set pixels, sorted by row so row bands are slices.

    ``cv2.findNonZero`` returns row-major order (4x faster than ``np.nonzero``); windows then
    cost two ``searchsorted``.
    """

    __slots__ = ("shape", "xs", "ys")

    def __init__(
        self,
        binary: np.ndarray,
        *,
        x_offset: int = 0,
        shape: tuple[int, int] | None = None,
        row_step: int = 1,
    ) -> None:
        """``binary`` may be a column strip of a larger image of ``shape`` (H, W): its
        columns start at ``x_offset`` and its rows are every ``row_step``-th row of it."""
        self.shape = shape or binary.shape
        pts = cv2.findNonZero(binary)
        if pts is None:
            self.xs = self.ys = np.empty(0, np.int32)
        else:
            pts = pts.reshape(-1, 2)
            self.xs, self.ys = pts[:, 0] + np.int32(x_offset), pts[:, 1]
            if row_step != 1:
                self.ys = self.ys * np.int32(row_step)

    def rows(self, y0: int, y1: int) -> slice:
        return slice(int(np.searchsorted(self.ys, y0)), int(np.searchsorted(self.ys, y1)))


def strip_span(xs: np.ndarray, *, pad_px: float, width_px: int) -> tuple[int, int]:
    """Columns ``[min xs - pad_px, max xs + pad_px]`` of a predicted line, clamped to a
    bird's-eye view ``width_px`` wide: the strip a band search warps and reads. A line
    with no finite column gives an empty span."""
    lo, hi = float(xs.min()), float(xs.max())
    if not (math.isfinite(lo) and math.isfinite(hi)):
        xs = xs[np.isfinite(xs)]
        if xs.size == 0:
            return 0, 0
        lo, hi = float(xs.min()), float(xs.max())
    x0 = min(max(math.floor(lo - pad_px), 0), width_px)
    x1 = min(max(math.ceil(hi + pad_px), 0), width_px)
    return x0, x1


def histogram_bases(
    pixels: MarkingPixels, *, center_x: float, lane_px: float, lower_fraction: float = 0.5
) -> tuple[int | None, int | None]:
    """Starting columns of the left and right line from a column histogram (Sect. 3.2.5).

    The lower ``lower_fraction`` of the image is summed first (its far end is stretched by
    the warp); when a side has nothing there, as between dashes, the whole height is. Sides
    are told apart by the sign of ``d = P_x - l_center`` (Eq. 32), and each side's
    histogram is weighted by a Gaussian around where the ego line should be (half a lane
    from the centre, sigma half a lane), so a neighbouring lane's stronger line does not win.
    Of the three tallest peaks per side, the pair spaced most like one lane is chosen.

    Returns:
        (left_x, right_x); None for a side with no marking pixels.
    """
    h, w = pixels.shape
    cols = np.arange(w, dtype=np.float32)
    prior_l = np.exp(-0.5 * ((cols - (center_x - lane_px / 2)) / (lane_px / 2)) ** 2)
    prior_r = np.exp(-0.5 * ((cols - (center_x + lane_px / 2)) / (lane_px / 2)) ** 2)
    c = int(round(np.clip(center_x, 1, w - 1)))
    smooth = np.ones(9, np.float32)

    def hist(y0: int) -> np.ndarray:
        sl = pixels.rows(y0, h)
        counts = np.bincount(pixels.xs[sl], minlength=w)[:w].astype(np.float32)
        return np.convolve(counts, smooth, mode="same")

    lower, full = hist(int(h * (1 - lower_fraction))), None
    cands: list[list[tuple[int, float]]] = []
    for lo, hi, prior in ((0, c, prior_l), (c, w, prior_r)):
        part = lower[lo:hi]
        if part.max() <= 0:
            full = hist(0) if full is None else full
            part = full[lo:hi]
        cands.append([(lo + x, v) for x, v in _peaks(part * prior[lo:hi], k=3, gap=15)])
    (left, right) = cands
    if not left or not right:
        return (left[0][0] if left else None), (right[0][0] if right else None)
    # The pair whose spacing is most like a lane wins, not each side's tallest peak: a
    # vehicle's bright flank next to a faint dashed line otherwise takes the left line.
    best, best_score = (left[0][0], right[0][0]), -1.0
    for xl, vl in left:
        for xr, vr in right:
            spacing = (xr - xl) / lane_px
            score = np.sqrt(vl * vr) * np.exp(-0.5 * ((spacing - 1.0) / 0.15) ** 2)
            if score > best_score:
                best, best_score = (xl, xr), score
    return best


def _peaks(values: np.ndarray, *, k: int, gap: int) -> list[tuple[int, float]]:
    """Up to ``k`` (index, value) local maxima at least ``gap`` apart, tallest first."""
    v = values.astype(np.float64).copy()
    out = []
    for _ in range(k):
        i = int(np.argmax(v))
        if v[i] <= 0:
            break
        out.append((i, float(values[i])))
        v[max(0, i - gap) : i + gap + 1] = 0
    return out


def sliding_window_search(
    pixels: MarkingPixels,
    base_x: int,
    *,
    n_windows: int = N_WINDOWS,
    margin_px: int = WINDOW_MARGIN_PX,
    recenter_min: int = 30,
) -> np.ndarray:
    """Indices of the marking pixels collected by stacked windows, bottom to top (Eq. 29).

    Each window is ``2 * margin_px`` wide; it recentres on the mean x of its pixels when it
    holds at least ``recenter_min`` (Sect. 3.2.5). Wider windows recover faster on sharp
    curves but admit neighbouring markings and noise.
    """
    h, _ = pixels.shape
    win_h = h / n_windows
    x = float(base_x)
    step = 0.0
    found: list[np.ndarray] = []
    for i in range(n_windows):
        y1 = int(round(h - i * win_h))
        y0 = int(round(h - (i + 1) * win_h))
        sl = pixels.rows(y0, y1)
        xs = pixels.xs[sl]
        inside = np.flatnonzero(np.abs(xs - x) < margin_px)
        if inside.size:
            found.append(inside + sl.start)
        if inside.size >= recenter_min:
            new_x = float(xs[inside].mean())
            step = new_x - x
            x = new_x
        else:
            # follow the last trend through gaps between dashes
            x += step
    return np.concatenate(found) if found else np.empty(0, np.int64)


def band_search(
    pixels: MarkingPixels, prior: LaneFit, *, margin_px: int = BAND_MARGIN_PX
) -> np.ndarray:
    """Indices of marking pixels within ``margin_px`` of a predicted line (Sect. 3.2.6).

    Used when the previous frame was trusted: one vectorised test, no windows.
    """
    return np.flatnonzero(np.abs(pixels.xs - prior.x_at(pixels.ys)) < margin_px)


def too_little(
    n: int, ys: np.ndarray, *, min_pixels: int, min_span: float, height: int
) -> FitFailure | None:
    """Why ``n`` pixels on rows ``ys`` cannot carry a fit (too few, or over too few of the
    ``height`` rows for the quadratic term), or None when they can."""
    if n < min_pixels or ys.size == 0:
        return FitFailure(f"{n} pixels < {min_pixels}", n)
    y_lo, y_hi = float(ys.min()), float(ys.max())
    if (y_hi - y_lo) < min_span * height:
        return FitFailure(f"rows {y_lo:.0f}-{y_hi:.0f} span < {min_span:.0%} of the view", n)
    return None


def fit_lane(
    xs: np.ndarray,
    ys: np.ndarray,
    *,
    image_height: int,
    min_pixels: int = 150,
    min_span: float = 0.35,
) -> LaneFit | FitFailure:
    """Least-squares ``x = a y^2 + b y + c`` (Eq. 30-31 with x and y swapped, 2nd order).

    Args:
        xs, ys: (N,) pixel coordinates.
        image_height: rows of the bird's-eye image; the span check is relative to it.
        min_pixels: fewer pixels is a failure (a fit through a few specks is noise).
        min_span: the pixels must cover at least this fraction of the rows, or the
            quadratic term is unconstrained.

    Returns:
        A :class:`LaneFit`, or a falsy :class:`FitFailure` saying why.
    """
    n = int(xs.size)
    y = ys.astype(np.float64)
    failure = too_little(n, y, min_pixels=min_pixels, min_span=min_span, height=image_height)
    if failure is not None:
        return failure
    # Normal equations on centred, scaled rows: well conditioned, and ~10x cheaper than
    # np.polyfit's SVD for three unknowns on every frame.
    y_mid = 0.5 * image_height
    t = (y - y_mid) / y_mid
    x = xs.astype(np.float64)
    t2 = t * t
    s1, s2, s3, s4 = t.sum(), t2.sum(), (t2 * t).sum(), (t2 * t2).sum()
    gram = np.array([[s4, s3, s2], [s3, s2, s1], [s2, s1, float(n)]])
    rhs = np.array([(x * t2).sum(), (x * t).sum(), x.sum()])
    try:
        at, bt, ct = np.linalg.solve(gram, rhs)
    except np.linalg.LinAlgError:
        return FitFailure("degenerate rows", n)
    resid = x - ((at * t + bt) * t + ct)
    coeffs = _raw_coeffs(at, bt, ct, y_mid)
    span = (float(y.min()), float(y.max()))
    return LaneFit(coeffs, span, n, float(np.sqrt(np.mean(resid**2))))


def fit_lane_pair(
    left: tuple[np.ndarray, np.ndarray],
    right: tuple[np.ndarray, np.ndarray],
    *,
    image_height: int,
    min_pixels: int = 150,
    min_span: float = 0.35,
    min_side_pixels: int = MIN_SIDE_PIXELS,
    robust_iterations: int = 3,
    robust_px: float = 4.0,
    own_shape_pixels: int = 800,
    own_shape_span: float = 0.8,
) -> tuple[LaneFit | FitFailure, LaneFit | FitFailure]:
    """Fit both lines with one shape: ``x = a y^2 + b y + c_side``.

    The lines of a lane are parallel in the bird's-eye view, so they share the curvature
    and heading terms (a, b) and differ only in the offset c. One least-squares problem
    over both sides' pixels lets a sparse dashed line borrow its shape from a solid one; a
    side then needs only ``min_side_pixels`` of its own, while the pair together must meet
    ``min_pixels`` and ``min_span``. Exact for straight lanes; for a curve of radius R the
    shared shape is off by about (lane width / R) of the curvature, under 1 % at R = 400 m.
    The lines are parallel only when the view's pitch matches the frame's (a slope, a
    braking car), so a side with ``own_shape_pixels`` of its own over ``own_shape_span`` of
    the rows keeps its own shape from the same robust fit (0 turns that off).

    Texture and stray specks are down-weighted by ``robust_iterations`` rounds of Cauchy
    reweighting (weight ``1 / (1 + (r / robust_px)^2)``, so a pixel 12 px off counts a
    tenth): a window collects every bright pixel near the line, and plain least squares
    lets a blob of road texture at the near end bend the whole quadratic.

    Args:
        left, right: (xs, ys) pixel coordinates of each side.

    Returns:
        (left_fit, right_fit); a side below ``min_side_pixels`` is a FitFailure and the
        other side is then fitted alone (:func:`fit_lane`).
    """
    (xl, yl), (xr, yr) = left, right
    nl, nr = int(xl.size), int(xr.size)
    if nl < min_side_pixels or nr < min_side_pixels:
        fl = fit_lane(xl, yl, image_height=image_height, min_pixels=min_pixels, min_span=min_span)
        fr = fit_lane(xr, yr, image_height=image_height, min_pixels=min_pixels, min_span=min_span)
        if nl < min_side_pixels:
            fl = FitFailure(f"{nl} pixels < {min_side_pixels}", nl)
        if nr < min_side_pixels:
            fr = FitFailure(f"{nr} pixels < {min_side_pixels}", nr)
        return fl, fr
    n = nl + nr
    y = np.r_[yl, yr].astype(np.float64)
    f = too_little(n, y, min_pixels=min_pixels, min_span=min_span, height=image_height)
    if f is not None:
        return f, f
    y_mid = 0.5 * image_height
    t = (y - y_mid) / y_mid
    x = np.r_[xl, xr].astype(np.float64)
    is_l = np.r_[np.ones(nl), np.zeros(nr)]
    design = np.column_stack([t * t, t, is_l, 1.0 - is_l])
    try:
        sol, weight = _robust_lstsq(design, x, iterations=robust_iterations, scale_px=robust_px)
    except np.linalg.LinAlgError:
        f = FitFailure("degenerate rows", n)
        return f, f
    at, bt, cl, cr = sol
    resid = x - design @ sol
    fits = []
    # each side's rows are a slice (left pixels first) and its offset column is 2 or 3
    for col, c_side, rows, ys_side in ((2, cl, slice(0, nl), yl), (3, cr, slice(nl, n), yr)):
        n_side = rows.stop - rows.start
        span = (float(ys_side.min()), float(ys_side.max()))
        shape = (at, bt, c_side)
        r = resid[rows]
        if (
            own_shape_pixels
            and n_side >= own_shape_pixels
            and (span[1] - span[0]) >= own_shape_span * image_height
        ):
            # its own shape: one solve with the joint fit's robust weights, so the
            # outliers that fit down-weighted stay down-weighted
            own = design[rows][:, [0, 1, col]]
            ow = own * weight[rows, None]
            shape = tuple(np.linalg.solve(ow.T @ own, ow.T @ x[rows]))
            r = x[rows] - own @ np.asarray(shape)
        coeffs = _raw_coeffs(*shape, y_mid)
        fits.append(LaneFit(coeffs, span, n_side, float(np.sqrt(np.mean(r**2)))))
    return fits[0], fits[1]


def _raw_coeffs(at: float, bt: float, ct: float, y_mid: float) -> np.ndarray:
    """``x = at t^2 + bt t + ct`` with ``t = (y - y_mid) / y_mid`` as ``x = a y^2 + b y + c``."""
    a, b = at / y_mid**2, bt / y_mid
    return np.array([a, b - 2 * a * y_mid, a * y_mid**2 - b * y_mid + ct])


def _robust_lstsq(
    design: np.ndarray, x: np.ndarray, *, iterations: int, scale_px: float
) -> tuple[np.ndarray, np.ndarray]:
    """Least squares, then ``iterations`` rounds of Cauchy-weighted least squares; returns
    the solution and the last weights.

    Solved by normal equations: the design has 4 well-scaled columns (rows are normalised
    to [-1, 1]), so the 4x4 Gram matrix is well conditioned, and it is several times
    cheaper than an SVD on every frame.
    """
    w = np.ones_like(x)
    sol = np.zeros(design.shape[1])
    for i in range(iterations + 1):
        if i:
            r = np.abs(x - design @ sol)
            w = 1.0 / (1.0 + (r / scale_px) ** 2)
        dw = design * w[:, None]
        sol = np.linalg.solve(dw.T @ design, dw.T @ x)
    return sol, w
