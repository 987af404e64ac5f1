from __future__ import annotations

import numpy as np
import pytest

from clearlane.derain.veil import (
    MAX_VEIL,
    VEIL_CEILING,
    _dark_channel,
    remove_veil,
    veil_after_rain,
    veil_share,
)
from clearlane.errors import ClearlaneError
from clearlane.metrics.image import psnr
from synthetic import veiled
from synthetic import veiled_scene as scene


@pytest.mark.parametrize("a", [0.3, 0.5])
def test_a_veil_is_taken_out_down_to_the_ceiling(a):
    clean = scene()
    fogged = veiled(clean, a)
    out, share = remove_veil(fogged)
    # what is left is the veil a dry frame could show: the dark channel's lift at the
    # ceiling, no lower
    lift = float(np.percentile(_dark_channel(out), 10))
    assert lift == pytest.approx(VEIL_CEILING, abs=0.01)
    assert 0 < share < a
    assert psnr(out, clean) > psnr(fogged, clean) + 3.0
    # the same as the veil model's inverse with the share found (Eq. 7 solved for B)
    _, light = veil_share(fogged)
    np.testing.assert_allclose(
        out, np.clip((fogged - light * share) / (1 - share), 0, 1), atol=1e-5
    )


def test_a_frame_without_a_veil_comes_back_as_it_is():
    clean = scene(1)
    assert veil_share(clean)[0] == 0.0
    out, share = remove_veil(clean)
    assert out is clean and share == 0.0
    # a dark frame's brightest patch is no atmospheric light
    dim = veiled(clean * 0.3, 0.5, light=0.35)
    assert remove_veil(dim)[1] == 0.0


def test_every_pixel_format_keeps_its_type_and_alpha():
    base = veiled(scene(2), 0.4)
    as8 = np.round(base * 255).astype(np.uint8)
    as16 = np.round(base * 65535).astype(np.uint16)
    alpha = np.full(base.shape[:2] + (1,), 77, np.uint8)
    for img in (base, as8, as16, np.concatenate([as8, alpha], axis=2)):
        out, share = remove_veil(img)
        assert out.shape == img.shape and out.dtype == img.dtype and share > 0
    out, _ = remove_veil(np.concatenate([as8, alpha], axis=2))
    assert (out[..., 3] == 77).all()
    # 8 and 16 bits agree with the float result to their rounding
    f, _ = remove_veil(base)
    np.testing.assert_allclose(remove_veil(as8)[0] / 255.0, f, atol=2 / 255)
    grey = as8[..., 0]
    assert remove_veil(grey)[0] is grey
    with pytest.raises(ClearlaneError, match="remove_veil"):
        remove_veil(np.zeros((4, 4, 2), np.uint8))


def test_the_veil_is_taken_only_after_rain_and_never_stretched_far():
    fogged = np.round(veiled(scene(3), 0.4) * 255).astype(np.uint8)
    # the network took nothing out: fog, or a bright dry scene, stays as it is
    assert veil_after_rain(fogged, fogged)[1] == 0.0
    rng = np.random.default_rng(0)
    rainy = np.clip(fogged + rng.integers(0, 12, fogged.shape), 0, 255).astype(np.uint8)
    out, share = veil_after_rain(rainy, fogged)
    assert share > 0 and out.min() < fogged.min()
    # a white page (all of it near the light) is stretched at most 1 / (1 - MAX_VEIL)
    page = np.clip(rng.normal(235, 3, (120, 160, 3)), 0, 255).astype(np.uint8)
    page[:30] = 250
    flat, share = remove_veil(page)
    assert share == MAX_VEIL
    spread = float(flat[30:].astype(np.float32).std() / page[30:].astype(np.float32).std())
    assert spread <= 1 / (1 - MAX_VEIL) + 0.05
    # float 0..255 is refused, not clipped to white; a 1x1 image and (H, W, 1) pass
    with pytest.raises(ClearlaneError, match="divide by 255"):
        remove_veil(fogged.astype(np.float32))
    for tiny in (fogged[:1, :1], fogged[..., :1]):
        assert remove_veil(tiny)[0] is tiny
