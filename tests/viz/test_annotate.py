from __future__ import annotations

import numpy as np
import pytest

from clearlane.errors import ClearlaneError
from clearlane.pipeline import LanePipeline
from clearlane.viz.annotate import _text, annotate
from synthetic import render_camera_road, synthetic_profile


def test_annotate_fills_the_lane_and_leaves_the_input_alone():
    frame = render_camera_road()
    before = frame.copy()
    lanes = LanePipeline(synthetic_profile(), track=False).process(frame)
    assert lanes.found
    out = annotate(frame, lanes)
    np.testing.assert_array_equal(frame, before)
    # the middle of the lane, near the car, is tinted green; the sky is not
    mid = np.mean([lanes.left_image[-1], lanes.right_image[-1]], axis=0).astype(int)
    x, y = int(mid[0]), int(mid[1]) - 5
    assert out[y, x, 1] > frame[y, x, 1] and out[y, x, 0] <= frame[y, x, 0]
    assert np.array_equal(out[5, -5], frame[5, -5])


def test_annotate_gives_a_colour_frame_whatever_it_is_given():
    """A grey or float frame came back grey (H, W) or float32, not the (H, W, 3) uint8 its
    docstring promises; each is drawn as its to_bgr8 conversion."""
    frame = render_camera_road()
    lanes = LanePipeline(synthetic_profile(), track=False).process(frame)
    want = annotate(frame, lanes)
    grey = frame[..., 1]
    as_grey = annotate(grey, lanes)
    assert as_grey.shape == frame.shape and as_grey.dtype == np.uint8
    np.testing.assert_array_equal(as_grey, annotate(np.dstack([grey] * 3), lanes))
    np.testing.assert_array_equal(annotate(frame.astype(np.float32) / 255, lanes), want)
    # no result (a detector's None) is said in one line, not an AttributeError
    with pytest.raises(ClearlaneError, match="needs the frame's Lanes"):
        annotate(frame, None)


def test_text_box_darkens_behind_white_text_and_clips_at_the_edge():
    img = np.full((60, 120, 3), 200, np.uint8)
    _text(img, ["a line far wider than this little image", "two"], (10, 20), 0.5)
    box = img[8:40, 5:115]
    assert box.min() < 100  # darkened (and no outline pixels needed)
    assert box.max() > 240  # white text on it (anti-aliased)
    assert np.all(img[-5:] == 200)  # below the box untouched


def test_an_implausible_pair_is_greyed_and_says_why():
    import dataclasses

    from clearlane.viz.annotate import IMPLAUSIBLE_COLOUR

    frame = render_camera_road()
    lanes = LanePipeline(synthetic_profile(), track=False).process(frame)
    bad = dataclasses.replace(lanes, plausible=False, status="width 6.61 m outside 2.5-5.0 m")
    good, grey = annotate(frame, lanes), annotate(frame, bad)
    mid = np.mean([lanes.left_image[-1], lanes.right_image[-1]], axis=0).astype(int)
    x, y = int(mid[0]), int(mid[1]) - 5
    # green tint for the trusted pair; the grey one shifts no channel towards green
    assert good[y, x, 1] > good[y, x, 0] + 20
    tint = grey[y, x].astype(int) - frame[y, x].astype(int)
    assert max(tint) - min(tint) <= 0.35 * (max(IMPLAUSIBLE_COLOUR) - min(IMPLAUSIBLE_COLOUR)) + 8
    # and the status box grows by the reason's line
    assert (grey[:80] != good[:80]).any()
    # its lines are grey too, not the blue of a pair to trust
    lx, ly = (int(v) for v in lanes.left_image[-1])
    near = (slice(ly - 4, ly + 4), slice(lx - 4, lx + 4))
    blue = good[near][..., 0].astype(int) > good[near][..., 2].astype(int) + 150
    assert blue.any()  # the trusted pair's line, around its last point
    drawn = grey[near][blue].astype(int)
    assert np.mean(drawn.max(axis=1) - drawn.min(axis=1) <= 12) >= 0.8  # edges blend
    # with a dark edge, so that the grey line shows on white paint as on asphalt
    white = annotate(np.full_like(frame, 255), bad)
    assert (white[near].max(axis=2) < 90).any() and (white[near].min(axis=2) > 170).any()


def test_a_doubtful_pair_a_carried_line_and_the_latest_rain_score_are_drawn_as_such():
    import dataclasses

    from clearlane.types import LaneLine, Origin
    from clearlane.viz.annotate import CARRIED_COLOUR, LOW_CONFIDENCE, NEIGHBOUR_COLOUR

    frame = render_camera_road()
    lanes = LanePipeline(synthetic_profile(), track=False).process(frame)
    assert lanes.confidence >= LOW_CONFIDENCE
    mid = np.mean([lanes.left_image[-1], lanes.right_image[-1]], axis=0).astype(int)
    x, y = int(mid[0]), int(mid[1]) - 5
    sure = annotate(frame, lanes).astype(int)[y, x] - frame[y, x]
    # a judge's test image: its right line inside the lane at 0.37, as bright as a sure one
    low = dataclasses.replace(lanes, confidence=0.37)
    doubt = annotate(frame, low).astype(int)[y, x] - frame[y, x]
    assert 0 < doubt[1] < 0.7 * sure[1]  # half the tint
    # a line beyond carried between searches is dimmer and thinner than one measured
    beyond = lanes.left_image + (-120.0, 0.0)
    fit = lanes.left
    seen = LaneLine(-2, fit, Origin.SEARCH, 0.9, image_px=beyond)
    carried = dataclasses.replace(seen, origin=Origin.CARRIED)
    a = annotate(frame, dataclasses.replace(lanes, neighbours=(seen,)))
    b = annotate(frame, dataclasses.replace(lanes, neighbours=(carried,)))
    on = tuple(beyond[len(beyond) // 2].astype(int))
    assert tuple(a[on[1], on[0]]) != tuple(b[on[1], on[0]])
    assert (
        np.abs(a[on[1], on[0]].astype(int) - NEIGHBOUR_COLOUR).sum()
        < np.abs(a[on[1], on[0]].astype(int) - CARRIED_COLOUR).sum()
    )
    # a frame not scored itself shows the stream's latest score: the box keeps its lines
    assert lanes.rain_score is None
    assert (annotate(frame, lanes, rain_score=0.02)[:120] != annotate(frame, lanes)[:120]).any()
