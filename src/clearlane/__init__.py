"""clearlane: lane-marker detection and tracking for car-camera video, robust to rain.

Lanes (chapter Sect. 3), synthetic rain (Sect. 2.1) and image metrics (Sect. 4).

>>> import clearlane as cl
>>> pipe = cl.LanePipeline("udacity")                       # doctest: +SKIP
>>> lanes = pipe.process(cl.read_image("frame.jpg"))         # doctest: +SKIP
>>> lanes.offset_m, lanes.curvature_m                        # doctest: +SKIP
"""

# private names: dir(clearlane) listed pathlib's Path and importlib's resources
from importlib import resources as _resources
from pathlib import Path as _Path

from .batch import BatchResult, run_batch
from .camera.auto import CameraEstimate, auto_profile, estimate_camera, sample_frames
from .camera.calibration import Calibration, CalibrationReport, calibrate_camera
from .camera.profile import BirdsEyeMapper, CameraProfile, profile_from_road_points
from .camera.view import BirdsEyeView, image_to_road_eq20, road_to_image_homography
from .derain.infer import Derainer
from .derain.veil import remove_veil
from .errors import ClearlaneError
from .evaluate import DerainEvalResult, LaneEvalResult, evaluate_derain, evaluate_lanes
from .io.sources import Frame, VideoReader, iter_frames, read_image, to_bgr8
from .io.writers import JsonlWriter, VideoWriter
from .lanes.binarize import binarize, cross_threshold, lab_b, top_hat
from .lanes.detectors import BasicDetector, ProgressiveDetector, SearchConfig, ThresholdConfig
from .lanes.geometry import PairCheckConfig, check_pair, lane_metrics
from .lanes.kalman import LineKalman
from .lanes.neighbours import NeighbourConfig
from .lanes.search import fit_lane, fit_lane_pair
from .lanes.tracker import LaneTracker
from .metrics.image import mse, psnr, rgb2y, ssim
from .metrics.tusimple import LaneScore, score_frame
from .pipeline import FrameResult, LanePipeline, derain_box
from .rain.dataset import RainPairs, load_clean_frames
from .rain.looks import LOOKS, LookMix, apply_looks, look_preset
from .rain.model import PRESETS, RainParams, RainSample, RainVideo, preset, synthesize
from .rain.score import (
    RainFlicker,
    RainGate,
    RainNetScorer,
    RainScorer,
    default_scorer,
    rain_features,
)
from .rain.spectrum import anisotropy, directional_energy, dominant_angle_deg
from .runner import RunOptions, run_clip, run_to_outputs
from .types import FitFailure, LaneFit, LaneLine, Lanes, Origin
from .viz.annotate import annotate

__version__ = "0.1.0"


def sample(name: str = "") -> _Path:
    """A bundled sample (``udacity_clip.mp4``, ``frames/test2.jpg``, ...) or, without a
    name, their folder: MIT-licensed Udacity material for trying things out.

    Raises:
        ClearlaneError: no such sample (the known ones are listed).
    """
    folder = _Path(str(_resources.files("clearlane") / "data" / "samples"))
    p = folder / name
    if not p.exists():
        known = sorted(str(f.relative_to(folder)) for f in folder.rglob("*") if f.is_file())
        raise ClearlaneError(f"no bundled sample '{name}'; known: {', '.join(known)}")
    return p


__all__ = [
    "LOOKS",
    "PRESETS",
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
    "LaneEvalResult",
    "LaneFit",
    "LaneLine",
    "LanePipeline",
    "LaneScore",
    "LaneTracker",
    "Lanes",
    "LineKalman",
    "LookMix",
    "NeighbourConfig",
    "Origin",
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
]
