from __future__ import annotations

import cv2
import numpy as np
import pytest

from clearlane.camera.calibration import calibrate_camera, list_images
from clearlane.errors import ClearlaneError


def render_board(path, k, dist, rvec, tvec, pattern=(9, 6), size=(960, 720)):
    """A photo of a (cols+1)x(rows+1)-square chessboard seen by camera k with distortion."""
    cols, rows = pattern
    sq = 60
    board = np.zeros(((rows + 1) * sq + 2 * sq, (cols + 1) * sq + 2 * sq), np.uint8) + 255
    for r in range(rows + 1):
        for c in range(cols + 1):
            if (r + c) % 2 == 0:
                board[sq + r * sq : sq + (r + 1) * sq, sq + c * sq : sq + (c + 1) * sq] = 0
    w, h = size
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    und = cv2.undistortPoints(np.column_stack([u.ravel(), v.ravel()]).reshape(-1, 1, 2), k, dist)
    rays = np.column_stack([und.reshape(-1, 2), np.ones(u.size)])
    r_mat, _ = cv2.Rodrigues(rvec)
    # intersect rays with the board plane z = 0 (board units: one square = 1)
    n = r_mat[:, 2]
    t = (n @ tvec) / (rays @ n)
    pts = (rays * t[:, None] - tvec) @ r_mat
    bx = (pts[:, 0] + 1) * sq  # inner corner (0, 0) sits one square in from the border square
    by = (pts[:, 1] + 1) * sq
    img = cv2.remap(
        board,
        (bx + sq).reshape(h, w).astype(np.float32),
        (by + sq).reshape(h, w).astype(np.float32),
        cv2.INTER_LINEAR,
        borderValue=255,
    )
    cv2.imwrite(str(path), img)


@pytest.fixture(scope="module")
def boards(tmp_path_factory):
    k = np.array([[800.0, 0, 480], [0, 800.0, 360], [0, 0, 1]])
    dist = np.array([-0.2, 0.05, 0.0, 0.0, 0.0])
    folder = tmp_path_factory.mktemp("boards")
    rng = np.random.default_rng(0)
    for i in range(8):
        rvec = np.array([rng.uniform(-0.4, 0.4), rng.uniform(-0.4, 0.4), rng.uniform(-0.2, 0.2)])
        tvec = np.array(
            [-4.0 + rng.uniform(-1, 1), -2.5 + rng.uniform(-1, 1), 14.0 + rng.uniform(-2, 2)]
        )
        render_board(folder / f"b{i}.png", k, dist, rvec, tvec)
    (folder / "blank.png").write_bytes(
        cv2.imencode(".png", np.full((720, 960), 200, np.uint8))[1].tobytes()
    )
    return folder, k, dist


def test_calibration_recovers_known_intrinsics(boards):
    folder, _, _ = boards
    rep = calibrate_camera(list_images(folder), pattern=(9, 6))
    cal = rep.calibration
    assert rep.skipped == (str(folder / "blank.png"),)
    assert cal.rms_px < 0.5
    np.testing.assert_allclose(np.diag(cal.camera_matrix)[:2], [800, 800], rtol=0.02)
    np.testing.assert_allclose(cal.camera_matrix[:2, 2], [480, 360], atol=8)
    assert cal.dist_coeffs[0] == pytest.approx(-0.2, abs=0.05)


def test_too_few_boards_is_a_refusal(boards):
    folder, *_ = boards
    with pytest.raises(ClearlaneError, match="found in 0 of 1"):
        calibrate_camera([folder / "blank.png"], pattern=(9, 6))
    with pytest.raises(ClearlaneError, match="check --pattern"):
        calibrate_camera(list_images(folder), pattern=(7, 5))
    # the folder itself, and the CLI's spelling of the pattern (a str folder was read one
    # character at a time, "9x6" failed to unpack)
    with pytest.raises(ClearlaneError, match="check --pattern"):
        calibrate_camera(str(folder), pattern="7x5")
    with pytest.raises(ClearlaneError, match=r"pattern '9 by 6'"):
        calibrate_camera(str(folder), pattern="9 by 6")


def test_udacity_chessboards_calibrate_below_1_5_px(shared_data):
    rep = calibrate_camera(list_images(shared_data / "udacity" / "camera_cal"), pattern=(9, 6))
    assert rep.calibration.rms_px < 1.5
    assert len(rep.used) >= 15


def test_missing_calibration_folder():
    with pytest.raises(ClearlaneError, match="no such file or folder"):
        list_images("/nonexistent/boards")
