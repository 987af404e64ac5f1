"""The pictures a run writes (``FrameRenderer``): their size follows ``--video-scale``."""

from __future__ import annotations

import numpy as np
import pytest

from clearlane.camera.synthetic import render_camera_road
from clearlane.io.sources import Frame
from clearlane.pipeline import LanePipeline
from clearlane.runner import FrameRenderer


@pytest.fixture(scope="module")
def frame_and_lanes():
    image = render_camera_road(seed=1)  # 1280x720, the bundled profile's camera
    pipe = LanePipeline("udacity", track=False)
    return pipe, Frame(0, image, "f"), pipe.process(image)


@pytest.mark.parametrize(
    ("compare", "scale", "shape"),
    [
        (False, None, (720, 1280)),  # detect: the input's size
        (False, 0.5, (360, 640)),
        (True, None, (360, 3 * 640)),  # run's side by side: panels 360 px high
        (True, 0.25, (180, 3 * 320)),  # --video-scale sizes each panel too
        (True, 1.0, (720, 3 * 1280)),  # the panels at the input's size, when asked
    ],
)
def test_the_pictures_size_follows_the_video_scale(frame_and_lanes, compare, scale, shape):
    pipe, frame, lanes = frame_and_lanes
    derained = frame.image if compare else None
    img = FrameRenderer(pipe, compare=compare, scale=scale)(frame, lanes, derained)
    assert img.shape == (*shape, 3)
    assert np.any(img != 0)


def test_a_side_by_side_video_of_a_4k_clip_stays_playable(frame_and_lanes):
    pipe, _, lanes = frame_and_lanes
    big = Frame(0, np.zeros((2160, 3840, 3), np.uint8), "f")
    render = FrameRenderer(pipe, compare=True, scale=1.0)
    img = render(big, lanes, big.image)
    assert img.shape[1] <= 3840 and render.capped
    render = FrameRenderer(pipe, compare=True)  # the default: 360 px panels, not capped
    assert render(big, lanes, big.image).shape[:2] == (360, 3 * 640) and not render.capped


@pytest.mark.parametrize(("compare", "shape"), [(False, (360, 640)), (True, (360, 3 * 640))])
def test_a_tiny_clip_is_drawn_large_enough_to_read(frame_and_lanes, compare, shape):
    # 160x90: the status text needs about 400 px; a 480x90 side by side cut it off
    import cv2

    pipe, frame, lanes = frame_and_lanes
    tiny = Frame(0, cv2.resize(frame.image, (160, 90), interpolation=cv2.INTER_AREA), "f")
    img = FrameRenderer(pipe, compare=compare)(tiny, lanes, tiny.image if compare else None)
    assert img.shape == (*shape, 3)
    assert FrameRenderer(pipe, scale=1.0)(tiny, lanes, None).shape == (90, 160, 3)  # as asked
    # the debug mosaic too: its lanes panel 360 px high (it was 90, the text unreadable)
    assert FrameRenderer(pipe, debug=True)(tiny, lanes, None).shape[0] == 360
    # a scale that would leave nothing to see stops at MIN_DRAWN_HEIGHT_PX (was 16x9 here)
    assert FrameRenderer(pipe, scale=0.1)(tiny, lanes, None).shape == (90, 160, 3)
    # the width browsers play wins over both (a 3840x120 strip side by side was 11520 wide)
    wide = Frame(0, np.zeros((120, 3840, 3), np.uint8), "f")
    for scale in (None, 1.0, 0.2):
        render = FrameRenderer(pipe, compare=True, scale=scale)
        assert render(wide, lanes, wide.image).shape[1] <= 3840 and render.capped
    strip = Frame(0, np.zeros((200, 1280, 3), np.uint8), "f")  # drawn larger, but playable
    assert FrameRenderer(pipe, compare=True)(strip, lanes, strip.image).shape[1] <= 3840
