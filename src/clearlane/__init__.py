"""clearlane: lane-marker detection and tracking for car-camera video, robust to rain.

>>> import clearlane as cl
>>> pipe = cl.LanePipeline("udacity")                       # doctest: +SKIP
>>> lanes = pipe.process(cl.read_image("frame.jpg"))         # doctest: +SKIP
>>> lanes.offset_m, lanes.curvature_m                        # doctest: +SKIP
"""

from .camera.calibration import Calibration, CalibrationReport, calibrate_camera
from .camera.profile import BirdsEyeMapper, CameraProfile, profile_from_road_points
from .camera.view import BirdsEyeView, image_to_road_eq20, road_to_image_homography
from .errors import ClearlaneError
from .evaluate import LaneEvalResult, evaluate_lanes
from .io.sources import Frame, VideoReader, iter_frames, read_image
from .io.writers import JsonlWriter, VideoWriter
from .lanes.binarize import binarize, cross_threshold, lab_b, top_hat
from .lanes.detectors import HoughDetector, ProgressiveDetector, SearchConfig, ThresholdConfig
from .lanes.geometry import GateConfig, check_pair, lane_metrics
from .lanes.kalman import LineKalman
from .lanes.search import fit_lane, fit_lane_pair
from .lanes.tracker import LaneTracker
from .metrics.tusimple import LaneScore, score_frame
from .pipeline import LanePipeline
from .runner import detect_to_outputs
from .types import FitFailure, LaneFit, Lanes, Origin
from .viz.annotate import annotate

__version__ = "0.1.0"

__all__ = [
    "BirdsEyeMapper",
    "BirdsEyeView",
    "Calibration",
    "CalibrationReport",
    "CameraProfile",
    "ClearlaneError",
    "FitFailure",
    "Frame",
    "GateConfig",
    "HoughDetector",
    "JsonlWriter",
    "LaneEvalResult",
    "LaneFit",
    "LanePipeline",
    "LaneScore",
    "LaneTracker",
    "Lanes",
    "LineKalman",
    "Origin",
    "ProgressiveDetector",
    "SearchConfig",
    "ThresholdConfig",
    "VideoReader",
    "VideoWriter",
    "annotate",
    "binarize",
    "calibrate_camera",
    "check_pair",
    "cross_threshold",
    "detect_to_outputs",
    "evaluate_lanes",
    "fit_lane",
    "fit_lane_pair",
    "image_to_road_eq20",
    "iter_frames",
    "lab_b",
    "lane_metrics",
    "profile_from_road_points",
    "read_image",
    "road_to_image_homography",
    "score_frame",
    "top_hat",
]
