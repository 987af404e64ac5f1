"""`--camera auto` through the CLI: set-up from the footage, camera.json, refusals."""

from __future__ import annotations

import json
from pathlib import Path

import av
import numpy as np
import pytest

from clearlane.errors import ClearlaneError
from synthetic import render_camera_road
from test_cli import assert_one_line_error, run, run_here


def write_road_clip(path, n=40, **camera):
    c = av.open(str(path), "w", format="mp4")
    s = c.add_stream("libx264", rate=25)
    s.width, s.height, s.pix_fmt = 1280, 720, "yuv420p"
    for i in range(n):
        img = render_camera_road(frame=i, seed=2, **camera)
        for p in s.encode(av.VideoFrame.from_ndarray(img, format="bgr24")):
            c.mux(p)
    for p in s.encode():
        c.mux(p)
    c.close()
    return path


@pytest.fixture(scope="module")
def road_clip(tmp_path_factory):
    return write_road_clip(
        tmp_path_factory.mktemp("clip") / "road.mp4", pitch_deg=4.0, yaw_deg=1.0, height_m=1.4
    )


def test_detect_sets_up_the_view_by_default_and_writes_a_reusable_camera(road_clip, tmp_path):
    out = tmp_path / "o"
    res = run("detect", str(road_clip), "-o", str(out), "--no-video", "--focal-px", "1000")
    assert res.returncode == 0, res.stderr
    assert "camera auto: vanishing point" in res.stderr and "confidence" in res.stderr
    summary = json.loads((out / "summary.json").read_text())
    est = summary["camera_auto"]
    assert est["pitch_deg"] == pytest.approx(4.0, abs=0.3)
    assert est["height_m"] == pytest.approx(1.4, rel=0.05)
    assert summary["found_rate"] > 0.95
    assert summary["median_width_m"] == pytest.approx(3.66, abs=0.15)
    rows = [json.loads(x) for x in (out / "lanes.jsonl").read_text().splitlines()]
    offsets = [r["offset_m"] for r in rows if r["found"]]
    assert summary["median_offset_m"] == pytest.approx(float(np.median(offsets)), abs=1e-3)
    assert abs(summary["median_offset_m"]) < 0.1  # the synthetic car drives the lane centre
    assert not any("implausible" in w for w in summary["warnings"])
    # camera.json is an ordinary profile: the next run takes it and gets the same lanes
    again = tmp_path / "again"
    res = run(
        "detect",
        str(road_clip),
        "-o",
        str(again),
        "--no-video",
        "--camera",
        str(out / "camera.json"),
    )
    assert res.returncode == 0, res.stderr
    assert "camera auto" not in res.stderr
    given = json.loads((again / "summary.json").read_text())
    assert summary["camera_set_up"] and not given["camera_set_up"]
    # its name inside is "auto": the summary names the file it came from too
    assert summary["camera_file"] is None and given["camera"] == "auto"
    assert given["camera_file"] == str((out / "camera.json").resolve())
    assert not given["warnings"]  # the profile's own size: nothing scaled
    a = [json.loads(x) for x in (out / "lanes.jsonl").read_text().splitlines()]
    b = [json.loads(x) for x in (again / "lanes.jsonl").read_text().splitlines()]
    assert [r["offset_m"] for r in a] == [r["offset_m"] for r in b]
    # given back into its own folder, it is this run's camera too: kept, and listed
    before = (out / "camera.json").read_bytes()
    res = run(
        "detect", str(road_clip), "-o", str(out), "--no-video", "--camera", str(out / "camera.json")
    )
    assert res.returncode == 0, res.stderr
    assert (out / "camera.json").read_bytes() == before
    assert json.loads((out / "summary.json").read_text())["outputs"]["camera"].endswith(
        "camera.json"
    )


def test_a_profile_of_another_aspect_ratio_is_refused_with_the_hint_and_nothing_left(
    road_clip, tmp_path
):
    import cv2

    img = cv2.resize(render_camera_road(), (1436, 720))
    cv2.imwrite(str(tmp_path / "wide.png"), img)
    out = tmp_path / "o"
    res = run_here("detect", str(tmp_path / "wide.png"), "-o", str(out), "--camera", "udacity")
    assert_one_line_error(res, "another aspect ratio", "--camera auto")
    assert not out.exists()  # no folder, no .part file


