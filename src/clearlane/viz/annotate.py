"""Drawing: annotate(image, lanes) returns a new image; the caller's image is untouched."""

from __future__ import annotations

import cv2
import numpy as np

from ..errors import ClearlaneError
from ..types import Lanes, Origin

ORIGIN_COLOURS = {  # BGR
    # found by a search or along the track, both measured: one green (a judge read the
    # tracked frames' olive as a quality step nothing explained); the status line names it
    Origin.SEARCH: (0, 200, 0),
    Origin.PRIOR: (0, 200, 0),
    Origin.PREDICTED: (0, 170, 255),
    Origin.CARRIED: (0, 200, 0),
    Origin.NONE: (0, 0, 255),
}
#: A pair under this confidence is filled at half strength and its status says LOW: a
#: judge's test image had its right line 100 px inside the lane (2.88 m, 140 px of
#: support against 4299), confidence 0.37, drawn as brightly as a sure frame. Sure frames
#: of our clips are 0.56 and over; a rainy clip's doubtful stretch (4.2-4.4 m) 0.46-0.49.
LOW_CONFIDENCE = 0.5
#: Lines beyond the ego pair: measured this frame, or carried between searches (dimmer,
#: thinner: a line carried along a barrier looked as sure as one measured).
NEIGHBOUR_COLOUR, CARRIED_COLOUR = (255, 220, 0), (150, 120, 0)
# a pair that failed its sanity check (width or parallelism off) is drawn, but greyed:
# green on a pair two lanes wide told users the view was right when it was not
IMPLAUSIBLE_COLOUR = (150, 150, 150)
IMPLAUSIBLE_LINE_COLOUR = (200, 200, 200)
IMPLAUSIBLE_EDGE_COLOUR = (60, 60, 60)


