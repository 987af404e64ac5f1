"""Image-quality metrics: the chapter's MSE/PSNR (Eq. 33-34) and the field's Y-channel
PSNR/SSIM, so clearlane's numbers compare with published deraining results.

Images are (H, W, 3) BGR as OpenCV reads them (or (H, W) single channel), both of one
type: uint8, uint16 (scored at its own full scale, as the same picture in 8 bits), or
float in the 0..255 range (floats that all stay within [0, 1], as a derainer returns for
float input, are taken as that range). ``y_channel=True`` converts with ITU-R BT.601 in
MATLAB's ``rgb2ycbcr`` convention (Y in [16, 235]), which is how PReNet, RESCAN and
Restormer report. Y is kept unrounded by default, as BasicSR computes it: that reproduces
the published input figures of Rain100H (13.55 dB / 0.379) and Rain12 (30.14 dB / 0.855).
``round_y=True`` rounds it to 8 bits as MATLAB's ``rgb2ycbcr`` does for uint8 images (the
protocol of papers scored in MATLAB): that moves the inputs by up to 0.01 dB, and a
derainer's smooth outputs more (Rain12 with ``rrbc_fast_s2``: -0.02 dB on the mean, up to
0.05 on one image; an outside researcher's check, session 31).
"""

from __future__ import annotations

import cv2
import numpy as np

# BT.601 luma for RGB in [0, 1], scaled to [16, 235] (MATLAB rgb2ycbcr)
_Y_FROM_RGB = np.array([65.481, 128.553, 24.966])


def rgb2y(image_bgr: np.ndarray, *, round_to_uint8: bool = False) -> np.ndarray:
    """Y of YCbCr (BT.601, MATLAB convention): (H, W) float64 in [16, 235].

    Args:
        image_bgr: (H, W, 3) BGR, 0..255.
        round_to_uint8: round as MATLAB's rgb2ycbcr does for uint8 images.
    """
    img = np.asarray(image_bgr, np.float64) / 255.0
    y = img[..., ::-1] @ _Y_FROM_RGB + 16.0
    # halves away from zero as MATLAB rounds (numpy's round goes to even)
    return np.floor(y + 0.5) if round_to_uint8 else y


