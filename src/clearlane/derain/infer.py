"""Deraining with an exported RRBC model on onnxruntime. No PyTorch on this path."""

from __future__ import annotations

import copy
import json
import math
import threading
from importlib import resources
from pathlib import Path

import cv2
import numpy as np

from ..errors import ClearlaneError
from ..io.text import read_text

#: The model ``run`` and ``--derain auto`` use unless told otherwise. Chosen on
#: our own frames alone (session 14, ``rain_lanes.py --sets udacity`` at full and 0.4
#: scale): under ``auto`` it kept as many lanes as ``rrbc_fast`` or more in every look and
#: strength but light texture, in 0.48-0.64 of its time (docs/benchmarks.md). Retrained in
#: session 18 (downpours in the mix, the decibel loss; 35500 steps), chosen on our validation
#: and our lanes in rain again.
DEFAULT_MODEL = "rrbc_fast_s2"
#: The model ``clearlane derain`` uses unless told otherwise. ``rrbc_wide_s2`` (48 channels)
#: was it from session 16, first on our validation by 0.15-0.18 dB. Since session 21 it is
#: ``rrbc_fast_s2`` again: retrained, it leads on the only frames neither model trained on
#: (29.84 against 29.77 dB at 96 px and 29.20 against 29.15 at 128, both with the flip
#: average; 43.98 against 42.86 on dry crops; docs/benchmarks.md), at about a third of the
#: time. ``--model rrbc_wide_s2`` still runs the wide one.
QUALITY_MODEL = "rrbc_fast_s2"
#: The lane pipeline's heavy-rain pass: the half-size rain layer's mean, grey levels,
#: above which it is taken out before the full-size pass (:meth:`Derainer.derain_float`).
#: Set on our own looks (session 11): light rain and the chapter's streaks stay under 4,
#: moderate and heavy texture rain are over 18; kept for lanes on our Udacity frames in
#: heavy texture rain (session 14: 0.786 -> 0.853 ego accuracy under ``auto``).
HEAVY_RAIN_LEVELS = 10.0
#: ``clearlane derain``'s gate for the same pass, chosen for PSNR on our validation (the
#: look mix over the trainer's held-out frames, 150 crops of 304 px, ``rrbc_fast_s2``
#: with the flip average; session 16): one pass 28.09 dB, the gate at 10 27.77 (it opens
#: on a third of the crops, most of them worse for it), 20 28.01, 25-30 28.09 (it opens
#: on 3-5 %), 40 28.07. So the pass is kept for the heaviest rain only.
DERAIN_HEAVY_RAIN_LEVELS = 30.0
#: A frame whose 90th percentile of grey is under this (0..1 of full scale) is brightened
#: to it for the network, and the rain layer found there is scaled back
#: (:func:`exposure_gain`). The networks trained on daylight: of our 959 training
#: backgrounds, 10 have their 90th percentile under 0.5 (the darkest 0.25, median 0.93).
DARK_LEVEL = 0.5
#: The most a dark frame is brightened: past it, sensor noise is all the network would see.
MAX_DARK_GAIN = 12.0


def exposure_gain(
    image: np.ndarray,
    *,
    dark_level: float = DARK_LEVEL,
    max_gain: float = MAX_DARK_GAIN,
    stride: int = 4,
    full_scale: float | None = None,
) -> float:
    """How much brighter a frame is shown to the derainer: 1 for any frame exposed as
    our training backgrounds are, ``dark_level / p90`` (at most ``max_gain``) for a frame
    darker than that, where p90 is the 90th percentile of its grey (the mean of its colour
    channels, every ``stride``-th pixel of each row and column) in units of full scale:
    :func:`clearlane.lanes.binarize.exposure_gain` asked of the whole frame's grey.

    Night footage is why: its rain and paint are a tenth of their daylight contrast, and
    a network trained on daylight leaves such rain in (or takes paint out).

    Args:
        image: (H, W) grey, (H, W, 1 or 2) grey (and alpha) or (H, W, 3 or 4) BGR (and
            alpha); uint8, uint16 or float.
        full_scale: white: by default 255 for uint8 and 1 for float; a uint16 image must
            say it (a 12-bit sensor's 4095 or 65535; see
            :func:`clearlane.io.sources.sensor_bits`). Other than uint8, the pixels read
            are taken to 8 bits first.

    Raises:
        ClearlaneError: a uint16 image without ``full_scale``, or another dtype.
    """
    from ..lanes.binarize import exposure_gain as gain_to_reference

    a = np.asarray(image)
    if a.dtype != np.uint8:
        if a.dtype.kind not in "uf":
            raise ClearlaneError(
                f"exposure_gain reads uint8, uint16 or float images, not {a.dtype}"
            )
        if full_scale is None and a.dtype.kind != "f":
            raise ClearlaneError(f"exposure_gain: give the full scale of a {a.dtype} image")
        scale = 255.0 / (1.0 if full_scale is None else float(full_scale))
        sub = np.nan_to_num(a[::stride, ::stride].astype(np.float32)) * np.float32(scale)
        a, stride = np.clip(np.round(sub), 0, 255).astype(np.uint8), 1
    return gain_to_reference(
        a, reference=255 * dark_level, max_gain=max_gain, stride=stride, channel=None, percentile=90
    )


