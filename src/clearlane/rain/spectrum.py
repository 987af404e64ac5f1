"""The frequency-domain view of rain (chapter Eq. 3-5): directional spectral energy.

A streak that is long along direction theta and narrow across it puts its spectral energy
along the perpendicular direction (Eq. 4: a sum of blurred Gaussians G in frequency). Summing
|F|^2 over a band of spatial frequencies per orientation therefore gives a curve that peaks
at the streaks' orientation, and whose height grows with their number (the N of Eq. 4).
"""

from __future__ import annotations

from functools import lru_cache

import cv2
import numpy as np


@lru_cache(maxsize=8)
def _polar_grid(h: int, w: int, lo: float, hi: float):
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.fftfreq(w)[None, :]
    radius = np.hypot(fx, fy)
    # spectral direction phi (from the u axis, y down) <-> streak angle from vertical = -phi
    streak_deg = np.degrees(-np.arctan2(fy, fx) * np.ones_like(fx))
    streak_deg = (streak_deg + 90.0) % 180.0 - 90.0  # [-90, 90)
    band = (radius >= lo) & (radius <= hi)
    window = np.outer(np.hanning(h), np.hanning(w))
    return streak_deg[band], band, window


def directional_energy(
    layer: np.ndarray, *, n_bins: int = 180, band: tuple[float, float] = (0.04, 0.35)
) -> tuple[np.ndarray, np.ndarray]:
    """Spectral energy per streak orientation.

    Args:
        layer: (H, W) or (H, W, C) rain layer or rainy image (float or uint8).
        n_bins: orientation bins over [-90, 90) degrees.
        band: spatial frequencies used, cycles per pixel; excludes the DC/low-frequency
            scene content and the noisiest high frequencies.

    Returns:
        (bin centres in degrees from vertical, + leaning right; energy per bin, arbitrary
        units proportional to |F|^2).
    """
    a = np.asarray(layer, np.float64)
    if a.ndim == 3:
        a = a.mean(axis=2)
    h, w = a.shape
    window = _polar_grid(h, w, band[0], band[1])[2]
    bins, edges = _orientation_bins(h, w, band[0], band[1], n_bins)
    # OpenCV's DFT: a fifth of numpy's fft2 time on a 320x180 score image, same values
    f = cv2.dft((a - a.mean()) * window, flags=cv2.DFT_COMPLEX_OUTPUT)
    power = np.einsum("ijk,ijk->ij", f, f).ravel()
    energy = np.bincount(bins, weights=power, minlength=n_bins + 1)[:n_bins]
    return 0.5 * (edges[:-1] + edges[1:]), energy / (h * w)


@lru_cache(maxsize=8)
def _orientation_bins(h: int, w: int, lo: float, hi: float, n_bins: int):
    """Each frequency's orientation bin as ``np.histogram`` assigns it, flattened;
    ``n_bins`` for frequencies outside the band."""
    angles, band, _ = _polar_grid(h, w, lo, hi)
    edges = np.linspace(-90.0, 90.0, n_bins + 1)
    bins = np.full(band.shape, n_bins, np.intp)
    bins[band] = np.searchsorted(edges, angles, side="right") - 1
    return bins.ravel(), edges


def dominant_angle_deg(layer: np.ndarray, **kwargs) -> float:
    """The streak orientation (degrees from vertical) with the most spectral energy.

    Smoothed over 5 bins circularly and refined by a parabola through the peak.
    """
    centres, energy = directional_energy(layer, **kwargs)
    n = energy.size
    k = np.ones(5) / 5
    smooth = np.convolve(np.r_[energy[-2:], energy, energy[:2]], k, mode="valid")
    i = int(np.argmax(smooth))
    y0, y1, y2 = smooth[(i - 1) % n], smooth[i], smooth[(i + 1) % n]
    denom = y0 - 2 * y1 + y2
    shift = 0.5 * (y0 - y2) / denom if denom != 0 else 0.0
    step = 180.0 / n
    return float(((centres[i] + shift * step) + 90.0) % 180.0 - 90.0)


def anisotropy(layer: np.ndarray, **kwargs) -> float:
    """Peak-to-median ratio of the directional energy: ~1 for isotropic texture, large for
    streaks sharing one orientation (a cheap rain cue)."""
    _, energy = directional_energy(layer, **kwargs)
    # the median of a few dozen bins by sorting: np.median imports numpy.ma on first use,
    # 7 ms that a clip's first rain score paid
    s = np.sort(energy)
    median = 0.5 * (s[(s.size - 1) // 2] + s[s.size // 2])
    return float(energy.max() / max(median, 1e-12))
