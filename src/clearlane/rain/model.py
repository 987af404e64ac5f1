"""Synthetic rain (chapter Sect. 2.1, Eq. 1-7): streak layers by depth, blended with fog.

A streak is a Gaussian cross-section of width b swept along a segment of length l at angle
theta (Eq. 1). Both follow from the drop's diameter a and its depth z through a pinhole camera
with exposure T: ``b = f a / z`` (plus defocus blur for drops nearer than the focus), and
``l = f v(a) T / z`` with v(a) the terminal fall speed. A layer sums many streaks (Eq. 2);
rendering draws each layer's streaks as 1-px anti-aliased segments in one call and blurs the
layer with a Gaussian of width b, which is Eq. 1's integral, discretised.

Layers blend as Eq. 7 with per-pixel opacities:
``O = (1 - alpha_0 - sum_i alpha_i(x)) B + alpha_0 C + sum_i alpha_i(x) L_i``, where
``alpha_0`` is the fog (scene transmission loss towards the atmospheric light C) and
``alpha_i(x)`` the opacity of rain layer i, whose streaks have radiance L_i. The constraints
``alpha_i >= 0`` and ``alpha_0 + sum alpha_i <= 1`` hold at every pixel.
"""

from __future__ import annotations

import itertools
from dataclasses import asdict, dataclass, field, replace

import cv2
import numpy as np

from ..errors import ClearlaneError


def terminal_velocity_m_s(diameter_mm: np.ndarray) -> np.ndarray:
    """Fall speed of a raindrop (Atlas et al. 1973 fit to Gunn & Kinzer): 9.65 - 10.3 e^(-0.6 a)."""
    return np.maximum(9.65 - 10.3 * np.exp(-0.6 * np.asarray(diameter_mm, float)), 0.1)


def nonfinite_fields(obj) -> list[str]:
    """Names of a dataclass's number fields (or tuples of numbers) holding NaN or inf."""
    import math
    from dataclasses import fields

    def finite(v) -> bool:
        if isinstance(v, tuple | list):
            return all(finite(x) for x in v)
        return not isinstance(v, float) or math.isfinite(v)

    return [f.name for f in fields(obj) if not finite(getattr(obj, f.name))]


@dataclass(frozen=True)
class RainParams:
    """Physical parameters of synthetic rain.

    Attributes:
        density: streaks per megapixel, all layers together (rain rate's visible effect).
        angle_deg: mean streak angle from vertical, + leaning right (wind).
        angle_spread_deg: standard deviation of the angle between streaks.
        depth_m: (near, far) range of drops in front of the camera.
        drop_mm: (min, max) drop diameter; drops are drawn from a Marshall-Palmer
            exponential distribution truncated to this range.
        exposure_s: shutter time; longer gives longer streaks.
        focal_frac: focal length as a fraction of the image width (1.0 ~ 53 deg field of view).
        focus_m: focus distance; nearer drops are defocused (wider, fainter).
        opacity: peak opacity of the nearest, largest streaks (0..1).
        brightness: streak radiance relative to the atmospheric light (drops refract the
            sky, so they are brighter than the road they cross).
        fog: alpha_0 of Eq. 7, the veil of heavy rain (0 = none).
        atmospheric_light: C of Eq. 7, grey level 0..1.
        layers: number of depth layers.
    """

    density: float = 3000.0
    angle_deg: float = 10.0
    angle_spread_deg: float = 4.0
    depth_m: tuple[float, float] = (0.6, 15.0)
    drop_mm: tuple[float, float] = (0.5, 3.5)
    exposure_s: float = 1 / 40
    focal_frac: float = 1.0
    focus_m: float = 4.0
    opacity: float = 0.45
    brightness: float = 1.0
    fog: float = 0.0
    atmospheric_light: float = 0.85
    layers: int = 3

    def validate(self) -> RainParams:
        """Raise :class:`ClearlaneError` on out-of-range values; return self."""
        bad = nonfinite_fields(self)
        if bad:  # inf passes every comparison below with a one-sided bound
            raise ClearlaneError(f"rain parameters: {', '.join(bad)} must be finite")
        checks = [
            (
                0 <= self.density <= 200_000,
                f"density {self.density}: use 0..200000 streaks per megapixel (storm: 30000)",
            ),
            (-75 <= self.angle_deg <= 75, f"angle_deg {self.angle_deg} must be within +-75"),
            (0 <= self.angle_spread_deg <= 60, "angle_spread_deg must be 0..60"),
            (0 < self.depth_m[0] < self.depth_m[1], f"depth_m {self.depth_m}: need 0 < near < far"),
            (
                0 < self.drop_mm[0] <= self.drop_mm[1] <= 8,
                f"drop_mm {self.drop_mm}: need 0 < min <= max <= 8 mm",
            ),
            (self.exposure_s > 0, "exposure_s must be > 0"),
            (self.focal_frac > 0, "focal_frac must be > 0"),
            (self.focus_m > 0, "focus_m must be > 0"),
            (0 <= self.opacity <= 1, f"opacity {self.opacity} must be within 0..1"),
            (self.brightness >= 0, "brightness must be >= 0"),
            (0 <= self.fog < 1, f"fog (alpha_0) {self.fog} must be within [0, 1)"),
            (0 <= self.atmospheric_light <= 1, "atmospheric_light must be within 0..1"),
            (1 <= self.layers <= 8, "layers must be 1..8"),
            (
                self.fog + self.opacity <= 1,
                f"fog {self.fog} + opacity {self.opacity} exceeds 1: "
                "the alphas of Eq. 7 must sum to at most 1",
            ),
        ]
        for ok, msg in checks:
            if not ok:
                raise ClearlaneError(f"rain parameters: {msg}")
        return self

    def to_dict(self) -> dict:
        return asdict(self)