def _to_255(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
    """Both images on the 0..255 scale the formulas use, and whether they were moved to it
    (then the peak is 255 whatever ``bit_depth`` says). A float pair in [0, 1] scored
    76.6 dB where the same pair in 8 bits scored 28.5, and 8 bits against float 13.1: a
    pair of two types is refused."""
    if a.dtype != b.dtype and not (a.dtype.kind == b.dtype.kind == "f"):
        raise ValueError(f"images of two types ({a.dtype}, {b.dtype}): convert one to the other")
    if a.dtype == np.uint16:
        return a / 257.0, b / 257.0, True
    if a.dtype.kind == "f" and a.size:
        top_a, top_b = float(a.max()), float(b.max())
        if max(top_a, top_b) <= 1.0:
            return a * 255.0, b * 255.0, True
        if min(top_a, top_b) <= 1.0 and max(top_a, top_b) > 2.0:
            # one in 0..1, the other in 0..255: scored as given, 5 dB for the same image
            raise ValueError(
                f"float images on two scales (peaks {top_a:.3g} and {top_b:.3g}): put both "
                "in 0..1 or both in 0..255"
            )
    return a, b, a.dtype == np.uint8


def _prepare(
    img: np.ndarray, ref: np.ndarray, crop_border: int, y_channel: bool, round_y: bool = False
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Both as float64 on the 0..255 scale (Y of them with ``y_channel``, rounded with
    ``round_y``), cropped, and whether :func:`_to_255` fixed their scale."""
    a, b = np.asarray(img), np.asarray(ref)
    if a.shape != b.shape:
        raise ValueError(f"image shapes differ: {a.shape} vs {b.shape}")
    c = int(crop_border)
    if c < 0 or (c and 2 * c >= min(a.shape[:2])):
        raise ValueError(
            f"crop_border {crop_border}: leaves no pixels of a {a.shape[1]}x{a.shape[0]} image "
            f"(use 0..{max(0, (min(a.shape[:2]) - 1) // 2)})"
        )
    a, b, scaled = _to_255(a, b)
    if y_channel and a.ndim == 3 and a.shape[2] in (3, 4):
        # BGRA: Y of its colour, alpha aside
        a, b = (rgb2y(x[..., :3], round_to_uint8=round_y) for x in (a, b))
    else:
        a, b = a.astype(np.float64), b.astype(np.float64)
    if c:
        a, b = a[c:-c, c:-c], b[c:-c, c:-c]
    return a, b, scaled


def mse(img: np.ndarray, ref: np.ndarray, *, crop_border: int = 0) -> float:
    """Mean squared error over all pixels and channels (Eq. 33: sum / (M x N x 3)), less
    ``crop_border`` pixels at each edge, in squared 8-bit levels (float images in 0..1
    and 16-bit ones are taken to 0..255 first, as for :func:`psnr`)."""
    a, b, _ = _prepare(img, ref, crop_border, False)
    return float(np.mean((a - b) ** 2))


def psnr(
    img: np.ndarray,
    ref: np.ndarray,
    *,
    crop_border: int = 0,
    y_channel: bool = False,
    round_y: bool = False,
    bit_depth: int = 8,
) -> float:
    """Peak signal-to-noise ratio in dB (Eq. 34: ``10 lg((2^n - 1)^2 / MSE)``); inf if equal.
    ``bit_depth`` is that of float images in 0..2^n - 1; integer images and floats in
    [0, 1] carry their own. ``round_y``: Y rounded as MATLAB does (module docstring)."""
    a, b, scaled = _prepare(img, ref, crop_border, y_channel, round_y)
    err = float(np.mean((a - b) ** 2))
    if err == 0:
        return float("inf")
    peak = 255.0 if scaled else float(2**bit_depth - 1)
    return float(10.0 * np.log10(peak * peak / err))


def _ssim_2d(a: np.ndarray, b: np.ndarray, data_range: float) -> float:
    c1, c2 = (0.01 * data_range) ** 2, (0.03 * data_range) ** 2
    g = cv2.getGaussianKernel(11, 1.5)
    win = g @ g.T

    def filt(x):
        # 'valid' filtering as Wang et al.'s reference code: no padded border enters the mean
        return cv2.filter2D(x, -1, win, borderType=cv2.BORDER_REFLECT)[5:-5, 5:-5]

    mu_a, mu_b = filt(a), filt(b)
    var_a = filt(a * a) - mu_a**2
    var_b = filt(b * b) - mu_b**2
    cov = filt(a * b) - mu_a * mu_b
    num = (2 * mu_a * mu_b + c1) * (2 * cov + c2)
    den = (mu_a**2 + mu_b**2 + c1) * (var_a + var_b + c2)
    return float(np.mean(num / den))


def ssim(
    img: np.ndarray,
    ref: np.ndarray,
    *,
    crop_border: int = 0,
    y_channel: bool = False,
    round_y: bool = False,
) -> float:
    """Structural similarity (Wang et al. 2004): 11x11 Gaussian window, sigma 1.5,
    K1 = 0.01, K2 = 0.03, L = 255, mean over the valid region; colour images average the
    per-channel SSIM. ``round_y``: as for :func:`psnr`."""
    a, b, _ = _prepare(img, ref, crop_border, y_channel, round_y)
    if min(a.shape[:2]) < 11:
        raise ValueError(f"SSIM needs images of at least 11x11, got {a.shape[1]}x{a.shape[0]}")
    if a.ndim == 2:
        return _ssim_2d(a, b, 255.0)
    return float(np.mean([_ssim_2d(a[..., c], b[..., c], 255.0) for c in range(a.shape[2])]))