def test_plausibility_of_lane_widths():
    from clearlane.runner import plausibility_warnings

    assert plausibility_warnings([3.6] * 10, "cam") == []
    assert plausibility_warnings([4.6] * 3, "cam") == []  # too few to judge
    # a lane width given for narrow lanes moves the range with it
    assert plausibility_warnings([2.51] * 10, "auto", auto=True, lane_width_m=2.5) == []
    assert plausibility_warnings([2.51] * 10, "auto", auto=True)
    (w,) = plausibility_warnings([4.52] * 10, "udacity")
    assert "4.52 m" in w and "'udacity'" in w and "--camera auto" in w
    (w,) = plausibility_warnings([4.52] * 10, "auto", auto=True)
    assert "--focal-px" in w
    # a camera.json of an earlier auto run was given: not "give a profile", it was one
    (w,) = plausibility_warnings([4.52] * 10, "auto")
    assert "camera.json given" in w and "--camera auto" in w and "--focal-px" not in w
    # calibrated here, the view guessed: the camera is likely right, the pitch is not
    (w,) = plausibility_warnings([5.34] * 10, "cam", assumed_view=True)
    assert "assumed pitch" in w and "--road-points" in w and "another camera" not in w


def test_the_udacity_profile_on_the_p1_camera_is_called_implausible(shared_data, tmp_path):
    """The issue's case: another camera of the same aspect ratio, read with a scaled
    profile, gave 4.52 m lanes and '97.7 % found' without a word."""
    clip = shared_data / "udacity" / "p1" / "test_videos" / "solidWhiteRight.mp4"
    out = tmp_path / "o"
    res = run("detect", str(clip), "-o", str(out), "--no-video", "--camera", "udacity")
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert any("implausible" in w for w in summary["warnings"]), summary["warnings"]
    assert "warning: implausible lanes" in res.stdout
    # and the scaling itself is said, whatever the lanes come out as
    assert any(
        "'udacity' is for 1280x720 frames and was scaled to 960x540" in w
        for w in summary["warnings"]
    ), summary["warnings"]
    auto = tmp_path / "auto"
    res = run("detect", str(clip), "-o", str(auto), "--no-video")
    summary = json.loads((auto / "summary.json").read_text())
    assert summary["found_rate"] >= 0.9 and 3.4 <= summary["median_width_m"] <= 3.9
    assert not summary["warnings"]


def test_focal_options_need_camera_auto(road_clip, tmp_path):
    res = run_here(
        "detect",
        str(road_clip),
        "-o",
        str(tmp_path / "o"),
        "--camera",
        "udacity",
        "--hfov-deg",
        "70",
    )
    assert_one_line_error(res, "--camera auto")


def test_focal_and_field_of_view_together_are_refused(road_clip, tmp_path):
    """Each fixes the focal length; the focal had won silently."""
    out = tmp_path / "o"
    res = run_here(
        "detect", str(road_clip), "-o", str(out), "--focal-px", "900", "--hfov-deg", "70"
    )
    assert_one_line_error(res, "--focal-px 900", "--hfov-deg 70", "give one")
    assert not out.exists()


def test_footage_without_road_lines_is_a_clear_error(tmp_path):
    import cv2

    cv2.imwrite(str(tmp_path / "wall.png"), np.full((360, 640, 3), 120, np.uint8))
    out = tmp_path / "o"
    res = run_here("detect", str(tmp_path / "wall.png"), "-o", str(out))
    assert_one_line_error(res, "cannot set up the view", "--camera")
    assert not out.exists()


def test_eval_lanes_with_camera_auto(shared_data):
    root = shared_data / "tusimple" / "sample512"
    res = run(
        "eval",
        "lanes",
        "--gt",
        str(root / "label_data.json"),
        "--root",
        str(root),
        "--camera",
        "auto",
    )
    assert res.returncode == 0, res.stderr
    assert "camera auto: vanishing point" in res.stderr
    ego = next(line for line in res.stdout.splitlines() if line.startswith("ego_lanes"))
    assert float(ego.split("accuracy")[1].split("%")[0]) > 70.0


