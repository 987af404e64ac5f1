"""Seeded synthetic roads with known lane polynomials, rendered through a known camera."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from clearlane.camera.calibration import Calibration
from clearlane.camera.profile import CameraProfile
from clearlane.camera.synthetic import ego_lines_at_rows, render_camera_road  # noqa: F401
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


def encode_video(
    path, frames, *, codec="libx264", pix_fmt="yuv420p", rate=25, options=None, stamps_ms=None
):
    """Encode (H, W, 3) BGR ``frames`` into ``path``, one per 1/``rate`` s, or at
    ``stamps_ms`` (ms, a variable rate; ``rate`` stays the nominal one); returns the path."""
    from fractions import Fraction

    import av

    with av.open(str(path), "w") as c:
        s = c.add_stream(codec, rate=rate, options=options or {})
        s.height, s.width = frames[0].shape[:2]
        s.pix_fmt = pix_fmt
        tb = Fraction(1, rate) if stamps_ms is None else Fraction(1, 1000)
        if stamps_ms is not None:
            s.codec_context.time_base = s.time_base = tb
        for k, img in enumerate(frames):
            frame = av.VideoFrame.from_ndarray(img, format="bgr24")
            frame.pts, frame.time_base = (k if stamps_ms is None else stamps_ms[k]), tb
            for p in s.encode(frame):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return path


def veiled_scene(seed: int = 0, size=(180, 320)) -> np.ndarray:
    """Blocks of random colour under a grey sky, with near-black pixels everywhere (the
    dark channel prior's outdoor scene), float32 BGR in 0..1."""
    rng = np.random.default_rng(seed)
    blocks = rng.uniform(0.05, 0.9, (size[0] // 20, size[1] // 20, 3)).astype(np.float32)
    # in each block one channel near black (colour, shadow): the prior's observation
    dark = rng.integers(0, 3, blocks.shape[:2])
    np.put_along_axis(blocks, dark[..., None], rng.uniform(0, 0.05, dark.shape + (1,)), axis=2)
    img = np.kron(blocks, np.ones((20, 20, 1), np.float32))
    img[::40, :, :] = 0.02  # dark lines everywhere: shadows, gaps
    img[:, ::40, :] = 0.02
    img[:30] = 0.85  # an overcast sky: the atmospheric light's colour
    return img


def veiled(img: np.ndarray, a: float, light: float = 0.85) -> np.ndarray:
    return img * (1 - a) + a * light  # Eq. 7's light term, a constant veil
