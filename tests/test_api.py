"""The public surface: it must not shrink silently, and importing it must not pull torch."""

from __future__ import annotations

import subprocess
import sys

import clearlane

# every public name: adding one is a decision, removing one breaks users
EXPECTED = {
    "BasicDetector",
    "BatchResult",
    "BirdsEyeMapper",
    "BirdsEyeView",
    "Calibration",
    "CalibrationReport",
    "CameraEstimate",
    "CameraProfile",
    "ClearlaneError",
    "DerainEvalResult",
    "Derainer",
    "FitFailure",
    "Frame",
    "FrameResult",
    "JsonlWriter",
    "LOOKS",
    "LaneEvalResult",
    "LaneFit",
    "LaneLine",
    "LanePipeline",
    "LaneScore",
    "LaneTracker",
    "Lanes",
    "LineKalman",
    "LookMix",
    "Origin",
    "PRESETS",
    "PairCheckConfig",
    "ProgressiveDetector",
    "RainFlicker",
    "RainGate",
    "RainNetScorer",
    "RainPairs",
    "RainParams",
    "RainSample",
    "RainScorer",
    "RainVideo",
    "RunOptions",
    "NeighbourConfig",
    "SearchConfig",
    "ThresholdConfig",
    "VideoReader",
    "VideoWriter",
    "anisotropy",
    "annotate",
    "apply_looks",
    "auto_profile",
    "binarize",
    "calibrate_camera",
    "check_pair",
    "cross_threshold",
    "default_scorer",
    "derain_box",
    "directional_energy",
    "dominant_angle_deg",
    "estimate_camera",
    "evaluate_derain",
    "evaluate_lanes",
    "fit_lane",
    "fit_lane_pair",
    "image_to_road_eq20",
    "iter_frames",
    "lab_b",
    "lane_metrics",
    "load_clean_frames",
    "look_preset",
    "mse",
    "preset",
    "profile_from_road_points",
    "psnr",
    "rain_features",
    "read_image",
    "remove_veil",
    "rgb2y",
    "road_to_image_homography",
    "run_batch",
    "run_clip",
    "run_to_outputs",
    "sample",
    "sample_frames",
    "score_frame",
    "ssim",
    "synthesize",
    "to_bgr8",
    "top_hat",
}


def test_public_api_is_the_snapshot():
    assert set(clearlane.__all__) == EXPECTED
    for name in clearlane.__all__:
        assert hasattr(clearlane, name), name


def test_import_in_a_fresh_process_needs_no_torch():
    code = "import sys, clearlane, clearlane.cli; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_result_records_are_json_ready():
    import json

    import numpy as np

    from clearlane.types import LaneFit, Lanes, Origin

    fit = LaneFit(np.array([1e-4, 0.1, 160.0]), (0.0, 479.0), 500, 1.25)
    rec = Lanes(
        3,
        fit,
        fit,
        Origin.PRIOR,
        800.0,
        0.1,
        3.7,
        0.9,
        np.zeros((2, 2), np.float32),
        None,
        {"warp": 0.5},
    ).to_record()
    again = json.loads(json.dumps(rec))
    assert again["origin"] == "prior" and again["left"]["coeffs_bev"][2] == 160.0
    assert again["right_image_px"] is None


def test_api_misuse_is_one_clear_line(tmp_path):
    # a judge's notebook session: each of these was a traceback from numpy, pathlib or
    # itertools, several calls deep
    import numpy as np
    import pytest

    import clearlane as cl
    from clearlane.errors import ClearlaneError

    clip = cl.sample("udacity_clip.mp4")
    with pytest.raises(ClearlaneError, match="sample_frames n -1"):
        cl.sample_frames(clip, n=-1)
    with pytest.raises(ClearlaneError, match="a folder, not an image"):
        cl.read_image(cl.sample("frames"))
    with pytest.raises(ClearlaneError, match="--max-frames 0"):
        cl.run_clip(clip, tmp_path / "a", cl.RunOptions(max_frames=0))
    with pytest.raises(ClearlaneError, match="--max-frames -1"):
        cl.run_to_outputs(clip, tmp_path / "b", max_frames=-1)
    with pytest.raises(ClearlaneError, match=r"a RunOptions, not dict \(RunOptions\(\*\*that\)"):
        cl.run_clip(clip, tmp_path / "c", {"max_frames": 3})
    cal = cl.Calibration.ideal((1280, 720), focal_px=1000.0)
    with pytest.raises(ClearlaneError, match=r"need 4 .* got 3"):
        cl.profile_from_road_points(cal, np.zeros((3, 2)), name="x")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists()


def test_frames_already_read_set_a_view_up():
    import clearlane as cl

    frames = cl.sample_frames(cl.sample("udacity_clip.mp4"), n=6)
    est = cl.auto_profile(frames)
    assert est.frames == 6 and est.profile.image_size == (1280, 720)
    assert cl.auto_profile(frames[0]).frames == 1


def test_evaluate_lanes_scores_the_same_whatever_the_pipeline_tracks(shared_data):
    # a tracked pipeline scored 0.948 against the untracked 0.956: each measured line was
    # reported over the whole view, and the exported points ran past its paint
    import clearlane as cl

    root = shared_data / "tusimple" / "sample512"
    labels = root / "label_data.json"
    if not labels.is_file():
        import pytest

        pytest.skip("no TuSimple sample")
    ego = [
        cl.evaluate_lanes(labels, root, p).summary()["ego_lanes"]["accuracy"]
        for p in (cl.LanePipeline("tusimple"), cl.LanePipeline("tusimple", track=False), "tusimple")
    ]
    assert ego[0] == ego[1] == ego[2]


def test_evaluate_lanes_means_agree_with_its_rows_on_unlabelled_and_missing_frames(
    samples, tmp_path
):
    """A frame without labelled lanes scores 0 as TuSimple's lane.py scores it, so the
    headline is the mean of the per-frame rows (it read 0.9457 over rows of 0.6457)."""
    import json

    import pytest

    import clearlane as cl

    rows = list(range(400, 720, 20))
    frame = {"raw_file": "frames/test2.jpg", "h_samples": rows}
    records = [
        {**frame, "lanes": [[300 + (r - 400) // 2 for r in rows]]},
        {**frame, "lanes": [[-2] * len(rows)]},  # an empty lane only: nothing labelled
        {"raw_file": "gone.jpg", "h_samples": rows, "lanes": []},  # missing, no lanes
    ]
    labels = tmp_path / "labels.json"
    labels.write_text("\n".join(json.dumps(r) for r in records))
    res = cl.evaluate_lanes(labels, samples, "udacity")
    assert res.unlabelled == ["frames/test2.jpg", "gone.jpg"]
    assert res.summary()["frames_without_labelled_lanes"] == 2
    mean = sum(f["accuracy"] for f in res.per_frame) / len(res.per_frame)
    assert res.all_lanes.accuracy == pytest.approx(mean, abs=1e-4)
    # the empty lane is matched as lane.py matches it: by the rows a prediction leaves out
    assert 0.0 < res.per_frame[1]["accuracy"] < 0.85 and res.per_frame[2]["accuracy"] == 0.0
