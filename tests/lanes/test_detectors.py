"""Synthetic roads with known polynomials, and golden checks on real bundled frames."""

from __future__ import annotations

import numpy as np
import pytest

from clearlane.io.sources import iter_frames, read_image
from clearlane.lanes.detectors import (
    BasicDetector,
    ProgressiveDetector,
    SearchConfig,
    ThresholdConfig,
)
from clearlane.pipeline import LanePipeline
from clearlane.types import Origin
from synthetic import render_road, synthetic_profile

# Stated tolerance: the recovered line stays within 2 bird's-eye px (4.6 cm) of the true
# one at every row, which bounds the coefficients through the (invertible) Vandermonde map.
TOLERANCE_PX = 2.0
ROWS = np.linspace(0, 479, 25)


def max_error(coeffs: np.ndarray, truth: np.ndarray) -> float:
    return float(np.abs(np.polyval(coeffs, ROWS) - np.polyval(truth, ROWS)).max())


@pytest.fixture(scope="module")
def detector() -> ProgressiveDetector:
    return ProgressiveDetector(synthetic_profile())


ROADS = {
    "straight": {},
    "curved_left": {"curvature": -3e-4},
    "curved_right": {"curvature": 3e-4, "heading": 0.05},
    "dashed": {"dashed": True},
    "shadows": {"shadows": True, "dashed": True, "curvature": 2e-4},
    "off_centre": {"offset_px": 35.0},
}


@pytest.mark.parametrize("joint_fit", [True, False])
@pytest.mark.parametrize("name", list(ROADS))
def test_progressive_recovers_known_polynomials(detector, name, joint_fit):
    road = render_road(seed=7, **ROADS[name])
    det = ProgressiveDetector(synthetic_profile(), search=SearchConfig(joint_fit=joint_fit))
    lanes = det(road.image)
    assert lanes.left is not None and lanes.right is not None, lanes.status
    assert max_error(lanes.left.coeffs, road.left) < TOLERANCE_PX
    assert max_error(lanes.right.coeffs, road.right) < TOLERANCE_PX
    assert abs(lanes.left.coeffs[0] - road.left[0]) < 2e-5


def test_a_road_at_night_is_brightened_to_be_found():
    # the frame at 6 % of its light with a little sensor noise: the paint's contrast
    # falls under the thresholds' floor, unless the frame is brought up first
    road = render_road(seed=7, curvature=2e-4)
    rng = np.random.default_rng(0)
    dark = np.clip(road.image * 0.06 + rng.normal(0, 0.6, road.image.shape), 0, 255)
    dark = dark.astype(np.uint8)
    off = ProgressiveDetector(synthetic_profile(), threshold=ThresholdConfig(exposure_max_gain=1))
    assert off(dark).left is None or off(dark).right is None
    lanes = ProgressiveDetector(synthetic_profile())(dark)
    assert lanes.left is not None and lanes.right is not None, lanes.status
    assert max_error(lanes.left.coeffs, road.left) < TOLERANCE_PX
    assert max_error(lanes.right.coeffs, road.right) < TOLERANCE_PX
    assert "brightened x4.0" in lanes.status and "exposure" in lanes.timings_ms
    # by day nothing is touched
    day = ProgressiveDetector(synthetic_profile())(road.image)
    assert "brightened" not in day.status and "exposure" not in day.timings_ms


@pytest.mark.parametrize("road", [{}, {"curvature": 2e-4}, {"offset_px": 30.0}])
def test_a_line_of_raised_markers_alone_is_recovered(road):
    # joint_fit off: the dotted side must stand on its own pixels, not borrow the shape
    road = render_road(seed=3, dots=True, **road)
    search = SearchConfig(joint_fit=False)
    det = ProgressiveDetector(synthetic_profile(), search=search)
    without = ProgressiveDetector(
        synthetic_profile(), search=search, threshold=ThresholdConfig(dot_contrast=0)
    )
    lanes, plain = det(road.image), without(road.image)
    assert lanes.right is not None, lanes.status
    assert max_error(lanes.right.coeffs, road.right) < TOLERANCE_PX
    assert max_error(lanes.left.coeffs, road.left) < TOLERANCE_PX
    # the vertical opening alone keeps a fraction of the dots and misplaces the line
    assert lanes.right.support > 3 * plain.right.support


