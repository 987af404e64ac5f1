"""Training pairs (rainy, clean, rain layer) drawn on the fly from clean frames.

Item ``i`` depends only on ``(seed, i)``, so an epoch is reproducible, indices can be
shuffled, and data-loader workers need no shared state. No PyTorch here: items are numpy
arrays; the training code wraps this class.
"""

from __future__ import annotations

import io
import itertools
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np

from ..camera.calibration import IMAGE_SUFFIXES
from ..errors import ClearlaneError
from ..io.sources import VideoReader, is_video, read_image, visible_files
from ..io.text import read_text
from .looks import SCENE_LOOKS, LookMix, apply_looks, camera_jitter
from .model import PRESETS, RainParams, synthesize


def load_clean_frames(
    sources: Sequence[str | Path],
    *,
    video_stride: int = 10,
    max_frames: int = 2000,
    max_width: int = 1280,
) -> list[np.ndarray]:
    """Clean BGR frames from image files, folders (recursively) and videos.

    Every ``video_stride``-th video frame is kept (neighbours are near duplicates); frames
    wider than ``max_width`` are downscaled.

    Raises:
        ClearlaneError: a missing source, or nothing found.
    """
    frames: list[np.ndarray] = []

    def add(img: np.ndarray) -> None:
        if img.shape[1] > max_width:
            s = max_width / img.shape[1]
            img = cv2.resize(img, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
        frames.append(img)

    for src in sources:
        p = Path(src)
        if not p.exists():
            raise ClearlaneError(f"{p}: no such file or folder")
        files = visible_files(p) if p.is_dir() else [p]
        for f in files:
            if len(frames) >= max_frames:
                return frames
            if f.suffix.lower() in IMAGE_SUFFIXES:
                add(read_image(f))
            elif is_video(f):
                for fr in itertools.islice(VideoReader(f), 0, None, video_stride):
                    add(fr.image)
                    if len(frames) >= max_frames:
                        return frames
    if not frames:
        raise ClearlaneError(f"no images or videos found in {', '.join(map(str, sources))}")
    return frames


def training_sources(sources: Sequence[str | Path]) -> list[dict]:
    """What a model was trained on, for its metadata: per source folder or file, the image
    count and, where a ``MANIFEST.tsv`` (columns ``file``, ``kind``, ``licence``) sits in
    it, the count per licence; elsewhere the licence is read from a ``LICENSE*`` file's
    first line beside or above the source, if any."""
    import csv
    from collections import Counter

    out = []
    for src in sources:
        p = Path(src)
        entry: dict = {"path": str(p)}
        manifest = p / "MANIFEST.tsv" if p.is_dir() else None
        if manifest is not None and manifest.is_file():
            text = read_text(manifest)  # not the locale's encoding; a BOM too
            rows = list(csv.DictReader(io.StringIO(text, newline=""), delimiter="\t"))
            entry["images"] = len(rows)
            entry["licences"] = dict(Counter(r.get("licence", "unstated") for r in rows))
        else:
            for d in [p if p.is_dir() else p.parent, *p.resolve().parents][:4]:
                lic = sorted(d.glob("LICENSE*")) if d.is_dir() else []
                if lic:
                    first = lic[0].read_text(errors="replace").strip().splitlines()
                    entry["licences"] = {first[0] if first else lic[0].name: None}
                    break
        out.append(entry)
    return out


class RainPairs:
    """Random crops with synthetic rain, reproducible from a seed.

    Args:
        frames: clean (H, W, 3) uint8 BGR frames (see :func:`load_clean_frames`).
        patch_px: square crop size.
        length: items per epoch (``len``).
        presets: rain presets to draw from; each item also jitters density (x0.6-1.4) and
            angle (+-25 deg), so the network sees a continuum, not four points.
        flips: random horizontal flips (rain angle mirrors with them).
        jitter: brightness/contrast jitter amplitude of the clean crop (0.1 = +-10 %).
        fog: keep the presets' veil (alpha_0 of Eq. 7). Off by default: a veil is a global
            property that a crop, and a network with a small receptive field, cannot tell
            from a hazy but clear scene; a fast model trained with it learned to "defog"
            everything (light rain fell from 43 to 26.5 dB PSNR).
        scale_min: each crop is taken from the frame shrunk by a random factor in
            ``[scale_min, 1]`` (and its rain drawn for that smaller camera), so the network
            also sees lane dashes as thin as streaks on a low-resolution camera and learns
            to keep them. 1 disables it.
        looks: draw every item's rain from this mix of looks (:class:`LookMix`) instead
            of the chapter's presets alone; ``presets`` and ``fog`` then do not apply.
        dry: the share of items with no rain at all (the scene looks of the draw stay,
            and with low light its sensor noise, which the network learns to take out):
            otherwise rainy == clean, so the network learns that a dry frame's fine bright
            texture (asphalt grain, far lane dashes) is not rain. Without any, it had never seen a
            frame it should leave alone, and forced on dry TuSimple frames it took the
            road's grain and the thin far dashes out.
        camera_jitter: the share of clean crops passed through
            :func:`~clearlane.rain.looks.camera_jitter` (exposure, sharpening halos, sensor
            noise, JPEG blocks) before the rain: other cameras' processing is not rain.
        soften: the share of finished pairs shrunk by 1.25-2.5x and enlarged back (rainy
            and clean alike): small footage that the pipeline enlarges before deraining
            (``DERAIN_REFERENCE_WIDTH_PX``) arrives soft, streaks included.
        night: the share of finished pairs recorded at night and then brightened as the
            derainer brightens a dark frame: 5-40 % of their light, 2-10 grey levels of
            sensor noise (the same noise in both, so that the rain layer stays the rain),
            rounded as a camera's frame, then multiplied by the gain
            :func:`~clearlane.derain.infer.exposure_gain` gives the whole frame so recorded
            (the pipeline lifts a road box by its frame's gain; :func:`night_gain`).
        seed: the base seed.

    ``dataset[i]`` returns a dict of float32 (patch, patch, 3) arrays in 0..1, BGR:
    ``rainy``, ``clean``, ``rain`` (= rainy - clean exactly) and the ``params`` used.
    """

    def __init__(
        self,
        frames: Sequence[np.ndarray],
        *,
        patch_px: int = 128,
        length: int = 1000,
        presets: Sequence[str] = ("light", "moderate", "heavy", "storm"),
        flips: bool = True,
        jitter: float = 0.1,
        fog: bool = False,
        scale_min: float = 1.0,
        looks: LookMix | None = None,
        dry: float = 0.0,
        camera_jitter: float = 0.0,
        soften: float = 0.0,
        night: float = 0.0,
        seed: int = 0,
    ) -> None:
        if not frames:
            raise ClearlaneError("RainPairs needs at least one clean frame")
        small = [f.shape for f in frames if min(f.shape[:2]) < patch_px]
        if small:
            raise ClearlaneError(f"frame of shape {small[0]} is smaller than patch {patch_px}")
        unknown = [p for p in presets if p not in PRESETS]
        if unknown:
            raise ClearlaneError(f"unknown rain preset '{unknown[0]}'; known: {', '.join(PRESETS)}")
        self.frames = list(frames)
        self.patch_px = patch_px
        self.length = length
        self.presets = tuple(presets)
        self.flips = flips
        self.jitter = jitter
        self.fog = fog
        if not 0.1 <= scale_min <= 1.0:
            raise ClearlaneError(f"scale_min {scale_min}: use a value in 0.1..1")
        self.scale_min = scale_min
        self.looks = looks
        shares = {"dry": dry, "camera_jitter": camera_jitter, "soften": soften, "night": night}
        for name, v in shares.items():
            if not 0.0 <= v <= 1.0:
                raise ClearlaneError(f"{name} {v}: give a share in 0..1")
        self.dry, self.camera_jitter, self.soften = float(dry), float(camera_jitter), float(soften)
        self.night = float(night)
        self.seed = seed

    def __len__(self) -> int:
        return self.length

    def params_for(self, rng: np.random.Generator, frame_width: int) -> RainParams:
        base = PRESETS[self.presets[int(rng.integers(len(self.presets)))]]
        return replace(
            base,
            density=base.density * float(rng.uniform(0.6, 1.4)),
            angle_deg=float(np.clip(base.angle_deg + rng.uniform(-25, 25), -60, 60)),
            # streak lengths follow the full frame's focal length, not the crop's width
            focal_frac=base.focal_frac * frame_width / self.patch_px,
            fog=base.fog if self.fog else 0.0,
        ).validate()

    def __getitem__(self, index: int) -> dict:
        if not 0 <= index < self.length:
            raise IndexError(index)
        rng = np.random.default_rng([self.seed, index])
        frame = self.frames[int(rng.integers(len(self.frames)))]
        h, w = frame.shape[:2]
        p = self.patch_px
        k = 1.0 if self.scale_min >= 1.0 else float(rng.uniform(self.scale_min, 1.0))
        src = min(round(p / k), h, w)  # the crop that shrinks to p
        y, x = int(rng.integers(0, h - src + 1)), int(rng.integers(0, w - src + 1))
        crop = frame[y : y + src, x : x + src]
        if src != p:
            crop = cv2.resize(crop, (p, p), interpolation=cv2.INTER_AREA)
            w, h, x, y = (round(v * p / src) for v in (w, h, x, y))
        if self.flips and rng.random() < 0.5:
            crop = crop[:, ::-1]
        if self.jitter:
            gain = 1 + rng.uniform(-self.jitter, self.jitter)
            bias = 255 * rng.uniform(-self.jitter, self.jitter) / 2
            crop = np.clip(crop.astype(np.float32) * gain + bias, 0, 255).astype(np.uint8)
        crop = np.ascontiguousarray(crop)
        # a share of 0 draws nothing: rainy and clean crops (and validations) stay those of
        # earlier runs
        shares = (self.dry, self.camera_jitter, self.soften)
        dry, cam, soft = (v > 0 and rng.random() < v for v in shares)
        if cam:
            crop = camera_jitter(crop, rng)
        if self.looks is not None:
            looks = self.looks.draw(rng)
            if dry:
                looks = [k for k in looks if getattr(type(k), "NAME", "") in SCENE_LOOKS]
            clean = crop.astype(np.float32) * np.float32(1 / 255)
            rainy, clean = apply_looks(clean, looks, rng, frame=(x, y, w, h))
            params = looks
        elif dry:
            rainy = clean = crop.astype(np.float32) * np.float32(1 / 255)
            params = None
        else:
            params = self.params_for(rng, w)
            s = synthesize(crop, params, rng=rng)
            rainy, clean = s.rainy.astype(np.float32) / 255.0, s.clean.astype(np.float32) / 255.0
        if soft:
            k = float(rng.uniform(1.25, 2.5))
            rainy, clean = (_soften(a, k) for a in (rainy, clean))
        # uint8 like a camera's frame, and so that rain == rainy - clean exactly
        rainy = np.round(rainy * 255).astype(np.float32) / 255
        clean = np.round(clean * 255).astype(np.float32) / 255
        if self.night > 0 and rng.random() < self.night:  # drawn last: earlier pairs stay
            light, levels = float(rng.uniform(0.05, 0.4)), float(rng.uniform(2.0, 10.0))
            gain = night_gain(frame, light=light, noise_levels=levels, rng=rng)
            rainy, clean = at_night_lifted(
                rainy, clean, light=light, noise_levels=levels, gain=gain, rng=rng
            )
        return {"rainy": rainy, "clean": clean, "rain": rainy - clean, "params": params}


def night_gain(
    frame: np.ndarray, *, light: float, noise_levels: float, rng: np.random.Generator
) -> float:
    """The gain :class:`~clearlane.derain.infer.Derainer` gives ``frame`` (uint8) recorded
    at ``light`` of its light with ``noise_levels`` grey levels of Gaussian noise (noise
    included: it raises a dark frame's 90th percentile), read as the derainer reads it,
    every 4th pixel."""
    from ..derain.infer import exposure_gain

    sub = frame[::4, ::4].astype(np.float32) * np.float32(light)
    if noise_levels > 0:
        sub += rng.normal(0.0, noise_levels, sub.shape).astype(np.float32)
    return exposure_gain(np.clip(np.round(sub), 0, 255).astype(np.uint8), stride=1)


def at_night_lifted(
    rainy: np.ndarray,
    clean: np.ndarray,
    *,
    light: float,
    noise_levels: float,
    gain: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """A float pair (0..1, on the 1/255 grid) as a camera records it at ``light`` of its
    light with ``noise_levels`` grey levels of Gaussian noise (the same noise in both),
    then multiplied by ``gain`` (:func:`night_gain` of its frame); both stay on the 1/255
    grid of the lifted frame's levels."""
    sd = noise_levels / 255
    noise = rng.normal(0.0, sd, rainy.shape).astype(np.float32) if sd > 0 else 0.0
    rainy, clean = (np.clip(np.round((a * light + noise) * 255), 0, 255) for a in (rainy, clean))
    g = np.float32(gain)
    return tuple(np.minimum(np.round(a * g), 255).astype(np.float32) / 255 for a in (rainy, clean))


def _soften(image: np.ndarray, factor: float) -> np.ndarray:
    """``image`` shrunk by ``factor`` and enlarged back to its size (area down, bilinear
    up, as the pipeline enlarges small footage)."""
    h, w = image.shape[:2]
    small = (max(1, round(w / factor)), max(1, round(h / factor)))
    down = cv2.resize(image, small, interpolation=cv2.INTER_AREA)
    return cv2.resize(down, (w, h), interpolation=cv2.INTER_LINEAR)
