"""Lines beyond the ego pair: a three-lane road rendered through a known camera, whose
lines one lane out sit at +-1.5 lane widths, with road edges 0.8 m beyond them."""

from __future__ import annotations

import json

import numpy as np
import pytest

from clearlane.lanes.detectors import ProgressiveDetector, describe
from clearlane.lanes.export import lanes_to_rows
from clearlane.lanes.neighbours import NeighbourConfig, fit_with_shape, neighbour_indices
from clearlane.pipeline import LanePipeline
from clearlane.types import FitFailure, Origin
from synthetic import render_camera_road, synthetic_profile

LANE_M = 3.66
ROWS = np.linspace(0, 479, 25)


@pytest.fixture(scope="module")
def profile():
    return synthetic_profile()  # the camera render_camera_road films with by default


def expected_x(profile, lanes: float) -> float:
    """Bird's-eye column of a straight line ``lanes`` lane widths right of the camera."""
    return profile.view.vehicle_x_px + lanes * LANE_M / profile.view.m_per_px[0]


def detect(profile, image, **config):
    det = ProgressiveDetector(profile, neighbours=NeighbourConfig(**config))
    return describe(det(image), det.mapper)


def test_the_lines_one_lane_out_are_found_where_they_are(profile):
    lanes = detect(profile, render_camera_road())
    assert lanes.found
    found = {ln.index: ln for ln in lanes.neighbours}
    assert set(found) == {-2, 2}
    for index, side in ((-2, -1.5), (2, 1.5)):
        ln = found[index]
        err = np.abs(ln.fit.x_at(ROWS[ROWS >= ln.fit.y_span_px[0]]) - expected_x(profile, side))
        assert err.max() < 3.0, (index, err.max())  # 3 px = 7 cm
        assert ln.origin is Origin.SEARCH and 0 < ln.confidence <= 1
        assert ln.support >= NeighbourConfig().min_pixels
        assert ln.image_px is not None and ln.image_px.shape[1] == 2


def test_lines_come_left_to_right_with_the_ego_pair_among_them(profile):
    lanes = detect(profile, render_camera_road())
    assert [ln.index for ln in lanes.lines] == [-2, -1, 1, 2]
    xs = [ln.fit.x_at(400.0) for ln in lanes.lines]
    assert xs == sorted(xs)
    assert [ln.ego for ln in lanes.lines] == [False, True, True, False]
    record = json.loads(json.dumps(lanes.to_record()))
    assert [r["index"] for r in record["lines"]] == [-2, -1, 1, 2]
    assert all(len(r["image_px"]) == 24 for r in record["lines"])


def test_a_road_edge_close_beyond_a_line_is_not_taken_for_the_next_lane(profile):
    # the edges are 0.8 m (0.22 lane widths) beyond the outer lines: the spacing check
    lanes = detect(profile, render_camera_road(), count=2)
    assert {ln.index for ln in lanes.neighbours} == {-2, 2}


def test_no_lines_beyond_when_the_road_has_none(profile):
    lanes = detect(profile, render_camera_road(outer_lines=False), count=2)
    assert lanes.found
    # the road edges sit 1.5 lane widths + 0.8 m out: 1.72 lane widths from the ego lines
    assert lanes.neighbours == ()


def test_count_zero_is_the_ego_pair_alone(profile):
    lanes = detect(profile, render_camera_road(), count=0)
    assert lanes.found and lanes.neighbours == ()
    assert [ln.index for ln in lanes.lines] == [-1, 1]


def test_no_lines_beyond_without_a_trusted_pair(profile):
    image = render_camera_road()
    image[:, : image.shape[1] // 2] = 95  # the left half of the road is blank: no pair
    lanes = detect(profile, image)
    assert not lanes.found and lanes.neighbours == ()


def test_tusimple_export_samples_every_line(profile):
    det = ProgressiveDetector(profile)
    lanes = describe(det(render_camera_road()), det.mapper)
    rows = np.arange(400, 720, 10)
    out = lanes_to_rows(lanes, det.mapper, rows, image_width=1280)
    assert len(out) == 4
    mid = [np.mean([x for x in lane if x >= 0]) for lane in out]
    assert mid == sorted(mid)


def test_tracked_lines_beyond_keep_their_place_between_measurements(profile):
    pipe = LanePipeline(profile, track=True)
    every = NeighbourConfig().tracked_every
    seen = []
    for k in range(9):
        lanes, _ = pipe.process_frame(render_camera_road(frame=k), k)
        assert lanes.found
        seen.append({ln.index: ln for ln in lanes.neighbours})
    assert all(set(s) == {-2, 2} for s in seen)
    origins = [s[2].origin for s in seen[1:]]
    # tracked: measured around their own prediction every n-th frame, carried in between
    assert Origin.PRIOR in origins and Origin.CARRIED in origins
    assert origins.count(Origin.CARRIED) == len(origins) - len(origins) // every
    for s in seen:
        assert abs(s[2].fit.x_at(400.0) - expected_x(profile, 1.5)) < 3.0
        assert s[2].confidence > 0
    # a carried line is less sure than the search before it, never more
    looked = seen[every][2].confidence
    assert all(s[2].confidence < looked for s in seen[every + 1 : 2 * every])


def test_lines_beyond_are_dropped_with_the_ego_lane(profile):
    pipe = LanePipeline(profile, track=True)
    for k in range(3):
        pipe.process_frame(render_camera_road(frame=k), k)
    blank = np.full_like(render_camera_road(), 95)
    for k in range(3, 3 + 8):  # longer than the tracker coasts
        lanes, _ = pipe.process_frame(blank, k)
    assert lanes.origin is Origin.NONE and lanes.neighbours == ()


def test_fit_with_shape_recovers_heading_and_offset_through_outliers():
    rng = np.random.default_rng(0)
    a, b, c = 2e-4, -0.1, 300.0
    ys = rng.uniform(100, 400, 400)
    xs = a * ys**2 + b * ys + c + rng.normal(0, 1.0, ys.size)
    xs[:40] += rng.uniform(15, 40, 40)  # a car's edge inside the band
    fit = fit_with_shape(xs, ys, a, image_height=480, min_pixels=50, min_span=0.2)
    assert fit
    assert (
        np.abs(fit.x_at(ROWS[ROWS >= 100]) - np.polyval([a, b, c], ROWS[ROWS >= 100])).max() < 1.0
    )
    assert fit.support < 400  # the outliers are not counted as support
    assert fit.rmse_px < 2.0


def test_fit_with_shape_refuses_too_little():
    ys = np.arange(100, 120, dtype=float)
    fit = fit_with_shape(ys * 0 + 5, ys, 0.0, image_height=480, min_pixels=50, min_span=0.2)
    assert isinstance(fit, FitFailure) and not fit


def test_config_is_checked():
    assert neighbour_indices(2) == (-2, 2, -3, 3)
    with pytest.raises(ValueError, match="count"):
        NeighbourConfig(count=3)
    with pytest.raises(ValueError, match="1 or more"):
        NeighbourConfig(tracked_every=0)
