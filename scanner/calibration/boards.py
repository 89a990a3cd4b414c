"""Calibration board files (configs/boards/*.yaml): the boards' geometry and printed images.
(Finding them in camera images is scanner.calibration.detection.)"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal, Union

import cv2
import numpy as np
from pydantic import Field, model_validator

from ..errors import ConfigError
from ..geometry import make_transform, rotation_from_rotvec
from ..yamlio import read_yaml_mapping, validate_model
from .model import StrictModel

MIN_INNER_CORNERS = 3  # per side: fewer and OpenCV's chessboard finders refuse the size
MAX_SQUARES = 100  # per side: more is a typo (and a printed sheet nobody could detect)
MAX_SQUARE_MM = 500.0


class CheckerboardConfig(StrictModel):
    """A printed chessboard; corners are counted between squares (inner corners)."""

    kind: Literal["checkerboard"] = "checkerboard"
    # OpenCV finds chessboards of at least 3 x 3 inner corners (4 x 4 squares)
    inner_corners: tuple[Annotated[int, Field(ge=MIN_INNER_CORNERS, le=MAX_SQUARES)],
                         Annotated[int, Field(ge=MIN_INNER_CORNERS, le=MAX_SQUARES)]] = Field(
        description="(columns, rows) of inner corners, each at least 3")
    square_mm: float = Field(gt=0, le=MAX_SQUARE_MM)

    @property
    def size_mm(self) -> tuple[float, float]:
        """The squares' extent (without a margin)."""
        return ((self.inner_corners[0] + 1) * self.square_mm, (self.inner_corners[1] + 1) * self.square_mm)

    def object_points(self) -> np.ndarray:
        """Inner corners in board coordinates (mm, z = 0), in OpenCV's detection order."""
        cols, rows = self.inner_corners
        grid = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * self.square_mm
        return np.concatenate([grid, np.zeros((len(grid), 1))], axis=1).astype(np.float32)

    def image(self, px_per_mm: float, margin_mm: float = 0.0) -> np.ndarray:
        """The board as printed: uint8, 255 light, (columns + 1) x (rows + 1) squares,
        the top-left one dark; the squares' top-left corner at (margin, margin) mm."""
        cols, rows = self.inner_corners[0] + 1, self.inner_corners[1] + 1
        m = int(round(margin_mm * px_per_mm))
        edges_x = np.round(np.arange(cols + 1) * self.square_mm * px_per_mm).astype(int) + m
        edges_y = np.round(np.arange(rows + 1) * self.square_mm * px_per_mm).astype(int) + m
        img = np.full((edges_y[-1] + m, edges_x[-1] + m), 255, np.uint8)
        for r in range(rows):
            for c in range(cols):  # a few dozen squares, not pixels
                if (r + c) % 2 == 0:
                    img[edges_y[r]:edges_y[r + 1], edges_x[c]:edges_x[c + 1]] = 0
        return img


ARUCO_DICTIONARIES = Literal[
    "DICT_4X4_50", "DICT_4X4_100", "DICT_4X4_250", "DICT_4X4_1000",
    "DICT_5X5_50", "DICT_5X5_100", "DICT_5X5_250", "DICT_5X5_1000",
    "DICT_6X6_50", "DICT_6X6_100", "DICT_6X6_250", "DICT_6X6_1000",
    "DICT_7X7_50", "DICT_7X7_100", "DICT_7X7_250", "DICT_7X7_1000",
    "DICT_ARUCO_ORIGINAL"]


