"""Drawing: annotate(image, lanes) returns a new image; the caller's image is untouched."""

from __future__ import annotations

import cv2
import numpy as np

from ..types import Lanes, Origin

ORIGIN_COLOURS = {  # BGR
    Origin.SEARCH: (0, 200, 0),
    Origin.PRIOR: (0, 200, 120),
    Origin.PREDICTED: (0, 170, 255),
    Origin.NONE: (0, 0, 255),
}


def _text(img: np.ndarray, text: str, org: tuple[int, int], scale: float) -> None:
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 4, cv2.LINE_AA)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), 1, cv2.LINE_AA)


def annotate(image: np.ndarray, lanes: Lanes, *, alpha: float = 0.35) -> np.ndarray:
    """The frame with the lane area filled, both lines drawn, and a status text.

    Args:
        image: (H, W, 3) uint8 BGR frame the lanes were detected on.
        lanes: its result, with image polylines (see ``detectors.describe``).

    Returns:
        A new (H, W, 3) uint8 image.
    """
    out = image.copy()
    colour = ORIGIN_COLOURS[lanes.origin]
    scale = max(0.45, image.shape[1] / 1600)
    if lanes.left_image is not None and lanes.right_image is not None:
        poly = np.vstack([lanes.left_image, lanes.right_image[::-1]]).astype(np.int32)
        layer = out.copy()
        cv2.fillPoly(layer, [poly], colour)
        cv2.addWeighted(layer, alpha, out, 1 - alpha, 0, dst=out)
    for line in (lanes.left_image, lanes.right_image):
        if line is not None:
            cv2.polylines(
                out,
                [line.astype(np.int32)],
                False,
                (255, 80, 0),
                max(2, int(3 * scale)),
                cv2.LINE_AA,
            )
    y = int(32 * scale / 0.8)
    if lanes.found and lanes.curvature_m is not None:
        curv = "straight" if lanes.curvature_m > 5000 else f"{lanes.curvature_m:,.0f} m"
        side = "right" if (lanes.offset_m or 0) >= 0 else "left"
        _text(out, f"curve radius {curv}", (12, y), scale)
        _text(
            out,
            f"{abs(lanes.offset_m or 0):.2f} m {side} of centre  width {lanes.width_m:.2f} m",
            (12, 2 * y),
            scale,
        )
    else:
        _text(out, "no lane", (12, y), scale)
    total = sum(lanes.timings_ms.values())
    _text(
        out,
        f"#{lanes.frame_index}  {lanes.origin.value}  conf {lanes.confidence:.2f}  {total:.1f} ms",
        (12, 3 * y),
        scale,
    )
    if lanes.derained or lanes.rain_score is not None:
        rain = f"rain score {lanes.rain_score:.2f}  " if lanes.rain_score is not None else ""
        _text(out, rain + ("derained" if lanes.derained else "not derained"), (12, 4 * y), scale)
    return out


def side_by_side(
    panels: list[np.ndarray], labels: list[str], *, height_px: int = 360
) -> np.ndarray:
    """Frames next to each other at one height, each labelled (rainy | derained | lanes)."""
    out = []
    for img, label in zip(panels, labels):
        h, w = img.shape[:2]
        p = cv2.resize(img, (round(w * height_px / h), height_px), interpolation=cv2.INTER_AREA)
        _text(p, label, (10, height_px - 12), max(0.5, height_px / 600))
        out.append(p)
    return np.hstack(out)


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