def test_a_faint_line_beside_strong_paint_is_found_by_the_sensitive_retry():
    # bright yellow on the left raises the white threshold above a faint dashed right line
    road = render_road(seed=3, dashed=True, right_grey=110)
    lanes = ProgressiveDetector(synthetic_profile())(road.image)
    assert "sensitive threshold" in lanes.status
    assert max_error(lanes.right.coeffs, road.right) < TOLERANCE_PX
    assert max_error(lanes.left.coeffs, road.left) < TOLERANCE_PX


def test_curvature_and_offset_follow_the_geometry():
    pipe = LanePipeline(synthetic_profile(), track=False)
    straight = pipe.process(render_road().image)
    curved = pipe.process(render_road(curvature=3e-4).image)
    shifted = pipe.process(render_road(offset_px=40.0).image)
    assert straight.curvature_m > 5000
    assert 100 < curved.curvature_m < 3000
    assert abs(straight.offset_m) < 0.05
    # lane moved right -> the camera sits left of the lane centre -> negative offset
    assert shifted.offset_m == pytest.approx(-40.0 * pipe.camera.view.m_per_px[0], abs=0.05)
    assert straight.width_m == pytest.approx(3.66, abs=0.05)


def test_empty_road_reports_no_lane(detector):
    blank = np.full((720, 1280, 3), 90, np.uint8)
    lanes = detector(blank)
    assert lanes.origin is Origin.NONE
    assert lanes.left is None and lanes.right is None
    assert lanes.confidence == 0.0
    assert "pixels" in lanes.status


def test_band_search_with_a_good_prior_stays_on_the_prior(detector):
    road = render_road(curvature=1e-4)
    first = detector(road.image)
    second = detector(road.image, prior=(first.left, first.right))
    assert second.origin is Origin.PRIOR
    assert max_error(second.left.coeffs, road.left) < TOLERANCE_PX


@pytest.mark.parametrize("name", ["curved_left", "dashed", "shadows"])
def test_band_search_on_every_other_row_agrees_with_every_row(name):
    road = render_road(seed=5, **ROADS[name])
    results = {}
    for step in (1, 2):
        det = ProgressiveDetector(synthetic_profile(), search=SearchConfig(band_row_step=step))
        first = det(road.image)
        results[step] = det(road.image, prior=(first.left, first.right))
        assert results[step].origin is Origin.PRIOR, results[step].status
        assert max_error(results[step].left.coeffs, road.left) < TOLERANCE_PX
        assert max_error(results[step].right.coeffs, road.right) < TOLERANCE_PX
    # support is counted in full-resolution pixels either way, so confidence holds
    for side in ("left", "right"):
        one, two = getattr(results[1], side).support, getattr(results[2], side).support
        assert abs(two - one) < 0.1 * one
    assert abs(results[2].confidence - results[1].confidence) < 0.05


def test_a_row_step_below_one_is_refused():
    with pytest.raises(ValueError, match="band_row_step"):
        ProgressiveDetector(synthetic_profile(), search=SearchConfig(band_row_step=0))


def test_band_search_falls_back_when_the_prior_is_wrong(detector):
    road = render_road()
    first = detector(road.image)
    wrong = tuple(
        type(f)(f.coeffs + np.array([0, 0, 150.0]), f.y_span_px, f.support, f.rmse_px)
        for f in (first.left, first.right)
    )
    again = detector(road.image, prior=wrong)
    assert again.origin is Origin.SEARCH
    assert "band search failed" in again.status
    assert max_error(again.left.coeffs, road.left) < TOLERANCE_PX