def test_a_view_that_stops_fitting_is_set_up_again(tmp_path):
    """The camera is knocked from 3 to 7 degrees of pitch at frame 80: the first view's
    lines stop pairing, and the run sets the view up again from recent frames."""
    path = tmp_path / "knock.mp4"
    c = av.open(str(path), "w", format="mp4")
    s = c.add_stream("libx264", rate=25)
    s.width, s.height, s.pix_fmt = 640, 360, "yuv420p"
    for i in range(240):
        img = render_camera_road(
            pitch_deg=3.0 if i < 80 else 7.0, focal_px=500.0, size=(640, 360), frame=i, seed=3
        )
        for p in s.encode(av.VideoFrame.from_ndarray(img, format="bgr24")):
            c.mux(p)
    for p in s.encode():
        c.mux(p)
    c.close()
    out = tmp_path / "o"
    res = run("detect", str(path), "-o", str(out), "--no-video", "--focal-px", "500")
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert any("set up again" in w for w in summary["warnings"]), summary["warnings"]
    assert summary["camera_auto"]["pitch_deg"] == pytest.approx(7.0, abs=0.5)
    prof = json.loads((out / "camera.json").read_text())
    assert prof["notes"]["pitch_deg"] == pytest.approx(7.0, abs=0.5)
    records = [json.loads(x) for x in (out / "lanes.jsonl").read_text().splitlines()]
    assert sum(r["found"] for r in records[-40:]) >= 36


