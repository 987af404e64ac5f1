"""The rain score behind ``--derain auto``: features, the fit, the gate."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest

from clearlane.errors import ClearlaneError
from clearlane.io.sources import read_image
from clearlane.rain.looks import night_sensor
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


@pytest.mark.parametrize("scorer", [default_scorer(), RainScorer.load()], ids=["net", "logistic"])
def test_a_frame_scores_the_same_in_any_depth_or_channels(samples, scorer):
    """A float image in 0..1 was read as uint8 levels, all but black: a Rain12 image scored
    0.996 as uint8 and 0.002 as float."""
    rainy = synthesize(read_image(samples / "frames" / "test2.jpg"), "heavy", seed=3).rainy
    p = scorer(rainy)
    assert p > 0.5
    for other in (rainy.astype(np.float32) / 255, rainy.astype(np.uint16) * 257):
        assert scorer(other) == pytest.approx(p, abs=0.02)
    bgra = np.dstack([rainy, np.full(rainy.shape[:2], 255, np.uint8)])
    assert scorer(bgra) == pytest.approx(p, abs=1e-6)


def test_the_bundled_frames_filmed_at_night_are_not_taken_for_rain(samples):
    """A cheap camera's night: a tenth of the light, 10 grey levels of sensor noise. The
    score shipped before session 22 called these frames rainy (0.40-0.68; 76 % of the
    Udacity and P1 frames), and derained every one. Rain at the same night still counts."""
    from clearlane.io.sources import iter_frames

    scorer = default_scorer()
    imgs = [read_image(p) for p in sorted((samples / "frames").glob("*.jpg"))]
    imgs += [f.image for f in iter_frames(samples / "udacity_clip.mp4")][::10]
    rng = np.random.default_rng(0)

    def night(img):
        return night_sensor(img, rng, light=0.1, noise=10.0)

    dry = [scorer(night(img)) for img in imgs]
    assert max(dry) < 0.5, np.round(dry, 2)
    rainy = [scorer(night(synthesize(img, "heavy", seed=3).rainy)) for img in imgs[:3]]
    assert min(rainy) > 0.5, np.round(rainy, 2)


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


class FakeFlicker:
    """A flicker cue that answers from a list and records the frames it was shown."""

    min_score = 0.1

    def __init__(self, scores):
        self.scores = list(scores)
        self.pairs = []

    def __call__(self, first, second):
        self.pairs.append((first, second))
        return self.scores.pop(0)


def test_gate_asks_the_flicker_only_about_doubtful_frames_and_applies_it_next_frame():
    fake, flicker = FakeScorer([0.3, 0.05, 0.3, 0.3]), FakeFlicker([0.9, 0.2, 0.8])
    gate = RainGate(fake, every=4, on=0.6, off=0.4, flicker=flicker)
    decisions = [gate(i) for i in range(16)]
    # frame 0 doubtful (0.3): dry at once, its pair with frame 1 says rain (0.9) and takes
    # effect there with the first frame's rule; frame 4 (0.05) is surely dry: no pair, and
    # 0.05 turns it off; frame 8's pair (0.2) keeps it off; frame 12's (0.8) turns it on
    assert flicker.pairs == [(0, 1), (8, 9), (12, 13)]
    assert [d[0] for d in decisions] == [False] + [True] * 3 + [False] * 9 + [True] * 3
    assert [d[1] for d in decisions][:6] == [0.3, 0.9, None, None, 0.05, None]
    assert decisions[9][1] == 0.3 and decisions[13][1] == 0.8  # the larger of the two


def test_gate_with_lag_scores_the_pair_on_the_worker():
    fake, flicker = FakeScorer([0.3, 0.3, 0.7]), FakeFlicker([0.1, 0.9])
    gate = RainGate(fake, every=5, on=0.6, off=0.4, lag=2, flicker=flicker)
    decisions = [gate(i) for i in range(15)]
    # frame 0 and its pair run at once (0.1: dry); frame 5 and its pair with 6 on the
    # worker, in effect at 6 + 2 = 8; frame 10 (0.7) is rainy alone: no flicker asked, but
    # it is scored with its pair too, so in effect at 11 + 2 = 13
    assert flicker.pairs == [(0, 1), (5, 6)]
    assert [d[1] for d in decisions] == [0.3, 0.3] + [None] * 6 + [0.9] + [None] * 4 + [
        0.7,
        None,
    ]
    assert [d[0] for d in decisions] == [False] * 8 + [True] * 7
    assert all(t.startswith("rain-score") for t in fake.threads[1:])


def test_gate_for_unrelated_images_never_pairs_them():
    gate = RainGate(FakeScorer([0.3] * 3), every=1, flicker=FakeFlicker([]))
    assert gate.flicker is None and [gate(i)[0] for i in range(3)] == [False] * 3
    # nor when a folder run sets every to 1 after the gate was built for video
    gate = RainGate(FakeScorer([0.3] * 3), every=240, flicker=FakeFlicker([]))
    gate.every = 1
    assert gate.flicker is None and [gate(i)[0] for i in range(3)] == [False] * 3


def test_a_doubtful_score_waits_for_its_pair_so_rain_is_not_switched_off_for_a_frame():
    fake, flicker = FakeScorer([0.9, 0.3]), FakeFlicker([0.95])
    gate = RainGate(fake, every=4, on=0.6, off=0.4, flicker=flicker)
    decisions, worked = [], []
    for i in range(8):
        decisions.append(gate(i))
        worked.append(gate.worked)
    # frame 4 alone (0.3) is under off, but its pair with 5 says rain: on throughout
    assert [d[0] for d in decisions] == [True] * 8
    # frame 4's score ran there (its time is counted there) though it took effect at 5
    assert worked == [True, False, False, False, True, True, False, False]
    assert [d[1] for d in decisions] == [0.9, None, None, None, None, 0.95, None, None]


def test_a_next_frame_of_another_size_keeps_the_single_score():
    flicker = FakeFlicker([0.9])
    gate = RainGate(FakeScorer([0.3]), every=4, flicker=flicker)
    a, b = np.zeros((4, 6, 3), np.uint8), np.zeros((5, 6, 3), np.uint8)
    assert gate(a) == (False, 0.3) and gate(b) == (False, 0.3) and flicker.pairs == []


def _moved(img: np.ndarray, dx: float, zoom: float) -> np.ndarray:
    import cv2

    h, w = img.shape[:2]
    m = np.float32([[zoom, 0, (1 - zoom) * w / 2 + dx], [0, zoom, (1 - zoom) * h / 2]])
    return cv2.warpAffine(img, m, (w, h), borderMode=cv2.BORDER_REFLECT)


@pytest.mark.parametrize(("name", "look"), [("test2.jpg", "streaks"), ("test5.jpg", "texture")])
def test_flicker_tells_fresh_rain_from_a_moving_dry_scene(samples, name, look):
    """A dry frame and the same frame moved on (zoom and shift, as a car drives) keep their
    rain layers' correlation; fresh rain in each frame (two seeds) breaks it. (The
    chapter's moderate streaks on test5's shaded road measured 0.52-0.56: faint there.)"""
    from clearlane.rain.score import RainFlicker

    flicker = RainFlicker(threads=1)
    img = read_image(samples / "frames" / name)
    nxt = _moved(img, 2.0, 1.01)
    dry = flicker.correlation(img, nxt)
    assert dry > 0.8 and flicker(img, nxt) < 0.01
    wet_a = synthesize(img, look=look, seed=1).rainy
    wet_b = synthesize(nxt, look=look, seed=2).rainy
    assert flicker.correlation(wet_a, wet_b) < 0.3 and flicker(wet_a, wet_b) > 0.99
    assert flicker.structure(wet_a, wet_b) > flicker.min_structure > flicker.structure(img, nxt)
    # the same rain in both frames (drops on the glass) is no flicker
    assert flicker.correlation(wet_a, wet_a) > 0.99


def test_flicker_probability_falls_with_correlation_and_rises_with_structure():
    """P(rain) of the two cues: the lesser of two sigmoids, 0.5 where either sits on its
    bar and the other is far past it, monotone in each (no network is built)."""
    from clearlane.rain.score import RainFlicker

    f = RainFlicker(max_correlation=0.6, min_structure=0.22)
    assert f.probability(0.6, 0.9) == pytest.approx(0.5)
    assert f.probability(-0.5, 0.22) == pytest.approx(0.5)
    corr = np.linspace(-1, 1, 41)
    structure = np.linspace(0, 1, 41)
    by_corr = [f.probability(c, 0.4) for c in corr]
    by_structure = [f.probability(0.2, s) for s in structure]
    assert np.all(np.diff(by_corr) <= 0) and by_corr[0] > 0.99 > 0.01 > by_corr[-1]
    assert np.all(np.diff(by_structure) >= 0) and by_structure[0] < 0.01 < 0.99 < by_structure[-1]
    grid = [(c, s) for c in corr[::5] for s in structure[::5]]
    assert all(
        f.probability(c, s) <= min(f.probability(c, 1), f.probability(-1, s)) for c, s in grid
    )


def test_flicker_cues_are_its_correlation_and_structure(samples):
    from clearlane.rain.score import RainFlicker

    flicker = RainFlicker(threads=1)
    img = read_image(samples / "frames" / "test5.jpg")
    a, b = (
        synthesize(img, look="texture", seed=3).rainy,
        synthesize(img, look="texture", seed=4).rainy,
    )
    corr, structure = flicker.cues(a, b)
    assert corr == pytest.approx(flicker.correlation(a, b), abs=1e-6)
    assert structure == pytest.approx(flicker.structure(a, b), abs=1e-6)
    assert flicker(a, b) == pytest.approx(flicker.probability(corr, structure), abs=1e-9)


@pytest.mark.parametrize("name", ["test2.jpg", "straight_lines1.jpg"])
def test_a_night_cameras_fresh_noise_is_not_taken_for_fresh_rain(samples, name):
    """A tenth of the light and 8 levels of noise, drawn anew in each frame: the rain
    layers no longer correlate, as in rain (the correlation alone derained 59 of 60 such
    frames), but what changed between them is fine-grained, not streaks."""
    from clearlane.rain.score import RainFlicker

    flicker = RainFlicker(threads=1)
    rng = np.random.default_rng(0)

    def night(img):
        return night_sensor(img, rng, light=0.1, noise=8.0)

    img = read_image(samples / "frames" / name)
    a, b = night(img), night(_moved(img, 2.0, 1.01))
    assert flicker.correlation(a, b) < 0.3  # what the correlation alone calls rain
    assert flicker.structure(a, b) < 0.7 * flicker.min_structure
    assert flicker(a, b) < 0.01


def test_flicker_refuses_frames_of_two_sizes_and_bad_options(samples):
    from clearlane.rain.score import RainFlicker

    img = read_image(samples / "frames" / "test2.jpg")
    with pytest.raises(ClearlaneError, match="two sizes"):
        RainFlicker()(img, img[:-2])
    with pytest.raises(ClearlaneError, match="max_correlation"):
        RainFlicker(max_correlation=1.5)
    with pytest.raises(ClearlaneError, match="fast or medium"):
        RainFlicker(flow="slow")
    flat = np.full((200, 320, 3), 90, np.uint8)
    assert RainFlicker(threads=1).correlation(flat, flat) == pytest.approx(1.0, abs=1e-6)
    # a strip is no view: no evidence (DIS refuses such shapes, and its object is not
    # safe to use again after it has)
    strip = np.random.default_rng(0).integers(0, 255, (60, 1920, 3)).astype(np.uint8)
    f = RainFlicker(threads=1)
    assert f.correlation(strip, strip) == 1.0 and f.correlation(strip, strip) == 1.0


def test_the_rain_score_names_features_of_the_wrong_shape():
    from clearlane.rain.score import RainScorer

    with pytest.raises(ClearlaneError, match=r"features of shape \(5,\), not \(6,\)"):
        RainScorer.load().probability(np.zeros(5))
