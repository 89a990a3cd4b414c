"""Calibration: the data model, board files and detection, lens / projector / stereo
solvers, and OpenCV FileStorage import and export. The step-by-step wizard that builds
on these is scanner.calibration.wizard (a workflow, imported only where it is run)."""

from .boards import CheckerboardConfig, load_board
from .detection import BoardDetection, detect_board, read_board_image
from .model import Calibration, LensParams, RigidTransform, StrictModel, TurntableAxis
from .opencv_io import export_opencv, import_opencv
from .solve import (
    CAMERA_GATE,
    PROJECTOR_GATE,
    LensCalibration,
    ProjectorSamples,
    QualityGate,
    StereoCalibration,
    calibrate_lens,
    calibrate_stereo,
    projector_samples,
)

__all__ = [
    "CAMERA_GATE", "PROJECTOR_GATE", "QualityGate", "BoardDetection", "Calibration", "CheckerboardConfig", "LensCalibration", "LensParams",
    "ProjectorSamples", "RigidTransform", "StereoCalibration", "StrictModel", "TurntableAxis",
    "calibrate_lens", "calibrate_stereo", "detect_board", "export_opencv", "import_opencv",
    "load_board", "projector_samples", "read_board_image",
]
