from __future__ import annotations

import math

import numpy as np
import pytest

from clearlane.camera.calibration import Calibration, distort_normalized, fold_radius2
from clearlane.camera.profile import BirdsEyeMapper, CameraProfile
from clearlane.camera.view import (
    BirdsEyeView,
    apply_homography,
    image_to_road_eq20,
    metric_aspect,
    road_to_image_homography,
)
from clearlane.errors import ClearlaneError
from synthetic import synthetic_profile

K = np.array([[1000.0, 0, 640], [0, 1000.0, 360], [0, 0, 1]])


@pytest.mark.parametrize("pitch_deg", [1.0, 4.0, 12.0])
@pytest.mark.parametrize("yaw_deg", [-5.0, 0.0, 3.0])
def test_homography_agrees_with_the_chapters_eq20(pitch_deg, yaw_deg):
    pitch, yaw = np.radians(pitch_deg), np.radians(yaw_deg)
    road = np.array([[-1.8, 8.0], [1.8, 8.0], [0.5, 25.0], [-3.0, 40.0]])
    img = apply_homography(
        road_to_image_homography(K, pitch_rad=pitch, yaw_rad=yaw, height_m=1.4), road
    )
    back = image_to_road_eq20(img, K, pitch_rad=pitch, yaw_rad=yaw, height_m=1.4)
    np.testing.assert_allclose(back, road, atol=1e-9)


def test_extrinsic_view_is_metric():
    view = BirdsEyeView.from_extrinsics(
        K,
        pitch_rad=0.05,
        yaw_rad=0.0,
        height_m=1.5,
        x_range_m=(-4, 4),
        y_range_m=(5, 25),
        size_px=(400, 500),
    )
    assert view.m_per_px == pytest.approx((0.02, 0.04))
    assert view.vehicle_x_px == pytest.approx(200.0)
    h = road_to_image_homography(K, pitch_rad=0.05, yaw_rad=0.0, height_m=1.5)
    # road point (1 m right, 15 m ahead) -> bird's-eye (250, 250)
    img = apply_homography(h, np.array([[1.0, 15.0]]))
    np.testing.assert_allclose(apply_homography(view.homography, img), [[250.0, 250.0]], atol=1e-6)
    assert metric_aspect(K, view.homography) == pytest.approx(2.0, rel=1e-9)


@pytest.mark.parametrize("yaw_deg", [-2.0, 0.0, 2.0])
def test_a_view_from_road_points_puts_the_camera_at_its_foot_point(yaw_deg):
    # exact images of a lane's line centres at 8 and 30 m, the camera 0.4 m right of the
    # lane centre: the view from the quad puts the camera where the extrinsic view does
    pitch, yaw, height = np.radians(2.0), np.radians(yaw_deg), 1.4
    h = road_to_image_homography(K, pitch_rad=pitch, yaw_rad=yaw, height_m=height)
    road = np.array([[-2.23, 8.0], [-2.23, 30.0], [1.43, 30.0], [1.43, 8.0]])
    src = apply_homography(h, road)
    dst = np.array([[100.0, 440.0], [100.0, 0.0], [200.0, 0.0], [200.0, 440.0]])
    view = BirdsEyeView.from_quad(
        src, dst, size_px=(300, 480), m_per_px=(0.0366, 0.05), camera_matrix=K
    )
    offset_m = (view.vehicle_x_px - 150.0) * 0.0366
    assert offset_m == pytest.approx(0.4, abs=1e-6)


def test_distortion_matches_opencv():
    import cv2

    dist = np.array([-0.25, 0.05, 0.001, -0.0005, 0.01])
    pts = np.random.default_rng(0).uniform(-0.6, 0.6, (50, 2))
    ours = distort_normalized(pts, dist)
    obj = np.column_stack([pts, np.ones(50)]).astype(np.float64)
    ref, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), np.eye(3), dist)
    np.testing.assert_allclose(ours, ref.reshape(-1, 2), atol=1e-12)


@pytest.fixture(scope="module")
def udacity():
    return CameraProfile.load("udacity")


def test_image_bev_round_trip_with_distortion(udacity):
    m = BirdsEyeMapper(udacity)
    bev = np.column_stack([np.linspace(20, 460, 30), np.linspace(10, 470, 30)])
    back = m.image_to_bev(m.bev_to_image(bev))
    np.testing.assert_allclose(back, bev, atol=1e-3)


