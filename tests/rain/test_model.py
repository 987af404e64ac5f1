from __future__ import annotations

import itertools
from dataclasses import replace

import numpy as np
import pytest

from clearlane.errors import ClearlaneError
from clearlane.metrics.image import psnr
from clearlane.rain.model import (
    PRESETS,
    RainParams,
    RainVideo,
    compose,
    preset,
    render_rain_layers,
    synthesize,
    terminal_velocity_m_s,
)
from clearlane.rain.spectrum import anisotropy, directional_energy, dominant_angle_deg


def scene(seed=0, h=180, w=320):
    rng = np.random.default_rng(seed)
    base = rng.integers(40, 200, (h // 8, w // 8, 3), dtype=np.uint8)
    import cv2

    return cv2.resize(base, (w, h), interpolation=cv2.INTER_CUBIC)


def test_bad_backgrounds_and_seeds_are_clear_errors():
    """An empty image raised AttributeError deep inside, a negative seed numpy's
    ValueError."""
    img = np.full((72, 128, 3), 100, np.uint8)
    with pytest.raises(ClearlaneError, match="too small"):
        synthesize(np.zeros((0, 0, 3), np.uint8))
    with pytest.raises(ClearlaneError, match="to_bgr8"):
        synthesize(img[..., 0])
    with pytest.raises(ClearlaneError, match="seed -1"):
        synthesize(img, seed=-1)
    assert synthesize(img, seed=np.int64(2)).rainy.shape == img.shape


def test_seeded_runs_are_identical_and_seeds_differ():
    img = scene()
    a, b = synthesize(img, "heavy", seed=5), synthesize(img, "heavy", seed=5)
    assert np.array_equal(a.rainy, b.rainy) and np.array_equal(a.rain, b.rain)
    assert not np.array_equal(a.rainy, synthesize(img, "heavy", seed=6).rainy)


def test_heavier_presets_lower_psnr_monotonically():
    img = scene(1, 360, 640)
    values = [
        np.mean([psnr(synthesize(img, name, seed=s).rainy, img) for s in range(3)])
        for name in ("light", "moderate", "heavy", "storm")
    ]
    assert all(a > b for a, b in itertools.pairwise(values)), values


def test_clean_plus_rain_layer_reproduces_the_rainy_image():
    s = synthesize(scene(2), "storm", seed=1)
    rebuilt = s.clean.astype(np.float32) / 255 + s.rain
    np.testing.assert_allclose(rebuilt, s.rainy.astype(np.float32) / 255, atol=1e-6)
    assert s.rain.dtype == np.float32 and s.rain.shape == s.clean.shape


def test_eq7_blend_of_background_and_layers_reproduces_o():
    img = scene(3)
    s = synthesize(img, "heavy", seed=2)
    o = compose(img.astype(np.float32) / 255, s.alphas, s.params)
    np.testing.assert_allclose(np.clip(np.round(o * 255), 0, 255), s.rainy, atol=1)


@pytest.mark.parametrize("name", list(PRESETS))
def test_alpha_constraints_hold(name):
    s = synthesize(scene(4), name, seed=0)
    assert (s.alphas >= 0).all()
    total = s.alphas.sum(axis=0)
    assert (np.minimum(total, 1 - s.params.fog) + s.params.fog <= 1 + 1e-6).all()
    assert s.params.fog + s.params.opacity <= 1


def test_no_rain_and_no_fog_changes_nothing():
    img = scene(5)
    s = synthesize(img, RainParams(density=0, fog=0), seed=0)
    assert np.array_equal(s.rainy, img)


def test_fog_pulls_towards_the_atmospheric_light():
    img = np.full((64, 64, 3), 40, np.uint8)
    s = synthesize(img, RainParams(density=0, fog=0.5, atmospheric_light=0.8), seed=0)
    assert int(s.rainy[0, 0, 0]) == round((0.5 * 40 / 255 + 0.5 * 0.8) * 255)


@pytest.mark.parametrize("angle", [-35.0, -10.0, 0.0, 20.0, 45.0])
def test_spectrum_finds_the_streak_orientation(angle):
    p = replace(PRESETS["moderate"], angle_deg=angle, angle_spread_deg=2.0)
    s = synthesize(np.full((360, 640, 3), 110, np.uint8), p, seed=11)
    assert abs(dominant_angle_deg(s.rain) - angle) < 4.0


def test_spectral_energy_grows_with_density():
    img = np.full((240, 320, 3), 110, np.uint8)
    energy = [
        directional_energy(synthesize(img, replace(PRESETS["moderate"], density=d), seed=2).rain)[
            1
        ].sum()
        for d in (2000, 8000, 20000)
    ]
    assert energy[0] < energy[1] < energy[2]


def test_rain_is_anisotropic_and_a_road_scene_is_less_so():
    s = synthesize(scene(6, 360, 640), "heavy", seed=0)
    assert anisotropy(s.rain) > 3 * anisotropy(np.random.default_rng(0).random((360, 640)))


def test_near_drops_make_longer_streaks_than_far_ones():
    assert terminal_velocity_m_s(np.array([0.5]))[0] < terminal_velocity_m_s(np.array([3.0]))[0]

    def mean_vertical_run(depth_m):
        p = RainParams(
            density=400,
            layers=1,
            depth_m=depth_m,
            angle_deg=0,
            angle_spread_deg=0,
            focus_m=depth_m[0],
        )
        layer = render_rain_layers((640, 360), p, np.random.default_rng(0))[0][0]
        cols = (layer > 0.02).sum(axis=0)
        return cols[cols > 0].mean()

    assert mean_vertical_run((0.9, 1.1)) > 3 * mean_vertical_run((9.0, 11.0))


@pytest.mark.parametrize(
    ("field", "value", "match"),
    [
        ("density", -1.0, "density"),
        ("fog", 1.2, "fog"),
        ("opacity", 0.9, "exceeds 1"),  # with fog 0.12 of 'heavy': alphas past 1
        ("depth_m", (5.0, 1.0), "near < far"),
        ("angle_deg", 90.0, "angle"),
    ],
)
def test_out_of_range_parameters_are_refused(field, value, match):
    with pytest.raises(ClearlaneError, match=match):
        preset("heavy", **{field: value})


def test_unknown_preset_lists_the_known_ones():
    with pytest.raises(ClearlaneError, match="light, moderate, heavy, storm"):
        preset("drizzle")


def test_video_rain_changes_every_frame_under_a_steady_wind():
    img = scene(7)
    rain = RainVideo("moderate", seed=3)
    frames = [rain(img) for _ in range(30)]
    assert not np.array_equal(frames[0].rainy, frames[1].rainy)
    angles = np.array([f.params.angle_deg for f in frames])
    assert np.abs(np.diff(angles)).max() < 1.5
    assert abs(angles.mean() - PRESETS["moderate"].angle_deg) < 3
    again = RainVideo("moderate", seed=3)
    assert np.array_equal(again(img).rainy, frames[0].rainy)


def test_wrong_image_type_is_refused():
    with pytest.raises(ClearlaneError, match="uint8"):
        synthesize(np.zeros((10, 10), np.uint8))


def test_unknown_parameter_name_is_a_clear_error():
    with pytest.raises(ClearlaneError, match="rain parameters"):
        preset("heavy", wind_kmh=30)


@pytest.mark.parametrize(
    ("shape", "n_bins", "band"), [((180, 320), 36, (0.1, 0.45)), ((37, 53), 180, (0.04, 0.35))]
)
def test_directional_energy_bins_the_power_spectrum_like_numpy(shape, n_bins, band):
    from clearlane.rain.spectrum import _polar_grid

    a = np.random.default_rng(3).random(shape)
    centres, energy = directional_energy(a, n_bins=n_bins, band=band)
    angles, mask, window = _polar_grid(*shape, *band)
    spec = np.abs(np.fft.fft2((a - a.mean()) * window)) ** 2
    edges = np.linspace(-90.0, 90.0, n_bins + 1)
    expected = np.histogram(angles, bins=edges, weights=spec[mask])[0] / a.size
    np.testing.assert_allclose(energy, expected, rtol=1e-9)
    np.testing.assert_allclose(centres, 0.5 * (edges[:-1] + edges[1:]))
