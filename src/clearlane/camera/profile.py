"""Camera profiles (calibration + bird's-eye view) as JSON files, and the fused remap."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import cv2
import numpy as np

from ..errors import ClearlaneError
from ..io.text import read_text
from ..types import LANE_WIDTH_M
from .calibration import Calibration, distort_normalized, fold_radius2, undistort_pixels
from .view import BirdsEyeView, apply_homography, metric_aspect

BUNDLED = ("udacity", "tusimple")


#: The name :func:`clearlane.camera.auto.estimate_camera` gives the profiles it sets up
#: (and so a ``camera.json`` it wrote, when given back with ``--camera``).
AUTO_NAME = "auto"
#: ``notes["view"]`` of a profile whose view comes from an assumed pitch, yaw and height
#: (``clearlane calibrate`` without ``--road-points``), not from the road
ASSUMED_VIEW = "extrinsics"


@dataclass(frozen=True)
class CameraProfile:
    """Everything clearlane knows about one camera: intrinsics, distortion, bird's-eye view.

    Attributes:
        name: short name, e.g. "udacity".
        calibration: intrinsics and distortion at ``calibration.image_size``.
        view: undistorted image -> bird's-eye mapping at the same image size.
        notes: free-form provenance (how the view was derived, what data).
        hood_row_px: the first image row of the car's bonnet, where the road stops (None:
            none seen, or not known); lines are not exported onto it.
    """

    name: str
    calibration: Calibration
    view: BirdsEyeView
    notes: dict = field(default_factory=dict)
    hood_row_px: int | None = None

    @property
    def image_size(self) -> tuple[int, int]:
        return self.calibration.image_size

    @property
    def view_assumed(self) -> bool:
        """Whether the view comes from an assumed mounting (:data:`ASSUMED_VIEW`): the
        camera may be right and its pitch wrong."""
        return (self.notes or {}).get("view") == ASSUMED_VIEW

    def for_image_size(
        self,
        size: tuple[int, int],
        *,
        source: str = "frame",
        hint: str = "use --camera auto to set the view up from the footage, or calibrate "
        "this camera",
    ) -> CameraProfile:
        """This profile for frames of ``size`` = (width, height).

        Same aspect ratio: scaled exactly (intrinsics and view both scale with the image).
        Another aspect ratio means another crop or sensor mode, which no scaling fixes;
        ``hint`` says what to do then.

        Raises:
            ClearlaneError: the aspect ratio differs.
        """
        w0, h0 = self.image_size
        w, h = size
        if (w, h) == (w0, h0):
            return self
        if abs(w / h - w0 / h0) > 0.01:
            if self.name == AUTO_NAME:  # the user is on --camera auto already
                hint = (
                    "the view was set up (--camera auto) from frames of another shape, and "
                    "one view serves one camera (with --camera auto, a folder or label "
                    "file gets a view per image size)"
                )
            raise ClearlaneError(
                f"{source}: size {w}x{h} does not match camera profile '{self.name}' "
                f"({w0}x{h0}, another aspect ratio); {hint}"
            )
        s = (w / w0, h / h0)
        # inside the frame, as a profile file must hold it
        hood = (
            None
            if self.hood_row_px is None
            else min(max(round(self.hood_row_px * h / h0), 1), h - 1)
        )
        return CameraProfile(
            self.name,
            self.calibration.scaled_to(size),
            self.view.scaled_image(s),
            self.notes,
            hood,
        )

    # -- files -------------------------------------------------------------------------

    def to_dict(self) -> dict:
        c, v = self.calibration, self.view
        return {
            "format": "clearlane.camera/1",
            "name": self.name,
            "image_size": list(c.image_size),
            "calibration": {
                "camera_matrix": c.camera_matrix.tolist(),
                "dist_coeffs": c.dist_coeffs.tolist(),
                "rms_px": None if not np.isfinite(c.rms_px) else c.rms_px,
                "boards_used": c.boards_used,
            },
            "view": {
                "homography": v.homography.tolist(),
                "size_px": list(v.size_px),
                "m_per_px": list(v.m_per_px),
                "vehicle_x_px": v.vehicle_x_px,
            },
            "notes": self.notes,
            "hood_row_px": self.hood_row_px,
        }

    def save(self, path: str | Path) -> Path:
        from ..io.writers import write_text

        # never a half-written profile under the real name
        return write_text(path, json.dumps(self.to_dict(), indent=2))

    @classmethod
    def from_dict(cls, d: dict, *, source: str = "profile") -> CameraProfile:
        def need(obj: dict, key: str, shape: tuple[int, ...]) -> np.ndarray:
            if not isinstance(obj, dict) or key not in obj:
                raise ClearlaneError(f"{source}: missing field '{key}'; re-create the profile")
            try:
                arr = np.asarray(obj[key], dtype=np.float64)
            except (TypeError, ValueError):
                raise ClearlaneError(f"{source}: field '{key}' is not numeric") from None
            if arr.shape != shape:
                raise ClearlaneError(f"{source}: field '{key}' has shape {arr.shape}, need {shape}")
            if not np.all(np.isfinite(arr)):
                raise ClearlaneError(f"{source}: field '{key}' holds NaN or infinity")
            return arr

        if not isinstance(d, dict):
            raise ClearlaneError(f"{source}: not a camera profile (expected a JSON object)")
        size = need(d, "image_size", (2,))
        cal, view = d.get("calibration"), d.get("view")
        if cal is None or view is None:
            raise ClearlaneError(f"{source}: needs both 'calibration' and 'view' sections")
        k = need(cal, "camera_matrix", (3, 3))
        dist = need(cal, "dist_coeffs", (5,))
        h = need(view, "homography", (3, 3))
        vsize = need(view, "size_px", (2,))
        mpp = need(view, "m_per_px", (2,))
        vx = need(view, "vehicle_x_px", ())
        if np.any(size <= 0) or np.any(vsize <= 0) or np.any(mpp <= 0):
            raise ClearlaneError(f"{source}: sizes and scales must be positive")
        if abs(np.linalg.det(h)) < 1e-12:
            raise ClearlaneError(f"{source}: the view homography is singular")
        rms, boards, notes = cal.get("rms_px"), cal.get("boards_used", 0), d.get("notes", {})
        if rms is not None and (not isinstance(rms, int | float) or isinstance(rms, bool)):
            raise ClearlaneError(f"{source}: field 'rms_px' must be a number or null")
        if not isinstance(boards, int) or isinstance(boards, bool) or boards < 0:
            raise ClearlaneError(f"{source}: field 'boards_used' must be a whole number")
        if not isinstance(notes, dict):
            raise ClearlaneError(f"{source}: field 'notes' must be an object")
        hood = d.get("hood_row_px")
        if hood is not None and (
            not isinstance(hood, int) or isinstance(hood, bool) or not 0 < hood < size[1]
        ):
            raise ClearlaneError(
                f"{source}: field 'hood_row_px' must be an image row inside the frame or null"
            )
        if np.any(size > 20000) or np.any(vsize > 4096):
            raise ClearlaneError(f"{source}: image or bird's-eye size is implausibly large")
        calib = Calibration(
            k,
            dist,
            (int(size[0]), int(size[1])),
            float("nan") if rms is None else float(rms),
            boards,
        )
        bev = BirdsEyeView(
            h, (int(vsize[0]), int(vsize[1])), (float(mpp[0]), float(mpp[1])), float(vx)
        )
        return cls(str(d.get("name", Path(source).stem)), calib, bev, dict(notes), hood)

    @classmethod
    def load(cls, name_or_path: str | Path) -> CameraProfile:
        """A bundled profile by name (``udacity``, ``tusimple``) or a JSON file.

        Raises:
            ClearlaneError: missing file, bad JSON, missing fields or NaN.
        """
        p = Path(name_or_path)
        if str(name_or_path) in BUNDLED and not p.exists():
            ref = resources.files("clearlane") / "data" / "profiles" / f"{name_or_path}.json"
            text, source = ref.read_text(), f"bundled profile '{name_or_path}'"
        else:
            if not p.is_file():
                what = (
                    "is a folder, not a camera profile"
                    if p.is_dir()
                    else "no such file"
                    if p.suffix.lower() == ".json"
                    else "no such camera profile"
                )
                raise ClearlaneError(
                    f"{p}: {what}; use one of {', '.join(BUNDLED)} or a JSON file: the "
                    "camera.json --camera auto wrote to a run's folder, or one 'clearlane "
                    "calibrate' wrote"
                )
            text, source = read_text(p), str(p)
        try:
            d = json.loads(text)
        except json.JSONDecodeError as e:
            raise ClearlaneError(f"{source}: not valid JSON ({e.msg} at line {e.lineno})") from None
        except RecursionError:
            raise ClearlaneError(f"{source}: JSON nested too deep to be a profile") from None
        return cls.from_dict(d, source=source)


def profile_from_road_points(
    calibration: Calibration,
    road_points_px: np.ndarray,
    *,
    name: str,
    lane_width_m: float = LANE_WIDTH_M,
    size_px: tuple[int, int] = (480, 480),
    lane_columns_px: tuple[float, float] = (160.0, 320.0),
    notes: dict | None = None,
    hood_row_px: int | None = None,
) -> CameraProfile:
    """A profile from four points on the lane lines of a straight, flat road.

    Args:
        calibration: the camera's calibration.
        road_points_px: (4, 2) raw (distorted) image points: near-left, far-left, far-right,
            near-right, on the two lines of one lane. They are undistorted first.
        lane_width_m: real width between those lines (US highway: 12 ft = 3.66 m).
        size_px: bird's-eye (width, height); the far points land on row 0, the near ones on
            the last row.
        lane_columns_px: bird's-eye columns of the left and right line.
        hood_row_px: the bonnet's first row, when known (:class:`CameraProfile`).

    The across-road scale comes from the lane width; the along-road scale from the
    intrinsics via :func:`~clearlane.camera.view.metric_aspect`.
    """
    pts = np.asarray(road_points_px, np.float64)
    if pts.size != 8:
        raise ClearlaneError(
            f"road points: need 4 (x, y) points (near-left, far-left, far-right, near-right), "
            f"got {pts.size / 2:g}"
        )
    pts = pts.reshape(4, 2)
    _check_road_points(pts, calibration.image_size)
    if not (16 <= size_px[0] <= 4096 and 16 <= size_px[1] <= 4096):
        raise ClearlaneError(f"bird's-eye size {size_px[0]}x{size_px[1]}: use 16..4096 px a side")
    if not 1.5 <= lane_width_m <= 6:
        raise ClearlaneError(f"lane width {lane_width_m} m: use 1.5..6 m")
    k, dist = calibration.camera_matrix, calibration.dist_coeffs
    und = undistort_pixels(pts, k, dist)
    (xl, xr), (w, h) = lane_columns_px, size_px
    dst = np.array([[xl, h - 1], [xl, 0], [xr, 0], [xr, h - 1]], np.float64)
    mx = lane_width_m / (xr - xl)
    hom = cv2.getPerspectiveTransform(und.astype(np.float32), dst.astype(np.float32))
    my = mx * metric_aspect(k, hom.astype(np.float64))
    view = BirdsEyeView.from_quad(und, dst, size_px=size_px, m_per_px=(mx, my), camera_matrix=k)
    info = {
        "road_points_px": pts.tolist(),
        "lane_width_m": lane_width_m,
        "view_length_m": round(my * h, 2),
        "view_width_m": round(mx * w, 2),
    }
    return CameraProfile(name, calibration, view, {**info, **(notes or {})}, hood_row_px)


def _check_road_points(pts: np.ndarray, image_size: tuple[int, int]) -> None:
    """Four finite, distinct points that make a lane: near-left, far-left, far-right,
    near-right, the far pair above the near pair and each pair left to right."""
    if not np.isfinite(pts).all():
        raise ClearlaneError("road points hold NaN or infinity; give four x,y pixel positions")
    w, h = image_size
    if (pts < -w).any() or (pts[:, 0] > 2 * w).any() or (pts[:, 1] > 2 * h).any():
        raise ClearlaneError(f"road points lie far outside the {w}x{h} frame")
    nl, fl, fr, nr = pts
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)[np.triu_indices(4, 1)]
    if (d < 2).any():
        raise ClearlaneError(
            "road points coincide (two are under 2 px apart); give four distinct points on "
            "the lane lines"
        )
    if not (nl[0] < nr[0] and fl[0] < fr[0] and max(fl[1], fr[1]) < min(nl[1], nr[1])):
        raise ClearlaneError(
            "road points must be near-left, far-left, far-right, near-right: the far pair "
            "above the near pair, left of right"
        )


class BirdsEyeMapper:
    """Undistortion and IPM fused into one ``cv2.remap``; maps are built once per camera.

    Also maps points between the distorted input image and the bird's-eye view, which the
    annotator and the TuSimple export need.

    Args:
        profile: a profile already scaled to the frame size (see
            :meth:`CameraProfile.for_image_size`).
    """

    def __init__(self, profile: CameraProfile) -> None:
        self.profile = profile
        self.view = profile.view
        self._k = profile.calibration.camera_matrix
        self._k_inv = np.linalg.inv(self._k)
        self._dist = profile.calibration.dist_coeffs
        self._h_inv = self.view.inverse
        self._to_norm = self._k_inv @ self._h_inv  # bird's-eye px -> normalised ideal
        self._fold_r2 = fold_radius2(self._dist)
        w, h = self.view.size_px
        # OpenCV's rectification map reads pixel (u, v) of the output from
        # distort(inv(P R) [u, v, 1]) through K: with P = I and R = H K that is
        # distort(K^-1 H^-1 [u, v, 1]), i.e. bev_to_image over the whole grid: the same
        # maps as that numpy path (a test compares them), built in C, which a short clip's
        # set-up notices.
        sx, sy = cv2.initUndistortRectifyMap(
            self._k, self._dist, self.view.homography @ self._k, np.eye(3), (w, h), cv2.CV_32FC1
        )
        if math.isfinite(self._fold_r2):
            # past the lens model's fold the maps read the frame again at a place that
            # shows something else, as bev_to_image would: there they read nothing
            m = self._to_norm.astype(np.float32)
            u = np.arange(w, dtype=np.float32)[None, :]
            v = np.arange(h, dtype=np.float32)[:, None]
            x, y, z = (m[i, 0] * u + (m[i, 1] * v + m[i, 2]) for i in range(3))
            past = x * x + y * y >= self._fold_r2 * (z * z)
            sx[past] = -1.0
            sy[past] = -1.0
        # Fixed-point maps make remap ~2x faster than float maps at equal output.
        self._map1, self._map2 = cv2.convertMaps(sx, sy, cv2.CV_16SC2)
        self._row_maps = {1: (self._map1, self._map2)}
        iw, ih = profile.image_size
        inside = (sx >= 0) & (sx <= iw - 1) & (sy >= 0) & (sy <= ih - 1)
        self.valid = inside.astype(np.uint8) * 255
        self._source = np.dstack([sx, sy])
        # what source_box needs, once: masked min and max in C (boolean indexing of the
        # maps took 21 ms a call, two calls per detector, five detectors per view set-up)
        self._extent = None
        if cv2.countNonZero(self.valid):
            x0, x1, _, _ = cv2.minMaxLoc(sx, mask=self.valid)
            y0, y1, _, _ = cv2.minMaxLoc(sy, mask=self.valid)
            self._extent = (x0, y0, x1, y1)

    def valid_mask(self, *, margin_px: int = 0) -> np.ndarray:
        """uint8 {0, 255} mask of bird's-eye pixels that come from inside the frame.

        ``margin_px`` erodes it: filters see the black outside as a dark neighbour and would
        answer at the border.
        """
        if margin_px <= 0:
            return self.valid.copy()
        k = cv2.getStructuringElement(cv2.MORPH_RECT, (2 * margin_px + 1, 2 * margin_px + 1))
        return cv2.erode(self.valid, k, borderType=cv2.BORDER_REPLICATE)

    def warp(self, image: np.ndarray) -> np.ndarray:
        """Bird's-eye image (H_bev, W_bev, C) of a raw (distorted) frame, one remap."""
        return cv2.remap(
            image, self._map1, self._map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT
        )

    def warp_column_spans(
        self,
        image: np.ndarray,
        spans: list[tuple[int, int]],
        *,
        row_step: int = 1,
        rows: tuple[int, int] | None = None,
        border: int = cv2.BORDER_CONSTANT,
    ) -> np.ndarray:
        """Only the bird's-eye columns ``x0:x1`` of each span, side by side in one image,
        and only every ``row_step``-th row (rows 0, step, 2 step, ...), of those only
        ``rows`` (r0, r1) of that sampling if given. ``border``: what fills pixels from
        outside the frame (black by default).

        Tracking narrows the work to bands around the predicted lines (Sect. 3.2.6).
        """
        if row_step not in self._row_maps:
            self._row_maps[row_step] = tuple(
                np.ascontiguousarray(m[::row_step]) for m in (self._map1, self._map2)
            )
        map1, map2 = self._row_maps[row_step]
        r = slice(*rows) if rows is not None else slice(None)
        m1 = np.hstack([map1[r, a:b] for a, b in spans])
        m2 = np.hstack([map2[r, a:b] for a, b in spans])
        return cv2.remap(image, m1, m2, cv2.INTER_LINEAR, borderMode=border)

    def bev_to_image(self, points: np.ndarray) -> np.ndarray:
        """(N, 2) bird's-eye px -> (N, 2) raw image px (distortion applied, Eq. 23-26).

        NaN where the point lies past the lens model's fold (:func:`fold_radius2`): the
        polynomial would put it back inside the frame, at a place that shows something else.
        """
        norm = apply_homography(self._to_norm, points)
        dist = distort_normalized(norm, self._dist)
        out = dist @ self._k[:2, :2].T + self._k[:2, 2]
        out[(norm**2).sum(axis=-1) >= self._fold_r2] = np.nan
        return out

    def image_to_bev(self, points: np.ndarray) -> np.ndarray:
        """(N, 2) raw image px -> (N, 2) bird's-eye px (distortion removed first)."""
        und = undistort_pixels(points, self._k, self._dist)
        return apply_homography(self.view.homography, und)

    def source_box(self, *, margin_px: int = 0) -> tuple[int, int, int, int]:
        """(x0, y0, x1, y1), the smallest rectangle of the input image the bird's-eye view
        reads (x1, y1 exclusive), grown by ``margin_px`` and clipped to the frame. Deraining
        only this box is what the detector needs (Udacity: the 1280x260 below the horizon).
        """
        iw, ih = self.profile.image_size
        if self._extent is None:
            return 0, 0, iw, ih
        lo_x, lo_y, hi_x, hi_y = self._extent
        x0, y0 = math.floor(lo_x) - margin_px, math.floor(lo_y) - margin_px
        x1, y1 = math.ceil(hi_x) + 1 + margin_px, math.ceil(hi_y) + 1 + margin_px
        return max(0, x0), max(0, y0), min(iw, x1), min(ih, y1)

    def horizon_row(self) -> float:
        """Image row (undistorted) where the road plane meets the horizon: the image of a
        bird's-eye point very far ahead (row -> -inf)."""
        far = apply_homography(self._h_inv, np.array([[self.view.vehicle_x_px, -1e7]]))
        return float(far[0, 1])