def bundled_models() -> dict[str, Path]:
    """Shipped ONNX models by name (``rrbc_fast``, ``rrbc_lstm_d7``, ...)."""
    folder = Path(str(resources.files("clearlane") / "data" / "weights"))
    return {p.stem: p for p in sorted(folder.glob("*.onnx"))} if folder.is_dir() else {}


#: words a user may try for the derain switch, and what the option takes instead
_SWITCH_WORDS = {
    **dict.fromkeys(("off", "no", "false", "0", "raw"), "for no deraining use 'none'; "),
    **dict.fromkeys(
        ("on", "yes", "true", "1", "always", "default"),
        "'auto' derains the frames the rain score calls rainy, a model's name every frame; ",
    ),
}


def resolve_model(name_or_path: str | Path) -> Path:
    p = Path(name_or_path)
    if p.suffix == ".onnx":
        if not p.is_file():
            raise ClearlaneError(f"{p}: no such model file")
        return p
    known = bundled_models()
    if str(name_or_path) not in known:
        names = ", ".join(known) or "none shipped"
        hint = _SWITCH_WORDS.get(str(name_or_path).lower(), "")
        raise ClearlaneError(
            f"unknown model '{name_or_path}'; {hint}bundled: {names}; or give a .onnx"
        )
    return known[str(name_or_path)]


