"""The learned rain score: training, export, and the torch-free scorer agreeing with torch."""

from __future__ import annotations

import json

import numpy as np
import pytest

from clearlane.errors import ClearlaneError
from clearlane.rain.looks import LookMix
from clearlane.rain.score import RainNetScorer, bundled_rain_net, default_scorer, net_input

torch = pytest.importorskip("torch")

from clearlane.rain.score_net import (  # noqa: E402
    RainNet,
    accuracy,
    export_rain_net,
    rain_net_from_onnx,
    render_pool,
    train_rain_net,
)


def scenes(n, seed=0, h=240, w=320):
    import cv2

    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        base = rng.integers(30, 220, (h // 16, w // 16, 3), dtype=np.uint8)
        img = cv2.resize(base, (w, h), interpolation=cv2.INTER_CUBIC)
        out.append(cv2.GaussianBlur(img, (0, 0), 2))
    return out


def test_net_input_is_standardised_and_scale_free():
    img = scenes(1)[0]
    x = net_input(img)
    assert x.shape == (480, 640) and x.dtype == np.float32
    assert abs(float(x.mean())) < 1e-3 and abs(float(x.std()) - 1) < 1e-2
    brighter = np.clip(img.astype(int) * 0.5 + 40, 0, 255).astype(np.uint8)
    assert np.allclose(net_input(brighter), x, atol=0.1)  # exposure drops out


def test_a_short_training_learns_streak_texture_and_onnx_agrees(tmp_path):
    torch.set_num_threads(1)
    mix = LookMix(probabilities=(("texture", 1.0),))
    xs, ys = render_pool(scenes(24), mix, repeats=1, seed=1, progress=False)
    assert ys.tolist() == [0, 1] * 24
    model, curve = train_rain_net(xs, ys, steps=150, batch=16, crop=(128, 128), progress=False)
    assert curve[-1]["loss"] < curve[0]["loss"]
    vx, vy = render_pool(scenes(10, seed=9), mix, repeats=1, seed=2, progress=False)
    assert accuracy(model, vx, vy) >= 0.8
    path = export_rain_net(model, tmp_path / "net.onnx")
    (tmp_path / "net.json").write_text(json.dumps({"threshold": 0.5, "info": {"x": 1}}))
    scorer = RainNetScorer.load(path)
    img = scenes(1, seed=4)[0]
    with torch.no_grad():
        ref = float(torch.sigmoid(model(torch.from_numpy(net_input(img))[None, None]))[0])
    assert scorer(img) == pytest.approx(ref, abs=1e-4)
    assert scorer.info == {"x": 1}


def test_faded_rain_sits_closer_to_its_dry_sibling():
    mix = LookMix(probabilities=(("texture", 1.0),))

    def gap(**fade):
        xs = render_pool(scenes(12), mix, repeats=1, seed=3, progress=False, **fade)[0]
        return float(np.mean([np.abs(r - d).mean() for d, r in zip(xs[::2], xs[1::2])]))

    full, faint = gap(fade=0.0), gap(fade=1.0, fade_min=1e-3)
    assert faint < 0.6 * full


def test_night_recordings_come_to_dry_and_rainy_versions_alike():
    """Noise on the dry side only would teach that noise is dry; on the rainy side only,
    that it is rain (the shipped score's fault: 90 % of dark noisy dry frames rainy)."""
    from clearlane.rain.score_net import night_sensor

    def roughness(x):
        return float(np.abs(np.diff(np.asarray(x, float), axis=1)).mean())

    img = scenes(1)[0]
    rng = np.random.default_rng(0)
    dark = [night_sensor(img, rng) for _ in range(20)]
    assert all(d.shape == img.shape and d.dtype == np.uint8 for d in dark)
    assert max(float(d.mean()) for d in dark) < 0.4 * float(img.mean()) + 10  # 5-40 % light
    # and noise on top: at least 2 levels, 2.3 of mean step, over the scene's own steps
    assert min(roughness(d) for d in dark) > 0.4 * roughness(img) + 1.5
    mix = LookMix(probabilities=(("texture", 1.0),))
    plain = render_pool(scenes(8), mix, repeats=1, seed=5, progress=False)[0]
    night = render_pool(scenes(8), mix, repeats=1, seed=5, progress=False, night=1.0)[0]
    # the inputs are standardised (no brightness left): the noise shows as fine texture,
    # on the dry versions (even places) and the rainy ones (odd places) alike
    for side in (0, 1):
        assert np.median([roughness(x) for x in night[side::2]]) > 1.5 * np.median(
            [roughness(x) for x in plain[side::2]]
        )


@pytest.mark.parametrize("channels", [(8, 16, 24, 32), (8, 12, 16, 24, 32)])
def test_rain_net_is_fully_convolutional(channels):
    m = RainNet(channels).eval()
    with torch.no_grad():
        for h, w in ((64, 64), (181, 640), (97, 333)):
            assert m(torch.zeros(2, 1, h, w)).shape == (2,)


def test_bad_score_files_are_clear_errors(tmp_path):
    with pytest.raises(ClearlaneError, match="missing"):
        RainNetScorer.load(tmp_path / "none.onnx")
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"not a model")
    with pytest.raises(ClearlaneError, match="not a loadable"):
        RainNetScorer.load(bad)(np.zeros((40, 60, 3), np.uint8))
    (tmp_path / "bad.json").write_text('{"threshold": "high"}')
    with pytest.raises(ClearlaneError, match="threshold"):
        RainNetScorer.load(bad)


def test_the_shipped_scorer_is_the_learned_one_when_bundled():
    s = default_scorer()
    assert isinstance(s, RainNetScorer) == (bundled_rain_net() is not None)


def test_an_exported_score_loads_back_for_a_warm_start(tmp_path):
    torch.manual_seed(3)
    net = RainNet((4, 8, 12)).eval()
    back = rain_net_from_onnx(export_rain_net(net, tmp_path / "n.onnx")).eval()
    assert [c.out_channels for c in back.convs] == [4, 8, 12]
    x = torch.randn(2, 1, 96, 160)
    with torch.no_grad():
        assert torch.allclose(back(x), net(x), atol=1e-6)
