from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from clearlane.lanes.kalman import LineKalman
from clearlane.lanes.tracker import LaneTracker
from clearlane.types import LaneFit, LaneLine, Lanes, Origin
from synthetic import synthetic_profile

ROWS = (0.0, 240.0, 479.0)


def fit(c, a=0.0, b=0.0, rmse=1.0, support=800):
    return LaneFit(np.array([a, b, c]), (0.0, 479.0), support, rmse)


def test_kalman_converges_exactly_on_exact_constant_input():
    kf = LineKalman(ROWS)
    kf.update(fit(100.0))
    for _ in range(30):
        kf.predict()
        kf.update(fit(160.0, a=1e-4))
    np.testing.assert_allclose(kf.coeffs(), [1e-4, 0, 160.0], atol=1e-3)


def test_kalman_averages_noise_on_constant_input():
    kf = LineKalman(ROWS, q_px=0.3)
    rng = np.random.default_rng(0)
    truth = np.array([1e-4, -0.05, 160.0])
    for _ in range(60):
        kf.predict()
        noisy = truth + np.array([0, 0, rng.normal(0, 2.0)])
        kf.update(LaneFit(noisy, (0, 479), 800, 2.0))
    err = np.abs(np.polyval(kf.coeffs(), np.array(ROWS)) - np.polyval(truth, np.array(ROWS)))
    assert err.max() < 1.0


def test_kalman_coasts_and_its_uncertainty_grows():
    kf = LineKalman(ROWS)
    for _ in range(10):
        kf.predict()
        kf.update(fit(160.0))
    before_state, before_var = kf.state.copy(), np.trace(kf.cov)
    for _ in range(5):
        kf.predict()
    np.testing.assert_allclose(kf.state, before_state)  # random walk: coasting keeps the line
    assert np.trace(kf.cov) > before_var


def test_kalman_covariance_stays_symmetric_positive_definite():
    kf = LineKalman(ROWS)
    rng = np.random.default_rng(1)
    for _ in range(200):
        kf.predict()
        if rng.random() < 0.7:
            kf.update(
                fit(
                    160 + rng.normal(0, 5),
                    rmse=rng.uniform(0.5, 10),
                    support=int(rng.integers(30, 3000)),
                )
            )
        np.testing.assert_allclose(kf.cov, kf.cov.T, atol=1e-9)
        assert np.all(np.linalg.eigvalsh(kf.cov) > 0)


@pytest.fixture
def tracker():
    return LaneTracker(synthetic_profile().view, max_coast=3)


def lanes(i, left, right, origin=Origin.SEARCH):
    return Lanes(i, left, right, origin, confidence=0.9)


def test_tracker_offers_a_prior_only_after_a_trusted_frame(tracker):
    assert tracker.prior() is None
    out = tracker.update(lanes(0, fit(160), fit(320)))
    assert out.origin is Origin.SEARCH
    prior = tracker.prior()
    assert prior is not None and abs(prior[0].x_at(479.0) - 160) < 1e-6


def test_tracker_coasts_then_reports_the_lane_lost(tracker):
    tracker.update(lanes(0, fit(160), fit(320)))
    seen = [tracker.update(lanes(i, None, None, Origin.NONE)) for i in range(1, 6)]
    assert [s.origin for s in seen[:3]] == [Origin.PREDICTED] * 3
    assert seen[0].confidence > seen[2].confidence > 0
    assert seen[3].origin is Origin.NONE and seen[3].left is None
    assert tracker.prior() is None


def test_a_coasted_frame_is_never_surer_than_the_detection_it_comes_from(tracker):
    weak = replace(lanes(0, fit(160), fit(320)), confidence=0.3)
    assert tracker.update(weak).confidence == pytest.approx(0.3)
    coasted = [tracker.update(lanes(i, None, None, Origin.NONE)) for i in (1, 2)]
    assert [c.confidence for c in coasted] == pytest.approx([0.3 * 0.6, 0.3 * 0.36])


def test_a_line_unseen_beside_a_measured_one_is_predicted_then_dropped(tracker):
    # the right line is painted over for 6 frames while the left is seen on every one
    for i in range(3):
        tracker.update(lanes(i, fit(160), fit(320)))
    gone = [tracker.update(lanes(i, fit(160), None)) for i in range(3, 9)]
    for out in gone[:3]:  # carried max_coast frames, said to be predicted
        assert out.found and out.predicted_lines == (1,) and out.origin is Origin.SEARCH
        assert [ln.origin for ln in out.lines] == [Origin.SEARCH, Origin.PREDICTED]
        assert out.right.support == 0 and abs(out.right.x_at(479.0) - 320) < 1
    for out in gone[3:]:  # then dropped: the left line alone, as measured
        assert not out.found and out.right is None and out.predicted_lines == ()
        assert out.left is not None and [ln.origin for ln in out.lines] == [Origin.SEARCH]
    # a lone fit where the line was is no pair: it does not bring the line back...
    assert not tracker.update(lanes(9, fit(160), fit(200))).found
    # ...a pair that passes the checks does, measured
    back = tracker.update(lanes(10, fit(160), fit(322)))
    assert back.found and back.predicted_lines == () and back.origin is Origin.SEARCH
    assert abs(back.right.x_at(479.0) - 322) < 1e-6
    assert tracker.update(lanes(11, fit(160), fit(322))).found


