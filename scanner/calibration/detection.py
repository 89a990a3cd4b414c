"""Finding a calibration board's corners in a camera image (chessboard or ChArUco)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..errors import CalibrationError
from ..frames import FRAME_DTYPES, read_image, to_grey8
from .boards import Board, CharucoBoardConfig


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


def board_image(image: np.ndarray, what: str = "image") -> np.ndarray:
    """``image`` as the 8-bit grey image the board finders need: colour (RGB, or RGBA)
    and 16-bit images are converted; anything else is a CalibrationError naming ``what``
    (OpenCV would otherwise fail deep inside with its own traceback)."""
    image = np.asarray(image)
    if image.ndim == 3 and image.shape[2] == 4:
        image = image[:, :, :3]
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if (image.ndim not in (2, 3) or (image.ndim == 3 and image.shape[2] != 3)
            or image.dtype not in FRAME_DTYPES or min(image.shape[:2]) < 8):
        raise CalibrationError(f"{what}: expected a grey or colour image of 8 or 16 bits "
                               f"(got shape {image.shape}, {image.dtype})")
    return to_grey8(image)


def read_board_image(path: str | Path) -> np.ndarray:
    """An image file as an 8-bit grey image for board detection; a file that is missing
    or that OpenCV cannot read is a CalibrationError naming it."""
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"{path}: no such image file")
    image = read_image(str(path))
    if image is None:
        raise CalibrationError(f"{path}: not an image OpenCV can read (expected PNG, TIFF, JPEG, ...)")
    return board_image(image, str(path))


def _dark(image: np.ndarray) -> str:
    """Why an image is too dark to find a board in, or '' (judged by its brightest
    hundredth: a board small in a dark room is not a dark image)."""
    bright = float(np.percentile(image[::4, ::4], 99))
    return f"the image is very dark (its brightest pixels grey {bright:.0f})" if bright < 60 else ""


def detect_board(image: np.ndarray, board: Board) -> BoardDetection:
    """The board's corners with sub-pixel accuracy (a chessboard: every inner corner; a
    ChArUco board: those identified), or CalibrationError saying what to change. Colour
    and 16-bit images are converted to 8-bit grey first."""
    image = board_image(image)
    if isinstance(board, CharucoBoardConfig):
        return _detect_charuco(image, board)
    size = tuple(board.inner_corners)
    found, corners = cv2.findChessboardCornersSB(
        image, size, flags=cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY)
    if not found:
        found, corners = cv2.findChessboardCorners(image, size)
        if found:
            criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)
            corners = cv2.cornerSubPix(image, corners, (11, 11), (-1, -1), criteria)
    if not found:
        why = (f"{_dark(image)}: check that the projector lights the board, or raise the exposure"
               if _dark(image) else
               "make the whole board visible, evenly lit and in focus, and check inner_corners "
               "in the board file")
        raise CalibrationError(f"no {size[0]}x{size[1]} chessboard found: {why}")
    return BoardDetection(corners.reshape(-1, 2).astype(np.float64), board.object_points())


def _detect_charuco(image: np.ndarray, board: CharucoBoardConfig) -> BoardDetection:
    detector = cv2.aruco.CharucoDetector(board.cv_board())
    corners, ids, _, marker_ids = detector.detectBoard(image)
    n = 0 if ids is None else len(ids)
    if n < board.min_corners:
        markers = 0 if marker_ids is None else len(marker_ids)
        why = (f"{_dark(image)}: check that the projector lights the board, or raise the exposure"
               if _dark(image) else
               "bring more of the board into view, evenly lit and in focus, and check squares, "
               "dictionary and legacy_pattern in the board file")
        raise CalibrationError(f"only {n} ChArUco corners ({markers} markers) found, at least "
                               f"{board.min_corners} are needed: {why}")
    ids = ids.ravel()
    return BoardDetection(corners.reshape(-1, 2).astype(np.float64), board.object_points()[ids])
