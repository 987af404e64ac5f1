from __future__ import annotations

import cv2
import numpy as np
import pytest

from clearlane.errors import ClearlaneError
from clearlane.rain.dataset import RainPairs, load_clean_frames


@pytest.fixture(scope="module")
def frames(samples):
    return load_clean_frames([samples / "frames", samples / "udacity_clip.mp4"], video_stride=20)


def test_loads_images_and_sampled_video_frames(frames):
    assert len(frames) == 3 + 3  # 3 images + frames 0, 20, 40 of the 60-frame clip
    assert all(f.dtype == np.uint8 and f.shape[2] == 3 for f in frames)


def test_items_are_reproducible_and_consistent(frames):
    ds = RainPairs(frames, patch_px=96, length=20, seed=4)
    a, b = ds[7], RainPairs(frames, patch_px=96, length=20, seed=4)[7]
    for k in ("rainy", "clean", "rain"):
        assert a[k].shape == (96, 96, 3) and a[k].dtype == np.float32
        np.testing.assert_array_equal(a[k], b[k])
    np.testing.assert_allclose(a["clean"] + a["rain"], a["rainy"], atol=1e-6)
    assert not np.array_equal(ds[7]["rainy"], ds[8]["rainy"])
    assert not np.array_equal(
        ds[7]["rainy"], RainPairs(frames, patch_px=96, length=20, seed=5)[7]["rainy"]
    )


def test_items_vary_in_rain(frames):
    ds = RainPairs(frames, patch_px=64, length=40, seed=0)
    densities = {round(ds[i]["params"].density) for i in range(40)}
    assert len(densities) > 30


def test_bad_dataset_arguments(frames, tmp_path):
    with pytest.raises(ClearlaneError, match="smaller than patch"):
        RainPairs(frames, patch_px=2000)
    with pytest.raises(ClearlaneError, match="unknown rain preset"):
        RainPairs(frames, presets=("drizzle",))
    with pytest.raises(ClearlaneError, match="no images or videos"):
        load_clean_frames([tmp_path])
    with pytest.raises(IndexError):
        RainPairs(frames, length=3)[3]


def test_scale_augmentation_keeps_the_patch_and_the_pair_exact():
    rng = np.random.default_rng(5)
    frames = [rng.integers(0, 255, (300, 400, 3), dtype=np.uint8)]
    ds = RainPairs(frames, patch_px=64, length=8, scale_min=0.4, seed=1)
    for i in range(8):
        item = ds[i]
        assert item["rainy"].shape == item["clean"].shape == (64, 64, 3)
        assert np.allclose(item["rainy"] - item["clean"], item["rain"], atol=1e-6)
    again = RainPairs(frames, patch_px=64, length=8, scale_min=0.4, seed=1)
    assert np.array_equal(ds[3]["rainy"], again[3]["rainy"])
    # shrunk crops hold more of the frame: their texture is finer than the full-scale crops'
    full = RainPairs(frames, patch_px=64, length=8, seed=1)
    assert not np.array_equal(ds[3]["clean"], full[3]["clean"])


def test_scale_min_out_of_range_is_refused():
    frames = [np.zeros((100, 100, 3), np.uint8)]
    with pytest.raises(ClearlaneError, match="scale_min"):
        RainPairs(frames, patch_px=32, scale_min=0.0)


@pytest.mark.parametrize("mix", [False, True])
def test_dry_items_are_left_as_they_are_and_the_rest_keep_their_rain(frames, mix):
    from clearlane.rain.looks import LookMix

    looks = LookMix.of(("streaks", "texture")) if mix else None
    ds = RainPairs(frames, patch_px=64, length=60, looks=looks, dry=0.3, seed=2)
    items = [ds[i] for i in range(60)]
    dry = [np.array_equal(it["rainy"], it["clean"]) for it in items]
    assert 8 <= sum(dry) <= 30  # about 18 of 60
    for it, d in zip(items, dry, strict=True):
        np.testing.assert_allclose(it["clean"] + it["rain"], it["rainy"], atol=1e-6)
        if not d:  # rain items still carry rain: bright streaks on average
            assert it["rain"].mean() > 0


def test_zero_shares_leave_items_as_before(frames):
    # sums of the items as the trainer drew them before the dry, camera-jitter and soften
    # shares existed: runs without them must keep drawing the same crops and rain
    from clearlane.rain.looks import LookMix

    before = {
        None: [7102.008, 8796.7414, 6211.3845, 7520.1453],
        ("streaks", "texture", "wet_road"): [7129.6943, 8941.5453, 6008.6864, 8101.5217],
    }
    for names, sums in before.items():
        looks = LookMix.of(names) if names else None
        ds = RainPairs(frames, patch_px=64, length=4, looks=looks, scale_min=0.5, seed=3)
        got = [float(ds[i]["rainy"].astype(np.float64).sum()) for i in range(4)]
        np.testing.assert_allclose(got, sums, atol=2e-3)