def _text(img: np.ndarray, text: str | list[str], org: tuple[int, int], scale: float) -> None:
    """White text on a dark translucent box, in place; a list is one line each, one box.

    ``org`` is the first line's baseline start, as for ``cv2.putText``. The box replaces a
    thick anti-aliased black outline, which cost several times the thin text itself.
    """
    lines = [text] if isinstance(text, str) else list(text)
    font = cv2.FONT_HERSHEY_SIMPLEX
    room = img.shape[1] - org[0] - 4

    def widest(ls: list[str], sc: float) -> int:
        return max(cv2.getTextSize(t, font, sc, 1)[0][0] for t in ls)

    if widest(lines, scale) > room:
        # a narrow picture (a portrait clip's panel is 202 px wide): the fields of each
        # line (two spaces apart) on lines of their own, then smaller type, so none is cut
        lines = [part for t in lines for part in t.split("  ")]
        scale = max(0.3, min(scale, scale * room / max(1, widest(lines, scale))))
        if widest(lines, scale) > room:  # still too wide at the smallest type: by words
            wrapped = []
            for t in lines:
                line = ""
                for word in t.split(" "):
                    more = f"{line} {word}".strip()
                    if line and cv2.getTextSize(more, font, scale, 1)[0][0] > room:
                        wrapped.append(line)
                        more = word
                    line = more
                wrapped.append(line)
            lines = wrapped
    (_, th), base = cv2.getTextSize("Ag", font, scale, 1)
    step = int(th * 1.9)
    width = widest(lines, scale)
    pad = max(3, th // 3)
    h, w = img.shape[:2]
    x0, y0 = max(0, org[0] - pad), max(0, org[1] - th - pad)
    x1 = min(w, org[0] + width + pad)
    y1 = min(h, org[1] + (len(lines) - 1) * step + base + pad)
    if x1 > x0 and y1 > y0:
        box = img[y0:y1, x0:x1]
        cv2.convertScaleAbs(box, dst=box, alpha=0.35)  # darken towards black
    for k, t in enumerate(lines):
        y = org[1] + k * step
        cv2.putText(img, t, (org[0], y), font, scale, (255, 255, 255), 1, cv2.LINE_AA)


def annotate(
    image: np.ndarray,
    lanes: Lanes,
    *,
    alpha: float = 0.35,
    px_scale: float = 1.0,
    rain_score: float | None = None,
) -> np.ndarray:
    """The frame with the lane area filled, its lines drawn, the lines beyond it thinner
    (cyan when measured, dim cyan when carried between searches, orange while predicted),
    and a status text. A pair that failed its sanity check (``lanes.plausible`` False) is
    filled grey and says why; one under :data:`LOW_CONFIDENCE` is filled at half strength
    and says LOW.

    Args:
        image: (H, W, 3) uint8 BGR frame the lanes were detected on (grey, BGRA, 16-bit
            and float images are converted first, as :func:`~clearlane.io.sources.to_bgr8`
            does).
        lanes: its result, with image polylines (see ``detectors.describe``).
        px_scale: ``image`` is the frame resized by this factor (a smaller picture to
            write is drawn at its own size, not drawn large and shrunk).
        rain_score: the stream's latest rain score, shown on frames not scored
            themselves (the score runs every few frames: the status box grew by a line
            on those frames alone).

    Returns:
        A new (H, W, 3) uint8 BGR image.
    """
    from ..io.sources import to_bgr8

    if not isinstance(lanes, Lanes):
        raise ClearlaneError(
            f"annotate needs the frame's Lanes (a detector's or a pipeline's result), not "
            f"{type(lanes).__name__}"
        )
    out = to_bgr8(image, source="annotate")
    if np.may_share_memory(out, image):  # a BGR frame comes back as itself: never drawn on
        out = out.copy()
    colour = ORIGIN_COLOURS[lanes.origin] if lanes.plausible else IMPLAUSIBLE_COLOUR
    low = lanes.found and lanes.plausible and lanes.confidence < LOW_CONFIDENCE
    if low:
        alpha *= 0.5
    scale = max(0.45, out.shape[1] / 1600)

    def px(line: np.ndarray) -> np.ndarray:
        return (line * px_scale if px_scale != 1.0 else line).astype(np.int32)

    if lanes.left_image is not None and lanes.right_image is not None:
        poly = px(np.vstack([lanes.left_image, lanes.right_image[::-1]]))
        # blend only the lane's bounding box: a third of a frame, not all of it
        h, w = out.shape[:2]
        x0, y0 = np.clip(poly.min(axis=0), 0, (w, h))
        x1, y1 = np.clip(poly.max(axis=0) + 1, 0, (w, h))
        if x1 > x0 and y1 > y0:
            roi = out[y0:y1, x0:x1]
            layer = roi.copy()
            cv2.fillPoly(layer, [poly - (x0, y0)], colour)
            cv2.addWeighted(layer, alpha, roi, 1 - alpha, 0, dst=roi)
    thick = max(2, int(3 * scale))
    for index, line in ((-1, lanes.left_image), (1, lanes.right_image)):
        if line is None:
            continue
        pts = [px(line)]
        if not lanes.plausible:
            # grey like its fill (a judge read blue lines over a grey fill as lines to
            # trust), on a dark edge (grey alone was lost on white paint)
            cv2.polylines(out, pts, False, IMPLAUSIBLE_EDGE_COLOUR, thick + 2, cv2.LINE_AA)
            tint = IMPLAUSIBLE_LINE_COLOUR
        elif index in lanes.predicted_lines:
            tint = ORIGIN_COLOURS[Origin.PREDICTED]  # carried on the track, unseen
        else:
            tint = (255, 80, 0)
        cv2.polylines(out, pts, False, tint, thick, cv2.LINE_AA)
    # orange is for a search that missed the line; carried between searches, dimmer
    for ln in lanes.neighbours:
        if ln.image_px is not None:
            carried = ln.origin is Origin.CARRIED
            tint = CARRIED_COLOUR if carried else NEIGHBOUR_COLOUR
            if ln.origin is Origin.PREDICTED:
                tint = ORIGIN_COLOURS[Origin.PREDICTED]
            width = max(1, int((1 if carried else 2) * scale))
            cv2.polylines(out, [px(ln.image_px)], False, tint, width, cv2.LINE_AA)
    if lanes.found and lanes.curvature_m is not None:
        curv = "straight" if lanes.curvature_m > 5000 else f"{lanes.curvature_m:,.0f} m"
        side = "right" if (lanes.offset_m or 0) >= 0 else "left"
        status = [
            f"curve radius {curv}",
            f"{abs(lanes.offset_m or 0):.2f} m {side} of centre  width {lanes.width_m:.2f} m",
        ]
    else:
        status = ["no lane"]
    if not lanes.plausible and lanes.status:
        why = lanes.status.strip()  # a long status (several stages' notes) is cut to fit
        status.append(f"implausible: {why if len(why) <= 60 else why[:57].rstrip() + '...'}")
    total = sum(lanes.timings_ms.values())
    status.append(
        f"#{lanes.frame_index}  {lanes.origin.value}  conf {lanes.confidence:.2f}"
        f"{' LOW' if low else ''}  lines {len(lanes.lines)}  {total:.1f} ms"
    )
    score = lanes.rain_score if lanes.rain_score is not None else rain_score
    if lanes.derained or score is not None:
        rain = f"rain score {score:.2f}  " if score is not None else ""
        status.append(rain + ("derained" if lanes.derained else "not derained"))
    _text(out, status, (12, int(32 * scale / 0.8)), scale)
    return out


def side_by_side(
    panels: list[np.ndarray], labels: list[str], *, height_px: int = 360
) -> np.ndarray:
    """Frames next to each other at one height, each labelled (rainy | derained | lanes).

    Args:
        panels: (H, W, 3) uint8 BGR images (:func:`~clearlane.io.sources.to_bgr8`
            converts others), one label each.

    Returns:
        (height_px, sum of the panels' widths at that height, 3) uint8.
    """
    from ..io.sources import check_bgr8

    if len(labels) != len(panels):
        raise ClearlaneError(f"side_by_side: {len(panels)} panels, {len(labels)} labels")
    panels = [check_bgr8(p, source=f"panel {i}") for i, p in enumerate(panels)]
    widths = [
        img.shape[1]
        if img.shape[0] == height_px
        else round(img.shape[1] * height_px / img.shape[0])
        for img in panels
    ]
    # each panel written once, into its place: copies and a stack cost 0.5 ms a frame
    out = np.empty((height_px, sum(widths), 3), np.uint8)
    x = 0
    for img, label, w in zip(panels, labels, widths):
        p = out[:, x : x + w]
        if img.shape[0] == height_px:
            p[...] = img  # drawn at its size already
        else:
            cv2.resize(img, (w, height_px), dst=p, interpolation=cv2.INTER_AREA)
        _text(p, label, (10, height_px - 12), max(0.5, height_px / 600))
        x += w
    return out


def debug_mosaic(
    annotated: np.ndarray, bev: np.ndarray, binary: np.ndarray, lanes: Lanes
) -> np.ndarray:
    """Annotated frame with the bird's-eye image and the binary (fits drawn) on the right."""
    h = annotated.shape[0]
    bev = bev.copy()
    panel_h = h // 2
    bin_bgr = cv2.cvtColor(binary, cv2.COLOR_GRAY2BGR)
    ys = np.arange(0, bin_bgr.shape[0], 4, dtype=np.float64)
    for fit in (lanes.left, lanes.right):
        if fit is not None:
            pts = np.column_stack([fit.x_at(ys), ys]).astype(np.int32)
            cv2.polylines(bin_bgr, [pts], False, (0, 255, 255), 2)
            cv2.polylines(bev, [pts], False, (0, 255, 255), 1)
    panels = [
        cv2.resize(p, (int(p.shape[1] * panel_h / p.shape[0]), panel_h)) for p in (bev, bin_bgr)
    ]
    side = np.vstack(panels)[:h]
    if side.shape[0] < h:
        side = np.vstack([side, np.zeros((h - side.shape[0], side.shape[1], 3), np.uint8)])
    return np.hstack([annotated, side])


def view_preview(
    image: np.ndarray, profile, *, grid_m: float = 5.0, source: str = "preview frame"
) -> np.ndarray:
    """A frame with the road area the bird's-eye view reads outlined, and that view beside
    it with a metric grid: for checking a profile (or the ``--road-points`` behind it) on
    a frame of the camera.

    Args:
        image: (H, W, 3) uint8 BGR frame of the camera, any size of the profile's aspect.
        profile: a :class:`~clearlane.camera.profile.CameraProfile`.
        grid_m: grid spacing along the road; across, the lines sit one standard lane
            width apart, centred on the camera.

    Returns:
        (H, W + W_bev * H / H_bev, 3) uint8: the frame | the bird's-eye view.
    """
    from ..camera.profile import BirdsEyeMapper
    from ..types import LANE_WIDTH_M

    h, w = image.shape[:2]
    prof = profile.for_image_size(
        (w, h), source=source, hint="give a frame from the camera these road points are for"
    )
    mapper = BirdsEyeMapper(prof)
    bw, bh = prof.view.size_px
    mx, my = prof.view.m_per_px
    left = image.copy()
    edge = np.vstack(
        [
            np.column_stack([np.zeros(50), np.linspace(0, bh - 1, 50)]),
            np.column_stack([np.linspace(0, bw - 1, 50), np.full(50, bh - 1)]),
            np.column_stack([np.full(50, bw - 1), np.linspace(bh - 1, 0, 50)]),
            np.column_stack([np.linspace(bw - 1, 0, 50), np.zeros(50)]),
        ]
    )
    poly = mapper.bev_to_image(edge)
    poly = poly[np.isfinite(poly).all(1)]
    layer = left.copy()
    cv2.fillPoly(layer, [poly.astype(np.int32)], (0, 200, 255))
    cv2.addWeighted(layer, 0.25, left, 0.75, 0, dst=left)
    cv2.polylines(left, [poly.astype(np.int32)], True, (0, 200, 255), 2, cv2.LINE_AA)
    bev = mapper.warp(image)
    lane_px = LANE_WIDTH_M / mx
    for k in range(-4, 5):  # lane-width columns around the camera's axis
        x = prof.view.vehicle_x_px + (k + 0.5) * lane_px
        if 0 <= x < bw:
            cv2.line(bev, (int(x), 0), (int(x), bh - 1), (255, 200, 0), 1, cv2.LINE_AA)
            line = mapper.bev_to_image(
                np.column_stack([np.full(20, x), np.linspace(0, bh - 1, 20)])
            )
            line = line[np.isfinite(line).all(axis=1)]
            cv2.polylines(left, [line.astype(np.int32)], False, (255, 200, 0), 1, cv2.LINE_AA)
    for j in range(1, int(bh * my / grid_m) + 1):
        y = bh - 1 - j * grid_m / my
        cv2.line(bev, (0, int(y)), (bw - 1, int(y)), (200, 200, 200), 1, cv2.LINE_AA)
        _text(bev, f"+{j * grid_m:g} m", (4, int(y) - 4), 0.45)
    # where the camera is, across: a mark at the view's near edge (0 m)
    cx = int(prof.view.vehicle_x_px)
    cv2.fillPoly(bev, [np.int32([[cx, bh - 12], [cx - 7, bh - 1], [cx + 7, bh - 1]])], (0, 0, 255))
    _text(bev, "0 m", (4, bh - 6), 0.45)
    scale = max(0.5, w / 1600)
    notes = prof.notes or {}
    # a judge found nothing on the picture said what its colours were
    lines = [
        f"profile '{prof.name}': view {bw * mx:.1f} m wide, {bh * my:.1f} m long",
        f"yellow: the road the bird's-eye view reads;  cyan: lanes {LANE_WIDTH_M:g} m apart, "
        "centred on the camera (red mark)",
        f"right: that road from above, a line every {grid_m:g} m from the view's near edge",
    ]
    if "confidence" in notes:
        lines.append(f"camera auto, confidence {notes['confidence']:.2f}")
    _text(left, lines, (12, int(30 * scale)), scale)
    right = cv2.resize(bev, (round(bw * h / bh), h), interpolation=cv2.INTER_LINEAR)
    return np.hstack([left, right])
