"""Deraining inside the lane pipeline: the road box, scaled deraining, auto, the generator."""

from __future__ import annotations

import numpy as np
import pytest

from clearlane.camera.profile import BirdsEyeMapper, CameraProfile
from clearlane.derain.infer import Derainer
from clearlane.errors import ClearlaneError
from clearlane.io.sources import iter_frames, read_image
from clearlane.pipeline import FrameResult, LanePipeline, derain_box
from clearlane.rain.model import synthesize


@pytest.fixture(scope="module")
def net():
    return Derainer("rrbc_fast")


@pytest.fixture(scope="module")
def frame(samples):
    return read_image(samples / "frames" / "test2.jpg")


def test_source_box_holds_every_pixel_the_view_reads():
    mapper = BirdsEyeMapper(CameraProfile.load("udacity"))
    x0, y0, x1, y1 = mapper.source_box()
    w, h = mapper.profile.image_size
    assert 0 <= x0 < x1 <= w and 0 <= y0 < y1 <= h
    xy = mapper._source[mapper.valid.astype(bool)]
    assert (xy[:, 0] >= x0).all() and (xy[:, 0] < x1).all()
    assert (xy[:, 1] >= y0).all() and (xy[:, 1] < y1).all()
    # the road is below the horizon: the box skips the sky
    assert y0 > mapper.horizon_row()
    grown = mapper.source_box(margin_px=10)
    assert grown[1] == y0 - 10 and grown[3] == min(h, y1 + 10)


@pytest.mark.parametrize("scale", [1.0, 0.5])
def test_derain_box_changes_only_the_box(net, frame, scale):
    rainy = synthesize(frame, "heavy", seed=1).rainy
    box = (100, 400, 900, 700)
    out = derain_box(net, rainy, box, scale=scale)
    assert out.shape == rainy.shape and out.dtype == np.uint8
    mask = np.zeros(rainy.shape[:2], bool)
    mask[400:700, 100:900] = True
    assert np.array_equal(out[~mask], rainy[~mask])
    assert np.abs(out[mask].astype(int) - rainy[mask]).mean() > 0.5


def test_derain_box_at_full_scale_is_the_derained_crop(net, frame):
    rainy = synthesize(frame, "heavy", seed=3).rainy
    box = (100, 400, 900, 700)
    out = derain_box(net, rainy, box)
    ref = net(rainy[400:700, 100:900])
    assert np.abs(out[400:700, 100:900].astype(int) - ref).max() <= 1  # rounding only


def test_half_scale_deraining_still_moves_towards_clean(net, frame):
    rainy = synthesize(frame, "heavy", seed=2).rainy
    err = np.abs(rainy.astype(int) - frame).mean()
    half = derain_box(net, rainy, scale=0.5)
    assert np.abs(half.astype(int) - frame).mean() < err


def test_small_native_footage_is_derained_at_the_reference_width(net, frame, monkeypatch):
    # a view set up from 512-px footage (camera auto) has 512 px as its native width:
    # the network still sees the road at 0.7 of 1280, not at 0.7 of 512
    import cv2

    from clearlane.pipeline import DERAIN_REFERENCE_WIDTH_PX

    widths = []

    def rain_layer(img, gain=None):
        widths.append(img.shape[1])
        return np.zeros(img.shape, np.float32)

    monkeypatch.setattr(net, "rain_layer", rain_layer)
    small = cv2.resize(frame, (512, 288), interpolation=cv2.INTER_AREA)
    for profile, img in (
        (CameraProfile.load("udacity").for_image_size((512, 288)), small),
        (CameraProfile.load("udacity"), frame),
    ):
        pipe = LanePipeline(profile, track=False, derain=net, derain_scale=0.7)
        pipe.process_frame(img)
        x0, _, x1, _ = pipe.road_box((img.shape[1], img.shape[0]))
        want = (x1 - x0) * 0.7 * DERAIN_REFERENCE_WIDTH_PX / img.shape[1]
        assert abs(widths[-1] - want) <= 1