def test_both_lines_coasting_are_not_one_line_predicted(tracker):
    tracker.update(lanes(0, fit(160), fit(320)))
    out = tracker.update(lanes(1, None, None, Origin.NONE))
    assert out.origin is Origin.PREDICTED and out.predicted_lines == ()
    assert [ln.origin for ln in out.lines] == [Origin.PREDICTED] * 2


def test_tracker_rejects_a_sudden_jump(tracker):
    for i in range(5):
        tracker.update(lanes(i, fit(160), fit(320)))
    out = tracker.update(lanes(5, fit(260), fit(320)))  # left jumps 100 px (2.3 m)
    assert abs(out.left.x_at(479.0) - 160) < 5


def test_tracker_never_mutates_its_input(tracker):
    given = lanes(0, fit(160), fit(320))
    tracker.update(given)
    assert given.origin is Origin.SEARCH and given.left.coeffs[2] == 160


def test_reset_forgets_the_track(tracker):
    tracker.update(lanes(0, fit(160), fit(320)))
    tracker.reset()
    assert tracker.prior() is None


def test_carried_lines_beyond_move_with_the_ego_lane(tracker):
    # The car drifts 4 px a frame to the left, so every line moves right by 4 px; the line
    # beyond the right ego line is measured on frame 0 only and then carried.
    def frame(i, measured):
        d = 4.0 * i
        beyond = (LaneLine(2, fit(480 + d), Origin.SEARCH, 0.8),) if measured else ()
        return replace(lanes(i, fit(160 + d), fit(320 + d)), neighbours=beyond)

    for i in range(3):
        tracker.update(frame(i, True), neighbours_measured=True)
    for i in range(3, 6):  # max_coast frames
        out = tracker.update(frame(i, False), neighbours_measured=False)
        (carried,) = out.neighbours
        assert carried.origin is Origin.CARRIED
        assert carried.confidence == pytest.approx(0.8 * 0.9 ** (i - 2))
        # it keeps its place beside the ego line, which the filters follow every frame
        gap = carried.fit.x_at(479.0) - out.right.x_at(479.0)
        assert abs(gap - 160.0) < 2.0
    prior = tracker.neighbour_priors()[2]
    assert abs(prior.x_at(479.0) - out.right.x_at(479.0) - 160.0) < 2.0


def test_a_line_beyond_seen_once_is_dropped_max_coast_frames_later():
    # searched every 4th frame: the frames between searches count as unseen too (one
    # sighting was once carried 4 searches, 20 frames)
    tracker = LaneTracker(synthetic_profile().view, max_coast=5)

    def frame(i, seen):
        beyond = (LaneLine(2, fit(480), Origin.SEARCH, 0.8),) if seen else ()
        return replace(lanes(i, fit(160), fit(320)), neighbours=beyond)

    tracker.update(frame(0, True))
    origins = []
    for i in range(1, 12):
        out = tracker.update(frame(i, False), neighbours_measured=i % 4 == 0)
        origins.append([ln.origin for ln in out.neighbours])
    assert origins[:3] == [[Origin.CARRIED]] * 3  # not searched: carried
    assert origins[3:5] == [[Origin.PREDICTED]] * 2  # searched on frame 4, missed
    assert origins[5:] == [[]] * 6  # frame 6: more than 5 frames unseen, dropped
    assert 2 not in tracker.neighbour_priors()
    # half the messages lost (steps 2): a line seen at every 4th message, 8 frames apart,
    # is carried between, never dropped before the search that sees it again
    tracker = LaneTracker(synthetic_profile().view, max_coast=5)
    for i in range(13):
        out = tracker.update(frame(i, i % 4 == 0), steps=2.0, neighbours_measured=i % 4 == 0)
        want = Origin.SEARCH if i % 4 == 0 else Origin.CARRIED
        assert [ln.origin for ln in out.neighbours] == [want], i


def test_plausible_speaks_of_the_pair_reported(tracker):
    # fit(160)/fit(320) is a 3.7 m lane; fit(160)/fit(200) is under one metre
    narrow = replace(lanes(0, fit(160), fit(200)), plausible=False, status="width 0.92 m")
    lost = tracker.update(narrow)  # nothing trusted yet: no pair is reported
    assert not lost.found and lost.plausible
    for i in range(1, 4):
        tracker.update(lanes(i, fit(160), fit(320)))
    out = tracker.update(replace(lanes(4, fit(160), fit(320)), plausible=False))
    assert out.found and out.plausible  # the filtered pair passes, whatever came in


def test_a_tracked_line_keeps_the_rows_it_was_measured_on(tracker):
    # a measured line was reported over the whole view, so a tracked run's exports drew
    # its quadratic far past the paint (the TuSimple sample scored 0.948 tracked, against
    # 0.956 untracked); a line predicted over a coasted frame has no rows of its own
    short = replace(fit(160), y_span_px=(300.0, 479.0), support=120)
    out = tracker.update(lanes(0, short, fit(320)))
    assert out.left.y_span_px == (300.0, 479.0) and out.left.support == 120
    assert out.right.y_span_px == (0.0, 479.0)
    coasted = tracker.update(lanes(1, None, None, Origin.NONE))
    assert coasted.left.y_span_px == (0.0, 479.0) and coasted.left.support == 0
    # nor does a coasted frame's fit that the track did not take in lend the line its rows
    far = replace(fit(400), y_span_px=(430.0, 479.0), support=30)
    again = tracker.update(lanes(2, far, None))
    assert again.origin is Origin.PREDICTED and again.left.y_span_px == (0.0, 479.0)
