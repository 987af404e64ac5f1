from __future__ import annotations

import glob
import itertools

import cv2
import numpy as np
import pytest

from clearlane.metrics.image import mse, psnr, rgb2y, ssim


def img(seed=0, shape=(64, 80, 3)):
    return np.random.default_rng(seed).integers(0, 256, shape, dtype=np.uint8)


def test_mse_and_psnr_follow_eq_33_34():
    a = np.zeros((4, 5, 3), np.uint8)
    b = a.copy()
    b[0, 0, 0] = 60  # one channel value off by 60
    assert mse(a, b) == pytest.approx(3600 / (4 * 5 * 3))
    assert psnr(a, b) == pytest.approx(10 * np.log10(255**2 / (3600 / 60)))
    assert psnr(a, a) == float("inf")


def test_psnr_falls_as_noise_grows():
    ref = img(1)
    rng = np.random.default_rng(2)
    values = [
        psnr(np.clip(ref + rng.normal(0, s, ref.shape), 0, 255).astype(np.uint8), ref)
        for s in (2, 5, 10, 20)
    ]
    assert all(a > b for a, b in itertools.pairwise(values))


def test_y_channel_is_matlab_bt601():
    white, black = np.full((1, 1, 3), 255, np.uint8), np.zeros((1, 1, 3), np.uint8)
    assert rgb2y(white)[0, 0] == pytest.approx(235.0)
    assert rgb2y(black)[0, 0] == pytest.approx(16.0)
    red = np.array([[[0, 0, 255]]], np.uint8)  # BGR
    assert rgb2y(red)[0, 0] == pytest.approx(16 + 65.481)


def test_ssim_is_one_for_identical_and_symmetric():
    a, b = img(3), img(4)
    assert ssim(a, a) == pytest.approx(1.0)
    assert ssim(a, b) == pytest.approx(ssim(b, a))
    assert ssim(a, b) < 0.2


def test_crop_border_ignores_the_border():
    a = img(5)
    b = a.copy()
    b[:4] = 0
    assert psnr(a, b, crop_border=4) == float("inf")


def test_shapes_must_match():
    with pytest.raises(ValueError, match="shapes differ"):
        psnr(img(0), img(0, (64, 81, 3)))


def test_matches_scikit_image():
    skm = pytest.importorskip("skimage.metrics")
    a, b = img(6, (96, 120, 3)), img(7, (96, 120, 3))
    b = ((a.astype(int) * 3 + b) // 4).astype(np.uint8)  # correlated pair
    assert psnr(a, b) == pytest.approx(skm.peak_signal_noise_ratio(b, a, data_range=255))
    ya, yb = rgb2y(a), rgb2y(b)
    ref = skm.structural_similarity(
        ya, yb, data_range=255, gaussian_weights=True, sigma=1.5, use_sample_covariance=False
    )
    assert ssim(a, b, y_channel=True) == pytest.approx(ref, abs=2e-3)


@pytest.mark.parametrize(
    ("name", "want_psnr", "want_ssim"), [("rain100h", 13.55, 0.379), ("rain12", 30.14, 0.855)]
)
def test_published_input_figures(shared_data, name, want_psnr, want_ssim):
    rainy = sorted(glob.glob(str(shared_data / "rain" / name / "rainy" / "*.png")))
    p, s = [], []
    for f in rainy:
        a, b = cv2.imread(f), cv2.imread(f.replace("rainy", "clean"))
        p.append(psnr(a, b, y_channel=True))
        s.append(ssim(a, b, y_channel=True))
    assert np.mean(p) == pytest.approx(want_psnr, abs=0.01)
    assert np.mean(s) == pytest.approx(want_ssim, abs=0.01)


def test_every_image_type_scores_as_the_same_picture_in_8_bits():
    rng = np.random.default_rng(7)
    a = rng.integers(0, 256, (32, 40, 3)).astype(np.uint8)
    b = np.clip(a.astype(int) + rng.integers(-9, 10, a.shape), 0, 255).astype(np.uint8)
    want_p, want_s = psnr(a, b, y_channel=True), ssim(a, b, y_channel=True)
    for conv in (
        lambda x: x.astype(np.uint16) * 257,  # 16 bits of the same picture
        lambda x: x.astype(np.float32) / 255.0,  # floats in [0, 1], as a derainer returns
        lambda x: x.astype(np.float64),  # floats in 0..255
    ):
        assert psnr(conv(a), conv(b), y_channel=True) == pytest.approx(want_p, abs=1e-4)
        assert ssim(conv(a), conv(b), y_channel=True) == pytest.approx(want_s, abs=1e-4)
    with pytest.raises(ValueError, match="two types"):
        psnr(a, b.astype(np.float32) / 255.0)  # scored 13.1 dB, silently


def test_a_crop_that_leaves_nothing_and_two_float_scales_are_refused():
    # both came out nan (with numpy's "mean of empty slice") or 5 dB for one image
    rng = np.random.default_rng(0)
    a = rng.integers(0, 256, (40, 60, 3), dtype=np.uint8)
    for c in (20, 400, -3):
        with pytest.raises(ValueError, match=f"crop_border {c}: leaves no pixels"):
            psnr(a, a // 2, crop_border=c)
    assert np.isfinite(psnr(a, a // 2, crop_border=19))
    with pytest.raises(ValueError, match="two scales"):
        psnr(a / 255.0, a.astype(np.float64))
    # BGRA with y_channel: the Y of its colour, its alpha aside
    bgra = np.dstack([a, np.full(a.shape[:2], 255, np.uint8)])
    other = np.dstack([a // 2, np.zeros(a.shape[:2], np.uint8)])
    assert psnr(bgra, other, y_channel=True) == pytest.approx(psnr(a, a // 2, y_channel=True))


def test_y_rounded_as_matlab_scores_the_rounded_channel():
    rng = np.random.default_rng(4)
    a = rng.integers(0, 256, (40, 48, 3), dtype=np.uint8)
    b = np.clip(a.astype(int) + rng.integers(-3, 4, a.shape), 0, 255).astype(np.uint8)
    ya, yb = np.round(rgb2y(a)), np.round(rgb2y(b))
    want = 10 * np.log10(255.0**2 / np.mean((ya - yb) ** 2))
    assert psnr(a, b, y_channel=True, round_y=True) == pytest.approx(want)
    assert psnr(a, b, y_channel=True, round_y=True) != pytest.approx(psnr(a, b, y_channel=True))
    assert ssim(a, a, y_channel=True, round_y=True) == pytest.approx(1.0)
