"""The veil of dense rain (Eq. 7's light term), taken out after the streaks.

Eq. 7 blends the scene with the atmospheric light: O = B (1 - a) + a A, a veil that lifts
every pixel towards A. The networks remove the streaks and leave it: on 78 dry photographs
of ours with the chapter's heavy streaks (whose Eq. 7 term is such a veil) the network
gave 25.10 dB, and 25.67 with the veil taken out after (``benchmarks/veil.py``,
docs/benchmarks.md, session 29). Where the scene has dark pixels (the dark channel
prior, He, Sun and Tang, CVPR 2009: in most outdoor patches some channel is near black),
their lift is the veil's a A. Bright dry scenes lift the dark channel too (overcast, grey,
low contrast), so only the lift above the highest any dry photograph of ours showed is
taken for veil (:data:`VEIL_CEILING`), and ``derain`` takes it only where the network
found rain (:func:`veil_after_rain`).
"""

from __future__ import annotations

import cv2
import numpy as np

from ..errors import ClearlaneError

#: The dark channel's 10th percentile (patches of a 32nd of the width, 0..1) above which
#: a frame holds a veil, and what is left of it after: 78 dry photographs of ours (CamVid,
#: KITTI, Kodak, SUN, Urban100, nuScenes, Udacity) reached 0.129 at most (an overcast
#: nuScenes street).
VEIL_CEILING = 0.15
#: The atmospheric light must be at least this bright (mean of its channels, 0..1): a veil
#: of rain is bright, and a dark frame's brightest patch is no such light.
MIN_LIGHT = 0.5
#: The most of a pixel's value taken as veil: what is left is stretched by at most 1 / (1 -
#: this), 1.67 times (at 0.85 a snow field's grain and a white page's came out 6.7 times
#: as strong, a judge found).
MAX_VEIL = 0.4
#: The veil is taken only after rain: where the network took out at least this many grey
#: levels on average (of 255). 95 % of 78 dry photographs of ours lost 1.65 or less to it
#: (the P1 test images 0.6-0.7, whose bright sky and road lift the dark channel over the
#: ceiling), the chapter's heavy streaks 1.6-5.4 (5th to 95th percentile), texture rain 14
#: and more. Fog without rain is left as it is.
RAIN_LEVELS = 2.0


def _dark_channel(f: np.ndarray) -> np.ndarray:
    """(H, W) minimum over the channels and a square patch of a 32nd of the width."""
    patch = max(3, round(f.shape[1] / 32)) | 1
    return cv2.erode(f.min(axis=2), np.ones((patch, patch), np.uint8))


def veil_share(image: np.ndarray) -> tuple[float, np.ndarray]:
    """The veil a (0..:data:`MAX_VEIL`, one value for the frame) and the atmospheric light
    A ((3,) in 0..1) of an (H, W, 3) float image in 0..1, by the dark channel prior: the
    part of the veil that, taken out, leaves the dark channel's lift at
    :data:`VEIL_CEILING`; 0 where the frame shows none above it."""
    f = np.asarray(image, np.float32)
    d = _dark_channel(f)
    lift = float(np.percentile(d, 10))
    k = max(1, d.size // 1000)  # the light: the colour where the dark channel is highest
    light = f.reshape(-1, 3)[np.argpartition(d.ravel(), -k)[-k:]].mean(axis=0)
    if lift <= VEIL_CEILING or float(light.mean()) < MIN_LIGHT:
        return 0.0, light
    # the share whose removal leaves the dark channel's lift at the ceiling:
    # (lift - a A) / (1 - a) = ceiling
    return min(MAX_VEIL, (lift - VEIL_CEILING) / (float(light.mean()) - VEIL_CEILING)), light


def veil_after_rain(rainy: np.ndarray, derained: np.ndarray) -> tuple[np.ndarray, float]:
    """:func:`remove_veil` on a network's output where it took rain out of the input
    (:data:`RAIN_LEVELS`); else the output as it is, and 0. Both images of one shape and
    dtype, as :class:`~clearlane.derain.infer.Derainer` returns them."""
    a, b = np.asarray(rainy), np.asarray(derained)
    if a.shape != b.shape or a.ndim != 3 or a.shape[2] not in (3, 4) or min(a.shape[:2]) < 2:
        return b, 0.0
    top = _full_scale(a)
    scale = 255.0 / (top if top is not None else float(np.iinfo(a.dtype).max))
    step = max(1, max(a.shape[:2]) // 512)  # a subsample: the mean of a 4K frame is slow
    diff = np.abs(
        a[::step, ::step, :3].astype(np.float32) - b[::step, ::step, :3].astype(np.float32)
    )
    if float(diff.mean()) * scale < RAIN_LEVELS:
        return b, 0.0
    return remove_veil(b)


def _full_scale(a: np.ndarray) -> float | None:
    """The value of full scale: 1 for float, 255 for uint8, a uint16 image's sensor's
    (10, 12 or 16 bits); None for other pixels."""
    if a.dtype.kind == "f":
        return 1.0
    if a.dtype == np.uint8:
        return 255.0
    if a.dtype == np.uint16:
        from ..io.sources import sensor_bits

        return float((1 << sensor_bits(a)) - 1)
    return None


def remove_veil(image: np.ndarray) -> tuple[np.ndarray, float]:
    """Eq. 7's veil taken out: B = (O - a A) / (1 - a), a constant a per frame (the part
    of the veil a frame cannot hide, never more).

    Args:
        image: (H, W, 3) BGR or (H, W, 4) BGRA (alpha untouched), uint8, uint16 or float
            in 0..1; grey (H, W) is returned as it is (no colour, no dark channel).

    Returns:
        (the image without its veil, same shape and dtype; a, 0 where none was taken).
    """
    a = np.asarray(image)
    if a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 1) or (a.ndim == 3 and min(a.shape[:2]) < 2):
        return a, 0.0  # grey has no dark channel; a frame under 2x2 px no patches
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise ClearlaneError(f"remove_veil: an (H, W, 3) or (H, W, 4) image, not {a.shape}")
    top = _full_scale(a)
    if top is None:
        raise ClearlaneError(f"remove_veil: uint8, uint16 or float pixels, not {a.dtype}")
    if a.dtype.kind == "f":
        from ..io.sources import check_unit_float

        check_unit_float(a[..., :3], source="remove_veil")
    f = a[..., :3].astype(np.float32) * np.float32(1.0 / top)
    share, light = veil_share(f)
    if share == 0.0:
        return a, 0.0
    out = (f - light * np.float32(share)) * np.float32(1.0 / (1.0 - share))
    out = np.clip(out, 0.0, 1.0) * np.float32(top)
    if a.dtype.kind != "f":
        out = np.round(out)
    res = a.copy()
    res[..., :3] = out.astype(a.dtype)
    return res, share