def test_eval_lanes_with_camera_auto_sets_up_each_camera_of_a_mixed_label_file(tmp_path):
    """Two cameras in one label file (640x360 at 3 degrees of pitch, 800x600 at 6): one
    view would refuse the second shape; each size now gets a view of its own."""
    import cv2

    records = []
    for k in range(6):
        size, pitch = ((640, 360), 3.0) if k % 2 else ((800, 600), 6.0)
        img = render_camera_road(pitch_deg=pitch, focal_px=0.8 * size[0], size=size, frame=k)
        name = f"f{k}.png"
        cv2.imwrite(str(tmp_path / name), img)
        rows = list(range(size[1] // 2, size[1], 20))
        records.append({"raw_file": name, "lanes": [], "h_samples": rows})
    labels = tmp_path / "labels.json"
    labels.write_text("".join(json.dumps(r) + "\n" for r in records))
    scores = tmp_path / "scores.json"
    res = run(
        "eval",
        "lanes",
        "--gt",
        str(labels),
        "--root",
        str(tmp_path),
        "--camera",
        "auto",
        "--json",
        str(scores),
    )
    assert res.returncode == 0, res.stderr
    views = json.loads(scores.read_text())["camera_auto"]
    assert list(views) == ["800x600", "640x360"]
    # each view recovers its own camera's pitch (rendered at 6 and 3 degrees)
    assert abs(views["800x600"]["pitch_deg"] - 6.0) < 1.0
    assert abs(views["640x360"]["pitch_deg"] - 3.0) < 1.0
    assert "camera auto: 800x600, 3 sample frames" in res.stderr
    assert "camera auto: 640x360, 3 sample frames" in res.stderr
    assert res.stderr.count("camera auto: vanishing point") == 2
    assert "lanes found 100 %" in res.stdout
    # one profile for both is refused, naming the other shape
    res = run_here(
        "eval", "lanes", "--gt", str(labels), "--root", str(tmp_path), "--camera", "udacity"
    )
    assert_one_line_error(res, "does not match camera profile 'udacity'")


def test_eval_lanes_scores_what_it_finds_and_says_what_it_did_not(tmp_path):
    import cv2

    from clearlane.evaluate import frame_path

    folder = tmp_path / "data" / "clips"
    folder.mkdir(parents=True)
    records = []
    for k in range(4):
        cv2.imwrite(str(folder / f"f{k}.png"), render_camera_road(size=(640, 360), frame=k))
        records.append({"raw_file": f"clips/f{k}.png", "lanes": [], "h_samples": [200, 300]})
    root = tmp_path / "data"
    # a byte-order mark, one image labelled twice, one absolute path, one image missing
    absolute = dict(records[1], raw_file=str(folder / "f1.png"))
    gone = dict(records[0], raw_file="clips/gone.png")
    labels = tmp_path / "labels.json"
    rows = [records[0], absolute, records[2], records[3], records[3], gone]
    labels.write_text("".join(json.dumps(r) + "\n" for r in rows), encoding="utf-8-sig")
    args = ["eval", "lanes", "--gt", str(labels), "--camera", "auto"]
    res = run(*args, "--root", str(root), "--json", str(tmp_path / "s.json"))
    assert res.returncode == 0, res.stderr
    assert "1 of 6 labelled images not found, scored as frames with no lanes" in res.stderr
    assert "1 images labelled more than once" in res.stderr
    scores = json.loads((tmp_path / "s.json").read_text())
    assert scores["frames"] == 6 and scores["missing_images"] == 1
    assert scores["found_rate"] == pytest.approx(5 / 6, abs=1e-4)
    # the TuSimple habit of a path from the data set's top: read under --root
    assert frame_path(root, "/clips/f2.png") == root / "clips" / "f2.png"
    # a --root one folder too deep, or too high, is named with the one to pass
    labels.write_text("".join(json.dumps(r) + "\n" for r in records))
    res = run_here(*args, "--root", str(folder))
    assert_one_line_error(res, "none of its 4 images", f"pass --root {root}")
    res = run_here(*args, "--root", str(tmp_path))
    assert_one_line_error(res, "none of its 4 images", f"pass --root {root}")


def test_eval_lanes_says_when_labels_lie_outside_their_images(tmp_path):
    import cv2

    from clearlane.evaluate import label_outside

    cv2.imwrite(str(tmp_path / "f.png"), render_camera_road(size=(640, 360), frame=0))
    rows = [200, 250, 300, 350]
    fits = {"raw_file": "f.png", "lanes": [[-2, 250, 200, 150]], "h_samples": rows}
    assert label_outside(fits, (640, 360)) is None
    # the same frame's labels at 1280x720, as the TuSimple sample's labels are to its frames
    big = {"raw_file": "f.png", "lanes": [[-2, 700, 900, 1100]], "h_samples": [r * 2 for r in rows]}
    assert label_outside(big, (640, 360)) == "x up to 1100 in a 640 px wide image"
    low = {"raw_file": "f.png", "lanes": [[-2, 100, 100, -2]], "h_samples": [300, 400, 500, 900]}
    assert label_outside(low, (640, 360)) == "rows down to 500 in a 360 px high image"
    labels = tmp_path / "labels.json"
    labels.write_text(json.dumps(big) + "\n" + json.dumps(fits) + "\n")
    args = ["eval", "lanes", "--gt", str(labels), "--root", str(tmp_path), "--camera", "auto"]
    res = run(*args, "--json", str(tmp_path / "s.json"))
    assert res.returncode == 0, res.stderr
    assert "labels of 1 of 2 frames lie outside their images (f.png: x up to 1100" in res.stderr
    assert json.loads((tmp_path / "s.json").read_text())["labels_outside_image"] == 1
    labels.write_text(json.dumps(fits) + "\n")
    assert "outside" not in run(*args).stderr


def test_eval_lanes_lists_a_size_served_by_the_main_view(tmp_path):
    import cv2

    records = []
    for k in range(4):
        img = render_camera_road(pitch_deg=3.0, focal_px=512.0, size=(640, 360), frame=k)
        cv2.imwrite(str(tmp_path / f"f{k}.png"), img)
        records.append({"raw_file": f"f{k}.png", "lanes": [], "h_samples": [200, 250, 300]})
    cv2.imwrite(str(tmp_path / "flat.png"), np.full((180, 320, 3), 90, np.uint8))
    records.append({"raw_file": "flat.png", "lanes": [], "h_samples": [100, 150]})
    cv2.imwrite(str(tmp_path / "thumb.png"), np.full((48, 64, 3), 90, np.uint8))
    records.append({"raw_file": "thumb.png", "lanes": [], "h_samples": [20, 40]})
    labels = tmp_path / "labels.json"
    labels.write_text("".join(json.dumps(r) + "\n" for r in records))
    scores = tmp_path / "scores.json"
    args = ["--gt", str(labels), "--root", str(tmp_path), "--camera", "auto"]
    res = run("eval", "lanes", *args, "--json", str(scores))
    assert res.returncode == 0, res.stderr
    views = json.loads(scores.read_text())["camera_auto"]
    assert list(views) == ["640x360", "320x180", "64x48"]
    assert "pitch_deg" in views["640x360"] and views["320x180"]["failed"]
    assert views["64x48"]["failed"] and views["64x48"]["no_lanes"]  # scored, without lanes


def test_a_folder_that_mixes_cameras_gets_a_view_per_image_size(tmp_path):
    import cv2

    folder = tmp_path / "mixed"
    folder.mkdir()
    for k in range(6):
        size, pitch = ((640, 360), 3.0) if k % 3 else ((800, 600), 6.0)
        img = render_camera_road(pitch_deg=pitch, focal_px=0.8 * size[0], size=size, frame=k)
        cv2.imwrite(str(folder / f"f{k}.png"), img)
    out = tmp_path / "o"
    res = run("detect", str(folder), "-o", str(out))
    assert res.returncode == 0, res.stderr
    assert "camera auto: 640x360, 4 sample frames" in res.stderr
    assert "camera auto: 800x600, 2 sample frames" in res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["found_rate"] == 1.0
    main = json.loads((out / "camera.json").read_text())
    other = json.loads((out / "camera_800x600.json").read_text())
    assert main["image_size"] == [640, 360] and other["image_size"] == [800, 600]
    assert summary["outputs"]["camera_800x600"].endswith("camera_800x600.json")
    by_size = summary["camera_auto_by_size"]
    assert list(by_size) == ["800x600"] and abs(by_size["800x600"]["pitch_deg"] - 6.0) < 1.0
    assert abs(summary["camera_auto"]["pitch_deg"] - 3.0) < 1.0  # the 640x360 camera
    # a later run on one camera's images leaves no stale view of the other behind
    import shutil

    copy = shutil.copytree(out, tmp_path / "copy")  # its summary names out's files
    assert (copy / "f0_lanes.jpg").is_file()
    for k in (0, 3):
        (folder / f"f{k}.png").unlink()
    for target in (out, copy):
        res = run("detect", str(folder), "-o", str(target))
        assert res.returncode == 0, res.stderr
        assert not (target / "camera_800x600.json").exists() and (target / "camera.json").exists()
        assert not (target / "f0_lanes.jpg").exists() and (target / "f1_lanes.jpg").exists()


def _road_folder(folder, sizes_pitches):
    import cv2

    folder.mkdir(parents=True)
    for k, (size, pitch) in enumerate(sizes_pitches):
        img = render_camera_road(pitch_deg=pitch, focal_px=0.8 * size[0], size=size, frame=k)
        cv2.imwrite(str(folder / f"f{k}.png"), img)
    return folder


def test_a_size_whose_view_fails_uses_the_main_view_scaled_when_the_shape_matches(tmp_path):
    """Before sizes had views of their own, a smaller copy of the same shape was served by
    the main view scaled; a flat thumbnail that cannot set up a view still is."""
    import cv2

    from clearlane.runner import RunOptions, run_clip

    folder = _road_folder(tmp_path / "f", [((640, 360), 3.0)] * 5)
    cv2.imwrite(str(folder / "z.png"), np.full((180, 320, 3), 90, np.uint8))
    logged = []
    s = run_clip(folder, tmp_path / "o", RunOptions(derain="none", report=False), log=logged.append)
    assert s["frames"] == 6 and s["found_rate"] == pytest.approx(5 / 6)
    assert any("320x180" in m and "640x360 view, scaled" in m for m in logged), logged
    assert not (tmp_path / "o" / "camera_320x180.json").exists()
    # and the summary says so, not only the terminal
    said = [w for w in s["warnings"] if "320x180" in w]
    assert len(said) == 1 and "main view, scaled" in said[0], s["warnings"]
    saved = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert saved["warnings"] == s["warnings"]


@pytest.mark.parametrize(("thumb", "debug"), [("z", False), ("0", False), ("z", True)])
def test_a_size_of_another_shape_whose_view_fails_gets_no_lanes_not_a_refusal(
    tmp_path, thumb, debug
):
    """One unusable picture (a 64x48 thumbnail) must not stop a folder of good ones: not
    when it comes first, and not with the debug panels."""
    import cv2

    from clearlane.runner import RunOptions, run_clip

    folder = _road_folder(tmp_path / "f", [((640, 360), 3.0)] * 5)
    cv2.imwrite(str(folder / f"{thumb}.png"), np.full((48, 64, 3), 90, np.uint8))
    out = tmp_path / "o"
    s = run_clip(folder, out, RunOptions(derain="none", report=False, debug=debug))
    assert s["frames"] == 6 and s["found"] == 5
    (said,) = [w for w in s["warnings"] if "64x48" in w]
    assert "no view for the 64x48 images" in said and "no lanes" in said
    records = [json.loads(x) for x in (out / "lanes.jsonl").read_text().splitlines()]
    (thumbnail,) = [r for r in records if r["name"] == thumb]
    assert thumbnail["status"].startswith("no view for 64x48 frames")
    assert not thumbnail["found"] and (out / f"{thumb}_lanes.jpg").exists()


def test_focal_px_with_images_of_several_shapes_is_refused(tmp_path):
    folder = _road_folder(tmp_path / "f", [((640, 360), 3.0), ((800, 600), 6.0)])
    out = tmp_path / "o"
    res = run_here("detect", str(folder), "-o", str(out), "--focal-px", "500")
    assert_one_line_error(res, "--focal-px 500 with images of several shapes", "--hfov-deg")
    assert not out.exists()


def test_focal_px_scales_to_a_resized_copy_of_the_same_camera(tmp_path):
    import cv2

    from clearlane.runner import RunOptions, run_clip

    folder = _road_folder(tmp_path / "f", [((640, 360), 3.0)] * 3)
    small = render_camera_road(pitch_deg=3.0, focal_px=256.0, size=(320, 180), frame=7)
    cv2.imwrite(str(folder / "z.png"), small)
    out = tmp_path / "o"
    s = run_clip(folder, out, RunOptions(derain="none", report=False, focal_px=512.0))
    assert s["found_rate"] == 1.0
    main = json.loads((out / "camera.json").read_text())["calibration"]["camera_matrix"]
    other = json.loads((out / "camera_320x180.json").read_text())["calibration"]
    assert main[0][0] == pytest.approx(512.0) and other["camera_matrix"][0][0] == pytest.approx(
        256.0
    )


def test_a_view_given_back_from_a_mixed_folder_is_kept(tmp_path):
    import shutil

    from clearlane.runner import RunOptions, run_clip

    folder = _road_folder(tmp_path / "mixed", [((640, 360), 3.0)] * 3 + [((800, 600), 6.0)] * 2)
    out = tmp_path / "o"
    run_clip(folder, out, RunOptions(derain="none", report=False))
    view = out / "camera_800x600.json"
    only = tmp_path / "only"
    only.mkdir()
    for k in (3, 4):
        shutil.copy(folder / f"f{k}.png", only)
    s = run_clip(only, out, RunOptions(derain="none", report=False, camera=str(view)))
    assert s["found_rate"] == 1.0 and view.exists()
    assert s["outputs"]["camera_800x600"] == str(view)


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--video-scale", "0"], "--video-scale 0"),
        (["--method", "foo"], "foo"),
        (["--lines-beyond", "10"], "--lines-beyond 10"),
    ],
)
def test_options_no_clip_could_run_with_are_refused_before_the_view_is_set_up(
    tmp_path, samples, args, needle
):
    out = tmp_path / "o"
    res = run_here("detect", str(samples / "udacity_clip.mp4"), "-o", str(out), *args)
    assert_one_line_error(res, needle)
    assert "camera auto" not in res.stderr and not out.exists()


