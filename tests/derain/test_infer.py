"""The torch-free inference path with the shipped weights."""

from __future__ import annotations

import json
import subprocess
import sys

import cv2
import numpy as np
import pytest

from clearlane.derain.infer import Derainer, bundled_models
from clearlane.errors import ClearlaneError


@pytest.fixture(scope="module")
def net():
    if "rrbc_fast" not in bundled_models():
        pytest.skip("no bundled rrbc_fast weights")
    return Derainer("rrbc_fast", tile_px=128)


def test_inference_needs_no_torch():
    code = (
        "import sys, numpy as np; from clearlane.derain.infer import Derainer; "
        "Derainer('rrbc_fast')(np.zeros((40, 50, 3), np.uint8)); "
        "print('torch' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_shipped_weights_metadata_is_complete():
    for name, path in bundled_models().items():
        meta = json.loads(path.with_suffix(".json").read_text())
        assert meta["variant"] == name
        for key in ("config", "parameters", "input", "train_config", "trained_steps", "measured"):
            assert key in meta, key
        assert meta["input"]["colour_order"] == "RGB"
        assert meta["input"]["value_range"] == [0.0, 1.0]
        measured = meta["measured"]  # written by benchmarks/derain.py --record
        for split in ("rain12", "rain100h", "road"):
            assert {"psnr_rgb", "psnr_y", "ssim_y"} <= set(measured[split])
        # a shipped model must beat doing nothing on held-out road frames
        assert measured["road"]["psnr_y"] > measured["input"]["road"]


def test_shipped_models_remove_synthetic_rain(samples):
    import cv2

    from clearlane.metrics.image import psnr
    from clearlane.rain.model import synthesize

    clean = cv2.imread(str(samples / "frames" / "test5.jpg"))[420:676, 500:756]
    rainy = synthesize(clean, "heavy", seed=11).rainy
    before = psnr(rainy, clean, y_channel=True)
    for name in bundled_models():
        after = psnr(Derainer(name)(rainy), clean, y_channel=True)
        assert after > before + 0.5, (name, before, after)


@pytest.mark.parametrize("shape", [(37, 53, 3), (8, 9, 3), (300, 410, 3)])
def test_size_and_dtype_are_kept(net, shape):
    img = np.random.default_rng(0).integers(0, 256, shape, dtype=np.uint8)
    out = net(img)
    assert out.shape == img.shape and out.dtype == np.uint8


def test_tiles_approximate_one_pass(net, samples):
    import cv2

    img = cv2.resize(cv2.imread(str(samples / "frames" / "test2.jpg")), (410, 300))
    whole = Derainer(net.path)(img).astype(int)  # one pass
    tiled = net(img).astype(int)  # 128 px tiles: SE's global pooling sees less
    assert np.abs(whole - tiled).mean() < 1.0
    assert (np.abs(whole - tiled) > 20).mean() < 1e-3


@pytest.mark.parametrize("tile_px", [1280, 128])  # one blob pass; tiles with margins
@pytest.mark.parametrize("shape", [(200, 300, 3), (20, 30, 3)])  # the second is padded
def test_rain_layer_is_the_input_minus_the_derained_image(samples, tile_px, shape):
    import cv2

    from clearlane.rain.model import synthesize

    clean = cv2.resize(cv2.imread(str(samples / "frames" / "test5.jpg")), shape[1::-1])
    rainy = synthesize(clean, "heavy", seed=4).rainy
    model = Derainer("rrbc_fast", tile_px=tile_px)
    rain = model.rain_layer(rainy)
    assert rain.shape == rainy.shape and rain.dtype == np.float32
    derained = model(rainy).astype(np.float32)
    # the same network output, rounded (and clipped to 0..255) in one and not the other
    inside = (derained > 0) & (derained < 255)
    assert inside.mean() > 0.9
    assert np.abs(rain * 255 - (rainy - derained))[inside].max() <= 0.51
    with pytest.raises(ClearlaneError, match="uint8 BGR"):
        model.rain_layer(rainy[..., 0])


@pytest.mark.parametrize("kind", ["grey", "bgra", "uint16"])
def test_grey_alpha_and_16bit(net, kind):
    rng = np.random.default_rng(2)
    if kind == "grey":
        img = rng.integers(0, 256, (40, 60), dtype=np.uint8)
    elif kind == "bgra":
        img = rng.integers(0, 256, (40, 60, 4), dtype=np.uint8)
    else:
        img = rng.integers(0, 65536, (40, 60, 3), dtype=np.uint16)
    out = net(img)
    assert out.shape == img.shape and out.dtype == img.dtype
    if kind == "bgra":
        assert np.array_equal(out[..., 3], img[..., 3])


def test_a_12_bit_image_in_16_bits_is_derained_at_its_own_scale(net, samples):
    frame = cv2.imread(str(sorted((samples / "frames").glob("*.jpg"))[0]))
    img8 = cv2.resize(frame, (96, 64), interpolation=cv2.INTER_AREA)
    img12 = (img8.astype(np.uint32) * 4095 // 255).astype(np.uint16)
    out12 = net(img12)
    assert out12.dtype == np.uint16 and out12.max() <= 4095
    # the network saw the picture, not a black frame: as the 8-bit one, to a level or so
    as8 = out12.astype(np.float32) * 255 / 4095
    assert np.abs(as8 - net(img8).astype(np.float32)).mean() < 1.0


def test_unknown_model_lists_the_bundled_ones():
    with pytest.raises(ClearlaneError, match="bundled"):
        Derainer("rrbc_nonexistent")


def test_corrupt_weights_are_a_clear_error(tmp_path):
    (tmp_path / "m.onnx").write_bytes(b"garbage")
    (tmp_path / "m.json").write_text("{}")
    with pytest.raises(ClearlaneError, match="not a loadable ONNX model"):
        Derainer(tmp_path / "m.onnx")
    (tmp_path / "n.onnx").write_bytes(b"garbage")
    with pytest.raises(ClearlaneError, match=r"metadata n\.json is not beside it"):
        Derainer(tmp_path / "n.onnx")


def test_a_lazy_derainer_loads_its_session_on_the_first_image(tmp_path, samples):
    import cv2

    net = Derainer("rrbc_fast", lazy=True)
    assert net._session is None
    img = cv2.imread(str(samples / "frames" / "test5.jpg"))[420:484, 500:564]
    assert np.array_equal(net(img), Derainer("rrbc_fast")(img))
    assert net._session is not None
    (tmp_path / "m.onnx").write_bytes(b"garbage")
    (tmp_path / "m.json").write_text("{}")
    late = Derainer(tmp_path / "m.onnx", lazy=True)  # metadata is read now, the model later
    with pytest.raises(ClearlaneError, match="not a loadable ONNX model"):
        late(img)


def test_float_images_are_derained_as_float_and_other_types_refused(net):
    # a float TIFF (values 0..1) derains as its 8-bit copy does, and stays float
    rng = np.random.default_rng(3)
    img = rng.integers(0, 256, (40, 60, 3), dtype=np.uint8)
    as_float = img.astype(np.float32) / 255
    out = net(as_float)
    assert out.dtype == np.float32 and out.shape == img.shape
    assert np.abs(out * 255 - net(img).astype(np.float32)).max() < 1.0  # rounding apart
    as_float[0, 0] = np.nan  # a bad pixel is read as black, not spread by the network
    assert np.isfinite(net(as_float)).all()
    with pytest.raises(ClearlaneError, match="8 or 16 bit or float"):
        net(np.zeros((10, 10, 3), np.int32))
    # 0..255 in a float array came back almost white; an empty one raised numpy's error
    with pytest.raises(ClearlaneError, match=r"must be in 0..1.*divide by 255"):
        net(img.astype(np.float32))
    with pytest.raises(ClearlaneError, match="shape"):
        net(np.zeros((0, 0, 3), np.uint8))
    bright = as_float.copy()
    bright[:5, :5] = 4.0  # an HDR highlight is no 0..255 image
    assert net(bright).dtype == np.float32


@pytest.mark.parametrize("tile_px", [128, 1280])
def test_grey_is_derained_as_three_equal_channels(samples, tile_px):
    import cv2

    net = Derainer("rrbc_fast", tile_px=tile_px)
    grey = cv2.imread(str(samples / "frames" / "test5.jpg"), cv2.IMREAD_GRAYSCALE)[400:600, :400]
    as_bgr = net(np.repeat(grey[..., None], 3, 2))
    assert np.abs(net(grey).astype(int) - as_bgr.mean(axis=2).round()).max() <= 1
    bgra = np.dstack([np.repeat(grey[..., None], 3, 2), np.full_like(grey, 7)])
    out = net(bgra)
    assert np.array_equal(out[..., :3], as_bgr) and (out[..., 3] == 7).all()


def test_memory_of_a_tiled_image_is_bounded_by_the_tile(samples):
    """A large image is converted tile by tile: the float copies of the whole image
    (4 bytes x 3 channels each, several of them) never exist."""
    import tracemalloc

    net = Derainer("rrbc_fast", tile_px=256)
    img = np.random.default_rng(0).integers(0, 256, (2400, 2400, 3), dtype=np.uint8)
    tracemalloc.start()
    out = net(img)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert out.shape == img.shape
    # the output (17 MB) plus a few 256 px float tiles; one float copy would be 69 MB
    assert peak < img.nbytes + 30e6, peak / 1e6


def test_a_copy_on_its_own_threads_gives_the_same_layer(net):
    one = net.with_threads(1)
    assert one._session is None and one.threads == 1 and net.threads != 1
    img = (np.random.default_rng(3).random((64, 96, 3)) * 255).astype(np.uint8)
    np.testing.assert_allclose(one.rain_layer(img), net.rain_layer(img), atol=1e-5)
    assert one.session is not net.session


def test_a_model_card_keeps_only_finite_figures_and_knows_what_it_was_not_told(tmp_path):
    from clearlane.derain.infer import model_card

    (tmp_path / "bare.onnx").write_bytes(b"")
    bare = model_card(tmp_path / "bare.onnx")  # no metadata at all: lists, says nothing
    assert bare["name"] == "bare" and bare["looks"] is None and bare["measured"] == {}
    (tmp_path / "odd.onnx").write_bytes(b"")
    (tmp_path / "odd.json").write_text(
        '{"parameters": true, "trained_steps": 100,'
        ' "measured": {"seconds_640x360": Infinity, "input": {"rain12": NaN, "r": 30.1},'
        ' "rain12": {"psnr_y": NaN, "ssim_y": 0.9, "ok": true}},'
        ' "train_config": {"mix": true, "exclude_looks": ["texture"]}}'
    )
    card = model_card(tmp_path / "odd.onnx")
    assert card["parameters"] is None and card["trained_steps"] == 100
    assert card["ms_640x360"] is None and card["input_psnr"] == {"r": 30.1}
    assert card["measured"] == {"rain12": {"ssim_y": 0.9}}
    assert card["looks"] == "mix without texture"
    json.loads(json.dumps(card, allow_nan=False))  # strict JSON


def test_the_heavy_pass_takes_out_heavy_rain_better_and_leaves_light_rain_alone(samples):
    from clearlane.metrics.image import psnr
    from clearlane.rain.looks import apply_looks, look_preset

    clean = cv2.resize(
        cv2.imread(str(samples / "frames" / "test2.jpg")), (480, 270), interpolation=cv2.INTER_AREA
    )

    def rain(preset):
        f = clean.astype(np.float32) / 255
        wet, _ = apply_looks(f, [look_preset("texture", preset)], np.random.default_rng(5))
        return np.round(wet * 255).astype(np.uint8)

    one = Derainer("rrbc_fast", threads=1)
    heavy = Derainer("rrbc_fast", threads=1, heavy_rain_levels=10.0)
    never = Derainer("rrbc_fast", threads=1, heavy_rain_levels=255.0)
    downpour, drizzle = rain("heavy"), rain("light")
    assert np.array_equal(never(downpour), one(downpour))  # over the gate: one pass
    assert np.array_equal(heavy(drizzle), one(drizzle))  # light rain stays under it
    gain = psnr(heavy(downpour), clean, y_channel=True) - psnr(one(downpour), clean, y_channel=True)
    assert gain > 1.0
    layer = heavy.rain_layer(downpour)  # the lane pipeline's path agrees with __call__
    back = np.clip(np.round(downpour - 255 * layer), 0, 255)
    assert np.abs(back - heavy(downpour).astype(float)).mean() < 1.0
    with pytest.raises(ClearlaneError, match="heavy_rain_levels"):
        Derainer("rrbc_fast", heavy_rain_levels=-1)


def test_the_pipelines_heavy_pass_matches_the_derain_commands():
    """rain_layer (uint8 BGR, the half-size copy as one blob) and derain_float (float RGB)
    open the gate on the same frames and take out about the same rain."""
    import clearlane as cl

    net = Derainer("rrbc_fast_s2", heavy_rain_levels=10.0)
    frame = cv2.imread(str(next(iter(sorted(cl.sample("frames").glob("*.jpg"))))))
    dry = cv2.resize(frame, (320, 180), interpolation=cv2.INTER_AREA)
    wet = cl.synthesize(dry, "heavy", look="texture", seed=3).rainy
    for img in (dry, wet):
        x = np.ascontiguousarray(img[..., ::-1].astype(np.float32) / 255)
        gate = net._heavy_layer(img) is not None
        assert gate == (net._heavy_layer(x) is not None)
        ref = (x - net.derain_float(x))[..., ::-1]
        assert np.abs(net.rain_layer(img) - ref).max() < 0.02
    assert net._heavy_layer(wet) is not None and net._heavy_layer(dry) is None


@pytest.mark.parametrize(
    ("tile_px", "size"),
    [(1280, (300, 170)), (160, (300, 170)), (1280, (301, 171))],  # one pass, tiles, odd sides
)
def test_the_flip_average_is_mirror_symmetric_and_averages_the_two_passes(samples, tile_px, size):
    from clearlane.metrics.image import psnr
    from clearlane.rain.looks import apply_looks, look_preset

    clean = cv2.resize(
        cv2.imread(str(samples / "frames" / "test2.jpg")), size, interpolation=cv2.INTER_AREA
    )
    f = clean.astype(np.float32) / 255
    wet, _ = apply_looks(f, [look_preset("streaks", "heavy")], np.random.default_rng(3))
    rainy = np.round(wet * 255).astype(np.uint8)
    one = Derainer("rrbc_fast_s2", threads=1, tile_px=tile_px)
    both = Derainer("rrbc_fast_s2", threads=1, tile_px=tile_px, flip_average=True)
    x = rainy.astype(np.float32)[..., ::-1] / 255  # RGB, as the model takes it
    mean = 0.5 * (one.derain_float(x) + one.derain_float(x[:, ::-1].copy())[:, ::-1])
    # whatever the network, the average of a frame and its mirror commutes with mirroring;
    # tiles are laid from the left, so a mirrored frame's tiles differ: nearly, there
    mirrored = both.derain_float(x[:, ::-1].copy())[:, ::-1]
    for a, b in ((both.derain_float(x), mean), (mirrored, both.derain_float(x))):
        diff = np.abs(a - b)
        assert diff.max() < 1e-5 if tile_px == 1280 else diff.mean() < 2e-3
    # and it still takes the rain out, no worse than one pass
    got = psnr(both(rainy), clean, y_channel=True)
    assert got > psnr(rainy, clean, y_channel=True) + 0.5
    assert got > psnr(one(rainy), clean, y_channel=True) - 0.1


def test_metadata_saved_as_utf_16_is_read_and_a_binary_one_refused(tmp_path):
    import shutil

    src = bundled_models()["rrbc_fast"]
    shutil.copy(src, tmp_path / "m.onnx")
    text = src.with_suffix(".json").read_text()
    (tmp_path / "m.json").write_bytes(text.encode("utf-16"))
    assert Derainer(tmp_path / "m.onnx").meta == json.loads(text)
    (tmp_path / "m.json").write_bytes(b"\x89PNG\r\n\x1a\n")
    with pytest.raises(ClearlaneError, match="not a text file"):
        Derainer(tmp_path / "m.onnx")


def test_exposure_gain_lifts_dark_frames_only_and_is_capped(samples):
    from clearlane.derain.infer import DARK_LEVEL, MAX_DARK_GAIN, exposure_gain

    day = cv2.imread(str(samples / "frames" / "test5.jpg"))
    assert exposure_gain(day) == 1.0
    p90 = np.percentile(day[::4, ::4].mean(axis=2), 90) / 255
    gains = [exposure_gain(np.round(day * k).astype(np.uint8)) for k in (0.5, 0.2, 0.1, 0.05)]
    assert gains == sorted(gains) and gains[-1] <= MAX_DARK_GAIN
    # below the dark level the lifted frame sits at it (until the cap)
    assert gains[2] == pytest.approx(DARK_LEVEL / (0.1 * p90), rel=0.05)
    assert exposure_gain(day.astype(np.float32) / 255) == 1.0  # float frames: 0..1
    assert exposure_gain(np.zeros((8, 8, 3), np.uint8)) == MAX_DARK_GAIN


def test_a_dark_frame_is_derained_brightened_and_a_day_frame_as_before(samples):
    """Night rain is a tenth of its daylight contrast: shown at a daylight exposure the
    network takes it out; shown as it is, it leaves most of it."""
    from clearlane.metrics.image import psnr
    from clearlane.rain.looks import apply_looks, look_preset

    clean = cv2.resize(cv2.imread(str(samples / "frames" / "test2.jpg")), (480, 270))
    f = clean.astype(np.float32) / 255
    wet, _ = apply_looks(f, [look_preset("texture", "moderate")], np.random.default_rng(3))
    lifted, raw = Derainer("rrbc_fast_s2"), Derainer("rrbc_fast_s2", lift_dark=False)
    day = np.round(wet * 255).astype(np.uint8)
    assert np.array_equal(lifted(day), raw(day))
    assert np.array_equal(lifted.rain_layer(day), raw.rain_layer(day))
    dark_clean, dark = (np.round(x * 0.12 * 255).astype(np.uint8) for x in (f, wet))
    before = psnr(dark, dark_clean)
    gain_lifted = psnr(lifted(dark), dark_clean) - before
    gain_raw = psnr(raw(dark), dark_clean) - before
    assert gain_lifted > gain_raw + 1.0, (gain_lifted, gain_raw)
    # the lane pipeline's path takes out the same rain
    back = np.clip(np.round(dark - 255 * lifted.rain_layer(dark)), 0, 255)
    assert np.abs(back - lifted(dark).astype(float)).mean() < 0.6


@pytest.mark.parametrize("kind", ["tiles", "uint16", "grey"])
def test_a_dark_frame_is_lifted_alike_in_tiles_at_16_bits_and_in_grey(samples, kind, monkeypatch):
    import clearlane.derain.infer as infer
    from clearlane.rain.model import synthesize

    clean = cv2.resize(cv2.imread(str(samples / "frames" / "test5.jpg")), (410, 300))
    dark = np.round(synthesize(clean, "heavy", seed=9).rainy * 0.1).astype(np.uint8)
    whole = Derainer("rrbc_fast_s2")(dark).astype(float)
    # what lifting changes (in grey levels of this dark frame): the bar for "alike"
    unlifted = np.abs(whole - Derainer("rrbc_fast_s2", lift_dark=False)(dark)).mean()
    assert unlifted > 0.1
    if kind == "tiles":  # one gain, the frame's, for every tile
        asked = []
        real = infer.exposure_gain
        monkeypatch.setattr(
            infer, "exposure_gain", lambda a, **kw: asked.append(a.shape) or real(a, **kw)
        )
        got = Derainer("rrbc_fast_s2", tile_px=160)(dark).astype(float)
        assert asked == [dark.shape]
        assert np.abs(got - whole).mean() < 0.6 * unlifted
    elif kind == "uint16":  # the same levels at 16 bits and in float: the same result
        dark[0, 0] = 255  # so that the file's values show it uses all 16 bits (sensor_bits)
        net = Derainer("rrbc_fast_s2")
        got = net(dark.astype(np.uint16) * 257) / 257.0
        as_float = net(dark.astype(np.float32) / 255) * 255  # neither rounded to 8 bits
        assert np.abs(got - as_float).mean() < 0.02
    else:  # grey is derained as three equal channels, lifted by the same gain
        g = cv2.cvtColor(dark, cv2.COLOR_BGR2GRAY)
        net = Derainer("rrbc_fast_s2")
        as_bgr = net(cv2.cvtColor(g, cv2.COLOR_GRAY2BGR)).mean(axis=2).round()
        np.testing.assert_array_equal(net(g), as_bgr)
        raw = Derainer("rrbc_fast_s2", lift_dark=False)(g).astype(float)
        assert np.abs(net(g) - raw).mean() > 0.5 * unlifted


def test_a_shrunk_pass_takes_its_rain_layer_out_at_full_size(samples):
    """``scale`` < 1 runs the network on a smaller copy and enlarges its rain layer (strip
    by strip): as the pipeline's derain_box does, for every dtype and channel layout."""
    from clearlane.io.sources import read_image
    from clearlane.pipeline import derain_box
    from clearlane.rain.model import synthesize

    net = Derainer("rrbc_fast_s2", threads=1)
    rainy = synthesize(read_image(samples / "frames" / "test2.jpg"), "heavy", look="texture").rainy
    a = net(rainy, scale=0.5)
    assert np.abs(a.astype(int) - derain_box(net, rainy, scale=0.5)).max() <= 1  # rounding
    assert not np.array_equal(a, net(rainy))  # another pass than the full-size one
    grey = cv2.cvtColor(rainy, cv2.COLOR_BGR2GRAY)
    assert net(grey, scale=0.5).shape == grey.shape
    assert net(grey[..., None], scale=0.5).shape == grey.shape + (1,)
    bgra = np.dstack([rainy, np.full(grey.shape, 200, np.uint8)])
    assert (net(bgra, scale=0.5)[..., 3] == 200).all()
    as_float = net(rainy.astype(np.float32) / 255, scale=0.5)
    assert as_float.dtype == np.float32 and np.abs(as_float * 255 - a).max() < 4
    twelve = net(rainy.astype(np.uint16) * 16, scale=0.5)  # a 12-bit sensor's frame
    assert twelve.dtype == np.uint16 and twelve.max() <= 4095
    with pytest.raises(ClearlaneError, match=r"scale 1\.5"):
        net(rainy, scale=1.5)


def test_auto_scale_brings_the_long_side_to_the_training_frames():
    from clearlane.derain.infer import TRAINED_MAX_SIDE_PX, auto_scale

    assert auto_scale((720, 1280, 3)) == 1.0 and auto_scale((321, 481)) == 1.0
    assert auto_scale((2160, 3840, 3)) == pytest.approx(TRAINED_MAX_SIDE_PX / 3840)
    assert auto_scale((4000, 3000)) == pytest.approx(TRAINED_MAX_SIDE_PX / 4000)  # portrait


def test_derain_float_refuses_a_uint8_or_0_to_255_image():
    net = Derainer("rrbc_fast_s2")
    img = np.full((32, 48, 3), 120, np.uint8)
    with pytest.raises(ClearlaneError, match="goes to the Derainer itself"):
        net.derain_float(img)
    with pytest.raises(ClearlaneError, match="median of 120"):
        net.derain_float(img.astype(np.float32))
    assert net.derain_float(img / 255.0).shape == (32, 48, 3)