PRESETS: dict[str, RainParams] = {
    "light": RainParams(density=6000, opacity=0.4, drop_mm=(0.5, 2.0), angle_spread_deg=3),
    "moderate": RainParams(density=12000, opacity=0.5, drop_mm=(0.5, 3.0)),
    "heavy": RainParams(density=20000, opacity=0.6, drop_mm=(0.7, 4.0), fog=0.12),
    "storm": RainParams(
        density=30000, opacity=0.65, drop_mm=(1.0, 5.0), fog=0.25, angle_deg=20, angle_spread_deg=6
    ),
}


def preset(name: str, **overrides) -> RainParams:
    """A named preset, optionally with fields overridden; unknown names list the known ones."""
    if name not in PRESETS:
        raise ClearlaneError(f"unknown rain preset '{name}'; known: {', '.join(PRESETS)}")
    try:
        return replace(PRESETS[name], **overrides).validate()
    except TypeError as e:  # an unknown field name
        raise ClearlaneError(f"rain parameters: {e}") from None


@dataclass(frozen=True)
class RainSample:
    """One synthesised pair.

    Attributes:
        rainy: (H, W, 3) uint8 BGR, O of Eq. 7.
        clean: (H, W, 3) uint8 BGR, the background B.
        rain: (H, W, 3) float32, ``rainy/255 - clean/255``: the layer R of O = B + R (Eq. 6)
            that the deraining network learns (Eq. 8), in units of full scale: ``clean / 255 +
            rain`` is ``rainy / 255`` to float32's rounding (not ``clean + rain``).
        alphas: (n_layers, H, W) float32 per-pixel opacities alpha_i of Eq. 7.
        params: what was used, angle included (a look object, or a list of them for the
            mix, for looks other than the chapter's streaks).
    """

    rainy: np.ndarray
    clean: np.ndarray
    rain: np.ndarray
    alphas: np.ndarray
    params: RainParams
    layer_depths_m: tuple[float, ...] = field(default=())


def _layer_geometry(params: RainParams, width_px: int) -> list[tuple[float, float, float]]:
    """Per layer: representative depth z (m), focal length f (px), share of all streaks."""
    near, far = params.depth_m
    edges = np.geomspace(near, far, params.layers + 1)
    f = params.focal_frac * width_px
    out = []
    # Eq. 5 weights depth by z^2: the volume of a depth slice, hence its drop count, grows so.
    weights = np.array([(b**3 - a**3) for a, b in itertools.pairwise(edges)])
    weights = weights / weights.sum()
    for i in range(params.layers):
        z = float(np.sqrt(edges[i] * edges[i + 1]))
        out.append((z, f, float(weights[i])))
    return out