def test_new_road_points_keep_the_bonnet_the_set_up_saw(tmp_path):
    from dataclasses import replace

    from clearlane.camera.profile import CameraProfile

    cam = tmp_path / "camera.json"
    replace(CameraProfile.load("udacity"), hood_row_px=668).save(cam)
    out = tmp_path / "new.json"
    res = run("view", str(cam), "--road-points", "204,719 583,460 700,460 1120,719", "-o", str(out))
    assert res.returncode == 0, res.stderr
    assert CameraProfile.load(out).hood_row_px == 668
    # new points with an image name and no frame: the .json is what was meant
    res = run_here(
        "view", str(cam), "--road-points", "204,719 583,460 700,460 1120,719", "-o", "n.png"
    )
    assert_one_line_error(res, "needs --frame", "write a .json")


def _culane_set(root, n: int = 6):
    """CULane's layout at half its size: driver folders, a .lines.txt beside each frame
    (the ego lines every 10 rows, as x y pairs), and a list of the frames from the top."""
    import cv2

    from synthetic import ego_lines_at_rows

    scene = {"size": (820, 296), "focal_px": 710.0, "pitch_deg": 3.0}
    clip = root / "driver_00_30frame" / "0001.MP4"
    clip.mkdir(parents=True)
    rows = np.arange(295.0, 0.0, -10.0)
    names, tusimple = [], []
    for k in range(n):
        cv2.imwrite(str(clip / f"{k:05d}.jpg"), render_camera_road(frame=k, **scene))
        lanes = ego_lines_at_rows(rows, **scene)
        text = [" ".join(f"{x:.2f} {y:.0f}" for x, y in zip(xs, rows) if x >= 0) for xs in lanes]
        (clip / f"{k:05d}.lines.txt").write_text("\n".join(text) + "\n")
        names.append(f"/driver_00_30frame/0001.MP4/{k:05d}.jpg")
        tusimple.append({"raw_file": names[-1][1:], "lanes": lanes, "h_samples": rows.tolist()})
    (root / "list").mkdir()
    (root / "list" / "test.txt").write_text("\n".join(names) + "\n")
    return root / "list" / "test.txt", tusimple


