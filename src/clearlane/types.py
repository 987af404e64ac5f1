"""The shared vocabulary: every stage takes or returns these frozen dataclasses.

Coordinates: image pixels are (x, y) with y down; bird's-eye pixels likewise, row 0 being the
far end of the road patch and the last row the near end. A lane line is ``x = f(y)`` because
markings are near-vertical in the bird's-eye view (the chapter fits y = f(x), Eq. 30, in the
rotated frame; the roles are the same).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

#: The standard lane width: a 12 ft US highway lane. The metric scale and the detector's
#: expectations default to it.
LANE_WIDTH_M = 3.66


class Origin(StrEnum):
    """Where a frame's lanes came from."""

    SEARCH = "search"  # full histogram + sliding-window search
    PRIOR = "prior"  # band search around the tracker's prediction
    PREDICTED = "predicted"  # no usable measurement: the tracker coasted
    # a line beyond the ego pair not searched this frame (video searches them every n-th
    # frame), moved with the measured ego lane on its track since the last look saw it
    CARRIED = "carried"
    NONE = "none"  # nothing trusted


def quadratic(coeffs: np.ndarray, y: np.ndarray | float) -> np.ndarray:
    """``a y^2 + b y + c`` for ``coeffs = (a, b, c)``: Horner's rule as ``np.polyval``
    computes it (the same bits), without its per-call conversions (a few dozen calls a
    frame)."""
    a, b, c = coeffs
    return (a * y + b) * y + c


@dataclass(frozen=True)
class LaneFit:
    """A 2nd-order fit ``x = a*y**2 + b*y + c`` in bird's-eye pixels (chapter Sect. 3.2.5).

    Attributes:
        coeffs: (3,) float64, highest power first, as ``np.polyfit``.
        y_span_px: (y_min, y_max) rows that had support.
        support: number of marking pixels behind the fit.
        rmse_px: root-mean-square horizontal residual of those pixels.
    """

    coeffs: np.ndarray
    y_span_px: tuple[float, float]
    support: int
    rmse_px: float

    def x_at(self, y_px: np.ndarray | float) -> np.ndarray:
        """x (bird's-eye px) of the line at rows ``y_px``."""
        return quadratic(self.coeffs, y_px)

    def __bool__(self) -> bool:
        return True


@dataclass(frozen=True)
class FitFailure:
    """A fit that did not happen; falsy, and it says why (scikit-image's habit)."""

    reason: str
    support: int = 0

    def __bool__(self) -> bool:
        return False


@dataclass(frozen=True)
class LaneLine:
    """One lane line of a frame, ego or neighbouring, with its own trust.

    Attributes:
        index: place relative to the ego lane, left to right: -1 and +1 are the ego
            lane's left and right lines, -2 and +2 the next ones out, -3 and +3 the
            ones after (two lanes over).
        fit: the line in the ego bird's-eye view's pixels (columns may lie outside that
            view for neighbours: the same homography maps them).
        origin: measured by a search, by a band around a prediction, predicted only, or
            (a line beyond the ego pair) carried between the frames that search for it.
        confidence: 0..1 from support and residual, decayed each frame it is predicted or
            carried (see :class:`~clearlane.lanes.tracker.LaneTracker`).
        image_px: (N, 2) float32 polyline in input-image pixels, or None before
            :func:`~clearlane.lanes.detectors.describe`.
    """

    index: int
    fit: LaneFit
    origin: Origin
    confidence: float
    image_px: np.ndarray | None = None

    @property
    def support(self) -> int:
        """Marking pixels behind the fit (0 when predicted only)."""
        return self.fit.support

    @property
    def ego(self) -> bool:
        return abs(self.index) == 1


