"""A cheap "is it raining?" score, so ``--derain auto`` runs the network only when it pays.

Rain streaks (chapter Eq. 1-5) are thin, bright, elongated and share one orientation; the
scene's edges are fewer, wider and point every way. Both show in the Hessian of a lightly
blurred grey image: a bright line of width ~2 px has a strongly negative second derivative
across it and ~0 along it, and the doubled-angle orientations of many streaks add up
coherently. Four numbers describe a frame (ridge energy, ridge density, orientation coherence,
the spectral anisotropy of Eq. 3-5), and a logistic regression fitted on synthetic rain over
clean road frames (``scripts/fit_rain_score.py``; never the evaluation sets) turns them
into a probability. It costs ~8 ms per 1280x720 frame (resized to 640 px wide) on two CPU
cores; :class:`RainGate` scores a video only every few frames and switches with hysteresis,
because rain does not come and go per frame.
"""

from __future__ import annotations

import json
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import ClassVar

import cv2
import numpy as np

from ..errors import ClearlaneError
from .spectrum import anisotropy

FEATURES = (
    "log_ridge_energy",
    "log_ridge_density",
    "coherence",
    "log_anisotropy",
    "log_bright_dark",
    "log_fine_coarse",
)
WIDTH_PX = 640
SCORE_THREADS = 2
MIN_LOG_DENSITY = float(np.log(1e-3))  # under 0.1 % of pixels on a bright line


def grey_at_width(image: np.ndarray, width_px: int) -> np.ndarray:
    """Grey uint8 copy resized to ``width_px`` wide, so the streak scale a score sees does
    not depend on the camera: (H', width_px). ``image``: (H, W, 3) BGR or (H, W) grey,
    uint8; other depths and channels are converted first (:func:`to_bgr8`: a float image
    in 0..1 read as uint8 levels was all but black, and scored dry)."""
    a = np.asarray(image)
    if (
        a.dtype != np.uint8
        or not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] == 3))
        or min(a.shape[:2], default=0) < 2
    ):
        from ..io.sources import to_bgr8

        a = to_bgr8(a, source="rain score")  # or says why it cannot be scored
    grey = cv2.cvtColor(a, cv2.COLOR_BGR2GRAY) if a.ndim == 3 else a
    h, w = grey.shape
    if w != width_px:
        size = (width_px, max(2, round(h * width_px / w)))
        grey = cv2.resize(grey, size, interpolation=cv2.INTER_AREA)
    return grey