def test_eval_lanes_reads_culane_labels_and_scores_the_f_measure(tmp_path):
    root = tmp_path / "CULane"
    listing, tusimple = _culane_set(root)
    res = run(
        "eval",
        "lanes",
        "--gt",
        str(listing),
        "--root",
        str(root),
        "--json",
        str(tmp_path / "c.json"),
    )
    assert res.returncode == 0, res.stderr
    assert "camera auto" in res.stderr  # CULane's camera is not TuSimple's: auto by default
    assert "CULane F-measure" in res.stdout and "ego_lanes  F1" in res.stdout
    c = json.loads((tmp_path / "c.json").read_text())
    ego = c["culane_f1"]["ego_lanes"]
    assert ego["tp"] + ego["fn"] == 12  # two ego lines labelled in each of 6 frames
    assert ego["f1"] >= 0.9
    # the same labels in TuSimple's form, at the same rows: the same TuSimple figures
    labels = tmp_path / "same.json"
    labels.write_text("".join(json.dumps(r) + "\n" for r in tusimple))
    res = run(
        "eval",
        "lanes",
        "--gt",
        str(labels),
        "--root",
        str(root),
        "--camera",
        "auto",
        "--json",
        str(tmp_path / "t.json"),
    )
    assert res.returncode == 0, res.stderr
    t = json.loads((tmp_path / "t.json").read_text())
    assert t["ego_lanes"] == pytest.approx(c["ego_lanes"], abs=1e-3)
    assert "culane_f1" not in t
    # a folder of CULane frames works as its list does
    res = run(
        "eval",
        "lanes",
        "--gt",
        str(root / "driver_00_30frame"),
        "--root",
        str(root),
        "--json",
        str(tmp_path / "f.json"),
    )
    assert res.returncode == 0, res.stderr
    assert json.loads((tmp_path / "f.json").read_text())["culane_f1"] == c["culane_f1"]
    # predictions in CULane's own form, scored again as labels: every lane matches itself
    pred = tmp_path / "pred"
    res = run("eval", "lanes", "--gt", str(listing), "--root", str(root), "--save-pred", str(pred))
    assert res.returncode == 0 and "6 .lines.txt files under" in res.stdout, res.stderr
    from clearlane.evaluate import read_culane

    again = read_culane(listing, pred)  # the predictions, read as labels (images not needed)
    assert len(again) == 6 and sum(len(r["points"]) for r in again) >= 12
    assert_one_line_error(
        run_here(
            "eval", "lanes", "--gt", str(listing), "--root", str(root), "--save-pred", str(root)
        ),
        "would overwrite the labels",
    )


