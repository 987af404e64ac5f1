"""The one place the stages meet: frames -> detect -> track -> described lanes."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, replace

import numpy as np

from .camera.profile import CameraProfile
from .errors import ClearlaneError
from .io.sources import Frame
from .lanes.detectors import HoughDetector, ProgressiveDetector, describe
from .lanes.tracker import LaneTracker
from .timing import StageTimer
from .types import Lanes

METHODS = ("progressive", "basic")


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

    Example:
        >>> pipe = LanePipeline("udacity")                          # doctest: +SKIP
        >>> for frame, lanes in pipe.run(iter_frames("clip.mp4")):   # doctest: +SKIP
        ...     print(lanes.offset_m)
    """

    camera: CameraProfile | str = "udacity"
    method: str = "progressive"
    track: bool = True
    detector_options: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ClearlaneError(f"unknown method '{self.method}'; use one of {', '.join(METHODS)}")
        if not isinstance(self.camera, CameraProfile):
            self.camera = CameraProfile.load(self.camera)
        self._detectors: dict[tuple[int, int], ProgressiveDetector | HoughDetector] = {}
        self._size: tuple[int, int] | None = None
        self.tracker: LaneTracker | None = None

    def detector_for(self, size: tuple[int, int], *, source: str = "frame"):
        """The detector for frames of ``size`` (built once per size; maps are cached)."""
        if size not in self._detectors:
            profile = self.camera.for_image_size(size, source=source)
            cls = ProgressiveDetector if self.method == "progressive" else HoughDetector
            self._detectors[size] = cls(profile, **self.detector_options)
        return self._detectors[size]

    def reset(self) -> None:
        """Forget the track (call between unrelated clips)."""
        if self.tracker is not None:
            self.tracker.reset()

    def process(self, image: np.ndarray, frame_index: int = 0, *, source: str = "frame") -> Lanes:
        """Lanes of one (H, W, 3) uint8 BGR frame, tracked against the previous ones."""
        size = (image.shape[1], image.shape[0])
        det = self.detector_for(size, source=source)
        if size != self._size:
            self._size = size
            self.tracker = LaneTracker(det.view) if self.track else None
        prior = self.tracker.prior() if (self.tracker and self.method == "progressive") else None
        lanes = det(image, prior=prior, frame_index=frame_index)
        t = StageTimer()
        with t("track"):
            if self.tracker is not None:
                lanes = self.tracker.update(lanes)
        with t("describe"):
            lanes = describe(lanes, det.mapper)
        return replace(lanes, timings_ms={**lanes.timings_ms, **t.ms})

    def run(self, frames: Iterable[Frame]) -> Iterator[tuple[Frame, Lanes]]:
        """Generator of (frame, lanes) in frame order."""
        for frame in frames:
            yield frame, self.process(frame.image, frame.index, source=frame.name)
