"""Calibration to and from OpenCV FileStorage (YAML or XML), so users can take it to
other tools and bring results from them (the names understood: calibration_names)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..errors import ConfigError
from .calibration_names import Entries, calibration_from_entries, entries_of
from .model import Calibration


def read_filestorage(path: str | Path) -> Entries:
    """The top-level entries of a FileStorage file: matrices and number lists as arrays,
    numbers as floats, text as str; ConfigError for a missing or unreadable file, or a
    nested mapping (no layout understood has one)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: file not found")
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except cv2.error:
        fs = None
    if fs is None or not fs.isOpened():
        raise ConfigError(f"{path}: not an OpenCV FileStorage file (YAML beginning %YAML, or XML "
                          "with <opencv_storage>)")
    try:
        out: Entries = {}
        for name in fs.root().keys():
            node = fs.getNode(name)
            if node.isMap():
                m = node.mat()
                if m is None:
                    raise ConfigError(f"{path}: {name}: a nested mapping; expected a matrix, a list of "
                                      "numbers, a number or text")
                out[name] = np.asarray(m, np.float64)
            elif node.isSeq():
                items = [node.at(i) for i in range(node.size())]
                if not all(i.isReal() or i.isInt() for i in items):
                    raise ConfigError(f"{path}: {name}: a list of other than numbers")
                out[name] = np.array([i.real() for i in items], np.float64)
            elif node.isReal() or node.isInt():
                out[name] = float(node.real())
            elif node.isString():
                out[name] = node.string()
            else:
                m = node.mat()
                if m is None:
                    raise ConfigError(f"{path}: {name}: not a matrix, number or text")
                out[name] = np.asarray(m, np.float64)
        return out
    finally:
        fs.release()


def write_filestorage(entries: Entries, path: str | Path) -> None:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    try:
        for name, value in entries.items():
            fs.write(name, np.asarray(value, np.float64) if not isinstance(value, str) else value)
    finally:
        fs.release()


def export_opencv(calibration: Calibration, path: str | Path) -> None:
    """Write K, distortion, image sizes and the camera-to-projector R, T (mm); a
    camera-only calibration, the camera's; two cameras, each as camN_... with camN_R,
    camN_T from the first."""
    write_filestorage(entries_of(calibration), path)


def import_opencv(
    path: str | Path,
    camera_size_wh: tuple[int, int] | None = None,
    projector_size_wh: tuple[int, int] | None = None,
) -> Calibration:
    """Read a FileStorage calibration in any layout calibration_names understands.
    Sizes come from the file when it has them, else from the arguments."""
    path = Path(path)
    return calibration_from_entries(read_filestorage(path), str(path), camera_size_wh, projector_size_wh)[0]
