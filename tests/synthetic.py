"""Seeded synthetic roads with known lane polynomials, rendered through a known camera."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from clearlane.camera.calibration import Calibration
from clearlane.camera.profile import CameraProfile
from clearlane.camera.view import BirdsEyeView

IMAGE_SIZE = (1280, 720)


def synthetic_profile() -> CameraProfile:
    """An ideal 1280x720 camera 1.5 m above the road, pitched 3 degrees down."""
    cal = Calibration.ideal(IMAGE_SIZE, focal_px=1000.0)
    view = BirdsEyeView.from_extrinsics(
        cal.camera_matrix,
        pitch_rad=np.radians(3.0),
        yaw_rad=0.0,
        height_m=1.5,
        x_range_m=(-5.5, 5.5),
        y_range_m=(6.0, 36.0),
        size_px=(480, 480),
    )
    return CameraProfile("synthetic", cal, view, {})


@dataclass(frozen=True)
class Road:
    """Ground truth of a rendered road, in bird's-eye pixels of :func:`synthetic_profile`."""

    image: np.ndarray
    left: np.ndarray  # (3,) coeffs x = a y^2 + b y + c
    right: np.ndarray


def render_road(
    *,
    curvature: float = 0.0,
    heading: float = 0.0,
    offset_px: float = 0.0,
    dashed: bool = False,
    dots: bool = False,
    shadows: bool = False,
    right_grey: int = 225,
    seed: int = 0,
) -> Road:
    """A camera frame of a road whose lines are known quadratics in the bird's-eye view.

    Args:
        curvature: the shared ``a`` of both lines (bird's-eye px^-1).
        heading: the shared ``b``.
        offset_px: lateral shift of the lane from the view's centre.
        dashed: right line dashed (3 m on, 9 m off) instead of solid.
        dots: right line of raised pavement markers instead (10 cm dots every 1.2 m, as
            Botts' dots on Californian highways).
        shadows: dark bands across the road (a tree line's shadow).
        right_grey: grey level of the right line's paint (the road is ~95).
    """
    rng = np.random.default_rng(seed)
    prof = synthetic_profile()
    w, h = prof.view.size_px
    scale = 4  # render the bird's-eye view 4x finer, then let the camera projection sample it
    mx, my = prof.view.m_per_px
    lane_px = 3.66 / mx
    centre = prof.view.vehicle_x_px + offset_px
    y_mid = h / 2

    # x = a (y - y_mid)^2 + b (y - y_mid) + c, expanded to raw rows
    def coeffs(c):
        a, b = curvature, heading
        return np.array([a, b - 2 * a * y_mid, a * y_mid**2 - b * y_mid + c])

    left, right = coeffs(centre - lane_px / 2), coeffs(centre + lane_px / 2)
    big = np.full((h * scale, w * scale, 3), 0, np.uint8)
    base = rng.normal(95, 6, (h * scale // 4, w * scale // 4)).clip(0, 255).astype(np.uint8)
    big[:] = cv2.resize(base, (w * scale, h * scale))[..., None]
    ys = np.arange(h * scale) / scale
    half_w = 0.075 / mx * scale  # 15 cm paint
    for line, is_dashed in ((left, False), (right, dashed)):
        xs = np.polyval(line, ys) * scale
        for row, x in enumerate(xs):
            if is_dashed and ((h - ys[row]) * my) % 12.0 > 3.0:
                continue
            if line is right and dots:
                if ((h - ys[row]) * my) % 1.2 < 0.1:
                    r = 0.05 / mx * scale
                    big[row, int(round(x - r)) : int(round(x + r))] = (235, 235, 235)
                continue
            x0, x1 = int(round(x - half_w)), int(round(x + half_w))
            paint = (right_grey,) * 3 if line is right else (40, 200, 230)
            big[row, max(x0, 0) : max(x1, 0)] = paint
    if shadows:
        for y0 in rng.uniform(0, h * scale * 0.8, 3):
            band = slice(int(y0), int(y0 + rng.uniform(0.1, 0.2) * h * scale))
            big[band] = (big[band] * 0.45).astype(np.uint8)
    up = np.diag([1.0 / scale, 1.0 / scale, 1.0])  # big px -> bird's-eye px
    h_img = np.linalg.inv(prof.view.homography) @ up
    image = cv2.warpPerspective(
        big, h_img, IMAGE_SIZE, flags=cv2.INTER_AREA, borderValue=(200, 170, 140)
    )
    return Road(image, left, right)


def render_camera_road(
    *,
    pitch_deg: float = 3.0,
    yaw_deg: float = 0.0,
    focal_px: float = 1000.0,
    height_m: float = 1.5,
    size: tuple[int, int] = IMAGE_SIZE,
    hood_px: int = 0,
    lane_width_m: float = 3.66,
    frame: int = 0,
    seed: int = 0,
    outer_lines: bool = True,
) -> np.ndarray:
    """A frame of a straight three-lane road filmed by a known ideal camera.

    The road plane carries the ego lane's two lines (left solid yellow, right dashed white),
    a line one lane further out on each side, road edges with verges beyond, and noise;
    ``frame`` moves the car 1.5 m forward per frame (the dashes and the noise move), and
    ``hood_px`` bottom rows show a static bonnet; ``outer_lines`` False leaves out the
    lines one lane further out (the road edges stay).
    """
    from clearlane.camera.view import road_to_image_homography

    rng = np.random.default_rng([seed, frame])
    w_img, h_img = size
    res_x, res_y = 0.02, 0.05  # metres per texture pixel across and along
    x0, x1, y0, y1 = -14.0, 14.0, 2.0, 160.0
    tw, th = int((x1 - x0) / res_x), int((y1 - y0) / res_y)
    tex = np.empty((th, tw, 3), np.uint8)
    noise = rng.normal(95, 7, (th // 8, tw // 8)).clip(0, 255).astype(np.uint8)
    tex[:] = cv2.resize(noise, (tw, th))[..., None]
    edge = 1.5 * lane_width_m + 0.8
    col = lambda x: int(round((x - x0) / res_x))  # noqa: E731
    tex[:, : col(-edge)] = (60, 120, 70)  # verges
    tex[:, col(edge) :] = (60, 120, 70)
    ys = y1 - np.arange(th) * res_y  # texture row -> metres ahead
    travelled = 1.5 * frame
    half = int(round(0.075 / res_x))
    for x, colour, dashed in (
        (-lane_width_m / 2, (40, 200, 230), False),
        (lane_width_m / 2, (225, 225, 225), True),
        *(
            (
                (-1.5 * lane_width_m, (225, 225, 225), True),
                (1.5 * lane_width_m, (225, 225, 225), True),
            )
            if outer_lines
            else ()
        ),
    ):
        on = np.ones(th, bool) if not dashed else ((ys + travelled) % 12.0) < 3.0
        c = col(x)
        tex[on, c - half : c + half] = colour
    k = np.array([[focal_px, 0, (w_img - 1) / 2], [0, focal_px, (h_img - 1) / 2], [0, 0, 1.0]])
    road_to_img = road_to_image_homography(
        k, pitch_rad=np.radians(pitch_deg), yaw_rad=np.radians(yaw_deg), height_m=height_m
    )
    tex_to_road = np.array([[res_x, 0, x0], [0, -res_y, y1], [0, 0, 1.0]])
    image = cv2.warpPerspective(
        tex, road_to_img @ tex_to_road, size, flags=cv2.INTER_AREA, borderValue=(200, 170, 140)
    )
    if hood_px:
        image[-hood_px:] = (30, 30, 35)
    return image
