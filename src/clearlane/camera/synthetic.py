"""Roads rendered through a known camera, with their ground truth: for testing a view set up
from footage (``--camera auto``) and the detector on cameras nobody calibrated.

Everything here is seeded and exact: a flat road plane with painted lines is warped into
an ideal pinhole camera (chapter Eq. 22 restricted to the road plane), so the camera's
pitch, yaw, height and focal length, and where each line falls in the image, are known.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np

from .calibration import Calibration, distort_normalized, fold_radius2, undistort_pixels
from .view import road_to_image_homography

IMAGE_SIZE = (1280, 720)


def road_to_image(
    size: tuple[int, int],
    focal_px: float,
    pitch_deg: float,
    yaw_deg: float,
    height_m: float,
    roll_deg: float = 0.0,
) -> np.ndarray:
    """3x3 homography from road metres (X right, Y ahead) to the pixels of an ideal
    ``size`` = (width, height) camera with its principal point at the centre, turned
    ``roll_deg`` clockwise about its optical axis (a dashcam mounted a little askew)."""
    k = Calibration.ideal(size, focal_px).camera_matrix
    hom = road_to_image_homography(
        k, pitch_rad=np.radians(pitch_deg), yaw_rad=np.radians(yaw_deg), height_m=height_m
    )
    if roll_deg:
        c, s = np.cos(np.radians(roll_deg)), np.sin(np.radians(roll_deg))
        turn = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        hom = k @ turn @ np.linalg.inv(k) @ hom
    return hom


def distort_px(points: np.ndarray, size: tuple[int, int], focal_px: float, k1: float) -> np.ndarray:
    """Ideal pixels (N, 2) -> pixels of a lens with radial distortion ``k1`` (OpenCV's
    model on normalised coordinates: r' = r (1 + k1 r^2); barrel for k1 < 0). Past the
    radius where a barrel model folds back (r = 1 / sqrt(-3 k1)) no lens sees: NaN."""
    c = (np.asarray(size, float) - 1) / 2
    n = (np.asarray(points, float) - c) / focal_px
    dist = np.array([k1, 0, 0, 0, 0.0])
    out = c + focal_px * distort_normalized(n, dist)
    out[(n**2).sum(axis=1) >= fold_radius2(dist)] = np.nan
    return out


def max_barrel_k1(size: tuple[int, int], focal_px: float) -> float:
    """The strongest barrel ``k1`` whose model is still one-to-one over the whole frame: its
    fold radius maps beyond the frame's corner (fold r_f = 1 / sqrt(-3 k1) is seen at
    2/3 r_f, so -4 / (27 r_corner^2))."""
    corner = float(np.hypot(*(np.asarray(size, float) / 2))) / focal_px
    return -4.0 / (27.0 * corner**2)


def _distorted(ideal: np.ndarray, size: tuple[int, int], focal_px: float, k1: float):
    """The frame a lens of ``k1`` sees, from an ideal frame rendered larger about the same
    centre (a barrel lens sees beyond the ideal frame's corners)."""
    mx, my = _lens_maps(tuple(size), float(focal_px), float(k1), ideal.shape[1::-1])
    return cv2.remap(ideal, mx, my, cv2.INTER_LINEAR, borderValue=(200, 170, 140))


@lru_cache(maxsize=4)
def _lens_maps(size, focal_px, k1, ideal_size) -> tuple[np.ndarray, np.ndarray]:
    """Where each pixel of the lens's frame lies in the larger ideal frame; built once per
    camera, not per frame (a sweep renders ten frames through each)."""
    w, h = size
    grid = np.stack(np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h)), -1).reshape(-1, 2)
    cal = Calibration.ideal(size, focal_px)
    und = undistort_pixels(grid, cal.camera_matrix, np.array([k1, 0, 0, 0, 0.0]))
    src = und - cal.camera_matrix[:2, 2] + (np.array(ideal_size, float) - 1) / 2
    return tuple(src[:, i].reshape(h, w).astype(np.float32) for i in (0, 1))


