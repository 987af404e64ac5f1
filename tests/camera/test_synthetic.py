import numpy as np
import pytest

from clearlane.camera.synthetic import ego_lines_at_rows, render_camera_road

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