def test_eval_lanes_refuses_broken_culane_labels_in_one_line(tmp_path):
    root = tmp_path / "CULane"
    listing, _ = _culane_set(root, n=2)
    clip = root / "driver_00_30frame" / "0001.MP4"
    args = ["eval", "lanes", "--gt", str(listing), "--root", str(root)]
    (clip / "00001.lines.txt").write_text("10 20 30\n")  # an x without its y
    assert_one_line_error(run_here(*args), "00001.lines.txt: line 1 is not 'x y x y ...'")
    (clip / "00001.lines.txt").unlink()
    assert_one_line_error(run_here(*args), "00001.lines.txt: no such label file")
    (tmp_path / "empty").mkdir()
    assert_one_line_error(
        run_here("eval", "lanes", "--gt", str(tmp_path / "empty"), "--root", str(tmp_path)),
        "no image with a .lines.txt beside it",
    )
    listing.write_text("\n")
    assert_one_line_error(run_here(*args), "lists no images")


def test_culane_labels_are_found_and_kept_however_the_paths_are_spelled(tmp_path, monkeypatch):
    from clearlane.evaluate import read_culane, write_culane_predictions

    root = tmp_path / "CULane"
    listing, _ = _culane_set(root, n=2)
    clip = root / "driver_00_30frame" / "0001.MP4"
    monkeypatch.chdir(tmp_path)
    # a relative folder under an absolute root: named from the root all the same
    rel = read_culane(Path("CULane/driver_00_30frame"), root)
    assert [r["raw_file"] for r in rel] == [
        f"driver_00_30frame/0001.MP4/0000{k}.jpg" for k in (0, 1)
    ]
    # an image gone, its label left: predictions for it must not land on that label
    (clip / "00001.jpg").unlink()
    records = read_culane(listing, root)
    preds = [
        dict(points=[], culane_name=r["culane_name"], label_file=r["label_file"]) for r in records
    ]
    label = clip / "00001.lines.txt"
    before = label.read_text()
    with pytest.raises(ClearlaneError, match="would overwrite the labels"):
        write_culane_predictions(preds, root)
    assert label.read_text() == before
    assert write_culane_predictions(preds, tmp_path / "pred") == 2
    assert (tmp_path / "pred" / "driver_00_30frame" / "0001.MP4" / "00001.lines.txt").is_file()


def test_the_headline_says_when_lanes_come_from_a_view_set_up_with_low_confidence(capsys):
    from clearlane.cli import _print_summary

    s = {
        "frames": 6,
        "found": 6,
        "found_rate": 1.0,
        "fps_wall": 5.0,
        "stage_ms": {},
        "outputs": {},
        "camera_auto": {"confidence": 0.3},
    }
    _print_summary(s)
    assert "(100.0 %; in a view set up with LOW confidence" in capsys.readouterr().out
    _print_summary({**s, "camera_auto": {"confidence": 0.85}})
    assert "LOW" not in capsys.readouterr().out
    _print_summary({**s, "found": 0, "found_rate": 0.0})  # nothing found: nothing to doubt
    assert "LOW" not in capsys.readouterr().out
