"""Calibration from images already captured: a camera from a folder of board images,
and camera with projector from a folder of structured-light captures (one sub-folder
per board pose). The solves, outlier handling, quality gates, report figures and the
file written are the live wizard's (PoseSolver); only where the images come from
differs."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from ..capture_folder import image_folder, load_view, pattern_folders, read_frame, view_folders
from ..codecs.base import Codec
from ..errors import CalibrationError, ConfigError
from ..types import CaptureStack, CorrespondenceMap
from .boards import Board
from .detection import BoardDetection, board_image, detect_board
from .model import DEFAULT_CAMERA, Calibration, CameraCalibration
from .opencv_io import export_opencv
from .pose_solver import PoseSolver


@dataclass
class ImageReport:
    """One image's (or pose folder's) line of the report."""

    name: str
    corners: int = 0
    view_error_px: float | None = None
    dropped_corners: int = 0
    status: str = "used"


@dataclass
class OfflineResult:
    calibration: Calibration
    images: list[ImageReport] = field(default_factory=list)


def _detect(image, what: str, board: Board) -> BoardDetection | str:
    """The board in one image, or why it was not found."""
    try:
        return detect_board(board_image(image, what), board)
    except CalibrationError as exc:
        return str(exc)


def _finish_rows(rows: list[ImageReport], found: list[int], solver: PoseSolver) -> None:
    """Each row's view error, dropped corners and whether the camera fit used it."""
    cam = solver.camera_result
    for k, i in enumerate(found):
        row = rows[i]
        if k in cam.used_views:
            row.view_error_px = cam.view_errors_px[cam.used_views.index(k)]
            row.dropped_corners = cam.dropped_corners.get(k, 0)
        else:
            row.status = "left out: error far above the others'"


def _no_board(rows: list[ImageReport], where: Path, what: str) -> CalibrationError:
    return CalibrationError(f"{where}: no board found in any of the {len(rows)} {what} "
                            f"({rows[0].name}: {rows[0].status}); check --board against the "
                            "printed board")


def _size(shapes: list, paths: list[Path]) -> tuple[int, int]:
    """The images' common size (w, h); ConfigError naming the first that differs."""
    h, w = shapes[0]
    for shape, p in zip(shapes, paths):
        if shape != (h, w):
            raise ConfigError(f"{p}: {shape[1]}x{shape[0]} pixels, unlike {paths[0].name} "
                              f"({w}x{h}): the images must come from one camera at one size")
    return w, h


def _save(cal: Calibration, out_dir: Path) -> None:
    cal.save(out_dir / "calibration.yaml")
    export_opencv(cal, out_dir / "opencv.yaml")


def calibrate_images(folder: str | Path, board: Board, out_dir: str | Path,
                     say: Callable[[str], None] = print) -> OfflineResult:
    """Calibrate a camera from the board images in ``folder`` (PNG, JPEG, TIFF, BMP; grey
    or colour, 8 or 16 bits); writes calibration.yaml (camera only), opencv.yaml and the
    report figures into ``out_dir``."""
    paths = image_folder(folder, "--images")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows, detections, found, shapes = [], [], [], []
    for p in paths:
        image = read_frame(p)
        shapes.append(image.shape[:2])
        det = _detect(image, str(p), board)
        if isinstance(det, str):
            rows.append(ImageReport(p.name, status=f"no board: {det}"))
            continue
        rows.append(ImageReport(p.name, len(det.image_points)))
        detections.append(det)
        found.append(len(rows) - 1)
    size = _size(shapes, paths)
    if not detections:
        raise _no_board(rows, Path(folder), "images")
    solver = PoseSolver(size, out, say)
    solver.solve_camera(detections)
    _finish_rows(rows, found, solver)
    cal = Calibration(cameras={DEFAULT_CAMERA: CameraCalibration(lens=solver.camera)},
                      source=f"scanner calibrate --images {Path(folder).name}",
                      errors=solver.errors, steps=solver.records)
    _save(cal, out)
    return OfflineResult(cal, rows)


def white_index(codec: Codec, psize: tuple[int, int]) -> int:
    """The frame of a codec's sequence lit all white, where the board is looked for."""
    index = codec.reference_index("white", psize)
    if index is None:
        raise ConfigError(f"the {codec.name} codec has no all-white frame to find the board in; "
                          "calibrate the projector with Gray code captures")
    return index


def calibrate_captures(folder: str | Path, board: Board, projector_size_wh: tuple[int, int],
                       codec: Codec, out_dir: str | Path, order: str = "scanner",
                       say: Callable[[str], None] = print) -> OfflineResult:
    """Calibrate camera and projector from structured-light captures of the board, one
    sub-folder of ``folder`` per pose, frames in ``order`` (scanner.capture_folder); the
    board is found in each pose's white frame and the codes decoded with ``codec``.
    Writes what the wizard's camera and projector steps write."""
    if not codec.config.dense or getattr(codec.config, "rows", True) is False:
        raise ConfigError(f"the {codec.name} codec does not code every lit pixel's column and row; "
                          "calibrating a projector needs Gray code or phase shift with rows")
    psize = tuple(projector_size_wh)
    names = tuple(codec.pattern_names(psize))
    white = white_index(codec, psize)
    folders = view_folders(folder)
    for skip in pattern_folders(folders, psize):
        say(f"{skip.name}: left out: its images are the projector's size (the patterns, not captures)")
        folders.remove(skip)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows, detections, corrs, found = [], [], [], []
    size = None
    for sub in folders:
        stack = load_view(sub, names, order, size, f"{folders[0].name}'s").grey8()  # one camera: every pose alike
        size = (stack.shape[1], stack.shape[0])
        det = _detect(stack.frames[white], f"{sub.name}/{names[white]}", board)
        if isinstance(det, str):
            rows.append(ImageReport(sub.name, status=f"no board: {det}"))
            continue
        rows.append(ImageReport(sub.name, len(det.image_points)))
        corr: CorrespondenceMap = codec.decode(CaptureStack(stack.frames, names), psize)
        del stack
        detections.append(det)
        corrs.append(corr)
        found.append(len(rows) - 1)
    if not detections:
        raise _no_board(rows, Path(folder), "pose folders' white frames")
    solver = PoseSolver(size, out, say)
    solver.solve_camera(detections, then_projector=True)
    solver.solve_projector(detections, corrs, psize)
    _finish_rows(rows, found, solver)
    cam = CameraCalibration(lens=solver.camera, proj_from_cam=solver.proj_from_cam)
    cal = Calibration(cameras={DEFAULT_CAMERA: cam}, projector=solver.projector,
                      source=f"scanner calibrate --captures {Path(folder).name} ({order} order)",
                      errors=solver.errors, steps=solver.records)
    _save(cal, out)
    return OfflineResult(cal, rows)
