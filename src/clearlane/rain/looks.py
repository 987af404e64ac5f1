"""Rain looks beyond the chapter's streaks, and a random mix of them for training.

The chapter's physical streaks (Eq. 1-7, :mod:`clearlane.rain.model`) are one look. Public
benchmarks (Rain100H, Rain12 and their kin) were drawn differently: sparse noise, motion
blurred along an angle, stretched by a levels curve and screen-blended, several layers of
different angles, lengths and widths. Real footage adds the veil of distant rain, drops and
wiper smears on the windscreen, spray, wet-road sheen, motion blur and low light. A network
that saw only one look learns that look; this module draws them all, seeded.

Every look is a frozen dataclass with ``validate()``, named presets (``LOOKS[name].PRESETS``)
and ``random(rng)`` for the mix sampler. ``apply(clean, rng, frame=...)`` takes a float32
(H, W, 3) BGR image in 0..1 and returns ``(rainy, clean)``: *removable* looks (streaks,
texture, veil, drops, spray, sensor noise) change only the rainy image; *scene* looks (wet
road, motion blur, low light) change the scene itself, so they change the clean target too
and a derainer is not taught to undo them.

``frame`` places a crop in its whole frame, ``(x0, y0, frame_w, frame_h)`` in pixels of the
crop's scale, so lengths (fractions of the frame width) and the veil's depth gradient (rows
of the frame) do not depend on where or how large the training crop is.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import ClassVar

import cv2
import numpy as np

from ..errors import ClearlaneError

Frame = tuple[int, int, int, int]  # x0, y0, frame width, frame height (px)


def _frame(img: np.ndarray, frame: Frame | None) -> Frame:
    return frame if frame is not None else (0, 0, img.shape[1], img.shape[0])


def _check(look: object, checks: list[tuple[bool, str]]) -> None:
    for ok, msg in checks:
        if not ok:
            raise ClearlaneError(f"{type(look).NAME} look: {msg}")


def _range(value: tuple[float, float], lo: float, hi: float, name: str) -> tuple[bool, str]:
    a, b = value
    return (
        lo <= a <= b <= hi and math.isfinite(a) and math.isfinite(b),
        f"{name} {tuple(value)}: need {lo} <= min <= max <= {hi}",
    )


def _finite(look: object) -> tuple[bool, str]:
    from .model import nonfinite_fields

    bad = nonfinite_fields(look)
    return (not bad, f"{', '.join(bad)} must be finite")


def _line_kernel(length_px: float, angle_deg: float) -> np.ndarray:
    """A 1-px anti-aliased segment of ``length_px`` at ``angle_deg`` from vertical, summing
    to 1: the point spread of a motion blur along that direction."""
    n = max(3, int(math.ceil(length_px)) | 1)
    k = np.zeros((n, n), np.float32)
    c = (n - 1) / 2
    t = math.radians(angle_deg)
    dx, dy = math.sin(t) * length_px / 2, math.cos(t) * length_px / 2
    p0 = np.round(np.array([c - dx, c - dy]) * 16).astype(np.int32)
    p1 = np.round(np.array([c + dx, c + dy]) * 16).astype(np.int32)
    cv2.line(k, tuple(p0), tuple(p1), 1.0, 1, cv2.LINE_AA, shift=4)
    s = float(k.sum())
    if s <= 0:
        k[n // 2, n // 2] = 1.0
        s = 1.0
    return k / s


def motion_blur(img: np.ndarray, *, length_px: float, angle_deg: float) -> np.ndarray:
    """Blur along a direction: (H, W[, C]) float32 -> same shape."""
    if length_px < 1.5:
        return img
    return cv2.filter2D(img, -1, _line_kernel(length_px, angle_deg), borderType=cv2.BORDER_REFLECT)


def _smooth_noise(shape: tuple[int, int], cell_px: float, rng: np.random.Generator) -> np.ndarray:
    """Low-frequency noise in about 0..1, features ``cell_px`` wide: (H, W) float32."""
    h, w = shape
    gh, gw = max(2, int(h / cell_px) + 2), max(2, int(w / cell_px) + 2)
    g = rng.random((gh, gw)).astype(np.float32)
    return cv2.resize(g, (w, h), interpolation=cv2.INTER_CUBIC).clip(0, 1)


@dataclass(frozen=True)
class TextureRain:
    """Streak-texture rain, as public benchmarks were drawn: per layer, sparse seeds of
    random brightness, a Gaussian of the streak's width, a motion blur of its length along
    the layer's angle, a levels curve, then a screen blend ``O = 1 - (1 - B)(1 - R)``.

    Attributes:
        layers: streak layers, each with its own angle, length and width.
        coverage: (min, max) share of the frame a layer's streaks cover, before overlap.
        angle_deg: mean angle from vertical (+ leans right); layers spread around it.
        angle_spread_deg: standard deviation of the layers' angles around ``angle_deg``.
        length_frac: (min, max) streak length as a fraction of the frame width.
        width_frac: (min, max) streak width (Gaussian sigma x 2) as a fraction of the width.
        intensity: (min, max) peak brightness a streak adds (0..1), before the screen blend.
        gamma: the levels curve's exponent; above 1 darkens faint streaks more than bright.
        tint: colour of the streaks, BGR in 0..1 (rain is near white).
    """

    NAME: ClassVar[str] = "texture"
    PRESETS: ClassVar[dict[str, TextureRain]]

    layers: int = 3
    coverage: tuple[float, float] = (0.04, 0.10)
    angle_deg: float = 5.0
    angle_spread_deg: float = 12.0
    length_frac: tuple[float, float] = (0.03, 0.10)
    width_frac: tuple[float, float] = (0.002, 0.006)
    intensity: tuple[float, float] = (0.3, 0.8)
    gamma: float = 1.2
    tint: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def validate(self) -> TextureRain:
        _check(
            self,
            [
                _finite(self),
                (1 <= self.layers <= 8, f"layers {self.layers} must be 1..8"),
                _range(self.coverage, 0.0, 1.0, "coverage"),
                (-75 <= self.angle_deg <= 75, f"angle_deg {self.angle_deg} must be within +-75"),
                (0 <= self.angle_spread_deg <= 60, "angle_spread_deg must be 0..60"),
                _range(self.length_frac, 1e-3, 1.0, "length_frac"),
                _range(self.width_frac, 1e-4, 0.05, "width_frac"),
                _range(self.intensity, 0.0, 1.0, "intensity"),
                (0.2 <= self.gamma <= 5, f"gamma {self.gamma} must be 0.2..5"),
                (
                    len(self.tint) == 3 and all(0 <= t <= 1 for t in self.tint),
                    "tint needs three values in 0..1",
                ),
            ],
        )
        return self

    @classmethod
    def random(cls, rng: np.random.Generator, *, downpour: bool = False) -> TextureRain:
        """Random parameters from drizzle to heavy rain; ``downpour`` draws from beyond
        that (see :meth:`random_downpour`)."""
        if downpour:
            return cls.random_downpour(rng)
        heavy = rng.random()  # one knob from drizzle to downpour moves everything together
        cov = 0.01 + 0.14 * heavy
        width = float(np.exp(rng.uniform(np.log(0.0015), np.log(0.008))))
        length = float(np.exp(rng.uniform(np.log(0.02), np.log(0.25))))
        inten = 0.2 + 0.6 * float(rng.random())
        return cls._drawn(
            rng,
            (cov * 0.5, cov),
            width,
            length,
            (inten * 0.5, min(1.0, inten + 0.2)),
            layers=(1, 6),
            angle_deg=35,
            spread_deg=25,
            gamma=(0.8, 2.0),
        )

    @classmethod
    def random_downpour(cls, rng: np.random.Generator) -> TextureRain:
        """A downpour: 3-7 layers of long (10-40 % of the frame's width), wide and bright
        streaks, dense enough that they overlap everywhere and their screen blend lifts
        the whole frame by tens of grey levels. :meth:`random` reaches this only at its
        heavy end (about one draw in twenty lifts a frame by 40 levels), so a network
        trained on it alone leaves much of such rain, and the light it adds, in place."""
        cov = float(rng.uniform(0.1, 0.25))
        width = float(np.exp(rng.uniform(np.log(0.003), np.log(0.009))))
        length = float(np.exp(rng.uniform(np.log(0.1), np.log(0.4))))
        inten = float(rng.uniform(0.5, 0.9))
        return cls._drawn(
            rng,
            (cov * 0.6, cov),
            width,
            length,
            (inten * 0.6, min(1.0, inten + 0.15)),
            layers=(3, 8),
            angle_deg=25,
            spread_deg=10,
            gamma=(0.8, 1.6),
        )

    @classmethod
    def _drawn(
        cls, rng, coverage, width, length, intensity, *, layers, angle_deg, spread_deg, gamma
    ):
        """The rest of a random draw, in the order :meth:`random` has always drawn it (a
        seed gives the rain it gave): layers, angle, spread, levels curve, tint."""
        return cls(
            layers=int(rng.integers(*layers)),
            coverage=coverage,
            angle_deg=float(rng.uniform(-angle_deg, angle_deg)),
            angle_spread_deg=float(rng.uniform(0, spread_deg)),
            length_frac=(length * 0.5, length),
            width_frac=(width * 0.6, width),
            intensity=intensity,
            gamma=float(rng.uniform(*gamma)),
            tint=tuple(float(v) for v in 1 - rng.uniform(0, 0.08, 3)),
        ).validate()

    def layer(self, shape: tuple[int, int], rng: np.random.Generator, frame_w: int) -> np.ndarray:
        """The summed streak texture R before blending: (H, W) float32 in 0..1."""
        h, w = shape
        out = np.zeros((h, w), np.float32)
        for _ in range(self.layers):
            angle = self.angle_deg + self.angle_spread_deg * float(rng.standard_normal())
            length = float(rng.uniform(*self.length_frac)) * frame_w
            sigma = max(0.35, float(rng.uniform(*self.width_frac)) * frame_w / 2)
            cover = float(rng.uniform(*self.coverage))
            n = rng.poisson(cover * h * w / max(length * 2 * sigma, 1.0))
            if n == 0:
                continue
            seeds = np.zeros((h, w), np.float32)
            ys, xs = rng.integers(0, h, n), rng.integers(0, w, n)
            np.add.at(seeds, (ys, xs), rng.uniform(*self.intensity, n).astype(np.float32))
            blurred = cv2.GaussianBlur(seeds, (0, 0), sigma)
            kernel = _line_kernel(length, angle)
            streaks = cv2.filter2D(blurred, -1, kernel, borderType=cv2.BORDER_CONSTANT)
            # a lone seed of brightness a peaks at a: divide by the response to a unit seed
            g = cv2.getGaussianKernel(int(6 * sigma) | 1, sigma)
            spot = np.pad((g @ g.T).astype(np.float32), len(kernel))
            unit = float(cv2.filter2D(spot, -1, kernel, borderType=cv2.BORDER_CONSTANT).max())
            streaks *= np.float32(1 / max(unit, 1e-6))
            np.clip(streaks, 0, 1, out=streaks)
            if self.gamma != 1:
                streaks **= np.float32(self.gamma)
            out = 1 - (1 - out) * (1 - streaks)  # layers screen together too
        return out

    def apply(
        self, clean: np.ndarray, rng: np.random.Generator, *, frame: Frame | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        fw = _frame(clean, frame)[2]
        r = self.layer(clean.shape[:2], rng, fw)[..., None] * np.asarray(self.tint, np.float32)
        return 1 - (1 - clean) * (1 - r), clean


@dataclass(frozen=True)
class Veil:
    """Rain accumulation: the veil of dense distant rain, Eq. 7's light term
    ``O = (1 - a) B + a C`` with ``a`` growing with depth: strongest at the horizon row,
    fading to ``near`` x strength at the bottom of the frame, and patchy.

    Attributes:
        strength: alpha_0 at the horizon (0..0.9).
        light: C, the grey level of the atmospheric light (0..1).
        horizon_frac: the horizon's row as a fraction of the frame height.
        near: the veil at the frame's bottom relative to the horizon's (0..1).
        patchiness: amplitude of low-frequency variation of ``a`` (0..1).
    """

    NAME: ClassVar[str] = "veil"
    PRESETS: ClassVar[dict[str, Veil]]

    strength: float = 0.3
    light: float = 0.8
    horizon_frac: float = 0.45
    near: float = 0.35
    patchiness: float = 0.3

    def validate(self) -> Veil:
        _check(
            self,
            [
                _finite(self),
                (0 <= self.strength <= 0.9, f"strength {self.strength} must be 0..0.9"),
                (0 <= self.light <= 1, f"light {self.light} must be 0..1"),
                (0 <= self.horizon_frac <= 1, "horizon_frac must be 0..1"),
                (0 <= self.near <= 1, "near must be 0..1"),
                (0 <= self.patchiness <= 1, "patchiness must be 0..1"),
            ],
        )
        return self

    @classmethod
    def random(cls, rng: np.random.Generator) -> Veil:
        return cls(
            strength=float(rng.uniform(0.05, 0.5)),
            light=float(rng.uniform(0.55, 0.95)),
            horizon_frac=float(rng.uniform(0.2, 0.6)),
            near=float(rng.uniform(0.1, 0.8)),
            patchiness=float(rng.uniform(0, 0.6)),
        ).validate()

    def alpha(self, shape: tuple[int, int], rng: np.random.Generator, frame: Frame) -> np.ndarray:
        """The veil's opacity map ``a``: (H, W) float32 in 0..strength."""
        h, w = shape
        _, y0, _, fh = frame
        yh = self.horizon_frac * fh
        rows = (y0 + np.arange(h, dtype=np.float32)) - yh
        t = np.clip(rows / max(fh - yh, 1.0), 0, 1)  # 0 at the horizon, 1 at the bottom
        depth = 1 - (1 - self.near) * t  # sky and far road: full veil
        a = np.repeat(depth[:, None], w, axis=1) * np.float32(self.strength)
        if self.patchiness > 0:
            a *= 1 - self.patchiness * _smooth_noise((h, w), max(fh, w) / 4, rng)
        return a.astype(np.float32)

    def apply(
        self, clean: np.ndarray, rng: np.random.Generator, *, frame: Frame | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        a = self.alpha(clean.shape[:2], rng, _frame(clean, frame))[..., None]
        return clean * (1 - a) + a * np.float32(self.light), clean


@dataclass(frozen=True)
class LensDrops:
    """Drops on the windscreen or lens and wiper smears. A drop is a small lens: inside it
    the scene appears flipped, shrunk and defocused, with a darker rim; a wiper leaves
    curved bands where the scene is smeared across.

    Attributes:
        count: (min, max) drops on the frame.
        radius_frac: (min, max) drop radius as a fraction of the frame width.
        blur_px: defocus sigma inside a drop, as a fraction of its radius.
        magnify: how far a drop looks away: 1 flips the scene at its own scale, more shows
            a wider, shrunk view.
        wiper: probability of wiper smears.
    """

    NAME: ClassVar[str] = "drops"
    PRESETS: ClassVar[dict[str, LensDrops]]

    count: tuple[float, float] = (10, 30)
    radius_frac: tuple[float, float] = (0.005, 0.025)
    blur_px: float = 0.25
    magnify: float = 2.0
    wiper: float = 0.0

    def validate(self) -> LensDrops:
        _check(
            self,
            [
                _finite(self),
                _range(self.count, 0, 2000, "count"),
                _range(self.radius_frac, 1e-3, 0.2, "radius_frac"),
                (0 <= self.blur_px <= 2, "blur_px must be 0..2"),
                (0.5 <= self.magnify <= 6, "magnify must be 0.5..6"),
                (0 <= self.wiper <= 1, "wiper must be 0..1"),
            ],
        )
        return self

    @classmethod
    def random(cls, rng: np.random.Generator) -> LensDrops:
        n = float(rng.uniform(2, 60))
        r = float(np.exp(rng.uniform(np.log(0.004), np.log(0.04))))
        return cls(
            count=(n * 0.5, n),
            radius_frac=(r * 0.4, r),
            blur_px=float(rng.uniform(0.1, 0.5)),
            magnify=float(rng.uniform(1.2, 3.5)),
            wiper=float(rng.uniform(0, 0.4)),
        ).validate()

    def apply(
        self, clean: np.ndarray, rng: np.random.Generator, *, frame: Frame | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        x0, y0, fw, fh = _frame(clean, frame)
        h, w = clean.shape[:2]
        out = clean.copy()
        # drops are counted over the whole frame; a crop gets its share
        n = rng.poisson(rng.uniform(*self.count) * (h * w) / max(fw * fh, 1))
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        for _ in range(n):
            r = float(rng.uniform(*self.radius_frac)) * fw
            cx, cy = rng.uniform(-r, w + r), rng.uniform(-r, h + r)
            ar = float(rng.uniform(0.7, 1.3))  # slightly elliptical, running down
            b = int(math.ceil(r * 1.5)) + 2
            xa, xb = max(0, int(cx - b)), min(w, int(cx + b))
            ya, yb = max(0, int(cy - b * ar)), min(h, int(cy + b * ar))
            if xa >= xb or ya >= yb:
                continue
            dx = (xx[ya:yb, xa:xb] - cx) / r
            dy = (yy[ya:yb, xa:xb] - cy) / (r * ar)
            d = np.sqrt(dx * dx + dy * dy)
            inside = np.clip((1.0 - d) / 0.15, 0, 1)  # soft edge
            if not inside.any():
                continue
            # refraction: a flipped, wider view centred a little above the drop
            mx = np.clip(cx - dx * r * self.magnify, 0, w - 1).astype(np.float32)
            my = np.clip(cy - r * 0.5 - dy * r * ar * self.magnify, 0, h - 1).astype(np.float32)
            view = cv2.remap(clean, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
            sigma = self.blur_px * r
            if sigma > 0.5:
                view = cv2.GaussianBlur(view, (0, 0), sigma)
            rim = np.clip(1 - np.abs(d - 0.9) / 0.12, 0, 1) * 0.35  # dark refracting edge
            view = view * (1 - rim[..., None]) + 0.15 * (1 - d.clip(0, 1))[..., None] * 0.3
            m = inside[..., None]
            out[ya:yb, xa:xb] = out[ya:yb, xa:xb] * (1 - m) + view * m
        if self.wiper > 0 and rng.random() < self.wiper:
            mask = np.zeros((h, w), np.float32)
            for _ in range(int(rng.integers(1, 4))):
                # in the whole frame's coordinates; the crop starts at (x0, y0)
                pivot = (rng.uniform(0.2, 0.8) * fw, fh * rng.uniform(1.05, 1.4))
                rad = rng.uniform(0.5, 1.1) * fh
                centre = (int(pivot[0] - x0), int(pivot[1] - y0))
                thick = max(2, int(rng.uniform(0.003, 0.02) * fw))
                cv2.ellipse(mask, centre, (int(rad), int(rad)), 0, 180, 360, 1.0, thick)
            mask = cv2.GaussianBlur(mask, (0, 0), max(1.0, 0.004 * fw))[..., None]
            smear = motion_blur(out, length_px=0.02 * fw, angle_deg=90)
            out = out * (1 - mask) + (smear * 0.9 + 0.08) * mask
        return out, clean


@dataclass(frozen=True)
class Spray:
    """Spray thrown up behind vehicles: soft bright patches low in the frame, with a fine
    streaky texture, alpha-blended towards ``light``.

    Attributes:
        plumes: (min, max) plumes per frame.
        size_frac: (min, max) plume width as a fraction of the frame width.
        opacity: (min, max) peak opacity of a plume.
        light: grey level of the spray.
    """

    NAME: ClassVar[str] = "spray"
    PRESETS: ClassVar[dict[str, Spray]]

    plumes: tuple[float, float] = (1, 3)
    size_frac: tuple[float, float] = (0.08, 0.25)
    opacity: tuple[float, float] = (0.2, 0.5)
    light: float = 0.8

    def validate(self) -> Spray:
        _check(
            self,
            [
                _finite(self),
                _range(self.plumes, 0, 50, "plumes"),
                _range(self.size_frac, 0.005, 1.0, "size_frac"),
                _range(self.opacity, 0.0, 0.95, "opacity"),
                (0 <= self.light <= 1, "light must be 0..1"),
            ],
        )
        return self

    @classmethod
    def random(cls, rng: np.random.Generator) -> Spray:
        o = float(rng.uniform(0.1, 0.6))
        return cls(
            plumes=(1, float(rng.uniform(1, 5))),
            size_frac=(0.05, float(rng.uniform(0.1, 0.35))),
            opacity=(o * 0.5, o),
            light=float(rng.uniform(0.6, 0.95)),
        ).validate()

    def apply(
        self, clean: np.ndarray, rng: np.random.Generator, *, frame: Frame | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        x0, y0, fw, fh = _frame(clean, frame)
        h, w = clean.shape[:2]
        a = np.zeros((h, w), np.float32)
        yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
        for _ in range(int(round(rng.uniform(*self.plumes)))):
            s = float(rng.uniform(*self.size_frac)) * fw
            cx = rng.uniform(0.1, 0.9) * fw - x0
            cy = rng.uniform(0.5, 0.85) * fh - y0  # on the road, behind the cars ahead
            g = np.exp(-(((xx - cx) / s) ** 2) - ((yy - cy) / (0.5 * s)) ** 2)
            a = np.maximum(a, g * float(rng.uniform(*self.opacity)))
        if not a.any():
            return clean.copy(), clean
        texture = motion_blur(
            rng.random((h, w)).astype(np.float32), length_px=0.02 * fw, angle_deg=80
        )
        a *= 0.6 + 0.8 * texture
        a = np.clip(a, 0, 0.95)[..., None]
        return clean * (1 - a) + a * np.float32(self.light), clean


@dataclass(frozen=True)
class WetRoad:
    """A wet road's sheen (a scene look): the road darkens and mirrors bright things above
    it as vertical smears. Changes the clean target too.

    Attributes:
        darken: how much darker the wet road is (0..0.6).
        sheen: strength of the mirrored highlights (0..1).
        horizon_frac: where the road starts, as a fraction of the frame height.
    """

    NAME: ClassVar[str] = "wet_road"
    PRESETS: ClassVar[dict[str, WetRoad]]

    darken: float = 0.2
    sheen: float = 0.5
    horizon_frac: float = 0.5

    def validate(self) -> WetRoad:
        _check(
            self,
            [
                _finite(self),
                (0 <= self.darken <= 0.6, f"darken {self.darken} must be 0..0.6"),
                (0 <= self.sheen <= 1, f"sheen {self.sheen} must be 0..1"),
                (0 <= self.horizon_frac <= 1, "horizon_frac must be 0..1"),
            ],
        )
        return self

    @classmethod
    def random(cls, rng: np.random.Generator) -> WetRoad:
        return cls(
            darken=float(rng.uniform(0.05, 0.35)),
            sheen=float(rng.uniform(0.1, 0.7)),
            horizon_frac=float(rng.uniform(0.35, 0.6)),
        ).validate()

    def apply(
        self, clean: np.ndarray, rng: np.random.Generator, *, frame: Frame | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        _, y0, fw, fh = _frame(clean, frame)
        h = clean.shape[0]
        rows = y0 + np.arange(h, dtype=np.float32)
        road = np.clip((rows - self.horizon_frac * fh) / (0.1 * fh), 0, 1)[:, None, None]
        highlights = np.clip(clean - 0.6, 0, None)
        smear = motion_blur(highlights, length_px=0.08 * fw, angle_deg=0)
        wet = clean * (1 - self.darken) + self.sheen * smear
        out = np.clip(clean * (1 - road) + wet * road, 0, 1).astype(np.float32)
        return out, out


@dataclass(frozen=True)
class MotionBlur:
    """Camera or ego motion blur (a scene look): the scene blurred along one direction.

    Attributes:
        length_frac: blur length as a fraction of the frame width.
        angle_deg: direction from vertical.
    """

    NAME: ClassVar[str] = "motion_blur"
    PRESETS: ClassVar[dict[str, MotionBlur]]

    length_frac: float = 0.01
    angle_deg: float = 90.0

    def validate(self) -> MotionBlur:
        _check(
            self,
            [
                _finite(self),
                (0 <= self.length_frac <= 0.1, f"length_frac {self.length_frac} must be 0..0.1"),
                (-180 <= self.angle_deg <= 180, "angle_deg must be within +-180"),
            ],
        )
        return self

    @classmethod
    def random(cls, rng: np.random.Generator) -> MotionBlur:
        return cls(float(rng.uniform(0.002, 0.015)), float(rng.uniform(-180, 180))).validate()

    def apply(
        self, clean: np.ndarray, rng: np.random.Generator, *, frame: Frame | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        fw = _frame(clean, frame)[2]
        out = motion_blur(clean, length_px=self.length_frac * fw, angle_deg=self.angle_deg)
        return out, out


@dataclass(frozen=True)
class LowLight:
    """Dusk or night (a scene look on the clean target) plus the sensor noise that comes with
    it (removable: only on the rainy image).

    Attributes:
        gain: overall brightness (0.05..1).
        gamma: tone curve exponent (> 1 crushes shadows).
        noise: sensor noise standard deviation at mid grey, 0..1 units.
    """

    NAME: ClassVar[str] = "low_light"
    PRESETS: ClassVar[dict[str, LowLight]]

    gain: float = 0.4
    gamma: float = 1.3
    noise: float = 0.01

    def validate(self) -> LowLight:
        _check(
            self,
            [
                _finite(self),
                (0.05 <= self.gain <= 1, f"gain {self.gain} must be 0.05..1"),
                (0.5 <= self.gamma <= 3, f"gamma {self.gamma} must be 0.5..3"),
                (0 <= self.noise <= 0.1, f"noise {self.noise} must be 0..0.1"),
            ],
        )
        return self

    @classmethod
    def random(cls, rng: np.random.Generator) -> LowLight:
        return cls(
            gain=float(rng.uniform(0.2, 0.8)),
            gamma=float(rng.uniform(1.0, 1.8)),
            noise=float(rng.uniform(0, 0.02)),
        ).validate()

    def apply(
        self, clean: np.ndarray, rng: np.random.Generator, *, frame: Frame | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        dark = (np.float32(self.gain) * np.power(clean, np.float32(self.gamma))).astype(np.float32)
        return dark, dark

    def sensor_noise(self, img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Shot-like noise: its deviation grows with the square root of the signal."""
        if self.noise <= 0:
            return img
        sd = np.float32(self.noise) * np.sqrt(np.clip(img, 0, 1) / 0.5 + 0.05)
        return img + sd * rng.standard_normal(img.shape, dtype=np.float32)


TextureRain.PRESETS = {
    "light": TextureRain(layers=2, coverage=(0.01, 0.03), intensity=(0.2, 0.5)),
    "moderate": TextureRain(),
    "heavy": TextureRain(
        layers=4,
        coverage=(0.08, 0.15),
        intensity=(0.4, 0.9),
        width_frac=(0.004, 0.01),
        length_frac=(0.05, 0.2),
        angle_spread_deg=15,
    ),
    "downpour": TextureRain(
        layers=6,
        coverage=(0.1, 0.2),
        intensity=(0.45, 0.95),
        width_frac=(0.005, 0.012),
        length_frac=(0.15, 0.5),
        angle_spread_deg=10,
    ),
}
Veil.PRESETS = {
    "light": Veil(strength=0.15),
    "moderate": Veil(),
    "heavy": Veil(strength=0.55, near=0.5),
}
LensDrops.PRESETS = {
    "light": LensDrops(count=(5, 12)),
    "moderate": LensDrops(),
    "heavy": LensDrops(count=(40, 80), radius_frac=(0.008, 0.04), wiper=1.0),
}
Spray.PRESETS = {
    "light": Spray(plumes=(1, 1), opacity=(0.1, 0.25)),
    "moderate": Spray(),
    "heavy": Spray(plumes=(2, 5), opacity=(0.4, 0.7), size_frac=(0.15, 0.35)),
}
WetRoad.PRESETS = {
    "light": WetRoad(darken=0.1, sheen=0.25),
    "moderate": WetRoad(),
    "heavy": WetRoad(darken=0.35, sheen=0.8),
}
MotionBlur.PRESETS = {
    "light": MotionBlur(length_frac=0.004),
    "moderate": MotionBlur(),
    "heavy": MotionBlur(length_frac=0.03),
}
LowLight.PRESETS = {
    "light": LowLight(gain=0.7, gamma=1.1, noise=0.005),
    "moderate": LowLight(),
    "heavy": LowLight(gain=0.15, gamma=1.6, noise=0.02),
}

LOOKS: dict[str, type] = {
    c.NAME: c for c in (TextureRain, Veil, LensDrops, Spray, WetRoad, MotionBlur, LowLight)
}
#: Looks that change the scene, so the clean target too (a derainer must keep them).
SCENE_LOOKS = ("wet_road", "motion_blur", "low_light")
#: Every look name the mix knows, the chapter's streaks included.
ALL_LOOKS = ("streaks", *LOOKS)


def look_preset(name: str, preset: str = "moderate", **overrides):
    """A look by name and preset, with fields overridden; unknown names list the known ones.

    ``streaks`` is the chapter's rain (:class:`~clearlane.rain.model.RainParams`).
    """
    from .model import PRESETS as STREAK_PRESETS

    if name != "streaks" and name not in LOOKS:
        raise ClearlaneError(f"unknown rain look '{name}'; known: {', '.join(ALL_LOOKS)}, mix")
    presets = STREAK_PRESETS if name == "streaks" else LOOKS[name].PRESETS
    if preset not in presets:
        raise ClearlaneError(
            f"unknown preset '{preset}' for look '{name}'; known: {', '.join(presets)}"
        )
    base = presets[preset]
    declared = {f.name: str(f.type) for f in fields(base)}
    for key, value in overrides.items():
        if key not in declared:
            raise ClearlaneError(f"{name} look has no field '{key}'; fields: {', '.join(declared)}")
        default = getattr(base, key)
        # the declared type, not the preset's value: a preset may write 6000 for a float
        number = (int,) if declared[key] in ("int", "<class 'int'>") else (int, float)
        if isinstance(default, tuple):
            ok = (
                isinstance(value, tuple | list)
                and len(value) == len(default)
                and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
            )
            what = f"{len(default)} numbers, e.g. {list(default)}"
        else:
            ok = isinstance(value, number) and not isinstance(value, bool)
            what = "a number" if float in number else "a whole number"
        if not ok:
            raise ClearlaneError(f"{name} look: {key} must be {what}, not {value!r}")
    return replace(
        base, **{k: tuple(v) if isinstance(v, list) else v for k, v in overrides.items()}
    ).validate()


def look_to_dict(look) -> dict:
    """A look's name and parameters, for ``rain_params.json`` and training records."""
    from .model import RainParams

    name = "streaks" if isinstance(look, RainParams) else type(look).NAME
    return {"look": name, **asdict(look)}


#: What the derainer trains on by default: rain a streak remover can take away, and the
#: scene looks it must leave alone. The veil, spray and lens drops are left out: with them
#: (one in four draws held a veil) the fast model learned global edits and Rain12 fell
#: below its input (29.98 against 30.14 dB after 1500 steps, where streaks alone give 31.9).
DERAIN_LOOKS = ("streaks", "texture", "wet_road", "motion_blur", "low_light")


@dataclass(frozen=True)
class LookMix:
    """The training mix: each draw is one rain look (the chapter's streaks or textures), and
    independently, with the given probabilities, the other looks with random parameters.

    Attributes:
        probabilities: look name -> chance it is in a draw. ``streaks`` and ``texture`` are
            the primary rain; a draw always has at least one of them unless both are
            excluded or zero.
        exclude: looks never drawn (leave-one-look-out validation trains without one).
        downpour: the share of texture draws that are downpours
            (:meth:`TextureRain.random_downpour`); 0 keeps the draws of earlier runs.
    """

    probabilities: tuple[tuple[str, float], ...] = (
        ("streaks", 0.5),
        ("texture", 0.6),
        ("veil", 0.25),
        ("drops", 0.12),
        ("spray", 0.12),
        ("wet_road", 0.2),
        ("motion_blur", 0.12),
        ("low_light", 0.15),
    )
    exclude: tuple[str, ...] = ()
    downpour: float = 0.0

    @classmethod
    def of(cls, looks, *, exclude=(), downpour: float = 0.0) -> LookMix:
        """The default probabilities, restricted to ``looks``."""
        unknown = [n for n in looks if n not in ALL_LOOKS]
        if unknown:
            raise ClearlaneError(f"unknown rain look '{unknown[0]}'; known: {', '.join(ALL_LOOKS)}")
        return cls(
            probabilities=tuple((n, p) for n, p in cls().probabilities if n in looks),
            exclude=tuple(exclude),
            downpour=downpour,
        )

    def __post_init__(self) -> None:
        known = set(ALL_LOOKS)
        if isinstance(self.probabilities, dict):  # name -> chance, as the docstring reads
            object.__setattr__(self, "probabilities", tuple(self.probabilities.items()))
        if isinstance(self.exclude, str):
            object.__setattr__(self, "exclude", (self.exclude,))
        for name, p in self.probabilities:
            if name not in known:
                raise ClearlaneError(f"unknown rain look '{name}'; known: {', '.join(ALL_LOOKS)}")
            if not 0 <= p <= 1:
                raise ClearlaneError(f"look '{name}': probability {p} must be 0..1")
        for name in self.exclude:
            if name not in known:
                raise ClearlaneError(f"unknown rain look '{name}'; known: {', '.join(ALL_LOOKS)}")
        if not 0 <= self.downpour <= 1:
            raise ClearlaneError(f"downpour share {self.downpour} must be 0..1")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(n for n, p in self.probabilities if p > 0 and n not in self.exclude)

    def draw(self, rng: np.random.Generator, *, streak_jitter=None) -> list:
        """One random combination of looks, in the order they are applied."""
        from .model import PRESETS as STREAK_PRESETS

        prob = {n: p for n, p in self.probabilities if n not in self.exclude}
        chosen = {n for n, p in prob.items() if rng.random() < p}
        primary = [n for n in ("streaks", "texture") if prob.get(n, 0) > 0]
        if primary and not chosen & set(primary):
            chosen.add(primary[int(rng.integers(len(primary)))])
        looks = []
        # scene first (they change what the camera sees), then the rain in front of it
        for name in ("low_light", "wet_road", "motion_blur", "veil", "spray", "texture"):
            if name in chosen:
                # the extra draw only when asked: a mix without downpours keeps its stream
                heavy = name == "texture" and self.downpour > 0 and rng.random() < self.downpour
                looks.append(
                    TextureRain.random(rng, downpour=True) if heavy else LOOKS[name].random(rng)
                )
        if "streaks" in chosen:
            names = list(STREAK_PRESETS)
            base = STREAK_PRESETS[names[int(rng.integers(len(names)))]]
            p = replace(
                base,
                density=base.density * float(rng.uniform(0.6, 1.4)),
                angle_deg=float(np.clip(base.angle_deg + rng.uniform(-25, 25), -60, 60)),
                fog=0.0,  # the veil is its own look here
            )
            looks.append(streak_jitter(p) if streak_jitter else p.validate())
        if "drops" in chosen:  # on the glass: in front of everything
            looks.append(LensDrops.random(rng))
        return looks


def camera_jitter(img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Camera variety on a uint8 BGR frame: exposure, sharpening, noise, JPEG; what a
    rain score must not take for rain."""
    out = img.astype(np.float32) * rng.uniform(0.7, 1.2) + rng.uniform(-20, 20)
    if rng.random() < 0.4:
        blur = cv2.GaussianBlur(out, (0, 0), 1.5)
        out = out + rng.uniform(0.5, 2.0) * (out - blur)
    if rng.random() < 0.4:
        out += rng.normal(0, rng.uniform(1, 5), out.shape).astype(np.float32)
    out = np.clip(out, 0, 255).astype(np.uint8)
    if rng.random() < 0.5:
        q = int(rng.integers(30, 95))
        out = cv2.imdecode(cv2.imencode(".jpg", out, [cv2.IMWRITE_JPEG_QUALITY, q])[1], 1)
    return out


def night_sensor(
    img: np.ndarray,
    rng: np.random.Generator,
    *,
    light: float | None = None,
    noise: float | None = None,
) -> np.ndarray:
    """A uint8 frame as a cheap camera records it at night: ``light`` of the light (drawn
    from 5-40 % when None), and ``noise`` grey levels of sensor noise on top (drawn from
    2-10). Far darker and noisier than the ``low_light`` look's dusk: the score called such
    dry frames rainy (the Udacity clip at 10 % light and 10 levels of noise: 90 % of them)
    and derained every one."""
    light = rng.uniform(0.05, 0.4) if light is None else light
    noise = rng.uniform(2.0, 10.0) if noise is None else noise
    out = img.astype(np.float32) * np.float32(light)
    out += rng.normal(0.0, noise, out.shape).astype(np.float32)
    return np.clip(out, 0, 255).astype(np.uint8)


def apply_looks(
    clean: np.ndarray, looks, rng: np.random.Generator, *, frame: Frame | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Apply looks in order to a float32 (H, W, 3) BGR image in 0..1.

    Args:
        clean: (H, W, 3) float image in 0..1 (a uint8 frame divided by 255).
        looks: look objects (:func:`look_preset`, :class:`LookMix`'s draws) or
            :class:`~clearlane.rain.model.RainParams`, applied in order; one alone is
            taken as a list of one.
        rng: a ``numpy.random.Generator``, or an int seed for one.

    Returns:
        (rainy, clean) float32 in 0..1; ``clean`` carries the scene looks.
    """
    from ..io.sources import check_unit_rgb
    from .model import RainParams, compose, render_rain_layers

    clean = check_unit_rgb(
        clean, source="apply_looks", what="BGR image", hint=" (a uint8 frame: divide it by 255)"
    )
    # one look alone is a list of one; a generator is read once, here, not used up by the
    # check below (it then applied nothing)
    looks = (
        [looks] if isinstance(looks, RainParams) or hasattr(type(looks), "NAME") else list(looks)
    )
    for look in looks:
        if not (isinstance(look, RainParams) or hasattr(type(look), "NAME")):
            raise ClearlaneError(
                f"apply_looks: {look!r} is not a look; make one with look_preset(name) "
                f"(names: {', '.join(LOOKS)})"
            )
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(rng)
    rainy, target = clean.astype(np.float32, copy=True), clean.astype(np.float32, copy=True)
    noise = None
    for look in looks:
        if isinstance(look, RainParams):
            fw = _frame(rainy, frame)[2]
            p = replace(look, focal_frac=look.focal_frac * fw / rainy.shape[1])
            alphas, _ = render_rain_layers((rainy.shape[1], rainy.shape[0]), p, rng)
            rainy = compose(rainy, alphas, p)
        elif type(look).NAME in SCENE_LOOKS:
            # a scene look acts on the scene; rain already drawn stays on top of it
            new_target, _ = look.apply(target, rng, frame=frame)
            rainy = rainy + (new_target - target)
            target = new_target
            if isinstance(look, LowLight):
                noise = look
        else:
            rainy, _ = look.apply(rainy, rng, frame=frame)
    if noise is not None:
        rainy = noise.sensor_noise(rainy, rng)
    return np.clip(rainy, 0, 1).astype(np.float32), np.clip(target, 0, 1).astype(np.float32)