def test_pipeline_with_derain_reports_it(frame):
    rainy = synthesize(frame, "heavy", seed=0).rainy
    pipe = LanePipeline("udacity", track=False, derain="rrbc_fast")
    lanes, derained = pipe.process_frame(rainy)
    assert lanes.derained and derained is not None
    assert "derain" in lanes.timings_ms and "warp" in lanes.timings_ms
    y0 = pipe.road_box((rainy.shape[1], rainy.shape[0]))[1]
    assert np.array_equal(derained[:y0], rainy[:y0])  # the sky is left alone
    rec = lanes.to_record()
    assert rec["derained"] is True and rec["rain_score"] is None
    # polylines written as their tenths of a pixel, not float32's noise
    points = [v for p in rec["left_image_px"] for v in p]
    assert points and all(len(repr(v).split(".")[-1]) <= 2 for v in points)


def test_auto_derains_rain_and_leaves_clean_frames(frame):
    pipe = LanePipeline("udacity", track=False, derain="auto", rain_every=1)
    clean = pipe.process(frame)
    pipe.reset()
    rainy = pipe.process(synthesize(frame, "heavy", seed=0).rainy)
    assert not clean.derained and clean.rain_score < 0.5
    assert rainy.derained and rainy.rain_score > 0.5
    assert "rain_score" in clean.timings_ms and "derain" not in clean.timings_ms


def test_auto_loads_the_network_only_when_a_frame_is_rainy(frame):
    pipe = LanePipeline("udacity", track=False, derain="auto", rain_every=1)
    pipe.process(frame)
    assert pipe.derainer._session is None
    pipe.process(synthesize(frame, "heavy", seed=0).rainy)
    assert pipe.derainer._session is not None


def test_auto_on_video_checks_doubtful_scores_with_the_flicker_unless_told_not_to():
    from clearlane.rain.score import RainFlicker
    from clearlane.runner import RunOptions, pipeline_for

    assert isinstance(LanePipeline("udacity", derain="auto").rain_gate.flicker, RainFlicker)
    assert LanePipeline("udacity", derain="auto", rain_flicker=False).rain_gate.flicker is None
    off = pipeline_for(RunOptions(camera="udacity", rain_flicker=False), "udacity", track=True)
    assert off.rain_gate.flicker is None
    # unrelated images get a score each, and no pairs
    assert LanePipeline("udacity", derain="auto", rain_every=1).rain_gate.flicker is None


def test_a_short_clip_is_rain_scored_several_times():
    """A 120-frame clip was scored once (frame 0, every 240th), so rain from frame 90 was
    never seen when the set-up's keyframes all came from before it."""
    from clearlane.runner import MIN_RAIN_SCORES, RAIN_SEEN_EVERY, RunOptions, pipeline_for

    def every(frames=None, rain_seen=False, **options):
        opts = RunOptions(camera="udacity", **options)
        pipe = pipeline_for(opts, "udacity", track=True, frames=frames, rain_seen=rain_seen)
        return pipe.rain_gate.every

    default = every()
    assert default == 240 and every(frames=120) == RAIN_SEEN_EVERY
    assert every(frames=400) == 400 // MIN_RAIN_SCORES and every(frames=10**5) == default
    assert every(frames=400, rain_seen=True) == RAIN_SEEN_EVERY
    assert every(frames=120, rain_every=100) == 100  # what the user asks is kept


def test_run_takes_bare_arrays_as_frames_numbered_in_order(samples):
    frames = [f.image for f in iter_frames(samples / "udacity_clip.mp4")][:3]
    got = list(LanePipeline("udacity").run(frames))
    assert [r.frame.index for r in got] == [0, 1, 2] and got[0].frame.stamp_ns is None
    assert got[0].frame.image is frames[0] and all(r.lanes.found for r in got)