@dataclass(frozen=True)
class Lanes:
    """One frame's answer: what the detector, tracker, annotator and scorer exchange.

    Attributes:
        frame_index: 0-based index in the source.
        left, right: fits in bird's-eye pixels, or None when that side is not known.
        left_image, right_image: (N, 2) float32 polylines of the same lines in the input
            image's pixels (distortion applied back), or None.
        origin: how the fits were obtained.
        curvature_m: radius of curvature at the vehicle (mean of both sides), metres,
            unsigned; a straight road's is large (1e5-1e6), inf only for fits with no
            curvature at all (null in JSON), None without both lines.
        offset_m: signed offset of the camera from the lane centre, + when right of centre.
        width_m: lane width at the near end of the bird's-eye view, metres.
        confidence: 0..1; 0 when ``origin`` is NONE.
        timings_ms: wall time per stage for this frame.
        status: why the frame came out as it did (gate verdict, fit failures), for humans.
        rain_score: the P(rain) that took effect at this frame under ``--derain auto``,
            else None. A frame the single-frame score is unsure of is decided with the
            next one (the rain flicker of the pair), and the score lands on that next
            frame's record.
        derained: whether the lanes reported came from a derained frame.
        derain_ran: whether the network ran on this frame at all (``auto`` may then
            still keep the raw frame's lanes: ``derained`` False).
        neighbours: the lines beyond the ego pair that passed their checks (indices
            -3, -2, +2, +3), left to right; see :attr:`lines` for every line.
        plausible: False when both lines are known but fail the pair's sanity check
            (width, parallelism: ``status`` says which); they are kept, at half the
            confidence, since one bad width does not make both lines wrong.
        predicted_lines: ego lines (-1 left, +1 right) carried on the tracker's
            prediction this frame, no paint seen, while the other was measured: in
            :attr:`lines` their origin is PREDICTED (``origin`` is the measured line's).
    """

    frame_index: int
    left: LaneFit | None
    right: LaneFit | None
    origin: Origin
    curvature_m: float | None = None
    offset_m: float | None = None
    width_m: float | None = None
    confidence: float = 0.0
    left_image: np.ndarray | None = None
    right_image: np.ndarray | None = None
    timings_ms: Mapping[str, float] = field(default_factory=dict)
    status: str = ""
    rain_score: float | None = None
    derained: bool = False
    derain_ran: bool = False
    neighbours: tuple[LaneLine, ...] = ()
    plausible: bool = True
    predicted_lines: tuple[int, ...] = ()

    @property
    def lines(self) -> tuple[LaneLine, ...]:
        """Every known line, left to right: the neighbours and the ego pair (index -1/+1)."""
        ego = []
        for index, fit, poly in (
            (-1, self.left, self.left_image),
            (1, self.right, self.right_image),
        ):
            if fit is not None:
                conf = self.confidence if self.origin is not Origin.NONE else 0.0
                origin = Origin.PREDICTED if index in self.predicted_lines else self.origin
                ego.append(LaneLine(index, fit, origin, conf, poly))
        return tuple(sorted((*self.neighbours, *ego), key=lambda ln: ln.index))

    @property
    def found(self) -> bool:
        """Both lines known (measured or predicted)."""
        return self.left is not None and self.right is not None

    def to_record(self) -> dict:
        """A JSON-ready dict: one line of the ``--jsonl`` output."""

        def fit(f: LaneFit | None) -> dict | None:
            if f is None:
                return None
            return {
                "coeffs_bev": [float(v) for v in f.coeffs],
                "y_span_px": [float(v) for v in f.y_span_px],
                "support": int(f.support),
                "rmse_px": round(float(f.rmse_px), 3),
            }

        def poly(p: np.ndarray | None) -> list | None:
            # in float64: a float32 0.1 written out is 0.10000000149011612
            return None if p is None else np.round(np.asarray(p, np.float64), 1).tolist()

        def num(v: float | None, nd: int) -> float | None:
            return None if v is None or not np.isfinite(v) else round(float(v), nd)

        return {
            "frame": self.frame_index,
            "found": self.found,
            "plausible": self.plausible,
            "origin": self.origin.value,
            "confidence": round(float(self.confidence), 3),
            "curvature_m": num(self.curvature_m, 1),
            "offset_m": num(self.offset_m, 3),
            "width_m": num(self.width_m, 3),
            "left": fit(self.left),
            "right": fit(self.right),
            "left_image_px": poly(self.left_image),
            "right_image_px": poly(self.right_image),
            # with the polylines: the readers of the scalars skip what lies between
            "lines": [
                {
                    "index": ln.index,
                    "origin": ln.origin.value,
                    "confidence": round(float(ln.confidence), 3),
                    **fit(ln.fit),
                    "image_px": poly(ln.image_px),
                }
                for ln in self.lines
            ],
            "timings_ms": {k: round(v, 3) for k, v in self.timings_ms.items()},
            "status": self.status,
            "rain_score": num(self.rain_score, 3),
            "derained": self.derained,
            "derain_ran": self.derain_ran,
        }
