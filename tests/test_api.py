"""The public surface: it must not shrink silently, and importing it must not pull torch."""

from __future__ import annotations

import subprocess
import sys

import clearlane

EXPECTED = {
    "BirdsEyeMapper",
    "BirdsEyeView",
    "Calibration",
    "CameraProfile",
    "ClearlaneError",
    "FitFailure",
    "Frame",
    "HoughDetector",
    "LaneFit",
    "LanePipeline",
    "LaneTracker",
    "Lanes",
    "Origin",
    "ProgressiveDetector",
    "annotate",
    "binarize",
    "calibrate_camera",
    "evaluate_lanes",
    "iter_frames",
    "read_image",
    "score_frame",
    "run_to_outputs",
}


def test_public_api_does_not_shrink():
    assert EXPECTED <= set(clearlane.__all__)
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
