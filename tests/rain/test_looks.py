from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

import clearlane as cl
from clearlane.errors import ClearlaneError
from clearlane.metrics.image import psnr
from clearlane.rain.dataset import RainPairs
from clearlane.rain.looks import (
    ALL_LOOKS,
    LOOKS,
    SCENE_LOOKS,
    LookMix,
    TextureRain,
    Veil,
    _line_kernel,
    apply_looks,
    look_preset,
    motion_blur,
)
from clearlane.rain.spectrum import dominant_angle_deg


def scene(seed=0, h=180, w=320) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = rng.integers(40, 200, (h // 8, w // 8, 3), dtype=np.uint8)
    return cv2.resize(base, (w, h), interpolation=cv2.INTER_CUBIC)


def as_float(img):
    return img.astype(np.float32) / 255


@pytest.mark.parametrize("name", list(LOOKS))
def test_every_look_is_seeded_bounded_and_keeps_shape(name):
    img = as_float(scene(1))
    look = look_preset(name, "heavy")
    a = apply_looks(img, [look], np.random.default_rng(3))
    b = apply_looks(img, [look], np.random.default_rng(3))
    for x, y in zip(a, b):
        assert np.array_equal(x, y)
        assert x.shape == img.shape and x.dtype == np.float32
        assert 0 <= x.min() and x.max() <= 1
    rainy, clean = a
    if name in SCENE_LOOKS:
        assert not np.allclose(clean, img, atol=1e-3)  # the scene itself changed
    else:
        assert np.array_equal(clean, img)  # removable: the target is the input
        assert not np.array_equal(rainy, img)


@pytest.mark.parametrize("name", [n for n in LOOKS if n not in ("motion_blur", "wet_road")])
def test_seeds_differ(name):
    img = as_float(scene(2))
    look = look_preset(name, "heavy")
    a = apply_looks(img, [look], np.random.default_rng(1))[0]
    b = apply_looks(img, [look], np.random.default_rng(2))[0]
    assert not np.array_equal(a, b)


def test_texture_screen_blend_never_darkens_and_presets_order_by_strength():
    img = as_float(scene(3, 240, 320))
    scores = []
    for p in ("light", "moderate", "heavy", "downpour"):
        rainy, clean = apply_looks(img, [look_preset("texture", p)], np.random.default_rng(0))
        assert (rainy >= clean - 1e-6).all()  # 1 - (1-B)(1-R) >= B for R in 0..1
        scores.append(psnr(rainy * 255, clean * 255))
    assert scores[0] > scores[1] > scores[2] > scores[3]


def test_downpours_lift_the_frame_beyond_the_random_range_and_only_where_asked():
    img = as_float(scene(4, 240, 320))

    def lift(look, seed):
        rainy, clean = apply_looks(img, [look], np.random.default_rng(seed))
        return 255 * float((rainy - clean).mean())

    rng = np.random.default_rng(0)
    usual = [lift(TextureRain.random(rng), k) for k in range(40)]
    heavy = [lift(TextureRain.random(rng, downpour=True), k) for k in range(40)]
    # the usual draws are mostly light; a downpour's median lift is several times theirs
    assert np.median(heavy) > 20 and np.median(heavy) > 4 * np.median(usual)
    assert np.percentile(heavy, 10) > np.median(usual)
    looks = ("texture",)
    never = [LookMix.of(looks).draw(np.random.default_rng(k))[0] for k in range(30)]
    zero = [LookMix.of(looks, downpour=0.0).draw(np.random.default_rng(k))[0] for k in range(30)]
    always = [LookMix.of(looks, downpour=1.0).draw(np.random.default_rng(k))[0] for k in range(30)]
    assert never == zero  # no extra draw: runs without downpours keep their rain
    assert all(lk.layers >= 3 and lk.length_frac[1] >= 0.1 for lk in always)
    assert sum(lk.layers >= 3 and lk.length_frac[1] >= 0.1 for lk in never) < 15
    with pytest.raises(ClearlaneError, match=r"downpour share 1\.5 must be 0\.\.1"):
        LookMix.of(looks, downpour=1.5)


@pytest.mark.parametrize("angle", [-25.0, 0.0, 20.0])
def test_texture_streaks_follow_their_angle(angle):
    look = TextureRain(
        layers=1,
        angle_deg=angle,
        angle_spread_deg=0.0,
        coverage=(0.05, 0.05),
        length_frac=(0.15, 0.15),
        width_frac=(0.004, 0.004),
    )
    layer = look.layer((256, 256), np.random.default_rng(0), 256)
    assert abs(dominant_angle_deg(np.repeat(layer[..., None], 3, 2)) - angle) < 5.0


def test_lone_streak_peaks_at_its_seed_brightness():
    look = TextureRain(
        layers=1,
        coverage=(3e-3, 3e-3),
        intensity=(0.6, 0.6),
        gamma=1.0,
        angle_spread_deg=0.0,
        length_frac=(0.1, 0.1),
        width_frac=(0.01, 0.01),
    )
    # a few isolated streaks on a big canvas: each peaks at the seed's 0.6, none saturates
    layer = look.layer((400, 400), np.random.default_rng(5), 400)
    assert 0.5 < layer.max() <= 0.61


def test_veil_is_strongest_at_the_horizon_and_a_convex_blend():
    v = Veil(strength=0.4, light=0.9, horizon_frac=0.3, near=0.25, patchiness=0.0)
    img = as_float(scene(4, 200, 300))
    a = v.alpha((200, 300), np.random.default_rng(0), (0, 0, 300, 200))
    assert np.allclose(a[:60], 0.4)  # sky and horizon: full veil
    assert np.all(np.diff(a[60:, 0]) <= 1e-7) and a[-1, 0] == pytest.approx(0.4 * 0.25, abs=0.01)
    rainy, _ = v.apply(img, np.random.default_rng(0))
    lo, hi = np.minimum(img, 0.9), np.maximum(img, 0.9)
    assert (rainy >= lo - 1e-6).all() and (rainy <= hi + 1e-6).all()


def test_a_crop_with_its_frame_matches_the_whole_frame():
    """The frame context makes a training crop see the rain the whole frame would have."""
    v = Veil(patchiness=0.0)
    img = as_float(scene(5, 240, 320))
    full, _ = v.apply(img, np.random.default_rng(0))
    crop, _ = v.apply(img[100:196, 50:146], np.random.default_rng(0), frame=(50, 100, 320, 240))
    assert np.allclose(crop, full[100:196, 50:146], atol=1e-6)


def test_drops_leave_the_scene_outside_them_alone():
    img = as_float(scene(6))
    none = replace(look_preset("drops", "light"), count=(0, 0))
    assert np.array_equal(apply_looks(img, [none], np.random.default_rng(0))[0], img)
    rainy, _ = apply_looks(img, [look_preset("drops", "moderate")], np.random.default_rng(0))
    changed = np.abs(rainy - img).max(axis=2) > 1e-6
    assert 0 < changed.mean() < 0.5


def test_motion_blur_kernel_sums_to_one_and_keeps_flat_images():
    k = _line_kernel(17.3, 30.0)
    assert k.sum() == pytest.approx(1.0, abs=1e-6)
    flat = np.full((50, 60, 3), 0.4, np.float32)
    assert np.allclose(motion_blur(flat, length_px=12, angle_deg=45), 0.4, atol=1e-6)


def test_low_light_darkens_the_target_and_adds_noise_to_the_rainy_image_only():
    img = as_float(scene(7))
    look = look_preset("low_light", "heavy")
    rainy, clean = apply_looks(img, [look], np.random.default_rng(0))
    assert clean.mean() < 0.5 * img.mean()
    assert np.std(rainy - clean) > 0.005


@pytest.mark.parametrize(
    ("name", "field", "value", "message"),
    [
        ("texture", "layers", 0, "layers 0 must be 1..8"),
        ("texture", "coverage", (0.5, 0.1), "coverage"),
        ("texture", "intensity", (0.1, 1.5), "intensity"),
        ("veil", "strength", 0.95, "strength 0.95"),
        ("veil", "strength", float("nan"), "finite"),
        ("drops", "radius_frac", (0.1, 0.5), "radius_frac"),
        ("spray", "opacity", (0.1, 1.2), "opacity"),
        ("low_light", "gain", 0.0, "gain"),
        ("motion_blur", "length_frac", 0.5, "length_frac"),
        ("wet_road", "darken", 0.9, "darken"),
    ],
)
def test_out_of_range_parameters_are_refused_with_the_look_named(name, field, value, message):
    with pytest.raises(ClearlaneError, match=message) as e:
        look_preset(name, "moderate", **{field: value})
    assert name in str(e.value)


def test_unknown_looks_presets_fields_and_types_list_what_is_known():
    with pytest.raises(ClearlaneError, match="known: streaks, texture"):
        look_preset("hail")
    with pytest.raises(ClearlaneError, match="known: light, moderate, heavy"):
        look_preset("veil", "storm")
    with pytest.raises(ClearlaneError, match="no field 'depth'"):
        look_preset("veil", depth=3)
    with pytest.raises(ClearlaneError, match="must be a number"):
        look_preset("veil", strength="a")
    with pytest.raises(ClearlaneError, match="unknown rain look"):
        LookMix(exclude=("hail",))


def test_the_mix_always_rains_and_never_draws_an_excluded_look():
    mix = LookMix(exclude=("texture",))
    seen = set()
    for k in range(300):
        looks = mix.draw(np.random.default_rng(k))
        names = {cl.rain.looks.look_to_dict(lk)["look"] for lk in looks}
        assert "texture" not in names
        assert "streaks" in names  # the only primary rain left
        seen |= names
    assert seen == set(ALL_LOOKS) - {"texture"}


def test_synthesize_takes_every_look_and_the_mix():
    img = scene(8)
    for name in (*LOOKS, "mix"):
        s = cl.synthesize(img, look=name, seed=2)
        assert s.rainy.shape == img.shape and s.rainy.dtype == np.uint8
        # the layer the network learns is exact: clean + rain == rainy
        assert np.allclose(s.clean / 255 + s.rain, s.rainy / 255, atol=1e-6)
    s = cl.synthesize(img, TextureRain(layers=2), seed=0)
    assert isinstance(s.params, TextureRain)


def test_rain_pairs_from_the_mix_are_exact_and_reproducible():
    frames = [scene(k, 200, 300) for k in range(3)]
    ds = RainPairs(frames, patch_px=64, length=20, looks=LookMix(), scale_min=0.5, seed=4)
    a, b = ds[7], ds[7]
    assert np.array_equal(a["rainy"], b["rainy"])
    for item in (ds[i] for i in range(20)):
        assert item["rainy"].shape == (64, 64, 3)
        assert np.allclose(item["clean"] + item["rain"], item["rainy"], atol=1e-6)


def test_wiper_streaks_of_a_crop_lie_where_the_whole_frame_has_them():
    wipe = replace(look_preset("drops", "light"), count=(0, 0), wiper=1.0)
    img = as_float(scene(7, 240, 320))
    full, _ = wipe.apply(img, np.random.default_rng(3))
    crop, _ = wipe.apply(img[:, 160:], np.random.default_rng(3), frame=(160, 0, 320, 240))
    # away from the crop's left edge (the smear's blur reads across it)
    a = np.abs(full[:, 180:] - img[:, 180:]).max(axis=2) > 0.02
    b = np.abs(crop[:, 20:] - img[:, 180:]).max(axis=2) > 0.02
    assert a.mean() > 0.01
    assert (a & b).sum() / (a | b).sum() > 0.9


def test_apply_looks_refuses_a_0_to_255_image_and_takes_what_a_user_passes():
    # a uint8 frame (or its float copy) came back all but white, without a word
    img = np.full((40, 60, 3), 120, np.uint8)
    heavy = cl.look_preset("texture", "heavy")
    rng = np.random.default_rng(0)
    with pytest.raises(ClearlaneError, match="divide it by 255"):
        cl.apply_looks(img, [heavy], rng)
    with pytest.raises(ClearlaneError, match="median of 120"):
        cl.apply_looks(img.astype(np.float32), [heavy], rng)
    with pytest.raises(ClearlaneError, match="'texture' is not a look; make one with look_preset"):
        cl.apply_looks(img / 255.0, ["texture"], rng)
    # one look alone, and an int seed, as the same list and generator
    one, _ = cl.apply_looks(img / 255.0, heavy, 3)
    listed, _ = cl.apply_looks(img / 255.0, [heavy], np.random.default_rng(3))
    np.testing.assert_array_equal(one, listed)
    # a generator of looks is applied, not used up by the check
    gen, _ = cl.apply_looks(img / 255.0, (lk for lk in [heavy]), np.random.default_rng(3))
    np.testing.assert_array_equal(gen, listed)
    # and the mix's chances as the dict its docstring reads as
    mix = cl.LookMix(probabilities={"texture": 1.0}, exclude="veil")
    assert mix.probabilities == (("texture", 1.0),) and mix.exclude == ("veil",)