def _drop_sizes(params: RainParams, n: int, rng: np.random.Generator) -> np.ndarray:
    # Marshall-Palmer: N(D) ~ exp(-Lambda D); Lambda ~ 2 /mm for moderate rain
    lo, hi = params.drop_mm
    u = rng.uniform(np.exp(-2.0 * hi), np.exp(-2.0 * lo), n)
    return -np.log(u) / 2.0


def render_rain_layers(
    size: tuple[int, int],
    params: RainParams,
    rng: np.random.Generator,
) -> tuple[np.ndarray, list[float]]:
    """Opacity maps alpha_i(x) of every layer (Eq. 1-2), each within [0, opacity].

    Returns:
        ((n_layers, H, W) float32, depths in metres).
    """
    w, h = size
    mpx = w * h / 1e6
    n_total = int(round(params.density * mpx))
    layers = np.zeros((params.layers, h, w), np.float32)
    depths = []
    theta0 = np.radians(params.angle_deg)
    margin = int(0.15 * max(w, h))
    for i, (z, f, share) in enumerate(_layer_geometry(params, w)):
        depths.append(z)
        n = rng.poisson(n_total * share)
        if n == 0:
            continue
        a_mm = _drop_sizes(params, n, rng)
        # length along the fall direction during the exposure, width from the drop size
        length = f * terminal_velocity_m_s(a_mm) * params.exposure_s / z
        length = np.clip(length, 1.0, 0.6 * h)
        defocus = 0.5 * f * 0.002 * abs(1 / z - 1 / params.focus_m)  # aperture-like blur, px
        b = float(np.clip(f * np.median(a_mm) * 1e-3 / z + defocus, 0.6, 12.0))
        theta = theta0 + np.radians(params.angle_spread_deg) * rng.standard_normal(n)
        x0 = rng.uniform(-margin, w + margin, n)
        y0 = rng.uniform(-margin, h + margin, n)
        dx, dy = np.sin(theta) * length, np.cos(theta) * length
        # opacity: bigger and nearer drops are more opaque; faint far ones barely show
        strength = np.clip(
            (a_mm / params.drop_mm[1]) ** 0.5 * np.clip(4.0 / z, 0.35, 1.0), 0.1, 1.0
        )
        canvas = np.zeros((h, w), np.float32)
        bins = np.minimum((strength * 4).astype(int), 3)
        for k in range(4):
            sel = bins == k
            if not sel.any():
                continue
            seg = np.stack(
                [
                    np.column_stack([x0[sel], y0[sel]]),
                    np.column_stack([x0[sel] + dx[sel], y0[sel] + dy[sel]]),
                ],
                axis=1,
            )
            tmp = np.zeros((h, w), np.uint8)
            cv2.polylines(
                tmp, list(np.round(seg * 16).astype(np.int32)), False, 255, 1, cv2.LINE_AA, shift=4
            )
            canvas += tmp.astype(np.float32) * ((k + 0.5) / 4 / 255.0)
        # Eq. 1: the segment convolved with the Gaussian cross-section; scaling by the
        # kernel's 1-D mass keeps a streak's peak independent of its width b.
        blurred = cv2.GaussianBlur(canvas, (0, 0), b)
        blurred *= np.sqrt(2 * np.pi) * b
        layers[i] = np.clip(blurred, 0.0, 1.0) * params.opacity
    return layers, depths


def compose(background: np.ndarray, alphas: np.ndarray, params: RainParams) -> np.ndarray:
    """Eq. 7 in float: ``(1 - a0 - sum a_i) B + a0 C + sum a_i L_i``, all in 0..1.

    Args:
        background: (H, W, 3) float in 0..1.
        alphas: (n, H, W) per-pixel layer opacities.

    Where ``sum a_i`` would exceed ``1 - a0`` it is capped there, so the weights stay a
    convex combination at every pixel (streaks crossing saturate, as in a photograph).
    """
    a0 = np.float32(params.fog)
    c = np.float32(params.atmospheric_light)
    total = alphas.sum(axis=0, dtype=np.float32)
    room = np.float32(1.0) - a0
    if float(total.max(initial=0.0)) > room:
        np.minimum(total, room, out=total)
    radiance = np.float32(min(max(params.brightness * params.atmospheric_light, 0.0), 1.0))
    weight = room - total  # (1 - a0 - sum a_i), >= 0 everywhere
    veil = total * radiance + a0 * c
    return background * weight[..., None] + veil[..., None]