def test_low_frame_rates_keep_the_rain_cadence_in_seconds_and_drop_the_flicker():
    """A judge's 2 frames/s clip of 17 frames, rain from frame 4, was scored only at frame
    0: every 24 frames is 12 s there. And a pair 0.1 s or more apart moves on too far for
    the flicker's flow: on the dry shadow clip thinned to 12.5 frames/s it called 7 of 24
    doubtful frames rainy, none at 25."""
    from clearlane.rain.score import RainFlicker
    from clearlane.runner import RunOptions, pipeline_for

    def gate(**kw):
        return pipeline_for(RunOptions(camera="udacity"), "udacity", track=True, **kw).rain_gate

    assert gate(fps=2.0, frames=17, rain_seen=True).every == 2
    assert gate(fps=2.0).every == 20  # 10 s
    assert gate(fps=2.0, frames=10**5, rain_seen=True).every == 2  # 1 s
    # at 24 frames/s and over, the cadences in frames stay
    assert gate(fps=25.0).every == gate().every == 240 and gate(fps=60.0).every == 240
    assert gate(fps=25.0, rain_seen=True).every == 24
    assert gate(fps=25.0).flicker is not None
    assert gate(fps=RainFlicker.MIN_FPS - 1).flicker is None
    assert gate(fps=None).flicker is not None  # a stream's rate is not known up front


def test_heavy_rain_gets_the_half_size_pass_unless_told_not_to(frame):
    from clearlane.derain.infer import HEAVY_RAIN_LEVELS
    from clearlane.runner import RunOptions, pipeline_for

    # on by default where the score picks the frames, off where every frame is derained
    assert LanePipeline("udacity", derain="auto").derainer.heavy_rain_levels == HEAVY_RAIN_LEVELS
    assert LanePipeline("udacity", derain="rrbc_fast_s2").derainer.heavy_rain_levels is None
    for derain in ("auto", "rrbc_fast_s2"):
        on = LanePipeline("udacity", derain=derain, derain_heavy_pass=True)
        assert on.derainer.heavy_rain_levels == HEAVY_RAIN_LEVELS
        off = LanePipeline("udacity", derain=derain, derain_heavy_pass=False)
        assert off.derainer.heavy_rain_levels is None
    off = pipeline_for(RunOptions(camera="udacity", heavy_pass=False), "udacity", track=False)
    assert off.derainer.heavy_rain_levels is None
    own = Derainer("rrbc_fast_s2")  # a network passed in keeps its own setting
    assert LanePipeline("udacity", derain=own).derainer is own
    # heavy texture rain opens the gate: the derained frames differ; a clean one does not
    wet = synthesize(frame, "heavy", look="texture", seed=3).rainy
    one = LanePipeline("udacity", track=False, derain="rrbc_fast_s2", derain_heavy_pass=False)
    two = LanePipeline("udacity", track=False, derain="rrbc_fast_s2", derain_heavy_pass=True)
    assert not np.array_equal(one.process_frame(wet)[1], two.process_frame(wet)[1])
    assert np.array_equal(one.process_frame(frame)[1], two.process_frame(frame)[1])


def test_run_is_a_generator_of_frame_results_in_order(samples):
    pipe = LanePipeline("udacity")
    gen = pipe.run(iter_frames(samples / "udacity_clip.mp4"))
    first = next(gen)
    assert isinstance(first, FrameResult) and first.derained_image is None
    rest = [r.frame.index for r in gen]
    assert rest == list(range(1, 60))


def test_bad_derain_options_are_refused():
    with pytest.raises(ClearlaneError, match="road or full"):
        LanePipeline("udacity", derain="rrbc_fast", derain_region="sky")
    with pytest.raises(ClearlaneError, match="scale"):
        LanePipeline("udacity", derain="rrbc_fast", derain_scale=3.0)
    with pytest.raises(ClearlaneError, match="unknown model"):
        LanePipeline("udacity", derain="no_such_model")
    # the words a user tries for the switch point at what it takes
    with pytest.raises(ClearlaneError, match="for no deraining use 'none'"):
        LanePipeline("udacity", derain="off")
    with pytest.raises(ClearlaneError, match="'auto' derains"):
        LanePipeline("udacity", derain="On")