@pytest.mark.parametrize(
    "dist",
    [
        [-0.25, 0, 0, 0, 0],
        [-0.24667, -0.02544, -0.00067, 0.00013, 0.010666],  # the Udacity lens
        [-0.1, 0.02, 0, 0, -0.01],
    ],
)
def test_the_fold_is_where_the_lens_model_stops_growing(dist):
    r2 = fold_radius2(np.array(dist))
    r = np.linspace(0, 1.5 * math.sqrt(r2), 4001)
    xy = np.column_stack([r, np.zeros_like(r)])
    grown = distort_normalized(xy, np.array(dist[:2] + [0, 0] + dist[4:]))[:, 0]
    rising = np.diff(grown) > 0
    assert rising[r[1:] ** 2 < r2].all()  # one-to-one up to the fold
    assert not rising[r[:-1] ** 2 > r2 * 1.01].any()  # and turned back past it
    if dist[1:] == [0, 0, 0, 0]:
        assert r2 == pytest.approx(-1 / (3 * dist[0]))


def test_no_fold_without_barrel_distortion():
    assert fold_radius2(np.zeros(5)) == math.inf
    assert fold_radius2(np.array([0.1, 0.01, 0, 0, 0])) == math.inf


def test_points_past_the_lens_fold_map_to_nothing(udacity):
    # a line a view's width to the left runs off the frame's side; past the fold the
    # polynomial would bring it back into the picture (the demo's line -2 did)
    m = BirdsEyeMapper(udacity)
    w, h = m.view.size_px
    bev = np.column_stack([np.full(200, -1.0 * w), np.linspace(0, h - 1, 200)])
    img = m.bev_to_image(bev)
    ok = np.isfinite(img).all(axis=1)
    assert 0 < ok.sum() < len(ok)
    norm = (apply_homography(m.view.inverse, bev) - m._k[:2, 2]) / np.diag(m._k)[:2]
    np.testing.assert_array_equal(
        ~ok, (norm**2).sum(axis=1) >= fold_radius2(udacity.calibration.dist_coeffs)
    )
    assert np.all(np.diff(img[ok, 0]) < 0)  # nearer is further left: it never turns back


