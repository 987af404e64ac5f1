"""Video tracking: Kalman-smoothed lines, a trusted prior for the next frame, coasting."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..camera.view import BirdsEyeView
from ..types import LaneFit, LaneLine, Lanes, Origin
from .geometry import PairCheckConfig, check_pair
from .kalman import LineKalman


class LaneTracker:
    """Takes each frame's detected :class:`Lanes` and returns the tracked ones.

    After a trusted frame (both sides measured and the pair passing the sanity gate),
    :meth:`prior` offers the prediction so the detector searches only a band around it.
    A side that is missing, or jumps more than ``max_jump_px`` from its prediction, coasts
    on the prediction; after ``max_coast`` frames without a trusted pair the lane is
    reported lost (origin NONE) and the filters restart. While the other side is measured,
    a side unseen is carried as predicted (:attr:`Lanes.predicted_lines`) for
    ``max_coast`` frames, then dropped until it is seen again: a line no frame shows is
    not reported for as long as its neighbour is.

    Lines beyond the ego pair (:attr:`Lanes.neighbours`) get a filter each, by index,
    gated the same way. On frames the detector does not search them they are ``carried``
    (confidence x 0.9 a frame); after a search that missed them, ``predicted`` (x 0.6 a
    frame, as the ego lines coast), and dropped once more than ``max_coast`` frames have
    passed since they were seen; all go with the ego lane, since they are searched from
    it. Their filters hold the line's offset from the ego line on its side (``x_line -
    x_ego`` as a quadratic), not its place: when the car drifts or the road bends, the ego
    lines, measured every frame, move the lines beyond with them, and the offset (about a
    lane width) barely changes between the frames that measure it.

    Args:
        view: the bird's-eye view the fits live in.
        pair_check: limits of the left/right sanity test.
        max_coast: frames to coast; more rides out longer dropouts but keeps showing a
            lane that may have gone.
        max_jump_px: innovation beyond which a measurement is treated as an outlier.
        q_px: Kalman process noise (px per frame).
    """

    def __init__(
        self,
        view: BirdsEyeView,
        *,
        pair_check: PairCheckConfig = PairCheckConfig(),
        max_coast: int = 5,
        max_jump_px: float = 45.0,
        q_px: float = 3.0,
    ) -> None:
        self.view = view
        self.pair_check = pair_check
        self.max_coast = max_coast
        self.max_jump_px = max_jump_px
        h = view.size_px[1]
        self._rows = (0.0, h / 2, h - 1.0)
        self._q_px = q_px
        self._filters = (LineKalman(self._rows, q_px=q_px), LineKalman(self._rows, q_px=q_px))
        self._neighbours: dict[int, _Track] = {}  # lines beyond the pair, by index
        self.reset()

    def reset(self) -> None:
        for f in self._filters:
            f.reset()
        self._neighbours.clear()
        self.coasting = 0
        self.unseen = [0, 0]  # frames each side went unmeasured while the other was seen
        self.trusted = False
        self._confidence = 0.0  # of the last measured frame: what coasting decays from

    def _current(self, i: int, like: LaneFit | None = None) -> LaneFit | None:
        """Side ``i``'s tracked line; over the rows, support and residual of this frame's
        measurement ``like`` where there is one (a measured line reported the whole view,
        and exports drew its quadratic far past the paint it was fitted on)."""
        f = self._filters[i]
        return self._fit(f, like) if f.initialised else None

    #: Beyond this many frame intervals since the last frame, the next one is searched
    #: afresh: the band around a prediction that old may miss the lines.
    MAX_PRIOR_STEPS = 2.5

    def prior(self, steps: float = 1.0) -> tuple[LaneFit, LaneFit] | None:
        """The predicted pair when the last frame was trusted and at most
        :attr:`MAX_PRIOR_STEPS` frame intervals ago, else None (search afresh)."""
        if not self.trusted or steps > self.MAX_PRIOR_STEPS:
            return None
        left, right = self._current(0), self._current(1)
        return None if left is None or right is None else (left, right)

    def neighbour_priors(self) -> dict[int, LaneFit]:
        """Predicted lines beyond the pair, by index, for the next frame's band search
        (empty unless :meth:`prior` offers the pair too)."""
        if not self.trusted:
            return {}
        ego = (self._current(0), self._current(1))
        return {
            i: self._fit(t.filter, base=ego[i > 0])
            for i, t in self._neighbours.items()
            if not t.missed
        }

    def _fit(
        self,
        f: LineKalman,
        like: LaneFit | None = None,
        *,
        base: LaneFit | None = None,
    ) -> LaneFit:
        """The filter's line (plus the line ``base`` it is an offset from) over the whole
        view, or over the rows, support and residual of the measurement ``like``."""
        coeffs = f.coeffs() if base is None else f.coeffs() + base.coeffs
        if like is not None:
            return LaneFit(coeffs, like.y_span_px, like.support, like.rmse_px)
        return LaneFit(coeffs, (0.0, float(self.view.size_px[1] - 1)), 0, 0.0)

    def _track_neighbours(
        self,
        lines: tuple[LaneLine, ...],
        steps: float,
        measured: bool,
        ego: tuple[LaneFit | None, LaneFit | None],
    ) -> tuple[LaneLine, ...]:
        """One frame of the lines beyond the pair: update, coast or drop each track.

        ``ego``: this frame's tracked (left, right), which the lines' offsets are from.
        ``measured`` False: the detector did not look this frame; a track whose last look
        saw it is carried (Origin.CARRIED), one whose last look missed it stays predicted.
        Either way the frames since it was seen count towards ``max_coast``, which drops
        it once a look has missed it."""
        gate = self.max_jump_px * float(np.sqrt(steps))
        seen = {}
        for ln in lines:
            base = ego[ln.index > 0]
            if base is None:
                continue
            offset = replace(ln.fit, coeffs=ln.fit.coeffs - base.coeffs)
            track = self._neighbours.get(ln.index)
            if track is None or track.filter.innovation_px(offset) <= gate:
                seen[ln.index] = ln, offset  # a jump coasts on the track rather than follow it
        out = []
        for index in sorted(set(self._neighbours) | set(seen)):
            base = ego[index > 0]
            if base is None:  # the ego line on its side is not known yet (or any more)
                self._neighbours.pop(index, None)
                continue
            track = self._neighbours.get(index)
            if track is None:
                track = self._neighbours[index] = _Track(LineKalman(self._rows, q_px=self._q_px))
            track.filter.predict(steps)
            if index in seen:
                ln, offset = seen[index]
                track.filter.update(offset)
                track.coasting, track.confidence, track.missed = 0, ln.confidence, False
                out.append(
                    LaneLine(
                        index, self._fit(track.filter, ln.fit, base=base), ln.origin, ln.confidence
                    )
                )
                continue
            # Counted in frames: one sighting carried over 4 searches of 4 frames each was
            # 20 frames' guess. Dropped only once a search missed it, though: a line seen
            # at every search is not dropped between them when the searches are further
            # apart than max_coast (dropped frames, a longer tracked_every).
            n = max(1, round(steps))
            track.coasting += n
            track.missed |= measured
            if track.missed and track.coasting > self.max_coast:
                del self._neighbours[index]
                continue
            track.confidence *= (PREDICTED_DECAY if track.missed else CARRIED_DECAY) ** n
            origin = Origin.PREDICTED if track.missed else Origin.CARRIED
            out.append(
                LaneLine(index, self._fit(track.filter, base=base), origin, track.confidence)
            )
        return tuple(out)

    def update(
        self, lanes: Lanes, steps: float = 1.0, *, neighbours_measured: bool = True
    ) -> Lanes:
        """Fold one frame's detection into the track; returns the tracked result.

        Args:
            neighbours_measured: False when the detector did not search beyond the pair
                this frame: those lines are then carried on their filters, not coasted.
            steps: frame intervals since the previous frame (from the stamps; 2 when one
                message was dropped). The prediction's uncertainty and the outlier gate
                widen with it, and coasting counts time, not messages.
        """
        steps = max(float(steps), 1.0)
        for f in self._filters:
            f.predict(steps)
        gate = self.max_jump_px * float(np.sqrt(steps))
        measured = [lanes.left, lanes.right]
        live = [f.initialised for f in self._filters]
        # a track lives on one side too: the other was dropped, unseen (see below)
        tracking = self.coasting == 0 and any(live)
        for i, fit in enumerate(measured):
            if fit is not None and tracking and live[i]:
                if self._filters[i].innovation_px(fit) > gate:
                    measured[i] = None
        pair_ok = (
            measured[0] is not None
            and measured[1] is not None
            and check_pair(measured[0], measured[1], self.view, self.pair_check).ok
        )
        confirms = any(m is not None and live[i] for i, m in enumerate(measured))
        if pair_ok or (tracking and confirms):
            # Either a clean pair, or one side confirms a live track: update what we have.
            # A side dropped earlier starts afresh only in a pair that passes the checks:
            # with no prediction to gate it, a lone fit may be any line.
            for i, fit in enumerate(measured):
                if fit is not None and not (live[i] or pair_ok):
                    measured[i] = None
                if measured[i] is not None:
                    self._filters[i].update(measured[i])
            self.coasting = 0
            for i, fit in enumerate(measured):
                self.unseen[i] = 0 if fit is not None else self.unseen[i] + max(1, round(steps))
                if self.unseen[i] > self.max_coast and self._filters[i].initialised:
                    self._filters[i].reset()  # searched for afresh, as a new line
        else:
            self.coasting += max(1, round(steps))
        if self.coasting > self.max_coast or not any(f.initialised for f in self._filters):
            self.reset()
            return replace(
                lanes,
                left=None,
                right=None,
                origin=Origin.NONE,
                confidence=0.0,
                neighbours=(),
                status=(lanes.status + " lane lost").strip(),
                plausible=True,  # no pair to judge
            )
        # a coasted frame's fits were not taken in: the predicted line has no rows of its own
        taken = (None, None) if self.coasting else measured
        left, right = self._current(0, taken[0]), self._current(1, taken[1])
        both = left is not None and right is not None
        verdict = check_pair(left, right, self.view, self.pair_check) if both else None
        sane = verdict is not None and verdict.ok
        self.trusted = pair_ok and sane
        status = lanes.status
        if verdict is not None and not sane and verdict.reason not in status:
            status = f"{status}; tracked pair: {verdict.reason}".lstrip("; ")
        if self.coasting:
            # decayed from the last measured frame's trust, as the lines beyond are: a
            # guess is never surer than the detection it comes from
            origin, conf = Origin.PREDICTED, self._confidence * 0.6**self.coasting
        else:
            origin = lanes.origin if lanes.origin is not Origin.NONE else Origin.PREDICTED
            n_meas = sum(m is not None for m in measured)
            conf = lanes.confidence * (1.0 if n_meas == 2 else 0.6)
            self._confidence = conf
        carried = (
            ()
            if self.coasting
            else tuple(
                index
                for index, fit, seen in ((-1, left, measured[0]), (1, right, measured[1]))
                if fit is not None and seen is None
            )
        )
        return replace(
            lanes,
            left=left,
            right=right,
            origin=origin,
            confidence=float(np.clip(conf, 0.0, 1.0)),
            neighbours=self._track_neighbours(
                lanes.neighbours, steps, neighbours_measured, (left, right)
            ),
            plausible=sane or not both,  # of the pair reported: the filtered one
            status=status,
            predicted_lines=carried,
        )


#: Confidence kept per frame by a line beyond carried between searches (its offset from
#: the measured ego line barely changes) and by one a search missed (as the ego lines coast).
CARRIED_DECAY, PREDICTED_DECAY = 0.9, 0.6


@dataclass
class _Track:
    """A line beyond the ego pair: its filter, frames since it was seen, whether a search
    since then missed it, and its trust (decayed each frame since it was seen)."""

    filter: LineKalman
    coasting: int = 0
    confidence: float = 0.0
    missed: bool = False
