"""Chessboard calibration: intrinsics and the distortion of Eq. 23-26 (chapter Sect. 3.2.2)."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np

from ..errors import ClearlaneError

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp")


@dataclass(frozen=True)
class Calibration:
    """Pinhole intrinsics plus OpenCV's 5-term distortion.

    Attributes:
        camera_matrix: (3, 3) float64, ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` in pixels.
        dist_coeffs: (5,) float64 ``(k1, k2, p1, p2, k3)``: radial Eq. 23-24, tangential Eq. 25-26.
        image_size: (width, height) the intrinsics refer to.
        rms_px: RMS reprojection error of the calibration, pixels (NaN when not calibrated).
        boards_used: number of chessboard views behind it.
    """

    camera_matrix: np.ndarray
    dist_coeffs: np.ndarray
    image_size: tuple[int, int]
    rms_px: float = float("nan")
    boards_used: int = 0

    def scaled_to(self, size: tuple[int, int]) -> Calibration:
        """The same camera at another resolution of the same aspect ratio.

        Focal lengths and principal point scale with the image; the distortion acts on
        normalised coordinates and is unchanged, so this is exact.
        """
        sx, sy = size[0] / self.image_size[0], size[1] / self.image_size[1]
        k = self.camera_matrix.copy()
        k[0] *= sx
        k[1] *= sy
        return replace(self, camera_matrix=k, image_size=(int(size[0]), int(size[1])))

    @staticmethod
    def ideal(
        image_size: tuple[int, int], focal_px: float, *, principal_x_px: float | None = None
    ) -> Calibration:
        """A distortion-free camera with the principal point at the image centre (or at
        column ``principal_x_px``: a frame cropped off centre)."""
        w, h = image_size
        cx = (w - 1) / 2 if principal_x_px is None else float(principal_x_px)
        k = np.array([[focal_px, 0, cx], [0, focal_px, (h - 1) / 2], [0, 0, 1]], float)
        return Calibration(k, np.zeros(5), (int(w), int(h)))


@dataclass(frozen=True)
class CalibrationReport:
    """What :func:`calibrate_camera` did: the calibration and the boards it could not use."""

    calibration: Calibration
    used: tuple[str, ...]
    skipped: tuple[str, ...]


def list_images(source: str | Path | Sequence[str | Path]) -> list[Path]:
    """Image files named by a folder, a glob-free list of files, or a single file (sorted)."""
    items = [source] if isinstance(source, (str, Path)) else list(source)
    files: list[Path] = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            from ..io.sources import visible

            files += sorted(
                f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES and visible(f)
            )
        elif p.exists():
            files.append(p)
        else:
            raise ClearlaneError(f"{p}: no such file or folder")
    return files


def find_chessboard(gray: np.ndarray, pattern: tuple[int, int]) -> np.ndarray | None:
    """Subpixel inner corners (N, 1, 2) float32 of a ``pattern`` = (cols, rows) board, or None."""
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
    ok, corners = cv2.findChessboardCorners(gray, pattern, flags=flags)
    if not ok:
        return None
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 40, 1e-3)
    return cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1), criteria)


def calibrate_camera(
    images: Iterable[str | Path],
    *,
    pattern: tuple[int, int] = (9, 6),
    square_size_m: float = 1.0,
    min_boards: int = 5,
) -> CalibrationReport:
    """Calibrate from chessboard photos (Zhang's method via ``cv2.calibrateCamera``).

    Args:
        images: image files, all from one camera at one resolution, or a folder of them.
        pattern: inner corners as (columns, rows), e.g. (9, 6) (or ``"9x6"``).
        square_size_m: side of one square; only scales the board poses, not the intrinsics.
        min_boards: fewer usable views than this is refused: a calibration from two or three
            boards fits the noise and undistorts worse than none.

    Raises:
        ClearlaneError: unreadable image, mixed sizes, too few boards found, a pattern
            under 3x3 inner corners or a square size that is not a positive number.
    """
    if isinstance(images, (str, Path)):  # a folder as a str was read character by character
        images = list_images(images)
    given = pattern
    if isinstance(pattern, str):  # the CLI's spelling, 9x6
        try:
            pattern = tuple(int(v) for v in pattern.lower().split("x"))
        except ValueError:
            pattern = ()
    if len(pattern) != 2:
        raise ClearlaneError(
            f"pattern {given!r}: give the inner corners as (columns, rows), e.g. (9, 6)"
        )
    cols, rows = pattern
    if min(cols, rows) < 3:
        raise ClearlaneError(
            f"--pattern {cols}x{rows}: a chessboard needs at least 3x3 inner corners "
            "(count the corners where four squares meet, e.g. 9x6)"
        )
    if not (math.isfinite(square_size_m) and square_size_m > 0):
        raise ClearlaneError(
            f"--square-size {square_size_m}: give the square's side in metres, > 0"
        )
    board = np.zeros((cols * rows, 3), np.float32)
    board[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_size_m
    object_pts, image_pts, used, skipped = [], [], [], []
    size: tuple[int, int] | None = None
    for path in images:
        gray = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if gray is None:
            raise ClearlaneError(
                f"{path}: not a readable image; remove it or convert it to PNG/JPEG"
            )
        this = (gray.shape[1], gray.shape[0])
        if size is None:
            size = this
        elif abs(this[0] - size[0]) > 2 or abs(this[1] - size[1]) > 2:
            # Some public sets have 1-px-off photos; beyond that it is another camera mode.
            raise ClearlaneError(
                f"{path}: size {this[0]}x{this[1]} differs from {size[0]}x{size[1]}; "
                "calibrate one resolution at a time"
            )
        corners = find_chessboard(gray, pattern)
        if corners is None:
            skipped.append(str(path))
            continue
        object_pts.append(board)
        image_pts.append(corners)
        used.append(str(path))
    if size is None:
        raise ClearlaneError("no calibration images given")
    if len(used) < min_boards:
        raise ClearlaneError(
            f"chessboard {cols}x{rows} found in {len(used)} of {len(used) + len(skipped)} images, "
            f"need at least {min_boards}; check --pattern (inner corners, e.g. 9x6) or add photos"
        )
    rms, k, dist, _, _ = cv2.calibrateCamera(object_pts, image_pts, size, None, None)
    calib = Calibration(
        camera_matrix=np.asarray(k, float),
        dist_coeffs=np.asarray(dist, float).ravel()[:5],
        image_size=size,
        rms_px=float(rms),
        boards_used=len(used),
    )
    return CalibrationReport(calib, tuple(used), tuple(skipped))


def distort_normalized(xy: np.ndarray, dist_coeffs: np.ndarray) -> np.ndarray:
    """Apply radial (Eq. 23-24) and tangential (Eq. 25-26) distortion to normalised points.

    Args:
        xy: (..., 2) ideal normalised coordinates ``K^-1 [u, v, 1]``.
        dist_coeffs: (5,) ``(k1, k2, p1, p2, k3)``.

    Returns:
        (..., 2) distorted normalised coordinates (OpenCV's model; the chapter's equations
        written as one forward map).
    """
    k1, k2, p1, p2, k3 = (float(v) for v in np.asarray(dist_coeffs, float).ravel()[:5])
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return np.stack([xd, yd], axis=-1)


def fold_radius2(dist_coeffs: np.ndarray) -> float:
    """The squared normalised radius past which the radial model (Eq. 23-24) stops growing
    with the ideal radius (``inf`` if it never does).

    A barrel lens's polynomial, fitted to the frame, turns back outside it: ideal points
    beyond ``r^2 = fold_radius2`` land back inside the picture, where no lens sees them.
    d/dr [r (1 + k1 r^2 + k2 r^4 + k3 r^6)] = 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3 with s = r^2:
    the smallest positive root of that.
    """
    k1, k2, _, _, k3 = (float(v) for v in np.asarray(dist_coeffs, float).ravel()[:5])
    roots = np.roots([7 * k3, 5 * k2, 3 * k1, 1.0]) if (k1 or k2 or k3) else []
    real = [r.real for r in roots if abs(r.imag) < 1e-12 and r.real > 0]
    return float(min(real, default=math.inf))


def undistort_pixels(
    points_px: np.ndarray, camera_matrix: np.ndarray, dist_coeffs: np.ndarray
) -> np.ndarray:
    """(N, 2) raw pixels -> (N, 2) undistorted pixels (the inverse of Eq. 23-26).

    Iterates to convergence: ``cv2.undistortPoints``' fixed 5 iterations leave errors of
    several pixels near the corners of a strongly distorted lens (k1 = -0.25 here).
    """
    p = np.asarray(points_px, np.float64).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    und = cv2.undistortPointsIter(p, camera_matrix, dist_coeffs, None, camera_matrix, criteria)
    return und.reshape(-1, 2)