class CharucoBoardConfig(StrictModel):
    """A ChArUco board: a chessboard with an ArUco marker in each light square, so every
    corner is identified and a board partly out of view, or partly shadowed, still gives
    its visible corners. Corners are the inner chessboard corners, numbered as OpenCV
    numbers them (row by row from the top left)."""

    kind: Literal["charuco"]
    squares: tuple[Annotated[int, Field(ge=3, le=MAX_SQUARES)], Annotated[int, Field(ge=3, le=MAX_SQUARES)]] = Field(
        description="(columns, rows) of squares")
    square_mm: float = Field(gt=0, le=MAX_SQUARE_MM)
    marker_mm: float = Field(gt=0, description="side of the ArUco markers")
    dictionary: ARUCO_DICTIONARIES = "DICT_5X5_100"
    legacy_pattern: bool = Field(False, description="boards printed by OpenCV before 4.6 "
                                 "with an even number of rows start with a light square")
    min_corners: int = Field(8, ge=4, description="fewer corners found: the pose is not used")

    @model_validator(mode="after")
    def _fits(self) -> "CharucoBoardConfig":
        if self.marker_mm >= self.square_mm:
            raise ValueError("marker_mm must be smaller than square_mm")
        cols, rows = self.squares
        need = (cols * rows + 1) // 2
        have = int(self.dictionary.rsplit("_", 1)[-1]) if self.dictionary[-1].isdigit() else 1024
        if need > have:
            raise ValueError(f"a {cols}x{rows} board needs {need} markers; {self.dictionary} has {have}")
        return self

    @property
    def inner_corners(self) -> tuple[int, int]:
        return self.squares[0] - 1, self.squares[1] - 1

    @property
    def size_mm(self) -> tuple[float, float]:
        """The squares' extent (without a margin)."""
        return self.squares[0] * self.square_mm, self.squares[1] * self.square_mm

    def cv_board(self):
        """The OpenCV board (cv2.aruco.CharucoBoard) this file describes."""
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        board = cv2.aruco.CharucoBoard(tuple(self.squares), float(self.square_mm),
                                       float(self.marker_mm), dictionary)
        board.setLegacyPattern(self.legacy_pattern)
        return board

    def object_points(self) -> np.ndarray:
        """Every inner corner in board coordinates (mm, z = 0), by corner id."""
        return np.asarray(self.cv_board().getChessboardCorners(), np.float32).reshape(-1, 3)

    def image(self, px_per_mm: float, margin_mm: float = 0.0) -> np.ndarray:
        """The board as printed: uint8, 255 light; the squares' top-left corner at
        (margin, margin) mm."""
        cols, rows = self.squares
        m = int(round(margin_mm * px_per_mm))
        size = (int(round(cols * self.square_mm * px_per_mm)) + 2 * m,
                int(round(rows * self.square_mm * px_per_mm)) + 2 * m)
        return self.cv_board().generateImage(size, marginSize=m, borderBits=1)


class TwoPlaneObjectConfig(StrictModel):
    """The calibration object of Salvi et al. (1998): two printed chessboards on faces at
    right angles, meeting at an edge (the object's y axis); faces 0 and 1 lie at -45 and
    +45 degrees about y, like an open book facing the camera."""

    kind: Literal["two-plane"] = "two-plane"
    face: CheckerboardConfig
    margin_mm: float = Field(15.0, ge=0, le=MAX_SQUARE_MM)

    def face_size_mm(self) -> tuple[float, float]:
        cols, rows = self.face.inner_corners
        m = 2 * self.margin_mm
        return (cols + 1) * self.face.square_mm + m, (rows + 1) * self.face.square_mm + m

    def object_from_face(self, face: int) -> np.ndarray:
        """4x4 pose of a face's centre frame (x along the face, z its normal)."""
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


Board = Union[CheckerboardConfig, CharucoBoardConfig]
BOARD_KINDS = {"checkerboard": CheckerboardConfig, "charuco": CharucoBoardConfig,
               "two-plane": TwoPlaneObjectConfig}


def load_board(path: str | Path) -> CheckerboardConfig | CharucoBoardConfig | TwoPlaneObjectConfig:
    """A board file; errors name the file and field, as rig files do."""
    path = Path(path)
    data = read_yaml_mapping(path, "board fields")
    kind = data.get("kind", "checkerboard")
    if not isinstance(kind, str) or kind not in BOARD_KINDS:
        raise ConfigError(f"{path}: kind: expected one of {', '.join(BOARD_KINDS)} (got {kind!r})")
    return validate_model(BOARD_KINDS[kind], data, path)