def synthesize(
    clean: np.ndarray,
    params=None,
    *,
    look: str = "streaks",
    seed: int | None = 0,
    rng: np.random.Generator | None = None,
) -> RainSample:
    """Add rain to a clean BGR image.

    Args:
        clean: (H, W, 3) uint8 BGR background B.
        params: for the chapter's streaks a :class:`RainParams` or a preset name
            (``moderate`` when omitted); for another look its preset name or an instance
            of its class (:mod:`clearlane.rain.looks`), which also works with ``look``
            left at its default.
        look: ``streaks`` (Eq. 1-7), one of :data:`clearlane.rain.looks.LOOKS`, or ``mix``
            (a random draw of :class:`~clearlane.rain.looks.LookMix`; ``params`` unused).
        seed: makes the output exactly reproducible (ignored when ``rng`` is given).

    Looks other than the chapter's streaks return ``alphas`` of shape (0, H, W) and their
    look object(s) as ``params``; a scene look (wet road, motion blur, low light) changes
    ``clean`` too, since the derainer must keep it.

    Example:
        >>> img = np.full((72, 128, 3), 100, np.uint8)
        >>> s = synthesize(img, "heavy", seed=1)
        >>> bool((s.rainy.astype(int) - s.clean).any())
        True
    """
    from ..io.sources import check_bgr8
    from . import looks as lk

    img = check_bgr8(clean, source="synthesize")
    if (
        rng is None
        and seed is not None
        and (isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0)
    ):
        raise ClearlaneError(f"seed {seed!r}: use a whole number >= 0, or None")
    g = rng if rng is not None else np.random.default_rng(seed)
    if look == "mix" or (look != "streaks") or not isinstance(params, RainParams | str | None):
        if look == "mix":
            chosen = lk.LookMix().draw(g)
        elif isinstance(params, str | None):
            chosen = [lk.look_preset(look, params or "moderate")]
        else:
            chosen = [params.validate()]
        f = img.astype(np.float32) * np.float32(1 / 255)
        rainy_f, clean_f = lk.apply_looks(f, chosen, g)
        rainy, target = (
            cv2.convertScaleAbs(rainy_f, alpha=255.0),
            cv2.convertScaleAbs(clean_f, alpha=255.0),
        )
        rain = rainy.astype(np.float32) * np.float32(1 / 255) - target * np.float32(1 / 255)
        empty = np.zeros((0, *img.shape[:2]), np.float32)
        return RainSample(rainy, target, rain, empty, chosen if look == "mix" else chosen[0])
    p = preset(params or "moderate") if isinstance(params, str | None) else params.validate()
    h, w = img.shape[:2]
    alphas, depths = render_rain_layers((w, h), p, g)
    b = img.astype(np.float32) * np.float32(1 / 255)
    o = compose(b, alphas, p)
    rainy = cv2.convertScaleAbs(o, alpha=255.0)  # saturating round to uint8
    rain = rainy.astype(np.float32) * np.float32(1 / 255) - b
    return RainSample(rainy, img, rain, alphas, p, tuple(depths))


class RainVideo:
    """Rain for a video: fresh streaks every frame under a steady wind and intensity.

    The wind angle wanders slowly (a random walk of ``angle_drift_deg`` per frame, pulled
    back to the preset's mean) so consecutive frames look like one shower.

    Args:
        params: preset name or parameters.
        seed: reproducible sequence.
    """

    def __init__(
        self, params: RainParams | str = "moderate", *, seed: int = 0, angle_drift_deg: float = 0.3
    ) -> None:
        self.params = preset(params) if isinstance(params, str) else params.validate()
        self._rng = np.random.default_rng(seed)
        self._angle = self.params.angle_deg
        self._drift = angle_drift_deg

    def __call__(self, clean: np.ndarray) -> RainSample:
        mean = self.params.angle_deg
        self._angle += self._drift * self._rng.standard_normal() - 0.05 * (self._angle - mean)
        p = replace(self.params, angle_deg=float(np.clip(self._angle, -75, 75)))
        return synthesize(clean, p, rng=self._rng)
