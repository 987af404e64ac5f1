"""Bar plots of per-image figures (``viz.plots``)."""

from __future__ import annotations

import math

import cv2
import pytest

from clearlane.viz.plots import bar_plot


def _ink_near_centre(path) -> int:
    """Dark pixels in the middle band of the plot (where the axes' centre is)."""
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    h, w = img.shape
    band = img[int(0.4 * h) : int(0.6 * h), int(0.3 * w) : int(0.7 * w)]
    return int((band < 100).sum())


@pytest.mark.parametrize(
    "values", [[math.inf] * 5, [math.nan, math.inf], []], ids=["identical", "nan", "empty"]
)
def test_a_plot_with_no_finite_value_says_why_rather_than_showing_empty_axes(tmp_path, values):
    names = [f"im{i}" for i in range(len(values))]
    path = bar_plot(tmp_path / "p.png", names, values, ylabel="PSNR (dB)", title="t")
    assert _ink_near_centre(path) > 50  # the sentence across the axes