def rain_features(image: np.ndarray, *, width_px: int = WIDTH_PX) -> np.ndarray:
    """The six rain cues of one frame (see the module docstring).

    Args:
        image: (H, W, 3) uint8 BGR or (H, W) grey, any size; resized to ``width_px`` wide
            so the streak scale the features see does not depend on the camera.

    Returns:
        (6,) float64 in the order of ``FEATURES``.
    """
    grey = grey_at_width(image, width_px)

    def out(name: str) -> np.ndarray:
        return _SCRATCH(name, grey.shape)

    g = np.multiply(grey, np.float32(1 / 255), out=out("g"), dtype=np.float32)
    fine = cv2.GaussianBlur(g, (5, 5), 1.0, dst=out("fine"))
    bright, dark, c2, s2, norm = _ridges(fine, out=out)
    energy = float(bright.mean())
    dark_energy = float(dark.mean())
    density = float(cv2.countNonZero(cv2.compare(bright, 0.02, cv2.CMP_GT))) / bright.size
    # doubled angle of the across-line direction; equal orientations add, crossing ones cancel
    total = float(bright.sum())
    weight = cv2.divide(bright, cv2.max(norm, 1e-9, dst=norm), dst=norm).ravel()
    coherence = (
        float(np.hypot(weight @ c2.ravel(), weight @ s2.ravel()) / total) if total > 0 else 0.0
    )
    small = cv2.resize(fine, (g.shape[1] // 2, g.shape[0] // 2), interpolation=cv2.INTER_AREA)
    # the fine scale's maps are read: the coarse scale reuses their buffers
    coarse = cv2.GaussianBlur(g, (0, 0), 2.5, dst=out("fine"))
    coarse_energy = float(_ridges(coarse, with_dark=False, out=out)[0].mean())
    return np.array(
        [
            np.log(energy + 1e-6),
            np.log(density + 1e-4),
            coherence,
            # >= 1 by definition (peak over median); a flat image has 0 / 0
            np.log(max(anisotropy(small, n_bins=36, band=(0.1, 0.45)), 1.0)),
            # rain adds bright lines only; scene texture has as many dark ones
            np.log((energy + 1e-5) / (dark_energy + 1e-5)),
            # and they are thin: strong at the fine scale, weak at the coarse one
            np.log((energy + 1e-5) / (6.25 * coarse_energy + 1e-5)),
        ]
    )


class _Scratch(threading.local):
    """Float32 work images kept per thread between scores. Fresh 640x360 maps for each
    operation cost more than the arithmetic: the allocator hands freed megabytes back to
    the OS and the next score faults them in again (reused, the fine Hessian takes
    0.8-1.1 instead of 2.2-2.7 ms; the whole score 4.4 instead of 8)."""

    def __init__(self) -> None:
        self.maps: dict[str, np.ndarray] = {}

    def __call__(self, name: str, shape: tuple[int, int]) -> np.ndarray:
        a = self.maps.get(name)
        if a is None or a.shape != shape:
            a = self.maps[name] = np.empty(shape, np.float32)
        return a


_SCRATCH = _Scratch()


def _no_buffer(name: str) -> None:
    return None


def _ridges(
    g: np.ndarray, *, with_dark: bool = True, out: Callable[[str], np.ndarray | None] = _no_buffer
) -> tuple[np.ndarray | None, ...]:
    """Bright-line and dark-line strength from the Hessian eigenvalues, the doubled-angle
    components (cos, sin) of the across-line direction and their magnitude (OpenCV
    arithmetic: numpy's temporaries made this the score's main cost). ``with_dark=False``
    skips the dark-line map (None in its place). ``out(name)`` gives a float32 buffer shaped
    like ``g`` to write into (the maps returned are those buffers) or None to allocate."""
    gxx = cv2.Sobel(g, cv2.CV_32F, 2, 0, dst=out("gxx"), ksize=3)
    gyy = cv2.Sobel(g, cv2.CV_32F, 0, 2, dst=out("gyy"), ksize=3)
    gxy = cv2.Sobel(g, cv2.CV_32F, 1, 1, dst=out("gxy"), ksize=3)
    c2 = cv2.subtract(gxx, gyy, dst=out("c2"))
    s2 = cv2.add(gxy, gxy, dst=gxy)
    norm = cv2.magnitude(c2, s2, magnitude=out("norm"))  # high - low, the eigenvalues' spread
    # A bright line is strongly negative across and flat along: max(-low - |high|, 0) with
    # low, high = (trace -+ norm) / 2, which is min(norm, max(-trace, 0)) (both eigenvalues
    # negative: norm; else -trace, clipped at 0); a dark line is the mirror image.
    bright = cv2.addWeighted(gxx, -1.0, gyy, -1.0, 0, dst=out("bright"))
    bright = cv2.min(norm, cv2.max(bright, 0, dst=bright), dst=bright)
    dark = None
    if with_dark:
        dark = cv2.add(gxx, gyy, dst=gxx)
        dark = cv2.min(norm, cv2.max(dark, 0, dst=dark), dst=dark)
    return bright, dark, c2, s2, norm


@dataclass(frozen=True)
class RainScorer:
    """Logistic regression over :func:`rain_features`: ``p = sigmoid(w . z + b)`` with
    ``z`` the features standardised by the training mean and std.

    Load the bundled coefficients with ``RainScorer.load()``; ``scripts/fit_rain_score.py``
    refits them.
    """

    mean: tuple[float, ...]
    std: tuple[float, ...]
    weights: tuple[float, ...]
    bias: float
    threshold: float = 0.5
    info: dict | None = None

    @classmethod
    def load(cls, path: str | Path | None = None) -> RainScorer:
        p = (
            Path(path)
            if path is not None
            else Path(str(resources.files("clearlane") / "data" / "rain_score.json"))
        )
        try:
            d = json.loads(p.read_text())
            return cls(
                tuple(d["mean"]),
                tuple(d["std"]),
                tuple(d["weights"]),
                float(d["bias"]),
                float(d.get("threshold", 0.5)),
                d.get("info"),
            )
        except FileNotFoundError:
            raise ClearlaneError(f"{p}: rain-score coefficients missing") from None
        except (json.JSONDecodeError, KeyError, TypeError, ValueError):
            raise ClearlaneError(f"{p}: not a rain-score coefficient file") from None

    def probability(self, features: np.ndarray) -> np.ndarray:
        """P(rain) for (6,) or (N, 6) features (:func:`rain_features`)."""
        f = np.asarray(features, np.float64)
        n = len(self.weights)
        if f.ndim not in (1, 2) or f.shape[-1] != n:
            raise ClearlaneError(
                f"rain score: features of shape {f.shape}, not ({n},) or (N, {n}); "
                "rain_features(image) makes them, or call the scorer on the image"
            )
        # far outside the training range a linear model extrapolates wildly: clip
        z = np.clip((f - np.asarray(self.mean)) / np.asarray(self.std), -4.0, 4.0)
        p = 1.0 / (1.0 + np.exp(-(z @ np.asarray(self.weights) + self.bias)))
        # no bright lines at all (a flat, dark or blank frame): no streaks, so no rain
        return np.where(f[..., 1] < MIN_LOG_DENSITY, 0.0, p)

    def __call__(self, image: np.ndarray) -> float:
        """P(rain) of one frame, 0..1."""
        return float(self.probability(rain_features(image)))


def fit_logistic(
    features: np.ndarray, labels: np.ndarray, *, l2: float = 1e-2, iters: int = 50
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Newton's method for L2-regularised logistic regression on standardised features.

    Returns:
        (mean, std, weights, bias).
    """
    x = np.asarray(features, np.float64)
    y = np.asarray(labels, np.float64)
    mean, std = x.mean(0), np.maximum(x.std(0), 1e-9)
    z = np.column_stack([(x - mean) / std, np.ones(len(x))])
    beta = np.zeros(z.shape[1])
    reg = np.full(z.shape[1], l2)
    reg[-1] = 0.0  # the bias is not shrunk
    for _ in range(iters):
        p = 1 / (1 + np.exp(-(z @ beta)))
        grad = z.T @ (p - y) + reg * beta
        hess = (z * (p * (1 - p))[:, None]).T @ z + np.diag(reg)
        step = np.linalg.solve(hess, grad)
        beta -= step
        if np.abs(step).max() < 1e-8:
            break
    return mean, std, beta[:-1], float(beta[-1])


def net_input(image: np.ndarray, *, width_px: int = WIDTH_PX) -> np.ndarray:
    """The learned score's input: grey, ``width_px`` wide, zero mean and unit deviation
    (so exposure does not matter): (H', width_px) float32."""
    grey = grey_at_width(image, width_px)
    g = grey.astype(np.float32) * np.float32(1 / 255)
    mean, sd = cv2.meanStdDev(g)
    return (g - np.float32(mean[0, 0])) * np.float32(1 / max(float(sd[0, 0]), 0.02))


class RainNetScorer:
    """The learned rain score: a small CNN (``clearlane.rain.score_net``) run in onnxruntime
    on one thread, P(rain) = sigmoid(logit). About 3 ms per 640x360 frame.

    Load the bundled network with ``RainNetScorer.load()``; ``scripts/train_rain_net.py``
    trains it. The session is built on the first frame, so constructing a gate is free.

    Attributes:
        threshold: P(rain) at and above which a frame counts as rainy.
        info: what it was trained on and how it measured (the JSON beside the model).
    """

    def __init__(
        self,
        path: str | Path,
        *,
        threshold: float = 0.5,
        logit_offset: float = 0.0,
        info: dict | None = None,
    ):
        self.path = Path(path)
        self.threshold = float(threshold)
        self.logit_offset = float(logit_offset)  # from calibration: see score_net.calibrate
        self.info = info
        self._session = None

    @classmethod
    def load(cls, path: str | Path | None = None) -> RainNetScorer:
        p = Path(path) if path is not None else bundled_rain_net()
        if p is None or not p.is_file():
            raise ClearlaneError(f"{p}: rain-score network missing")
        meta: dict = {}
        side = p.with_suffix(".json")
        if side.is_file():
            try:
                loaded = json.loads(side.read_text())
                meta = loaded if isinstance(loaded, dict) else {}
            except (ValueError, RecursionError):
                raise ClearlaneError(f"{side}: not a rain-score metadata file") from None
        t, off = meta.get("threshold", 0.5), meta.get("logit_offset", 0.0)
        if not isinstance(t, int | float) or isinstance(t, bool) or not 0 < t < 1:
            raise ClearlaneError(f"{side}: threshold must be a number in (0, 1)")
        if not isinstance(off, int | float) or isinstance(off, bool) or not abs(off) < 50:
            raise ClearlaneError(f"{side}: logit_offset must be a number")
        return cls(p, threshold=float(t), logit_offset=float(off), info=meta.get("info"))

    def _run(self, x: np.ndarray) -> float:
        if self._session is None:
            import onnxruntime as ort

            opts = ort.SessionOptions()
            # both cores while it runs (the pipeline waits for it), and no spinning after:
            # idle pool threads must not take a core from OpenCV's detector threads
            from ..threads import thread_limit

            opts.intra_op_num_threads = min(SCORE_THREADS, thread_limit() or SCORE_THREADS)
            opts.inter_op_num_threads = 1
            opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
            try:
                self._session = ort.InferenceSession(
                    str(self.path), opts, providers=["CPUExecutionProvider"]
                )
            except Exception as e:
                raise ClearlaneError(
                    f"{self.path}: not a loadable rain-score network ({type(e).__name__})"
                ) from None
        out = self._session.run(None, {"grey": x[None, None]})[0]
        return float(np.asarray(out).reshape(-1)[0])

    def logit(self, image: np.ndarray) -> float:
        """The network's logit less the calibration offset: 0 at the rainy/dry line."""
        return self._run(net_input(image)) - self.logit_offset

    def __call__(self, image: np.ndarray) -> float:
        """P(rain) of one frame, 0..1."""
        z = self.logit(image)
        return float(1.0 / (1.0 + np.exp(-np.clip(z, -50, 50))))


class RainFlicker:
    """Rain's cue in video: it does not stay where it was.

    Real rain can be too faint for a single frame's score (NTURain's streaks add 5-15 grey
    levels; the learned score puts it between dry roads and dry photographs), but a streak
    lives for one exposure, while the scene's texture moves with the camera. So the fast
    derainer's rain layer (Eq. 6, 9) is taken from two consecutive frames, the second is
    warped onto the first by dense optical flow (DIS) of the frames, and the two layers'
    correlation is measured inside a 16 px margin: what the network removes from a dry
    scene (fine texture) correlates (0.73-0.92 on our dry clips), fresh rain does not. Nor
    does a night camera's sensor noise, drawn anew in each frame; so what changed between
    the layers must also be streak-like (:meth:`structure`), which noise is not.

    The cue's numbers were chosen on our own pairs only (160 photographs of ``clean/``,
    the second frame a small zoom and shift of the first, each with its own camera jitter,
    rainy ones with a fresh draw of the look mix at 5-100 % contrast): ``max_correlation``
    0.6 is the 2nd percentile of the dry pairs, ``min_logit`` -4 their median score. See
    docs/benchmarks.md (issue 12, session 12; ``min_structure``: session 22, on pairs of
    the Udacity and P1 clips).

    Args:
        model: the derainer whose rain layer is read (the numbers hold for ``rrbc_fast``,
            which stays the cue's own network whichever model the pipeline derains with).
        width_px: both frames are resized to this width first.
        max_correlation: P(rain) is 0.5 at this correlation, and rises as it falls.
        min_logit: the gate asks the cue only about frames whose single-frame logit is at
            least this (and under the rainy line): on a frame the score is sure is dry,
            two network passes buy nothing.
        min_structure: P(rain) is at most 0.5 where :meth:`structure` is under this: just
            over the highest of our dry pairs whose layers do not correlate (0.21), under
            the median of every rain of ours (0.25-0.43).
        threads: onnxruntime threads of the cue's own derainer session (built on first use).
        flow: the DIS optical flow preset that warps the second frame, ``fast`` or
            ``medium``.
    """

    FLOW_PRESETS: ClassVar[dict[str, int]] = {
        "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
        "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
    }
    #: The least frame rate whose consecutive frames the cue holds for: its numbers were set
    #: on pairs 40 ms apart (25 frames/s). Our dry clips thinned to 12.5 frames/s (80 ms)
    #: made 4.3 % of their pairs rainy by the flicker alone, against none at 25, and on the
    #: shadow clip 7 of the 24 frames the score found doubtful (docs/benchmarks.md, session
    #: 27): the scene moves on too far for the flow. 20 allows a quarter more than 40 ms.
    MIN_FPS = 20.0
    MARGIN_PX = 16
    MIN_ROWS = 64  # 4 margins: a frame this short holds too little to correlate
    SCALE = 0.05  # correlation per unit of logit: 0.58 and 0.62 are the gate's on and off
    STRUCTURE_SIGMA_PX = 2.0
    STRUCTURE_SCALE = 0.01  # structure per unit of logit

    def __init__(
        self,
        model: str | Path = "rrbc_fast",
        *,
        width_px: int = WIDTH_PX,
        max_correlation: float = 0.6,
        min_logit: float = -4.0,
        min_structure: float = 0.22,
        threads: int | None = None,
        flow: str = "fast",
    ) -> None:
        if flow not in self.FLOW_PRESETS:
            raise ClearlaneError(f"flow '{flow}': use {' or '.join(self.FLOW_PRESETS)}")
        self.flow = flow
        if not -1 < max_correlation < 1:
            raise ClearlaneError(f"max_correlation {max_correlation}: use a value in (-1, 1)")
        if width_px < 4 * self.MARGIN_PX:
            raise ClearlaneError(f"width_px {width_px}: use at least {4 * self.MARGIN_PX}")
        self.model = model
        self.width_px = int(width_px)
        self.max_correlation = float(max_correlation)
        self.min_score = float(1.0 / (1.0 + np.exp(-min_logit)))
        self.min_structure = float(min_structure)
        self.threads = threads
        self._derainer = None
        self._flow = None
        self._coords: tuple[np.ndarray, np.ndarray] | None = None
        self._lock = threading.Lock()  # the gate's worker and its caller may both ask

    def _layer_and_grey(self, image: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        bgr = image if image.ndim == 3 and image.shape[2] >= 3 else cv2.merge([image] * 3)
        bgr = np.ascontiguousarray(bgr[..., :3])
        h, w = bgr.shape[:2]
        if w != self.width_px:
            size = (self.width_px, max(1, round(h * self.width_px / w)))
            bgr = cv2.resize(bgr, size, interpolation=cv2.INTER_AREA)
        rain = self._derainer.rain_layer(bgr).mean(axis=2)
        return rain, cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)

    def _grid(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """Pixel coordinates of a frame of ``shape`` (a video's frames share one)."""
        if self._coords is None or self._coords[0].shape != shape:
            h, w = shape
            self._coords = np.meshgrid(
                np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32)
            )
        return self._coords

    def correlation(self, first: np.ndarray, second: np.ndarray) -> float:
        """Correlation of the rain layers of two consecutive frames (uint8 BGR or grey of
        one size), the second warped onto the first: near 1 for a dry scene, low in rain.
        A frame under ``MIN_ROWS`` rows at the working width (a strip, not a view) gives
        1.0: no evidence of rain."""
        return self.cues(first, second)[0]

    def structure(self, first: np.ndarray, second: np.ndarray) -> float:
        """Share of the variance of what changed between the two rain layers (the first's
        minus the second's, warped) that a Gaussian of ``STRUCTURE_SIGMA_PX`` keeps: fresh
        rain streaks are lines, so much of theirs stays; sensor noise and the flow's small
        misses are fine-grained, so little does. Over pairs of the Udacity and P1 clips
        (docs/benchmarks.md, session 22): rain 0.21-0.48 (texture rain at a quarter and
        half contrast, medians 0.39 and 0.43; the chapter's streaks, light to heavy, at
        half and full contrast, medians 0.25-0.28); dry pairs 0.11-0.24, and those whose
        layers do not correlate (a night camera's noise, raw or through H.264) 0.11-0.21.
        0.0 where :meth:`correlation` gives 1.0."""
        return self.cues(first, second)[1]

    def cues(self, first: np.ndarray, second: np.ndarray) -> tuple[float, float]:
        """(:meth:`correlation`, :meth:`structure`) of a pair from one pass of the network
        over each frame: (1.0, 0.0) where there is no evidence."""
        pair = self._layers(first, second)
        if pair is None:
            return 1.0, 0.0
        return _correlation(*pair), _low_share(pair[0] - pair[1], self.STRUCTURE_SIGMA_PX)

    def probability(self, correlation: float, structure: float) -> float:
        """P(rain) from the two cues: the lesser of a sigmoid falling through 0.5 at
        ``max_correlation`` and one rising through 0.5 at ``min_structure``."""
        by_corr = _sigmoid((self.max_correlation - correlation) / self.SCALE)
        by_structure = _sigmoid((structure - self.min_structure) / self.STRUCTURE_SCALE)
        return min(by_corr, by_structure)

    def _layers(self, first: np.ndarray, second: np.ndarray):
        """The two rain layers inside the margin, the second warped onto the first, as
        float32; None for a strip or a shape DIS refuses (no evidence)."""
        if first.shape[:2] != second.shape[:2]:
            raise ClearlaneError(f"frames of two sizes: {first.shape[:2]} and {second.shape[:2]}")
        h0, w0 = first.shape[:2]
        if round(h0 * self.width_px / w0) < self.MIN_ROWS:
            return None
        with self._lock:
            if self._derainer is None:
                from ..derain.infer import Derainer
                from ..threads import thread_limit

                threads = self.threads or min(SCORE_THREADS, thread_limit() or SCORE_THREADS)
                # layers as the cue's lines were set on (session 22): a dark frame's
                # lifted layer would carry its noise at daylight strength
                self._derainer = Derainer(
                    self.model, threads=threads, lazy=True, device="cpu", lift_dark=False
                )
            if self._flow is None:
                self._flow = cv2.DISOpticalFlow_create(self.FLOW_PRESETS[self.flow])
            ra, ga = self._layer_and_grey(first)
            rb, gb = self._layer_and_grey(second)
            try:
                flow = self._flow.calc(ga, gb, None)
            except cv2.error:
                # DIS refuses some shapes; its object is not safe to reuse after that
                self._flow = None
                return None
            gx, gy = self._grid(ga.shape)
        warped = cv2.remap(rb, gx + flow[..., 0], gy + flow[..., 1], cv2.INTER_LINEAR)
        m = self.MARGIN_PX
        return (
            np.ascontiguousarray(ra[m:-m, m:-m], np.float32),
            np.ascontiguousarray(warped[m:-m, m:-m], np.float32),
        )

    def __call__(self, first: np.ndarray, second: np.ndarray) -> float:
        """P(rain) of a pair of consecutive frames: the rain layers do not correlate
        (:meth:`correlation`), and what changed between them is streak-like
        (:meth:`structure`); the lesser of the two. The correlation alone read a night
        camera's fresh sensor noise as fresh rain (an outside review's dark H.264 clips: 59
        of 60 dry frames derained), and the structure tells them apart."""
        return self.probability(*self.cues(first, second))


def _sigmoid(z: float) -> float:
    return float(1.0 / (1.0 + np.exp(-np.clip(z, -50, 50))))


def _correlation(x: np.ndarray, y: np.ndarray) -> float:
    x = x.astype(np.float64) - x.mean()
    y = y.astype(np.float64) - y.mean()
    denom = float(np.sqrt((x * x).sum() * (y * y).sum()))
    # a blank pair (no layer at all) is a static scene, not rain
    return float((x * y).sum() / denom) if denom > 1e-12 else 1.0


def _low_share(d: np.ndarray, sigma_px: float) -> float:
    """Share of ``d``'s variance that a Gaussian blur of ``sigma_px`` keeps (white noise
    keeps about 1 / (4 pi sigma^2) of it; a thin line much more)."""
    var = float(d.var())
    return float(cv2.GaussianBlur(d, (0, 0), sigma_px).var() / var) if var > 1e-12 else 0.0


def bundled_rain_net() -> Path | None:
    p = Path(str(resources.files("clearlane") / "data" / "rain_net.onnx"))
    return p if p.is_file() else None


def default_scorer() -> RainNetScorer | RainScorer:
    """The learned score where it ships, else the logistic one over the six cues."""
    return RainNetScorer.load() if bundled_rain_net() is not None else RainScorer.load()


class RainGate:
    """The ``auto`` decision for a stream: derain this frame or not.

    Scores the first frame and then every ``every``-th frame, and switches on above ``on``
    and off below ``off`` (hysteresis), so a borderline clip does not flicker between
    derained and raw frames. ``every=1`` scores every frame (unrelated images).

    With ``lag`` > 0 the score of frame k (after the first) runs on a worker thread while
    frames k .. k + lag - 1 are processed, and takes effect at frame k + lag: OpenCV
    releases the GIL, so on a machine with a spare core the score costs the stream almost
    nothing, and the decision is still the same for every run (it waits for the score at
    frame k + lag if it is not ready).

    With a ``flicker`` cue (:class:`RainFlicker`) and ``every`` > 2, a scored frame that
    the single-frame score calls dry but not surely dry (P(rain) from the cue's
    ``min_score`` up to the threshold) is looked at again with the next frame: its score
    takes effect at that next frame (or ``lag`` frames after it) as the larger of the
    two. (The first frame of a clip decides at once, and again with its pair.) Faint real
    rain that one frame does not show is then caught by its flicker. A next frame of
    another size keeps the single score.

    Attributes:
        last_score: the most recent probability (None before the first frame).
        rainy: the current decision.
        worked: whether the last call ran the score or the flicker on the caller's
            thread (a doubtful frame's score runs there but takes effect at the next).
    """

    def __init__(
        self,
        scorer: RainScorer | RainNetScorer | None = None,
        *,
        every: int = 10,
        on: float = 0.6,
        off: float = 0.4,
        lag: int = 0,
        flicker: RainFlicker | None = None,
    ) -> None:
        if not 0 <= off <= on <= 1:
            raise ClearlaneError(f"rain gate thresholds need 0 <= off <= on <= 1 (got {off}, {on})")
        self.scorer = scorer or default_scorer()
        self.every = max(1, int(every))
        self.on, self.off = on, off
        self.lag = max(0, int(lag))
        self._flicker = flicker
        self._pool = None
        self.reset()

    @property
    def flicker(self) -> RainFlicker | None:
        """The flicker cue, or None where it cannot apply: unrelated images (``every`` 1,
        also when a caller sets it after construction) have no next frame, and a pair
        must settle before the next scored frame."""
        return self._flicker if self.every > 2 else None

    def reset(self) -> None:
        self._count = 0
        self._pending: tuple[int, Future] | None = None  # (frame it applies at, score)
        self._held: tuple[int, np.ndarray, float | None] | None = None  # (frame, it, score)
        self.worked = False
        self.last_score: float | None = None
        self.rainy = False

    def _decide(self, score: float, first: bool) -> None:
        self.last_score = score
        if first:
            self.rainy = score >= self.scorer.threshold
        elif self.rainy and score < self.off:
            self.rainy = False
        elif not self.rainy and score > self.on:
            self.rainy = True

    def __call__(self, image: np.ndarray) -> tuple[bool, float | None]:
        """(derain this frame?, the score if one took effect at this frame else None).

        ``image`` must not be modified before the score that reads it takes effect.
        """
        scored = None
        n = self._count
        self.worked = False
        if self._pending is not None and self._pending[0] == n:
            scored = self._pending[1].result()
            self._pending = None
            self._decide(scored, first=False)
        held, self._held = self._held, None
        if held is not None:  # the frame after a doubtful one: the pair's flicker
            m, previous, score = held
            lag = max(0, min(self.lag, self.every - 2))
            if m == 0 or lag == 0:
                self.worked = True
                scored = self.pair_score(previous, image, score)
                self._decide(scored, first=m == 0)
            else:
                self._pending = (n + lag, self._submit(self.pair_score, previous, image, None))
        if n % self.every == 0:
            lag = min(self.lag, self.every - 1)
            if n == 0 or lag == 0:
                self.worked = True
                single = self.scorer(image)
                doubtful = self.doubtful(single)
                if doubtful:
                    self._held = (n, image, single)
                if n == 0 or not doubtful:
                    # a doubtful score after the first frame waits for its pair: taken
                    # now and then raised, it would switch the network off for a frame
                    scored = single
                    self._decide(scored, first=n == 0)
            elif self.flicker is not None:
                self._held = (n, image, None)  # scored with its pair at the next frame
            else:
                self._pending = (n + lag, self._submit(self.scorer, image))
        self._count += 1
        return self.rainy, scored

    def _submit(self, fn, *args) -> Future:
        if self._pool is None:
            self._pool = ThreadPoolExecutor(1, thread_name_prefix="rain-score")
        return self._pool.submit(fn, *args)

    def doubtful(self, score: float) -> bool:
        """Whether a single-frame score is one the flicker is asked about."""
        f = self.flicker
        return f is not None and f.min_score <= score < self.scorer.threshold

    def pair_score(
        self, previous: np.ndarray, image: np.ndarray, score: float | None = None
    ) -> float:
        """The score of a frame (``score``, if already known) and the one after it: the
        single-frame score, or the flicker's where that is higher and the single one was
        doubtful. What a scored frame's decision takes; no state changes."""
        if score is None:
            score = self.scorer(previous)
        if not self.doubtful(score) or np.shape(previous)[:2] != np.shape(image)[:2]:
            return score
        return max(score, self.flicker(previous, image))