def test_hough_finds_straight_lines():
    road = render_road()
    lanes = BasicDetector(synthetic_profile())(road.image)
    assert lanes.found
    assert max_error(lanes.left.coeffs, road.left) < 6.0
    assert max_error(lanes.right.coeffs, road.right) < 6.0


def test_timings_cover_every_stage(detector):
    lanes = LanePipeline(synthetic_profile()).process(render_road().image)
    assert {"warp", "threshold", "search", "track", "describe"} <= set(lanes.timings_ms)
    assert all(v >= 0 for v in lanes.timings_ms.values())


@pytest.mark.parametrize("name", ["straight_lines1", "test2", "test5"])
def test_bundled_frames_golden(samples, name):
    """Real frames: both lines, a plausible lane width, the car near the centre."""
    lanes = LanePipeline("udacity", track=False).process(
        read_image(samples / "frames" / f"{name}.jpg")
    )
    assert lanes.found, lanes.status
    assert 3.0 <= lanes.width_m <= 4.5
    assert abs(lanes.offset_m) < 0.6
    assert lanes.left_image.shape == (24, 2)


def test_bundled_clip_tracks_every_frame(samples):
    pipe = LanePipeline("udacity")
    results = [r.lanes for r in pipe.run(iter_frames(samples / "udacity_clip.mp4"))]
    assert len(results) == 60
    assert all(r.found for r in results)
    assert sum(r.origin is Origin.PRIOR for r in results) > 50
    offsets = np.array([r.offset_m for r in results])
    assert np.median(np.abs(np.diff(offsets))) < 0.05  # < 5 cm frame-to-frame jitter


def test_a_pair_that_fails_its_sanity_check_is_kept_but_marked_implausible():
    from clearlane.lanes.geometry import PairCheckConfig
    from clearlane.runner import RunStats

    road = render_road(seed=7)
    ok = ProgressiveDetector(synthetic_profile())(road.image)
    assert ok.found and ok.plausible and ok.to_record()["plausible"] is True
    # a gate that wants lanes over twice as wide as these (3.7 m): the same lines, implausible
    strict = PairCheckConfig(width_m=(8.0, 10.0))
    bad = ProgressiveDetector(synthetic_profile(), pair_check=strict)(road.image)
    assert bad.found and not bad.plausible and "width" in bad.status
    assert bad.confidence == pytest.approx(ok.confidence / 2, rel=0.05)
    assert bad.to_record()["plausible"] is False

    class Frame:
        name, stamp_ns, image = "f", None, road.image

    stats = RunStats()
    for lanes in [ok] * 8 + [bad] * 2:
        stats.add(Frame(), lanes, 0.01)
    (warning,) = stats.pair_warnings()
    assert warning.startswith("2 of 10 frames with both lines have an implausible pair")
    stats = RunStats()
    for lanes in [ok] * 9 + [bad]:
        stats.add(Frame(), lanes, 0.01)
    assert stats.pair_warnings() == []  # one in ten: a frame's noise, not the view


def test_a_lane_width_given_moves_the_pair_check_of_detector_and_tracker():
    from clearlane.lanes.geometry import PairCheckConfig
    from clearlane.runner import RunOptions, pipeline_for

    check = PairCheckConfig().for_lane_width(2.5)
    assert check.width_m == pytest.approx((2.5 * 2.5 / 3.66, 5.0 * 2.5 / 3.66))
    pipe = pipeline_for(RunOptions(lane_width_m=2.5), "udacity", track=True)
    det = pipe.detector_for((1280, 720))
    assert det.pair_check == check
    pipe.process(np.zeros((720, 1280, 3), np.uint8))
    assert pipe.tracker.pair_check == check  # the tracker judges its pairs the same way
    default = pipeline_for(RunOptions(), "udacity", track=True).detector_for((1280, 720))
    assert default.pair_check == PairCheckConfig()
