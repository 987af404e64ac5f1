"""The one place the stages meet: frames -> (derain) -> detect -> track -> described lanes."""

from __future__ import annotations

import queue
import threading
from collections.abc import Iterable, Iterator
from concurrent.futures import Future
from dataclasses import dataclass, field, fields, replace

import cv2
import numpy as np

from .camera.profile import CameraProfile
from .derain.infer import DEFAULT_MODEL, HEAVY_RAIN_LEVELS, Derainer, exposure_gain
from .device import providers
from .errors import ClearlaneError
from .io.sources import Frame, check_bgr8
from .lanes.detectors import BasicDetector, ProgressiveDetector, describe
from .lanes.tracker import LaneTracker
from .rain.score import RainFlicker, RainGate
from .timing import StageTimer
from .types import Lanes, Origin

METHODS = ("progressive", "basic")
DERAIN_REGIONS = ("road", "full")
#: The narrowest "native" width deraining works from: the camera width (Udacity, TuSimple)
#: the default ``derain_scale`` was chosen at. Lane dashes in footage much smaller than
#: this, shrunk further, are as thin as the rain streaks the network removes.
DERAIN_REFERENCE_WIDTH_PX = 1280


class _Workers:
    """Daemon threads that run :meth:`LanePipeline.ahead`'s network jobs. Not a
    ``ThreadPoolExecutor``: its threads are joined at interpreter exit, so one stuck in a
    native call would keep an interrupted run from ever exiting; these are waited for a
    few seconds at most."""

    def __init__(self, n: int) -> None:
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._threads = [
            threading.Thread(target=self._work, name=f"clearlane-derain-{i}", daemon=True)
            for i in range(n)
        ]
        for t in self._threads:
            t.start()

    def _work(self) -> None:
        while (item := self._jobs.get()) is not None:
            future, fn, args, kw = item
            if future.set_running_or_notify_cancel():  # False: cancelled while queued
                try:
                    future.set_result(fn(*args, **kw))
                except BaseException as e:  # the caller's result() raises it
                    future.set_exception(e)

    def submit(self, fn, *args, **kw) -> Future:
        future: Future = Future()
        self._jobs.put((future, fn, args, kw))
        return future

    def close(self, timeout_s: float = 5.0) -> None:
        for _ in self._threads:
            self._jobs.put(None)
        for t in self._threads:
            t.join(timeout_s)


@dataclass(frozen=True)
class Prepared:
    """A frame's stages before detection (:meth:`LanePipeline.prepare`).

    Attributes:
        rain_score: ``auto``'s score when this frame was scored, else None.
        derained: the (H, W, 3) uint8 BGR frame with its road box derained, or None.
        timings_ms: ``rain_score`` and ``derain`` stage times, ms.
    """

    rain_score: float | None
    derained: np.ndarray | None
    timings_ms: dict[str, float]


@dataclass(frozen=True)
class FrameResult:
    """What :meth:`LanePipeline.run` yields per frame.

    Attributes:
        frame: the decoded input frame.
        lanes: the lane result (with ``rain_score`` / ``derained`` / ``derain_ran`` and
            per-stage timings).
        derained_image: the (H, W, 3) uint8 BGR image the detector read when its derained
            lanes were kept (only its road box differs from the input with
            ``region="road"``), else None.
    """

    frame: Frame
    lanes: Lanes
    derained_image: np.ndarray | None = None


def derain_box(
    derainer: Derainer,
    image: np.ndarray,
    box: tuple[int, int, int, int] | None = None,
    *,
    scale: float = 1.0,
) -> np.ndarray:
    """Derain the ``box`` (x0, y0, x1, y1) of a BGR frame, the rest copied unchanged.

    With ``scale`` != 1 the network runs on the box resized by ``scale`` and the rain layer
    it removes (input - output, Eq. 9) is resized back and subtracted at full size. Below 1
    it saves time: the bird's-eye view samples the road coarser than the camera does. Above
    1 it brings a downscaled frame back to the pixel scale the network was trained at. A
    dark frame's box is brightened for the network by the whole frame's
    :func:`~clearlane.derain.infer.exposure_gain`.
    """
    x0, y0, x1, y1 = box if box is not None else (0, 0, image.shape[1], image.shape[0])
    crop = np.ascontiguousarray(image[y0:y1, x0:x1])
    h, w = crop.shape[:2]
    gain = exposure_gain(image) if derainer.lift_dark else 1.0
    if abs(scale - 1.0) < 1e-3:
        rain = derainer.rain_layer(crop, gain=gain)
    else:
        size = (max(8, round(w * scale)), max(8, round(h * scale)))
        down = cv2.INTER_AREA
        resized = cv2.resize(crop, size, interpolation=down if scale < 1 else cv2.INTER_LINEAR)
        rain = derainer.rain_layer(resized, gain=gain)
        rain = cv2.resize(rain, (w, h), interpolation=cv2.INTER_LINEAR if scale < 1 else down)
    # saturating, rounding uint8 result in one pass
    clean = cv2.addWeighted(crop, 1.0, rain, -255.0, 0.0, dtype=cv2.CV_8U)
    out = image.copy()
    out[y0:y1, x0:x1] = clean
    return out


