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