def test_the_network_running_a_frame_ahead_changes_nothing_but_the_time(samples):
    # rainy frames of a clip: run() prepares each next frame's deraining on a worker
    # thread; the lanes must be those of the plain frame-by-frame loop, in order
    from clearlane.io.sources import Frame

    frames = [
        Frame(
            f.index,
            # heavy texture rain opens the heavy-rain pass's gate
            synthesize(f.image, "heavy", look="texture", seed=f.index).rainy
            if f.index % 3 == 2
            else synthesize(f.image, "heavy", seed=f.index).rainy,
            f.name,
        )
        for f in iter_frames(samples / "udacity_clip.mp4")
        if f.index < 8
    ]
    for model in ("rrbc_fast", "rrbc_fast_s2"):
        plain = LanePipeline("udacity", derain=model, derain_heavy_pass=True)
        want = [plain.process_frame(f.image, f.index) for f in frames]
        ahead = LanePipeline("udacity", derain=model, derain_heavy_pass=True)
        got = list(ahead.run(frames))
        assert [r.frame.index for r in got] == list(range(8))
        for (w, w_img), g in zip(want, got):
            assert g.lanes.derained and g.derained_image is not None
            np.testing.assert_array_equal(g.derained_image, w_img)
            assert g.lanes.offset_m == pytest.approx(w.offset_m)


def test_a_refused_frame_in_the_prepared_stage_reaches_the_caller(frame):
    from clearlane.io.sources import Frame

    pipe = LanePipeline("udacity", derain="rrbc_fast")
    odd = np.zeros((100, 333, 3), np.uint8)  # another aspect ratio than the profile's
    with pytest.raises(ClearlaneError, match="--camera auto"):
        list(pipe.run([Frame(0, frame, "a"), Frame(1, odd, "b")]))


def test_a_frame_that_is_not_bgr8_is_a_clear_error():
    import clearlane as cl
    from clearlane.errors import ClearlaneError

    pipe = cl.LanePipeline(camera="udacity", derain="none")
    grey = np.zeros((720, 1280), np.uint8)
    with pytest.raises(ClearlaneError, match=r"\(H, W, 3\) uint8 BGR, not uint8 \(720, 1280\)"):
        pipe.process(grey)
    assert pipe.process(cl.to_bgr8(grey)).frame_index == 0  # as the hint says


def test_a_dark_frames_road_box_is_lifted_by_the_frames_gain_not_its_own(net, frame, monkeypatch):
    # by day a road box is darker than its frame (asphalt): it must not be lifted then
    from clearlane.derain.infer import exposure_gain

    gains = []
    real = net.rain_layer
    monkeypatch.setattr(
        net, "rain_layer", lambda img, gain=None: gains.append(gain) or real(img, gain=gain)
    )
    box = (0, 420, frame.shape[1], frame.shape[0])
    assert exposure_gain(frame[420:]) > exposure_gain(frame) == 1.0
    derain_box(net, frame, box)
    night = np.round(frame * 0.1).astype(np.uint8)
    derain_box(net, night, box, scale=0.5)
    assert gains == [1.0, exposure_gain(night)] and gains[1] > 3


def test_an_unknown_detector_option_is_refused_when_the_pipeline_is_built():
    # it was taken, and failed as a TypeError inside the detector at the first frame
    from clearlane.errors import ClearlaneError
    from clearlane.pipeline import LanePipeline

    with pytest.raises(ClearlaneError, match=r"'foo' not options of the progressive detector"):
        LanePipeline("udacity", detector_options={"foo": 1})
    with pytest.raises(ClearlaneError, match="basic detector"):
        LanePipeline("udacity", method="basic", detector_options={"threshold": None})
    LanePipeline("udacity", method="basic", detector_options={"scale": 0.5})
