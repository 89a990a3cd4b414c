"""Calibration: the data model, board detection, lens / projector / stereo solvers, and
OpenCV FileStorage import and export. (The step-by-step wizard builds on these.)"""

from .boards import BoardDetection, CheckerboardConfig, detect_board, load_board
from .model import Calibration, LensParams, RigidTransform, StrictModel, TurntableAxis
from .opencv_io import export_opencv, import_opencv
from .solve import (
    LensCalibration,
    ProjectorSamples,
    StereoCalibration,
    calibrate_lens,
    calibrate_stereo,
    projector_samples,
)

from .wizard import CalibrationWizard  # noqa: E402

__all__ = [
    "BoardDetection", "Calibration", "CalibrationWizard", "CheckerboardConfig", "LensCalibration", "LensParams",
    "ProjectorSamples", "RigidTransform", "StereoCalibration", "StrictModel", "TurntableAxis",
    "calibrate_lens", "calibrate_stereo", "detect_board", "export_opencv", "import_opencv",
    "load_board", "projector_samples",
]
