from __future__ import annotations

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
