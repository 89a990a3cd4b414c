"""Bilinear sampling of an image at scattered points (OpenCV's remap, any point count)."""

from __future__ import annotations

import cv2
import numpy as np

_WIDTH = 4096  # remap wants both sides of its maps below 32767


def sample_bilinear(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Values of ``image`` (H, W[, C], float32) at pixel coordinates (x, y), edge-replicated:
    shape (n,) or (n, C)."""
    n = len(x)
    rows = max(1, -(-n // _WIDTH))
    mx = np.zeros(rows * _WIDTH, np.float32)
    my = np.zeros(rows * _WIDTH, np.float32)
    mx[:n], my[:n] = x, y
    out = cv2.remap(image, mx.reshape(rows, _WIDTH), my.reshape(rows, _WIDTH), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_REPLICATE)
    return out.reshape((rows * _WIDTH,) + image.shape[2:])[:n]
