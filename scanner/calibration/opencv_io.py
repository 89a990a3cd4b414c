"""Calibration to and from OpenCV FileStorage (YAML or XML), so users can take it to
other tools and bring results from them."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..errors import ConfigError
from ..geometry import make_transform
from .model import Calibration, LensParams, RigidTransform

# names we write, and the other spellings we accept when reading (procam-calibration's)
_NAMES = {
    "camera_matrix": ("camera_matrix", "cam_int"),
    "camera_dist": ("camera_distortion", "cam_dist"),
    "projector_matrix": ("projector_matrix", "proj_int"),
    "projector_dist": ("projector_distortion", "proj_dist"),
    "R": ("R", "rotation"),
    "T": ("T", "translation"),
}


def export_opencv(calibration: Calibration, path: str | Path) -> None:
    """Write K, distortion, image sizes and the camera-to-projector R, T (mm)."""
    cal = calibration
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    try:
        cam, proj = cal.camera.lens(), cal.projector.lens()
        m = cal.proj_from_cam.matrix()
        fs.write("camera_size_wh", np.array(cal.camera.size_wh, np.float64))
        fs.write("camera_matrix", cam.K)
        fs.write("camera_distortion", cam.dist.reshape(1, -1))
        fs.write("projector_size_wh", np.array(cal.projector.size_wh, np.float64))
        fs.write("projector_matrix", proj.K)
        fs.write("projector_distortion", proj.dist.reshape(1, -1))
        fs.write("R", m[:3, :3])
        fs.write("T", m[:3, 3].reshape(3, 1))
    finally:
        fs.release()


def import_opencv(
    path: str | Path,
    camera_size_wh: tuple[int, int] | None = None,
    projector_size_wh: tuple[int, int] | None = None,
) -> Calibration:
    """Read a FileStorage calibration (ours, or procam-calibration's names). Sizes come
    from the file when it has them, else from the arguments."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: file not found")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        def get(key: str) -> np.ndarray:
            for name in _NAMES[key]:
                node = fs.getNode(name)
                if not node.empty():
                    return node.mat()
            raise ConfigError(f"{path}: no {' or '.join(_NAMES[key])} entry")

        def size(name: str, given) -> tuple[int, int]:
            node = fs.getNode(name)
            if not node.empty():
                return tuple(int(x) for x in node.mat().ravel())
            if given is None:
                raise ConfigError(f"{path}: no {name}; give the image size")
            return tuple(given)

        lens = LensParams.from_matrix
        cam = lens(size("camera_size_wh", camera_size_wh), get("camera_matrix"), get("camera_dist"))
        proj = lens(size("projector_size_wh", projector_size_wh), get("projector_matrix"),
                    get("projector_dist"))
        transform = make_transform(get("R"), get("T").ravel())
    finally:
        fs.release()
    return Calibration(camera=cam, projector=proj, proj_from_cam=RigidTransform.from_matrix(transform),
                       source=f"imported from {path.name}")