def test_soften_blurs_rainy_and_clean_alike_and_camera_changes_the_scene():
    rng = np.random.default_rng(7)
    frames = [cv2.GaussianBlur(rng.integers(0, 255, (200, 300, 3), dtype=np.uint8), (3, 3), 0)]

    def sharpness(a):
        g = a.mean(axis=2)
        return float(np.abs(np.diff(g, axis=1)).mean())

    plain = RainPairs(frames, patch_px=96, length=12, seed=6)
    soft = RainPairs(frames, patch_px=96, length=12, soften=1.0, seed=6)
    cam = RainPairs(frames, patch_px=96, length=12, camera_jitter=1.0, seed=6)
    for i in range(12):
        assert sharpness(soft[i]["clean"]) < sharpness(plain[i]["clean"])
        assert sharpness(soft[i]["rainy"]) < sharpness(plain[i]["rainy"])
        np.testing.assert_allclose(soft[i]["clean"] + soft[i]["rain"], soft[i]["rainy"], atol=1e-6)
    assert any(not np.array_equal(cam[i]["clean"], plain[i]["clean"]) for i in range(12))


def test_night_pairs_are_lifted_by_the_gain_the_derainer_gives_their_frame(frames):
    from clearlane.derain.infer import exposure_gain
    from clearlane.rain.dataset import at_night_lifted, night_gain
    from clearlane.rain.looks import LookMix

    frame = frames[0]
    rng = np.random.default_rng(1)
    for light, levels in ((0.05, 0.0), (0.1, 0.0), (0.3, 0.0), (0.05, 10.0), (0.1, 6.0)):
        # the frame recorded so, as a camera gives it to the derainer (rounded, clipped)
        noisy = frame * light + rng.normal(0.0, levels, frame.shape)
        dark = np.clip(np.round(noisy), 0, 255).astype(np.uint8)
        got = night_gain(frame, light=light, noise_levels=levels, rng=rng)
        assert got == pytest.approx(exposure_gain(dark), rel=0.03), (light, levels)
    # at 5 % light, 10 levels of noise raise the 90th percentile: a lower gain
    assert night_gain(frame, light=0.05, noise_levels=10.0, rng=rng) < 0.85 * night_gain(
        frame, light=0.05, noise_levels=0.0, rng=rng
    )
    crop = frame[420:516, 300:396].astype(np.float32) / 255  # a road crop
    lifted, same = at_night_lifted(crop, crop, light=0.1, noise_levels=5.0, gain=6.0, rng=rng)
    np.testing.assert_array_equal(lifted, same)  # the same noise in both
    np.testing.assert_array_equal(np.round(lifted * 255), lifted * 255)  # a camera's levels
    quiet, _ = at_night_lifted(crop, crop, light=0.1, noise_levels=0.0, gain=6.0, rng=rng)
    np.testing.assert_array_equal(quiet * 255, np.round(np.round(crop * 0.1 * 255) * 6.0))

    day = RainPairs(frames, patch_px=96, length=8, looks=LookMix(), seed=4)
    night = RainPairs(frames, patch_px=96, length=8, looks=LookMix(), night=1.0, seed=4)
    for i in range(8):
        d, n = day[i], night[i]
        np.testing.assert_allclose(n["clean"] + n["rain"], n["rainy"], atol=1e-6)
        assert not np.array_equal(n["clean"], d["clean"])
        # night frames carry their sensor noise
        smooth = cv2.GaussianBlur(n["clean"], (5, 5), 0)
        day_smooth = cv2.GaussianBlur(d["clean"], (5, 5), 0)
        assert np.abs(n["clean"] - smooth).mean() > np.abs(d["clean"] - day_smooth).mean()


def test_shares_out_of_range_are_refused(frames):
    from clearlane.derain.config import TrainConfig

    for name in ("dry", "camera_jitter", "soften", "night"):
        with pytest.raises(ClearlaneError, match=name):
            RainPairs(frames, patch_px=32, **{name: 1.5})
        with pytest.raises(ClearlaneError, match=f"--{name.replace('_', '-')}"):
            TrainConfig(**{name: -0.1})
    with pytest.raises(ClearlaneError, match="--mark-weight"):
        TrainConfig(mark_weight=-1.0)
