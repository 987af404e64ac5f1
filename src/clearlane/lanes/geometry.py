"""Metric lane geometry and the sanity gate that decides whether a pair of lines is a lane."""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import numpy as np

from ..camera.view import BirdsEyeView
from ..types import LANE_WIDTH_M, LaneFit


@dataclass(frozen=True)
class PairCheckConfig:
    """Limits for trusting a left/right pair.

    Attributes:
        width_m: allowed lane width at the near end of one frame's pair. Wider than the
            2.7-4.3 m a clip's median width must be in to be plausible
            (``runner.PLAUSIBLE_WIDTH_M``, issue 13): one frame's width is noisier than a
            clip's median, and a view off in scale shows in the median.
        max_width_spread_m: near-parallel test: largest minus smallest width along the view.
        max_curvature_diff_per_m: agreeing curvature: |1/R_left - 1/R_right| limit, 1/m
            (0.002 lets a 500 m curve pair with a straight line, not a 200 m one).
    """

    width_m: tuple[float, float] = (2.5, 5.0)
    max_width_spread_m: float = 0.9
    max_curvature_diff_per_m: float = 0.004

    def for_lane_width(self, lane_width_m: float) -> PairCheckConfig:
        """The same check for roads whose lanes are ``lane_width_m`` wide, not 3.66 m: the
        width range scales with it (``--lane-width``)."""
        return replace(self, width_m=width_range_for(self.width_m, lane_width_m))


def width_range_for(range_m: tuple[float, float], lane_width_m: float) -> tuple[float, float]:
    """A range of lane widths set for 3.66 m lanes, for lanes ``lane_width_m`` wide."""
    k = lane_width_m / LANE_WIDTH_M
    return range_m[0] * k, range_m[1] * k


@dataclass(frozen=True)
class GateResult:
    ok: bool
    reason: str
    width_m: float


def curvature_per_m(fit: LaneFit, view: BirdsEyeView, y_px: float) -> float:
    """Signed curvature 1/R (1/m) of a bird's-eye fit at row ``y_px``.

    With ``x_m = s_x x``, ``y_m = s_y y`` the metric quadratic has ``A = a s_x / s_y**2`` and
    ``B = b s_x / s_y``; curvature is ``2A / (1 + (2A y_m + B)**2)**1.5``.
    """
    sx, sy = view.m_per_px
    a, b, _ = fit.coeffs
    am, bm = a * sx / sy**2, b * sx / sy
    slope = 2 * am * (y_px * sy) + bm
    return float(2 * am / (1 + slope**2) ** 1.5)


def lane_metrics(left: LaneFit, right: LaneFit, view: BirdsEyeView) -> tuple[float, float, float]:
    """(radius of curvature m, vehicle offset m, lane width m) at the near end of the view.

    The offset is + when the camera is right of the lane centre. The radius is signed
    neither way: it is the magnitude for the mean curvature of both sides (inf if straight).
    """
    y = float(view.size_px[1] - 1)
    sx = view.m_per_px[0]
    xl, xr = float(left.x_at(y)), float(right.x_at(y))
    k = 0.5 * (curvature_per_m(left, view, y) + curvature_per_m(right, view, y))
    radius = float("inf") if abs(k) < 1e-9 else 1.0 / abs(k)
    return radius, (view.vehicle_x_px - 0.5 * (xl + xr)) * sx, (xr - xl) * sx


@functools.lru_cache(maxsize=64)
def even_rows(height_px: int, n: int) -> np.ndarray:
    """``np.linspace(0, height_px - 1, n)``, made once per size (read-only)."""
    rows = np.linspace(0, height_px - 1, n)
    rows.flags.writeable = False
    return rows


def pair_verdict(
    left: LaneFit | None, right: LaneFit | None, view: BirdsEyeView, config: PairCheckConfig
) -> tuple[bool, str]:
    """(plausible, why not): :func:`check_pair` when both lines are known; a pair with a
    side missing has nothing to judge (plausible, "")."""
    if left is None or right is None:
        return True, ""
    verdict = check_pair(left, right, view, config)
    return verdict.ok, "" if verdict.ok else verdict.reason


def check_pair(
    left: LaneFit, right: LaneFit, view: BirdsEyeView, config: PairCheckConfig = PairCheckConfig()
) -> GateResult:
    """The sanity gate: width in metres, near-parallel sides, agreeing curvature."""
    h = view.size_px[1]
    sx = view.m_per_px[0]
    ys = even_rows(h, 8)
    widths = (right.x_at(ys) - left.x_at(ys)) * sx
    near = float(widths[-1])
    lo, hi = config.width_m
    if not lo <= near <= hi:
        return GateResult(False, f"width {near:.2f} m outside {lo}-{hi} m", near)
    spread = float(widths.max() - widths.min())
    if spread > config.max_width_spread_m:
        return GateResult(False, f"not parallel: width varies by {spread:.2f} m", near)
    y_mid = 0.5 * h
    dk = abs(curvature_per_m(left, view, y_mid) - curvature_per_m(right, view, y_mid))
    if dk > config.max_curvature_diff_per_m:
        return GateResult(False, f"curvatures disagree by {dk:.4f} 1/m", near)
    return GateResult(True, "ok", near)