@dataclass(frozen=True)
class SyntheticRoad:
    """A three-lane road and the known camera filming it.

    The road plane carries the ego lane's two lines (left solid yellow, right dashed white),
    a line one lane further out on each side (``outer_lines``), road edges with verges
    beyond, and noise.

    Attributes:
        pitch_deg, yaw_deg, roll_deg: the camera's angles (down, right, clockwise about its
            axis: a dashcam mounted a little askew).
        focal_px, size: an ideal pinhole of that focal length, principal point centred.
        height_m: the camera above the road.
        hood_px: the bottom rows show a static bonnet.
        k1: its lens's radial distortion (:func:`distort_px`; barrel for k1 < 0, no
            stronger than :func:`max_barrel_k1`, past which the model folds inside the frame).
        lane_width_m: the ego lane's width, line centre to line centre.
        curvature_per_m: 1 / radius, positive to the right: every line is shifted by
            ``curvature_per_m * Y**2 / 2`` at ``Y`` m ahead (the car heading along it).
        outer_lines: False leaves out the lines one lane further out (the edges stay).
        clutter: what real roads add, drawn once per seed and fixed on the road: worn paint
            (the surface under it showing through),
            shadow bands across the road, dark sealed cracks along it, a stretch of lighter
            concrete, and a car ahead in the ego lane that hides part of the lines.
    """

    pitch_deg: float = 3.0
    yaw_deg: float = 0.0
    roll_deg: float = 0.0
    focal_px: float = 1000.0
    height_m: float = 1.5
    size: tuple[int, int] = IMAGE_SIZE
    hood_px: int = 0
    k1: float = 0.0
    lane_width_m: float = 3.66
    curvature_per_m: float = 0.0
    outer_lines: bool = True
    clutter: bool = False

    def road_to_image(self, size: tuple[int, int] | None = None) -> np.ndarray:
        """The camera's road-to-pixel homography (before the lens), for frames of ``size``
        (default: the camera's) about the same centre."""
        return road_to_image(
            size or self.size,
            self.focal_px,
            self.pitch_deg,
            self.yaw_deg,
            self.height_m,
            self.roll_deg,
        )

    def true_profile(self, name: str = "true"):
        """The profile of this road's own camera, laid out as ``--camera auto`` lays its
        estimate (:func:`clearlane.camera.auto.estimate_camera`): the ideal pinhole at
        ``focal_px`` with the true pitch, yaw, height, bonnet row and lane width. What the
        detector does through it is what a perfect set-up would give; roll and ``k1`` are
        not in it (the set-up's model has neither)."""
        from .auto import _profile

        w, h = self.size
        return _profile(
            (w, h),
            self.focal_px,
            math.radians(self.pitch_deg),
            math.radians(self.yaw_deg),
            self.height_m,
            h - self.hood_px if self.hood_px else None,
            lane_width_m=self.lane_width_m,
            name=name,
        )

    def render(self, *, frame: int = 0, seed: int = 0) -> np.ndarray:
        """Frame ``frame``: the car has moved 1.5 m forward per frame (the dashes and the
        noise move). (H, W, 3) uint8 BGR."""
        return _render(self, frame, seed)

    def ego_lines_at_rows(
        self, rows_px: np.ndarray, *, max_ahead_m: float = 160.0
    ) -> list[list[float]]:
        """Where the ego lane's two lines cross image rows: the ground truth in TuSimple's
        form (left line first; -2 where a line is not on the road in view at that row:
        above the horizon, beyond ``max_ahead_m``, under the bonnet or off the frame).

        Args:
            rows_px: (N,) image rows (TuSimple's ``h_samples``).

        Returns:
            Two lists of N image columns, px.
        """
        return _ego_lines(self, rows_px, max_ahead_m)


def render_camera_road(*, frame: int = 0, seed: int = 0, **scene) -> np.ndarray:
    """A frame of :class:`SyntheticRoad` ``(**scene)``."""
    return SyntheticRoad(**scene).render(frame=frame, seed=seed)


def ego_lines_at_rows(
    rows_px: np.ndarray, *, max_ahead_m: float = 160.0, **scene
) -> list[list[float]]:
    """The ground truth of :class:`SyntheticRoad` ``(**scene)`` at image rows."""
    return SyntheticRoad(**scene).ego_lines_at_rows(rows_px, max_ahead_m=max_ahead_m)