@dataclass
class LanePipeline:
    """Lane detection for a stream of frames from one camera.

    Args:
        camera: a profile, or a bundled profile's name / a profile file. Frames of another
            size with the same aspect ratio use the profile scaled exactly.
        method: ``progressive`` (Sect. 3.2) or ``basic`` (Sect. 3.1).
        track: Kalman tracking with band search around the prediction (Sect. 3.2.6); off,
            every frame is searched from scratch and reported as measured. Tracking
            assumes consecutive frames: for unrelated images pass False (or ``reset()``).
        detector_options: keyword options for the detector class.
        derain: None / ``"none"`` (detect the frames as they are), a model (bundled name,
            ``.onnx`` path or a :class:`Derainer`) to derain every frame first, or
            ``"auto"``: derain only frames a :class:`RainGate` calls rainy.
        derain_model: the model ``"auto"`` uses.
        device: where the network runs: ``auto``, ``cpu`` or ``cuda`` (see
            :func:`clearlane.device.providers`).
        derain_heavy_pass: the network first runs on a half-size copy, and where that
            finds heavy rain takes it out before the full pass
            (:data:`~clearlane.derain.infer.HEAVY_RAIN_LEVELS`). On our own frames, heavy
            texture rain: ego accuracy 0.773 -> 0.835 with ``rrbc_fast_s2`` (0.4-scale
            frames 0.795 -> 0.849), clean frames unchanged. Each frame is asked on its own;
            that costs a dry frame a quarter to a third more network time. So None (the
            default) turns it on for ``"auto"``, which derains only frames the rain score
            calls rainy, and off for a model named in ``derain`` (every frame, rainy or
            not); True or False decide for both. A :class:`Derainer` passed as ``derain``
            keeps its own setting.
        derain_region: ``"road"`` derains only the box the bird's-eye view reads,
            ``"full"`` the whole frame.
        derain_scale: run the network at this fraction of the camera's native resolution
            (the profile's image size, but never below :data:`DERAIN_REFERENCE_WIDTH_PX`
            wide; see :func:`derain_box`). 0.7 by default: in heavy
            rain it wins back more of the lost accuracy than 1.0 (TuSimple 0.68 against
            0.43 of the loss, Udacity 0.76 against 0.72; 0.5 is close: 0.67 and 0.84), at
            twice the speed of 1.0. A frame smaller than the profile, say TuSimple's
            0.4-scale copies, is enlarged towards it: at 0.4 scale lane dashes are as thin
            as rain streaks (with the earlier weights, TuSimple clean ego accuracy was
            0.949 derained at x0.7 of native and 0.911 at x0.28, 0.7 of the frame's size).
            A view set up by ``--camera auto`` has the footage's own size as its native
            one, so small footage is enlarged by the reference width instead: on the
            0.4-scale TuSimple frames in texture rain it had been derained at 358 px wide.
        rain_lag: with N > 0, a score after a clip's first runs on a worker thread and
            takes effect N frames later (see :class:`RainGate`); 0 (default) scores in
            line. On two cores the worker costs the main thread more than the score
            itself (12 against 6.5 ms on the frames around it, at 450 frames/s: both
            cores already run OpenCV's threads); it is meant for machines with cores to spare.
        cameras: profiles for frame sizes, (width, height) -> :class:`CameraProfile`, used
            before ``camera`` for frames of those sizes: a folder or label file that mixes
            cameras, each size with its own view (``--camera auto`` sets them up).
        no_view: (width, height) -> why, for frame sizes no view could be set up for (in
            a folder or label file that mixes cameras): their frames get no lanes, with the
            reason as their status, instead of stopping the run.
        rain_flicker: ``auto`` looks again, with the next frame, at a scored frame the
            single-frame score finds doubtful (:class:`~clearlane.rain.score.RainFlicker`):
            faint real rain flickers between frames, a dry scene's texture does not. It
            costs two passes of the fast network at 640 px on doubtful frames only. It
            holds for video of :attr:`RainFlicker.MIN_FPS
            <clearlane.rain.score.RainFlicker.MIN_FPS>` frames/s or more (``run`` turns it
            off below); pass False for slower footage.
        derain_check: ``auto`` also detects on the raw frame when it derains, and keeps
            the more confident of the two results (``Lanes.derained`` says which won): the
            rain score calls some clean frames rainy, and deraining a clean frame can thin
            its dashes.
        rain_every: ``auto`` scores every N-th frame (1 for unrelated images). The learned
            score costs about 18 ms per 1280x720 frame on two cores, so every 240th frame
            (10 s of 24 fps video; rain does not come and go faster) keeps it near 5 % of
            the time of dry video detected at 450-480 frames/s (every 120th measured
            9.2-10.9 %).

    Example:
        >>> pipe = LanePipeline("udacity")                          # doctest: +SKIP
        >>> for r in pipe.run(iter_frames("clip.mp4")):              # doctest: +SKIP
        ...     print(r.lanes.offset_m)
        >>> rainy = LanePipeline("udacity", derain="auto")           # doctest: +SKIP
    """

    camera: CameraProfile | str = "udacity"
    method: str = "progressive"
    track: bool = True
    detector_options: dict = field(default_factory=dict)
    derain: str | Derainer | None = None
    derain_model: str = DEFAULT_MODEL
    device: str = "auto"
    derain_region: str = "road"
    derain_scale: float = 0.7
    derain_heavy_pass: bool | None = None
    rain_every: int = 240
    rain_lag: int = 0
    rain_flicker: bool = True
    cameras: dict = field(default_factory=dict)
    derain_check: bool = True
    no_view: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ClearlaneError(f"unknown method '{self.method}'; use one of {', '.join(METHODS)}")
        if self.derain_region not in DERAIN_REGIONS:
            raise ClearlaneError(
                f"unknown derain region '{self.derain_region}'; use {' or '.join(DERAIN_REGIONS)}"
            )
        if not 0.1 <= self.derain_scale <= 1.0:
            raise ClearlaneError(f"derain scale {self.derain_scale}: use a value in 0.1..1")
        if not isinstance(self.rain_every, int) or self.rain_every < 1:
            raise ClearlaneError(f"--rain-every {self.rain_every}: score every N >= 1 frames")
        if not isinstance(self.camera, CameraProfile):
            self.camera = CameraProfile.load(self.camera)
        cls = ProgressiveDetector if self.method == "progressive" else BasicDetector
        known = {f.name for f in fields(cls) if f.init} - {"profile"}
        unknown = sorted(set(self.detector_options) - known)
        if unknown:  # said now, not as a TypeError at the first frame
            raise ClearlaneError(
                f"detector_options: {', '.join(map(repr, unknown))} not options of the "
                f"{self.method} detector (it takes {', '.join(sorted(known))})"
            )
        self.rain_gate: RainGate | None = None
        self.derainer: Derainer | None = None
        heavy_pass = (
            self.derain == "auto" if self.derain_heavy_pass is None else self.derain_heavy_pass
        )
        levels = HEAVY_RAIN_LEVELS if heavy_pass else None
        if isinstance(self.derain, Derainer):
            self.derainer = self.derain
        elif self.derain == "auto":
            self.derainer = Derainer(
                self.derain_model, lazy=True, device=self.device, heavy_rain_levels=levels
            )
            flicker = RainFlicker() if self.rain_flicker else None
            self.rain_gate = RainGate(every=self.rain_every, lag=self.rain_lag, flicker=flicker)
        elif self.derain not in (None, "none", ""):
            self.derainer = Derainer(self.derain, device=self.device, heavy_rain_levels=levels)
        self._boxes: dict[tuple[int, int], tuple[int, int, int, int]] = {}
        self._lock = threading.RLock()
        self._net: Derainer | None = None  # ahead()'s copy of the derainer
        self._detectors: dict[tuple[int, int], ProgressiveDetector | BasicDetector] = {}
        self._size: tuple[int, int] | None = None
        self.tracker: LaneTracker | None = None
        self._beyond_phase = 0
        self._last_stamp: int | None = None
        self._gaps: list[int] = []
        self._next_index = 0  # what process() numbers a frame given without its index

    def detector_for(self, size: tuple[int, int], *, source: str = "frame"):
        """The detector for frames of ``size`` (built once per size; maps are cached)."""
        with self._lock:  # :meth:`ahead`'s worker may ask for it too
            if size not in self._detectors:
                profile = self.cameras.get(size)
                if profile is None:
                    profile = self.camera.for_image_size(size, source=source)
                self._detectors[size] = self.new_detector(profile)
            return self._detectors[size]

    def new_detector(self, profile: CameraProfile):
        """A detector as this pipeline's (its method and options) for ``profile``, not
        kept: :mod:`clearlane.runner` weighs a view set up again against the one in force
        with it."""
        cls = ProgressiveDetector if self.method == "progressive" else BasicDetector
        return cls(profile, **self.detector_options)

    def set_camera(self, camera: CameraProfile | str) -> None:
        """Detect with another profile from the next frame on (``--camera auto`` re-estimates
        its view when the old one stops fitting); the track starts over."""
        self.camera = camera if isinstance(camera, CameraProfile) else CameraProfile.load(camera)
        with self._lock:  # a derain worker may be reading the road box
            self._detectors.clear()
            self._boxes.clear()
        self._size = None  # the tracker is rebuilt for the new view on the next frame

    def cut(self) -> None:
        """A scene cut inside one stream (:class:`~clearlane.camera.auto.SceneCuts`):
        forget the track, whose lanes were another road's. The rain decision stays; the
        score looks again on its cadence."""
        if self.tracker is not None:
            self.tracker.reset()

    def reset(self) -> None:
        """Forget the track and the rain decision (call between unrelated clips;
        :func:`~clearlane.runner.run_to_outputs` does, for each input)."""
        self._next_index = 0
        if self.tracker is not None:
            self.tracker.reset()
        if self.rain_gate is not None:
            self.rain_gate.reset()
        self._last_stamp, self._gaps = None, []

    def road_box(self, size: tuple[int, int]) -> tuple[int, int, int, int]:
        """The image box the detector reads at frame ``size`` (whole frame for ``full`` or
        the basic detector, whose region of interest is the profile's road too)."""
        with self._lock:
            if size not in self._boxes:
                det = self.detector_for(size)
                mapper = getattr(det, "mapper", None)
                if self.derain_region == "full" or mapper is None:
                    self._boxes[size] = (0, 0, *size)
                else:
                    margin = self.derainer.margin_px if self.derainer else 0
                    self._boxes[size] = mapper.source_box(margin_px=margin)
            return self._boxes[size]

    def process(
        self, image: np.ndarray, frame_index: int | None = None, *, source: str = "frame"
    ) -> Lanes:
        """Lanes of one (H, W, 3) uint8 BGR frame, tracked against the previous ones.
        ``frame_index`` None: the one after the frame given last (0 after :meth:`reset`)."""
        if frame_index is None:
            frame_index = self._next_index
        lanes = self.process_frame(image, frame_index, source=source)[0]
        self._next_index = frame_index + 1  # a frame refused is not counted
        return lanes

    def steps(self, stamp_ns: int | None) -> float:
        """Frame intervals since the previous frame, from the stamps: 1 without stamps,
        about 2 after a dropped message. The interval is the median of recent gaps; a
        stamp that goes back counts as 1."""
        if stamp_ns is None:
            return 1.0
        last = self._last_stamp
        if last is None or stamp_ns <= last:
            self._last_stamp = stamp_ns if last is None else last
            return 1.0
        self._last_stamp = stamp_ns
        gap = stamp_ns - last
        nominal = float(np.median(self._gaps)) if self._gaps else float(gap)
        self._gaps = [*self._gaps[-30:], gap]
        return max(1.0, gap / nominal)

    def prepare(self, image: np.ndarray, *, source: str = "frame") -> Prepared:
        """The stages before detection, in frame order: the rain score (``auto``) and the
        network. Separate so that :meth:`ahead` can run them for the next frames while the
        detector, the drawing and the encoder work on this one."""
        rainy, score, ms = self._gate(image)
        derained = self._derain(image, self.derainer, ms, source=source) if rainy else None
        return Prepared(score, derained, ms)

    def _gate(self, image: np.ndarray) -> tuple[bool, float | None, dict]:
        """(derain this frame?, its rain score or None, stage times): stateful, so it runs
        in frame order."""
        if self.derainer is None or (image.shape[1], image.shape[0]) in self.no_view:
            return False, None, {}
        if self.rain_gate is None:
            return True, None, {}
        pre = StageTimer()
        with pre("rain_score"):
            rainy, score = self.rain_gate(image)
        if score is None and not self.rain_gate.worked:  # no stage ran on this thread
            del pre.ms["rain_score"]
        return rainy, score, pre.ms

    def _derain(
        self, image: np.ndarray, derainer: Derainer, ms: dict, *, source: str
    ) -> np.ndarray:
        size = (image.shape[1], image.shape[0])
        self.detector_for(size, source=source)  # a frame of a refused size says so
        camera = self.cameras.get(size, self.camera)  # its native size, not the frame's
        native_px = max(camera.image_size[0], DERAIN_REFERENCE_WIDTH_PX)
        native = self.derain_scale * native_px / size[0]
        t = StageTimer()
        with t("derain"):
            out = derain_box(derainer, image, self.road_box(size), scale=min(native, 4.0))
        ms.update(t.ms)
        return out

    def ahead(
        self, frames: Iterable[Frame], *, buffer: int = 2, label: str | None = None
    ) -> Iterator[tuple[Frame, Prepared | None]]:
        """``(frame, prepared)`` in order, the network running on worker threads for up
        to ``buffer`` frames beyond the one handed out (onnxruntime releases the GIL): in
        a video run with a derainer the network overlaps the detector, the drawing and the
        encoder. The frames are read and the rain gate asked on the caller's thread, in
        order; only the network's runs go to the workers. With two or more cores two
        frames are derained side by side, each session on half the cores: on two cores,
        two one-thread runs cost less CPU than one two-thread run (see docs/benchmarks.md).
        Without a derainer, or under a one-thread budget, ``prepared`` is None
        (``process_frame`` prepares in line). ``label`` prefixes the frames' names in
        errors (the input's path).
        """
        from collections import deque

        from .threads import thread_limit, usable_cores

        limit = thread_limit()
        if self.derainer is None or limit == 1:
            yield from ((f, None) for f in frames)
            return
        cores = limit or usable_cores()
        workers = min(2, cores)
        net = self._ahead_net(max(1, cores // workers))
        pending: deque = deque()
        pool = _Workers(workers)

        def done() -> tuple[Frame, Prepared]:
            f, score, job, ms = pending.popleft()
            return f, Prepared(score, job.result() if job is not None else None, ms)

        it = iter(frames)
        try:
            while True:
                try:
                    f = next(it)
                except StopIteration:
                    break
                except Exception:
                    # the input broke off (a cut file): the frames read before it still
                    # come out, then the error (they were dropped: a 10-frame cut kept 8)
                    while pending:
                        yield done()
                    raise
                name = f"{label}: {f.name}" if label else f.name
                rainy, score, ms = self._gate(f.image)
                job = pool.submit(self._derain, f.image, net, ms, source=name) if rainy else None
                pending.append((f, score, job, ms))
                if len(pending) > buffer:
                    yield done()
            while pending:
                yield done()
        finally:
            for *_, job, _ in pending:
                if job is not None:
                    job.cancel()
            pool.close()

    def _ahead_net(self, threads: int) -> Derainer:
        """The derainer :meth:`ahead`'s workers share: the pipeline's own on a GPU (one
        session there), else a copy on ``threads`` intra-op threads (kept for the next
        clip, and what :attr:`derain_device` reports)."""
        net = self.derainer
        if net is None or "CUDAExecutionProvider" in providers(net.device):
            return net
        if self._net is None or self._net.threads != threads:
            self._net = net.with_threads(threads)
        return self._net

    @property
    def derain_device(self) -> str | None:
        """``cuda`` or ``cpu`` where the network ran, None when it never ran."""
        for net in (self._net, self.derainer):
            if net is not None and net.device_used is not None:
                return net.device_used
        return None

    def process_frame(
        self,
        image: np.ndarray,
        frame_index: int = 0,
        *,
        source: str = "frame",
        stamp_ns: int | None = None,
        prepared: Prepared | None = None,
    ) -> tuple[Lanes, np.ndarray | None]:
        """(lanes, the derained image or None) of one (H, W, 3) uint8 BGR frame.

        ``stamp_ns``, when the frames have times (video, robot logs), makes tracking use the
        real gaps between frames: see :meth:`steps` and :meth:`LaneTracker.update`.
        ``prepared``: this frame's :meth:`prepare` when it already ran (:meth:`ahead`).

        Raises:
            ClearlaneError: an array that is not (H, W, 3) uint8 (a grey frame raised
                numpy's IndexError from deep in the detector).
        """
        check_bgr8(image, source=source)
        steps = self.steps(stamp_ns)
        size = (image.shape[1], image.shape[0])
        if size in self.no_view:
            why = f"no view for {size[0]}x{size[1]} frames: {self.no_view[size]}"
            return Lanes(frame_index, None, None, Origin.NONE, status=why), None
        det = self.detector_for(size, source=source)
        if size != self._size:
            self._size = size
            # the tracker checks its pairs as the detector does (--lane-width scales both)
            check = getattr(det, "pair_check", None)
            kw = {"pair_check": check} if check is not None else {}
            self.tracker = LaneTracker(det.view, **kw) if self.track else None
        pre, t = StageTimer(), StageTimer()
        if prepared is None:
            prepared = self.prepare(image, source=source)
        score, derained, pre_ms = prepared.rain_score, prepared.derained, prepared.timings_ms
        tracked = self.tracker is not None and self.method == "progressive"
        prior = self.tracker.prior(steps) if tracked else None
        # tracked, the lines beyond the pair are measured every n-th frame (their priors
        # are built only for those frames)
        every = getattr(getattr(det, "neighbours", None), "tracked_every", 1)
        self._beyond_phase = (self._beyond_phase + 1) % every if prior is not None else 0
        search_beyond = self._beyond_phase == 0
        beyond = self.tracker.neighbour_priors() if prior is not None and search_beyond else None
        lanes = det(
            derained if derained is not None else image,
            prior=prior,
            neighbour_priors=beyond,
            search_neighbours=search_beyond,
            frame_index=frame_index,
        )
        ran = derained is not None
        if derained is not None and self.rain_gate is not None and self.derain_check:
            # the score errs both ways; detection costs a few ms against the network's tens,
            # so auto also reads the raw frame and keeps whichever lanes are more confident
            with pre("derain_check"):
                raw = det(
                    image,
                    prior=prior,
                    neighbour_priors=beyond,
                    search_neighbours=search_beyond,
                    frame_index=frame_index,
                )
            if raw.confidence > lanes.confidence:
                lanes, derained = raw, None
        with t("track"):
            if self.tracker is not None:
                lanes = self.tracker.update(lanes, steps, neighbours_measured=search_beyond)
        with t("describe"):
            lanes = describe(lanes, det.mapper)
        lanes = replace(
            lanes,
            timings_ms={**pre_ms, **pre.ms, **lanes.timings_ms, **t.ms},
            rain_score=score,
            derained=derained is not None,
            derain_ran=ran,
        )
        return lanes, derained

    def run(self, frames: Iterable[Frame | np.ndarray]) -> Iterator[FrameResult]:
        """Generator of :class:`FrameResult` in frame order (with a derainer, the network
        runs a frame ahead: :meth:`ahead`). ``frames``: :class:`Frame` objects
        (:func:`~clearlane.io.sources.iter_frames`), or bare (H, W, 3) uint8 BGR arrays,
        numbered from 0 in the order given and without times.

        The track and the rain decision go on from the frames given before (one stream
        given in parts): call :meth:`reset` first for another clip."""
        framed = (
            f if isinstance(f, Frame) else Frame(i, f, f"frame_{i:06d}")
            for i, f in enumerate(frames)
        )
        for frame, prepared in self.ahead(framed):
            lanes, derained = self.process_frame(
                frame.image,
                frame.index,
                source=frame.name,
                stamp_ns=frame.stamp_ns,
                prepared=prepared,
            )
            yield FrameResult(frame, lanes, derained)
