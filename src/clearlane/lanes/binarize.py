"""Marking pixels from a bird's-eye image (chapter Sect. 3.2.3-3.2.4).

All functions are pure and work at bird's-eye resolution, where a 15 cm marking is a few
pixels wide and near-vertical, so horizontal 1-D kernels do most of the work cheaply.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import cv2
import numpy as np


def lab_b(image_bgr: np.ndarray) -> np.ndarray:
    """The LAB 'b' channel (uint8, 128 = neutral): yellow paint is well above 128."""
    # extractChannel returns a contiguous plane, which the OpenCV ops after it need
    return cv2.extractChannel(cv2.cvtColor(image_bgr, cv2.COLOR_BGR2LAB), 2)


def top_hat(channel: np.ndarray, *, kernel_px: int) -> np.ndarray:
    """White top-hat ``src - open(src)`` (Eq. 27-28) with a horizontal 1 x ``kernel_px`` line.

    Keeps what is narrower than the kernel and brighter than its surroundings: markings,
    not sunlit concrete or sky. The kernel must exceed a marking's width but stay well under
    a lane's; a line kernel suffices because markings run vertically in the bird's-eye view
    (and costs a fifth of a square one).
    """
    kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (int(kernel_px) | 1, 1))
    return cv2.morphologyEx(channel, cv2.MORPH_TOPHAT, kernel)


def cross_threshold(
    channel: np.ndarray, *, arm_px: int, gap_px: int, margin: int, vertical: bool = True
) -> np.ndarray:
    """The cross-kernel adaptive threshold of Sect. 3.2.4.

    Means over four arms (left, right, up, down) of ``arm_px`` pixels each, starting
    ``gap_px`` away from the centre. A pixel passes when it exceeds *both* horizontal arms,
    or *both* vertical arms, by ``margin``. Unlike a plain adaptive threshold (one
    neighbourhood mean), the edge of a large bright area fails because one of its arms is
    just as bright; a marking, dark on both sides, passes.

    Args:
        channel: (H, W) uint8.
        arm_px: length of each arm; longer arms average more road but reach neighbours.
        gap_px: skipped pixels next to the centre, about half a marking width.
        margin: intensity excess needed, in channel levels.
        vertical: also accept pixels brighter than both vertical arms. The chapter's
            cross works on the camera image, where markings are slanted; in a bird's-eye
            view they are vertical, and the vertical arms then only add horizontal
            structures (car bumpers, shadow edges), so the detector turns them off.

    Returns:
        (H, W) uint8 mask in {0, 255}.
    """
    h, w = channel.shape
    off = gap_px + arm_px // 2 + 1
    # Arm means are centred box means read ``off`` pixels away: pad once, then slice views
    # (all uint8 OpenCV ops, no int16 temporaries: this runs on every frame).
    horiz = cv2.copyMakeBorder(cv2.blur(channel, (arm_px, 1)), 0, 0, off, off, cv2.BORDER_REPLICATE)
    t = cv2.subtract(channel, margin)  # saturating: dark pixels never pass
    horiz_ok = cv2.min(
        cv2.compare(t, horiz[:, :w], cv2.CMP_GT), cv2.compare(t, horiz[:, 2 * off :], cv2.CMP_GT)
    )
    if not vertical:
        return horiz_ok
    vert = cv2.copyMakeBorder(cv2.blur(channel, (1, arm_px)), off, off, 0, 0, cv2.BORDER_REPLICATE)
    vert_ok = cv2.min(
        cv2.compare(t, vert[:h], cv2.CMP_GT), cv2.compare(t, vert[2 * off :], cv2.CMP_GT)
    )
    return cv2.max(horiz_ok, vert_ok)


def percentile_u8(channel: np.ndarray, q: float | tuple[float, ...]) -> int | tuple[int, ...]:
    """The ``q``-th percentile (0-100) of a uint8 image from its histogram (~20x cheaper
    than ``np.percentile``, which sorts); a tuple of ``q`` gives a tuple, from one
    histogram."""
    return _percentile_of_levels(channel, q, 256)


def _percentile_of_levels(
    plane: np.ndarray, q: float | tuple[float, ...], levels: int
) -> int | tuple[int, ...]:
    """:func:`percentile_u8` of a uint8 or uint16 plane whose values are under ``levels``."""
    hist = cv2.calcHist([plane], [0], None, [levels], [0, levels]).ravel()
    cdf = np.cumsum(hist)
    qs = np.atleast_1d(np.asarray(q, float))
    out = tuple(int(v) for v in np.searchsorted(cdf, qs / 100.0 * cdf[-1]))
    return out if isinstance(q, tuple) else out[0]


@dataclass(frozen=True)
class ThresholdConfig:
    """Options of :func:`binarize` (see there), and their defaults: the one place they are
    set. The detector holds one; ``binarize(bev)`` alone uses the same."""

    tophat_px: int = 31
    white_tophat_min: int = 30
    white_tophat_floor: int = 10
    white_percentile: float = 96.0
    white_peak_percentile: float = 99.9
    white_peak_fraction: float = 0.4
    yellow_b_min: int = 148
    yellow_tophat_min: int = 8
    cross_arm_px: int = 9
    cross_gap_px: int = 4
    cross_margin: float = 0.4
    cross_vertical: bool = False
    vertical_open_px: int = 7
    vertical_smooth_px: int = 0
    dot_contrast: float = 1.5
    dot_max_px: int = 5
    dot_stretch_px: int = 13
    exposure_reference: int = 128
    exposure_max_gain: float = 4.0

    @property
    def border_px(self) -> int:
        """How far in from the view's edge the valid mask is eroded: the filters see the
        black outside as a dark neighbour and would answer at the border."""
        return max(self.tophat_px // 2, self.cross_gap_px + self.cross_arm_px) // 2 + 2

    @property
    def strip_pad_px(self) -> int:
        """Padding a column strip needs beyond its band, so that the cross kernel's edge
        effects stay outside the band."""
        return self.cross_gap_px + self.cross_arm_px + 4

    def at_row_step(self, step: int) -> ThresholdConfig:
        """The same options for a view read at every ``step``-th row: the vertical opening
        spans the same length of road."""
        return replace(self, vertical_open_px=-(-self.vertical_open_px // step))


def exposure_gain(
    image_bgr: np.ndarray,
    box: tuple[int, int, int, int] | None = None,
    *,
    reference: float = 128,
    max_gain: float = 4.0,
    stride: int = 8,
    channel: int | None = 2,
    percentile: float = 99.0,
) -> float:
    """The gain that lifts a dim frame's road to daylight contrast, 1.0 for a lit one.

    The thresholds of :func:`binarize` are in grey levels: at night, or in a dark tunnel,
    the paint's top-hat falls under their floor (TuSimple frames under the heavy low-light
    look: the bird's-eye R channel's 99th percentile 15-21 against 130-170 by day, and no
    marking pixel left). The gain puts the 99th percentile of R over the road ``box``
    (x0, y0, x1, y1; the whole frame when None), read every ``stride``-th pixel, at
    ``reference`` levels, at most ``max_gain`` times, so that the noise of a near-black
    frame is not stretched into markings.

    The derainer asks the same of a whole frame's grey (``channel=None``, the mean of the
    colour channels; ``percentile=90``; :func:`clearlane.derain.infer.exposure_gain`).

    Args:
        image_bgr: (H, W, 3) uint8 frame; with ``channel=None`` also (H, W) grey or
            (H, W, C) with grey (and alpha) or BGR (and alpha).
        channel: the channel read (2: R), or None for the mean of the colour channels.
        percentile: the percentile put at ``reference`` levels.

    Returns:
        The gain, in [1, ``max_gain``].
    """
    x0, y0, x1, y1 = box if box is not None else (0, 0, image_bgr.shape[1], image_bgr.shape[0])
    sub = image_bgr[y0:y1:stride, x0:x1:stride]
    channels = 1
    if channel is not None:
        plane = np.ascontiguousarray(sub[..., channel])
    elif sub.ndim == 3 and sub.shape[2] >= 3:  # the channels' sum, added plane by plane
        # (numpy's sum over the last axis of this strided view took 14x as long)
        plane, channels = sub[..., 0].astype(np.uint16) + sub[..., 1] + sub[..., 2], 3
    else:  # grey (and alpha): its first channel
        plane = np.ascontiguousarray(sub[..., 0] if sub.ndim == 3 else sub)
    if plane.size == 0 or max_gain <= 1:
        return 1.0
    # by day the top share of the road reaches the reference already: a count settles it,
    # the histogram is read only for dim frames (this runs on every frame)
    top = channels * reference
    # OpenCV takes an array of 4 values or fewer for a scalar (and refuses the pair)
    bright = (
        cv2.countNonZero(cv2.compare(plane, top, cv2.CMP_GE))
        if plane.size > 4
        else int(np.count_nonzero(plane >= top))
    )
    if bright >= (1 - percentile / 100) * plane.size:
        return 1.0
    p = _percentile_of_levels(plane, percentile, 255 * channels + 1) / channels
    return float(min(max_gain, max(1.0, reference / max(p, 1))))


def binarize(bev_bgr: np.ndarray, config: ThresholdConfig | None = None, **overrides) -> np.ndarray:
    """Combined binary of white and yellow markings.

    White: top-hat of the RGB R channel (white and yellow paint are both bright in R) and
    the cross threshold on R. The top-hat threshold adapts per image: the
    ``white_percentile`` of the response, or ``white_peak_fraction`` of its
    ``white_peak_percentile`` when that is higher (a few strong dashes in view), clamped
    to [``white_tophat_floor``, ``white_tophat_min``]. Fresh paint on asphalt then needs
    the full contrast, while faint dashes on bright concrete (where no pixel reaches it)
    are still kept; the cross test's margin is ``cross_margin`` times that threshold.
    ``white_peak_fraction=0`` is the most sensitive setting (the detector retries with it
    when a side finds too little). Yellow: LAB b above ``yellow_b_min`` and
    a small b top-hat, so a yellowish verge does not pass as a line. With
    ``vertical_open_px`` > 0 the result is opened with a vertical line of that length, which
    keeps near-vertical markings and drops the diagonal streaks that vehicles in
    neighbouring lanes smear into a bird's-eye view. ``vertical_smooth_px`` averages the
    white top-hat over that many rows before thresholding. With the opening on and
    ``dot_contrast`` > 0, the compact blobs it removed whose top-hat exceeds
    ``dot_contrast`` times the percentile threshold come back (see :func:`raised_dots`).

    Args:
        bev_bgr: (H, W, 3) uint8 bird's-eye image, BGR.
        config: the options (default :class:`ThresholdConfig`'s); ``overrides`` replace
            single fields, e.g. ``binarize(bev, vertical_open_px=0)``.

    Returns:
        (H, W) uint8 in {0, 255}.
    """
    try:
        c = replace(config or _DEFAULT, **overrides)
    except TypeError as e:  # an unknown option name
        raise ValueError(f"binarize: {e}") from None
    tophat_px = c.tophat_px
    white_tophat_min = c.white_tophat_min
    white_tophat_floor = c.white_tophat_floor
    white_percentile = c.white_percentile
    white_peak_percentile = c.white_peak_percentile
    white_peak_fraction = c.white_peak_fraction
    yellow_b_min = c.yellow_b_min
    yellow_tophat_min = c.yellow_tophat_min
    cross_arm_px = c.cross_arm_px
    cross_gap_px = c.cross_gap_px
    cross_margin = c.cross_margin
    cross_vertical = c.cross_vertical
    vertical_open_px = c.vertical_open_px
    vertical_smooth_px = c.vertical_smooth_px
    dot_contrast = c.dot_contrast
    dot_max_px = c.dot_max_px
    dot_stretch_px = c.dot_stretch_px
    red = cv2.extractChannel(bev_bgr, 2)
    th_red = top_hat(red, kernel_px=tophat_px)
    if vertical_smooth_px > 1:
        # Markings are coherent along the bird's-eye vertical, road texture is not:
        # averaging k rows raises a faint line's contrast over texture by about sqrt(k).
        th_red = cv2.blur(th_red, (1, int(vertical_smooth_px)))
    if white_tophat_floor >= white_tophat_min:
        # a fixed level (the clamp below would return white_tophat_min whatever the
        # percentiles): the histogram is not needed
        typical = peak = white_tophat_min
    else:
        typical, peak = percentile_u8(th_red, (white_percentile, white_peak_percentile))
    dot_level = int(np.clip(typical, white_tophat_floor, white_tophat_min))
    # strong paint in view raises the bar: the faint shoulders of concrete joints, which
    # the floor lets through, then fail, while the paint still passes with room to spare
    level = int(
        np.clip(max(typical, white_peak_fraction * peak), white_tophat_floor, white_tophat_min)
    )
    _, white = cv2.threshold(th_red, level, 255, cv2.THRESH_BINARY)
    white = cv2.min(
        white,
        cross_threshold(
            red,
            arm_px=cross_arm_px,
            gap_px=cross_gap_px,
            margin=max(1, int(round(cross_margin * level))),
            vertical=cross_vertical,
        ),
    )
    b = lab_b(bev_bgr)
    _, yellow = cv2.threshold(b, yellow_b_min, 255, cv2.THRESH_BINARY)
    _, yellow_th = cv2.threshold(
        top_hat(b, kernel_px=tophat_px), yellow_tophat_min, 255, cv2.THRESH_BINARY
    )
    out = cv2.max(white, cv2.min(yellow, yellow_th))
    if vertical_open_px > 1:
        kernel = cv2.getStructuringElement(cv2.MORPH_RECT, (1, int(vertical_open_px)))
        opened = cv2.morphologyEx(out, cv2.MORPH_OPEN, kernel)
        if dot_contrast > 0:
            # the opening also drops raised pavement markers (Botts' dots), which are all
            # that marks many Californian lanes: put the compact, high-contrast ones back
            _, strong = cv2.threshold(th_red, int(dot_contrast * dot_level), 255, cv2.THRESH_BINARY)
            dropped = cv2.min(cv2.subtract(out, opened), strong)
            opened = cv2.max(
                opened, raised_dots(dropped, max_px=dot_max_px, stretch_px=dot_stretch_px)
            )
        out = opened
    return out


_DEFAULT = ThresholdConfig()


def raised_dots(
    mask: np.ndarray,
    *,
    max_px: int = 5,
    stretch_px: int = 13,
    align_px: float = 3.0,
    spacing_px: tuple[float, float] = (8.0, 80.0),
) -> np.ndarray:
    """The compact blobs of a binary mask (raised pavement markers), stretched vertically.

    A dot 10 cm across is a blob of a few bird's-eye pixels; streaks, vehicle edges and
    texture runs are longer or wider, and specks of texture are scattered while markers
    come in rows along the lane. Kept blobs (at most ``max_px`` wide and tall, at least
    3 px in area, with another such blob within ``align_px`` columns at a row distance in
    ``spacing_px``) are drawn as their boxes stretched to ``stretch_px`` rows, so a row
    of dots weighs in the histogram and the fit like a dashed line (a dot 1.2 m from the next
    otherwise holds a hundredth of a dash's pixels).

    Args:
        mask: (H, W) uint8 in {0, 255}.

    Returns:
        (H, W) uint8 in {0, 255}.
    """
    # 16-bit labels label 3x faster; an image holds at most one 8-connected blob per 2x2
    rows, cols = mask.shape
    ltype = cv2.CV_16U if ((rows + 1) // 2) * ((cols + 1) // 2) < 65535 else cv2.CV_32S
    _, _, stats, centres = cv2.connectedComponentsWithStats(mask, connectivity=8, ltype=ltype)
    x, y, w, h, area = stats.T
    small = np.flatnonzero((w <= max_px) & (h <= max_px) & (area >= 3))
    small = small[small > 0]  # label 0 is the background
    out = np.zeros_like(mask)
    if small.size < 2:
        return out
    cx, cy = np.round(centres[small]).astype(np.intp).T
    # "another centre within align_px columns, lo..hi rows ahead or behind", as two
    # dilations of the centre map (cost independent of the number of blobs; a pairwise test
    # took 0.2 s on a frame of rain specks)
    lo, hi = (int(round(v)) for v in spacing_px)
    a = int(align_px)
    centre_map = np.zeros_like(mask)
    centre_map[cy, cx] = 255
    kernel = np.ones((hi - lo + 1, 2 * a + 1), np.uint8)
    ahead = cv2.dilate(centre_map, kernel, anchor=(a, 0))  # rows y .. y + hi - lo
    behind = cv2.dilate(centre_map, kernel, anchor=(a, hi - lo))  # rows y - hi + lo .. y
    near = np.zeros_like(mask)
    near[: rows - lo] = ahead[lo:]
    near[lo:] |= behind[: rows - lo]
    aligned = small[near[cy, cx] > 0]
    # a loop over tens of boxes is cheaper than relabelling the whole image
    half = int(stretch_px) // 2
    for k in aligned:
        out[max(0, y[k] - half) : y[k] + h[k] + half, x[k] : x[k] + w[k]] = 255
    return out