def test_warp_samples_where_bev_to_image_says(udacity):
    m = BirdsEyeMapper(udacity)
    img = np.zeros((720, 1280, 3), np.uint8)
    u, v = np.meshgrid(np.arange(1280), np.arange(720))
    img[..., 0] = (u // 5) % 256  # a coordinate-coded image
    img[..., 1] = (v // 3) % 256
    top = m.warp(img)
    for p in [(100, 100), (240, 300), (400, 450)]:
        x, y = m.bev_to_image(np.array([p], float))[0]
        assert abs(int(top[p[1], p[0], 0]) - (x // 5) % 256) <= 1
        assert abs(int(top[p[1], p[0], 1]) - (y // 3) % 256) <= 1


@pytest.mark.parametrize("row_step", [1, 2, 3])
def test_column_spans_are_the_full_warps_columns_and_rows(udacity, row_step):
    m = BirdsEyeMapper(udacity)
    img = np.random.default_rng(0).integers(0, 256, (720, 1280, 3), dtype=np.uint8)
    spans = [(30, 130), (300, 420)]
    strips = m.warp_column_spans(img, spans, row_step=row_step)
    full = m.warp(img)[::row_step]
    np.testing.assert_array_equal(strips, np.hstack([full[:, a:b] for a, b in spans]))


def test_straight_road_lines_come_out_vertical_and_parallel(shared_data, udacity):
    from clearlane.io.sources import read_image
    from clearlane.lanes.detectors import ProgressiveDetector

    det = ProgressiveDetector(udacity)
    for name in ("straight_lines1", "straight_lines2"):
        lanes = det(read_image(shared_data / "udacity" / "test_images" / f"{name}.jpg"))
        for fit in (lanes.left, lanes.right):
            xs = fit.x_at(np.array([0.0, 479.0]))
            assert abs(xs[1] - xs[0]) < 12  # < 28 cm drift over 32 m: vertical
        widths = lanes.right.x_at(np.arange(0, 480, 60.0)) - lanes.left.x_at(
            np.arange(0, 480, 60.0)
        )
        assert np.ptp(widths) * udacity.view.m_per_px[0] < 0.25  # parallel within 25 cm


def test_scaled_profile_is_exact(udacity):
    half = udacity.for_image_size((640, 360))
    full_m, half_m = BirdsEyeMapper(udacity), BirdsEyeMapper(half)
    bev = np.array([[100.0, 50.0], [300.0, 400.0]])
    np.testing.assert_allclose(half_m.bev_to_image(bev), full_m.bev_to_image(bev) / 2, atol=1e-9)


def test_other_aspect_ratio_is_refused(udacity):
    with pytest.raises(ClearlaneError, match="aspect ratio"):
        udacity.for_image_size((1280, 1024))
    # a view --camera auto set up: the hint is not "use --camera auto"
    auto = CameraProfile("auto", udacity.calibration, udacity.view, {})
    with pytest.raises(ClearlaneError, match="one view serves one camera") as e:
        auto.for_image_size((1280, 1024))
    assert "use --camera auto" not in str(e.value)


def test_profile_round_trips_through_json(tmp_path, udacity):
    p = udacity.save(tmp_path / "cam.json")
    again = CameraProfile.load(p)
    np.testing.assert_array_equal(again.view.homography, udacity.view.homography)
    np.testing.assert_array_equal(again.calibration.dist_coeffs, udacity.calibration.dist_coeffs)
    assert again.image_size == udacity.image_size
    assert not (tmp_path / "cam.json.part").exists()
    assert again.hood_row_px is None  # the bundled profiles know of no bonnet


def test_the_bonnet_row_round_trips_and_scales(tmp_path, udacity):
    from dataclasses import replace

    with_hood = replace(udacity, hood_row_px=660)
    again = CameraProfile.load(with_hood.save(tmp_path / "cam.json"))
    assert again.hood_row_px == 660
    assert again.for_image_size((640, 360)).hood_row_px == 330
    # a bonnet in the last row stays a row of the smaller frame, as a profile file needs
    assert replace(udacity, hood_row_px=719).for_image_size((640, 360)).hood_row_px == 359


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d["calibration"].pop("camera_matrix"), "missing field 'camera_matrix'"),
        (lambda d: d["view"].__setitem__("m_per_px", [float("nan"), 0.1]), "NaN"),
        (lambda d: d["view"].__setitem__("homography", [[1, 0], [0, 1]]), "shape"),
        (lambda d: d.pop("view"), "needs both"),
        (lambda d: d["view"].__setitem__("homography", [[0] * 3] * 3), "singular"),
        (lambda d: d.__setitem__("hood_row_px", 5000), "hood_row_px"),
        (lambda d: d.__setitem__("hood_row_px", "low"), "hood_row_px"),
    ],
)
def test_bad_profiles_are_refused_with_the_field_named(tmp_path, udacity, edit, match):
    d = udacity.to_dict()
    edit(d)
    import json

    f = tmp_path / "bad.json"
    f.write_text(json.dumps(d).replace("NaN", "NaN"))
    with pytest.raises(ClearlaneError, match=match):
        CameraProfile.load(f)


def test_unknown_profile_lists_the_bundled_ones():
    with pytest.raises(ClearlaneError, match="udacity, tusimple"):
        CameraProfile.load("nope.json")


def test_synthetic_profile_maps_the_road_centre_to_the_vehicle_column():
    prof = synthetic_profile()
    m = BirdsEyeMapper(prof)
    # the principal point's column in the image is straight ahead
    bev = m.image_to_bev(np.array([[prof.calibration.camera_matrix[0, 2], 600.0]]))
    assert bev[0, 0] == pytest.approx(prof.view.vehicle_x_px, abs=1e-6)


def test_ideal_calibration_has_no_distortion():
    cal = Calibration.ideal((640, 480), 500.0)
    assert not cal.dist_coeffs.any() and cal.camera_matrix[0, 2] == pytest.approx(319.5)


def test_horizon_of_the_synthetic_camera():
    prof = synthetic_profile()
    k = prof.calibration.camera_matrix
    # pitched 3 degrees down: the horizon sits f * tan(3 deg) above the principal point
    expected = k[1, 2] - k[1, 1] * np.tan(np.radians(3.0))
    assert BirdsEyeMapper(prof).horizon_row() == pytest.approx(expected, abs=0.5)
