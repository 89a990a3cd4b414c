"""Vertex colours baked into a texture atlas: each triangle gets a square cell of
``cell_px`` x ``cell_px`` texels, its corners at three texel centres of the cell (a right
triangle), and every texel of the cell the colour interpolated from the triangle's
vertex colours at that texel (barycentric, clamped to the triangle beyond its long
edge), so bilinear sampling inside a triangle never reaches another triangle's cell.

This is a real UV atlas with a texture image, but its colours are the mesh's vertex
colours (each the confidence-weighted mean of the views' camera texture at the merged
point), not a texture resampled from the camera images at finer detail."""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

MAX_SIDE_PX = 8192  # the largest texture many viewers load
CELL_PX = 4


@dataclass(frozen=True)
class Atlas:
    """A texture (H, W, 3) uint8 RGB and the UV of each triangle corner (T, 3, 2) in
    OBJ/glTF-neutral image terms: u to the right, v down from the top row, both 0-1."""

    image: np.ndarray
    uv: np.ndarray
    cell_px: int


def atlas_layout(triangles: int, cell_px: int = CELL_PX) -> tuple[int, int, int]:
    """(columns, rows, cell size) of the cells for ``triangles`` triangles: cells shrink
    (to 2 texels) until the atlas fits ``MAX_SIDE_PX``; ValueError if even that fails."""
    cols = max(1, math.ceil(math.sqrt(triangles)))
    rows = max(1, math.ceil(triangles / cols))
    for cell in range(cell_px, 1, -1):
        if max(cols, rows) * cell <= MAX_SIDE_PX:
            return cols, rows, cell
    raise ValueError(f"{triangles} triangles do not fit a {MAX_SIDE_PX}-texel atlas")


def bake_vertex_colors(triangles: np.ndarray, colors: np.ndarray, cell_px: int = CELL_PX) -> Atlas:
    """The atlas of a mesh's ``triangles`` (T, 3) with vertex ``colors`` (V, 3) uint8."""
    tri = np.asarray(triangles, np.int64)
    cols, rows, s = atlas_layout(len(tri), cell_px)
    w, h = cols * s, rows * s
    # barycentric weights of the cell's texel centres: corner A at texel (0, 0), B at
    # (s-1, 0) (u), C at (0, s-1) (v)
    j, i = np.mgrid[0:s, 0:s].astype(np.float64) / (s - 1)  # j rows (v), i columns (u)
    bary = np.stack([1 - i - j, i, j], axis=-1).clip(0, None)
    bary = (bary / bary.sum(axis=-1, keepdims=True)).astype(np.float32)  # (s, s, 3)
    corner_colors = np.asarray(colors, np.float32)[tri]  # (T, 3 corners, 3 channels)
    cells = np.matmul(bary.reshape(1, s * s, 3), corner_colors)  # (T, s*s, 3), one matmul
    padded = np.zeros((rows * cols, s, s, 3), np.uint8)
    padded[: len(tri)] = np.clip(np.rint(cells), 0, 255).reshape(len(tri), s, s, 3)
    image = padded.reshape(rows, cols, s, s, 3).transpose(0, 2, 1, 3, 4).reshape(h, w, 3)
    k = np.arange(len(tri))
    x0, y0 = (k % cols) * s, (k // cols) * s
    corner = np.array([[0.5, 0.5], [s - 0.5, 0.5], [0.5, s - 0.5]])  # texel centres of A, B, C
    uv = np.empty((len(tri), 3, 2))
    uv[..., 0] = (x0[:, None] + corner[None, :, 0]) / w
    uv[..., 1] = (y0[:, None] + corner[None, :, 1]) / h
    return Atlas(image, uv, s)


def atlas_png(atlas: Atlas) -> bytes:
    """The atlas image as PNG bytes (RGB), for the OBJ's texture file and the glTF's
    embedded image alike; ValueError if it cannot be encoded."""
    ok, data = cv2.imencode(".png", cv2.cvtColor(atlas.image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise ValueError(f"cannot encode a {atlas.image.shape} texture as PNG")
    return data.tobytes()
