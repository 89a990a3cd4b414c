"""Folders of images captured by any tool: board photos for camera calibration, and
structured-light captures, one sub-folder per board pose or view, frames in a known
order. File names are sorted naturally (``img2`` before ``img10``).

Orders (``--order``), the k-th image file of a view folder showing:

- ``scanner`` (default): the codec's pattern names in turn (for Gray code: white, black,
  then each column bit and its inverse, most significant first, then the row bits), as
  ``scanner export-frames`` writes them (``NNN-NAME.png``).
- ``procam-calibration`` (kamino410/procam-calibration, Gray code only): the column bit
  pairs (pattern, inverse, most significant first), the row bit pairs, then white and
  black: ``graycode_00.png`` ... ``graycode_41.png`` for a 1024 x 768 projector.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from .errors import ConfigError
from .frames import FRAME_DTYPES, read_image
from .types import CaptureStack

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")
ORDERS = ("scanner", "procam-calibration")


def natural_key(path: Path) -> list:
    """Sort key of a file name with its digit runs compared as numbers."""
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", path.name)]


def list_images(folder: Path) -> list[Path]:
    """The image files of ``folder`` (by suffix, case-insensitive), naturally sorted."""
    return sorted((p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES),
                  key=natural_key)


def image_folder(path: str | Path, option: str) -> list[Path]:
    """The images of a folder given as ``option``; ConfigError when it is missing, not a
    folder, or holds no image."""
    folder = Path(path)
    if not folder.exists():
        raise ConfigError(f"{option} {folder}: no such folder")
    if not folder.is_dir():
        raise ConfigError(f"{option} {folder}: is a file, not a folder of images")
    images = list_images(folder)
    if not images:
        raise ConfigError(f"{option} {folder}: no image files ({', '.join(IMAGE_SUFFIXES)}) in it")
    return images


def view_folders(path: str | Path, option: str = "--captures") -> list[Path]:
    """The view (or board pose) folders of a capture folder: its sub-folders that hold
    images, naturally sorted; the folder itself when it has no such sub-folder but
    images of its own (one view). ConfigError when there is neither."""
    root = Path(path)
    if not root.exists():
        raise ConfigError(f"{option} {root}: no such folder")
    if not root.is_dir():
        raise ConfigError(f"{option} {root}: is a file, not a folder of capture folders")
    subs = sorted((p for p in root.iterdir() if p.is_dir() and list_images(p)), key=natural_key)
    if subs:
        return subs
    if list_images(root):
        return [root]
    raise ConfigError(f"{option} {root}: no sub-folder with image files ({', '.join(IMAGE_SUFFIXES)}); "
                      "expected one sub-folder of frames per view or board pose")


def file_order(order: str, names: tuple[str, ...]) -> list[str]:
    """The pattern each image file shows, in file order, for ``order`` and a codec whose
    patterns are ``names``; ConfigError for an unknown order or one the codec lacks."""
    if order == "scanner":
        return list(names)
    if order == "procam-calibration":
        cols = [n for n in names if n.startswith("col-")]
        rows = [n for n in names if n.startswith("row-")]
        if "white" not in names or "black" not in names or not cols or len(cols) + len(rows) + 2 != len(names):
            raise ConfigError("--order procam-calibration: it is an order of Gray code frames (column "
                              "and row bit pairs, white, black); this codec's patterns are another kind")
        return cols + rows + ["white", "black"]
    raise ConfigError(f"--order {order}: unknown order; orders are {', '.join(ORDERS)}")


def read_frame(path: Path) -> np.ndarray:
    """An image file at its own depth (colour as RGB); ConfigError when unreadable."""
    image = read_image(str(path))
    if image is None:
        raise ConfigError(f"{path}: not an image OpenCV can read (expected PNG, TIFF, JPEG, BMP)")
    if image.dtype not in FRAME_DTYPES:
        raise ConfigError(f"{path}: {image.dtype} pixels; expected 8 or 16 bits")
    return image


def pattern_folders(folders: list[Path], projector_size_wh: tuple[int, int]) -> list[Path]:
    """The folders whose first image is of the projector's size and unlike the first
    folder's: the projected patterns kept beside the captures (procam-calibration's
    graycode_pattern), not views."""
    sizes = {f: read_frame(list_images(f)[0]).shape[1::-1] for f in folders}
    first = sizes[folders[0]]
    return [f for f in folders if sizes[f] == tuple(projector_size_wh) and sizes[f] != first]


def load_view(folder: Path, names: tuple[str, ...], order: str = "scanner",
              camera_size_wh: tuple[int, int] | None = None,
              size_of: str = "the calibration's camera") -> CaptureStack:
    """One view folder's frames as a stack in the codec's order (``names``): the image
    files in ``order``, checked for count, size (``camera_size_wh`` when given: the size
    of ``size_of``) and format. Frames of one view must all be alike."""
    shown = file_order(order, names)
    files = list_images(folder)
    if len(files) != len(shown):
        raise ConfigError(f"{folder}: {len(files)} image files, but {order} order has {len(shown)} "
                          f"frames for this codec and projector ({shown[0]}, {shown[1]}, ... "
                          f"{shown[-1]}): check --order and --projector-size")
    frames: dict[str, np.ndarray] = {}
    first = None
    for path, name in zip(files, shown):
        image = read_frame(path)
        if first is None:
            first = (path, image.shape, image.dtype)
            h, w = image.shape[:2]
            if camera_size_wh is not None and (w, h) != tuple(camera_size_wh):
                cw, ch = camera_size_wh
                raise ConfigError(f"{path}: {w}x{h} pixels, but {size_of} is {cw}x{ch}: the frames "
                                  "must all come from one camera (and its calibration)")
        elif image.shape != first[1] or image.dtype != first[2]:
            raise ConfigError(f"{path}: {image.shape} {image.dtype}, unlike {first[0].name} "
                              f"({first[1]} {first[2]}): a view's frames must all be alike")
        frames[name] = image
    return CaptureStack(np.stack([frames[n] for n in names]), tuple(names))
