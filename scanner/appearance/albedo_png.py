"""A view's albedo image on disk, ``view-NNN/albedo.png``: 16-bit, linear, albedo 1 at
65535 (values above 1, such as a specular highlight, are clipped), 0 where the view
measured no albedo; grey for a grey camera, RGB for a colour one."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..files import write_file_atomic
from ..frames import encode_png, read_image

ALBEDO_PNG = "albedo.png"
FULL = 65535.0  # the 16-bit level of albedo 1


def albedo_levels(albedo: np.ndarray) -> np.ndarray:
    """(H, W) or (H, W, 3) uint16 levels of an albedo image (H, W, C) float, NaN: none
    (0; a measured albedo is at least level 1)."""
    a = np.asarray(albedo, np.float64)
    levels = np.where(np.isfinite(a), np.clip(np.rint(a * FULL), 1, FULL), 0).astype(np.uint16)
    return levels[:, :, 0] if levels.shape[2] == 1 else levels


def encode_albedo_png(albedo: np.ndarray) -> bytes:
    """The PNG bytes of an albedo image (H, W, C) float (NaN: none), as ``albedo_levels``."""
    return encode_png(albedo_levels(albedo))


def write_albedo_png(path: Path, albedo: np.ndarray) -> None:
    """Write an albedo image (H, W, C) float (NaN: none) as ``albedo_levels``."""
    write_file_atomic(Path(path), encode_albedo_png(albedo))


def read_albedo_png(path: Path) -> np.ndarray:
    """An albedo image (H, W, C) float32 from ``write_albedo_png``'s file, NaN where none;
    ValueError when the file is not a 16-bit image."""
    levels = read_image(str(path))
    if levels is None or levels.dtype != np.uint16:
        raise ValueError(f"{path}: not a 16-bit albedo image")
    if levels.ndim == 2:
        levels = levels[:, :, None]
    out = levels.astype(np.float32) / np.float32(FULL)
    return np.where(levels > 0, out, np.nan).astype(np.float32)