def _render(road: SyntheticRoad, frame: int, seed: int) -> np.ndarray:
    lane_width_m, size, k1 = road.lane_width_m, road.size, road.k1
    rng = np.random.default_rng([seed, frame])
    res_x, res_y = 0.02, 0.05  # metres per texture pixel across and along
    x0, x1, y0, y1 = -14.0, 14.0, 2.0, 160.0
    tw, th = int((x1 - x0) / res_x), int((y1 - y0) / res_y)
    noise = rng.normal(95, 7, (th // 8, tw // 8)).clip(0, 255).astype(np.uint8)
    # cv2 fills, not numpy broadcasts onto the colour axis: these two steps took 80 of a
    # frame's 90 ms that way, the same pixels
    tex = cv2.merge([cv2.resize(noise, (tw, th))] * 3)
    edge = 1.5 * lane_width_m + 0.8
    col = lambda x: int(round((x - x0) / res_x))  # noqa: E731
    cv2.rectangle(tex, (0, 0), (col(-edge) - 1, th - 1), (60, 120, 70), -1)  # verges
    cv2.rectangle(tex, (col(edge), 0), (tw - 1, th - 1), (60, 120, 70), -1)
    ys = y1 - np.arange(th) * res_y  # texture row -> metres ahead
    travelled = 1.5 * frame
    half = int(round(0.075 / res_x))
    # the clip's clutter: one draw per seed, placed on the road (it moves with the dashes)
    junk = np.random.default_rng([seed, 7]) if road.clutter else None
    on_road = ys + travelled  # metres along the road
    if junk is not None:
        start = float(junk.uniform(0, 60))
        patch = (on_road > start) & (on_road < start + junk.uniform(20, 60))
        tex[patch, col(-edge) : col(edge)] = int(junk.uniform(130, 165))  # concrete
        for _ in range(int(junk.integers(1, 4))):  # sealed cracks, wandering along the lane
            x = float(junk.uniform(0.3, lane_width_m / 2 - 0.3)) * float(junk.choice([-1, 1]))
            xs = x + 0.1 * np.sin(on_road / float(junk.uniform(4, 10)))
            w = max(1, int(junk.uniform(0.04, 0.08) / res_x))
            grey = int(junk.uniform(45, 65))
            for r in range(0, th, 2):
                c = col(xs[r])
                tex[r : r + 2, c : c + w] = grey
    wear = float(junk.uniform(0.0, 0.6)) if junk is not None else 0.0
    for x, colour, dashed in (
        (-lane_width_m / 2, (40, 200, 230), False),
        (lane_width_m / 2, (225, 225, 225), True),
        *(
            (
                (-1.5 * lane_width_m, (225, 225, 225), True),
                (1.5 * lane_width_m, (225, 225, 225), True),
            )
            if road.outer_lines
            else ()
        ),
    ):
        on = np.ones(th, bool) if not dashed else ((ys + travelled) % 12.0) < 3.0
        c = col(x)
        # worn paint lets the surface under it show through: over concrete it stays a
        # little brighter than the concrete, as over asphalt (blending towards a fixed
        # asphalt grey made it vanish on concrete, leaving lines nobody could see labelled)
        under = tex[on, c - half : c + half].astype(np.float32)
        tex[on, c - half : c + half] = np.round(
            (1 - wear) * np.array(colour, np.float32) + wear * under
        ).astype(np.uint8)
    if junk is not None:  # shadow bands across the road and verges (trees, bridges)
        for _ in range(int(junk.integers(3, 7))):
            at, length = float(junk.uniform(0, 120)), float(junk.uniform(1, 6))
            band = (on_road % 150 > at) & (on_road % 150 < at + length)
            tex[band] = (tex[band] * junk.uniform(0.35, 0.65)).astype(np.uint8)
    if road.curvature_per_m:
        # shift each texture row sideways: the road, its lines and verges bend together
        shift = road.curvature_per_m * ys**2 / 2 / res_x
        mx = (np.arange(tw, dtype=np.float32)[None, :] - shift[:, None]).astype(np.float32)
        my = np.repeat(np.arange(th, dtype=np.float32)[:, None], tw, axis=1)
        tex = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    margin = 1.6 if k1 < 0 else 1.0
    canvas = (round(size[0] * margin), round(size[1] * margin))
    road_to_img = road.road_to_image(canvas)
    tex_to_road = np.array([[res_x, 0, x0], [0, -res_y, y1], [0, 0, 1.0]])
    image = cv2.warpPerspective(
        tex, road_to_img @ tex_to_road, canvas, flags=cv2.INTER_AREA, borderValue=(200, 170, 140)
    )
    if junk is not None:  # a car ahead in the ego lane, at a steady distance
        ahead = float(junk.uniform(12, 35))
        hom = road.road_to_image(canvas)
        foot = hom @ np.array([[-0.9, 0.9], [ahead, ahead], [1.0, 1.0]])
        (ua, ub), (va, _) = foot[0] / foot[2], foot[1] / foot[2]
        tall = 1.4 * road.focal_px / ahead  # px: 1.4 m seen from ahead m away
        box = np.round([ua, va - tall, ub, va]).astype(int)
        cv2.rectangle(image, tuple(box[:2]), tuple(box[2:]), (35, 35, 40), -1)
        lamp = max(2, int(0.15 * road.focal_px / ahead))
        for u in (box[0] + lamp, box[2] - 2 * lamp):
            y = int(va - 0.5 * tall)
            cv2.rectangle(image, (u, y), (u + lamp, y + lamp), (30, 30, 200), -1)
    if k1:
        image = _distorted(image, size, road.focal_px, k1)
    if road.hood_px:
        image[-road.hood_px :] = (30, 30, 35)
    return image


def _ego_lines(road: SyntheticRoad, rows_px, max_ahead_m: float) -> list[list[float]]:
    h = road.road_to_image()
    ahead = np.linspace(2.0, max_ahead_m, 4000)
    w_img, h_img = road.size
    out = []
    for x in (-road.lane_width_m / 2, road.lane_width_m / 2):
        lateral = x + road.curvature_per_m * ahead**2 / 2
        p = h @ np.vstack([lateral, ahead, np.ones_like(ahead)])
        u, v = p[0] / p[2], p[1] / p[2]
        if road.k1:
            u, v = distort_px(np.column_stack([u, v]), road.size, road.focal_px, road.k1).T
            seen = np.isfinite(u)
            u, v = u[seen], v[seen]
        order = np.argsort(v)  # rows rise as the road comes nearer
        u, v = u[order], v[order]
        cols = []
        for r in np.asarray(rows_px, float):
            inside = v[0] <= r <= v[-1] and r < h_img - road.hood_px
            c = float(np.interp(r, v, u)) if inside else -2.0
            cols.append(c if 0 <= c < w_img else -2.0)
        out.append(cols)
    return out
