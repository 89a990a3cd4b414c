"""Calibration boards (configs/boards/*.yaml) and their detection in camera images."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from pydantic import Field, ValidationError

from ..errors import CalibrationError, ConfigError
from .model import StrictModel


class CheckerboardConfig(StrictModel):
    """A printed chessboard; corners are counted between squares (inner corners)."""

    kind: Literal["checkerboard"] = "checkerboard"
    inner_corners: tuple[int, int] = Field(description="(columns, rows) of inner corners")
    square_mm: float = Field(gt=0)

    def object_points(self) -> np.ndarray:
        """Inner corners in board coordinates (mm, z = 0), in OpenCV's detection order."""
        cols, rows = self.inner_corners
        grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * self.square_mm
        return np.concatenate([grid, np.zeros((len(grid), 1))], axis=1).astype(np.float32)


class TwoPlaneObjectConfig(StrictModel):
    """The calibration object of Salvi et al. (1998): two printed chessboards on faces at
    right angles, meeting at an edge (the object's y axis); faces 0 and 1 lie at -45 and
    +45 degrees about y, like an open book facing the camera."""

    kind: Literal["two-plane"] = "two-plane"
    face: CheckerboardConfig
    margin_mm: float = Field(15.0, ge=0)

    def face_size_mm(self) -> tuple[float, float]:
        cols, rows = self.face.inner_corners
        m = 2 * self.margin_mm
        return (cols + 1) * self.face.square_mm + m, (rows + 1) * self.face.square_mm + m

    def object_from_face(self, face: int) -> np.ndarray:
        """4x4 pose of a face's centre frame (x along the face, z its normal)."""
        from ..geometry import make_transform, rotation_from_rotvec

        angle = -45.0 if face == 0 else 45.0
        rot = rotation_from_rotvec(np.radians([0.0, angle, 0.0]))
        side = -1.0 if face == 0 else 1.0
        return make_transform(rot, rot @ np.array([side * self.face_size_mm()[0] / 2, 0.0, 0.0]))

    def face_points(self, face: int) -> np.ndarray:
        """A face's inner corners in object coordinates (mm), in detection order."""
        cols, rows = self.face.inner_corners
        sq = self.face.square_mm
        local = self.face.object_points().astype(np.float64) - [(cols - 1) / 2 * sq, (rows - 1) / 2 * sq, 0]
        m = self.object_from_face(face)
        return local @ m[:3, :3].T + m[:3, 3]


@dataclass(frozen=True)
class BoardDetection:
    """Corners found in one image: pixel positions (N, 2) and their board points (N, 3)."""

    image_points: np.ndarray
    object_points: np.ndarray

    def region(self, shape: tuple[int, int]) -> np.ndarray:
        """Camera pixels inside the corners' convex hull: surely on the board plane."""
        mask = np.zeros(shape, np.uint8)
        hull = cv2.convexHull(self.image_points.astype(np.float32)).astype(np.int32)
        cv2.fillConvexPoly(mask, hull, 1)
        return mask.astype(bool)


def load_board(path: str | Path) -> CheckerboardConfig | TwoPlaneObjectConfig:
    """A board file; errors name the file and field, as rig files do."""
    from ..config import format_validation_error, read_yaml_mapping

    path = Path(path)
    data = read_yaml_mapping(path)
    try:
        if data.get("kind") == "two-plane":
            return TwoPlaneObjectConfig.model_validate(data)
        return CheckerboardConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(format_validation_error(path, exc, data)) from None


def detect_board(image: np.ndarray, board: CheckerboardConfig) -> BoardDetection:
    """Find every inner corner with sub-pixel accuracy, or raise CalibrationError."""
    size = tuple(board.inner_corners)
    found, corners = cv2.findChessboardCornersSB(
        image, size, flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)
    if not found:
        found, corners = cv2.findChessboardCorners(image, size)
        if found:
            criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
            corners = cv2.cornerSubPix(image, corners, (11, 11), (-1, -1), criteria)
    if not found:
        mean = float(image.mean())
        why = (f"the image is very dark (mean grey {mean:.0f}): check that the projector lights "
               "the board, or raise the exposure" if mean < 25 else
               "make the whole board visible, evenly lit and in focus, and check inner_corners "
               "in the board file")
        raise CalibrationError(f"no {size[0]}x{size[1]} chessboard found: {why}")
    return BoardDetection(corners.reshape(-1, 2).astype(np.float64), board.object_points())
