"""A view's cloud as images on its camera's pixel grid, written beside view-NNN/cloud.ply:
``depth.png`` (16-bit: each point's z in the view's camera frame, in units of
``DEPTH_UNIT_MM``; 0 where the pixel has no point), ``coverage.png`` (8-bit: 255 where the
pixel has a point, else 0) and ``confidence.png`` (8-bit: the decoder's confidence of the
pixel's point times 255; 0 where none). Images any tool opens, so a view can be inspected,
masked or compared without reading the PLY; session.json's ``view_maps`` says the layout
(``manifest_entry``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .frames import encode_png, read_image
from .types import PointCloud

DEPTH_UNIT_MM = 0.1  # 16 bits: 0.1 to 6553.5 mm
DEPTH, COVERAGE, CONFIDENCE = "depth.png", "coverage.png", "confidence.png"
MAP_FILES = (DEPTH, COVERAGE, CONFIDENCE)


def manifest_entry(unit_mm: float = DEPTH_UNIT_MM) -> dict:
    """session.json's ``view_maps``: where the images are and what their values mean."""
    return {
        "depth": {"file": f"view-NNN/{DEPTH}", "dtype": "uint16", "unit_mm": unit_mm, "none": 0,
                  "value": "z of the pixel's point in the view's camera frame / unit_mm, rounded; "
                           "65535 for z at or beyond 65535 units"},
        "coverage": {"file": f"view-NNN/{COVERAGE}", "dtype": "uint8",
                     "value": "255 where the pixel has a point in cloud.ply, else 0"},
        "confidence": {"file": f"view-NNN/{CONFIDENCE}", "dtype": "uint8",
                       "value": "the decoder's confidence (0 to 1) of the pixel's point x 255, "
                                "rounded; 0 where the pixel has no point"},
    }


def has_pixel_grid(cloud: PointCloud, shape: tuple[int, int] | None) -> bool:
    """Whether the cloud says which camera pixel each point came from (a cloud read back
    from a PLY file does not)."""
    return shape is not None and (cloud.pixels is not None or len(cloud) == 0)


def view_maps(cloud: PointCloud, shape: tuple[int, int],
              unit_mm: float = DEPTH_UNIT_MM) -> dict[str, np.ndarray]:
    """The three images (H, W) of a camera-frame cloud with its pixel indices, by file name."""
    h, w = shape
    depth = np.zeros(h * w, np.uint16)
    coverage = np.zeros(h * w, np.uint8)
    confidence = np.zeros(h * w, np.uint8)
    if len(cloud):
        px = np.asarray(cloud.pixels, np.int64)
        z = np.asarray(cloud.points[:, 2], np.float64) / unit_mm
        depth[px] = np.clip(np.rint(z), 1, 65535).astype(np.uint16)
        coverage[px] = 255
        if cloud.confidence is not None:
            c = np.clip(np.nan_to_num(np.asarray(cloud.confidence, np.float64)), 0.0, 1.0)
            confidence[px] = np.rint(255 * c).astype(np.uint8)
    return {DEPTH: depth.reshape(h, w), COVERAGE: coverage.reshape(h, w),
            CONFIDENCE: confidence.reshape(h, w)}


def encode_view_maps(cloud: PointCloud, shape: tuple[int, int],
                     unit_mm: float = DEPTH_UNIT_MM) -> dict[str, bytes]:
    """The three images as PNG bytes, by file name (the caller writes them atomically)."""
    return {name: encode_png(img, png_compression=1) for name, img in view_maps(cloud, shape, unit_mm).items()}


def read_depth_mm(path: str | Path, unit_mm: float = DEPTH_UNIT_MM) -> np.ndarray:
    """A depth.png as float mm (NaN where no point); ValueError when unreadable."""
    img = read_image(str(path))
    if img is None or img.ndim != 2 or img.dtype != np.uint16:
        raise ValueError(f"{path}: not a 16-bit grey depth PNG")
    out = img.astype(np.float64) * unit_mm
    out[img == 0] = np.nan
    return out