class Derainer:
    """An RRBC model loaded in onnxruntime; call it on BGR images.

    Images up to ``tile_px`` on both sides run in one pass (a 720p frame does by default).
    Larger ones are processed in overlapping tiles so memory stays bounded; each tile keeps
    a margin of the convolutions' receptive field that is cropped away. The result then only
    approximates one pass, because squeeze-and-excitation pools over the whole input, and
    the heavy-rain pass does not run: with ``rrbc_fast`` and 128 px tiles on a 410x300 frame
    the difference measured 0.45 levels on average, 14 at most; a judge's Rain100H images
    at 160 px tiles with ``rrbc_fast_s2`` differed by 7-13 levels on average (Y-PSNR 22.20
    against 22.44), a 1436x720 frame at the default 1280 by 0.42. Keep tiles large. Small
    images need nothing special: every convolution pads by its dilation.

    Args:
        model: a bundled model name or an ``.onnx`` file (its ``.json`` metadata beside it).
        threads: onnxruntime intra-op threads (default: the cap of
            :func:`clearlane.threads.set_threads`, else all cores).
        tile_px: tile side; larger is faster per pixel, smaller bounds memory.
        lazy: build the onnxruntime session on the first image instead of now (a corrupt
            model file is then reported there). ``--derain auto`` uses it: the session's
            thread pool spins on the second core as soon as it exists, which slowed the
            detector's setup on a dry clip's first frame by 20-30 ms, and a dry clip never
            needs the network.
        device: ``auto`` (CUDA where this onnxruntime has it, else the CPU), ``cpu`` or
            ``cuda`` (see :func:`clearlane.device.providers`); ``providers`` says what the
            session took.
        heavy_rain_levels: the heavy-rain pass's gate (:meth:`derain_float`); None: one
            pass. Images larger than ``tile_px`` run tile by tile with one pass only: the
            half-size copy of a very large image would not keep memory bounded.
        flip_average: every pass also runs on the mirrored image (left to right), and the
            two results, mirrored back, are averaged: twice the time, for the quality
            path (``clearlane derain``). A mirrored road is still a road in rain, and the
            two passes err differently (the "self-ensemble" of image restoration): with
            ``rrbc_fast_s2``, +0.28 / +0.37 dB on our validation's 96 / 128 px crops, where
            it was chosen; measured after, Rain12 +0.19 dB, Rain100H +0.10
            (docs/benchmarks.md).
        lift_dark: a dark frame (night) is brightened for the network and its rain layer
            scaled back (:func:`exposure_gain`); False hands every frame over as it is.

    Raises:
        ClearlaneError: missing or corrupt model or metadata.
    """

    def __init__(
        self,
        model: str | Path = DEFAULT_MODEL,
        *,
        threads: int | None = None,
        tile_px: int = 1280,
        lazy: bool = False,
        device: str = "auto",
        heavy_rain_levels: float | None = None,
        flip_average: bool = False,
        lift_dark: bool = True,
    ) -> None:
        from ..device import providers

        self.flip_average = bool(flip_average)
        self.lift_dark = bool(lift_dark)

        if heavy_rain_levels is not None and not 0 <= heavy_rain_levels <= 255:
            raise ClearlaneError(f"heavy_rain_levels {heavy_rain_levels}: use 0..255 or None")
        self.heavy_rain_levels = heavy_rain_levels

        providers(device)  # an unknown device, or cuda where there is none, fails here
        self.device = device
        self.path = resolve_model(model)
        meta_path = self.path.with_suffix(".json")
        try:
            self.meta = json.loads(read_text(meta_path))
        except FileNotFoundError:
            raise ClearlaneError(
                f"{self.path}: its metadata {meta_path.name} is not beside it; models come "
                "from `clearlane export`, which writes both"
            ) from None
        except (json.JSONDecodeError, RecursionError):
            raise ClearlaneError(f"{meta_path}: metadata is not valid JSON") from None
        if not isinstance(self.meta, dict):
            raise ClearlaneError(f"{meta_path}: metadata must be a JSON object")
        rf = self.meta.get("receptive_field_px", 64)
        inp = self.meta.get("input", {})
        if not isinstance(rf, int) or isinstance(rf, bool) or not 1 <= rf <= 4096:
            raise ClearlaneError(f"{meta_path}: receptive_field_px must be a whole number")
        if not isinstance(inp, dict) or inp.get("colour_order", "RGB") not in ("RGB", "BGR"):
            raise ClearlaneError(f"{meta_path}: input.colour_order must be RGB or BGR")
        mult = self.meta.get("multiple_px", 1)
        if not isinstance(mult, int) or isinstance(mult, bool) or not 1 <= mult <= 64:
            raise ClearlaneError(f"{meta_path}: multiple_px must be a whole number 1..64")
        self.multiple_px = mult
        self.threads = threads
        self.margin_px = rf // 2 + 4
        if tile_px < 4 * self.margin_px:
            raise ClearlaneError(
                f"tile_px {tile_px} (--tile): tiles need at least {4 * self.margin_px} px for "
                f"{self.path.name} (4x its {self.margin_px} px overlap)"
            )
        self.tile_px = tile_px
        self.rgb = inp.get("colour_order", "RGB") == "RGB"
        self._lock = threading.Lock()  # two workers may ask a lazy session at once
        self._session = None if lazy else self._load()

    def with_threads(self, threads: int) -> Derainer:
        """The same model and device on its own session of ``threads`` intra-op threads,
        built on first use; one session may run on several threads at once."""
        other = copy.copy(self)
        other.threads, other._session, other._lock = threads, None, threading.Lock()
        return other

    @property
    def providers(self) -> list[str]:
        """The execution providers the session runs on (builds it if lazy)."""
        return list(self.session.get_providers())

    @property
    def device_used(self) -> str | None:
        """``cuda`` or ``cpu`` once the session exists; None while a lazy one was never
        needed (a dry clip)."""
        if self._session is None:
            return None
        return "cuda" if "CUDAExecutionProvider" in self.providers else "cpu"

    @property
    def session(self):
        """The onnxruntime ``InferenceSession`` (built on first use when ``lazy``)."""
        if self._session is None:
            with self._lock:
                if self._session is None:
                    self._session = self._load()
        return self._session

    def _load(self):
        import onnxruntime as ort

        from ..threads import thread_limit

        so = ort.SessionOptions()
        threads = self.threads or thread_limit()
        if threads:
            so.intra_op_num_threads = threads
            if threads == 1:
                so.inter_op_num_threads = 1
        # No spinning between runs: in a video run the pool's idle threads would spin on
        # the cores the decoder, the detector and the encoder need between frames.
        so.add_session_config_entry("session.intra_op.allow_spinning", "0")
        try:
            from ..device import session

            config = self.meta.get("config")
            channels = config.get("channels") if isinstance(config, dict) else None
            return session(self.path, so, self.device, channels=channels)
        except ClearlaneError:
            raise
        except Exception as e:  # onnxruntime raises its own exception types
            raise ClearlaneError(
                f"{self.path}: not a loadable ONNX model ({type(e).__name__})"
            ) from None

    def _run(self, x: np.ndarray) -> np.ndarray:
        if self.flip_average:
            # Two runs, each padded on its own right edge: the average then commutes with
            # mirroring exactly, even at odd sides of a space-to-depth model (a mirrored
            # copy of a padded input would see its blocks shifted by a pixel), and a tile
            # needs no more memory than one pass. A batch of two was no faster here: 120
            # against 106 ms per 480x320 on one thread, 69 against 78 on two.
            back = self._run_padded(np.ascontiguousarray(x[..., ::-1]))[..., ::-1]
            return 0.5 * (self._run_padded(x) + back)
        return self._run_padded(x)

    def _run_padded(self, x: np.ndarray) -> np.ndarray:
        session = self.session  # a model that does not load says so itself
        m = self.multiple_px
        h, w = x.shape[2:]
        if h % m or w % m:  # a space-to-depth model takes sides of whole blocks
            pads = ((0, 0), (0, 0), (0, -h % m), (0, -w % m))
            return self._run_padded(np.pad(x, pads, mode="reflect"))[:, :, :h, :w]
        try:
            out = session.run(None, {"rainy": x})[0]
        except Exception as e:  # a model with another input name or rank
            raise ClearlaneError(
                f"{self.path}: the model does not take a (N, 3, H, W) 'rainy' input "
                f"({type(e).__name__})"
            ) from None
        if getattr(out, "shape", None) != x.shape:
            raise ClearlaneError(
                f"{self.path}: the model returned shape {getattr(out, 'shape', None)} for input "
                f"{x.shape}; a derainer must keep the image's size and channels"
            )
        return out

    def derain_float(self, rgb: np.ndarray) -> np.ndarray:
        """(H, W, 3) float32 in 0..1 (the model's colour order) -> same shape, derained.

        With ``heavy_rain_levels`` set, a two-level pyramid: the network first runs at half
        size, where long streaks fit its receptive field; when the rain layer it finds
        there averages more than ``heavy_rain_levels`` grey levels (heavy rain), that
        layer is taken out and the full-size pass runs on the rest, else the full-size
        pass runs on the image as it is. It costs 1.25 passes. A dark image is taken as it
        is: brightening it is the caller's (``__call__`` and :meth:`rain_layer` do)."""
        from ..io.sources import check_unit_rgb

        hint = "; a uint8 BGR image goes to the Derainer itself"
        rgb = check_unit_rgb(rgb, source="derain_float", what="image", hint=hint)
        return self._derain_float(rgb.astype(np.float32, copy=False))

    def _derain_float(self, rgb: np.ndarray) -> np.ndarray:
        """:meth:`derain_float` on an image known to be float32 in 0..1 (no check: it cost
        1-3 ms a frame on the pipeline's own, already clipped, arrays)."""
        return self._derain_after(rgb, self._heavy_layer(rgb))

    def _derain_after(self, rgb: np.ndarray, coarse: np.ndarray | None) -> np.ndarray:
        """The full-size pass, on ``rgb`` less the heavy-rain layer when there is one."""
        return self._derain_once(rgb if coarse is None else np.clip(rgb - coarse, 0.0, 1.0))

    def _model_float(self, bgr: np.ndarray) -> np.ndarray:
        """uint8 BGR -> float32 0..1 in the model's colour order."""
        x = bgr.astype(np.float32) / 255.0
        return np.ascontiguousarray(x[..., ::-1]) if self.rgb else x

    def _blob_rain(self, bgr: np.ndarray) -> np.ndarray:
        """One pass on a uint8 BGR image that fits a tile, handed to the network as one
        blob (layout, scale and colour order in one OpenCV call): its rain layer,
        (3, H, W) float32 in the model's colour order."""
        blob = cv2.dnn.blobFromImage(bgr, 1.0 / 255.0, swapRB=self.rgb)
        return (blob - self._run(blob))[0]

    def _heavy_layer(self, image: np.ndarray) -> np.ndarray | None:
        """The half-size pass's rain layer, at full size, when it finds heavy rain
        (:meth:`derain_float`); None without ``heavy_rain_levels`` or below them.

        ``image``: (H, W, 3) float32 0..1 in the model's colour order, or uint8 BGR (the
        pipeline's crops: the half-size copy then goes to the network as one blob, with
        no float copy of the full crop; the layer comes back in the model's order)."""
        h, w = image.shape[:2]
        if self.heavy_rain_levels is None or min(h, w) < 4 * self.margin_px:
            return None
        small = cv2.resize(image, (w // 2, h // 2), interpolation=cv2.INTER_AREA)
        if small.dtype == np.uint8 and max(small.shape[:2]) <= self.tile_px:
            layer = cv2.merge(list(self._blob_rain(small)))
        else:
            small = self._model_float(small) if small.dtype == np.uint8 else small
            layer = small - self._derain_once(small)
        coarse = cv2.resize(layer, (w, h), interpolation=cv2.INTER_LINEAR)
        return coarse if float(np.abs(coarse).mean()) * 255 > self.heavy_rain_levels else None

    def _derain_once(self, rgb: np.ndarray) -> np.ndarray:
        h, w = rgb.shape[:2]
        m = self.margin_px
        if h <= self.tile_px and w <= self.tile_px:
            pad_y, pad_x = max(0, 2 * m - h), max(0, 2 * m - w)
            src = (
                np.pad(rgb, ((0, pad_y), (0, pad_x), (0, 0)), mode="reflect")
                if pad_y or pad_x
                else rgb
            )
            out = self._run(src.transpose(2, 0, 1)[None].astype(np.float32))[0]
            return out.transpose(1, 2, 0)[:h, :w]
        out = np.empty_like(rgb, dtype=np.float32)
        for (y, y1, x, x1), tile in self._tiles(rgb):
            out[y:y1, x:x1] = self._run_tile(tile, (y, y1, x, x1))
        return out

    def _tiles(self, image: np.ndarray):
        """((y, y1, x, x1), the tile with its margin, reflect-padded at the image's edges)
        for every tile of ``image`` ((H, W, C) of any dtype): only one tile is converted or
        padded at a time, so memory stays bounded by the tile size."""
        h, w = image.shape[:2]
        m = self.margin_px
        step = self.tile_px - 2 * m
        for y in range(0, h, step):
            for x in range(0, w, step):
                y1, x1 = min(y + step, h), min(x + step, w)
                ya, yb, xa, xb = max(0, y - m), min(h, y1 + m), max(0, x - m), min(w, x1 + m)
                pads = ((m - (y - ya), m - (yb - y1)), (m - (x - xa), m - (xb - x1)), (0, 0))
                yield (y, y1, x, x1), np.pad(image[ya:yb, xa:xb], pads, mode="reflect")

    def _run_tile(self, tile: np.ndarray, box: tuple[int, int, int, int]) -> np.ndarray:
        """The derained inside of one padded float tile: (y1 - y, x1 - x, 3)."""
        y, y1, x, x1 = box
        m = self.margin_px
        res = self._run(tile.transpose(2, 0, 1)[None].astype(np.float32))[0]
        return res.transpose(1, 2, 0)[m : m + y1 - y, m : m + x1 - x]

    def rain_layer(self, image_bgr: np.ndarray, *, gain: float | None = None) -> np.ndarray:
        """The rain layer ``R = O - B`` (Eq. 6, 9) the model removes from an image.

        The lane pipeline's path: it resizes and subtracts the layer itself, so no
        derained uint8 image is rounded in between, and an image that fits one pass goes
        to the network as one ``blobFromImage`` (layout, scale and colour order in one
        copy; a sixth of a 896x197 crop's deraining time went to numpy conversions).

        Args:
            image_bgr: (H, W, 3) uint8 BGR.
            gain: how much brighter the network sees it (with ``lift_dark``); None: the
                image's own :func:`exposure_gain`. A crop of a frame should pass the
                frame's: a road box is darker than its frame by day (the shadow clip's by
                up to 1.7x), and it is the frame's exposure that the training set bounds.

        Returns:
            (H, W, 3) float32 BGR in units of full scale (``image / 255 - derained / 255``).
        """
        a = np.asarray(image_bgr)
        if a.dtype != np.uint8 or a.ndim != 3 or a.shape[2] != 3:
            raise ClearlaneError(f"rain_layer needs (H, W, 3) uint8 BGR, not {a.dtype} {a.shape}")
        if not self.lift_dark:
            gain = 1.0
        elif gain is None:
            gain = exposure_gain(a)
        if gain == 1.0:
            return self._rain_layer(a)
        # the layer of the brightened frame, in the frame's own units (bright lights that
        # saturate there lose only what the network would take from them)
        layer = self._rain_layer(cv2.convertScaleAbs(a, alpha=gain))
        layer *= np.float32(1.0 / gain)
        return layer

    def _rain_layer(self, a: np.ndarray) -> np.ndarray:
        h, w = a.shape[:2]
        # each frame is asked on its own (no verdict carried between calls: the pipeline's
        # workers share a network, and a frame's result must not depend on their timing)
        coarse = self._heavy_layer(a)
        # light rain and dry frames (the gate closed) take the one-blob path as well
        if coarse is None and 2 * self.margin_px <= min(h, w) and max(h, w) <= self.tile_px:
            rain = self._blob_rain(a)
            return cv2.merge(list(rain[::-1] if self.rgb else rain))
        x = self._model_float(a)
        rain = x - self._derain_after(x, coarse)
        return np.ascontiguousarray(rain[..., ::-1] if self.rgb else rain)

    def __call__(self, image: np.ndarray, *, scale: float = 1.0) -> np.ndarray:
        """Derain an image, keeping its size, dtype and channels.

        Accepts (H, W) grey, (H, W, 3) BGR or (H, W, 4) BGRA, uint8, uint16 or float in
        [0, 1] (a float TIFF; kept as float, clipped to [0, 1]); grey is derained as three
        equal channels, alpha passes through untouched. 16-bit images are taken at the
        depth their values use (:func:`clearlane.io.sources.sensor_bits`: a 12-bit
        sensor's 4095 is white) and stay within it.

        ``scale`` under 1: the network runs on the image shrunk by it, and the rain layer
        it finds there (Eq. 9) is enlarged back and taken out of the full image, strip by
        strip (memory stays bounded by the small copy). For images whose rain is larger in
        pixels than the training frames' (at most 1280 px wide): see
        :func:`auto_scale`.
        """
        if not 0.05 <= scale <= 1.0:
            raise ClearlaneError(f"derain scale {scale}: use 0.05..1")
        a = np.asarray(image)
        if scale < 1.0 and a.size and a.ndim in (2, 3) and a.dtype in _DTYPES:
            return self._shrunk(a, scale)
        return self._at_size(a)  # which also refuses what it cannot derain

    def _shrunk(self, a: np.ndarray, scale: float) -> np.ndarray:
        """:meth:`__call__` through a copy shrunk by ``scale``, its rain layer enlarged."""
        h, w = a.shape[:2]
        size = (max(2, round(w * scale)), max(2, round(h * scale)))
        src = a.astype(np.float32) if a.dtype in (np.float16, np.float64) else a
        small = cv2.resize(src, size, interpolation=cv2.INTER_AREA)
        if small.ndim < a.ndim:  # OpenCV drops a single channel
            small = small[..., None]
        layer = small.astype(np.float32) - self._at_size(small.astype(a.dtype)).astype(np.float32)
        if a.ndim == 3 and a.shape[2] == 4:
            layer[..., 3] = 0.0  # alpha passes through
        if a.dtype.kind == "f":
            top = 1.0
        else:  # a 12-bit sensor's frame stays within its 4095, as at full size
            from ..io.sources import sensor_bits

            top = 255.0 if a.dtype == np.uint8 else float((1 << sensor_bits(a)) - 1)
        out = np.empty_like(a)
        sx, sy = size[0] / w, size[1] / h
        step = 512
        for y0 in range(0, h, step):
            y1 = min(h, y0 + step)
            # the small rows these full rows read (cv2.resize's half-pixel centres), +-1
            lo = max(0, int(np.floor((y0 + 0.5) * sy - 0.5)) - 1)
            hi = min(size[1], int(np.ceil((y1 - 0.5) * sy - 0.5)) + 2)
            m = np.float32([[sx, 0, 0.5 * sx - 0.5], [0, sy, (y0 + 0.5) * sy - 0.5 - lo]])
            up = cv2.warpAffine(
                layer[lo:hi],
                m,
                (w, y1 - y0),
                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                borderMode=cv2.BORDER_REPLICATE,
            )
            up = up.reshape(y1 - y0, w, *a.shape[2:])
            band = a[y0:y1].astype(np.float32)
            if a.dtype.kind == "f":
                band = np.nan_to_num(band)  # a bad pixel reads black, as at full size
            band -= up
            if a.dtype.kind != "f":
                band = np.round(band)
            out[y0:y1] = np.clip(band, 0.0, top).astype(a.dtype)
        return out

    def _at_size(self, image: np.ndarray) -> np.ndarray:
        a = np.asarray(image)
        if a.ndim not in (2, 3) or (a.ndim == 3 and a.shape[2] not in (1, 3, 4)) or not a.size:
            raise ClearlaneError(f"cannot derain an array of shape {a.shape}")
        if a.dtype not in _DTYPES:
            raise ClearlaneError(f"derain needs 8 or 16 bit or float images, not {a.dtype}")
        if a.dtype.kind == "f":
            from ..io.sources import check_unit_float

            check_unit_float(a, source="derain")
        scale = 1.0
        if a.dtype.kind == "u":  # a 16-bit file of a 10 or 12-bit sensor keeps its own white
            from ..io.sources import sensor_bits

            scale = 255.0 if a.dtype == np.uint8 else float((1 << sensor_bits(a)) - 1)
        grey = a.ndim == 2 or a.shape[2] == 1
        h, w = a.shape[:2]

        def to_float(px: np.ndarray) -> np.ndarray:
            bgr = np.repeat(px.reshape(px.shape[0], px.shape[1], 1), 3, 2) if grey else px[..., :3]
            f = bgr.astype(np.float32) / scale
            f = np.clip(np.nan_to_num(f), 0.0, 1.0) if a.dtype.kind == "f" else f  # NaN, HDR
            return np.ascontiguousarray(f[..., ::-1] if self.rgb else f)

        def to_input_type(y: np.ndarray) -> np.ndarray:
            y = y[..., ::-1] if self.rgb else y
            if a.dtype.kind == "f":
                q = np.clip(y, 0.0, 1.0).astype(a.dtype)
                return q.mean(axis=2).astype(a.dtype) if grey else q
            q = np.clip(np.round(y * scale), 0, scale).astype(a.dtype)
            return q.mean(axis=2).round().astype(a.dtype) if grey else q

        # from the input itself (a float copy of a huge image, even subsampled, is not)
        gain = exposure_gain(a, full_scale=scale) if self.lift_dark else 1.0

        def derained(x: np.ndarray, run, inside=(slice(None), slice(None))) -> np.ndarray:
            # ``run`` maps x to its derained ``inside`` (a padded tile's, or all of it)
            if gain == 1.0:
                return run(x)
            lifted = np.minimum(x * np.float32(gain), np.float32(1.0))
            return x[inside] - (lifted[inside] - run(lifted)) * np.float32(1.0 / gain)

        if h <= self.tile_px and w <= self.tile_px:
            y = to_input_type(derained(to_float(a), self._derain_float))
            if grey:
                return y.reshape(a.shape)
            return y if a.shape[2] == 3 else np.concatenate([y, a[..., 3:]], axis=2)
        out = a.copy()  # alpha passes through; the rest is overwritten
        # tile by tile from the input itself: a 20000x20000 image never exists in float
        for box, tile in self._tiles(a if a.ndim == 3 else a[..., None]):
            y0, y1, x0, x1 = box
            m = self.margin_px
            inside = (slice(m, m + y1 - y0), slice(m, m + x1 - x0))
            res = to_input_type(
                derained(to_float(tile), lambda x, box=box: self._run_tile(x, box), inside)
            )
            if grey:
                out[y0:y1, x0:x1] = res.reshape(out[y0:y1, x0:x1].shape)
            else:
                out[y0:y1, x0:x1, :3] = res
        return out


_DTYPES = (np.uint8, np.uint16, np.float16, np.float32, np.float64)
#: The widest frame the shipped models trained on (``load_clean_frames``' ``max_width``),
#: px. Rain is drawn to the frame's scale, so a larger image's streaks are larger in pixels
#: than any the network saw.
TRAINED_MAX_SIDE_PX = 1280


def auto_scale(shape: tuple[int, ...], *, max_side_px: int = TRAINED_MAX_SIDE_PX) -> float:
    """The ``scale`` that brings an image of ``shape`` (H, W, ...) to at most
    ``max_side_px`` on its long side (1 for smaller images)."""
    return min(1.0, max_side_px / max(shape[0], shape[1]))


def derain_image(image: np.ndarray, model: str | Path = DEFAULT_MODEL) -> np.ndarray:
    """One-off convenience: load ``model`` and derain ``image``."""
    return Derainer(model)(image)


def file_sha256(path: str | Path) -> str | None:
    """The hex SHA-256 of a file (a model's weights, for a paper's record); None if
    unreadable."""
    import hashlib

    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def model_card(path: str | Path) -> dict:
    """What a model's metadata JSON (beside its ``.onnx``) says, as plain fields.

    Returns:
        ``name``, ``variant``, ``parameters``, ``ms_640x360`` (measured on 2 CPU cores),
        ``receptive_field_px``, ``trained_steps``, ``training_data`` (paths),
        ``training_sources`` (with licences, where recorded), ``looks`` (the training rain),
        ``measured`` (PSNR/SSIM per benchmark set), ``default``, ``sha256`` of the
        ``.onnx`` file. Fields the metadata lacks or holds with the wrong type are None, so
        a damaged file still lists.
    """
    p = Path(path)
    meta: dict = {}
    try:
        loaded = json.loads(p.with_suffix(".json").read_text())
        meta = loaded if isinstance(loaded, dict) else {}
    except (OSError, ValueError, RecursionError):
        pass

    def number(v) -> bool:  # JSON's NaN and Infinity are no figures, true is no number
        return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)

    def get(d, key, kind):
        v = d.get(key) if isinstance(d, dict) else None
        if isinstance(v, bool) or not isinstance(v, kind):
            return None
        return v if not isinstance(v, int | float) or number(v) else None

    measured = get(meta, "measured", dict) or {}
    tc = get(meta, "train_config", dict)
    seconds = get(measured, "seconds_640x360", int | float)
    sets = {
        k: {m: v for m, v in d.items() if number(v)}
        for k, d in measured.items()
        if isinstance(d, dict) and k != "input"
    }
    inputs = get(measured, "input", dict)
    # without a training record nothing is known of the rain it saw
    looks = None if tc is None else "mix" if tc.get("mix") is True else "streaks"
    tc = tc or {}
    excluded = get(tc, "exclude_looks", list) or []
    return {
        "name": p.stem,
        "variant": get(meta, "variant", str),
        "parameters": get(meta, "parameters", int),
        "ms_640x360": round(seconds * 1000, 1) if seconds is not None else None,
        "receptive_field_px": get(meta, "receptive_field_px", int),
        "trained_steps": get(meta, "trained_steps", int),
        "training_data": get(tc, "data", list),
        "training_sources": get(meta, "sources", list),
        "looks": None
        if looks is None
        else looks + (f" without {', '.join(map(str, excluded))}" if excluded else ""),
        "measured": sets,
        "input_psnr": {k: v for k, v in inputs.items() if number(v)} if inputs else None,
        "default": p.stem == DEFAULT_MODEL,
        "derain_default": p.stem == QUALITY_MODEL,
        "sha256": file_sha256(p),
    }


def model_cards() -> list[dict]:
    """:func:`model_card` of every shipped model, the default first."""
    cards = [model_card(p) for p in bundled_models().values()]
    return sorted(cards, key=lambda c: (not c["default"], c["name"]))
