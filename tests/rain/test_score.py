"""The rain score behind ``--derain auto``: features, the fit, the gate."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from clearlane.errors import ClearlaneError
from clearlane.io.sources import read_image
from clearlane.rain.model import synthesize
from clearlane.rain.score import (
    FEATURES,
    RainGate,
    RainScorer,
    default_scorer,
    fit_logistic,
    rain_features,
)


def test_features_are_finite_and_independent_of_size(samples):
    img = read_image(samples / "frames" / "test2.jpg")
    f = rain_features(img)
    assert f.shape == (len(FEATURES),) and np.isfinite(f).all()
    half = img[::2, ::2]
    # the frame is resized to one width first, so a smaller copy reads about the same
    assert np.allclose(rain_features(half), f, atol=0.35)


def test_rain_crosses_the_default_score_on_the_bundled_frames(samples):
    """The shipped (learned) score never saw these frames: it was fitted on clean/. (How it
    does on a look it was fitted without is benchmarks/rain_score.py's question.)"""
    scorer = default_scorer()
    for path in sorted((samples / "frames").glob("*.jpg")):
        img = read_image(path)
        clean = scorer(img)
        for preset in ("moderate", "heavy"):
            rainy = scorer(synthesize(img, preset, seed=3).rainy)
            assert rainy > 0.5 > clean, (path.name, preset, clean, rainy)


def test_rain_raises_the_logistic_fallback_score(samples):
    scorer = RainScorer.load()
    for path in sorted((samples / "frames").glob("*.jpg")):
        img = read_image(path)
        assert scorer(synthesize(img, "heavy", seed=3).rainy) > scorer(img), path.name


def test_flat_image_is_not_rain():
    assert RainScorer.load()(np.full((360, 640, 3), 128, np.uint8)) < 0.5


def test_fit_logistic_separates_and_recovers_the_direction():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 3))
    w_true = np.array([2.0, -1.0, 0.0])
    y = (x @ w_true + 0.3 + 0.2 * rng.normal(size=400) > 0).astype(float)
    mean, std, w, b = fit_logistic(x, y)
    p = 1 / (1 + np.exp(-(((x - mean) / std) @ w + b)))
    assert ((p > 0.5) == y).mean() > 0.95
    cos = w @ w_true / np.linalg.norm(w) / np.linalg.norm(w_true)
    assert cos > 0.95


class FakeScorer:
    threshold = 0.5

    def __init__(self, scores):
        self.scores = list(scores)
        self.calls = 0

        self.threads = []

    def __call__(self, image):
        self.calls += 1
        self.threads.append(threading.current_thread().name)
        return self.scores.pop(0)


def test_gate_scores_every_nth_frame_with_hysteresis():
    fake = FakeScorer([0.55, 0.45, 0.35, 0.65])
    gate = RainGate(fake, every=3, on=0.6, off=0.4)
    decisions = [gate(None) for _ in range(12)]
    assert fake.calls == 4  # frames 0, 3, 6, 9
    rainy = [d[0] for d in decisions]
    # 0.55 -> on (first frame: threshold); 0.45 stays on (above off); 0.35 -> off; 0.65 -> on
    assert rainy == [True] * 6 + [False] * 3 + [True] * 3
    assert [d[1] for d in decisions][:4] == [0.55, None, None, 0.45]


def test_gate_with_lag_applies_each_score_lag_frames_late_off_the_main_thread():
    fake = FakeScorer([0.55, 0.45, 0.35, 0.65])
    gate = RainGate(fake, every=3, on=0.6, off=0.4, lag=2)
    decisions = [gate(None) for _ in range(12)]
    # frame 0 is scored at once; the scores of frames 3, 6, 9 take effect at 5, 8, 11
    assert [d[0] for d in decisions] == [True] * 8 + [False] * 3 + [True]
    assert [d[1] for d in decisions] == [0.55] + [None] * 4 + [0.45] + [None] * 2 + [0.35] + [
        None
    ] * 2 + [0.65]
    assert fake.threads[0] == threading.current_thread().name
    assert all(t.startswith("rain-score") for t in fake.threads[1:])
    gate.reset()  # a new clip: its first frame is scored at once again
    gate.scorer = FakeScorer([0.2])
    assert gate(None) == (False, 0.2)


def test_gate_rejects_crossed_thresholds():
    with pytest.raises(ClearlaneError, match="off <= on"):
        RainGate(FakeScorer([]), on=0.3, off=0.6)


def test_bad_coefficient_file_is_named(tmp_path):
    p = tmp_path / "score.json"
    p.write_text(json.dumps({"mean": [0]}))
    with pytest.raises(ClearlaneError, match=r"score\.json"):
        RainScorer.load(p)
    with pytest.raises(ClearlaneError, match="missing"):
        RainScorer.load(tmp_path / "nope.json")


def test_ridge_strengths_follow_the_hessian_eigenvalues():
    import cv2

    from clearlane.rain.score import _ridges

    g = cv2.GaussianBlur(np.random.default_rng(5).random((40, 60), dtype=np.float32), (5, 5), 1)
    bright, dark, *_ = _ridges(g)
    gxx = cv2.Sobel(g, cv2.CV_32F, 2, 0, ksize=3).astype(float)
    gyy = cv2.Sobel(g, cv2.CV_32F, 0, 2, ksize=3).astype(float)
    gxy = cv2.Sobel(g, cv2.CV_32F, 1, 1, ksize=3).astype(float)
    hessian = np.stack([np.stack([gxx, gxy], -1), np.stack([gxy, gyy], -1)], -2)
    low, high = np.moveaxis(np.linalg.eigvalsh(hessian), -1, 0)
    # a bright line: strongly negative across, flat along; a dark line the mirror image
    np.testing.assert_allclose(bright, np.maximum(-low - np.abs(high), 0), atol=1e-5)
    np.testing.assert_allclose(dark, np.maximum(high - np.abs(low), 0), atol=1e-5)
    assert _ridges(g, with_dark=False)[1] is None


def test_features_do_not_depend_on_the_reused_buffers_or_the_thread():
    from concurrent.futures import ThreadPoolExecutor

    import cv2

    from clearlane.rain.score import _ridges

    rng = np.random.default_rng(8)
    images = [rng.integers(0, 255, (h, 2 * h, 3), dtype=np.uint8) for h in (90, 320, 90)]
    alone = [rain_features(im) for im in images]  # sizes change between calls
    with ThreadPoolExecutor(3) as pool:
        threaded = list(pool.map(rain_features, images * 4))
    np.testing.assert_array_equal(np.array(threaded), np.array(alone * 4))
    g = cv2.GaussianBlur(rng.random((40, 60), dtype=np.float32), (5, 5), 1)
    bufs: dict = {}
    into = _ridges(g, out=lambda name: bufs.setdefault(name, np.empty_like(g)))
    for a, b in zip(into, _ridges(g), strict=True):
        np.testing.assert_array_equal(a, b)
