"""Calibration: the data model, board files and detection, lens / projector / stereo
solvers, and OpenCV FileStorage import and export. The step-by-step wizard that builds
on these is scanner.calibration.wizard (a workflow, imported only where it is run).

The names below load on first use (PEP 562): a rig file's ``calibration.model`` (what
every config load needs) then costs no OpenCV import, and a mistyped rig file's error
line comes sooner."""

from __future__ import annotations

from typing import TYPE_CHECKING

from ..lazy_exports import lazy_attributes

# Re-exported names and the module each lives in.
_EXPORTS = {
    "CheckerboardConfig": "boards", "load_board": "boards",
    "BoardDetection": "detection", "detect_board": "detection", "read_board_image": "detection",
    "Calibration": "model", "LensParams": "model", "RigidTransform": "model", "StrictModel": "model",
    "TurntableAxis": "model",
    "export_opencv": "opencv_io", "import_opencv": "opencv_io",
    "CAMERA_GATE": "solve", "PROJECTOR_GATE": "solve", "LensCalibration": "solve",
    "ProjectorSamples": "solve", "QualityGate": "solve", "StereoCalibration": "solve",
    "calibrate_lens": "solve", "calibrate_stereo": "solve", "projector_samples": "solve",
}

__all__ = [
    "CAMERA_GATE", "PROJECTOR_GATE", "QualityGate", "BoardDetection", "Calibration", "CheckerboardConfig", "LensCalibration", "LensParams",
    "ProjectorSamples", "RigidTransform", "StereoCalibration", "StrictModel", "TurntableAxis",
    "calibrate_lens", "calibrate_stereo", "detect_board", "export_opencv", "import_opencv",
    "load_board", "projector_samples", "read_board_image",
]


__getattr__, __dir__ = lazy_attributes(__name__, _EXPORTS, globals())
del lazy_attributes


if TYPE_CHECKING:
    from .boards import CheckerboardConfig, load_board
    from .detection import BoardDetection, detect_board, read_board_image
    from .model import Calibration, LensParams, RigidTransform, StrictModel, TurntableAxis
    from .opencv_io import export_opencv, import_opencv
    from .solve import (CAMERA_GATE, PROJECTOR_GATE, LensCalibration, ProjectorSamples, QualityGate,
                        StereoCalibration, calibrate_lens, calibrate_stereo, projector_samples)
