import numpy as np
import pytest

from clearlane.camera.profile import BirdsEyeMapper
from clearlane.camera.synthetic import SyntheticRoad, ego_lines_at_rows, render_camera_road

CAMERAS = [
    # pitch, yaw (deg), focal (px), height (m), bonnet rows
    (3.0, 0.0, 1000.0, 1.5, 0),
    (5.0, 2.0, 900.0, 1.3, 60),
    (1.5, -3.0, 1100.0, 1.8, 0),
    (6.0, -1.0, 950.0, 3.0, 40),
]


@pytest.mark.parametrize(("pitch", "yaw", "focal", "height", "hood"), CAMERAS)
def test_ground_truth_rows_fall_on_the_rendered_paint(pitch, yaw, focal, height, hood):
    img = render_camera_road(
        pitch_deg=pitch, yaw_deg=yaw, focal_px=focal, height_m=height, hood_px=hood, seed=1
    )
    rows = np.arange(400, 720, 10)
    left, right = ego_lines_at_rows(
        rows, pitch_deg=pitch, yaw_deg=yaw, focal_px=focal, height_m=height, hood_px=hood
    )
    seen = [(r, c) for r, c in zip(rows, left, strict=True) if c >= 0]
    assert len(seen) >= 20
    # the left line is solid yellow paint (BGR 40, 200, 230) on grey asphalt (~95)
    b, g, rr = np.array([img[r, round(c)] for r, c in seen], float).T
    assert np.median(rr - b) > 80 and np.median(g) > 150
    # under the bonnet or off the frame there is no line to find
    assert all(c == -2 for r, c in zip(rows, right, strict=True) if r >= 720 - hood)
    assert all(c == -2 or 0 <= c < 1280 for c in right)


@pytest.mark.parametrize(
    ("roll", "k1", "curve"), [(2.0, 0.0, 0.0), (0.0, -0.2, 0.0), (-1.5, -0.1, 0.0), (0, 0, -2e-3)]
)
def test_ground_truth_follows_a_rolled_camera_a_distorting_lens_and_a_curve(roll, k1, curve):
    kw = {"focal_px": 700.0, "roll_deg": roll, "k1": k1, "curvature_per_m": curve}
    img = render_camera_road(outer_lines=False, seed=2, **kw)
    rows = np.arange(420, 720, 8)
    left, _ = ego_lines_at_rows(rows, **kw)
    seen = [(r, c) for r, c in zip(rows, left, strict=True) if c >= 0]
    assert len(seen) >= 25
    b, g, rr = np.array([img[r, round(c)] for r, c in seen], float).T
    assert np.median(rr - b) > 80 and np.median(g) > 150
    # and the lens bends the line: its columns are not those of the ideal camera
    if k1 or curve:
        ideal, _ = ego_lines_at_rows(rows, focal_px=700.0, roll_deg=roll)
        assert np.abs(np.subtract(left, ideal))[np.array(left) >= 0].max() > 2


def test_clutter_is_one_draw_per_seed_that_moves_with_the_road():
    from clearlane.camera.synthetic import SyntheticRoad

    road = SyntheticRoad(clutter=True)
    a, again, later = road.render(seed=3), road.render(seed=3), road.render(frame=2, seed=3)
    np.testing.assert_array_equal(a, again)
    assert not np.array_equal(a, SyntheticRoad().render(seed=3))
    assert not np.array_equal(a, road.render(seed=4))
    # the car ahead keeps its place in the frame while the road moves under it
    dark = (a.max(axis=2) < 45) & (later.max(axis=2) < 45)
    assert dark[: 720 // 2 + 60].sum() > 200


def test_worn_paint_stays_brighter_than_the_surface_under_it():
    # the solid left line against the road 0.3 m to its right, on every labelled row the
    # car ahead does not hide, over cluttered roads of many seeds (worn paint, concrete,
    # shadows): a line labelled as ground truth must be there to be seen
    rows = np.arange(420, 715, 3)
    for seed in range(12):
        road = SyntheticRoad(clutter=True, outer_lines=False, focal_px=900.0)
        img = road.render(seed=seed).astype(int)
        left, _ = road.ego_lines_at_rows(rows, max_ahead_m=60.0)
        beside, _ = SyntheticRoad(lane_width_m=road.lane_width_m - 0.6).ego_lines_at_rows(
            rows, max_ahead_m=60.0
        )
        contrast = []
        for r, c, cb in zip(rows, left, beside, strict=True):
            line, side = img[r, round(c)], img[r, round(cb)]
            if c >= 0 and cb >= 0 and min(line.max(), side.max()) > 45:
                contrast.append(line[2] - side[2])
        assert len(contrast) > 40, seed
        # (worn paint blended towards asphalt grey gave 7 levels over concrete, seed 0)
        assert np.percentile(contrast, 5) > 20, (seed, np.percentile(contrast, 5))


@pytest.mark.parametrize(("pitch", "yaw", "focal", "height", "hood"), CAMERAS)
def test_the_true_profile_sees_the_ego_lines_straight_and_one_lane_apart(
    pitch, yaw, focal, height, hood
):
    road = SyntheticRoad(
        pitch_deg=pitch,
        yaw_deg=yaw,
        focal_px=focal,
        height_m=height,
        hood_px=hood,
        lane_width_m=3.4,
    )
    prof = road.true_profile()
    assert prof.hood_row_px == (720 - hood if hood else None)
    mapper = BirdsEyeMapper(prof)
    view = mapper.view
    rows = np.arange(380, 720, 5)
    xs = []
    for line in road.ego_lines_at_rows(rows, max_ahead_m=60.0):
        pts = np.array([(c, r) for r, c in zip(rows, line, strict=True) if c >= 0], float)
        bev = mapper.image_to_bev(pts)
        inside = (bev[:, 1] >= 0) & (bev[:, 1] < view.size_px[1])
        assert inside.sum() >= 10
        xs.append(bev[inside, 0])
    left, right = xs
    # a straight road through its own camera: each line one column, 3.4 m apart, and the
    # camera (the view's vehicle column) midway between them
    assert np.ptp(left) < 1.0 and np.ptp(right) < 1.0
    lane_px = 3.4 / view.m_per_px[0]
    assert np.median(right) - np.median(left) == pytest.approx(lane_px, rel=0.01)
    assert 0.5 * (np.median(right) + np.median(left)) == pytest.approx(view.vehicle_x_px, abs=1.0)
