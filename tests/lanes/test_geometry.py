from __future__ import annotations

import numpy as np
import pytest

from clearlane.lanes.geometry import check_pair, curvature_per_m, lane_metrics
from clearlane.types import LaneFit
from synthetic import synthetic_profile

VIEW = synthetic_profile().view
MX, MY = VIEW.m_per_px


def line(c, a=0.0, b=0.0):
    return LaneFit(np.array([a, b, c]), (0, 479), 500, 1.0)


def bent(c, a):
    """x = a (y - 240)^2 + c: curved about the middle row, so the width barely changes."""
    return LaneFit(np.array([a, -480 * a, 240**2 * a + c]), (0, 479), 500, 1.0)


def test_curvature_of_a_metric_circle():
    # x_m = y_m^2 / (2R) has curvature 1/R at its vertex; in pixels a = MY^2 / (2 R MX)
    radius = 500.0
    fit = line(240, a=MY**2 / (2 * radius * MX))
    assert curvature_per_m(fit, VIEW, 0.0) == pytest.approx(1 / radius, rel=1e-9)


def test_lane_metrics_of_a_centred_straight_lane():
    lane_px = 3.66 / MX
    c = VIEW.vehicle_x_px
    radius, offset, width = lane_metrics(line(c - lane_px / 2), line(c + lane_px / 2), VIEW)
    assert radius == float("inf")
    assert offset == pytest.approx(0.0, abs=1e-9)
    assert width == pytest.approx(3.66)


@pytest.mark.parametrize(
    ("left", "right", "ok", "why"),
    [
        (line(160), line(320), True, "ok"),
        (line(200), line(260), False, "width"),
        (line(160), line(320, b=0.1), False, "parallel"),
        (bent(160, 4e-4), bent(320, -4e-4), False, "parallel"),
        (bent(160, 0.0), bent(320, 5e-4), False, "curvatures"),
    ],
)
def test_sanity_gate(left, right, ok, why):
    verdict = check_pair(left, right, VIEW)
    assert verdict.ok is ok
    assert why in verdict.reason
